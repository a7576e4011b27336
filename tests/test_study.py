"""Parameter studies (``flightnav study STUDY.toml``, app.study).

A tiny study (2 cells x 2 seeds on 120 s of the maneuvering scenario, a 20-s BDII outage) runs
on the local process pool. The reference for its numbers is :func:`app.replay.replay` called
once per row with the same settings and seed (what ``flightnav replay --seed`` gives), and for
the outage columns the replay's own SINS/BDII error series; an interrupted study run again must
give the same table, byte for byte, as an uninterrupted one.
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pyarrow.parquet as pq
import pytest
from clitools import without_compile_note

from flightnav.app import study as ST
from flightnav.app.cli import main
from flightnav.app.consumers import KEYS
from flightnav.app.replay import ReplaySettings, replay
from flightnav.app.report.style import capture_figures

TINY = """
name = "tiny"
seeds_per_cell = 2
first_seed = 5

[[flights]]
scenario = "maneuvers-short"
duration_s = 120.0

[grid]
imu = ["tactical", "mems"]
outage_length_s = [20.0]
outage_start_s = [60.0]

[replay]
initial_errors = "default"
"""
OUTAGE = (60.0, 80.0)


class Stop(Exception):
    pass


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    (d / "tiny.toml").write_text(TINY)
    return d


@pytest.fixture(scope="module")
def full(tiny):
    """The uninterrupted study on the local process pool (it flies the flight into the cache)."""
    study = ST.load_study(tiny / "tiny.toml")
    return ST.run_study(study, tiny / "full", executor="local", workers=2, cache=tiny / "cache")


def test_table_has_one_row_per_run_and_every_column(full, tiny):
    with open(full.csv, newline="") as fh:
        header, *rows = list(csv.reader(fh))
    assert tuple(header) == ST.COLUMNS
    assert [(int(r[0]), int(r[1])) for r in rows] == [(0, 5), (0, 6), (1, 5), (1, 6)]
    assert [r["imu"] for r in full.rows] == ["tactical", "tactical", "mems", "mems"]
    assert all(r["outage_start_s"] == 60.0 and r["outage_length_s"] == 20.0 for r in full.rows)
    assert full.ran == 4 and full.resumed == 0 and not full.failed
    for r in full.rows:  # every figure is there (the flight is long enough for all of them)
        assert all(r[k] is not None and math.isfinite(r[k]) for k in ST.FIGURE_COLUMNS), r
    table = pq.read_table(full.parquet)
    assert table.column_names == list(ST.COLUMNS)
    assert table.to_pylist() == full.rows  # Parquet and CSV hold the same values
    assert {p.name for p in full.figures} == {"outage_drift.png", "outage_sigma.png", "nees_cells.png"}


def test_rows_equal_single_replays(full, tiny):
    flight = tiny / "cache" / "maneuvers-short-120s.h5"
    for row in full.rows:
        res = replay(flight, ReplaySettings(imu=row["imu"], seed=row["seed"], outages=[OUTAGE], initial_errors="default"),
                     warn=None)
        sm = res.summary
        for nav in ("sins", "sins_bdii"):
            for k in KEYS:
                for s in ("rms", "max", "final"):
                    assert row[f"{nav}_{k}_{s}"] == sm[nav][k][s], (nav, k, s)
        assert row["nees_mean"] == sm["sins_bdii"]["nees"]["mean"]
        assert row["bdii_horizontal_position_error_m_rms"] == sm["bdii"]["horizontal_position_error_m"]["rms"]
        # the outage's end: the replay's own SINS/BDII output error there (closed loop: after the
        # feedback the estimation error is the navigation error), from its figure series
        r0 = res.runs[0]
        t = r0.fig_t[-len(r0.fig_sins_bdii.horizontal_m):]
        j = int(np.argmin(np.abs(t - row["outage_end_t_s"])))
        assert abs(t[j] - row["outage_end_t_s"]) < 0.02
        assert OUTAGE[1] - 1.01 <= row["outage_end_t_s"] < OUTAGE[1]
        assert row["outage_end_horizontal_error_m"] == pytest.approx(r0.fig_sins_bdii.horizontal_m[j], rel=2e-3)
        assert row["outage_end_horizontal_error_m"] > row["outage_start_horizontal_error_m"]  # it drifted
        assert row["outage_end_horizontal_sigma_m"] > 0


def test_mems_drifts_more_than_tactical(full):
    end = {imu: np.median([r["outage_end_horizontal_error_m"] for r in full.rows if r["imu"] == imu])
           for imu in ("tactical", "mems")}
    sig = {imu: np.median([r["outage_end_horizontal_sigma_m"] for r in full.rows if r["imu"] == imu])
           for imu in ("tactical", "mems")}
    assert sig["mems"] > sig["tactical"]
    assert end["mems"] > end["tactical"]


def test_interrupted_study_resumes_to_the_same_table(full, tiny):
    study = ST.load_study(tiny / "tiny.toml")
    out = tiny / "interrupted"
    seen = []

    def stop_after_one(row):
        seen.append(row)
        raise Stop

    with pytest.raises(Stop):
        ST.run_study(study, out, executor="local", workers=1, cache=tiny / "cache", on_row=stop_after_one)
    with open(out / "runs.csv", "a") as fh:  # and a row cut by a kill
        fh.write("1,6,maneuvers-short,mem")
    logs = []
    again = ST.run_study(study, out, executor="local", workers=1, cache=tiny / "cache", log=logs.append)
    assert again.resumed == 1 and again.ran == 3
    assert any("resuming from 1 of 4 runs" in m for m in logs)
    assert (out / "runs.csv").read_bytes() == full.csv.read_bytes()
    assert pq.read_table(out / "runs.parquet").equals(pq.read_table(full.parquet))


def test_cli_study_resumes_a_finished_study(full, tiny, capsys):
    code = main(["study", str(tiny / "tiny.toml"), "-o", str(full.csv.parent), "--cache", str(tiny / "cache"), "--quiet"])
    out = capsys.readouterr().out
    assert code == 0
    assert "4 of 4 runs in the table (4 resumed, 0 run now, 0 failed)" in out
    assert "tactical, 20 s outage: horizontal error at its end" in out


def test_changed_study_with_the_same_output_is_refused(full, tiny, capsys):
    changed = tiny / "changed.toml"
    changed.write_text(TINY.replace("seeds_per_cell = 2", "seeds_per_cell = 3"))
    code = main(["study", str(changed), "-o", str(full.csv.parent), "--quiet"])
    err = without_compile_note(capsys.readouterr().err)
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("flightnav: error: ")
    assert "the study file changed" in err and "new -o DIR" in err


@pytest.mark.parametrize("edit, words", [
    (("[grid]", "[grid]\nimus = [\"mems\"]"), ["grid.imus", "unknown key", "did you mean 'imu'"]),
    (("seeds_per_cell = 2", "seeds_per_cell = \"2\""), ["seeds_per_cell", "must be an integer"]),
    (("imu = [\"tactical\", \"mems\"]", "imu = [\"tactical\", 3]"), ["grid.imu[1]", "must be a string"]),
    (("[replay]", "feedback = [\"half\"]\n[replay]"), ["grid.feedback[0]", "'closed', 'open'"]),
    (("outage_start_s = [60.0]", "outage_start_s = [110.0]"), ["ends after the flight"]),
    (("[[flights]]", "[[flights]]\npath = \"x.h5\""), ["flights[0]", "either path"]),
    (("name = \"tiny\"", "name = tiny"), ["line 2", "TOML syntax error"]),
    (("\"tactical\", \"mems\"", "\"tacticl\", \"mems\""), ["grid.imu[0]", "no such preset or file", "tactical"]),
    (("[replay]", "gnss = [\"off\"]\n[replay]"), ["grid.gnss[0]", "needs the receiver"]),
    (("[replay]", "coupling = [\"medium\"]\n[replay]"), ["grid.coupling[0]", "'loose', 'tight'"]),
    (("[replay]", "gnss = [\"paper\"]\ncoupling = [\"tight\"]\n[replay]"),
     ["grid.coupling", "needs pseudoranges", "'paper'", "bds3-constellation"]),
    (("[replay]", "coupling = [\"loose\", \"tight\"]\nfilter_vertical = [\"free\", \"baro\"]\n[replay]"),
     ["grid.filter_vertical", "loosely coupled", "two studies"]),
])
def test_bad_study_file_is_one_line_exit_2(tiny, capsys, edit, words):
    assert edit[0] in TINY
    text = TINY.replace(*edit)
    bad = tiny / "bad.toml"
    bad.write_text(text)
    code = main(["study", str(bad), "-o", str(tiny / "never"), "--quiet"])
    err = without_compile_note(capsys.readouterr().err)
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith(f"flightnav: error: {bad}: "), err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    assert not (tiny / "never").exists()


def test_shipped_outage_study():
    study = ST.load_study("outage-drift")
    assert {c.imu for c in study.cells} == {"navigation", "tactical", "mems"}
    assert sorted({c.outage_length_s for c in study.cells}) == [10.0, 30.0, 60.0, 120.0, 300.0]
    (flight,) = study.flights
    assert flight.scenario == "paper" and all(c.outage[1] <= flight.duration_s for c in study.cells)
    assert min(c.outage_start_s for c in study.cells) >= 300.0  # after the filter's convergence


def test_drift_figure_draws_the_table_medians(full, tmp_path):
    from flightnav.app.studyfigures import plot_outage_drift

    with capture_figures() as figs:
        plot_outage_drift(full.rows, tmp_path)
    ((_, fig),) = figs
    lines = {ln.get_label().split(" ")[0]: ln for ln in fig.axes[0].get_lines()}
    for imu in ("tactical", "mems"):
        med = np.median([r["outage_end_horizontal_error_m"] for r in full.rows if r["imu"] == imu])
        assert list(lines[imu].get_xdata()) == [20.0] and lines[imu].get_ydata()[0] == med


def test_study_on_a_dask_cluster_gives_the_same_table(full, tiny):
    """The same study on a 2-worker LocalCluster (the dask:// executor's class) gives the same table."""
    distributed = pytest.importorskip("distributed")
    import logging

    from flightnav.app.executors import DaskExecutor

    study = ST.load_study(tiny / "tiny.toml")
    with distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=None,
                                  silence_logs=logging.ERROR) as c, distributed.Client(c, set_as_default=False) as client:
        ex = DaskExecutor(client, "dask://local")
        out = ST.run_study(study, tiny / "dask", executor=ex, cache=tiny / "cache", figures=False)
    assert out.ran == 4
    assert out.csv.read_bytes() == full.csv.read_bytes()


