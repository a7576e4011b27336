"""IMU truth synthesis: JSBSim samples to truth in flightnav's frames, and exact IMU increments.

Truth (:func:`truth_from_raw`)
    JSBSim's geodetic position, NED velocity, Euler angles, inertial body rates and CG load
    factors become, in SI: ``lat_rad, lon_rad, h_m`` (WGS-84), ``v_n`` (ENU), ``q_nb`` and
    ``euler_rad`` (body Right-Forward-Up to ENU, see :mod:`nav`), ``omega_ib_b`` and ``f_b``
    (RFU). JSBSim's frames are NED and FRD: ``x_RFU = [y_FRD, x_FRD, -z_FRD]``, and its
    Euler angles (phi, theta, psi) are our (roll, pitch, heading).

    ``f_b`` is made consistent with the navigation's gravity model: JSBSim's world has J2
    gravitation plus the centrifugal term, the SINS uses WGS-84 normal gravity, and the two
    differ by up to ~6e-5 m/s^2 (docs/paper.md). The sensed force of the same trajectory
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

import math

import numpy as np
from numba import njit

from flightnav.nav import attitude as att
from flightnav.nav import earth
from flightnav.nav import kernels as K
from flightnav.nav.sins import midpoint_terms

from .aircraft import ALT_FT, FT, G0, LAT, LON, NX, NY, NZ, PHI, PSI, THETA, VD_FPS, VE_FPS, VN_FPS, P, Q, R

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


@njit(cache=True, nogil=True)  # nogil: run by the flight loop's sink thread (app.loop)
def _truth_kernel(raw, nxyz, lat, lon, h, v_n, q_nb, euler, omega, f_b):
    """Compiled body of :func:`truth_from_raw` (same equations, one row at a time)."""
    two_pi = 2.0 * math.pi
    w2 = K.OMEGA_IE * K.OMEGA_IE
    for i in range(raw.shape[0]):
        la, lo, hh = raw[i, 0], raw[i, 1], raw[i, 2] * FT
        lat[i], lon[i], h[i] = la, lo, hh
        v_n[i, 0], v_n[i, 1], v_n[i, 2] = raw[i, 4] * FT, raw[i, 3] * FT, -raw[i, 5] * FT
        r, p, y = raw[i, 6], raw[i, 7], raw[i, 8] % two_pi
        euler[i, 0], euler[i, 1], euler[i, 2] = r, p, y
        # q_nb = qz(-heading) * qx(pitch) * qy(roll)
        cz, sz = math.cos(-0.5 * y), math.sin(-0.5 * y)
        cx, sx = math.cos(0.5 * p), math.sin(0.5 * p)
        cy, sy = math.cos(0.5 * r), math.sin(0.5 * r)
        q = K.q_mult(cz, 0.0, 0.0, sz, cx, sx, 0.0, 0.0)
        q = K.q_mult(q[0], q[1], q[2], q[3], cy, 0.0, sy, 0.0)
        nq = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        sgn = -1.0 / nq if q[0] < 0.0 else 1.0 / nq
        q0, q1, q2, q3 = q[0] * sgn, q[1] * sgn, q[2] * sgn, q[3] * sgn
        q_nb[i, 0], q_nb[i, 1], q_nb[i, 2], q_nb[i, 3] = q0, q1, q2, q3
        omega[i, 0], omega[i, 1], omega[i, 2] = raw[i, 10], raw[i, 9], -raw[i, 11]
        # JSBSim gravity (J2 + centrifugal) minus normal gravity, in ENU
        sl, cl, so, co = math.sin(la), math.cos(la), math.sin(lo), math.cos(lo)
        R_M, R_N = K.radii(la)
        x, yy, z = (R_N + hh) * cl * co, (R_N + hh) * cl * so, (R_N * (1.0 - K.E2) + hh) * sl
        r2 = x * x + yy * yy + z * z
        z2 = z * z / r2
        c = 1.5 * _J2 * K.A * K.A / r2
        k = -_GM / (r2 * math.sqrt(r2))
        gx = k * x * (1.0 + c * (1.0 - 5.0 * z2)) + w2 * x
        gy = k * yy * (1.0 + c * (1.0 - 5.0 * z2)) + w2 * yy
        gz = k * z * (1.0 + c * (3.0 - 5.0 * z2))
        dgE = -so * gx + co * gy
        dgN = -sl * co * gx - sl * so * gy + cl * gz
        dgU = cl * co * gx + cl * so * gy + sl * gz + K.gravity_magnitude(la, hh)
        C = K.q_to_dcm(q0, q1, q2, q3)
        f_b[i, 0] = G0 * nxyz[i, 1] + C[0][0] * dgE + C[1][0] * dgN + C[2][0] * dgU
        f_b[i, 1] = G0 * nxyz[i, 0] + C[0][1] * dgE + C[1][1] * dgN + C[2][1] * dgU
        f_b[i, 2] = G0 * nxyz[i, 2] + C[0][2] * dgE + C[1][2] * dgN + C[2][2] * dgU


def truth_from_raw_fast(raw: np.ndarray, time_s: np.ndarray, n_raw: np.ndarray | None = None) -> dict:
    """Compiled :func:`truth_from_raw` (same arguments and result, to rounding)."""
    raw = np.ascontiguousarray(raw, dtype=float)
    n = raw.shape[0]
    nxyz = np.ascontiguousarray(raw[:, NX : NZ + 1] if n_raw is None else n_raw, dtype=float)
    out = {
        "time_s": np.asarray(time_s, dtype=float),
        "lat_rad": np.empty(n),
        "lon_rad": np.empty(n),
        "h_m": np.empty(n),
        "v_n": np.empty((n, 3)),
        "q_nb": np.empty((n, 4)),
        "euler_rad": np.empty((n, 3)),
        "omega_ib_b": np.empty((n, 3)),
        "f_b": np.empty((n, 3)),
    }
    _truth_kernel(raw, nxyz, out["lat_rad"], out["lon_rad"], out["h_m"], out["v_n"], out["q_nb"], out["euler_rad"], out["omega_ib_b"], out["f_b"])
    return out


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
        dtheta = np.empty((2 * m, 3))
        dv = np.empty((2 * m, 3))
        self._a_n = K.invert_pairs(
            np.ascontiguousarray(buf["lat_rad"][:end]), np.ascontiguousarray(buf["h_m"][:end]),
            np.ascontiguousarray(buf["v_n"][:end]), np.ascontiguousarray(buf["q_nb"][:end]), self._a_n, self.ts, dtheta, dv,
        )
        released = {k: v[start:end].copy() for k, v in buf.items()}
        imu = {"time_s": buf["time_s"][1:end].copy(), "dtheta_b": dtheta, "dv_b": dv}
        self._carry = {k: v[end - 1 :] for k, v in buf.items()}
        self._carry_released = True
        return released, imu

    def feed_raw(self, raw: np.ndarray, time_s: np.ndarray, n_raw: np.ndarray) -> tuple[dict | None, dict | None]:
        """:meth:`feed` of ``truth_from_raw_fast(raw, time_s, n_raw)``, fused and cheaper.

        The flight loop's path: the rows not yet consumed are kept *raw* (at most two), so a
        call concatenates three arrays instead of nine, converts with the compiled kernel and
        returns views of fresh arrays instead of copies. Results are bit-identical to
        :meth:`feed` on the converted rows (same kernels, row by row); do not mix the two
        methods on one synthesizer.

        Parameters
        ----------
        raw : (n, 15)
            Raw JSBSim rows at the IMU rate (``flightmodel.aircraft.SAMPLE_PROPERTIES``).
        time_s : (n,)
            Their simulation times, s.
        n_raw : (n, 3)
            The load factors to use for each row (the next simulation step's).
        """
        if self._carry is not None:
            c_raw, c_t, c_n = self._carry
            raw = np.concatenate([c_raw, raw])
            time_s = np.concatenate([c_t, time_s])
            n_raw = np.concatenate([c_n, n_raw])
        n = raw.shape[0]
        m = (n - 1) // 2
        first = not self._carry_released
        if m == 0:
            self._carry = (raw, time_s, n_raw)
            if first and n >= 1:
                # the very first row of a flight is released on its own
                self._carry_released = True
                return truth_from_raw_fast(raw[:1], time_s[:1], n_raw[:1]), None
            return None, None
        end = 2 * m + 1
        truth = truth_from_raw_fast(raw[:end], time_s[:end], n_raw[:end])
        dtheta = np.empty((2 * m, 3))
        dv = np.empty((2 * m, 3))
        self._a_n = K.invert_pairs(truth["lat_rad"], truth["h_m"], truth["v_n"], truth["q_nb"], self._a_n, self.ts, dtheta, dv)
        if not first:
            truth = {k: v[1:] for k, v in truth.items()}
        imu = {"time_s": truth["time_s"] if not first else truth["time_s"][1:], "dtheta_b": dtheta, "dv_b": dv}
        self._carry = (raw[end - 1 :], time_s[end - 1 :], n_raw[end - 1 :])
        self._carry_released = True
        return truth, imu
