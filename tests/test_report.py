"""flightnav.app.report on synthetic data: valid PNGs of paper size, overlays with sigma bands, report.md."""

import math
import os
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightnav.app import report as R
from flightnav.app.report import markdown as RM
from flightnav.nav import attitude as att
from flightnav.nav import earth
from flightnav.nav import errorstate as ES
from flightnav.nav import metrics as M
from flightnav.nav.units import DEG_H, UG

SCHULER_S = 2 * math.pi * math.sqrt(earth.A / 9.8)  # about 84 min


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    assert data[12:16] == b"IHDR"
    w, h = struct.unpack(">II", data[16:24])
    assert data[-8:-4] == b"IEND"
    return w, h, len(data)


def _check_png(path, min_h=400, max_h=2000):
    assert path.is_file()
    w, h, size = _png_size(path)
    assert 1100 <= w <= 1500  # 7 in at 150-200 dpi
    assert min_h <= h <= max_h
    assert 10_000 < size < 2_000_000
    return w, h


@pytest.fixture(scope="module")
def five_hours():
    """A 5-hour straight flight and a SINS-like solution with Schuler oscillations, 1 Hz."""
    t = np.arange(0.0, 18000.0 + 1, 1.0)
    n = t.size
    w = 2 * math.pi / SCHULER_S
    lat = math.radians(29.0) + 2e-7 * t  # drifting north, 0.2 deg in 5 h
    lon = np.full(n, math.radians(-95.0)) - 1e-7 * t
    h = np.full(n, 1000.0)
    pos_t = np.c_[lat, lon, h]
    R_M, R_N = earth.radii(lat)
    dE = 300 * np.sin(w * t) + 0.02 * t
    dN = 200 * (1 - np.cos(w * t)) + 0.01 * t
    dU = 3 * np.sin(w * t / 3)
    pos_e = pos_t + np.c_[dN / (R_M + h), dE / ((R_N + h) * np.cos(lat)), dU]
    v_t = np.tile([-30.0, 40.0, 0.0], (n, 1))
    v_e = v_t + np.c_[300 * w * np.cos(w * t), 200 * w * np.sin(w * t), np.zeros(n)]
    q_t = att.euler_to_q(np.tile([0.0, 0.0, math.radians(321.0)], (n, 1)))
    phi = np.c_[2e-5 * np.sin(w * t), -2e-5 * np.cos(w * t), 3e-3 * t / t[-1]]
    q_e = att.q_mult(att.rv_to_q(-phi), q_t)  # C_n'n = exp(-[phi x])
    err = M.nav_error(pos_e, v_e, q_e, pos_t, v_t, q_t)
    return t, lat, err


def test_time_and_angle_units():
    assert R.time_axis(18000.0) == (3600.0, "Time (h)")
    assert R.time_axis(1800.0) == (60.0, "Time (min)")
    assert R.time_axis(120.0) == (1.0, "Time (s)")
    assert R.angle_unit(math.radians(0.01))[1] == "arcsec"
    assert R.angle_unit(math.radians(2.0))[1] == "deg"


def test_standard_figures_and_report(tmp_path, five_hours):
    t, lat, err = five_hours
    paths = R.nav_error_figures(tmp_path, [("SINS", t, err)], lat_rad=lat, h_m=1000.0)
    assert [p.name for p in paths] == [
        "fig4_position_error.png", "fig5_velocity_error.png", "height_error.png", "attitude_error.png"]
    for p in paths:
        _check_png(p)
    summary = M.run_summary(err)
    assert summary["horizontal_position_error_m"]["max"] > 300
    cmd = "flightnav run paper --seed 1 && flightnav report flights/paper.h5 -o out"
    settings = {"scenario": "paper", "seed": 1, "imu": {"gyro_drift_deg_h": 0.01, "acc_bias_g": 1e-5}, "vertical_aid": "baro"}
    md = R.write_report(tmp_path, paths, summary, settings, cmd, title="Pure SINS, paper case")
    assert md == tmp_path / "report.md"
    text = md.read_text()
    assert text.startswith("# Pure SINS, paper case")
    for key, stats in summary.items():
        assert R.SUMMARY_NAMES[key] in text
        for v in stats.values():
            assert R.format_number(v) in text
    assert cmd in text
    assert "| imu.gyro_drift_deg_h | 0.01 |" in text and "| acc_bias_g" not in text and "1e-05" in text
    for p in paths:
        assert f"]({p.name})" in text
    assert "![Fig. 4: longitude and latitude error](fig4_position_error.png)" in text
    # every table row has the same number of cells (no stray "|" in names or values)
    rows = [ln for ln in text.splitlines() if ln.startswith("| ")]
    assert rows and all(ln.count(" | ") + 2 == ln.count("|") for ln in rows)
    assert len({ln.count("|") for ln in rows[: 2 + len(summary)]}) == 1


