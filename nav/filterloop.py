"""The SINS/BDII filter's compiled event loop (:class:`nav.integration.SinsBdii`, engine "compiled").

One block of IMU increments and the fixes in it, run in one compiled call (:func:`_run_block`):
the SINS between events, the covariance propagation at each event, the fix updates (Joseph form
and chi-square gate, :mod:`nav.kalman`), the closed-loop feedback and the epoch records. The
Python engine of :class:`nav.integration.SinsBdii` (filterpy) uses the small helpers here too,
so both engines share the record layout (the ``_C_*`` columns), the fix queue layout (``_F_*``)
and the measurement, feedback and record code. ``tests/test_filter_fast.py`` holds the compiled
engine to the filterpy one.

Where an epoch's time goes (1 Hz, 15 states, the 5-hour paper flight; each part timed alone in
a compiled loop on one core of the 2-core bench machine, before -> now): the discretization
(series of order 5: eight 15 x 15 products with the sparse ``F`` on the left) about 5 us, the
same within this machine's noise (the products' zero tests and allocations were not its cost);
the Joseph update with its gate 2.9 -> 2.5 us; ``Phi P Phi' + Qd`` 2.5 -> 2.1 us; ``F`` 0.65 ->
0.1 us (scalars, not fourteen 3 x 3 temporaries); the interval sums for ``F`` over the 100
pairs 0.9 -> 0.4 us (the SINS writes into the block's outputs, the mean DCM from the mean
quaternion products); the Python side of a block (fix queue, records, the block's new output
arrays) about 2.8 -> 1.6 us per epoch. The filter adds about 20 us per epoch before, 16 us
now, to the pure SINS's 16 to 22 us (the replay's ``timing_s``, medians of 5 alternating in one
process: added over pure SINS 1.05 before, 0.86 now). The products find ``F``'s and ``Phi``'s
non-zeros once per epoch (:func:`nav.kernels.sparse_rows`) in work arrays allocated once per
block, the same operations in the same order as before; the update's last two Joseph terms
(:func:`nav.kalman._update_single`) and the mean DCM are the same equations rounded another
way (1e-14 of P's scale from filterpy's over the 30-minute paper flight).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import errorstate as E
from . import kernels as K
from .kalman import _update_single, h_columns, predict_sparse, predict_work

_GYRO, _ACC = E.GYRO, E.ACC


# epoch record columns
_C_T, _C_PAIR = 0, 1
_C_POS, _C_V, _C_Q = slice(2, 5), slice(5, 8), slice(8, 12)
_C_SIG = slice(12, 27)
_C_FIX, _C_ACC_OK = 27, 28
_C_INN, _C_INS = slice(29, 35), slice(35, 41)
_C_NIS = 41
_C_GB, _C_AB = slice(42, 45), slice(45, 48)
_N_COLS = 48
# first columns of the blocks, for the compiled helpers
_C_POS0, _C_Q0, _C_SIG0 = _C_POS.start, _C_Q.start, _C_SIG.start
_C_INN0, _C_INS0, _C_GB0, _C_AB0 = _C_INN.start, _C_INS.start, _C_GB.start, _C_AB.start

# fix queue columns
_F_T, _F_LAT, _F_LON, _F_H = 0, 1, 2, 3
_F_V, _F_SP, _F_SV = slice(4, 7), slice(7, 10), slice(10, 13)
_F_COLS = 13
_F_V0, _F_SP0 = _F_V.start, _F_SP.start

# SINS state layout (nav.kernels) and error-state indices, for the compiled helpers
_S_V0, _S_Q0, _S_A0 = K.S_V.start, K.S_Q.start, K.S_A.start
_S_GYRO0, _S_ACC0 = K.S_GYRO.start, K.S_ACC.start
_X_GYRO0, _X_ACC0 = _GYRO.start, _ACC.start
_DLAT, _DLON = E.DLAT, E.DLON


# --------------------------------------------------------------------------------------------
# Compiled helpers (small, called once per interval or update)
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def _accumulate(acc, pos, vel, quat, f_n, out_pos, out_vel, out_quat, o):
    """acc += [1, lat, h, v(3), f_n(3), C_nb(9)] over the pairs (interval means for F); the
    pairs are copied to rows ``o ..`` of the block's outputs ``out_*``."""
    for i in range(pos.shape[0]):
        for j in range(3):
            out_pos[o + i, j] = pos[i, j]
            out_vel[o + i, j] = vel[i, j]
        for j in range(4):
            out_quat[o + i, j] = quat[i, j]
        acc[0] += 1.0
        acc[1] += pos[i, 0]
        acc[2] += pos[i, 2]
        for j in range(3):
            acc[3 + j] += vel[i, j]
            acc[6 + j] += f_n[i, j]
        C = K.q_to_dcm(quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3])
        for r in range(3):
            for c in range(3):
                acc[9 + 3 * r + c] += C[r][c]


