"""Earth model against published WGS-84 values (NIMA TR8350.2), not against our own numbers."""

import numpy as np
import pytest

from flightnav.nav import earth


def test_normal_gravity_equator_and_pole():
    # TR8350.2 Table 3.4: gamma_e = 9.7803253359, gamma_p = 9.8321849378 m/s^2
    assert earth.gravity_magnitude(0.0, 0.0) == pytest.approx(9.7803253359, abs=1e-10)
    assert earth.gravity_magnitude(np.pi / 2, 0.0) == pytest.approx(9.8321849378, abs=1e-9)
    # an independent form: Moritz's GRS80 series (Geodetic Reference System 1980, Bull. Geod.
    # 54, 1980), scaled to the WGS-84 equatorial value (the ellipsoids' shapes agree closely)
    for lat_deg in (15.0, 29.0, 45.0, 60.0, 80.0):
        s2 = np.sin(np.radians(lat_deg)) ** 2
        series = 9.7803253359 * (1 + 0.0052790414 * s2 + 0.0000232718 * s2**2 + 0.0000001262 * s2**3 + 0.0000000007 * s2**4)
        assert earth.gravity_magnitude(np.radians(lat_deg), 0.0) == pytest.approx(series, abs=5e-8)


def test_gravity_free_air_gradient():
    # about 3.086e-6 s^-2 near the surface (the "free-air" gradient)
    g0 = earth.gravity_magnitude(np.radians(29.0), 0.0)
    g1 = earth.gravity_magnitude(np.radians(29.0), 1000.0)
    assert (g0 - g1) / 1000.0 == pytest.approx(3.086e-6, rel=3e-3)
    g = earth.gravity_n(np.radians([0.0, 29.0]), np.array([0.0, 1000.0]))
    assert g.shape == (2, 3) and np.all(g[:, :2] == 0) and np.all(g[:, 2] < -9.7)


def test_radii():
    R_M, R_N = earth.radii(np.array([0.0, np.pi / 2]))
    assert R_N[0] == pytest.approx(earth.A, rel=1e-15)
    assert R_M[0] == pytest.approx(earth.B**2 / earth.A, rel=1e-12)
    assert R_M[1] == pytest.approx(earth.A**2 / earth.B, rel=1e-12)
    assert R_N[1] == pytest.approx(earth.A**2 / earth.B, rel=1e-12)


def test_rates_and_mpv():
    lat = np.radians(29.0)
    w = earth.omega_ie_n(lat)
    assert np.linalg.norm(w) == pytest.approx(7.292115e-5, rel=1e-12)
    assert w[0] == 0 and w[2] / w[1] == pytest.approx(np.tan(lat))
    v = np.array([30.0, 40.0, 1.0])
    wen = earth.omega_en_n(lat, 1000.0, v)
    R_M, R_N = earth.radii(lat)
    assert wen[0] == pytest.approx(-40.0 / (R_M + 1000.0))
    assert wen[1] == pytest.approx(30.0 / (R_N + 1000.0))
    dp = earth.Mpv(lat, 1000.0) @ v
    assert dp[0] == pytest.approx(40.0 / (R_M + 1000.0)) and dp[2] == 1.0


def test_ecef_and_C_en():
    r = earth.geodetic_to_ecef(0.0, 0.0, 0.0)
    assert np.allclose(r, [earth.A, 0, 0])
    r = earth.geodetic_to_ecef(np.pi / 2, 0.0, 0.0)
    assert np.allclose(r, [0, 0, earth.B], atol=1e-6)
    C = earth.C_en(np.radians(29.0), np.radians(-95.0))
    assert np.allclose(C @ C.T, np.eye(3))
    up = C @ [0, 0, 1.0]
    # the up axis is the ellipsoid normal: finite difference of the ECEF position with height
    d = earth.geodetic_to_ecef(np.radians(29.0), np.radians(-95.0), 1.0) - earth.geodetic_to_ecef(np.radians(29.0), np.radians(-95.0), 0.0)
    assert np.allclose(up, d, atol=1e-9)
