"""``flightnav replay`` on damaged or hand-written flight files, its warnings, strict summary
JSON and reports moved in whole (issue 9)."""

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from clitools import without_compile_note

import flightnav.app.replay as R
from flightnav.app import consumers as C
from flightnav.app import report as RP
from flightnav.app.report import filterfigures as RF
from flightnav.app.report import style as RS
from flightnav.app.run import SEED_STREAMS, derive_seeds, fly_scenario
from flightnav.app.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """20 s of level flight at 200 Hz (4001 truth rows), saved as a flight file."""
    out = tmp_path_factory.mktemp("replay_input") / "level.h5"
    sc = load_scenario("level").with_overrides(duration_s=20.0)
    path, end, _ = fly_scenario(sc, out, progress=False, background_writer=False)
    assert end[0] == "duration"
    return path


@pytest.fixture
def copy(flight, tmp_path):
    """A writable copy of the flight, edited through h5py by the test."""
    def make(edit):
        p = tmp_path / "edited.h5"
        shutil.copyfile(flight, p)
        with h5py.File(p, "r+") as f:
            edit(f)
        return p
    return make


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "flightnav.app.cli", *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout)


def quick(**kw):
    return R.ReplaySettings(**{"filter": "none", **kw})


# -- NaN and infinity ---------------------------------------------------------------------------

@pytest.mark.parametrize("name, row, col, value, what", [
    ("imu/dv_b", 1234, 1, np.nan, "NaN"),
    ("truth/v_n", 777, 2, np.inf, "infinite"),
    ("truth/h_m", 3999, None, -np.inf, "infinite"),
])
def test_non_finite_rows_are_refused_with_dataset_and_row(copy, name, row, col, value, what, monkeypatch):
    def edit(f):
        if col is None:
            f[name][row] = value
        else:
            f[name][row, col] = value
    p = copy(edit)
    monkeypatch.setattr(R, "BLOCK_ROWS", 1000)  # the bad row lies in a later block: rows counted from the file start
    with pytest.raises(R.ReplayError, match=rf"{name} row {row} is {what}; .*must be finite"):
        R.replay(p, quick(), warn=None)


def test_cli_refuses_a_nan_in_one_line_and_writes_no_summary(copy, tmp_path):
    def edit(f):
        f["imu/dtheta_b"][2000, 0] = np.nan
    p = copy(edit)
    summary = tmp_path / "s.json"
    r = cli("replay", p, "--quiet", "--summary", summary)
    err = without_compile_note(r.stderr)
    assert r.returncode == 2 and "\n" not in err and "Traceback" not in err, r.stderr
    assert "imu/dtheta_b row 2000 is NaN" in err
    assert not summary.exists()


def _strict(text):
    def no(c):
        raise AssertionError(f"non-standard JSON constant {c}")
    return json.loads(text, parse_constant=no)


def test_summary_json_is_strict_and_a_quantity_without_samples_is_null(flight, tmp_path):
    res = R.replay(flight, R.ReplaySettings(), warn=None)
    p = R.write_summary(res, tmp_path / "s.json")
    s = _strict(p.read_text())
    assert math.isfinite(s["sins"]["horizontal_position_error_m"]["rms"])
    assert C.ErrorStat().result() == {"rms": None, "max": None, "final": None}
    assert C.combine([C.ErrorStat(), C.ErrorStat()]) == {"rms": None, "max": None, "final": None}
    # a NaN that slipped through is refused, not written as bare NaN (the old file stays)
    res.summary["sins"]["velocity_error_m_s"]["max"] = float("nan")
    with pytest.raises(R.ReplayError, match=r"sins\.velocity_error_m_s\.max"):
        R.write_summary(res, p)
    assert _strict(p.read_text()) == s


# -- hand-written files ---------------------------------------------------------------------------

def test_missing_seed_streams_are_derived_from_the_master_seed(flight, copy):
    with h5py.File(flight, "r") as f:
        master = int(f.attrs["seed"])
        full = {k: int(v) for k, v in f["seeds"].attrs.items()}

    def edit(f):
        for k in ("gnss", "baro", "initial_errors"):
            del f["seeds"].attrs[k]
    p = copy(edit)
    a = R.replay(flight, quick(), warn=None).summary
    b = R.replay(p, quick(), warn=None).summary
    derived = derive_seeds(master)
    assert b["seeds"] == full == {k: derived[k] for k in SEED_STREAMS}  # as flightnav run derives them
    assert b["sins"] == a["sins"] and b["bdii"] == a["bdii"]
    assert b["settings"]["seed"] == f"flight's own seeds (gnss, baro, initial_errors derived from its master seed {master})"
    assert a["settings"]["seed"] == "flight's own seeds"


