import os

import pytest

os.environ.setdefault("JSBSIM_DEBUG", "0")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def maneuvers_short_flight(tmp_path_factory):
    """The 10-minute maneuvering flight (``maneuvers-short``, every maneuver type), flown once per session."""
    from flying import fly_file

    return fly_file(tmp_path_factory, "maneuvers-short")


@pytest.fixture(scope="session")
def level_flight(tmp_path_factory):
    """20 s of the ``level`` scenario, flown once per session (the export and import tests read it)."""
    from flying import fly_file

    return fly_file(tmp_path_factory, "level", 20)