def test_overlay_with_sigma_bands(tmp_path, five_hours):
    t, lat, err = five_hours
    rng = np.random.default_rng(0)
    sig = np.c_[5 + 0.002 * t, 5 + 0.002 * t]
    series = [
        R.Series("SINS", t, err.d_enu_m[:, :2]),
        ("SINS/BDII", t, rng.normal(0, 4, (t.size, 2)), sig),  # plain tuples work too
    ]
    (p,) = R.plot_position_error(series, tmp_path / "sub", lat_rad=math.radians(29.0), name="fig6_position_error")
    assert p == tmp_path / "sub" / "fig6_position_error.png"
    _check_png(p)
    (p,) = R.plot_attitude_error([R.Series("SINS", t, err.phi_rad, np.full((t.size, 3), 1e-5))], tmp_path, unit="deg",
                                 components=("phi_E", "phi_N", "phi_U"), name="phi")
    _check_png(p)
    (p,) = R.plot_velocity_error([R.Series("SINS", t[:600], err.dv_enu_m_s[:600])], tmp_path, components=("East", "North", "Up"))
    _check_png(p)


def test_report_several_solutions_and_relative_links(tmp_path, five_hours):
    t, lat, err = five_hours
    (p,) = R.plot_height_error([R.Series("SINS", t, err.vertical_m)], tmp_path / "fig")
    s = M.run_summary(err)
    md = R.write_report(tmp_path, [("Height error, pure SINS", p)], {"SINS": s, "SINS/BDII": s}, {}, "flightnav run paper")
    text = md.read_text()
    assert "| solution | quantity |" in text and "| SINS/BDII |" in text
    assert "![Height error, pure SINS](fig/height_error.png)" in text


def test_bad_shapes_raise(tmp_path):
    t = np.arange(10.0)
    with pytest.raises(ValueError):
        R.plot_height_error([R.Series("x", t, np.zeros(9))], tmp_path)
    with pytest.raises(ValueError):
        R.plot_velocity_error([R.Series("x", t, np.zeros((10, 3)))], tmp_path)
    with pytest.raises(ValueError):
        R.write_report(tmp_path, [], {"velocity_error_m_s": {"rms": 1.0}}, {}, "x")


def test_never_imports_pyplot():
    code = "import sys, flightnav.app.report; assert 'matplotlib.pyplot' not in sys.modules, 'pyplot imported'"
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=Path(__file__).resolve().parents[1])


# --------------------------------------------------------------------------------------------
# Filter figures (issue 4)
# --------------------------------------------------------------------------------------------

def _by_gid(ax, gid):
    return [a for a in (*ax.collections, *ax.patches, *ax.lines, *ax.texts) if a.get_gid() == gid]


def _band_extent(ax):
    """(min, max) of the y vertices of the sigma bands drawn in ``ax``."""
    ys = []
    for a in _by_gid(ax, "sigma_band"):
        if hasattr(a, "get_paths"):
            ys += [p.vertices[:, 1] for p in a.get_paths()]
        elif hasattr(a, "get_ydata"):
            ys.append(np.asarray(a.get_ydata(), dtype=float))
        else:  # a patch (axhspan): y extents in data units
            ys.append(np.asarray(a.get_bbox().extents, dtype=float)[[1, 3]])
    assert ys, "no sigma band drawn"
    y = np.concatenate(ys)
    return float(np.nanmin(y)), float(np.nanmax(y))