def test_time_spacing_must_match_imu_rate(copy):
    p = copy(lambda f: f.attrs.__setitem__("imu_rate_hz", 100.0))  # 200 Hz rows labelled 100 Hz
    with pytest.raises(R.ReplayError, match=r"truth/time_s rows 0 and 1 are 0\.005 s apart, not 1/imu_rate_hz = 0\.01 s "
                                            r"\(the rows' median spacing 0\.005 s is 200 Hz\); "
                                            r"set the root attribute imu_rate_hz"):
        R.replay(p, quick(), warn=None)
    p = copy(lambda f: f["truth/time_s"].__setitem__(slice(3000, None), f["truth/time_s"][3000:] + 0.5))  # a gap
    with pytest.raises(R.ReplayError, match=r"rows 2999 and 3000 are 0\.505 s apart"):
        R.replay(p, quick(), warn=None)
    p = copy(lambda f: f.attrs.__setitem__("imu_rate_hz", 0.0))
    with pytest.raises(R.ReplayError, match="imu_rate_hz is 0.0"):
        R.replay(p, quick(), warn=None)


def test_unreadable_scenario_text_warns_and_the_summary_says_defaults(copy):
    p = copy(lambda f: f.attrs.__setitem__("scenario_toml", "name = [unclosed"))
    said = []
    s = R.replay(p, quick(baro="ideal"), warn=said.append).summary
    assert len(said) == 1 and s["warnings"] == said
    w = said[0]
    assert "scenario_toml cannot be read" in w and "imu paper, gnss paper, initial_errors default" in w
    assert "--imu, --gnss, --initial-errors" in w and "baro" not in w.split("using")[1]  # --baro was given
    assert s["settings"]["sensors_from"] == {"imu": "default", "gnss": "default", "baro": "--baro", "initial_errors": "default"}
    # every sensor named on the command line: nothing to warn about
    said.clear()
    R.replay(p, quick(imu="paper", gnss="paper", baro="ideal", initial_errors="none"), warn=said.append)
    assert said == []


def test_summary_says_which_initial_errors_and_where_from(flight, copy):
    with h5py.File(flight, "r") as f:
        text = f.attrs["scenario_toml"]
    assert "[sensors]" not in text  # level.toml names no sensors
    s = R.replay(flight, quick(), warn=None).summary["settings"]
    assert s["initial_errors"] == "default" and s["sensors_from"]["initial_errors"] == "default"
    p = copy(lambda f: f.attrs.__setitem__("scenario_toml", text + '\n[sensors]\ninitial_errors = "paper"\n'))
    s = R.replay(p, quick(), warn=None).summary["settings"]
    assert s["initial_errors"] == "paper" and s["sensors_from"] == {"imu": "default", "gnss": "default", "baro": "default",
                                                                    "initial_errors": "scenario"}
    s = R.replay(p, quick(initial_errors="none"), warn=None).summary["settings"]
    assert s["initial_errors"] == "none" and s["sensors_from"]["initial_errors"] == "--initial-errors"


def test_outage_past_the_flights_end_warns_and_the_replay_runs(flight):
    said = []
    res = R.replay(flight, R.ReplaySettings(outages=[(5.0, 8.0), (15.0, 30.0), (25.0, 40.0)]), warn=said.append)
    assert said == res.summary["warnings"] and len(said) == 2
    assert said[0].startswith("--outage 15:30 ends after the flight's end (20 s)")
    assert said[1].startswith("--outage 25:40 starts at or after the flight's end (20 s): it removes no fix")
    assert res.summary["settings"]["outages_s"] == [[5.0, 8.0], [15.0, 30.0], [25.0, 40.0]]


