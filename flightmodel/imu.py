"""IMU truth synthesis: JSBSim samples to truth in flightnav's frames, and exact IMU increments.

Truth (:func:`truth_from_raw`)
    JSBSim's geodetic position, NED velocity, Euler angles, inertial body rates and CG load
    factors become, in SI: ``lat_rad, lon_rad, h_m`` (WGS-84), ``v_n`` (ENU), ``q_nb`` and
    ``euler_rad`` (body Right-Forward-Up to ENU, see :mod:`nav`), ``omega_ib_b`` and ``f_b``
    (RFU). JSBSim's frames are NED and FRD: ``x_RFU = [y_FRD, x_FRD, -z_FRD]``, and its
    Euler angles (phi, theta, psi) are our (roll, pitch, heading).

    ``f_b`` is made consistent with the navigation's gravity model: JSBSim's world has J2
    gravitation plus the centrifugal term, the SINS uses WGS-84 normal gravity, and the two
    differ by up to ~6e-5 m/s^2 (../shared/NOTES.md). The sensed force of the same trajectory
    in a normal-gravity world is ``f_b = f_b_JSBSim + C_bn (g_JSBSim_n - g_normal_n)``.

Increments (:class:`ImuSynthesizer`)
    ``dtheta_b`` and ``dv_b`` are obtained by *inverting* flightnav's SINS algorithm
    (:mod:`nav.sins`) on the truth trajectory, as PSINS's ``av2imu`` and pyins's
    ``generate_imu`` do. For each pair of IMU intervals ``(a, b), (b, c)`` (pairs start at IMU
    row 0): the pair's rotation vector is ``phi = q2rv(q_a* ⊗ rv2q(zeta) ⊗ q_c)`` (removing
    the n-frame rotation ``zeta`` the SINS will apply); the first increment is the body
    rotation of the first half, ``dth1 = q2rv(q_a* ⊗ rv2q(zeta/2) ⊗ q_b)``; the second solves
    ``(I + 2/3 [dth1 x]) dth2 = phi - dth1``. The velocity increments invert steps 4 and 3 of
    :mod:`nav.sins` the same way: ``dv = C_bn (I - [zeta/2 x])^-1 (v_c - v_a - g_cc T)``,
    ``dv1`` from the first half alone and ``dv2`` from the linear system of the sculling
    terms. A SINS running :mod:`nav.sins` on these increments reproduces the truth attitude
    and velocity at every pair end to rounding; its position follows the truth to the
    difference between JSBSim's position integration and the SINS's trapezoid (micrometres).

    Error of the method, seen as a sensor: the increments differ from the exact integrals of
    the true rates by the two-sample algorithm's own truncation error (what the algorithm
    would have made of the true rates), i.e. the synthesized IMU is the one for which the
    two-sample algorithm is exact; a single-sample SINS on the same data shows the coning
    error it would show on a real IMU, up to that difference. ``bench/imu_consistency.py``
    measures it against JSBSim's rates.
"""

from __future__ import annotations

import numpy as np

from nav import attitude as att
from nav import earth
from nav.sins import midpoint_terms

from .aircraft import ALT_FT, FT, G0, LAT, LON, NX, NY, NZ, P, PHI, PSI, Q, R, THETA, VD_FPS, VE_FPS, VN_FPS

# JSBSim 1.3 gravitation (FGInertial): WGS-84 GM and J2, spherical harmonic degree 2.
_J2 = 1.08262982e-3
_GM = 14.0764417572e15 * FT**3


def jsbsim_gravitation_e(lat, lon, h):
    """JSBSim's gravitation (J2 field, no centrifugal term) in ECEF, m/s^2, (..., 3).

    ``g = -GM/r^3 [x (1 + c (1 - 5 z^2/r^2)), y (1 + c (1 - 5 z^2/r^2)), z (1 + c (3 - 5 z^2/r^2))]``
    with ``c = 3/2 J2 (a/r)^2`` (Vallado, *Fundamentals of Astrodynamics and Applications*,
    4th ed., eq. 8-25), JSBSim 1.3's ``FGInertial::GetGravityJ2`` constants.
    """
    r_e = earth.geodetic_to_ecef(lat, lon, h)
    r2 = np.einsum("...i,...i->...", r_e, r_e)
    z2 = r_e[..., 2] ** 2 / r2
    c = 1.5 * _J2 * earth.A**2 / r2
    k = -_GM / (r2 * np.sqrt(r2))
    kxy = (k * (1.0 + c * (1.0 - 5.0 * z2)))[..., None]
    kz = k * (1.0 + c * (3.0 - 5.0 * z2))
    return np.concatenate([kxy * r_e[..., :2], (kz * r_e[..., 2])[..., None]], axis=-1)