def _notes(fig):
    return [t.get_text() for ax in fig.axes for t in _by_gid(ax, "annotation")]


@pytest.fixture(scope="module")
def filtered(five_hours):
    """A SINS/BDII-like error (noise within the filter's sigma) and the filter's (k, 15) sigma at 0.5 Hz."""
    t, lat, _ = five_hours
    rng = np.random.default_rng(3)
    n = t.size
    tf = t[::2]
    k = tf.size
    lat_f = lat[::2]
    sp = 3.0 + 7.0 * np.exp(-tf / 300.0)  # m
    sig = np.zeros((k, ES.N_STATES))
    R_M, R_N = earth.radii(lat_f)
    sig[:, ES.DLAT] = sp / (R_M + 1000.0)
    sig[:, ES.DLON] = 2.0 * sp / ((R_N + 1000.0) * np.cos(lat_f))  # east sigma twice the north one
    sig[:, ES.DH] = 4.0
    sig[:, ES.VEL] = (0.05 + 0.2 * np.exp(-tf / 300.0))[:, None]
    sig[:, ES.ATT] = [2e-5, 2e-5, 4e-4]
    sig[:, ES.GYRO] = 0.003 * DEG_H
    sig[:, ES.ACC] = 30 * UG
    spi = np.interp(t, tf, sp)
    pos_t = np.c_[lat, np.full(n, math.radians(-95.0)), np.full(n, 1000.0)]
    Rm, Rn = earth.radii(lat)
    dE, dN = 2 * spi * rng.normal(0, 1, n), spi * rng.normal(0, 1, n)
    pos_e = pos_t + np.c_[dN / (Rm + 1000.0), dE / ((Rn + 1000.0) * np.cos(lat)), rng.normal(0, 4, n)]
    v_t = np.zeros((n, 3))
    q_t = att.euler_to_q(np.zeros((n, 3)))
    phi = rng.normal(0, 1, (n, 3)) * [2e-5, 2e-5, 4e-4]
    e = M.nav_error(pos_e, v_t + rng.normal(0, 0.05, (n, 3)), att.q_mult(att.rv_to_q(-phi), q_t), pos_t, v_t, q_t)

    class Epochs:  # duck-typed nav.integration.FilterEpochs
        pass

    ep = Epochs()
    ep.t, ep.sigma, ep.pos = tf, sig, pos_t[::2]
    return t, lat, e, ep


