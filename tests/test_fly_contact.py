"""First contact with ``flightnav fly`` (issue 9): no display, over-g in a live flight, and
``--controls`` with a scripted stick."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from clitools import without_compile_note

from flightnav.app import cli
from flightnav.app.flightfile import info, open_flight
from flightnav.app.live import FlyOptions, FlySession, display_problem
from flightnav.app.live.hud import Hud
from flightnav.app.live.hudstate import load_factor_over
from flightnav.flightmodel.aircraft import ENVELOPES, OVER_G_SUSTAIN_S, ULTIMATE_FACTOR

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = "script:" + str(ROOT / "assets" / "scenarios" / "maneuvers-short.toml")


class FakeClock:
    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


# ------------------------------------------------------------------------------------------------
# No display
# ------------------------------------------------------------------------------------------------


def test_fly_without_a_display_stops_with_one_line_naming_no_window(tmp_path):
    out = tmp_path / "x.h5"
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")}
    env["JSBSIM_DEBUG"] = "0"
    p = subprocess.run([sys.executable, "-m", "flightnav.app.cli", "fly", "--no-viewer", "--duration", "2", "-o", str(out)],
                       check=False, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    err = without_compile_note(p.stderr)
    assert p.returncode == 2 and err.startswith("flightnav: error:") and "\n" not in err, (p.returncode, p.stderr)
    assert "--no-window" in err and "DISPLAY" in err and "Traceback" not in p.stderr
    assert list(tmp_path.iterdir()) == [], "nothing was started"


def test_an_explicit_video_driver_or_no_window_still_runs_headless(tmp_path):
    assert display_problem({}, "linux") is not None
    for env in ({"SDL_VIDEODRIVER": "dummy"}, {"SDL_VIDEODRIVER": "offscreen"}, {"DISPLAY": ":0"},
                {"WAYLAND_DISPLAY": "wayland-0"}):
        assert display_problem(env, "linux") is None, env
    assert display_problem({}, "darwin") is None and display_problem({}, "win32") is None
    # --no-window without any display: the session is made (and flies, as tests/test_live.py shows)
    saved = {k: os.environ.pop(k) for k in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER") if k in os.environ}
    try:
        if sys.platform.startswith("linux"):
            with pytest.raises(Exception, match="--no-window"):
                FlySession(FlyOptions(input=SCRIPT, window=True, viewer=False, output=tmp_path / "w.h5"))
        FlySession(FlyOptions(input=SCRIPT, window=False, viewer=False, output=tmp_path / "h.h5"), log=lambda s: None)
    finally:
        os.environ.update(saved)
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------------------------------------
# Over-g in a live flight: warn first, end only when sustained (or at the ultimate load)
# ------------------------------------------------------------------------------------------------

C172 = ENVELOPES["c172p"]
LIMIT = C172.max_nz / ULTIMATE_FACTOR  # 3.8 g


def _stick_scenario(tmp_path, name, alt_m, time_s, pitch, duration_s):
    f = tmp_path / f"{name}.toml"
    f.write_text(f"""