def jsbsim_gravity_n(lat, lon, h):
    """Gravity of JSBSim's world (J2 gravitation + centrifugal) in ENU, m/s^2, (..., 3)."""
    r_e = earth.geodetic_to_ecef(lat, lon, h)
    g_e = jsbsim_gravitation_e(lat, lon, h)
    g_e[..., :2] += earth.OMEGA_IE**2 * r_e[..., :2]
    return np.einsum("...ji,...j->...i", earth.C_en(lat, lon), g_e)


def truth_from_raw(raw: np.ndarray, time_s: np.ndarray, n_raw: np.ndarray | None = None) -> dict:
    """Convert raw JSBSim sample rows to flightnav truth (SI, ENU / RFU).

    Parameters
    ----------
    raw : (n, 15)
        Rows of ``flightmodel.aircraft.SAMPLE_PROPERTIES``.
    time_s : (n,)
        Simulation time of each row, s.
    n_raw : (n, 3), optional
        Load factors ``Nx, Ny, Nz`` to use instead of the row's own (they are computed by
        JSBSim one step late; the caller passes the next row's).

    Returns
    -------
    dict
        ``time_s, lat_rad, lon_rad, h_m`` (n,), ``v_n`` (n, 3), ``q_nb`` (n, 4) wxyz,
        ``euler_rad`` (n, 3) roll, pitch, heading, ``omega_ib_b``, ``f_b`` (n, 3) RFU.
    """
    raw = np.asarray(raw, dtype=float)
    lat, lon, h = raw[:, LAT], raw[:, LON], raw[:, ALT_FT] * FT
    v_n = np.stack([raw[:, VE_FPS], raw[:, VN_FPS], -raw[:, VD_FPS]], axis=-1) * FT
    euler = np.stack([raw[:, PHI], raw[:, THETA], np.mod(raw[:, PSI], 2.0 * np.pi)], axis=-1)
    C_nb = att.euler_to_dcm(euler)
    q_nb = att.dcm_to_q(C_nb)
    omega_ib_b = np.stack([raw[:, Q], raw[:, P], -raw[:, R]], axis=-1)
    nxyz = raw[:, [NX, NY, NZ]] if n_raw is None else np.asarray(n_raw, dtype=float)
    # f_FRD = g0 [Nx, Ny, -Nz]  ->  f_RFU = g0 [Ny, Nx, Nz]
    f_b_jsb = G0 * np.stack([nxyz[:, 1], nxyz[:, 0], nxyz[:, 2]], axis=-1)
    dg_n = jsbsim_gravity_n(lat, lon, h) - earth.gravity_n(lat, h)
    f_b = f_b_jsb + np.einsum("nji,nj->ni", C_nb, dg_n)
    return {
        "time_s": np.asarray(time_s, dtype=float),
        "lat_rad": lat,
        "lon_rad": lon,
        "h_m": h,
        "v_n": v_n,
        "q_nb": q_nb,
        "euler_rad": euler,
        "omega_ib_b": omega_ib_b,
        "f_b": f_b,
    }


def _solve_I_plus_skew(a, y):
    """Solve ``(I + [a x]) x = y`` row-wise: ``x = (y - a x y + (a.y) a) / (1 + |a|^2)``."""
    ay = np.einsum("...i,...i->...", a, y)[..., None]
    return (y - np.cross(a, y) + ay * a) / (1.0 + np.einsum("...i,...i->...", a, a))[..., None]


