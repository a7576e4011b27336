"""Coarse alignment: an initial navigation state for a record without a reference.

From the recorded IMU increments and GNSS fixes alone (frames and units of :mod:`nav`: ENU
navigation frame, Right-Forward-Up body, ``C_nb = Rz(-heading) Rx(pitch) Ry(roll)``):

* **Still start** (the first fixes at rest, ``|v| <= still_speed`` up to their noise, and the
  accelerometers steady): roll and pitch by levelling. At rest ``f_b = C_bn [0, 0, g]``, so
  with the mean specific force ``f`` over the still window
  ``pitch = atan2(f_F, sqrt(f_R^2 + f_U^2))`` and ``roll = atan2(-f_R, f_U)``; an
  accelerometer error ``b`` tilts them by ``(b_F cos p - sin p (b_U cos r - b_R sin r))/g`` and
  ``-(b_R cos r + b_U sin r)/(g cos p)``.
  Heading from the GNSS track once the vehicle moves faster than ``moving_speed`` (it is
  assumed to start straight ahead); optionally by gyrocompassing (the Earth rate seen by the
  levelled gyros, ``heading = atan2(-w_x, w_y)`` in the level frame) when the gyro bias is
  known and good enough; otherwise heading 0 with a sigma of pi. The start is the end of the
  still window, at rest.
* **Moving start**: over the first ``track_window_s`` of fixes, straight-line fits of the
  horizontal speed ``s``, the track ``psi = atan2(v_E, v_N)`` and ``v_U`` give heading
  ``= psi`` (no sideslip or wind crab), pitch ``= atan2(v_U, s)`` (the flight-path angle:
  zero angle of attack) and roll ``= atan(s dpsi/dt / g)`` (a coordinated turn). The fits are
  evaluated at the fix in the middle of the window (with 1-Hz fixes and the default 2-s window:
  the second fix), where a changing turn rate biases them least, and that fix is the start;
  with two fixes only, the first.

The sigmas are the estimates' own (noise propagated through the fits) combined with the
model's (:data:`STRAIGHT_AHEAD_SIGMA_RAD`, :data:`CRAB_SIGMA_RAD`, :data:`AOA_SIGMA_RAD`,
:data:`SLIP_ROLL_SIGMA_RAD`, the accelerometer bias); fixes are treated as independent, so
velocities differenced from positions (when the receiver gave none) get optimistic sigmas.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import earth
from .attitude import euler_to_dcm, euler_to_q, q_to_euler
from .units import DEG, G0

#: Length of the segments whose mean specific force must stay steady while still, s.
SEGMENT_S = 1.0
#: Shortest steady window that is levelled, s.
MIN_STILL_S = 2.0
#: Largest change of a segment's mean specific force from the first one while still, m/s^2.
STEADY_ACC_M_S2 = 0.1
#: Largest mean turn rate of a segment while still, rad/s.
STEADY_RATE_RAD_S = 0.5 * DEG
#: Accelerometer bias 1-sigma assumed when the caller gives none (1 mg), m/s^2.
ACC_BIAS_SIGMA_M_S2 = 1e-3 * G0
#: Heading from the track after a still start: the vehicle may not start straight ahead.
STRAIGHT_AHEAD_SIGMA_RAD = 5.0 * DEG
#: Heading from the track while moving: sideslip and wind crab angle.
CRAB_SIGMA_RAD = 5.0 * DEG
#: Pitch from the flight-path angle: the angle of attack.
AOA_SIGMA_RAD = 3.0 * DEG
#: Roll from the turn rate: uncoordinated flight.
SLIP_ROLL_SIGMA_RAD = 3.0 * DEG
#: Roll sigma when the turn rate is unknown (a single fix).
ROLL_UNKNOWN_SIGMA_RAD = 30.0 * DEG
#: Fix sigmas used when the record gives none (position m, velocity m/s).
DEFAULT_POS_SIGMA_M, DEFAULT_VEL_SIGMA_M_S = 10.0, 0.5
#: Accepted ratio of the still specific force to gravity.
GRAVITY_TOLERANCE = 0.05


class AlignmentError(ValueError):
    """The record cannot be aligned (one line: what is missing and the fix)."""


@dataclass(frozen=True, eq=False)
class Alignment:
    """Initial navigation state from a coarse alignment.

    Attributes
    ----------
    t_s : float
        Time the navigation starts at, s.
    lat, lon, h : float
        Geodetic latitude, longitude (rad) and ellipsoidal height (m) at ``t_s``.
    v_n : (3,)
        ENU velocity, m/s.
    q_nb : (4,)
        Attitude, wxyz quaternion taking b (RFU) to n (ENU).
    method : str
        One line saying how each part was found.
    sigma_euler_rad : (3,)
        1-sigma of roll, pitch, heading, rad.
    sigma_v_n : (3,)
        1-sigma of the ENU velocity, m/s.
    sigma_pos_n : (3,)
        1-sigma of the position, ENU, m.
    """

    t_s: float
    lat: float
    lon: float
    h: float
    v_n: np.ndarray
    q_nb: np.ndarray
    method: str
    sigma_euler_rad: np.ndarray
    sigma_v_n: np.ndarray
    sigma_pos_n: np.ndarray

    @property
    def euler_rad(self) -> np.ndarray:
        """``(roll, pitch, heading)``, rad."""
        return q_to_euler(self.q_nb)


def _wmean(y, s):
    """Weighted mean of the rows of ``y`` (m, k) with sigmas ``s`` (m, k): mean (k,), its sigma (k,)."""
    w = 1.0 / s**2
    sw = w.sum(axis=0)
    return (w * y).sum(axis=0) / sw, 1.0 / np.sqrt(sw)


def _linfit(x, y, s):
    """Weighted straight line ``y = a + b x`` per column: a, b and their variances, each (k,).

    The variances are scaled up by the reduced chi-square of the residuals when it exceeds 1
    (the line does not describe the data: a roll-in, a turn entry). With one point (or one
    abscissa) the slope is 0 with an infinite variance.
    """
    w = 1.0 / s**2
    S, Sx, Sxx = w.sum(0), (w * x[:, None]).sum(0), (w * x[:, None] ** 2).sum(0)
    Sy, Sxy = (w * y).sum(0), (w * x[:, None] * y).sum(0)
    det = S * Sxx - Sx**2
    if x.size < 2 or not np.all(det > 1e-12 * S * np.maximum(Sxx, 1e-300)):
        a, va = Sy / S, 1.0 / S
        return a, np.zeros_like(a), va, np.full_like(a, np.inf)
    a, b = (Sxx * Sy - Sx * Sxy) / det, (S * Sxy - Sx * Sy) / det
    chi2 = (w * (y - a - b * x[:, None]) ** 2).sum(0) / (x.size - 2) if x.size > 2 else np.ones_like(a)
    k = np.maximum(chi2, 1.0)
    return a, b, k * Sxx / det, k * S / det


def _fix_velocities(t, lat, lon, h, v_n, sigma_pos, sigma_vel):
    """ENU velocity of each fix and its sigma: the receiver's, or differenced from the positions."""
    v, sv = v_n.copy(), sigma_vel.copy()
    missing = ~np.all(np.isfinite(v), axis=1)
    if missing.any():
        if t.size < 2:
            v[missing], sv[missing] = 0.0, np.inf
        else:
            R_M, R_N = earth.radii(lat)
            eo = 2 if t.size > 2 else 1  # second order at the ends too
            rate = np.stack([np.gradient(lon, t, edge_order=eo) * (R_N + h) * np.cos(lat),
                             np.gradient(lat, t, edge_order=eo) * (R_M + h), np.gradient(h, t, edge_order=eo)], axis=1)
            step = np.gradient(t)[:, None]
            v[missing], sv[missing] = rate[missing], (math.sqrt(2.0) * sigma_pos / step)[missing]
    return v, sv