@njit(cache=True)
def _accumulate_sums(acc, pos, vel, quat, f_n):
    """The compiled loop's interval sums, ``acc`` (19,) ``+= [1, lat, h, v(3), f_n(3), ww, xx, yy,
    zz, wx, wy, wz, xy, xz, yz]`` over the pairs the SINS wrote straight into the block's outputs
    (:func:`_sins_segment`): the quaternion's ten products instead of :func:`_accumulate`'s
    nine DCM entries (the DCM is quadratic in ``q``: its mean is the DCM formula of the mean
    products, :func:`_interval_means_q`; the same value to rounding, with half the work)."""
    for i in range(pos.shape[0]):
        acc[0] += 1.0
        acc[1] += pos[i, 0]
        acc[2] += pos[i, 2]
        for j in range(3):
            acc[3 + j] += vel[i, j]
            acc[6 + j] += f_n[i, j]
        w, x, y, z = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
        acc[9] += w * w
        acc[10] += x * x
        acc[11] += y * y
        acc[12] += z * z
        acc[13] += w * x
        acc[14] += w * y
        acc[15] += w * z
        acc[16] += x * y
        acc[17] += x * z
        acc[18] += y * z


@njit(cache=True)
def _interval_means_q(acc, v, f, C, Fm):
    """:func:`_interval_means` of :func:`_accumulate_sums`' sums: ``C`` is
    :func:`nav.kernels.q_to_dcm`'s formula of the mean quaternion products."""
    Fm[:] = 0.0
    c = acc[0]
    lat = acc[1] / c
    h = acc[2] / c
    for j in range(3):
        v[j] = acc[3 + j] / c
        f[j] = acc[6 + j] / c
    ww, xx, yy, zz = acc[9] / c, acc[10] / c, acc[11] / c, acc[12] / c
    wx, wy, wz = acc[13] / c, acc[14] / c, acc[15] / c
    xy, xz, yz = acc[16] / c, acc[17] / c, acc[18] / c
    C[0, 0], C[0, 1], C[0, 2] = ww + xx - yy - zz, 2.0 * (xy - wz), 2.0 * (xz + wy)
    C[1, 0], C[1, 1], C[1, 2] = 2.0 * (xy + wz), ww - xx + yy - zz, 2.0 * (yz - wx)
    C[2, 0], C[2, 1], C[2, 2] = 2.0 * (xz - wy), 2.0 * (yz + wx), ww - xx - yy + zz
    acc[:] = 0.0
    return lat, h


@njit(cache=True)
def _feedback(state, x):
    """Closed-loop correction of the SINS state by the error estimate x (15,), nav.errorstate layout."""
    state[0] -= x[6]
    state[1] -= x[7]
    state[2] -= x[8]
    state[3] -= x[3]
    state[4] -= x[4]
    state[5] -= x[5]
    r = K.rv_to_q(x[0], x[1], x[2])
    t = K.q_mult(r[0], r[1], r[2], r[3], state[6], state[7], state[8], state[9])
    n = math.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2] + t[3] * t[3])
    s = -1.0 / n if t[0] < 0.0 else 1.0 / n
    state[6], state[7], state[8], state[9] = t[0] * s, t[1] * s, t[2] * s, t[3] * s
    for j in range(3):
        state[14 + j] += x[9 + j]
        state[17 + j] += x[12 + j]


