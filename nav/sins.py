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

The reference implementation here is plain numpy, one pair at a time; the compiled kernels of
:mod:`flightnav.nav.kernels` that replays and the live app run are held to the same numbers by the tests.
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


#: Attitude algorithms of :class:`Sins`.
ALGORITHMS = ("two-sample", "single-sample")
#: Vertical-channel modes of :class:`Sins`.
VERTICAL_MODES = ("baro", "height-aid", "free")
#: Default time constant of the third-order barometric loop, s.
BARO_TAU_S = 100.0


def baro_loop_gains(tau_s: float, lat: float, h: float) -> tuple[float, float, float]:
    """Gains of the third-order barometric vertical loop with a triple pole at ``-1/tau``.

    The loop (Widnall and Sinha, "Optimizing the gains of the baro-inertial vertical
    channel", 1980; Titterton and Weston, 2nd ed., §4.3.5 / §15.2)::

        dh  = h_ins - h_baro
        h'  = v_U - k1 dh
        v_U'= a_U - k2 dh - da
        da' = k3 dh

    has the error dynamics ``s^3 + k1 s^2 + (k2 - 2 g/R) s + k3 = 0`` (the ``2 g/R`` term is the
    vertical channel's own instability). Placing the three poles at ``-1/tau`` gives
    ``k1 = 3/tau``, ``k2 = 3/tau^2 + 2 g/R``, ``k3 = 1/tau^3``.

    Parameters
    ----------
    tau_s : float
        Loop time constant, s (default :data:`BARO_TAU_S`).
    lat, h : float
        Where ``g`` and the Gaussian mean radius ``R = sqrt(R_M R_N)`` are evaluated.

    Returns
    -------
    k1, k2, k3 : float
        1/s, 1/s^2, 1/s^3.
    """
    R_M, R_N = earth.radii(lat)
    w2 = 2.0 * float(earth.gravity_magnitude(lat, h)) / (float(np.sqrt(R_M * R_N)) + h)
    return 3.0 / tau_s, 3.0 / tau_s**2 + w2, 1.0 / tau_s**3


