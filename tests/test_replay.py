"""Replays of saved flights through the pure SINS (``flightnav replay``)."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from clitools import without_compile_note

import flightnav.app.replay as R
from flightnav.app.run import fly_scenario
from flightnav.app.scenario import load_scenario
from flightnav.nav import metrics

ROOT = Path(__file__).resolve().parents[1]
ARCSEC_DEG = 1.0 / 3600.0


@pytest.fixture(scope="module")
def maneuvering(tmp_path_factory):
    """The 10-minute maneuvering flight (every maneuver type), saved as a flight file."""
    out = tmp_path_factory.mktemp("replay") / "maneuvers.h5"
    path, end, _ = fly_scenario(load_scenario("maneuvers-short"), out, progress=False, background_writer=False)
    assert end[0] == "duration"
    return path


def cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "flightnav.app.cli", *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          timeout=timeout)


def test_error_free_sensors_reproduce_the_truth(maneuvering):
    """Issue 3: ideal sensors, no initial error -> < 0.1 m horizontal and < 1 arcsec attitude."""
    for vertical in ("height-aid", "baro"):
        res = R.replay(maneuvering, R.ReplaySettings(imu="ideal", baro="ideal", initial_errors="none", vertical=vertical,
                                                     filter="none"))
        s = res.summary["sins"]
        assert res.summary["duration_s"] == pytest.approx(600.0, abs=0.01)
        assert s["horizontal_position_error_m"]["max"] < 0.1, (vertical, s)
        assert s["attitude_error_deg"]["max"] < 1.0 * ARCSEC_DEG, (vertical, s)
        # the baro loop follows a sampled-and-held altimeter (its rate), which costs mm/s
        assert s["velocity_error_m_s"]["max"] < (1e-6 if vertical == "height-aid" else 1e-2), (vertical, s)
        if vertical == "height-aid":  # the exact-inversion IMU does far better than the bar
            assert s["horizontal_position_error_m"]["max"] < 1e-4, s


def test_paper_sensors_drift_and_the_summary_has_the_documented_keys(maneuvering, tmp_path):
    res = R.replay(maneuvering, R.ReplaySettings())
    s = res.summary
    assert s["runs"] == 1 and set(s["sins"]) == set(metrics.SUMMARY_KEYS)
    for q in s["sins"].values():
        assert set(q) == {"rms", "max", "final"} and all(math.isfinite(v) for v in q.values())
    h = s["sins"]["horizontal_position_error_m"]
    # Free-inertial drift in T = 600 s (well under the 84-min Schuler period, where the polynomial
    # growths below bound the Schuler-limited ones), per horizontal axis, 1-sigma, from the paper IMU
    # and the default initial errors: position 3 m; velocity 0.1 m/s * T = 60 m; tilt 10 arcsec,
    # g*phi*T^2/2 = 86 m; heading 1 arcmin times the velocity change (<= 2 * 55 m/s) * T = 19 m; accel
    # Markov 1e-5 g * T^2/2 = 18 m; gyro Markov 0.01 deg/h * g*T^3/6 = 17 m; noises < 1 m: 109 m rss,
    # plus 35 m from the fixed (+) biases. Bound: sqrt(2) * (35 + 4 * 109) = 666 m. The lower bound says
    # the sensor errors are applied: a horizontal error under 10 m has a probability of 0.4 %.
    # (Measured: 87 m; 70 to 177 m with replay seeds 1 to 5.)
    assert 10.0 < h["max"] < 666.0
    assert s["settings"]["vertical_channel"] == "baro" and "barometric" in s["settings"]["sins"]
    # the baro loop keeps the height within tens of metres
    assert s["sins"]["vertical_position_error_m"]["max"] < 30.0
    # the receiver's own error: the paper's 30 m per axis -> ~42 m horizontal rms
    assert s["bdii"]["horizontal_position_error_m"]["rms"] == pytest.approx(30 * math.sqrt(2), rel=0.25)
    # the decimated series for the figures: about 1 Hz
    assert abs(len(res.time_s) - 600) <= 1 and len(res.sins_error) == len(res.time_s)


def test_replay_is_deterministic_and_block_independent(maneuvering, monkeypatch):
    a = R.replay(maneuvering, R.ReplaySettings(imu="tactical"))
    b = R.replay(maneuvering, R.ReplaySettings(imu="tactical"))
    assert a.summary["sins"] == b.summary["sins"]
    monkeypatch.setattr(R, "BLOCK_ROWS", 5000)  # 24 blocks instead of one
    c = R.replay(maneuvering, R.ReplaySettings(imu="tactical"))
    for part in ("sins", "sins_bdii"):  # the rms sums differ in the last bit only
        for k, q in a.summary[part].items():
            if k in metrics.SUMMARY_KEYS:
                assert c.summary[part][k] == pytest.approx(q, rel=1e-12, abs=0), (part, k)
    assert np.array_equal(c.sins_error.horizontal_m, a.sins_error.horizontal_m)
    assert np.array_equal(c.sins_bdii_error.horizontal_m, a.sins_bdii_error.horizontal_m)
    assert np.array_equal(c.runs[0].ep["nees"], a.runs[0].ep["nees"])
    # a new seed draws other errors
    d = R.replay(maneuvering, R.ReplaySettings(imu="tactical", seed=99))
    assert d.summary["sins"] != a.summary["sins"]
    assert d.summary["seeds"] != a.summary["seeds"]


def test_single_sample_attitude_is_selectable_and_worse_in_maneuvers(maneuvering):
    two = R.replay(maneuvering, R.ReplaySettings(imu="ideal", baro="ideal", initial_errors="none", vertical="height-aid",
                                                 filter="none"))
    one = R.replay(maneuvering, R.ReplaySettings(imu="ideal", baro="ideal", initial_errors="none", vertical="height-aid",
                                                 attitude="single-sample", filter="none"))
    assert "single-sample" in one.summary["settings"]["sins"]
    a1, a2 = one.summary["sins"]["attitude_error_deg"]["max"], two.summary["sins"]["attitude_error_deg"]["max"]
    assert a1 > 100 * a2


def test_cli_writes_summary_and_report(maneuvering, tmp_path):
    summary, report = tmp_path / "s.json", tmp_path / "rep"
    p = cli("replay", maneuvering, "--imu", "navigation", "--summary", summary, "--report", report, "--quiet")
    assert p.returncode == 0, p.stderr
    assert "horizontal error rms" in p.stdout and str(summary) in p.stdout
    s = json.loads(summary.read_text())
    assert s["runs"] == 1 and s["duration_s"] == pytest.approx(600.0, abs=0.01)
    assert set(s["sins"]) == {"horizontal_position_error_m", "vertical_position_error_m", "velocity_error_m_s",
                              "attitude_error_deg"}
    assert s["settings"]["imu"] == "navigation"
    pngs = sorted(x.name for x in report.glob("*.png"))
    assert pngs == sorted(["attitude_error.png", "fig4_position_error.png", "fig5_velocity_error.png", "height_error.png",
                           "fig6_position_error.png", "fig7_velocity_error.png", "attitude_error_sins_bdii.png",
                           "sins_vs_sins_bdii_position.png", "sins_vs_sins_bdii_velocity.png", "gyro_errors.png",
                           "accelerometer_errors.png", "innovations.png"])  # monte_carlo.png: with --runs > 1
    for x in report.glob("*.png"):
        assert x.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and x.stat().st_size > 20_000
    md = (report / "report.md").read_text()
    assert "flightnav replay" in md and "--imu navigation" in md and "fig4_position_error.png" in md


@pytest.mark.parametrize("args, needle", [
    (["--imu", "nosuch"], "imu spec 'nosuch': no such preset or file"),
    (["--gnss", "nosuch"], "gnss spec 'nosuch'"),
    (["--filter", "kalman"], "--filter kalman: allowed: sins-bdii, none"),
    (["--gnss", "off"], "--gnss off with --filter sins-bdii"),
    (["--outage", "50:20"], "need 0 <= START < END"),
    (["--outage", "abc"], "is not START:END"),
    (["--runs", "0"], "must be >= 1"),
    (["--vertical", "up"], "--vertical up: allowed: baro, height-aid, free"),
    (["--attitude", "three"], "--attitude three: allowed: two-sample, single-sample"),
    (["--baro", "off"], "--baro off with --vertical baro"),
    (["--imu", "off"], "--imu off"),
    (["--summary", "out.txt"], "--summary out.txt: use a .json file name"),
])
def test_cli_bad_options_get_one_line(maneuvering, args, needle):
    p = cli("replay", maneuvering, *args, "--quiet")
    assert p.returncode == 2, (p.returncode, p.stderr)
    err = without_compile_note(p.stderr)
    assert "\n" not in err and "Traceback" not in err and needle in err, err


def test_cli_bad_flight_files_get_one_line(tmp_path):
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"not hdf5 at all")
    for target, extra in ((tmp_path / "missing.h5", []), (junk, []), (tmp_path / "x.h5.part", [])):
        if target.name.endswith(".part"):
            target.write_bytes(b"partial")
        p = cli("replay", target, *extra, "--quiet")
        assert p.returncode == 2 and "\n" not in without_compile_note(p.stderr) and "Traceback" not in p.stderr, p.stderr
    assert "recover" in p.stderr  # the .part names the fix


def test_cli_bad_sensor_file_names_the_key(maneuvering, tmp_path):
    bad = tmp_path / "imu.toml"
    bad.write_text("gyro_bias_deg_h = 0.01\nwhatever = 3\n")
    p = cli("replay", maneuvering, "--imu", bad, "--quiet")
    assert p.returncode == 2 and "whatever" in p.stderr and "\n" not in without_compile_note(p.stderr), p.stderr


def test_summary_kernel_matches_the_numpy_metrics():
    from flightnav.nav import kernels as K

    rng = np.random.default_rng(4)
    n = 500
    pos_t = np.column_stack([rng.uniform(-1.4, 1.4, n), rng.uniform(-3.1, 3.1, n), rng.uniform(0, 9000, n)])
    pos = pos_t + rng.normal(0, 1e-5, (n, 3)) * [1, 1, 1e5]
    pos[:5, 1] = np.pi - 1e-7  # across the antimeridian
    pos_t[:5, 1] = -np.pi + 1e-7
    vel_t, vel = rng.normal(0, 50, (n, 3)), None
    vel = vel_t + rng.normal(0, 0.1, (n, 3))
    q_t = rng.normal(size=(n, 4))
    q_t /= np.linalg.norm(q_t, axis=1)[:, None]
    from flightnav.nav import attitude as att

    q = att.q_mult(q_t, att.rv_to_q(rng.normal(0, 1e-3, (n, 3))))
    out = np.empty((n, 4))
    K.summary_errors(pos, vel, q, pos_t, vel_t, q_t, out)
    ref = metrics.summary_series(metrics.nav_error(pos, vel, q, pos_t, vel_t, q_t))
    for j, k in enumerate(metrics.SUMMARY_KEYS):
        assert np.allclose(out[:, j], ref[k], rtol=1e-9, atol=1e-12), k


def test_filter_beats_the_receiver_and_is_consistent(maneuvering):
    """Issue 4 on the 10-minute maneuvering flight with the paper's sensors."""
    res = R.replay(maneuvering, R.ReplaySettings())
    s = res.summary
    sb, bd = s["sins_bdii"], s["bdii"]
    assert sb["horizontal_position_error_m"]["rms"] * 3 < bd["horizontal_position_error_m"]["rms"]
    assert sb["horizontal_position_error_m"]["rms"] < s["sins"]["horizontal_position_error_m"]["rms"]
    assert sb["rejected_updates"] <= 2 and sb["updates"] >= 590
    nees = sb["nees"]
    # A consistent 15-state filter's NEES is chi-square with 15 dof at each epoch. The 601 epochs of one
    # 10-min run are correlated over minutes (integrated autocorrelation time measured 90 to 170 s: the
    # run is worth about 4 to 7 independent draws), so their mean spreads at most like one draw: its
    # 95 % band is chi2(15)'s, 6.26 to 27.49. (Measured: 8.9; 8.9 to 17.8 with replay seeds 1 to 5.)
    from scipy.stats import chi2

    lo, hi = chi2.ppf([0.025, 0.975], 15)
    assert lo < nees["mean"] < hi and nees["runs"] == 1 and nees["dof"] == 15
    ep = res.runs[0].ep
    assert ep["sigma"].shape[1] == 15 and np.all(np.isfinite(ep["nees"]))


