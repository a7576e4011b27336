"""nav.metrics: errors in known units, the phi sign of nav/__init__.py, summaries, NEES."""

import math

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.stats import chi2

from flightnav.nav import attitude as att
from flightnav.nav import metrics as M

AS = math.pi / 180 / 3600
LAT29 = math.radians(29.0)

# WGS-84 (NIMA TR8350.2 Table 3.1), written out here rather than taken from nav.earth
A, F = 6378137.0, 1 / 298.257223563
E2 = F * (2 - F)


def _wgs84_radii(lat):
    w = 1 - E2 * math.sin(lat) ** 2
    return A * (1 - E2) / w**1.5, A / math.sqrt(w)


def test_one_arcsec_in_metres_at_29N():
    R_M, R_N = _wgs84_radii(LAT29)
    h = 1000.0
    truth = np.array([LAT29, math.radians(-95.0), h])
    est = truth + np.array([AS, 0.0, 0.0])
    d, dlat_as, dlon_as = M.position_error(est, truth)
    assert d[1] == pytest.approx((R_M + h) * AS, rel=1e-9)
    assert d[1] == pytest.approx(30.79, abs=0.01)  # 1 arcsec of latitude at 29 N, 1 km up
    assert d[0] == 0 and d[2] == 0
    assert dlat_as == pytest.approx(1.0) and dlon_as == 0
    # 1 arcsec of longitude: (R_N + h) cos L arcsec = 27.07 m; 5 m of height
    d, dlat_as, dlon_as = M.position_error(truth + np.array([0.0, AS, 5.0]), truth)
    assert d[0] == pytest.approx((R_N + h) * math.cos(LAT29) * AS, rel=1e-9)
    assert d[0] == pytest.approx(27.07, abs=0.01)
    assert d[2] == pytest.approx(5.0) and d[1] == 0
    assert dlon_as == pytest.approx(1.0)


def test_position_error_signs_vectorized_and_antimeridian():
    truth = np.array([[LAT29, 0.1, 0.0], [-0.5, math.pi - 1e-7, 100.0]])
    est = truth.copy()
    est[0, 0] -= 2 * AS  # computed south of the truth: negative north error
    est[1, 1] = -math.pi + 1e-7  # just across the antimeridian: 2e-7 rad east of the truth
    d, dlat_as, dlon_as = M.position_error(est, truth)
    assert d.shape == (2, 3)
    assert d[0, 1] < 0 and dlat_as[0] == pytest.approx(-2.0)
    assert dlon_as[1] == pytest.approx(2e-7 / AS, rel=1e-6) and d[1, 0] > 0


def test_phi_sign_rotation_about_up():
    # the estimate is the true attitude rotated by a small angle a about the n-frame up axis
    # (counter-clockwise seen from above, so its heading is smaller by a): C_n'n = Rz(a) =
    # I - [phi x] gives phi = (0, 0, -a), i.e. phi_U = heading error (computed - true).
    a = 1e-4
    for euler in ([0.0, 0.0, math.radians(321.0)], [0.2, -0.1, 1.0]):
        q_true = att.euler_to_q(euler)
        q_est = att.q_mult(att.rv_to_q([0.0, 0.0, a]), q_true)
        phi = M.attitude_error_phi(q_est, q_true)
        assert phi == pytest.approx([0.0, 0.0, -a], abs=1e-15)
    # level flight: heading larger by d -> phi_U = +d and the heading difference is +d
    d = math.radians(0.01)
    q_true = att.euler_to_q([0.0, 0.0, 1.0])
    q_est = att.euler_to_q([0.0, 0.0, 1.0 + d])
    assert M.attitude_error_phi(q_est, q_true)[2] == pytest.approx(d, rel=1e-9)
    assert M.euler_error(q_est, q_true) == pytest.approx([0.0, 0.0, d], abs=1e-13)


