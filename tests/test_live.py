"""Live flights (``flightnav fly``, app/live/): headless scripted flights, pacing, commands,
outages, restart, crash and Ctrl-C, the window, and the live navigation against its replay."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import flightnav.app.replay as R
from flightnav.app import cli
from flightnav.app.flightfile import info, open_flight
from flightnav.app.live import (
    MAX_CATCHUP_S,
    FlyOptions,
    FlySession,
    Pacer,
    outages_from_events,
    replay_command,
)
from flightnav.app.navsetup import scenario_sensors
from flightnav.nav import errorstate as ES

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = "script:" + str(ROOT / "assets" / "scenarios" / "maneuvers-short.toml")
DT = 1.0 / 200.0


class FakeClock:
    """A wall clock the test moves by hand."""

    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def session(tmp_path, name="f.h5", clock=None, **kw) -> FlySession:
    opts = dict(input=SCRIPT, window=False, viewer=False, output=tmp_path / name, background_writer=False)
    opts.update(kw)
    return FlySession(FlyOptions(**opts), clock=clock or time.perf_counter, sleep=lambda s: None,
                      log=lambda s: None, say=lambda s: None)


def drive(s: FlySession, clock: FakeClock, until_s: float, wall_step: float = 0.2) -> None:
    """Frames with the fake clock moved by ``wall_step`` each, until the flight reaches ``until_s``."""
    while s.flight.running and s.flight.loop.time_s < until_s - 1e-9:
        clock.t += wall_step
        if not s.frame():
            break


# ------------------------------------------------------------------------------------------------
# A 120 s scripted flight with a BDII outage toggled (G) from 40 s to 80 s, and its replay
# ------------------------------------------------------------------------------------------------

OUT_ON, OUT_OFF = 40.0, 80.0


@pytest.fixture(scope="module")
def outage_flight(tmp_path_factory):
    d = tmp_path_factory.mktemp("live")
    # the paper scenario, but starting with the random `default` initial errors (3 m of position
    # error): with the paper's exact start the 30 m fixes still build the filter's sigma up over these
    # 120 s, and the outage's growth and the fall after it would not stand out
    text = (ROOT / "assets" / "scenarios" / "paper.toml").read_text()
    assert 'initial_errors = "paper"' in text
    (d / "paper-default-initial.toml").write_text(text.replace('initial_errors = "paper"', 'initial_errors = "default"'))
    clock = FakeClock()
    s = session(d, "outage.h5", clock=clock, speed="2x", scenario=str(d / "paper-default-initial.toml"))
    s.start()
    bdii = {}
    drive(s, clock, OUT_ON)
    bdii["before"] = s.hud_state().bdii
    s.command("outage", "key G")
    drive(s, clock, OUT_ON + 1.0)
    bdii["during"] = s.hud_state().bdii
    n_updates_on = s.flight.nav.n_updates
    drive(s, clock, OUT_OFF)
    n_updates_off = s.flight.nav.n_updates
    s.command("outage", "key G")
    drive(s, clock, 120.0)
    bdii["after"] = s.hud_state().bdii
    nav = s.flight.nav
    s.close()
    res = s.results[0]
    # the live navigation's outputs as the session kept them (no file but the flight file)
    live = dict(res.nav_records, settings={"seeds": nav.seeds, "sensors": nav.choice})
    assert not list(d.glob("*.npz")), "a live flight leaves only its flight file"
    return res, bdii, (n_updates_on, n_updates_off), live


def test_outage_toggle_stops_bdii_updates_and_the_covariance_grows(outage_flight):
    res, bdii, (n_on, n_off), side = outage_flight
    assert bdii == {"before": "tracking", "during": "outage", "after": "tracking"}
    assert n_off == n_on, "no filter update during the outage"
    (a, b), = res.outages
    assert OUT_ON <= a < OUT_ON + 0.5 and OUT_OFF <= b < OUT_OFF + 0.5
    t, fix, acc = side["ep_t"], side["ep_fix"], side["ep_accepted"]
    inside = (t >= a) & (t < b)
    assert inside.sum() >= 39 and not fix[inside].any() and not acc[inside].any()
    assert fix[~inside].all() and acc[~inside].mean() > 0.95
    # the fixes themselves are outage epochs (invalid), as the receiver makes planned ones
    ft = side["fix_t"]
    np.testing.assert_array_equal(~side["fix_valid"], (ft >= a) & (ft < b))
    assert np.isnan(side["fix_lat"][~side["fix_valid"]]).all()
    # horizontal position 1-sigma of the filter, m: grows through the outage, falls after it
    sig = side["ep_sigma"]
    lat, h = side["ep_pos"][:, 0], side["ep_pos"][:, 2]
    from flightnav.nav import earth

    R_M, R_N = earth.radii(lat)
    s_h = np.hypot(sig[:, ES.DLAT] * (R_M + h), sig[:, ES.DLON] * (R_N + h) * np.cos(lat))
    during = s_h[inside]
    assert np.all(np.diff(during) > 0), "the covariance grows at every epoch of the outage"
    pre = s_h[t < a]
    rate_in = (during[-1] - during[0]) / (b - a)
    rate_before = (pre[-1] - pre[0]) / a  # with fixes it creeps up (30 m fixes, manoeuvres)
    assert during[-1] > 1.5 * pre[-1] and rate_in > 2.5 * rate_before  # ~5.7 m -> ~10.5 m in 40 s
    after = s_h[t >= b]
    assert np.all(np.diff(after) < 0) and after[-1] < 0.75 * during[-1], "the fixes bring it down again"
    # the flight file holds the interval as two events, which give it back
    with open_flight(res.path) as fl:
        ev = fl.events
    kinds = [e for e in ev if e[1] == "outage"]
    assert [e[0] for e in kinds] == [a, b]
    assert outages_from_events(ev) == [(a, b)]
    assert replay_command(res.path, res.replay_outages).endswith(f"--outage {a!r}:{b!r}")


def test_live_navigation_equals_its_replay_with_the_recorded_seeds(outage_flight):
    """Issue 5: a live flight and its replay (flight's own seeds, recorded outage) give identical outputs."""
    res, _, _, side = outage_flight
    with open_flight(res.path) as fl:
        choice = scenario_sensors(fl)
        seeds = {k: int(v) for k, v in fl.seeds.items()}
    assert side["settings"]["seeds"] == seeds and side["settings"]["sensors"] == choice
    # the replay as `flightnav replay FLIGHT --outage A:B` runs it (app.replay.run_one is its per-run work)
    rep = R.run_one(res.path, R.ReplaySettings(outages=res.replay_outages), choice, ("flight", seeds))
    assert rep.fig_t.size == side["sins_t"].size == side["kf_t"].size == 120
    np.testing.assert_array_equal(rep.fig_t, side["sins_t"])
    np.testing.assert_array_equal(rep.fig_t, side["kf_t"])
    for k in ("d_enu_m", "dv_enu_m_s", "phi_rad"):
        np.testing.assert_array_equal(getattr(rep.fig_sins, k), side[f"sins_{k}"], err_msg=f"SINS {k}")
        np.testing.assert_array_equal(getattr(rep.fig_sins_bdii, k), side[f"kf_{k}"], err_msg=f"SINS/BDII {k}")
    ep = rep.ep
    for k_rep, k_live in (("t", "t"), ("sigma", "sigma"), ("innovation", "innovation"),
                          ("innovation_sigma", "innovation_sigma"), ("fix", "fix"), ("accepted", "accepted"),
                          ("gyro_est", "gyro_b"), ("acc_est", "acc_b"), ("gyro_true", "gyro_true"), ("acc_true", "acc_true")):
        np.testing.assert_array_equal(ep[k_rep], side[f"ep_{k_live}"], err_msg=k_rep)
    assert rep.n_updates == res.updates == int(side["ep_accepted"].sum())
    # without the outage the replay differs (the check above can fail)
    other = R.run_one(res.path, R.ReplaySettings(), choice, ("flight", seeds))
    assert not np.array_equal(other.ep["sigma"], side["ep_sigma"])


def test_saved_flight_goes_to_the_viewer_with_the_live_navigation(outage_flight, tmp_path):
    pytest.importorskip("rerun")
    from rerun.chunk import RrdReader

    from flightnav.app.live import view_flight

    res, _, _, _ = outage_flight
    rrd = tmp_path / "replayed.rrd"
    out = view_flight(res.path, rrd=rrd, log=lambda s: None)
    assert out["updates"] == res.updates  # the outage was taken from the flight's events
    paths = {c.entity_path for c in RrdReader(rrd).stream(store=RrdReader(rrd).recordings()[0])}
    assert {"/errors/sins_bdii/position/sigma3", "/filter/innovation", "/pilot/controls"} <= paths


# ------------------------------------------------------------------------------------------------
# Headless CLI flight: flight file, live navigation, .rrd
# ------------------------------------------------------------------------------------------------


def _rrd_entities(path):
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    rec = reader.recordings()[0]
    ents = {}
    for chunk in reader.stream(store=rec):
        if chunk.is_static:
            continue
        rb = chunk.to_record_batch()
        e = ents.setdefault(chunk.entity_path, {"rows": 0, "t": []})
        e["rows"] += chunk.num_rows
        if "sim_time" in rb.schema.names:
            e["t"].append(rb.column("sim_time").cast("int64").to_numpy() / 1e9)
    for e in ents.values():
        e["t"] = np.sort(np.concatenate(e["t"])) if e["t"] else np.zeros(0)
    return ents


def test_headless_scripted_flight_from_the_command_line(tmp_path, capsys, monkeypatch):
    pytest.importorskip("rerun")
    import flightnav.app.live as live

    sessions = []

    class Kept(FlySession):  # the CLI's session, kept for its in-memory navigation records
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            sessions.append(self)

    monkeypatch.setattr(live, "FlySession", Kept)
    out, rrd = tmp_path / "cli.h5", tmp_path / "cli.rrd"
    rc = cli.main(["fly", "--no-window", "--no-viewer", "--input", SCRIPT, "--duration", "60", "-o", str(out),
                   "--rrd", str(rrd)])
    assert rc == 0
    text = capsys.readouterr().out
    assert f"saved {out}" in text and "60.0 s flown" in text and ".npz" not in text
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cli.h5", "cli.rrd"]  # no second file format
    d = info(out)
    assert d["complete"] and d["end_reason"] == "duration" and d["duration_s"] == pytest.approx(60.0)
    assert d["samples"] == 12001 and d["scenario_name"] == "paper" and d["start"]["heading_deg"] == pytest.approx(321.0, abs=0.1)
    with open_flight(out) as fl:
        kinds = [k for _, k, _ in fl.events]
        ctl = fl.read("pilot/controls")
    assert kinds[0] == "start" and kinds[-1] == "end"
    assert np.ptp(ctl[:, 0]) > 0.1  # the script flew (a 25 deg turn in the first minute)
    (s,) = sessions
    side = s.results[0].nav_records
    assert side["sins_t"].size == 60 and side["ep_t"].size == 61
    for k in ("sins_d_enu_m", "kf_d_enu_m", "ep_sigma"):
        assert np.isfinite(side[k]).all(), k
    h_kf = np.hypot(*side["kf_d_enu_m"][:, :2].T)
    assert h_kf[-1] < 100.0  # SINS/BDII holds on to the 30 m BDII fixes
    # with the viewer fed from the same blocks, the navigation is still the replay's
    with open_flight(out) as fl:
        choice, seeds = scenario_sensors(fl), {k: int(v) for k, v in fl.seeds.items()}
    rep = R.run_one(out, R.ReplaySettings(), choice, ("flight", seeds))
    np.testing.assert_array_equal(rep.fig_sins_bdii.d_enu_m, side["kf_d_enu_m"])
    np.testing.assert_array_equal(rep.ep["sigma"], side["ep_sigma"])
    ents = _rrd_entities(rrd)
    for path in ("/errors/sins/position", "/errors/sins_bdii/position", "/errors/sins_bdii/position/sigma3",
                 "/filter/innovation", "/sensors/gyro/estimated", "/sensors/gyro/true", "/pilot/controls",
                 "/world/aircraft", "/events"):
        assert path in ents, (path, sorted(ents))
    for path in ("/errors/sins/position", "/errors/sins_bdii/position", "/pilot/controls", "/world/aircraft"):
        t = ents[path]["t"]
        assert t[0] < 0.1 and t[-1] > 59.9, (path, t[0], t[-1])
        assert 2900 <= ents[path]["rows"] <= 3001, (path, ents[path]["rows"])  # decimated to 50 Hz
    assert ents["/filter/innovation"]["rows"] == 61
    assert any(p.startswith("/world/true/track") for p in ents) and any(p.startswith("/map/sins_bdii") for p in ents)


def test_fly_usage_errors_are_one_line(tmp_path, capsys):
    existing = tmp_path / "x.h5"
    existing.write_bytes(b"")
    for args in (["--input", "script:nope.toml"], ["--input", "mouse"], ["--speed", "3"], ["-o", str(existing)],
                 ["--scenario", "nope"]):
        rc = cli.main(["fly", "--no-window", "--no-viewer", "--duration", "1", *args])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and err.startswith("flightnav: error:") and "\n" not in err, (args, err)


# ------------------------------------------------------------------------------------------------
# Time: pause, stalls, acceleration
# ------------------------------------------------------------------------------------------------


def test_pause_freezes_sim_time(tmp_path):
    clock = FakeClock()
    s = session(tmp_path, clock=clock, speed="1x")
    s.start()
    t_start = s.flight.loop.time_s
    for _ in range(60):  # one second of frames
        clock.t += 1.0 / 60
        s.frame()
    assert s.flight.loop.time_s - t_start == pytest.approx(1.0, abs=DT)
    s.command("pause", "key P")
    clock.t += 1.0 / 60
    s.frame()
    t_paused = s.flight.loop.time_s
    assert s.hud_state().paused
    for _ in range(10):  # five wall seconds paused
        clock.t += 0.5
        s.frame()
    assert s.flight.loop.time_s == t_paused
    s.command("pause", "key P")
    for _ in range(60):
        clock.t += 1.0 / 60
        s.frame()
    # the paused time is neither made up nor lost (the clock runs again from the frame that resumed)
    assert s.flight.loop.time_s - t_paused == pytest.approx(59 / 60, abs=DT)
    assert s.pacer.lost_s == 0.0 and s.max_lag_s < DT + 1e-9
    s.close()
    with open_flight(s.results[0].path) as fl:
        ev = [(t, k) for t, k, _ in fl.events if k in ("pause", "resume")]
    assert ev == [(t_paused, "pause"), (t_paused, "resume")]


def test_a_stall_is_caught_up_boundedly_and_the_lost_time_reported(tmp_path):
    clock = FakeClock()
    s = session(tmp_path, clock=clock, speed="1x")
    s.start()
    drive(s, clock, 1.0, wall_step=1.0 / 60)
    t0 = s.flight.loop.time_s
    clock.t += 5.0  # the machine froze for 5 s
    s.frame()
    ran = s.flight.loop.time_s - t0
    assert ran == pytest.approx(MAX_CATCHUP_S, abs=DT), "at most MAX_CATCHUP_S of catch-up in one frame"
    assert s.pacer.lost_s == pytest.approx(5.0 - MAX_CATCHUP_S, abs=DT)
    assert s.hud_state().lost_time_s == pytest.approx(5.0 - MAX_CATCHUP_S, abs=DT)
    # a short hiccup is made up entirely, nothing lost
    lost = s.pacer.lost_s
    t1 = s.flight.loop.time_s
    clock.t += 0.2
    s.frame()
    assert s.flight.loop.time_s - t1 == pytest.approx(0.2, abs=DT) and s.pacer.lost_s == lost
    # no spiral: back to one frame's worth of steps
    t2 = s.flight.loop.time_s
    clock.t += 1.0 / 60
    s.frame()
    assert s.flight.loop.time_s - t2 <= 1.0 / 60 + DT
    s.close()
    res = s.results[0]
    assert res.lost_s == pytest.approx(5.0 - MAX_CATCHUP_S, abs=DT)
    with open_flight(res.path) as fl:
        stalls = [(t, d) for t, k, d in fl.events if k == "stall"]
    assert len(stalls) == 1 and stalls[0][1].startswith(f"{5.0 - MAX_CATCHUP_S:.3f} s")


def test_pacer_owes_whole_steps_and_reports_lag():
    p = Pacer(DT, 1.0)
    p.reset(0.0)
    assert p.due(0.0121) == (2, 0.0)  # 12.1 ms owed: 2 steps of 5 ms, 2.1 ms left
    assert p.owed_s == pytest.approx(0.0021)
    assert p.lag(0.0131) == pytest.approx(0.0031)  # 1 ms spent stepping
    p.speed = 8.0
    n, lost = p.due(0.0121 + 1.0)
    assert lost == pytest.approx(8.0 - MAX_CATCHUP_S * 8, abs=DT) and n == int(MAX_CATCHUP_S * 8 / DT)


def test_time_acceleration_commands(tmp_path):
    clock = FakeClock()
    s = session(tmp_path, clock=clock, speed="1x")
    s.start()

    def sim_per_wall_second():
        t0 = s.flight.loop.time_s
        for _ in range(60):
            clock.t += 1.0 / 60
            s.frame()
        return s.flight.loop.time_s - t0

    assert sim_per_wall_second() == pytest.approx(1.0, abs=DT)
    s.command("faster")
    assert sim_per_wall_second() == pytest.approx(2.0, abs=DT) and s.hud_state().time_accel == "2x"
    s.command("faster")
    s.command("faster")
    assert sim_per_wall_second() == pytest.approx(8.0, abs=DT) and s.hud_state().time_accel == "8x"
    s.command("faster")
    s.frame()
    assert s.speed is None and s.hud_state().time_accel == "max"
    s.command("faster")  # stays at max
    s.command("slower")
    s.frame()
    assert s.hud_state().time_accel == "8x"
    assert s.pacer.lost_s == 0.0
    s.close()


# ------------------------------------------------------------------------------------------------
# Restart, crash, Ctrl-C
# ------------------------------------------------------------------------------------------------


def test_restart_saves_the_flight_and_starts_a_new_one(tmp_path):
    clock = FakeClock()
    s = session(tmp_path, "r.h5", clock=clock, speed="1x")
    s.start()
    drive(s, clock, 2.0)
    s.command("restart", "key R")
    clock.t += 0.2
    s.frame()
    assert len(s.results) == 1 and s.flights == 2 and s.flight.loop.time_s < 0.5
    drive(s, clock, 1.0)
    s.close()
    first, second = s.results
    assert first.path == tmp_path / "r.h5" and second.path == tmp_path / "r-2.h5"
    assert first.reason == "restart" and second.reason == "quit"
    assert info(first.path)["complete"] and info(second.path)["complete"]
    assert info(first.path)["duration_s"] == pytest.approx(2.0, abs=0.05)
    assert first.nav_records["sins_t"].size > 0 and second.nav_records["sins_t"].size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r-2.h5", "r.h5"]
    with open_flight(first.path) as a, open_flight(second.path) as b:
        assert a.attrs["seed"] + 1 == b.attrs["seed"] and a.seeds != b.seeds


def test_a_crash_ends_the_flight_with_its_file_saved(tmp_path):
    crash = tmp_path / "dive.toml"
    crash.write_text("""
name = "dive"
aircraft = "c172p"
duration_s = 120.0
[initial]
lat_deg = 29.0
lon_deg = -95.0
alt_m = 150.0
heading_deg = 321.0
airspeed_m_s = 55.0
[pilot]
kind = "stick"
[pilot.stick]
time_s = [0.0, 1.0]
pitch = [-0.6, -0.6]
throttle = [1.0, 1.0]
""")
    s = session(tmp_path, "crash.h5", scenario=str(crash), input="script:" + str(crash))
    assert s.run() == 3
    res = s.results[0]
    assert res.reason == "ground impact" and res.crashed, res
    d = info(res.path)
    assert d["complete"] and d["end_reason"] == res.reason and d["duration_s"] < 60
    assert res.nav_records["sins_t"].size > 0 and not list(tmp_path.glob("*.npz"))


def _journal_truth_rows(part: Path) -> int:
    """Truth rows the running flight has written to the journal of ``part`` so far (0 before
    it has any): the record headers of its segments, read as :func:`flightnav.app.flightfile.recover` does."""
    from flightnav.app.flightfile import journal as FF

    rows = 0
    for _, seg in FF.journal_segments(part):
        try:
            data = seg.read_bytes()
        except OSError:  # deleted by the writer meanwhile: its rows are in a later segment
            continue
        pos = 0
        while (h := FF.parse_header(data, pos)) is not None:
            kind, start, n, _, nbytes, _ = h
            if kind == FF.ROW_GROUPS.index("truth"):
                rows = max(rows, start + n)
            pos += FF.HEADER_BYTES + nbytes
    return rows


def test_ctrl_c_ends_the_flight_with_its_file_saved(tmp_path):
    out = tmp_path / "int.h5"
    part = out.with_name(out.name + ".part")
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", JSBSIM_DEBUG="0")
    p = subprocess.Popen([sys.executable, "-m", "flightnav.app.cli", "fly", "--no-window", "--no-viewer", "--input", SCRIPT,
                          "--realtime", "-o", str(out)], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True)
    try:
        # Wait for the event, not for wall time: 1 s of flight (200 truth rows at 200 Hz) in the
        # journal, however slowly a loaded machine flies it.
        deadline = time.monotonic() + 120
        while _journal_truth_rows(part) < 200:
            assert p.poll() is None, p.communicate()[1]
            assert time.monotonic() < deadline, "the flight did not reach 1 s in 120 s"
            time.sleep(0.05)
        p.send_signal(signal.SIGINT)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, stderr
    assert f"saved {out}" in stdout and "interrupted" in stdout
    d = info(out)
    assert d["complete"] and d["end_reason"] == "interrupted" and 0.5 < d["duration_s"] < 30
    assert not list(tmp_path.glob("*.npz"))


# ------------------------------------------------------------------------------------------------
# The window (SDL's dummy driver): keys, HUD
# ------------------------------------------------------------------------------------------------


def test_window_keys_and_hud(tmp_path):
    import pygame

    out = tmp_path / "win.h5"
    s = FlySession(FlyOptions(input="keyboard", window=True, viewer=False, output=out, speed="max",
                              background_writer=False), log=lambda m: None, say=lambda m: None)
    real_events = s._events
    seen = {}
    phase = [0]

    def key(k, down=True):
        pygame.event.post(pygame.event.Event(pygame.KEYDOWN if down else pygame.KEYUP, key=k, mod=0))

    def events():  # keys by simulated time (frames at max speed are as long as the machine makes them)
        t = s.flight.loop.time_s
        if phase[0] == 0 and t >= 0.2:
            key(pygame.K_LEFT)  # hold the stick left
            phase[0] = 1
        elif phase[0] == 1 and t >= 0.8:
            key(pygame.K_LEFT, down=False)
            key(pygame.K_g)  # BDII outage
            key(pygame.K_g, down=False)
            key(pygame.K_m)  # mark
            key(pygame.K_m, down=False)
            phase[0] = 2
        elif phase[0] == 2 and t >= 1.5:
            st = s.hud_state()
            seen.update(bdii=st.bdii, marks=st.marks, err=st.sins_error_m, kf=st.sins_bdii_error_m, t=t,
                        accel=st.time_accel, src=st.input_source)
            pygame.image.save(s.window, str(tmp_path / "hud.png"))
            phase[0] = 3
        elif phase[0] == 3:
            key(pygame.K_ESCAPE)
            phase[0] = 4
        real_events()

    s._events = events
    assert s.run() == 0
    assert seen["bdii"] == "outage" and seen["marks"] == 1 and seen["accel"] == "max" and seen["src"] == "keyboard"
    assert seen["err"] is not None and seen["kf"] is not None and seen["t"] > 1.0
    assert (tmp_path / "hud.png").stat().st_size > 10_000
    res = s.results[0]
    assert res.reason == "quit" and res.detail == "key ESCAPE"
    with open_flight(out) as fl:
        kinds = [k for _, k, _ in fl.events]
        roll = fl.read("pilot/controls")[:, 0]
    assert "outage" in kinds and "mark" in kinds and kinds[-1] == "end"
    assert roll.min() < -0.3  # the held key deflected the stick, smoothly (1.5/s, back at 3/s, 25 Hz ticks)
    assert np.max(np.abs(np.diff(roll))) < 0.15
