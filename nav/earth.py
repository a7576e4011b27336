"""WGS-84 Earth model: radii of curvature, Earth and transport rates, normal gravity.

All functions are vectorized: scalars or ``(n,)`` arrays in, matching shapes out; vectors
resolved in the East-North-Up n frame come out with a trailing axis of 3.

Sources: NIMA TR8350.2 (WGS-84, 3rd ed., 2000), ch. 3-4; Titterton & Weston, *Strapdown
Inertial Navigation Technology*, 2nd ed., §3.4 (radii, eqs. 3.83-3.84) and §3.5 (gravity);
Qin Yongyuan, *Inertial Navigation*, 2nd ed., §9.2.
"""

from __future__ import annotations

import numpy as np

from .units import G0  # noqa: F401  (standard gravity, for unit conversions such as g and mg: earth.G0)

#: WGS-84 semi-major axis, m.
A = 6378137.0
#: WGS-84 flattening.
F = 1.0 / 298.257223563
#: WGS-84 semi-minor axis, m.
B = A * (1.0 - F)
#: First eccentricity squared.
E2 = F * (2.0 - F)
#: WGS-84 Earth rotation rate, rad/s.
OMEGA_IE = 7.292115e-5
#: WGS-84 geocentric gravitational constant, m^3/s^2.
GM = 3.986004418e14
#: Normal gravity at the equator and at the poles, m/s^2 (TR8350.2 Table 3.4).
GAMMA_E = 9.7803253359
GAMMA_P = 9.8321849378
#: Somigliana's constant k = (b gamma_p - a gamma_e) / (a gamma_e).
K_SOMIGLIANA = (B * GAMMA_P - A * GAMMA_E) / (A * GAMMA_E)
#: m = omega^2 a^2 b / GM (TR8350.2 eq. 4-3 parameter).
M_GRAV = OMEGA_IE**2 * A**2 * B / GM


def radii(lat):
    """Meridian and prime-vertical radii of curvature.

    Parameters
    ----------
    lat : float or (n,) array
        Geodetic latitude, rad.

    Returns
    -------
    R_M, R_N : same shape as ``lat``
        ``R_M = a (1 - e^2) / (1 - e^2 sin^2 L)^(3/2)``,
        ``R_N = a / sqrt(1 - e^2 sin^2 L)`` (Titterton & Weston eqs. 3.83, 3.84), m.
    """
    s2 = np.sin(lat) ** 2
    w = 1.0 - E2 * s2
    R_N = A / np.sqrt(w)
    R_M = R_N * (1.0 - E2) / w
    return R_M, R_N


def omega_ie_n(lat):
    """Earth rotation rate resolved in ENU: ``[0, W cos L, W sin L]``, rad/s, shape (..., 3)."""
    lat = np.asarray(lat, dtype=float)
    return np.stack([np.zeros_like(lat), OMEGA_IE * np.cos(lat), OMEGA_IE * np.sin(lat)], axis=-1)


def omega_en_n(lat, h, v_n):
    """Transport rate of the ENU frame over the Earth, rad/s, shape (..., 3).

    ``[-v_N/(R_M+h), v_E/(R_N+h), v_E tan L/(R_N+h)]`` (Qin eq. 9.2.9).

    Parameters
    ----------
    lat, h : float or (n,)
        Geodetic latitude (rad) and ellipsoidal height (m).
    v_n : (3,) or (n, 3)
        Velocity relative to the Earth, ENU, m/s.
    """
    v_n = np.asarray(v_n, dtype=float)
    R_M, R_N = radii(lat)
    ve, vn = v_n[..., 0], v_n[..., 1]
    rn = R_N + h
    return np.stack([-vn / (R_M + h), ve / rn, ve * np.tan(lat) / rn], axis=-1)


def gravity_n(lat, h):
    """WGS-84 normal gravity in ENU (plumb-bob gravity: gravitation plus centrifugal).

    Somigliana's closed formula on the ellipsoid,
    ``g0 = g_e (1 + k sin^2 L) / sqrt(1 - e^2 sin^2 L)`` (TR8350.2 eq. 4-1), with the
    second-order free-air height correction
    ``g = g0 [1 - 2/a (1 + f + m - 2 f sin^2 L) h + 3 h^2 / a^2]`` (TR8350.2 eq. 4-3).
    The direction is taken along the ellipsoid normal (the deflection of normal gravity with
    height, under 1e-7 g at aircraft altitudes, is neglected, by the SINS and the IMU
    synthesis alike).

    Parameters
    ----------
    lat : float or (n,)
        Geodetic latitude, rad.
    h : float or (n,)
        Height above the ellipsoid, m.

    Returns
    -------
    g_n : (..., 3)
        ``[0, 0, -g]``, m/s^2.
    """
    g = gravity_magnitude(lat, h)
    z = np.zeros_like(g)
    return np.stack([z, z, -g], axis=-1)


def gravity_magnitude(lat, h):
    """Magnitude of normal gravity (see :func:`gravity_n`), m/s^2."""
    lat = np.asarray(lat, dtype=float)
    h = np.asarray(h, dtype=float)
    s2 = np.sin(lat) ** 2
    g0 = GAMMA_E * (1.0 + K_SOMIGLIANA * s2) / np.sqrt(1.0 - E2 * s2)
    return g0 * (1.0 - 2.0 / A * (1.0 + F + M_GRAV - 2.0 * F * s2) * h + 3.0 * h**2 / A**2)


def geodetic_to_ecef(lat, lon, h):
    """Geodetic coordinates to ECEF position, m, shape (..., 3) (TR8350.2 eq. 4-14)."""
    lat = np.asarray(lat, dtype=float)
    _, R_N = radii(lat)
    cl = np.cos(lat)
    return np.stack(
        [(R_N + h) * cl * np.cos(lon), (R_N + h) * cl * np.sin(lon), (R_N * (1.0 - E2) + h) * np.sin(lat)],
        axis=-1,
    )


def C_en(lat, lon):
    """DCM taking ENU vectors to ECEF, shape (..., 3, 3): columns are E, N, U in e."""
    lat = np.asarray(lat, dtype=float)
    lon = np.asarray(lon, dtype=float)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    z = np.zeros_like(sl)
    east = np.stack([-so, co, z], axis=-1)
    north = np.stack([-sl * co, -sl * so, cl], axis=-1)
    up = np.stack([cl * co, cl * so, sl], axis=-1)
    return np.stack([east, north, up], axis=-1)


def Mpv(lat, h):
    """Rates of (lat, lon, h) per unit ENU velocity, as the diagonal-free (n, 3, 3) matrix.

    ``[dlat, dlon, dh]/dt = Mpv @ v_n`` with ``Mpv = [[0, 1/(R_M+h), 0],
    [1/((R_N+h) cos L), 0, 0], [0, 0, 1]]`` (Qin eq. 9.2.13).
    """
    lat = np.asarray(lat, dtype=float)
    R_M, R_N = radii(lat)
    out = np.zeros(lat.shape + (3, 3))
    out[..., 0, 1] = 1.0 / (R_M + h)
    out[..., 1, 0] = 1.0 / ((R_N + h) * np.cos(lat))
    out[..., 2, 2] = 1.0
    return out