def test_phi_matches_the_definition_for_any_small_rotation():
    rng = np.random.default_rng(3)
    euler = np.c_[rng.uniform(-1, 1, 50), rng.uniform(-1, 1, 50), rng.uniform(0, 2 * np.pi, 50)]
    phi = rng.normal(0, 1e-3, (50, 3))
    C_true = att.euler_to_dcm(euler)
    C_est = np.array([expm(-att.skew(p)) @ C for p, C in zip(phi, C_true, strict=True)])  # C_n'b = exp(-[phi x]) C_nb
    got = M.attitude_error_phi(att.dcm_to_q(C_est), att.dcm_to_q(C_true))
    assert got == pytest.approx(phi, abs=1e-13)
    # and to first order C_n'b = (I - [phi x]) C_nb
    first = np.einsum("nij,njk->nik", np.eye(3) - att.skew(phi), C_true)
    assert np.abs(first - C_est).max() < 1e-5


def test_euler_error_wraps_heading_and_roll():
    q_true = att.euler_to_q([math.radians(179.95), 0.0, math.radians(359.9)])
    q_est = att.euler_to_q([math.radians(-179.95), 0.0, math.radians(0.1)])
    d = np.degrees(M.euler_error(q_est, q_true))
    assert d == pytest.approx([0.1, 0.0, 0.2], abs=1e-9)


def test_nav_error_fields():
    n = 5
    rng = np.random.default_rng(1)
    pos_t = np.c_[np.full(n, LAT29), np.full(n, -1.658), np.full(n, 1000.0)]
    v_t = rng.normal(0, 50, (n, 3))
    q_t = att.euler_to_q(np.c_[rng.uniform(-0.3, 0.3, n), rng.uniform(-0.2, 0.2, n), rng.uniform(0, 6, n)])
    R_M, R_N = _wgs84_radii(LAT29)
    pos_e = pos_t + np.c_[np.full(n, 3.0 / (R_M + 1000)), np.full(n, 4.0 / ((R_N + 1000) * math.cos(LAT29))), np.full(n, -2.0)]
    v_e = v_t + np.array([0.1, -0.2, 0.2])
    q_e = att.q_mult(att.rv_to_q([1e-4, -2e-4, 2e-4]), q_t)
    e = M.nav_error(pos_e, v_e, q_e, pos_t, v_t, q_t)
    assert len(e) == n
    assert e.d_enu_m == pytest.approx(np.tile([4.0, 3.0, -2.0], (n, 1)), abs=1e-9)
    assert e.horizontal_m == pytest.approx(np.full(n, 5.0))
    assert e.vertical_m == pytest.approx(np.full(n, -2.0))
    assert e.dv_enu_m_s == pytest.approx(np.tile([0.1, -0.2, 0.2], (n, 1)))
    assert e.velocity_m_s == pytest.approx(np.full(n, 0.3))
    assert e.phi_rad == pytest.approx(np.tile([-1e-4, 2e-4, -2e-4], (n, 1)), abs=1e-15)
    assert e.attitude_rad == pytest.approx(np.full(n, 3e-4))
    assert e.attitude_rad == pytest.approx(att.attitude_error_rad(q_e, q_t))
    assert e.slice(slice(1, 3)).horizontal_m.shape == (2,)


def test_summary_stats():
    s = M.summary_stats([3.0, -4.0])
    assert s == {"rms": pytest.approx(math.sqrt(12.5)), "max": 4.0, "final": -4.0}
    assert all(type(v) is float for v in s.values())
    assert M.summary_stats(np.array([2.0])) == {"rms": 2.0, "max": 2.0, "final": 2.0}
    with pytest.raises(ValueError):
        M.summary_stats([])
    r = M.summary_stats_runs([np.array([1.0, -3.0]), np.array([2.0, 2.0, 4.0])])
    assert r["rms"] == pytest.approx(math.sqrt((1 + 9 + 4 + 4 + 16) / 5))
    assert r["max"] == 4.0
    assert r["final"] == pytest.approx(math.sqrt((9 + 16) / 2))


