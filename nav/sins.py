"""Strapdown INS mechanization, East-North-Up, two-sample rotation-vector attitude.

This module defines *the* discrete algorithm of flightnav's SINS (the IMU synthesis in
``flightmodel.imu`` inverts exactly this algorithm, so an error-free IMU reproduces the truth).
One update consumes a pair of IMU increments ``(dtheta_1, dv_1), (dtheta_2, dv_2)`` over
``T = 2 ts`` (pairs start at IMU row 0 of a flight file) and proceeds as in Qin Yongyuan,
*Inertial Navigation*, 2nd ed., §9.3-9.4, and Yan Gongmin's PSINS ``insupdate``:

1. Extrapolate to the middle of the interval with the previous update's acceleration ``a_n``
   (zero before the first update): ``v_mid = v + a_n T/2``,
   ``p_mid = p + Mpv(p) v_mid T/2``.
2. Earth terms at the middle: ``omega_in_n = omega_ie_n + omega_en_n``,
   ``g_cc = g_n - (2 omega_ie_n + omega_en_n) x v_mid``; ``zeta = omega_in_n T``.
3. Coning and sculling compensation (:func:`compensate_pair`):
   ``phi = dth1 + dth2 + 2/3 dth1 x dth2``,
   ``dv = dv1 + dv2 + 1/2 (dth1+dth2) x (dv1+dv2) + 2/3 (dth1 x dv2 + dv1 x dth2)``.
4. Velocity: ``a_n = (I - [zeta/2 x]) C_nb dv / T + g_cc``; ``v+ = v + a_n T``.
5. Position: ``p+ = p + Mpv(p_mid) (v + v+)/2 T``.
6. Attitude: ``q_nb+ = rv2q(-zeta) ⊗ q_nb ⊗ rv2q(phi)``, normalized.

The reference implementation here is plain numpy, one pair at a time; the fast replay engine
(compiled) of a later issue must give the same numbers.
"""

from __future__ import annotations

import numpy as np

from . import attitude as att
from . import earth


def compensate_pair(dth1, dth2, dv1, dv2):
    """Two-sample coning and sculling compensation over one update interval.

    Parameters
    ----------
    dth1, dth2 : (..., 3)
        Angle increments of the two sub-intervals, body frame, rad.
    dv1, dv2 : (..., 3)
        Velocity increments, body frame, m/s.

    Returns
    -------
    phi : (..., 3)
        Rotation vector of the body over the interval, ``dth1 + dth2 + 2/3 dth1 x dth2``
        (Qin eq. 9.3.37, two-sample coning compensation), rad.
    dv_b : (..., 3)
        Velocity increment in the body frame at the start of the interval with rotation and
        sculling compensation (Qin eqs. 9.4.20-9.4.25), m/s.
    """
    s_th = dth1 + dth2
    s_dv = dv1 + dv2
    phi = s_th + (2.0 / 3.0) * np.cross(dth1, dth2)
    dv_b = s_dv + 0.5 * np.cross(s_th, s_dv) + (2.0 / 3.0) * (np.cross(dth1, dv2) + np.cross(dv1, dth2))
    return phi, dv_b


def midpoint_terms(lat, lon, h, v_n, a_n_prev, T):
    """Earth terms at the extrapolated middle of an update interval (steps 1-2).

    Parameters
    ----------
    lat, lon, h : float or (n,)
        Position at the start of the interval (rad, rad, m).
    v_n : (..., 3)
        ENU velocity at the start, m/s.
    a_n_prev : (..., 3)
        The previous update's ENU acceleration ``a_n`` (zeros before the first), m/s^2.
    T : float
        Update interval (two IMU samples), s.

    Returns
    -------
    omega_in_n : (..., 3)
        Rotation rate of the n frame relative to inertial space, rad/s.
    g_cc : (..., 3)
        ``g_n - (2 omega_ie_n + omega_en_n) x v_mid``, m/s^2.
    Mpv_mid : (..., 3, 3)
        :func:`nav.earth.Mpv` at the extrapolated middle position.
    """
    v_mid = v_n + a_n_prev * (0.5 * T)
    dp = np.einsum("...ij,...j->...i", earth.Mpv(lat, h), v_mid) * (0.5 * T)
    lat_m = lat + dp[..., 0]
    h_m = h + dp[..., 2]
    w_ie = earth.omega_ie_n(lat_m)
    w_en = earth.omega_en_n(lat_m, h_m, v_mid)
    g_cc = earth.gravity_n(lat_m, h_m) - np.cross(2.0 * w_ie + w_en, v_mid)
    return w_ie + w_en, g_cc, earth.Mpv(lat_m, h_m)


class ReferenceSINS:
    """Plain-numpy SINS following the module's algorithm exactly (one pair per call).

    Parameters
    ----------
    lat, lon, h : float
        Initial position, rad, rad, m.
    v_n : (3,)
        Initial ENU velocity, m/s.
    q_nb : (4,)
        Initial attitude, wxyz.
    ts : float
        IMU sample interval, s (an update spans two samples).
    """

    def __init__(self, lat, lon, h, v_n, q_nb, ts):
        self.pos = np.array([lat, lon, h], dtype=float)
        self.v_n = np.array(v_n, dtype=float)
        self.q_nb = att.q_normalize(np.asarray(q_nb, dtype=float))
        self.a_n = np.zeros(3)
        self.T = 2.0 * ts

    def update(self, dth1, dth2, dv1, dv2, h_aid=None):
        """One two-sample update; ``h_aid`` (m), if given, replaces the computed height."""
        T = self.T
        lat, lon, h = self.pos
        w_in, g_cc, Mpv_mid = midpoint_terms(lat, lon, h, self.v_n, self.a_n, T)
        phi, dv_b = compensate_pair(np.asarray(dth1), np.asarray(dth2), np.asarray(dv1), np.asarray(dv2))
        zeta = w_in * T
        f_n = att.q_rotate(self.q_nb, dv_b) / T
        a_n = f_n - 0.5 * np.cross(zeta, f_n) + g_cc
        v_new = self.v_n + a_n * T
        self.pos = self.pos + Mpv_mid @ (0.5 * (self.v_n + v_new)) * T
        if h_aid is not None:
            self.pos[2] = h_aid
        self.v_n = v_new
        self.a_n = a_n
        self.q_nb = att.q_normalize(att.q_mult(att.q_mult(att.rv_to_q(-zeta), self.q_nb), att.rv_to_q(phi)))
        return self.pos.copy(), self.v_n.copy(), self.q_nb.copy()