def test_filter_sigma_converts_lat_lon_to_metres():
    lat = np.radians([29.0, 60.0])
    sig = np.zeros((2, ES.N_STATES))
    sig[:, ES.DLAT] = 1e-6
    sig[:, ES.DLON] = 2e-6
    sig[:, ES.DH] = 3.0
    sig[:, ES.VEL] = [0.1, 0.2, 0.3]
    sig[:, ES.ATT] = [1e-5, 2e-5, 3e-5]
    fs = R.filter_sigma([0.0, 1.0], sig, lat, 500.0)
    R_M, R_N = earth.radii(lat)
    np.testing.assert_allclose(fs.pos_enu_m[:, 0], 2e-6 * (R_N + 500.0) * np.cos(lat), rtol=1e-12)
    np.testing.assert_allclose(fs.pos_enu_m[:, 1], 1e-6 * (R_M + 500.0), rtol=1e-12)
    np.testing.assert_allclose(fs.pos_enu_m[:, 2], 3.0)
    np.testing.assert_allclose(fs.vel_enu_m_s[0], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(fs.att_rad[1], [1e-5, 2e-5, 3e-5])
    assert fs.pos_enu_m[1, 0] < 0.6 * fs.pos_enu_m[0, 0]  # cos 60 / cos 29
    with pytest.raises(ValueError):
        R.filter_sigma([0.0], sig, lat, 0.0)


def test_sins_bdii_figures(tmp_path, five_hours, filtered):
    t, lat, sins_err = five_hours
    _, _, err, ep = filtered
    with R.capture_figures() as figs:
        paths = R.sins_bdii_figures(tmp_path, (t, sins_err), (t, err), ep, lat_rad=lat, h_m=1000.0, prefix="r_")
    names = [p.name for p in paths]
    assert names == ["r_fig6_position_error.png", "r_fig7_velocity_error.png", "r_attitude_error_sins_bdii.png",
                     "r_sins_vs_sins_bdii_position.png", "r_sins_vs_sins_bdii_velocity.png"]
    for p in paths:
        _check_png(p)
    fig = {p.name: f for p, f in figs}
    fs = R.filter_sigma(ep.t, ep.sigma, ep.pos[:, 0], ep.pos[:, 2])
    # Fig. 6: +-3 sigma band in metres (lat/lon sigma converted from rad), arc-second right axis
    f6 = fig["r_fig6_position_error.png"]
    ax_e, ax_n = [a for a in f6.axes if a.get_ylabel() in ("East error (m)", "North error (m)")]
    lo, hi = _band_extent(ax_e)
    assert hi == pytest.approx(3 * fs.pos_enu_m[:, 0].max(), rel=1e-6) and lo == pytest.approx(-hi)
    assert _band_extent(ax_n)[1] == pytest.approx(3 * fs.pos_enu_m[:, 1].max(), rel=1e-6)
    assert 55 < hi < 65  # 3 * 2 * 10 m at the start, not radians
    assert [c.get_ylabel() for c in ax_n.child_axes] == ["Latitude error (arcsec)"]
    assert "Longitude error (arcsec)" in ax_e.child_axes[0].get_ylabel()
    assert f6._suptitle.get_text() == "SINS/BDII position error"
    # Fig. 7: velocity band
    f7 = fig["r_fig7_velocity_error.png"]
    assert _band_extent(f7.axes[0])[1] == pytest.approx(3 * 0.25, rel=1e-3)
    # attitude: phi with the ATT sigma, readable unit
    fa = fig["r_attitude_error_sins_bdii.png"]
    assert _band_extent(fa.axes[0])[1] == pytest.approx(3 * 2e-5 / M.ARCSEC, rel=1e-6)
    assert "arcsec" in fa.axes[0].get_ylabel()
    # overlays: log magnitude axes, both solutions, RMS of both written
    fp = fig["r_sins_vs_sins_bdii_position.png"]
    assert [a.get_yscale() for a in fp.axes] == ["log", "log"]
    assert {ln.get_label() for ln in fp.axes[0].lines} >= {"SINS", "SINS/BDII", "SINS/BDII 3σ"}
    assert any(s.startswith("RMS: SINS ") and "SINS/BDII" in s for s in _notes(fp))
    # ENU-metre sigmas from the caller give the same band; without pure SINS only three figures
    enu = {"time_s": fs.time_s, "pos_enu_m": fs.pos_enu_m, "vel_enu_m_s": fs.vel_enu_m_s, "att_rad": fs.att_rad}
    with R.capture_figures() as figs2:
        paths2 = R.sins_bdii_figures(tmp_path / "b", None, (t, err), enu, lat_rad=lat, h_m=1000.0, dpi=40)
    assert [p.name for p in paths2] == ["fig6_position_error.png", "fig7_velocity_error.png", "attitude_error_sins_bdii.png"]
    assert _band_extent(figs2[0][1].axes[0])[1] == pytest.approx(hi, rel=1e-9)
    with pytest.raises(TypeError):
        R.sins_bdii_figures(tmp_path, None, (t, err), {"time_s": fs.time_s}, lat_rad=lat)


def test_series_sigma_at_own_times_checked(tmp_path):
    t = np.arange(100.0)
    with pytest.raises(ValueError):
        R.plot_velocity_error([R.Series("x", t, np.zeros((100, 2)), np.ones((10, 2)), np.arange(11.0))], tmp_path)
    with pytest.raises(ValueError):
        R.plot_velocity_error([R.Series("x", t, np.zeros((100, 2)), np.ones((10, 3)), np.arange(10.0))], tmp_path)


def test_plot_sensor_errors(tmp_path):
    t = np.arange(0.0, 3600.0, 2.0)
    k = t.size
    true_g = np.tile([0.01, -0.008, 0.012], (k, 1)) * DEG_H
    true_a = np.tile([100.0, -80.0, 50.0], (k, 1)) * UG
    conv = (1 - np.exp(-t / 600.0))[:, None]
    rng = np.random.default_rng(0)
    est_g = true_g * conv + rng.normal(0, 1e-4 * DEG_H, (k, 3))
    est_a = true_a * conv + rng.normal(0, 1.0 * UG, (k, 3))
    sg = np.full((k, 3), 0.002 * DEG_H)
    sa = np.full((k, 3), 20.0 * UG)
    with R.capture_figures() as figs:
        paths = R.plot_sensor_errors(tmp_path, t, est_g, true_g, est_a, true_a, sg, sa)
    assert [p.name for p in paths] == ["gyro_errors.png", "accelerometer_errors.png"]
    for p in paths:
        _check_png(p)
    (_, fg), (_, fa) = figs
    assert all("deg/h" in ax.get_ylabel() for ax in fg.axes) and all("µg" in ax.get_ylabel() for ax in fa.axes)
    true_line = next(ln for ln in fg.axes[0].lines if ln.get_label() == "True")
    np.testing.assert_allclose(true_line.get_ydata(), 0.01)  # plotted in deg/h
    # the band is estimate +- 3 sigma (about the estimate, not about zero)
    lo, hi = _band_extent(fa.axes[0])
    assert hi == pytest.approx(np.max(est_a[:, 0] / UG) + 60.0, abs=1e-6)
    assert lo == pytest.approx(np.min(est_a[:, 0] / UG) - 60.0, abs=1e-6)
    assert any("RMS(estimated − true)" in s and "µg" in s for s in _notes(fa))
    # no truth: estimate alone
    paths = R.plot_sensor_errors(tmp_path / "e", t, est_g, None, est_a, None, dpi=40)
    assert all(_png_size(p)[0] == 280 for p in paths)


def test_plot_innovations(tmp_path):
    rng = np.random.default_rng(1)
    t = np.arange(0.0, 1800.0, 1.0)
    k = t.size
    s = np.tile([3.0, 3.0, 6.0, 0.1, 0.1, 0.2], (k, 1))
    nu = rng.normal(0, 1, (k, 6)) * s
    ok = np.ones(k, bool)
    bad = np.array([100, 400, 900, 1300])
    nu[bad, 0] = [15.0, -16.0, 17.0, 500.0]  # the last far off scale
    ok[bad] = False
    nu[1000:1100] = np.nan  # outage: no fix
    s[1000:1100] = np.nan
    with R.capture_figures() as figs:
        (p,) = R.plot_innovations(tmp_path, t, nu, s, ok)
    _check_png(p)
    ((_, fig),) = figs
    assert fig._suptitle.get_text() == f"Filter innovations: {k - 100 - 4} accepted, 4 rejected"
    ax = fig.axes[0]
    assert ax.get_ylabel().endswith("(m)") and fig.axes[1].get_ylabel().endswith("(m/s)")
    assert _band_extent(ax) == pytest.approx((-9.0, 9.0))
    crosses = next(ln for ln in ax.lines if ln.get_label() == "rejected (4)")
    assert len(crosses.get_xdata()) == 3  # inside the axis range
    assert [len(ln.get_xdata()) for ln in ax.lines if ln.get_label() == "rejected, off scale"] == [1]
    notes = _notes(fig)
    assert len(notes) == 6 and all(n.startswith("inside ±3σ: ") for n in notes)
    good = ok & np.isfinite(nu[:, 0])
    frac = np.mean(np.abs(nu[good, 0]) <= 3 * s[good, 0])
    assert notes[0] == f"inside ±3σ: {100 * frac:.1f}%"
    with pytest.raises(ValueError):
        R.plot_innovations(tmp_path, t, nu[:, :3], s[:, :3], ok)


def test_plot_monte_carlo(tmp_path):
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 600.0, 1.0)
    k = t.size
    n_runs, dof = 30, 15
    sig = np.c_[np.full(k, 3.0), np.full(k, 3.0), np.full(k, 0.1)]
    rms = sig * np.sqrt(rng.chisquare(n_runs, (k, 3)) / n_runs)
    lo, hi = M.nees_band(n_runs, dof)
    nees = np.full(k, 0.5 * (lo + hi))
    nees[:60] = 10 * hi  # convergence, not counted
    nees[60:210] = 2 * hi  # 150 of the 540 counted epochs outside -> 72.2 % inside
    labels = ["East position (m)", "North position (m)", "East velocity (m/s)"]
    with R.capture_figures() as figs:
        (p,) = R.plot_monte_carlo(tmp_path, t, rms, sig, labels, nees, (lo, hi), n_runs, dof, converged_after_s=60.0)
    _check_png(p)
    ((_, fig),) = figs
    frac = M.fraction_in_band(nees[60:], (lo, hi))
    assert frac == pytest.approx(390 / 540)
    notes = _notes(fig)
    assert notes == [f"{100 * frac:.1f}% of epochs inside the 95% band after t = 1 min"]
    assert "72.2%" in notes[0]
    axes = fig.axes
    assert [a.get_title() for a in axes[:3]] == ["(a) East position", "(b) North position", "(c) East velocity"]
    assert axes[0].get_ylabel() == "RMS, σ (m)" and axes[2].get_ylabel() == "RMS, σ (m/s)"
    sig_line = _by_gid(axes[0], "sigma_band")[0]
    np.testing.assert_allclose(sig_line.get_ydata(), 3.0)
    nees_ax = axes[-1]
    band = _by_gid(nees_ax, "sigma_band")[0]
    assert np.asarray(band.get_bbox().extents)[[1, 3]] == pytest.approx([lo, hi])
    assert fig._suptitle.get_text() == "Monte Carlo consistency: N = 30 runs"
    # without a convergence time every epoch counts, and units may be given apart
    with R.capture_figures() as figs:
        R.plot_monte_carlo(tmp_path, t, rms, sig, ["E", "N", "vE"], nees, (lo, hi), n_runs, dof, units=["m", "m", "m/s"],
                           name="mc2", dpi=40)
    frac_all = M.fraction_in_band(nees, (lo, hi))
    assert _notes(figs[0][1]) == [f"{100 * frac_all:.1f}% of epochs inside the 95% band"]
    with pytest.raises(ValueError):
        R.plot_monte_carlo(tmp_path, t, rms, sig, labels[:2], nees, (lo, hi), n_runs, dof)