def test_a_table_from_before_the_coupling_axis_resumes(full, tiny):
    """A table written before ``coupling`` and ``filter_vertical`` were columns (same study, same
    digest: the new axes at their defaults do not enter it) is migrated and resumed, not refused."""
    study = ST.load_study(tiny / "tiny.toml")
    assert all("coupling" not in c and "filter_vertical" not in c for c in study.normalized()["cells"])
    out = tiny / "older"
    out.mkdir()
    (out / ST.STUDY_NAME).write_bytes((full.csv.parent / ST.STUDY_NAME).read_bytes())
    with open(full.csv, newline="") as fh:
        header, *rows = list(csv.reader(fh))
    drop = [header.index("coupling"), header.index("filter_vertical")]
    assert all(r[drop[0]] == "loose" and r[drop[1]] == "free" for r in rows)
    with open(out / ST.CSV_NAME, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        for r in [header, *rows[:3]]:  # three of the four runs, in the older layout
            w.writerow([v for i, v in enumerate(r) if i not in drop])
    again = ST.run_study(study, out, executor="local", workers=1, cache=tiny / "cache")
    assert again.resumed == 3 and again.ran == 1
    assert (out / ST.CSV_NAME).read_bytes() == full.csv.read_bytes()


def test_coupling_axis_runs_the_tight_filter(full, tiny):
    """``grid.coupling = ["loose", "tight"]`` with a constellation receiver: each row is the
    replay with that coupling (``flightnav replay --coupling``), and the two differ."""
    text = TINY.replace('imu = ["tactical", "mems"]', 'imu = ["tactical"]\ngnss = ["bds3-constellation"]\n'
                        'coupling = ["loose", "tight"]').replace("seeds_per_cell = 2", "seeds_per_cell = 1")
    (tiny / "coupled.toml").write_text(text)
    study = ST.load_study(tiny / "coupled.toml")
    assert [c.coupling for c in study.cells] == ["loose", "tight"] and "tight coupling" in study.cells[1].label()
    res = ST.run_study(study, tiny / "coupled", executor="local", workers=2, cache=tiny / "cache")
    assert not res.failed, res.failed
    assert [r["coupling"] for r in res.rows] == ["loose", "tight"]
    flight = tiny / "cache" / "maneuvers-short-120s.h5"
    for row in res.rows:
        sm = replay(flight, ReplaySettings(imu="tactical", gnss="bds3-constellation", seed=row["seed"], outages=[OUTAGE],
                                           initial_errors="default", coupling=row["coupling"]), warn=None).summary
        assert sm["settings"]["coupling"] == row["coupling"]
        assert row["sins_bdii_horizontal_position_error_m_rms"] == sm["sins_bdii"]["horizontal_position_error_m"]["rms"]
        assert row["nees_mean"] == sm["sins_bdii"]["nees"]["mean"]
        assert row["outage_end_horizontal_sigma_m"] > 0 and OUTAGE[1] - 1.01 <= row["outage_end_t_s"] < OUTAGE[1]
    loose, tight = res.rows
    assert loose["sins_bdii_horizontal_position_error_m_rms"] != tight["sins_bdii_horizontal_position_error_m_rms"]
    labels = {p.name for p in res.figures}
    assert "outage_drift.png" in labels