def test_outage_grows_the_covariance_and_the_filter_reconverges(maneuvering):
    res = R.replay(maneuvering, R.ReplaySettings(outages=[(300.0, 420.0)]))
    ep = res.runs[0].ep
    t, sig = ep["t"], ep["sigma"]
    from flightnav.nav.errorstate import DLAT

    inside = (t > 300) & (t < 420)  # outages are [start, end)
    assert not np.any(ep["fix"][inside])
    before = sig[(t > 280) & (t < 300), DLAT].mean()
    peak = sig[inside, DLAT].max()
    after = sig[(t > 480) & (t < 520), DLAT].mean()
    assert peak > 1.5 * before and after < 1.2 * before
    # the error stays within 3 sigma through the outage
    e = np.abs(ep["err"][inside, DLAT]) / sig[inside, DLAT]
    assert np.max(e) < 3.0
    assert res.summary["settings"]["outages_s"] == [[300.0, 420.0]]


def test_monte_carlo_runs_in_workers_and_reproduces_run_zero(maneuvering):
    one = R.replay(maneuvering, R.ReplaySettings(imu="tactical"))
    mc = R.replay(maneuvering, R.ReplaySettings(imu="tactical", runs=3, workers=2))
    s = mc.summary
    assert s["runs"] == 3 and len(s["seeds"]) == 3 and s["seeds"][0]["master"] == "flight"
    assert [r.seed_label for r in mc.runs][1:] == [s["seeds"][1]["master"], s["seeds"][2]["master"]]
    # run 0 is the single replay, exactly
    assert np.array_equal(mc.runs[0].fig_sins_bdii.horizontal_m, one.runs[0].fig_sins_bdii.horizontal_m)
    assert s["sins_bdii"]["nees"]["runs"] == 3
    assert mc.curves["rms_err"].shape == mc.curves["mean_sigma"].shape


def test_cli_replay_to_a_rerun_recording(maneuvering, tmp_path):
    rrd = tmp_path / "flight.rrd"
    p = cli("replay", maneuvering, "--rrd", rrd, "--quiet")
    assert p.returncode == 0, p.stderr
    assert rrd.exists() and rrd.stat().st_size > 100_000 and str(rrd) in p.stdout
    p = cli("replay", maneuvering, "--spawn", "--quiet")
    assert p.returncode == 2 and "--spawn needs --rrd" in p.stderr
