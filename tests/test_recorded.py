"""Replays of measured flights (format version 2): recorded sensors in, nothing simulated.

The measured logs are made from simulated flights (tests/measuredgen.py: the replay's own sensor
stage, the truth as the reference), so every figure has a known truth to be checked against.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from clitools import without_compile_note
from measuredgen import decimate, jitter_and_drop, measured_log

from flightnav.app.cli import main
from flightnav.app.flightfile import MeasuredLog, info, open_flight, write_measured
from flightnav.app.replay import ReplaySettings, replay


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    from flying import fly_file

    return fly_file(tmp_path_factory, "maneuvers-short", 400)


@pytest.fixture(scope="module")
def log3(flight):
    return measured_log(flight, seed=3)


def _main(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, without_compile_note(err)


def _hrms(result, name="sins_bdii"):
    return result.summary[name]["horizontal_position_error_m"]["rms"]


def test_a_measured_copy_replays_exactly_as_the_simulated_flight(flight, log3, tmp_path):
    """The same measurements (seed 3), the same initial errors drawn on the reference start: the
    measured flight's replay (no sensor stage) gives the direct replay's numbers, with the NEES of
    the 9 navigation states."""
    p = write_measured(tmp_path / "m.h5", log3)
    st = ReplaySettings(initial_errors="default", seed=3, vertical="height-aid")
    direct = replay(flight, st, warn=None)
    meas = replay(p, ReplaySettings(imu="paper", initial_errors="default", seed=3, vertical="height-aid"), warn=None)
    for name in ("sins", "sins_bdii"):
        for q in ("horizontal_position_error_m", "velocity_error_m_s", "attitude_error_deg"):
            a, b = direct.summary[name][q]["rms"], meas.summary[name][q]["rms"]
            assert b == pytest.approx(a, rel=1e-6), (name, q)
    nees = meas.summary["sins_bdii"]["nees"]
    assert nees["dof"] == 9 and direct.summary["sins_bdii"]["nees"]["dof"] == 15
    rec = meas.summary["record"]
    assert rec["imu_kind"] == "measured" and rec["reference"] == "truth (simulation)"
    assert rec["imu_timing"]["gaps"] == 0 and not rec["imu_timing"]["resampled"]
    assert "seed" not in meas.summary["seeds"]  # (no stream was drawn)


def test_a_reference_that_covers_only_part_of_the_record(log3, tmp_path):
    """Errors are taken where the reference has samples, and only there."""
    r = log3.reference
    cut = r.t_s <= 200.0
    short = MeasuredLog(log3.imu, log3.gnss, reference=type(r)(r.t_s[cut], r.lat_rad[cut], r.lon_rad[cut], r.h_m[cut],
                                                                 r.v_n[cut], r.q_nb[cut], "first half"), source_format="test")
    full = replay(write_measured(tmp_path / "full.h5", log3), ReplaySettings(imu="paper", vertical="height-aid"), warn=None)
    half = replay(write_measured(tmp_path / "half.h5", short), ReplaySettings(imu="paper", vertical="free"), warn=None)
    assert half.summary["duration_s"] == full.summary["duration_s"]  # the whole record is navigated
    n_half = half.runs[0].stats["sins_bdii"]["horizontal_position_error_m"].count
    n_full = full.runs[0].stats["sins_bdii"]["horizontal_position_error_m"].count
    assert n_half == pytest.approx(n_full / 2, rel=0.01)
    assert np.isfinite(_hrms(half))
    assert half.summary["sins_bdii"]["nees"]["mean"] is not None


def test_info_names_what_a_measured_flight_holds(log3, tmp_path, capsys):
    p = write_measured(tmp_path / "m.h5", log3)
    d = info(p)
    assert d["format_version"] == 2 and d["imu_kind"] == "measured"
    assert d["gnss_fixes"] == len(log3.gnss.t_s) and d["reference"] == "truth (simulation)"
    code, out, err = _main(capsys, "info", p)
    assert code == 0 and "format 2" in out, (out, err)
    with open_flight(p) as fl:
        assert fl.measured and fl.has("gnss") and not fl.has("truth")
        assert fl.attrs["source_time_origin_s"] == pytest.approx(log3.imu.t_s[0] - 1.0 / log3.imu.rate_hz)


@pytest.mark.parametrize("case, words", [
    ("no imu model", ["without an IMU noise model", "--imu"]),
    ("runs", ["--runs 2", "--runs 1"]),
    ("no sigmas", ["no position sigma", "--gnss"]),
    ("nothing to start from", ["neither a reference nor GNSS fixes"]),
])
def test_replays_a_measured_flight_cannot_do_say_so_in_one_line(log3, tmp_path, capsys, case, words):
    g = log3.gnss
    log, extra = log3, ["--imu", "paper"]
    if case == "no imu model":
        extra = []
    elif case == "runs":
        extra += ["--runs", "2"]
    elif case == "no sigmas":
        log = MeasuredLog(log3.imu, type(g)(g.t_s, g.lat_rad, g.lon_rad, g.h_m, g.v_n), reference=log3.reference)
    elif case == "nothing to start from":
        log = MeasuredLog(log3.imu, None, reference=None)
        extra += ["--filter", "none"]
    p = write_measured(tmp_path / "m.h5", log)
    code, out, err = _main(capsys, "replay", p, "--quiet", *extra)
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)


def test_without_a_reference_the_summary_and_report_show_the_filters_own_view(flight, log3, tmp_path, capsys):
    """No reference: a coarse alignment starts the navigation; the summary has the innovations,
    a consistent NIS and the filter's sigmas instead of errors; the report draws them. The
    solution, checked against the truth the test still has, is the filter's usual few metres."""
    p = write_measured(tmp_path / "noref.h5", MeasuredLog(log3.imu, log3.gnss, reference=None, source_format="test"))
    code, out, err = _main(capsys, "replay", p, "--imu", "paper", "--quiet", "--summary", tmp_path / "s.json",
                           "--report", tmp_path / "rep")
    assert code == 0, err
    s = json.loads((tmp_path / "s.json").read_text())
    assert s["sins_bdii"]["horizontal_position_error_m"]["rms"] is None
    inn = s["sins_bdii"]["innovations"]
    assert inn["fixes_used"] > 300 and 4.0 < inn["nis"]["mean"] < 8.0 and inn["nis"]["fraction_in_95_band"] > 0.85
    assert all(0.5 < v < 1.5 for v in inn["normalized_rms"])
    assert s["record"]["start"].startswith("coarse alignment")
    assert "NIS mean" in out
    for name in ("innovations.png", "nis.png", "filter_sigma.png", "report.md"):
        assert (tmp_path / "rep" / name).is_file(), name
    # against the truth the test knows: the filter's solution after convergence
    res = replay(p, ReplaySettings(imu="paper"), warn=None)
    sol = res.runs[0].solutions["sins_bdii"]
    with open_flight(flight) as fl:
        t = fl["truth/time_s"]
        lat, lon = fl["truth/lat_rad"], fl["truth/lon_rad"]
    late = sol.t > 200.0
    dn = (sol.pos[late, 0] - np.interp(sol.t[late], t, lat)) * 6.37e6
    de = (sol.pos[late, 1] - np.interp(sol.t[late], t, lon)) * 6.37e6 * np.cos(lat[0])
    assert np.sqrt(np.mean(dn**2 + de**2)) < 15.0