class Sins:
    """The compiled SINS with state: the engine of replays, the live loop and the filter.

    Runs :func:`nav.kernels.sins_run` (the algorithm of this module, steps 1-6) on blocks of
    increments of any length, one sample or millions: an unpaired last increment waits for
    the next call, so results do not depend on how a record is split. Position, velocity,
    attitude and sensor compensation can be read and corrected between calls (Kalman-filter
    feedback).

    Parameters
    ----------
    lat, lon, h : float
        Initial position, rad, rad, m.
    v_n : (3,)
        Initial ENU velocity, m/s.
    q_nb : (4,)
        Initial attitude, wxyz.
    ts : float
        IMU sample interval, s.
    algorithm : {"two-sample", "single-sample"}
        Attitude update: the two-sample rotation vector (coning compensated, the paper's) or
        a plain quaternion increment per sample (for comparison).
    vertical : {"baro", "height-aid", "free"}
        Vertical channel: third-order barometric loop (:func:`baro_loop_gains`, needs
        ``h_ref``), height replaced by ``h_ref`` after each update, or unaided (diverges with
        a time constant of ~570 s; docs/paper.md).
    baro_tau_s : float
        Time constant of the baro loop, s.
    """

    def __init__(self, lat, lon, h, v_n, q_nb, ts, algorithm: str = "two-sample", vertical: str = "baro",
                 baro_tau_s: float = BARO_TAU_S):
        if algorithm not in ALGORITHMS:
            raise ValueError(f"SINS algorithm {algorithm!r}: use one of {', '.join(ALGORITHMS)}")
        if vertical not in VERTICAL_MODES:
            raise ValueError(f"vertical channel {vertical!r}: use one of {', '.join(VERTICAL_MODES)}")
        if not baro_tau_s > 0:
            raise ValueError(f"baro_tau_s must be > 0, got {baro_tau_s}")
        from . import kernels as K

        self._K = K
        self.ts = float(ts)
        self.algorithm = algorithm
        self.vertical = vertical
        self.baro_tau_s = float(baro_tau_s)
        self._algo = K.TWO_SAMPLE if algorithm == "two-sample" else K.SINGLE_SAMPLE
        self._vmode = {"free": K.V_FREE, "height-aid": K.V_HEIGHT_AID, "baro": K.V_BARO}[vertical]
        self.gains = baro_loop_gains(self.baro_tau_s, lat, h) if vertical == "baro" else (0.0, 0.0, 0.0)
        self.state = np.zeros(K.N_STATE)
        self.state[K.S_LAT], self.state[K.S_LON], self.state[K.S_H] = lat, lon, h
        self.state[K.S_V] = v_n
        self.state[K.S_Q] = att.q_normalize(np.asarray(q_nb, dtype=float))
        self._pending: tuple | None = None  # an unpaired increment (dtheta, dv, h_ref)

    def describe(self) -> str:
        """One line naming the algorithm and the vertical channel, for outputs and reports."""
        v = {"baro": f"third-order barometric loop, tau {self.baro_tau_s:g} s",
             "height-aid": "height (and vertical velocity, when given) replaced by the reference after each update",
             "free": "unaided vertical channel"}[self.vertical]
        return f"{self.algorithm} attitude, update every 2 IMU samples; vertical: {v}"

    def run(self, dtheta_b, dv_b, h_ref=None, vu_ref=None, specific_force: bool = False) -> tuple[np.ndarray, ...]:
        """Advance over increments; return the solution at each completed pair's end.

        Parameters
        ----------
        dtheta_b, dv_b : (n, 3)
            Increments, rad and m/s (measured: sensor errors included).
        h_ref : (n,), optional
            Reference height at each increment's end (baro or truth), m; required by the
            aided vertical modes (the value at each pair's second increment is used).
        vu_ref : (n,), optional
            Reference vertical velocity at each increment's end, m/s; with
            ``vertical="height-aid"`` it is imposed with the height (the whole vertical
            channel then follows the reference; without it only the height does).
        specific_force : bool
            Also return ``f_n``.

        Returns
        -------
        pos : (m, 3)
            lat, lon (rad), h (m) at each pair end, ``m = (n + pending) // 2``.
        v_n : (m, 3)
            ENU velocity, m/s.
        q_nb : (m, 4)
            Attitude, wxyz.
        f_n : (m, 3)
            Only with ``specific_force``: each update's mean specific force in n,
            ``C_nb dv_b / T`` with the compensated increments, m/s^2.
        """
        dth = np.asarray(dtheta_b, dtype=float).reshape(-1, 3)
        dv = np.asarray(dv_b, dtype=float).reshape(-1, 3)
        aided = self._vmode != self._K.V_FREE
        if aided:
            if h_ref is None:
                raise ValueError(f"the {self.vertical!r} vertical channel needs h_ref")
            hr = np.asarray(h_ref, dtype=float).reshape(-1)
            if hr.shape[0] != dth.shape[0]:
                raise ValueError(f"h_ref has {hr.shape[0]} rows, the increments {dth.shape[0]}")
        else:
            hr = np.zeros(dth.shape[0])
        use_vu = vu_ref is not None and self._vmode == self._K.V_HEIGHT_AID
        if use_vu:
            vr = np.asarray(vu_ref, dtype=float).reshape(-1)
            if vr.shape[0] != dth.shape[0]:
                raise ValueError(f"vu_ref has {vr.shape[0]} rows, the increments {dth.shape[0]}")
        else:
            vr = np.zeros(dth.shape[0])
        if self._pending is not None:
            p_th, p_dv, p_h, p_v = self._pending
            dth, dv = np.vstack([p_th, dth]), np.vstack([p_dv, dv])
            hr, vr = np.concatenate([p_h, hr]), np.concatenate([p_v, vr])
            self._pending = None
        n = dth.shape[0]
        if n % 2:
            self._pending = (dth[-1:].copy(), dv[-1:].copy(), hr[-1:].copy(), vr[-1:].copy())
            dth, dv, hr, vr = dth[:-1], dv[:-1], hr[:-1], vr[:-1]
        m = n // 2
        pos, vel, quat = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 4))
        h_pairs = np.ascontiguousarray(hr[1::2]) if aided else np.empty(0)
        vu_pairs = np.ascontiguousarray(vr[1::2]) if use_vu else np.empty(0)
        k1, k2, k3 = self.gains
        f_n = np.empty((m if specific_force else 0, 3))
        self._K.sins_run(self.state, np.ascontiguousarray(dth), np.ascontiguousarray(dv), self.ts, self._algo,
                         self._vmode, k1, k2, k3, h_pairs, vu_pairs, pos, vel, quat, f_n)
        if specific_force:
            return pos, vel, quat, f_n
        return pos, vel, quat

    # -- state access (copies out, validated in) ----------------------------------------------
    @property
    def pos(self) -> np.ndarray:
        """(3,) lat, lon (rad), h (m) after the last completed pair."""
        return self.state[0:3].copy()

    @pos.setter
    def pos(self, value) -> None:
        self.state[0:3] = value

    @property
    def v_n(self) -> np.ndarray:
        """(3,) ENU velocity, m/s."""
        return self.state[self._K.S_V].copy()

    @v_n.setter
    def v_n(self, value) -> None:
        self.state[self._K.S_V] = value

    @property
    def q_nb(self) -> np.ndarray:
        """(4,) attitude, wxyz."""
        return self.state[self._K.S_Q].copy()

    @q_nb.setter
    def q_nb(self, value) -> None:
        self.state[self._K.S_Q] = att.q_normalize(np.asarray(value, dtype=float))

    @property
    def gyro_comp_b(self) -> np.ndarray:
        """(3,) gyro error subtracted from the measured rates, rad/s (filter feedback)."""
        return self.state[self._K.S_GYRO].copy()

    @gyro_comp_b.setter
    def gyro_comp_b(self, value) -> None:
        self.state[self._K.S_GYRO] = value

    @property
    def acc_comp_b(self) -> np.ndarray:
        """(3,) accelerometer error subtracted from the measured specific force, m/s^2."""
        return self.state[self._K.S_ACC].copy()

    @acc_comp_b.setter
    def acc_comp_b(self, value) -> None:
        self.state[self._K.S_ACC] = value

    @property
    def a_n(self) -> np.ndarray:
        """(3,) the last update's ENU acceleration (specific force + gravity + Coriolis), m/s^2."""
        return self.state[self._K.S_A].copy()