@njit(cache=True)
def _correct_pairs(pos, vel, quat, x):
    """Open loop: pairs minus the error estimate x (in place)."""
    r = K.rv_to_q(x[0], x[1], x[2])
    for i in range(pos.shape[0]):
        pos[i, 0] -= x[6]
        pos[i, 1] -= x[7]
        pos[i, 2] -= x[8]
        for j in range(3):
            vel[i, j] -= x[3 + j]
        t = K.q_mult(r[0], r[1], r[2], r[3], quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3])
        n = math.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2] + t[3] * t[3])
        s = -1.0 / n if t[0] < 0.0 else 1.0 / n
        quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3] = t[0] * s, t[1] * s, t[2] * s, t[3] * s


@njit(cache=True)
def _interval_means(acc, v, f, C, Fm):
    """Interval means for F from ``acc`` (:func:`_accumulate`): ``v``, ``f``, ``C`` filled,
    ``(lat, h)`` returned; ``acc`` is zeroed for the next interval and ``Fm`` for F."""
    Fm[:] = 0.0
    c = acc[0]
    lat = acc[1] / c
    h = acc[2] / c
    for j in range(3):
        v[j] = acc[3 + j] / c
        f[j] = acc[6 + j] / c
        for k in range(3):
            C[j, k] = acc[9 + 3 * j + k] / c
    acc[:] = 0.0
    return lat, h


@njit(cache=True)
def _measurement(st, fixes, i, t_pair, H, z, r, R):
    """Fill ``z`` (6,) and ``r = sigma^2`` (6,) for fix row ``i`` of the queue and the SINS state
    at time ``t_pair`` (the SINS values taken back to the fix time), set the metric entries of
    ``H`` and the diagonal of ``R`` (6, 6; zero elsewhere, ``= diag(r)``); return whether all of
    ``z`` and ``r`` are finite."""
    lat, lon, h = st[K.S_LAT], st[K.S_LON], st[K.S_H]
    vE, vN, vU = st[_S_V0], st[_S_V0 + 1], st[_S_V0 + 2]
    aE, aN, aU = st[_S_A0], st[_S_A0 + 1], st[_S_A0 + 2]
    dt_f = t_pair - fixes[i, _F_T]  # >= 0: the pair end is at or after the fix
    R_M, R_N = K.radii(lat)
    Rm = R_M + h
    Rn_c = (R_N + h) * math.cos(lat)
    z[0] = (lon - fixes[i, _F_LON]) * Rn_c - (vE - 0.5 * aE * dt_f) * dt_f
    z[1] = (lat - fixes[i, _F_LAT]) * Rm - (vN - 0.5 * aN * dt_f) * dt_f
    z[2] = (h - fixes[i, _F_H]) - (vU - 0.5 * aU * dt_f) * dt_f
    z[3] = vE - aE * dt_f - fixes[i, _F_V0]
    z[4] = vN - aN * dt_f - fixes[i, _F_V0 + 1]
    z[5] = vU - aU * dt_f - fixes[i, _F_V0 + 2]
    sz = 0.0  # z.sum() + r.sum(), in numpy's order (plain sums below 8 terms)
    sr = 0.0
    for j in range(6):
        s = fixes[i, _F_SP0 + j]
        r[j] = s * s
        R[j, j] = r[j]
        sz += z[j]
        sr += r[j]
    H[0, _DLON] = Rn_c
    H[1, _DLAT] = Rm
    return math.isfinite(sz + sr)