@pytest.mark.parametrize("jitter_s, drop, with_dt", [(0.002, 0.01, True), (0.0, 0.01, False), (0.002, 0.0, False)])
def test_irregular_timing_replays_without_a_jump_in_error(log3, tmp_path, jitter_s, drop, with_dt):
    """Dropped IMU rows (1%) and sampling jitter (+-2 ms; each increment the integral over its own
    real interval): the replay integrates the real intervals, bridges the dropped rows and reports
    the gaps. Against the regular record the errors differ only by the lost rows' noise: no jump
    (one lost increment at 100 Hz would be a 0.1 m/s velocity step), the same filter accuracy.
    With both jitter and drops the log must record each row's interval (PX4 does: ``dt_s``)."""
    log = decimate(log3, 2)  # 100 Hz, exactly (increments are integrals: they add)
    regular = replay(write_measured(tmp_path / "reg.h5", log), ReplaySettings(imu="paper", vertical="height-aid"), warn=None)
    irr, dropped = jitter_and_drop(log, jitter_s, drop, np.random.default_rng(5), with_dt=with_dt)
    res = replay(write_measured(tmp_path / "irr.h5", irr), ReplaySettings(imu="paper", vertical="height-aid"), warn=None)
    timing = res.summary["record"]["imu_timing"]
    assert timing["resampled"] and abs(timing["grid_samples"] - regular.summary["record"]["imu_timing"]["grid_samples"]) <= 1
    assert 0.9 * dropped <= timing["gaps"] <= dropped  # (two neighbours dropped make one gap)
    if jitter_s:
        assert 0.5 * jitter_s < timing["jitter_rms_s"] < jitter_s  # uniform +-2 ms: intervals' std 1.63 ms
    a, b = regular.runs[0], res.runs[0]
    for name in ("fig_sins", "fig_sins_bdii"):
        ea, eb = getattr(a, name), getattr(b, name)
        k = min(len(ea.horizontal_m), len(eb.horizontal_m))
        d = eb.d_enu_m[:k, :2] - ea.d_enu_m[:k, :2]
        assert np.abs(np.diff(d, axis=0)).max() < 0.05, name  # metres per second of flight
        assert np.abs(eb.dv_enu_m_s[:k] - ea.dv_enu_m_s[:k]).max() < 0.05, name
    assert _hrms(res) == pytest.approx(_hrms(regular), rel=0.05)