# --------------------------------------------------------------------------------------------
# Figures a reader can read (issue 9)
# --------------------------------------------------------------------------------------------

def _drawn_points(artist):
    if hasattr(artist, "get_xdata"):
        return len(artist.get_xdata())
    return sum(len(p.vertices) for p in artist.get_paths())


def test_innovations_of_a_long_flight_are_drawn_per_bucket_with_rejected_fixes_apart(tmp_path):
    """18,000 fixes per panel (5 h at 1 Hz) were drawn as a solid black band of 4000 points."""
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 18000.0, 1.0)
    k = t.size
    s = np.tile([30.0, 30.0, 30.0, 10.0, 10.0, 10.0], (k, 1))
    nu = rng.normal(0, 1, (k, 6)) * s
    ok = np.ones(k, bool)
    bad = np.array([500, 3800, 6600, 6800])
    nu[bad, 1] = [150.0, -140.0, 160.0, 145.0]
    ok[bad] = False
    with R.capture_figures() as figs:
        (p,) = R.plot_innovations(tmp_path, t, nu, s, ok)
    _check_png(p)
    ((_, fig),) = figs
    for ax in fig.axes:
        drawn = [*ax.lines, *ax.collections]
        assert max(_drawn_points(a) for a in drawn) <= 1000, [(a.get_label(), _drawn_points(a)) for a in drawn]
        env = _by_gid(ax, "innovation_envelope")
        assert len(env) == 2  # min-max and central 95 %, as bands
        assert _band_extent(ax) == pytest.approx((-90.0, 90.0) if "position" in ax.get_title() else (-30.0, 30.0))
    ax_n = fig.axes[2]  # (c) North position: axes are row-major, rows E, N, U
    assert ax_n.get_title() == "(c) North position"
    rej = [ln for ln in _by_gid(ax_n, "rejected") if ln.get_label() == "rejected (4)"]
    assert len(rej) == 1 and rej[0].get_marker() == "x" and len(rej[0].get_xdata()) == 4
    names = [t.get_text() for lg in fig.legends for t in lg.get_texts()]
    assert "rejected (4)" in names and "accepted: central 95%" in names
    # the central 95 % band of consistent innovations lies inside the predicted 3-sigma band
    band95 = [a for a in _by_gid(ax_n, "innovation_envelope") if a.get_label() == "accepted: central 95%"][0]
    y95 = np.concatenate([q.vertices[:, 1] for q in band95.get_paths()])
    assert 1.5 * 30 < np.nanmax(np.abs(y95)) < 3 * 30