@njit(cache=True)
def _record_update(rec, accepted, y, S, nis, st, x2, feedback):
    """Epoch record columns of a full (6-row) update; then, if accepted in closed loop, the
    feedback of filterpy's (15, 1) state ``x2`` to the SINS state ``st`` (:func:`_feedback`)."""
    rec[_C_FIX] = 1.0
    rec[_C_ACC_OK] = 1.0 if accepted else 0.0
    for j in range(6):
        rec[_C_INN0 + j] = y[j]
        rec[_C_INS0 + j] = math.sqrt(S[j, j])
    rec[_C_NIS] = nis
    if accepted and feedback:
        _feedback(st, x2[:, 0])


@njit(cache=True)
def _record_epoch(rec, t, pair, st, x2, P, feedback, P_rec, k, out_pos, out_vel, out_quat, j_out):
    """Epoch record row: time, pair, posterior solution, sigma, sensor estimates (and ``P``
    into ``P_rec[k]`` if ``P_rec`` has rows). ``x2`` is filterpy's (15, 1) state. With
    ``j_out >= 0`` the posterior solution also replaces row ``j_out`` of the pair outputs."""
    x = x2[:, 0]
    rec[_C_T] = t
    rec[_C_PAIR] = pair
    if feedback:  # pos, v, q: the same layout in both
        for j in range(10):
            rec[_C_POS0 + j] = st[j]
    else:
        p = np.empty((1, 3))  # (element by element, as below: no reshape or array-to-slice
        v = np.empty((1, 3))  # assignment, whose error messages take seconds to compile)
        q = np.empty((1, 4))
        for j in range(3):
            p[0, j] = st[j]
            v[0, j] = st[_S_V0 + j]
        for j in range(4):
            q[0, j] = st[_S_Q0 + j]
        _correct_pairs(p, v, q, x)
        for j in range(3):
            rec[_C_POS0 + j] = p[0, j]
            rec[_C_POS0 + 3 + j] = v[0, j]
        for j in range(4):
            rec[_C_Q0 + j] = q[0, j]
    for j in range(P.shape[0]):
        rec[_C_SIG0 + j] = math.sqrt(P[j, j])
    for j in range(3):
        rec[_C_GB0 + j] = st[_S_GYRO0 + j] + x[_X_GYRO0 + j]
        rec[_C_AB0 + j] = st[_S_ACC0 + j] + x[_X_ACC0 + j]
    if P_rec.shape[0]:
        for i in range(P.shape[0]):
            for j in range(P.shape[1]):
                P_rec[k, i, j] = P[i, j]
    if j_out >= 0:
        for j in range(3):
            out_pos[j_out, j] = rec[_C_POS0 + j]
            out_vel[j_out, j] = rec[_C_POS0 + 3 + j]
        for j in range(4):
            out_quat[j_out, j] = rec[_C_Q0 + j]


# cursor and counter slots of the compiled block loop (:func:`_run_block`)
_U_NOW, _U_COV, _U_FI, _U_MOUT, _U_K = 0, 1, 2, 3, 4
_U_STALE, _U_FIXES, _U_UPD, _U_REJ, _U_PRED, _U_EPOCHS = 5, 6, 7, 8, 9, 10
_N_U = 11


