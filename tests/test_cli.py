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

FLIGHTNAV = [sys.executable, "-m", "app.cli"]
ROOT = Path(__file__).resolve().parents[1]


def run(*args, cwd=None, timeout=300):
    return subprocess.run(FLIGHTNAV + list(map(str, args)), capture_output=True, text=True, cwd=cwd or ROOT, timeout=timeout)


def one_line_error(p):
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    err = p.stderr.strip()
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
        assert f.attrs["scenario_toml"].startswith("#") or "maneuvers" in f.attrs["scenario_toml"]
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
from app.scenario import load_scenario
from app.run import fly_scenario
sc = load_scenario("level")
def progress(loop):
    print(f"t={loop.released_duration_s:.3f}", flush=True)
import app.run as R
R.Progress.__call__ = lambda self, loop: progress(loop)
fly_scenario(sc, Path(sys.argv[1]), progress=True)
"""


@pytest.mark.parametrize("group", [False, True], ids=["main-process", "process-group"])
def test_sigkill_mid_flight_is_recovered(tmp_path, group):
    out = tmp_path / "killed.h5"
    proc = subprocess.Popen([sys.executable, "-c", KILLER, str(out)], cwd=ROOT, stdout=subprocess.PIPE, text=True, start_new_session=True)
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
    deadline = time.monotonic() + 20
    while group is False and time.monotonic() < deadline:  # the writer process drains and exits
        r = subprocess.run(["pgrep", "-f", str(part)], capture_output=True)
        if r.returncode != 0:
            break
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