name = "{name}"
aircraft = "c172p"
duration_s = {duration_s}
[initial]
lat_deg = 29.0
lon_deg = -95.0
alt_m = {alt_m}
heading_deg = 321.0
airspeed_m_s = 55.0
[pilot]
kind = "stick"
[pilot.stick]
interpolation = "linear"
time_s = {list(time_s)}
pitch = {list(pitch)}
throttle = {[0.7] * len(time_s)}
""")
    return f


def _session(tmp_path, scenario, clock, duration_s):
    opts = FlyOptions(scenario=str(scenario), input=f"script:{scenario}", window=False, viewer=False, duration_s=duration_s,
                      output=tmp_path / f"{scenario.stem}.h5", background_writer=False, speed="1x")
    return FlySession(opts, clock=clock, sleep=lambda s: None, log=lambda s: None, say=lambda s: None)


def _fly_to_the_end(tmp_path, scenario, duration_s):
    """Fly a scripted session at 30 frames per (fake) wall second until it ends; (session, its result)."""
    clock = FakeClock()
    s = _session(tmp_path, scenario, clock, duration_s)
    s.start()
    while s.frame():
        clock.t += 1.0 / 30
    return s, s.results[0]


def _over_g_events(path):
    with open_flight(path) as fl:
        return [(t, d) for t, k, d in fl.events if k == "over-g"]


def test_a_brief_pull_beyond_the_limit_load_warns_and_the_flight_goes_on(tmp_path):
    # full aft stick for 0.7 s at 55 m/s: about 4.1 g for a few tenths of a second (limit 3.8, ultimate 5.7)
    sc = _stick_scenario(tmp_path, "pull", 1000.0, [0.0, 2.0, 2.3, 3.0, 3.3], [0.0, 0.0, 1.0, 1.0, 0.0], 6.0)
    clock = FakeClock()
    s = _session(tmp_path, sc, clock, 6.0)
    s.start()
    seen = None
    while s.frame():
        clock.t += 1.0 / 60
        if seen is None and s.flight.load_watch.over:
            seen = s.hud_state()
    assert seen is not None, "the pull went beyond the limit load"
    assert seen.load_factor > LIMIT and seen.load_limits[1] == pytest.approx(LIMIT)
    assert seen.warning.startswith("OVER-G") and "limit load +3.80 g" in seen.warning
    hud = Hud()
    hud.render(seen)
    assert load_factor_over(seen) and hud.texts["load_factor_over"] == "over"
    assert hud.texts["load_factor"] == f"{seen.load_factor:+.2f} g"
    res = s.results[0]
    assert res.reason == "duration" and res.sim_s == pytest.approx(6.0), res
    ev = _over_g_events(res.path)
    assert [d.split(":")[0] for _, d in ev] == ["begins", "ends"], ev
    (t0, begin), (t1, end) = ev
    assert 2.0 < t0 < t1 < t0 + OVER_G_SUSTAIN_S and "limit load" in begin and "peak +4." in end
    assert s.exit_status() == 0


def test_a_sustained_pull_beyond_the_limit_load_ends_the_flight(tmp_path):
    # a 5 s dive, then a steady pull-out: about 4.5 g (within the 5.7 g ultimate load) for over 3 s
    sc = _stick_scenario(tmp_path, "pullout", 1500.0, [0.0, 1.0, 6.0, 6.5, 30.0], [0.0, -0.6, -0.6, 0.3, 0.3], 14.0)
    s, res = _fly_to_the_end(tmp_path, sc, 14.0)
    assert res.reason == "out of envelope" and res.crashed, res
    assert "beyond the limit load" in res.detail and f"for {OVER_G_SUSTAIN_S:.1f}" in res.detail, res.detail
    (t0, begin), = _over_g_events(res.path)
    assert begin.startswith("begins:")
    assert res.sim_s == pytest.approx(t0 + OVER_G_SUSTAIN_S, abs=0.1)
    d = info(res.path)
    assert d["complete"] and d["end_reason"] == "out of envelope" and "limit load" in d["end_detail"]
    assert s.exit_status() == 3


def test_a_pull_beyond_the_ultimate_load_ends_the_flight_at_once(tmp_path):
    # a 7 s dive to ~88 m/s, then half aft stick: past 5.7 g within a tenth of a second
    sc = _stick_scenario(tmp_path, "hard", 1500.0, [0.0, 1.0, 8.0, 8.5, 30.0], [0.0, -0.6, -0.6, 0.5, 0.5], 14.0)
    s, res = _fly_to_the_end(tmp_path, sc, 14.0)
    assert res.reason == "out of envelope" and "beyond the ultimate load (-2.80 to +5.70 g)" in res.detail, res
    (t0, _), = _over_g_events(res.path)
    assert res.sim_s < t0 + 0.5, "not held for the sustained time"


# ------------------------------------------------------------------------------------------------
# --controls with a scripted stick
# ------------------------------------------------------------------------------------------------


def test_controls_with_a_script_input_warns_in_one_line_and_flies(tmp_path, capsys):
    controls = tmp_path / "mine.toml"
    controls.write_text("[keyboard]\nroll_rate = 2.0\n")
    out = tmp_path / "c.h5"
    rc = cli.main(["fly", "--no-window", "--no-viewer", "--input", SCRIPT, "--controls", str(controls),
                   "--duration", "1", "-o", str(out)])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert rc == 0 and info(out)["complete"]
    assert len(err) == 1 and "--controls" in err[0] and "no effect" in err[0] and "script:" in err[0], err