def _cli(capsys, *args):
    code, out, err = _main(capsys, *args)
    assert code == 0, err
    return out


@pytest.mark.parametrize("fmt", ["kf-gins", "csv"])
def test_export_import_replays_as_the_direct_replay(flight, tmp_path, capsys, fmt):
    """A simulated flight exported with paper-grade errors (seed i), imported back and replayed
    with the same initial errors gives the direct replay's accuracy: the text files hold the
    measurements to their print precision, so the numbers agree far inside the 10% the issue
    asks over seeds (bench/interop_roundtrip.py measures 10 seeds on an hour of the paper flight)."""
    for seed in (1, 2):
        ex = tmp_path / f"{fmt}-{seed}"
        _cli(capsys, "export", fmt, flight, "-o", ex, "--seed", seed, *(["--gnss-velocity"] if fmt == "kf-gins" else []))
        m = tmp_path / f"{fmt}-{seed}.h5"
        src = [ex / "kf-gins.yaml", "--config", ex / "kf-gins.yaml"] if fmt == "kf-gins" else [ex]
        _cli(capsys, "import", fmt, *src, "-o", m)
        st = dict(initial_errors="default", seed=seed, vertical="height-aid")
        direct = replay(flight, ReplaySettings(**st), warn=None)
        imported = replay(m, ReplaySettings(imu=None if fmt == "kf-gins" else "paper", **st), warn=None)
        assert _hrms(imported) == pytest.approx(_hrms(direct), rel=0.01), (fmt, seed)
        nees = imported.summary["sins_bdii"]["nees"]
        assert nees["dof"] == 9 and 0.3 * 9 < nees["mean"] < 2.0 * 9


def test_a_measured_flight_exports_as_recorded_and_imports_back(log3, tmp_path, capsys):
    """Measured flight -> kf-gins text -> measured flight: the same increments, fixes and reference
    (to text precision), in the flight's own GPS time."""
    from flightnav.app.flightfile import ImuRecord

    log = MeasuredLog(ImuRecord(400000.0 + log3.imu.t_s, log3.imu.dtheta_b, log3.imu.dv_b, log3.imu.rate_hz),
                      type(log3.gnss)(400000.0 + log3.gnss.t_s, *(getattr(log3.gnss, k) for k in
                                                                  ("lat_rad", "lon_rad", "h_m", "v_n", "sigma_pos_n", "sigma_vel_n"))),
                      reference=type(log3.reference)(400000.0 + log3.reference.t_s, *(getattr(log3.reference, k) for k in
                                                     ("lat_rad", "lon_rad", "h_m", "v_n", "q_nb", "label"))),
                      source_format="test", time_system="GPS seconds of week", gps_week=2400)
    a = write_measured(tmp_path / "a.h5", log)
    _cli(capsys, "export", "kf-gins", a, "-o", tmp_path / "kg", "--imu", "paper", "--gnss-velocity")
    assert (tmp_path / "kg" / "imu.txt").read_text().split()[0].startswith("40000")  # its own seconds of week
    _cli(capsys, "import", "kf-gins", tmp_path / "kg", "-o", tmp_path / "b.h5")
    with open_flight(a) as fa, open_flight(tmp_path / "b.h5") as fb:
        n = min(fa.shape("imu/time_s")[0], fb.shape("imu/time_s")[0])
        assert n >= fa.shape("imu/time_s")[0] - 2
        for k in ("dtheta_b", "dv_b"):
            x, y = fa.read(f"imu/{k}", 0, n), fb.read(f"imu/{k}", 0, n)
            assert np.allclose(y, x, rtol=1e-11, atol=1e-18), k
        assert np.allclose(fb["gnss/lat_rad"], fa["gnss/lat_rad"], atol=1e-12)
        assert fb.attrs["gps_week"] == 2400
        assert fb.attrs["source_time_origin_s"] == pytest.approx(fa.attrs["source_time_origin_s"], abs=1e-6)
