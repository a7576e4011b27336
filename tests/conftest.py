import os

import pytest

os.environ.setdefault("JSBSIM_DEBUG", "0")
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def maneuvers_short_flight(tmp_path_factory):
    """The 10-minute maneuvering flight (``maneuvers-short``, every maneuver type), flown once per session."""
    from flightnav.app.run import fly_scenario
    from flightnav.app.scenario import load_scenario

    out = tmp_path_factory.mktemp("maneuvers-short") / "maneuvers-short.h5"
    path, end, _ = fly_scenario(load_scenario("maneuvers-short"), out, progress=False, background_writer=False)
    assert end[0] == "duration"
    return path