def invert_pairs(lat, lon, h, v_n, q_nb, a_n_prev, ts):
    """Exact IMU increments for consecutive pairs of intervals (vectorized over pairs).

    Parameters
    ----------
    lat, lon, h : (2m+1,)
        Truth position at the IMU sample times of m pairs (rows 0, 2, ... are pair ends).
    v_n : (2m+1, 3)
        Truth ENU velocity, m/s.
    q_nb : (2m+1, 4)
        Truth attitude, wxyz.
    a_n_prev : (3,)
        The SINS's acceleration from the pair before the first (zeros at the flight start).
    ts : float
        IMU interval, s.

    Returns
    -------
    dtheta_b, dv_b : (2m, 3)
        Increments, rad and m/s, body RFU.
    a_n_last : (3,)
        The SINS acceleration of the last pair (carry to the next call).
    """
    T = 2.0 * ts
    a, b, c = slice(0, -1, 2), slice(1, None, 2), slice(2, None, 2)
    v_a, v_b, v_c = v_n[a], v_n[b], v_n[c]
    m = v_a.shape[0]
    # the SINS's extrapolation uses the previous pair's acceleration, (v_a - v_{a-2}) / T
    a_prev = np.empty((m, 3))
    a_prev[0] = a_n_prev
    a_prev[1:] = (v_c[:-1] - v_a[:-1]) / T
    w_in, g_cc, _ = midpoint_terms(lat[a], lon[a], h[a], v_a, a_prev, T)
    zeta = w_in * T
    qa_conj = att.q_conj(q_nb[a])
    phi = att.q_to_rv(att.q_mult(att.q_mult(qa_conj, att.rv_to_q(zeta)), q_nb[c]))
    th1 = att.q_to_rv(att.q_mult(att.q_mult(qa_conj, att.rv_to_q(0.5 * zeta)), q_nb[b]))
    th2 = _solve_I_plus_skew((2.0 / 3.0) * th1, phi - th1)
    C_bn = np.swapaxes(att.q_to_dcm(q_nb[a]), -1, -2)
    # (I - [z x])^-1 y = solve with -z
    dv_sf = _solve_I_plus_skew(-0.5 * zeta, v_c - v_a - g_cc * T)
    dv_pair = np.einsum("nij,nj->ni", C_bn, dv_sf)
    w1 = np.einsum("nij,nj->ni", C_bn, _solve_I_plus_skew(-0.25 * zeta, v_b - v_a - g_cc * (0.5 * T)))
    dv1 = _solve_I_plus_skew(0.5 * th1, w1)
    s_th = th1 + th2
    rhs = dv_pair - dv1 - 0.5 * np.cross(s_th, dv1) - (2.0 / 3.0) * np.cross(dv1, th2)
    dv2 = _solve_I_plus_skew(0.5 * s_th + (2.0 / 3.0) * th1, rhs)
    dtheta = np.empty((2 * m, 3))
    dv = np.empty((2 * m, 3))
    dtheta[0::2], dtheta[1::2] = th1, th2
    dv[0::2], dv[1::2] = dv1, dv2
    a_last = (v_c[-1] - v_a[-1]) / T
    return dtheta, dv, a_last


class ImuSynthesizer:
    """Streaming IMU synthesis: feed truth blocks at the IMU rate, get increments back.

    Increments exist for whole pairs only, so :meth:`feed` *releases* truth rows up to the
    end of the last completed pair, together with their increments, and keeps the rest for
    the next call. Over a flight the released truth has ``N`` rows and the increments
    ``N - 1`` (row ``j`` covers truth rows ``j`` and ``j + 1``); an unpaired last interval at
    the end of a flight is dropped with its final truth row.

    Parameters
    ----------
    imu_rate_hz : float
        IMU sample rate.
    """

    method = "exact inversion of the flightnav two-sample SINS (nav.sins) on the JSBSim truth"
    pairing = "two-sample pairs start at IMU row 0: (0, 1), (2, 3), ..."

    def __init__(self, imu_rate_hz: float):
        self.ts = 1.0 / float(imu_rate_hz)
        self._carry: dict | None = None  # truth rows not yet consumed, starting at a pair start
        self._carry_released = False  # whether the carry's first row was already released
        self._a_n = np.zeros(3)

    def feed(self, truth: dict) -> tuple[dict | None, dict | None]:
        """Add truth rows (dict of arrays, as :func:`truth_from_raw`).

        Returns
        -------
        truth, imu : dict or None
            The truth rows released by this call and the increments ``{"time_s",
            "dtheta_b", "dv_b"}`` that end at them (None when nothing is released).
        """
        if self._carry is None:
            buf = {k: np.asarray(v) for k, v in truth.items()}
        else:
            buf = {k: np.concatenate([self._carry[k], truth[k]]) for k in self._carry}
        n = buf["time_s"].shape[0]
        m = (n - 1) // 2
        start = 1 if self._carry_released else 0
        if m == 0:
            if not self._carry_released and n >= 1:
                # the very first row of a flight is released on its own
                self._carry = buf
                self._carry_released = True
                return {k: v[:1].copy() for k, v in buf.items()}, None
            self._carry = buf
            return None, None
        end = 2 * m + 1
        dtheta, dv, self._a_n = invert_pairs(
            buf["lat_rad"][:end], buf["lon_rad"][:end], buf["h_m"][:end], buf["v_n"][:end], buf["q_nb"][:end], self._a_n, self.ts
        )
        released = {k: v[start:end].copy() for k, v in buf.items()}
        imu = {"time_s": buf["time_s"][1:end].copy(), "dtheta_b": dtheta, "dv_b": dv}
        self._carry = {k: v[end - 1 :] for k, v in buf.items()}
        self._carry_released = True
        return released, imu
