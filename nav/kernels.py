"""Compiled (numba) scalar kernels of the Earth model, quaternion math and the SINS algorithm.

Hot loops that run millions of steps (the IMU synthesis of every flight, SINS replays) use
these; the numpy functions of :mod:`nav.earth`, :mod:`nav.attitude` and :mod:`nav.sins` are
their readable reference, and the tests hold the two to agree to rounding. Conventions and
equations are those modules' (wxyz quaternions, ENU, :mod:`nav.sins` steps 1-6).

Vectors travel as tuples of floats so nothing is allocated per call.

Every kernel of flightnav is compiled lazily, on its first call, for the argument types of
that call, and kept in numba's on-disk cache (``cache=True``: ``__pycache__`` beside the
sources, or ``NUMBA_CACHE_DIR``), so only the first command on a machine pays for compiling
what it calls (``bench/first_run.py`` measures it); the command line says so, once, when
that happens (:mod:`flightnav.app.compilenote`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import earth as _earth

A = _earth.A
E2 = _earth.E2
F = _earth.F
OMEGA_IE = _earth.OMEGA_IE
GAMMA_E = _earth.GAMMA_E
K_SOMIGLIANA = _earth.K_SOMIGLIANA
M_GRAV = _earth.M_GRAV
SMALL = 1e-8

# The small helpers below are plain compiled calls (LLVM inlines them into the kernels that
# call them); inlining them at numba's IR level made every kernel slower to compile.


@njit(cache=True)
def radii(lat):
    s = math.sin(lat)
    w = 1.0 - E2 * s * s
    R_N = A / math.sqrt(w)
    return R_N * (1.0 - E2) / w, R_N


@njit(cache=True)
def gravity_magnitude(lat, h):
    s2 = math.sin(lat) ** 2
    g0 = GAMMA_E * (1.0 + K_SOMIGLIANA * s2) / math.sqrt(1.0 - E2 * s2)
    return g0 * (1.0 - 2.0 / A * (1.0 + F + M_GRAV - 2.0 * F * s2) * h + 3.0 * h * h / (A * A))


@njit(cache=True)
def cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def q_mult(p0, p1, p2, p3, q0, q1, q2, q3):
    return (
        p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
        p0 * q1 + p1 * q0 + p2 * q3 - p3 * q2,
        p0 * q2 - p1 * q3 + p2 * q0 + p3 * q1,
        p0 * q3 + p1 * q2 - p2 * q1 + p3 * q0,
    )


@njit(cache=True)
def rv_to_q(x, y, z):
    a2 = x * x + y * y + z * z
    a = math.sqrt(a2)
    if a < SMALL:
        c = 1.0 - a2 / 8.0
        s = 0.5 - a2 / 48.0
    else:
        c = math.cos(0.5 * a)
        s = math.sin(0.5 * a) / a
    return c, s * x, s * y, s * z


@njit(cache=True)
def q_to_rv(w, x, y, z):
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n < 0.5 * SMALL:
        scale = 2.0 / w if w != 0.0 else 2.0
    else:
        scale = 2.0 * math.atan2(n, w) / n
    return scale * x, scale * y, scale * z


@njit(cache=True)
def q_to_dcm(w, x, y, z):
    return (
        (w * w + x * x - y * y - z * z, 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
        (2.0 * (x * y + w * z), w * w - x * x + y * y - z * z, 2.0 * (y * z - w * x)),
        (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z),
    )


@njit(cache=True)
def solve_I_plus_skew(a0, a1, a2, y0, y1, y2):
    """Solve ``(I + [a x]) x = y``: ``x = (y - a x y + (a.y) a) / (1 + |a|^2)``."""
    c0, c1, c2 = cross(a0, a1, a2, y0, y1, y2)
    ay = a0 * y0 + a1 * y1 + a2 * y2
    d = 1.0 + a0 * a0 + a1 * a1 + a2 * a2
    return (y0 - c0 + ay * a0) / d, (y1 - c1 + ay * a1) / d, (y2 - c2 + ay * a2) / d


@njit(cache=True)
def midpoint_terms(lat, h, v0, v1, v2, a0, a1, a2, T):
    """:func:`nav.sins.midpoint_terms` for one interval: (omega_in_n, g_cc, lat_mid, h_mid, v_mid)."""
    vm0 = v0 + a0 * 0.5 * T
    vm1 = v1 + a1 * 0.5 * T
    vm2 = v2 + a2 * 0.5 * T
    R_M, R_N = radii(lat)
    lat_m = lat + vm1 / (R_M + h) * 0.5 * T
    h_m = h + vm2 * 0.5 * T
    R_Mm, R_Nm = radii(lat_m)
    wie1 = OMEGA_IE * math.cos(lat_m)
    wie2 = OMEGA_IE * math.sin(lat_m)
    wen0 = -vm1 / (R_Mm + h_m)
    wen1 = vm0 / (R_Nm + h_m)
    wen2 = vm0 * math.tan(lat_m) / (R_Nm + h_m)
    c0, c1, c2 = cross(wen0, 2.0 * wie1 + wen1, 2.0 * wie2 + wen2, vm0, vm1, vm2)
    g = gravity_magnitude(lat_m, h_m)
    return (wen0, wie1 + wen1, wie2 + wen2), (-c0, -c1, -g - c2), lat_m, h_m


@njit(cache=True, nogil=True)  # nogil: run by the flight loop's sink thread (app.loop)
def invert_pairs(lat, h, v_n, q_nb, a_prev, ts, dtheta, dv):
    """Compiled :func:`flightmodel.imu.invert_pairs`: fill ``dtheta``, ``dv`` (2m, 3); return the last a_n."""
    T = 2.0 * ts
    m = (lat.shape[0] - 1) // 2
    ap0, ap1, ap2 = a_prev[0], a_prev[1], a_prev[2]
    for i in range(m):
        a, b, c = 2 * i, 2 * i + 1, 2 * i + 2
        if i > 0:
            ap0 = (v_n[a, 0] - v_n[a - 2, 0]) / T
            ap1 = (v_n[a, 1] - v_n[a - 2, 1]) / T
            ap2 = (v_n[a, 2] - v_n[a - 2, 2]) / T
        w_in, g_cc, _, _ = midpoint_terms(lat[a], h[a], v_n[a, 0], v_n[a, 1], v_n[a, 2], ap0, ap1, ap2, T)
        z0, z1, z2 = w_in[0] * T, w_in[1] * T, w_in[2] * T
        qa0, qa1, qa2, qa3 = q_nb[a, 0], -q_nb[a, 1], -q_nb[a, 2], -q_nb[a, 3]
        r = rv_to_q(z0, z1, z2)
        t = q_mult(qa0, qa1, qa2, qa3, r[0], r[1], r[2], r[3])
        t = q_mult(t[0], t[1], t[2], t[3], q_nb[c, 0], q_nb[c, 1], q_nb[c, 2], q_nb[c, 3])
        ph0, ph1, ph2 = q_to_rv(t[0], t[1], t[2], t[3])
        r = rv_to_q(0.5 * z0, 0.5 * z1, 0.5 * z2)
        t = q_mult(qa0, qa1, qa2, qa3, r[0], r[1], r[2], r[3])
        t = q_mult(t[0], t[1], t[2], t[3], q_nb[b, 0], q_nb[b, 1], q_nb[b, 2], q_nb[b, 3])
        t10, t11, t12 = q_to_rv(t[0], t[1], t[2], t[3])
        k = 2.0 / 3.0
        t20, t21, t22 = solve_I_plus_skew(k * t10, k * t11, k * t12, ph0 - t10, ph1 - t11, ph2 - t12)
        C = q_to_dcm(q_nb[a, 0], q_nb[a, 1], q_nb[a, 2], q_nb[a, 3])  # C_nb; use its transpose
        y = solve_I_plus_skew(
            -0.5 * z0, -0.5 * z1, -0.5 * z2,
            v_n[c, 0] - v_n[a, 0] - g_cc[0] * T, v_n[c, 1] - v_n[a, 1] - g_cc[1] * T, v_n[c, 2] - v_n[a, 2] - g_cc[2] * T,
        )
        dp0 = C[0][0] * y[0] + C[1][0] * y[1] + C[2][0] * y[2]
        dp1 = C[0][1] * y[0] + C[1][1] * y[1] + C[2][1] * y[2]
        dp2 = C[0][2] * y[0] + C[1][2] * y[1] + C[2][2] * y[2]
        y = solve_I_plus_skew(
            -0.25 * z0, -0.25 * z1, -0.25 * z2,
            v_n[b, 0] - v_n[a, 0] - g_cc[0] * 0.5 * T, v_n[b, 1] - v_n[a, 1] - g_cc[1] * 0.5 * T, v_n[b, 2] - v_n[a, 2] - g_cc[2] * 0.5 * T,
        )
        w10 = C[0][0] * y[0] + C[1][0] * y[1] + C[2][0] * y[2]
        w11 = C[0][1] * y[0] + C[1][1] * y[1] + C[2][1] * y[2]
        w12 = C[0][2] * y[0] + C[1][2] * y[1] + C[2][2] * y[2]
        d10, d11, d12 = solve_I_plus_skew(0.5 * t10, 0.5 * t11, 0.5 * t12, w10, w11, w12)
        s0, s1, s2 = t10 + t20, t11 + t21, t12 + t22
        e0, e1, e2 = cross(s0, s1, s2, d10, d11, d12)
        f0, f1, f2 = cross(d10, d11, d12, t20, t21, t22)
        d20, d21, d22 = solve_I_plus_skew(
            0.5 * s0 + k * t10, 0.5 * s1 + k * t11, 0.5 * s2 + k * t12,
            dp0 - d10 - 0.5 * e0 - k * f0, dp1 - d11 - 0.5 * e1 - k * f1, dp2 - d12 - 0.5 * e2 - k * f2,
        )
        dtheta[a, 0], dtheta[a, 1], dtheta[a, 2] = t10, t11, t12
        dtheta[b, 0], dtheta[b, 1], dtheta[b, 2] = t20, t21, t22
        dv[a, 0], dv[a, 1], dv[a, 2] = d10, d11, d12
        dv[b, 0], dv[b, 1], dv[b, 2] = d20, d21, d22
    last = np.empty(3)
    if m > 0:
        for j in range(3):
            last[j] = (v_n[2 * m, j] - v_n[2 * m - 2, j]) / T
    else:
        for j in range(3):  # (not last[:] = a_prev: an array assigned to a slice compiles
            last[j] = a_prev[j]  # numba's shape-mismatch message, seconds on a cold cache)
    return last


#: Slots of the SINS state vector of :func:`sins_run` (see :class:`nav.sins.Sins`).
S_LAT, S_LON, S_H = 0, 1, 2
S_V = slice(3, 6)  # ENU velocity, m/s
S_Q = slice(6, 10)  # q_nb, wxyz
S_A = slice(10, 13)  # the last update's ENU acceleration a_n (mid-interval extrapolation), m/s^2
S_DA = 13  # vertical-loop acceleration correction (third-order baro loop integrator), m/s^2
S_GYRO = slice(14, 17)  # gyro error compensation subtracted from the rates, rad/s, body
S_ACC = slice(17, 20)  # accelerometer error compensation subtracted from f_b, m/s^2, body
N_STATE = 20

#: Attitude algorithms of :func:`sins_run`.
TWO_SAMPLE, SINGLE_SAMPLE = 0, 1
#: Vertical channel modes of :func:`sins_run`.
V_FREE, V_HEIGHT_AID, V_BARO = 0, 1, 2


@njit(cache=True)
def sins_run(state, dtheta, dv, ts, algorithm, vertical, k1, k2, k3, h_ref, vu_ref, pos, vel, quat, f_n):
    """Run the SINS over consecutive pairs of increments, updating ``state`` in place.

    Parameters
    ----------
    state : (N_STATE,)
        Navigation state, slots ``S_*``: position, velocity, attitude, the last acceleration,
        the baro-loop correction and the sensor compensation. Read at the start, written back
        at the end (a caller applies Kalman-filter feedback to it between calls).
    dtheta, dv : (2m, 3)
        Increments, rad and m/s, body frame; pairs start at row 0.
    ts : float
        IMU interval, s; one update spans ``T = 2 ts``.
    algorithm : int
        ``TWO_SAMPLE`` (coning-compensated rotation vector, :mod:`nav.sins` step 3) or
        ``SINGLE_SAMPLE`` (each increment applied as a plain quaternion increment,
        ``q ⊗ rv2q(dth1) ⊗ rv2q(dth2)``; velocity unchanged).
    vertical : int
        ``V_FREE`` (unaided), ``V_HEIGHT_AID`` (height replaced by ``h_ref`` after each update,
        and the vertical velocity by ``vu_ref`` when given: a height reset alone leaves the
        vertical velocity error free, whose Coriolis coupling ``2 Omega_N dv_U`` shortens the
        Schuler period by ~0.3%) or ``V_BARO`` (third-order loop on ``dh = h - h_ref``:
        ``h -= k1 dh T``, ``v_U -= (k2 dh + da) T``, ``da += k3 dh T``; see
        :class:`nav.sins.Sins`).
    k1, k2, k3 : float
        Baro-loop gains, 1/s, 1/s^2, 1/s^3.
    h_ref : (m,) or (0,)
        Reference height at each pair end (m) for the aided modes.
    vu_ref : (m,) or (0,)
        Reference vertical velocity at each pair end (m/s), imposed by ``V_HEIGHT_AID``.
    pos, vel, quat : (m, 3), (m, 3), (m, 4)
        Outputs: (lat, lon, h), ENU velocity and ``q_nb`` at each pair end.
    f_n : (m, 3) or (0, 3)
        Output if not empty: the mean specific force of each update resolved in n,
        ``C_nb dv_b / T`` (compensated, before the n-frame rotation term), m/s^2; what an
        error-state filter's ``F`` needs.
    """
    T = 2.0 * ts
    want_f = f_n.shape[0] > 0
    m = dtheta.shape[0] // 2
    la, lo, hh = state[0], state[1], state[2]
    v_0, v_1, v_2 = state[3], state[4], state[5]
    q_0, q_1, q_2, q_3 = state[6], state[7], state[8], state[9]
    a0, a1, a2 = state[10], state[11], state[12]
    da = state[13]
    bg0, bg1, bg2 = state[14] * ts, state[15] * ts, state[16] * ts
    ba0, ba1, ba2 = state[17] * ts, state[18] * ts, state[19] * ts
    k = 2.0 / 3.0
    for i in range(m):
        x1, y1, z1 = dtheta[2 * i, 0] - bg0, dtheta[2 * i, 1] - bg1, dtheta[2 * i, 2] - bg2
        x2, y2, z2 = dtheta[2 * i + 1, 0] - bg0, dtheta[2 * i + 1, 1] - bg1, dtheta[2 * i + 1, 2] - bg2
        u1, w1, s1 = dv[2 * i, 0] - ba0, dv[2 * i, 1] - ba1, dv[2 * i, 2] - ba2
        u2, w2, s2 = dv[2 * i + 1, 0] - ba0, dv[2 * i + 1, 1] - ba1, dv[2 * i + 1, 2] - ba2
        w_in, g_cc, lat_m, h_m = midpoint_terms(la, hh, v_0, v_1, v_2, a0, a1, a2, T)
        # sculling (both algorithms) and coning (two-sample)
        st0, st1, st2 = x1 + x2, y1 + y2, z1 + z2
        sv0, sv1, sv2 = u1 + u2, w1 + w2, s1 + s2
        r0, r1, r2 = cross(st0, st1, st2, sv0, sv1, sv2)
        e0, e1, e2 = cross(x1, y1, z1, u2, w2, s2)
        f0, f1, f2 = cross(u1, w1, s1, x2, y2, z2)
        d0 = sv0 + 0.5 * r0 + k * (e0 + f0)
        d1 = sv1 + 0.5 * r1 + k * (e1 + f1)
        d2 = sv2 + 0.5 * r2 + k * (e2 + f2)
        C = q_to_dcm(q_0, q_1, q_2, q_3)
        fn0 = (C[0][0] * d0 + C[0][1] * d1 + C[0][2] * d2) / T
        fn1 = (C[1][0] * d0 + C[1][1] * d1 + C[1][2] * d2) / T
        fn2 = (C[2][0] * d0 + C[2][1] * d1 + C[2][2] * d2) / T
        z0, zz1, zz2 = w_in[0] * T, w_in[1] * T, w_in[2] * T
        cz0, cz1, cz2 = cross(z0, zz1, zz2, fn0, fn1, fn2)
        a0 = fn0 - 0.5 * cz0 + g_cc[0]
        a1 = fn1 - 0.5 * cz1 + g_cc[1]
        a2 = fn2 - 0.5 * cz2 + g_cc[2]
        nv0, nv1, nv2 = v_0 + a0 * T, v_1 + a1 * T, v_2 + a2 * T
        R_M, R_N = radii(lat_m)
        la_new = la + 0.5 * (v_1 + nv1) / (R_M + h_m) * T
        lo = lo + 0.5 * (v_0 + nv0) / ((R_N + h_m) * math.cos(lat_m)) * T
        hh = hh + 0.5 * (v_2 + nv2) * T
        la = la_new
        if vertical == V_HEIGHT_AID:
            hh = h_ref[i]
            if vu_ref.shape[0] > 0:
                a2 = a2 + (vu_ref[i] - nv2) / T
                nv2 = vu_ref[i]
        elif vertical == V_BARO:
            dh = hh - h_ref[i]
            corr = k2 * dh + da
            nv2 = nv2 - corr * T
            a2 = a2 - corr
            hh = hh - k1 * dh * T
            da = da + k3 * dh * T
        v_0, v_1, v_2 = nv0, nv1, nv2
        rq = rv_to_q(-z0, -zz1, -zz2)
        t = q_mult(rq[0], rq[1], rq[2], rq[3], q_0, q_1, q_2, q_3)
        if algorithm == SINGLE_SAMPLE:
            pq = rv_to_q(x1, y1, z1)
            t = q_mult(t[0], t[1], t[2], t[3], pq[0], pq[1], pq[2], pq[3])
            pq = rv_to_q(x2, y2, z2)
        else:
            c0, c1, c2 = cross(x1, y1, z1, x2, y2, z2)
            pq = rv_to_q(st0 + k * c0, st1 + k * c1, st2 + k * c2)
        t = q_mult(t[0], t[1], t[2], t[3], pq[0], pq[1], pq[2], pq[3])
        nq = math.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2] + t[3] * t[3])
        sg = -1.0 / nq if t[0] < 0.0 else 1.0 / nq
        q_0, q_1, q_2, q_3 = t[0] * sg, t[1] * sg, t[2] * sg, t[3] * sg
        pos[i, 0], pos[i, 1], pos[i, 2] = la, lo, hh
        vel[i, 0], vel[i, 1], vel[i, 2] = v_0, v_1, v_2
        quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3] = q_0, q_1, q_2, q_3
        if want_f:
            f_n[i, 0], f_n[i, 1], f_n[i, 2] = fn0, fn1, fn2
    state[0], state[1], state[2] = la, lo, hh
    state[3], state[4], state[5] = v_0, v_1, v_2
    state[6], state[7], state[8], state[9] = q_0, q_1, q_2, q_3
    state[10], state[11], state[12] = a0, a1, a2
    state[13] = da


def sins_pairs(dtheta, dv, lat0, lon0, h0, v0, q0, ts, h_aid, pos, vel, quat):
    """:func:`sins_run` from a fresh start, two-sample, height-aided when ``h_aid`` is non-empty.

    Parameters as :func:`sins_run`; ``h_aid`` (m,) replaces the height after each update, an
    empty array leaves the vertical channel free.
    """
    state = np.zeros(N_STATE)
    state[0], state[1], state[2] = lat0, lon0, h0
    state[S_V] = v0
    state[S_Q] = q0
    mode = V_HEIGHT_AID if h_aid.shape[0] > 0 else V_FREE
    sins_run(state, np.ascontiguousarray(dtheta), np.ascontiguousarray(dv), ts, TWO_SAMPLE, mode, 0.0, 0.0, 0.0,
             np.ascontiguousarray(h_aid, dtype=np.float64), np.empty(0), pos, vel, quat, np.empty((0, 3)))


@njit(cache=True)
def summary_errors(pos, vel, quat, pos_t, vel_t, quat_t, out):
    """Compiled :func:`nav.metrics.summary_series` of a solution against the truth.

    Same equations as :func:`nav.metrics.position_error` (radii at the true position, ``dlon``
    wrapped), :func:`nav.metrics.velocity_error` and :func:`nav.metrics.attitude_error_phi`
    (``|q2rv(q_true ⊗ q*)|``), without the intermediate arrays: a replay evaluates them at every
    SINS update (millions of samples).

    Parameters
    ----------
    pos, pos_t : (n, 3)
        Computed and true ``[lat rad, lon rad, h m]``.
    vel, vel_t : (n, 3)
        ENU velocities, m/s.
    quat, quat_t : (n, 4)
        Attitudes, wxyz.
    out : (n, 4)
        Output: horizontal position error (m), ``|dh|`` (m), 3-D velocity error norm (m/s),
        total attitude error angle (deg).
    """
    two_pi = 2.0 * math.pi
    for i in range(pos.shape[0]):
        lat, h = pos_t[i, 0], pos_t[i, 2]
        R_M, R_N = radii(lat)
        dlat = pos[i, 0] - lat
        dlon = (pos[i, 1] - pos_t[i, 1] + math.pi) % two_pi - math.pi
        dE = dlon * (R_N + h) * math.cos(lat)
        dN = dlat * (R_M + h)
        out[i, 0] = math.sqrt(dE * dE + dN * dN)
        out[i, 1] = abs(pos[i, 2] - h)
        d0, d1, d2 = vel[i, 0] - vel_t[i, 0], vel[i, 1] - vel_t[i, 1], vel[i, 2] - vel_t[i, 2]
        out[i, 2] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        q = q_mult(quat_t[i, 0], quat_t[i, 1], quat_t[i, 2], quat_t[i, 3], quat[i, 0], -quat[i, 1], -quat[i, 2], -quat[i, 3])
        r0, r1, r2 = q_to_rv(q[0], q[1], q[2], q[3])
        out[i, 3] = math.degrees(math.sqrt(r0 * r0 + r1 * r1 + r2 * r2))


@njit(cache=True)
def mat_mul(A, B):
    """``A @ B`` of small dense matrices (the error-state filter's 15 x 15), skipping the exact
    zeros of ``A``: row by row ``C[i, :] += A[i, k] B[k, :]`` in increasing ``k``, so each entry
    is the plain left-to-right sum (a zero term adds nothing: the same value as with it).
    Cheaper than a BLAS call for the sparse ``F``, ``Phi`` and ``I - K H``."""
    n, m = A.shape
    p = B.shape[1]
    C = np.zeros((n, p))
    for i in range(n):
        for k in range(m):
            a = A[i, k]
            if a != 0.0:
                for j in range(p):
                    C[i, j] += a * B[k, j]
    return C


@njit(cache=True)
def sparse_rows(A, ptr, idx, val):
    """The non-zeros of ``A`` (n, m) row by row (compressed sparse rows), into preallocated
    ``ptr`` (n + 1,) int64, ``idx`` (n m,) int64 and ``val`` (n m,): row ``i``'s entries are
    ``val[ptr[i]:ptr[i + 1]]`` at columns ``idx[...]``, in increasing column. Built once for a
    matrix that several products take as their left factor (:func:`sparse_mat_mul_into`)."""
    n, m = A.shape
    c = 0
    for i in range(n):
        ptr[i] = c
        for k in range(m):
            a = A[i, k]
            if a != 0.0:
                idx[c] = k
                val[c] = a
                c += 1
    ptr[n] = c


@njit(cache=True)
def sparse_mat_mul_into(ptr, idx, val, r, B, C):
    """``C = (r A) B`` for ``A`` given by :func:`sparse_rows`, into ``C`` (n, p): each entry the
    sum of ``(val * r) B[k, j]`` over the row's non-zeros in increasing ``k``, i.e. exactly
    :func:`mat_mul` of the matrix whose entries are ``A[i, k] * r`` (the same operations in
    the same order), without allocating and without testing every entry of ``A`` again."""
    n = ptr.shape[0] - 1
    p = B.shape[1]
    for i in range(n):
        for j in range(p):
            C[i, j] = 0.0
        for c in range(ptr[i], ptr[i + 1]):
            a = val[c] * r
            k = idx[c]
            for j in range(p):
                C[i, j] += a * B[k, j]


@njit(cache=True)
def diagonal_tail(ptr, idx):
    """The first row ``s`` from which every row of a :func:`sparse_rows` matrix has no
    non-zero off its diagonal (``n`` if the last row has one): the error-state ``F``'s sensor
    rows ``x' = -x / tau``, which keep the rows ``s ..`` of every power of ``F`` diagonal."""
    n = ptr.shape[0] - 1
    s = n
    while s > 0:
        i = s - 1
        if ptr[i + 1] - ptr[i] > 1 or (ptr[i + 1] > ptr[i] and idx[ptr[i]] != i):
            break
        s = i
    return s


@njit(cache=True)
def sparse_mat_mul_diag_into(ptr, idx, val, r, B, C, s, S):
    """:func:`sparse_mat_mul_into` for a ``B`` whose rows ``s ..`` are zero off the diagonal
    (:func:`diagonal_tail`): the same numbers, without the products with those zeros; and
    ``S += C`` (row by row, while the row is at hand)."""
    n = ptr.shape[0] - 1
    p = B.shape[1]
    for i in range(n):
        for j in range(p):
            C[i, j] = 0.0
        for c in range(ptr[i], ptr[i + 1]):
            a = val[c] * r
            k = idx[c]
            if k < s:
                for j in range(p):
                    C[i, j] += a * B[k, j]
            else:
                C[i, k] += a * B[k, k]
        for j in range(p):
            S[i, j] += C[i, j]