def test_sensor_error_legend_is_outside_the_data(tmp_path):
    t = np.arange(0.0, 18000.0, 1.0)
    k = t.size
    rng = np.random.default_rng(6)
    true_a = np.cumsum(rng.normal(0, 0.3, (k, 3)), axis=0) * UG  # wanders over the whole panel
    est_a = true_a + rng.normal(0, 3, (k, 3)) * UG
    sa = np.full((k, 3), 15.0 * UG)
    with R.capture_figures() as figs:
        R.plot_sensor_errors(tmp_path, t, est_a / 1e3, true_a / 1e3, est_a, true_a, sa / 1e3, sa)
    for _, fig in figs:
        fig.canvas.draw()
        legends = [ax.get_legend() for ax in fig.axes if ax.get_legend() is not None] + list(fig.legends)
        assert legends and not any(ax.get_legend() for ax in fig.axes)  # below the panels, not in one
        box = legends[0].get_window_extent()
        for ax in fig.axes:
            assert not box.overlaps(ax.get_window_extent()), ax.get_title()


# --------------------------------------------------------------------------------------------
# Report directories (issue 9): built aside, moved in whole
# --------------------------------------------------------------------------------------------

def _write_one(out, title="flightnav replay: pure SINS"):
    t = np.arange(0.0, 100.0)
    (p,) = R.plot_height_error([R.Series("SINS", t, np.sin(t))], out, dpi=40)
    return R.write_report(out, [p], {"horizontal_position_error_m": {"rms": 1.0, "max": 2.0, "final": 1.5}}, {}, "x", title=title)