def test_a_monte_carlo_with_fixed_initial_errors_says_it_does_not_sample_them(flight):
    """A consistency check must draw the initial errors too: the fixed 'paper' preset gives every run
    the same ones (measured on the paper's first 30 min: 84% of epochs in the NEES band against 99%
    with the random 'default' preset), so a Monte Carlo with it says so; a random preset does not."""
    said = []
    R.replay(flight, R.ReplaySettings(filter="none", runs=2, workers=1, initial_errors="paper"), warn=said.append)
    assert len(said) == 1 and said[0].startswith("--runs 2 with the fixed initial errors 'paper'"), said
    assert "--initial-errors default" in said[0]
    said.clear()
    R.replay(flight, R.ReplaySettings(filter="none", runs=2, workers=1, initial_errors="default"), warn=said.append)
    R.replay(flight, R.ReplaySettings(filter="none", initial_errors="paper"), warn=said.append)  # one run: no Monte Carlo
    assert said == []


def test_cli_outage_warning_is_one_line_on_stderr(flight):
    r = cli("replay", flight, "--quiet", "--filter", "none", "--outage", "30:40")
    assert r.returncode == 0, r.stderr
    assert without_compile_note(r.stderr) == ("flightnav: warning: --outage 30:40 starts at or after the flight's end (20 s): "
                                              "it removes no fix; give a START below 20")


# -- reports moved in whole ---------------------------------------------------------------------------

@pytest.fixture(autouse=True)
def undrawn_figures(monkeypatch):
    """Figures are built but not rendered: each PNG is a unique placeholder (these tests are
    about which files a report leaves where, not about pixels, and stay fast)."""
    count = iter(range(10**9))

    def save(fig, out_dir, name, dpi):
        path = Path(out_dir) / f"{name}.png"
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"\x89PNG placeholder %d" % next(count))
        return path
    for module in (RS, RF):  # the figure modules' one way to write a PNG
        monkeypatch.setattr(module, "save_figure", save)


@pytest.fixture(scope="module")
def results(flight):
    return {"sins-bdii": R.replay(flight, R.ReplaySettings(), warn=None),
            "none": R.replay(flight, R.ReplaySettings(filter="none"), warn=None),
            "other": R.replay(flight, R.ReplaySettings(filter="none", imu="mems"), warn=None)}  # other figures


FILTER_FIGURES = {"fig6_position_error.png", "fig7_velocity_error.png", "attitude_error_sins_bdii.png",
                  "sins_vs_sins_bdii_position.png", "sins_vs_sins_bdii_velocity.png", "gyro_errors.png",
                  "accelerometer_errors.png", "innovations.png"}
SINS_FIGURES = {"fig4_position_error.png", "fig5_velocity_error.png", "height_error.png", "attitude_error.png"}


def test_pure_sins_report_replaces_a_filter_report_whole(results, tmp_path):
    out = tmp_path / "rep"
    R.write_report(results["sins-bdii"], out, "flightnav replay first")
    assert {p.name for p in out.iterdir()} == SINS_FIGURES | FILTER_FIGURES | {"report.md"}
    R.write_report(results["none"], out, "flightnav replay second --filter none")
    assert {p.name for p in out.iterdir()} == SINS_FIGURES | {"report.md"}  # no stale filter figures
    md = (out / "report.md").read_text()
    assert md.startswith("# flightnav replay: pure SINS") and "--filter none" in md and "first" not in md
    assert [p.name for p in tmp_path.iterdir()] == ["rep"]  # no staging directory left


def test_a_report_failing_midway_leaves_the_old_one_intact(results, tmp_path, monkeypatch):
    out = tmp_path / "rep"
    R.write_report(results["other"], out, "flightnav replay old --imu mems")
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def boom(*a, **k):
        raise RuntimeError("disk on fire")
    monkeypatch.setattr(RP, "sins_bdii_figures", boom)  # after the four pure-SINS figures were written
    with pytest.raises(RuntimeError, match="disk on fire"):
        R.write_report(results["sins-bdii"], out, "flightnav replay new")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["rep"]


def test_report_refuses_a_directory_with_other_files(results, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(R.ReplayError, match=r"--report .*mine: is not empty and holds no flightnav report \(e\.g\. notes\.txt\)"):
        R.write_report(results["none"], out, "x")
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    rep = tmp_path / "rep"
    R.write_report(results["none"], rep, "x")
    (rep / "notes.txt").write_text("keep me")
    with pytest.raises(R.ReplayError, match="holds 1 file.* the previous report did not make"):
        R.check_report_dir(rep)


def test_cli_checks_the_report_directory_before_replaying(flight, tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    r = cli("replay", flight, "--quiet", "--report", out)
    err = without_compile_note(r.stderr)
    assert r.returncode == 2 and "\n" not in err and "holds no flightnav report" in err, r.stderr
    assert "replayed" not in r.stdout  # refused up front
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
