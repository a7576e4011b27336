"""The flightnav command line, end to end, as a user runs it."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from clitools import without_compile_note

FLIGHTNAV = [sys.executable, "-m", "flightnav.app.cli"]
ROOT = Path(__file__).resolve().parents[1]


def run(*args, cwd=None, timeout=300):
    return subprocess.run(FLIGHTNAV + list(map(str, args)), capture_output=True, text=True, cwd=cwd or ROOT, timeout=timeout)


def one_line_error(p):
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    err = without_compile_note(p.stderr)
    assert err and "\n" not in err and "Traceback" not in err, err
    return err


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    d = tmp_path_factory.mktemp("flights")
    a, b, c = d / "a.h5", d / "b.h5", d / "c.h5"
    for path, seed in ((a, 5), (b, 5), (c, 6)):
        p = run("run", "paper", "--duration", "40", "--seed", seed, "-o", path, "--quiet")
        assert p.returncode == 0, p.stderr
        assert str(path) in p.stdout and "40.0 s flown" in p.stdout
    return a, b, c


def _datasets(path):
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
    return out


def test_same_scenario_and_seed_give_identical_arrays(flights):
    a, b, c = flights
    da, db, dc = _datasets(a), _datasets(b), _datasets(c)
    assert set(da) == set(db)
    for name in da:
        assert np.array_equal(da[name], db[name]), name
    # another seed: another pilot (tremor), so other controls and another trajectory
    assert not np.array_equal(da["pilot/controls"], dc["pilot/controls"])
    assert not np.array_equal(da["truth/lat_rad"], dc["truth/lat_rad"])


def test_info_json(flights):
    a, _, _ = flights
    p = run("info", a, "--json")
    assert p.returncode == 0, p.stderr
    d = json.loads(p.stdout)
    for key in ("format_version", "aircraft", "duration_s", "sim_rate_hz", "imu_rate_hz", "samples", "end_reason", "start"):
        assert key in d
    assert d["format_version"] == 1 and d["aircraft"] == "c172p" and d["end_reason"] == "duration"
    assert d["duration_s"] == pytest.approx(40.0) and d["samples"] == 40 * 200 + 1
    assert d["start"]["lat_deg"] == pytest.approx(29.0) and d["start"]["heading_deg"] == pytest.approx(321.0)
    for key in ("lat_deg", "lon_deg", "alt_m", "heading_deg", "airspeed_m_s"):
        assert key in d["start"]
    p = run("info", a)
    assert p.returncode == 0 and "c172p" in p.stdout


def test_flight_file_holds_what_it_should(flights):
    a, _, _ = flights
    with h5py.File(a, "r") as f:
        n = f["truth/time_s"].shape[0]
        assert f["imu/dtheta_b"].shape == (n - 1, 3) and f["truth/q_nb"].shape == (n, 4)
        assert f["pilot/controls"].shape[0] >= (n - 1)
        # the scenario file verbatim; the command line's --seed is the seed attribute
        assert f.attrs["scenario_toml"] == (ROOT / "assets/scenarios/paper.toml").read_text(encoding="utf-8")
        assert f.attrs["scenario_name"] == "paper" and int(f.attrs["seed"]) == 5
        kinds = [k.decode() if isinstance(k, bytes) else k for k in f["events/kind"][()]]
        assert "maneuver" in kinds and kinds[-1] == "end"
        for name in ("truth/v_n", "truth/f_b", "imu/dv_b", "pilot/controls"):
            assert "unit" in f[name].attrs and "frame" in f[name].attrs


def test_bad_scenarios_and_flags(tmp_path):
    err = one_line_error(run("run", "no-such-scenario", "-o", tmp_path / "x.h5"))
    assert "no-such-scenario" in err
    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "assets/scenarios/level.toml").read_text().replace("lat_deg = 29.0", "lat_deg = 95.0"))
    err = one_line_error(run("run", bad, "-o", tmp_path / "x.h5"))
    assert "initial.lat_deg" in err
    bad.write_text((ROOT / "assets/scenarios/level.toml").read_text() + "\nwind_kts = 3\n")
    err = one_line_error(run("run", bad, "-o", tmp_path / "x.h5"))
    assert "wind_kts" in err
    err = one_line_error(run("run", "level", "--duration", "-3"))
    assert "duration" in err
    assert not list(tmp_path.glob("*.h5*"))  # nothing half-written was left


def test_refuses_to_overwrite(flights):
    a, _, _ = flights
    err = one_line_error(run("run", "level", "--duration", "1", "-o", a))
    assert "exists" in err


def test_bad_files(tmp_path, flights):
    err = one_line_error(run("info", tmp_path / "missing.h5"))
    assert "missing.h5" in err
    text = tmp_path / "text.h5"
    text.write_text("not a flight\n")
    one_line_error(run("info", text))
    cut = tmp_path / "cut.h5"
    data = flights[0].read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    one_line_error(run("info", cut))
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.arange(3)
    err = one_line_error(run("info", foreign))
    assert "flightnav" in err


KILLER = r"""
import sys
from pathlib import Path
from flightnav.app.scenario import load_scenario
from flightnav.app.run import fly_scenario
sc = load_scenario("level")
def progress(loop):
    print(f"t={loop.released_duration_s:.3f}", flush=True)