def _centred(ft, k, span):
    """The fix ``c`` at the middle of the track window that opens at fix ``k``, and the fixes within ``span/2`` of it.

    A straight line fitted over a window centred on the fix where it is evaluated has no
    first-order bias from a changing turn rate or climb rate.
    """
    c = min(int(np.searchsorted(ft, ft[k] + 0.5 * span - 1e-9)), ft.size - 1)
    sel = np.flatnonzero((ft >= ft[k]) & (np.abs(ft - ft[c]) <= 0.5 * span + 1e-9))
    if sel.size < 2 and ft.size > 1:  # sparse fixes: the two nearest
        c = min(k, ft.size - 2)
        sel = np.array([c, c + 1])
    return c, sel


def _polar_fit(t, v, sv, t0):
    """Straight-line fits of horizontal speed, track and vertical velocity at ``t0``.

    Returns ``(s, psi, psi_dot, v_up)`` and their variances.
    """
    vh = np.hypot(v[:, 0], v[:, 1])
    psi = np.unwrap(np.arctan2(v[:, 0], v[:, 1]))
    sp, cp = np.sin(psi), np.cos(psi)
    s_s = np.sqrt((sp * sv[:, 0]) ** 2 + (cp * sv[:, 1]) ** 2)
    s_psi = np.sqrt((cp * sv[:, 0]) ** 2 + (sp * sv[:, 1]) ** 2) / np.maximum(vh, 1e-3)
    y = np.stack([vh, psi, v[:, 2]], axis=1)
    a, b, va, vb = _linfit(t - t0, y, np.stack([s_s, s_psi, sv[:, 2]], axis=1))
    return (a[0], a[1], b[1], a[2]), (va[0], va[1], vb[1], va[2])


