import os

os.environ.setdefault("JSBSIM_DEBUG", "0")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")