def test_report_manifest_names_what_the_report_made(tmp_path):
    _write_one(tmp_path / "r")
    assert R.report_files(tmp_path / "r") == ["report.md", "height_error.png"]
    assert R.report_files(tmp_path / "missing") == []
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    assert R.report_files(tmp_path / "other") is None
    with pytest.raises(R.ReportDirError, match="notes.txt"):
        R.check_report_dir(tmp_path / "other")
    (tmp_path / "r" / "mine.txt").write_text("mine")
    with pytest.raises(R.ReportDirError, match="mine.txt"):
        R.check_report_dir(tmp_path / "r")


@pytest.mark.parametrize("exchange", [True, False], ids=["renameat2-exchange", "two-renames"])
def test_staged_report_replaces_the_old_one_whole_or_not_at_all(tmp_path, monkeypatch, exchange):
    if not exchange:  # a system without renameat2(RENAME_EXCHANGE): the fallback
        monkeypatch.setattr(RM, "_exchange", lambda a, b: False)
    out = tmp_path / "rep"
    _write_one(out)
    (out / "innovations.png").write_bytes(b"\x89PNG old")  # a figure the old report made...
    md = (out / "report.md").read_text().replace('"height_error.png"', '"height_error.png", "innovations.png"')
    (out / "report.md").write_text(md)  # ...and listed
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    with pytest.raises(RuntimeError):
        with R.staged_report(out) as tmp:
            _write_one(tmp)
            raise RuntimeError("a figure failed")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]  # no staging left behind
    with R.staged_report(out) as tmp:
        _write_one(tmp, title="flightnav replay: second")
    assert sorted(p.name for p in out.iterdir()) == ["height_error.png", "report.md"]
    assert (out / "report.md").read_text().startswith("# flightnav replay: second")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rep"]