def coarse_align(t_imu, dtheta_b, dv_b, fixes, *, still_speed_m_s=0.5, moving_speed_m_s=5.0, window_s=10.0,
                 track_window_s=2.0, acc_bias_sigma_m_s2=ACC_BIAS_SIGMA_M_S2, gyro_bias_sigma_rad_s=None) -> Alignment:
    """Initial position, velocity and attitude from the IMU record and the GNSS fixes alone.

    Parameters
    ----------
    t_imu : (n,)
        End time of each IMU increment, s, increasing.
    dtheta_b, dv_b : (n, 3)
        Angle (rad) and velocity (m/s) increments, body frame (RFU), errors included.
    fixes : nav.sensors.GnssFixes
        The record's fixes (``t, lat, lon, h, v_n, sigma_pos_n, sigma_vel_n, valid``); ``v_n``
        may be NaN (no receiver velocity: the positions are differenced).
    still_speed_m_s : float
        Speed below which the first fixes are at rest (tested against their mean over the still
        window, widened by 3 of its sigmas).
    moving_speed_m_s : float
        Speed above which the track is a heading (the fixes' mean over ``track_window_s`` must
        exceed it by 3 of its sigmas).
    window_s : float
        Longest still window levelled, s.
    track_window_s : float
        Span of fixes fitted for the track, its rate and the flight-path angle, s (centred on
        the fix where the alignment is evaluated; at least two fixes are used).
    acc_bias_sigma_m_s2 : float
        Accelerometer bias 1-sigma (m/s^2) behind the levelling sigmas (default 1 mg).
    gyro_bias_sigma_rad_s : float, optional
        Gyro bias 1-sigma (rad/s). When given, a still start's heading may come from
        gyrocompassing (used when its sigma is the smaller one).

    Returns
    -------
    Alignment

    Raises
    ------
    AlignmentError
        No valid fixes during the IMU record, or a still specific force that is not gravity.
    """
    t_imu = np.asarray(t_imu, dtype=float)
    dth, dv = np.asarray(dtheta_b, dtype=float), np.asarray(dv_b, dtype=float)
    n = t_imu.shape[0] if t_imu.ndim == 1 else -1
    if n < 2 or dth.shape != (n, 3) or dv.shape != (n, 3):
        raise AlignmentError(f"IMU shapes t {t_imu.shape}, dtheta {dth.shape}, dv {dv.shape}: give t (n,) with n >= 2, dtheta and dv (n, 3)")
    dt = np.diff(t_imu, prepend=t_imu[0] - np.median(np.diff(t_imu)))
    if not np.all(dt > 0.0):
        raise AlignmentError("the IMU times are not increasing: sort the record by time")
    t_lo, t_hi = float(t_imu[0] - dt[0]), float(t_imu[-1])
    if len(fixes) == 0:
        raise AlignmentError("the record has no GNSS fixes: give a reference, or import the log's GNSS")
    ok = (np.asarray(fixes.valid, bool) & np.isfinite(fixes.lat) & np.isfinite(fixes.lon) & np.isfinite(fixes.h)
          & (fixes.t >= t_lo - 0.5 * dt[0]) & (fixes.t <= t_hi + 0.5 * dt[0]))
    if not ok.any():
        raise AlignmentError(f"the record has no valid GNSS fixes during its IMU data (t = {t_lo:.3f} to {t_hi:.3f} s): "
                             "give a reference, or import the log's GNSS")
    F = fixes.select(ok)
    ft, lat, lon, h = (np.asarray(x, dtype=float) for x in (F.t, F.lat, F.lon, F.h))
    sp = np.where(np.isfinite(F.sigma_pos_n) & (F.sigma_pos_n > 0), F.sigma_pos_n, DEFAULT_POS_SIGMA_M)
    svf = np.where(np.isfinite(F.sigma_vel_n) & (F.sigma_vel_n > 0), F.sigma_vel_n, DEFAULT_VEL_SIGMA_M_S)
    v, sv = _fix_velocities(ft, lat, lon, h, np.asarray(F.v_n, dtype=float), sp, svf)

    # moving onset: the first fix whose forward-window mean horizontal speed clearly exceeds moving_speed
    with np.errstate(divide="ignore", invalid="ignore"):  # a lone fix without velocity: unknown, never moving
        moving = _onset(ft, v, sv, track_window_s, moving_speed_m_s)

    # still window: steady 1-s segments of specific force from the first fix (or the IMU start) on
    win = _still_window(t_imu, dth, dv, dt, max(t_lo, float(ft[0])), window_s)
    if win is not None:
        rows, steady = win
        inw = (ft >= t_imu[rows[0]] - dt[rows[0]]) & (ft <= t_imu[rows[-1]])
        inw = inw if inw.any() else np.arange(ft.size) == 0
        with np.errstate(divide="ignore", invalid="ignore"):
            vm, svm = _wmean(v[inw], sv[inw])
        # at rest up to the fixes' noise; fixes without any velocity leave it to the IMU
        still = steady and not (np.linalg.norm(vm) > still_speed_m_s + 3.0 * np.linalg.norm(svm))
        vm, svm = np.nan_to_num(vm), np.where(np.isfinite(svm), svm, still_speed_m_s)
        if still or not moving.any():
            return _still(t_imu, dth, dv, dt, rows, steady, inw, vm, svm, ft, lat, lon, h, sp, v, sv, moving,
                          still_speed_m_s, moving_speed_m_s, track_window_s, acc_bias_sigma_m_s2, gyro_bias_sigma_rad_s)
    if not moving.any():
        raise AlignmentError("the record is neither still (no IMU data at its first fix) nor moving faster than "
                             f"{moving_speed_m_s:g} m/s: give a reference, or a longer record")
    return _moving(int(np.argmax(moving)), ft, lat, lon, h, sp, v, sv, track_window_s)