import flightnav.app.run as R
R.ProgressBar.__call__ = lambda self, loop: progress(loop)
fly_scenario(sc, Path(sys.argv[1]), progress=True)
"""


@pytest.mark.parametrize("group", [False, True], ids=["main-process", "process-group"])
def test_sigkill_mid_flight_is_recovered(tmp_path, group):
    out = tmp_path / "killed.h5"
    proc = subprocess.Popen([sys.executable, "-c", KILLER, str(out)], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                            start_new_session=True)
    t_last = 0.0
    for line in proc.stdout:
        t_last = float(line.strip()[2:])
        if t_last >= 60.0:
            break
    if group:
        os.killpg(proc.pid, signal.SIGKILL)
    else:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    part = Path(str(out) + ".part")
    deadline = time.monotonic() + 120
    while group is False:  # the writer process drains and exits, letting go of the lock (an event, waited for)
        err = one_line_error(run("info", part))
        if "still being written" not in err:
            break
        assert time.monotonic() < deadline, "the writer process outlived its killed parent by 120 s"
        time.sleep(0.1)
    assert part.exists() and not out.exists()
    err = one_line_error(run("info", part))
    assert "recover" in err
    p = run("recover", part)
    assert p.returncode == 0, p.stderr
    d = json.loads(run("info", out, "--json").stdout)
    assert d["end_reason"] == "killed" and not d["complete"]
    # at most the last 2 seconds of flight before the kill are lost
    assert d["duration_s"] >= t_last - 2.0, (d["duration_s"], t_last)
    with h5py.File(out, "r") as f:
        n = f["truth/time_s"].shape[0]
        assert f["imu/dv_b"].shape[0] == n - 1
        assert np.all(np.diff(f["truth/time_s"][()]) > 0)


# --------------------------------------------------------------------------- issue 9: bad input


def _main(capsys, *args):
    """``flightnav ARGS`` in this process: (exit status, stdout, stderr)."""
    from flightnav.app import cli

    try:
        code = cli.main([str(a) for a in args])
    except SystemExit as e:  # argparse errors
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


def test_an_unknown_option_points_to_the_subcommands_help(capsys):
    code, _, err = _main(capsys, "replay", "x.h5", "--foo")
    assert code == 2 and "--foo" in err and "see 'flightnav replay --help'" in err, err
    code, _, err = _main(capsys, "info", "x.h5", "extra")
    assert code == 2 and "see 'flightnav info --help'" in err, err
    code, _, err = _main(capsys, "--foo")
    assert code == 2 and "see 'flightnav --help'" in err, err


def test_seeds_are_int64(capsys, tmp_path):
    from flightnav.app.cli import build_parser

    assert build_parser().parse_args(["run", "level", "--seed", str(2**63 - 1)]).seed == 2**63 - 1
    for command in (["run", "level"], ["fly"], ["replay", "x.h5"]):
        code, _, err = _main(capsys, *command, "--seed", 2**63)
        assert code == 2 and "--seed" in err and "2**63 - 1" in err and "\n" not in err.strip(), err
    bad = tmp_path / "big-seed.toml"
    bad.write_text(f"seed = {2**64}\n" + (ROOT / "assets/scenarios/level.toml").read_text().replace("seed = ", "# seed = "))
    err = one_line_error(run("run", bad, "-o", tmp_path / "x.h5"))
    assert "seed" in err and str(2**63 - 1) in err
    assert not list(tmp_path.glob("*.h5*"))


def test_files_that_are_not_utf8_are_one_line(tmp_path, flights):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes('name = "caf\u00e9"\n'.encode("latin-1"))
    for args in (["run", bad, "-o", tmp_path / "x.h5"], ["replay", flights[0], "--imu", bad, "--quiet"]):
        err = one_line_error(run(*args))
        assert str(bad) in err and "UTF-8" in err, err
    from flightnav.app.live.controls import ControlsError, load_controls

    with pytest.raises(ControlsError, match="must be UTF-8") as e:
        load_controls(bad)
    assert str(bad) in str(e.value) and "\n" not in str(e.value)


def test_summary_and_report_paths_are_checked_before_replaying(capsys, tmp_path, flights):
    plain = tmp_path / "plain"
    plain.write_text("a file, not a folder\n")
    (tmp_path / "dir.json").mkdir()
    cases = [("--summary", "/proc/flightnav-x.json"), ("--summary", plain / "s.json"), ("--summary", tmp_path / "dir.json"),
             ("--report", "/proc/flightnav-report"), ("--report", plain / "report"), ("--report", plain)]
    for flag, path in cases:
        code, out, err = _main(capsys, "replay", flights[0], "--quiet", flag, path)
        assert code == 2 and flag in err and "\n" not in err.strip() and "Traceback" not in err, (flag, path, err)
        assert "replayed" not in out, (flag, path)  # refused before the replay ran
    assert plain.read_text() == "a file, not a folder\n"


def test_a_closed_stdout_ends_quietly(flights):
    proc = subprocess.Popen(FLIGHTNAV + ["info", str(flights[0])], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader goes away before anything is written (`| head -0`)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 1, err
    assert "Traceback" not in err and "BrokenPipe" not in err, err


def test_the_end_line_says_where_the_duration_came_from(tmp_path):
    p = run("run", "level", "--duration", "2", "-o", tmp_path / "a.h5", "--quiet")
    assert p.returncode == 0, p.stderr
    assert "flew 2 s (--duration 2)" in p.stdout and "scenario's" not in p.stdout, p.stdout
    short = tmp_path / "short.toml"
    short.write_text((ROOT / "assets/scenarios/level.toml").read_text().replace("duration_s = 600.0", "duration_s = 1.0"))
    p = run("run", short, "-o", tmp_path / "b.h5", "--quiet")
    assert p.returncode == 0, p.stderr
    assert "flew the scenario's 1 s" in p.stdout, p.stdout


def test_a_duration_shorter_than_one_sins_update_is_refused_before_flying(tmp_path):
    err = one_line_error(run("run", "level", "--duration", "0.005", "-o", tmp_path / "a.h5"))
    assert "--duration 0.005" in err and "SINS update" in err and "0.01" in err
    env = dict(os.environ, SDL_VIDEODRIVER="dummy")
    p = subprocess.run(FLIGHTNAV + ["fly", "--no-window", "--no-viewer", "--input", "script:assets/scenarios/level.toml",
                                    "--duration", "0.005", "-o", str(tmp_path / "b.h5")],
                       capture_output=True, text=True, cwd=ROOT, env=env, timeout=300)
    err = one_line_error(p)
    assert "SINS update" in err
    assert not list(tmp_path.glob("*.h5*"))  # (one update, 0.01 s, is allowed: tests/test_scenario.py)


def test_eta_comes_from_recent_progress():
    """The bar (tqdm) measures from its first update and smooths over recent progress: a slow
    first block (compiling) does not spoil the ETA, and a change of pace shows within seconds."""
    import io

    from flightnav.app.progress import ProgressBar

    clock = [0.0]
    out = io.StringIO()  # not a terminal: a line every 10 %
    bar = ProgressBar(6000.0, what="replay", stream=out, clock=lambda: clock[0])
    assert bar.eta_s() is None
    clock[0] = 50.0
    bar.update(1.0)  # the first block took 50 s (compiling): not a rate
    assert bar.eta_s() is None
    done = 1.0
    for _ in range(300):  # then 100 s of flight per wall second, for 30 s
        clock[0] += 0.1
        done += 10.0
        bar.update(done)
    assert bar.eta_s() == pytest.approx((6000.0 - done) / 100.0, rel=1e-6)
    for _ in range(400):  # the pace halves: after 40 s of it the ETA follows the new rate, not the average
        clock[0] += 0.1
        done += 5.0
        bar.update(done)
    assert bar.eta_s() == pytest.approx((6000.0 - done) / 50.0, rel=0.02)
    bar.update(6000.0)
    bar.done()
    lines = out.getvalue().splitlines()
    assert 5 <= len(lines) <= 11 and all(line.startswith("replay ") and "s of flight" in line for line in lines), lines
    assert "6000/6000 s of flight" in lines[-1] and "x real time" in lines[-1]
    quiet = io.StringIO()
    off = ProgressBar(100.0, stream=quiet, enabled=False)
    for s in range(101):
        off.update(float(s))
    off.done()
    assert quiet.getvalue() == ""


def test_a_bar_off_a_terminal_ends_on_its_last_tenth():
    """Half-second blocks of a 20 s flight step the bar by 2.5 %: a line for each tenth
    reached, the flight's end (100 %) included."""
    import io

    from flightnav.app.progress import ProgressBar

    clock = [0.0]
    out = io.StringIO()
    bar = ProgressBar(20.0, stream=out, clock=lambda: clock[0])
    for k in range(1, 41):
        clock[0] += 0.01
        bar.update(0.5 * k)
    bar.done()
    lines = out.getvalue().splitlines()
    assert "20/20 s of flight" in lines[-1], lines
    assert len(lines) == 11  # 5 %, then 10 %, 20 % ... 100 %