@njit(cache=True)
def _block_update(st, x, P, fixes, i, t_now, H, z, r, R, y, S, thr, rec, feedback):
    """One fix (queue row ``i``) at the SINS state ``st`` of time ``t_now``: the measurement, the
    gated Joseph update, its epoch record columns and the closed-loop feedback (then ``x = 0``):
    :meth:`SinsBdii._update` compiled. Returns whether the update was accepted."""
    finite = _measurement(st, fixes, i, t_now, H, z, r, R)
    # (H has one non-zero per row, nav.errorstate.measurement_matrix: nav.kalman.update_inplace's
    # single-column path, called directly, so its general path is not compiled in here)
    _, cols, hv = h_columns(H)
    if finite:
        accepted, nis = _update_single(x, P, z, cols, hv, R, thr[z.shape[0]], y, S)
        _record_update(rec, accepted, y, S, nis, st, x.reshape((x.shape[0], 1)), feedback)
    else:  # a fix without velocity (or position): the finite rows only
        mr = 0
        for j in range(z.shape[0]):
            if math.isfinite(z[j]) and math.isfinite(r[j]):
                mr += 1
        zr = np.empty(mr)
        cr = np.empty(mr, dtype=np.int64)
        hr = np.empty(mr)
        Rr = np.zeros((mr, mr))
        yr = np.empty(mr)
        Sr = np.empty((mr, mr))
        c = 0
        for j in range(z.shape[0]):
            if math.isfinite(z[j]) and math.isfinite(r[j]):
                zr[c] = z[j]
                cr[c], hr[c] = cols[j], hv[j]
                Rr[c, c] = r[j]
                c += 1
        if mr:
            accepted, nis = _update_single(x, P, zr, cr, hr, Rr, thr[mr], yr, Sr)
        else:  # nothing to update with (filterpy: no change, NIS 0 against the gate of 0 rows)
            nis = 0.0
            accepted = nis <= thr[0]
        rec[_C_FIX] = 1.0
        rec[_C_ACC_OK] = 1.0 if accepted else 0.0
        c = 0
        for j in range(z.shape[0]):
            if math.isfinite(z[j]) and math.isfinite(r[j]):
                rec[_C_INN0 + j] = yr[c]
                rec[_C_INS0 + j] = math.sqrt(Sr[c, c])
                c += 1
        rec[_C_NIS] = nis
        if accepted and feedback:
            _feedback(st, x.reshape((x.shape[0], 1))[:, 0])  # (the same argument types as _record_update's)
    if accepted and feedback:
        for j in range(x.shape[0]):
            x[j] = 0.0
    return accepted


@njit(cache=True)
def _sins_segment(st, dth, dv, hr, off, k, ts, algo, vmode, k1, k2, k3, acc, out_pos, out_vel, out_quat, o, feedback, x,
                  h_pairs, f_n):
    """The SINS over pairs ``off .. off + k - 1`` of a block (:meth:`SinsBdii._advance`): outputs
    straight to rows ``o ..`` of ``out_*``, interval sums into ``acc``; returns ``o + k``.
    ``h_pairs`` (>= k,) and ``f_n`` (>= k, 3) are work arrays."""
    hp, fn = h_pairs[:k], f_n[:k]
    if hr.shape[0]:  # (an empty hr: the SINS reads no reference height, hp is not read)
        for i in range(k):
            hp[i] = hr[2 * (off + i) + 1]
    pos, vel, quat = out_pos[o:o + k], out_vel[o:o + k], out_quat[o:o + k]
    # (contiguous arrays throughout: sins_run is then the pure SINS's own compiled version)
    K.sins_run(st, dth[2 * off:2 * (off + k)], dv[2 * off:2 * (off + k)], ts, algo, vmode, k1, k2, k3,
               hp, np.empty(0), pos, vel, quat, fn)
    _accumulate_sums(acc, pos, vel, quat, fn)
    if not feedback:  # (x as _record_epoch passes it: one compiled version)
        _correct_pairs(pos, vel, quat, x.reshape((x.shape[0], 1))[:, 0])
    return o + k