def _onset(ft, v, sv, span, moving_speed):
    """Per fix: whether the weighted mean horizontal velocity of the fixes in ``[t, t + span]`` exceeds ``moving_speed`` by 3 sigmas."""
    w = 1.0 / sv[:, :2] ** 2
    cw = np.vstack([np.zeros((1, 2)), np.cumsum(w, 0)])
    cwv = np.vstack([np.zeros((1, 2)), np.cumsum(w * v[:, :2], 0)])
    end = np.maximum(np.searchsorted(ft, ft + span, "right"), np.arange(1, ft.size + 1))
    sw = cw[end] - cw[:-1]
    vbar = (cwv[end] - cwv[:-1]) / sw
    return np.hypot(vbar[:, 0], vbar[:, 1]) - 3.0 * np.sqrt((1.0 / sw).sum(1)) > moving_speed


def _still_window(t_imu, dth, dv, dt, t_w0, window_s):
    """IMU rows of the still window from ``t_w0`` and whether they were steady, or None without data.

    The window is the longest run of 1-s segments (at most ``window_s``) whose mean specific force
    stays within :data:`STEADY_ACC_M_S2` of the first segment's and whose mean turn rate stays
    below :data:`STEADY_RATE_RAD_S`; it is steady when at least :data:`MIN_STILL_S` long.
    """
    rows = np.flatnonzero((t_imu - dt >= t_w0 - 1e-9) & (t_imu <= t_w0 + window_s + 1e-9))
    if rows.size < 2:
        return None
    seg = np.maximum((t_imu[rows] - dt[rows] - t_w0) // SEGMENT_S, 0).astype(np.int64)
    nseg = int(seg.max()) + 1
    sum_t = np.bincount(seg, weights=dt[rows], minlength=nseg)[:, None]
    f_seg = np.stack([np.bincount(seg, weights=dv[rows, i], minlength=nseg) for i in range(3)], 1) / sum_t
    w_seg = np.stack([np.bincount(seg, weights=dth[rows, i], minlength=nseg) for i in range(3)], 1) / sum_t
    good = (np.linalg.norm(f_seg - f_seg[0], axis=1) <= STEADY_ACC_M_S2) & (np.linalg.norm(w_seg, axis=1) <= STEADY_RATE_RAD_S)
    n_ok = nseg if good.all() else int(np.argmin(good))
    kept = rows[seg < max(n_ok, 1)]
    return kept, n_ok >= 1 and float(dt[kept].sum()) >= min(MIN_STILL_S, 0.999 * window_s)


def _moving(k0, ft, lat, lon, h, sp, v, sv, track_window_s):
    k, sel = _centred(ft, k0, track_window_s)
    (s, psi, psi_dot, vu), (vs, vpsi, vpsid, vvu) = _polar_fit(ft[sel], v[sel], sv[sel], ft[k])
    g = float(earth.gravity_magnitude(lat[k], h[k]))
    heading = psi % (2.0 * math.pi)
    pitch = math.atan2(vu, s)
    roll = math.atan(s * psi_dot / g)
    s_roll = min(math.sqrt(SLIP_ROLL_SIGMA_RAD**2 + math.cos(roll) ** 4 * (psi_dot**2 * vs + s**2 * vpsid) / g**2),
                 ROLL_UNKNOWN_SIGMA_RAD)
    s_pitch = math.sqrt(AOA_SIGMA_RAD**2 + (vvu + (vu / max(s, 1e-3)) ** 2 * vs) / max(s, 1e-3) ** 2)
    s_head = math.sqrt(CRAB_SIGMA_RAD**2 + vpsi)
    sps, cps = math.sin(psi), math.cos(psi)
    v_n = np.array([s * sps, s * cps, vu])
    s_v = np.sqrt([sps**2 * vs + (s * cps) ** 2 * vpsi, cps**2 * vs + (s * sps) ** 2 * vpsi, vvu])
    span = ft[sel[-1]] - ft[sel[0]]
    method = (f"moving: pitch from flight-path angle, roll from the turn rate, heading from GNSS track "
              f"({sel.size} fixes over {span:.1f} s around t = {ft[k]:.1f} s)")
    return Alignment(float(ft[k]), float(lat[k]), float(lon[k]), float(h[k]), v_n, euler_to_q([roll, pitch, heading]),
                     method, np.array([s_roll, s_pitch, s_head]), s_v, sp[k].copy())


def _still(t_imu, dth, dv, dt, rows, steady, inw, vm, svm, ft, lat, lon, h, sp, v, sv, moving, still_speed, moving_speed,
           track_window_s, acc_sigma, gyro_sigma):
    T = float(dt[rows].sum())
    f = dv[rows].sum(0) / T
    w_b = dth[rows].sum(0) / T
    lon0, lat0, h0 = (float(_wmean(x[inw, None], sp[inw, i:i + 1])[0][0]) for i, x in enumerate((lon, lat, h)))
    g = float(earth.gravity_magnitude(lat0, h0))
    if abs(np.linalg.norm(f) / g - 1.0) > GRAVITY_TOLERANCE:
        raise AlignmentError(f"while still, the accelerometers' mean specific force is {np.linalg.norm(f):.4g} m/s^2, not gravity's "
                             f"{g:.4g}: check the IMU's units (dv in m/s) and that it was at rest")
    roll = math.atan2(-f[0], f[2])
    pitch = math.atan2(f[1], math.hypot(f[0], f[2]))
    # sigmas: bias, noise of the mean, and the wander of the 1-s means (vibration, settling)
    rate_f = dv[rows] / dt[rows, None]
    noise = float(np.max(np.std(rate_f, axis=0))) / math.sqrt(rows.size)
    seg = ((t_imu[rows] - t_imu[rows[0]]) // SEGMENT_S).astype(np.int64)
    cnt = np.bincount(seg).astype(float)
    fs = np.stack([np.bincount(seg, weights=rate_f[:, i]) for i in range(3)], 1)[cnt > 0] / cnt[cnt > 0, None]
    wander = float(np.sqrt(np.mean(np.sum((fs - f)[:, :2] ** 2, axis=1)))) if fs.shape[0] > 1 else 0.0
    s_tilt = math.sqrt(acc_sigma**2 + noise**2 + wander**2) / g
    s_roll, s_pitch = s_tilt / max(math.cos(pitch), 1e-3), s_tilt
    t_s = float(t_imu[rows[-1]])
    how = f"still: levelled from {T:.1f} s of accelerometer mean" if steady else \
        f"unsteady: levelled from {T:.1f} s of accelerometer mean although the accelerometers were not steady"
    heading, s_head, where = 0.0, math.pi, f"heading unknown (never faster than {moving_speed:g} m/s): 0 with sigma pi"
    after = np.flatnonzero(moving & (ft > t_s))
    if after.size:
        k, sel = _centred(ft, int(after[0]), track_window_s)
        (_, psi, _, _), (_, vpsi, _, _) = _polar_fit(ft[sel], v[sel], sv[sel], ft[k])
        heading, s_head = psi % (2.0 * math.pi), math.sqrt(STRAIGHT_AHEAD_SIGMA_RAD**2 + vpsi)
        where = f"heading from GNSS track {ft[k] - t_s:.1f} s later (assumed straight ahead)"
    if gyro_sigma is not None:
        om_h = earth.OMEGA_IE * math.cos(lat0)
        w_l = euler_to_dcm(np.array([roll, pitch, 0.0])) @ w_b
        w_noise = float(np.max(np.std(dth[rows] / dt[rows, None], axis=0))) / math.sqrt(rows.size)
        s_w = math.hypot(float(gyro_sigma), w_noise)
        s_gc = math.hypot(s_w / om_h, s_tilt * abs(math.tan(lat0)))
        consistent = abs(math.hypot(w_l[0], w_l[1]) - om_h) <= 3.0 * math.sqrt(2.0) * s_w + om_h * s_tilt
        if consistent and s_gc < s_head:
            heading, s_head = math.atan2(-w_l[0], w_l[1]) % (2.0 * math.pi), s_gc
            where = "heading from gyrocompassing (the Earth rate)"
        elif not consistent:
            where += "; the gyros disagree with the Earth rate: no gyrocompassing"
    s_v = np.maximum(np.hypot(vm, svm), still_speed / 3.0)
    return Alignment(t_s, lat0, lon0, h0, np.zeros(3), euler_to_q([roll, pitch, heading]), f"{how}; {where}",
                     np.array([s_roll, s_pitch, s_head]), s_v, sp[inw].mean(axis=0))