def _synthetic_error(horiz, dh, dv, ang):
    n = len(horiz)
    z = np.zeros(n)
    return M.NavError(
        d_enu_m=np.c_[horiz, z, dh], dlat_arcsec=z, dlon_arcsec=z, horizontal_m=np.asarray(horiz, float),
        vertical_m=np.asarray(dh, float), dv_enu_m_s=np.c_[dv, z, z], velocity_m_s=np.abs(dv),
        phi_rad=np.c_[z, z, ang], d_euler_rad=np.c_[z, z, ang], attitude_rad=np.abs(ang),
    )


def test_run_and_monte_carlo_summaries():
    e1 = _synthetic_error([1.0, 2.0], [0.5, -1.5], [0.1, 0.2], np.radians([1.0, 2.0]))
    s = M.run_summary(e1)
    assert list(s) == list(M.SUMMARY_KEYS)
    assert s["horizontal_position_error_m"] == {"rms": pytest.approx(math.sqrt(2.5)), "max": 2.0, "final": 2.0}
    assert s["vertical_position_error_m"] == {"rms": pytest.approx(math.sqrt(1.25)), "max": 1.5, "final": 1.5}
    assert s["velocity_error_m_s"]["final"] == pytest.approx(0.2)
    assert s["attitude_error_deg"] == {"rms": pytest.approx(math.sqrt(2.5)), "max": pytest.approx(2.0), "final": pytest.approx(2.0)}
    e2 = _synthetic_error([3.0, 4.0, 0.0], [1.0, 1.0, -2.0], [0.0, 0.0, 0.4], np.radians([0.0, 0.0, 0.0]))
    mc = M.monte_carlo_summary([e1, e2])
    h = mc["horizontal_position_error_m"]
    assert h["rms"] == pytest.approx(math.sqrt((1 + 4 + 9 + 16) / 5))
    assert h["max"] == 4.0
    assert h["final"] == pytest.approx(math.sqrt((4 + 0) / 2))
    assert mc["vertical_position_error_m"]["final"] == pytest.approx(math.sqrt((1.5**2 + 2**2) / 2))
    assert M.monte_carlo_summary([e1])["horizontal_position_error_m"] == pytest.approx(s["horizontal_position_error_m"])


def test_nees_known_values_and_gaussian_mean():
    assert M.nees([1.0, 2.0], np.diag([1.0, 4.0])) == pytest.approx(2.0)
    rng = np.random.default_rng(11)
    k, n = 4, 20000
    L = rng.normal(size=(k, k))
    P = L @ L.T + k * np.eye(k)
    err = rng.multivariate_normal(np.zeros(k), P, size=n)
    v = M.nees(err, np.broadcast_to(P, (n, k, k)))
    assert v.shape == (n,)
    assert v.mean() == pytest.approx(k, abs=4 * math.sqrt(2 * k / n))


def test_nees_band_and_fraction():
    assert M.nees_band(1, 1) == pytest.approx((chi2.ppf(0.025, 1), chi2.ppf(0.975, 1)))
    lo, hi = M.nees_band(50, 3)
    assert (lo, hi) == pytest.approx((2.36, 3.72), abs=0.01)
    # N consistent runs: the run-averaged NEES falls inside the band at about 95 % of epochs
    rng = np.random.default_rng(5)
    N, n, k = 20, 2000, 3
    sig = np.array([1.0, 10.0, 0.1])
    P = np.broadcast_to(np.diag(sig**2), (n, k, k))
    err = rng.normal(size=(N, n, k)) * sig
    avg = M.average_nees(err, P)
    assert avg.shape == (n,)
    frac = M.fraction_in_band(avg, M.nees_band(N, k))
    assert frac == pytest.approx(0.95, abs=0.02)
    # an overconfident filter (covariance 4x too small) fails
    assert M.fraction_in_band(M.average_nees(err, P / 4), M.nees_band(N, k)) < 0.05
    assert M.fraction_in_band([0.0, 1.0, 2.0, 3.0], (1.0, 2.0)) == 0.5