@njit(cache=True)
def _run_block(st, dth, dv, hr, ts, algo, vmode, k1, k2, k3, u, fixes, fix_p, t0, T, prop_pairs, propagation_s,
               x, P, acc, inv_tau_g, inv_tau_a, qc, order, feedback, thr, rec, P_rec, out_pos, out_vel, out_quat,
               p_first, H):
    """:meth:`SinsBdii.run`'s event loop compiled: the SINS from event to event, the covariance
    propagation, the updates and the epoch records of a block, without returning to Python.

    ``dth``, ``dv`` (2m, 3) are whole pairs (an increment held over from the previous block
    first), ``hr`` (2m,) their reference heights (zeros unless ``vmode`` is baro); ``u``
    (:data:`_N_U`,) int64 holds the cursors and counters (slots ``_U_*``) in and out; ``x``
    (15,), ``P`` (15, 15) the filter's state, changed in place; the other arguments are
    :class:`SinsBdii`'s buffers and settings (the Python loop's, one for one).
    """
    n_st = x.shape[0]
    nfix = fixes.shape[0]
    x2 = x.reshape((n_st, 1))
    v, f, C = np.empty(3), np.empty(3), np.empty((3, 3))
    Fm, Qc = np.zeros((n_st, n_st)), np.zeros((n_st, n_st))
    z, r, R = np.empty(6), np.empty(6), np.zeros((6, 6))
    y, S = np.empty(6), np.empty((6, 6))
    Phi, Qd = np.empty((n_st, n_st)), np.empty((n_st, n_st))
    sw = E._series_work(n_st)  # work arrays, allocated once per block
    pw = predict_work(n_st)
    now = u[_U_NOW]
    avail = now + dth.shape[0] // 2
    seg = max(1, min(prop_pairs, dth.shape[0] // 2))  # a segment ends at the next epoch: at most prop_pairs
    h_pairs, f_n = np.empty(seg), np.empty((seg, 3))
    off = now - now  # pairs of this block done (an int64 from the start, not a literal 0)
    while True:
        # the next event (SinsBdii._next_event)
        ev = u[_U_COV] + prop_pairs
        while u[_U_FI] < nfix:
            p = fix_p[u[_U_FI]]
            if p >= now:
                ev = min(ev, p)
                break
            if t0 + now * T - fixes[u[_U_FI], _F_T] <= propagation_s:  # a late fix: used now
                ev = now
                break
            u[_U_FI] += 1
            u[_U_STALE] += 1
        k = min(ev, avail) - now  # the SINS to the event (or to the block's end: no event in it)
        if k > 0:
            u[_U_MOUT] = _sins_segment(st, dth, dv, hr, off, k, ts, algo, vmode, k1, k2, k3, acc, out_pos, out_vel,
                                       out_quat, u[_U_MOUT], feedback, x, h_pairs, f_n)
            off += k
            now += k
        if ev > avail:
            break
        # the epoch (SinsBdii._epoch): propagate, update with the fixes due, record
        pair = ev
        dt = (pair - u[_U_COV]) * T
        if dt > 0.0:
            lat, h = _interval_means_q(acc, v, f, C, Fm)
            E._F_into(Fm, lat, h, v, f, C, inv_tau_g, inv_tau_a, k1, k2)
            E._gqg_into(Qc, C, qc)
            E._series_into(Fm, Qc, dt, order, Phi, Qd, sw[0], sw[1], sw[2], sw[3], sw[4], sw[5], sw[6], sw[7])
            predict_sparse(x, P, Phi, Qd, pw[0], pw[1], pw[2], pw[3], pw[4], pw[5])  # = predict_inplace
            u[_U_PRED] += 1
        u[_U_COV] = pair
        kk = u[_U_K]
        rec_k = rec[kk]
        fix = False
        while u[_U_FI] < nfix and fix_p[u[_U_FI]] <= pair:
            i = u[_U_FI]
            u[_U_FI] = i + 1
            u[_U_FIXES] += 1
            if _block_update(st, x, P, fixes, i, t0 + now * T, H, z, r, R, y, S, thr, rec_k, feedback):
                u[_U_UPD] += 1
            else:
                u[_U_REJ] += 1
            fix = True
        m_out = u[_U_MOUT]
        j_out = m_out - 1 if fix and p_first + m_out - 1 == pair else -1
        _record_epoch(rec_k, t0 + pair * T, pair, st, x2, P, feedback, P_rec, kk, out_pos, out_vel, out_quat, j_out)
        u[_U_K] = kk + 1
        u[_U_EPOCHS] += 1
    u[_U_NOW] = now
