"""The 15-state East-North-Up phi-angle error model of the SINS, and its discretization.

State (signs: :mod:`nav`, "Error states")::

    x = [phi (3), dv_n (3), dlat, dlon, dh, eps_b (3), nabla_b (3)]
          ATT       VEL      POS              GYRO       ACC

``phi`` rad (ENU, ``C_n'b = (I - [phi x]) C_nb``), ``dv_n`` m/s (ENU, computed - true),
``dlat, dlon`` rad and ``dh`` m (computed - true), ``eps_b`` rad/s and ``nabla_b`` m/s^2 (body
RFU, measured - true, *after* the SINS's own compensation: the residual sensor error). Blocks
are addressed by the slices :data:`ATT`, :data:`VEL`, :data:`POS`, :data:`GYRO`, :data:`ACC`
(single position states: :data:`DLAT`, :data:`DLON`, :data:`DH`), never by number.

Continuous model ``x' = F x + G w``, ``E[w w'] = Qc delta`` with the noise vector
``w = [w_g (3), w_a (3), u_g (3), u_a (3)]`` (gyro and accelerometer white noise, body; the
driving noises of the gyro and accelerometer error states), slices :data:`W_GYRO`,
:data:`W_ACC`, :data:`W_GYRO_DRIVE`, :data:`W_ACC_DRIVE`.

The equations (Qin Yongyuan, *Inertial Navigation*, 2nd ed., 2014, §9.4-9.5, eqs. of the
attitude, velocity and position errors; Yan Gongmin's PSINS ``etm.m``; Titterton & Weston,
*Strapdown Inertial Navigation Technology*, 2nd ed., §12.3.2), derived here from the
mechanization of :mod:`nav.sins` with ``omega_in = omega_ie + omega_en``::

    phi'   = -omega_in x phi + d omega_in - C_nb eps
    dv'    =  f_n x phi - (2 omega_ie + omega_en) x dv + v x (2 d omega_ie + d omega_en)
              + dg + C_nb nabla
    dlat'  =  dv_N / (R_M + h) - v_N (R_M' dlat + dh) / (R_M + h)^2
    dlon'  =  dv_E / ((R_N + h) cos L)
              + v_E / ((R_N + h) cos L) ((tan L - R_N' / (R_N + h)) dlat - dh / (R_N + h))
    dh'    =  dv_U                          (R' = dR/dL)
    eps'   = -eps / tau_g + u_g,   nabla' = -nabla / tau_a + u_a   (tau = inf: random constant)

``d omega_ie``, ``d omega_en`` and ``dg`` are the exact partial derivatives with respect to
``v``, ``L`` and ``h``, *including* the latitude derivatives of the radii of curvature
``R_M(L)``, ``R_N(L)`` and of normal gravity ``g(L, h)`` (PSINS ``etm`` drops the radius
derivatives and keeps a fitted gravity gradient: with them gone the attitude/position and
position/position blocks are off by 2e-3 and 6e-3, which the finite-difference test of
``tests/test_errorstate.py`` resolves; it measures at most 5e-6 for this F). The printed
equations of the paper (docs/paper.md) have typesetting errors; this F is proven against finite
differences of the compiled mechanization instead (``tests/test_errorstate.py``,
docs/filter.md).

Discretization over ``dt`` (:func:`discretize`): truncated series of ``exp(F dt)`` and of van
Loan's integral ``Qd = int_0^dt Phi(s) G Qc G' Phi(s)' ds``; :func:`discretize_van_loan` is
the exact reference (scipy ``expm``).

Sensor error states (:func:`sensor_state_model`): the IMU model is a constant bias plus a
first-order Gauss-Markov process per axis (:class:`nav.sensors.ImuSpec`); with 15 states one
of the two must stand for both, setting ``sensor_model``:

``"markov"`` (default)
    First-order Gauss-Markov whose stationary variance is the sensor error's whole mean square
    ``var0 = b^2 + sigma_b^2 + sigma_m^2`` (fixed bias, turn-on bias, Markov sigma) and whose
    driving noise is the Markov part's own, ``q = 2 sigma_m^2 / tau``; hence its correlation
    time ``tau_eff = tau var0 / sigma_m^2`` (2 tau for the paper's IMU: 600 s gyro, 2000 s
    accelerometer). The short-term drift rate is exact (it is all Markov) and an unobservable
    axis' variance stays at its true mean square; only the constant part's infinitely long
    memory is shortened to ``tau_eff``, a conservative approximation (the filter lets its
    estimate of a constant decorrelate). Monte Carlo: consistent (docs/filter.md).
``"random-constant"``
    Random constant (``tau = inf``) driven by the same ``q = 2 sigma_m^2 / tau`` (a random walk
    that matches the Gauss-Markov increments for ``dt << tau``), initial variance ``var0``.
    The constant part is exact; the Markov part's boundedness is lost, so an unobservable
    axis' variance grows as ``2 sigma_m^2 t / tau`` without limit (the paper's gyros: to 11
    times the true sigma in 5 h) and the filter becomes conservative (average NEES 12.7 instead
    of 15 over 10 minutes, docs/filter.md).

Axes without a Markov part (``sigma_m = 0``) are random constants in both settings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from . import attitude as att
from . import earth
from . import kernels as K

# --------------------------------------------------------------------------------------------
# State and noise layout
# --------------------------------------------------------------------------------------------

#: Number of error states.
N_STATES = 15
#: Attitude error phi, ENU, rad.
ATT = slice(0, 3)
#: Velocity error dv_n, ENU, m/s.
VEL = slice(3, 6)
#: Position error (dlat rad, dlon rad, dh m).
POS = slice(6, 9)
#: Gyro error eps_b (residual after compensation), body, rad/s.
GYRO = slice(9, 12)
#: Accelerometer error nabla_b (residual after compensation), body, m/s^2.
ACC = slice(12, 15)
#: Single position states (indices into the state vector).
DLAT, DLON, DH = POS.start, POS.start + 1, POS.start + 2
#: Blocks by name, in state order.
BLOCKS = {"ATT": ATT, "VEL": VEL, "POS": POS, "GYRO": GYRO, "ACC": ACC}
#: Names of the 15 states, for reports.
STATE_NAMES = ("phi_E", "phi_N", "phi_U", "dv_E", "dv_N", "dv_U", "dlat", "dlon", "dh",
               "eps_R", "eps_F", "eps_U", "nabla_R", "nabla_F", "nabla_U")
#: Units of the 15 states.
STATE_UNITS = ("rad",) * 3 + ("m/s",) * 3 + ("rad", "rad", "m") + ("rad/s",) * 3 + ("m/s^2",) * 3

#: Number of continuous noise inputs.
N_NOISE = 12
#: Gyro white rate noise (angle random walk), body, rad/sqrt(s).
W_GYRO = slice(0, 3)
#: Accelerometer white noise (velocity random walk), body, m/s/sqrt(s).
W_ACC = slice(3, 6)
#: Driving noise of the gyro error states.
W_GYRO_DRIVE = slice(6, 9)
#: Driving noise of the accelerometer error states.
W_ACC_DRIVE = slice(9, 12)

#: Settings of the sensor error states (module docstring).
SENSOR_MODELS = ("markov", "random-constant")
#: Default setting.
DEFAULT_SENSOR_MODEL = "markov"

#: Default 1-sigma floors of P0 (keep P0 positive definite when a part is known exactly):
#: attitude rad, velocity m/s, position m (ENU), gyro rad/s, accelerometer m/s^2.
P0_FLOOR = {"att_rad": 1e-7, "vel_m_s": 1e-4, "pos_m": 1e-3, "gyro_rad_s": 1e-12, "acc_m_s2": 1e-9}

_I3 = np.eye(3)


# --------------------------------------------------------------------------------------------
# The continuous model (compiled: the filter builds F at every propagation step)
# --------------------------------------------------------------------------------------------


@njit(cache=True)
def gravity_derivatives(lat, h):
    """Partial derivatives of :func:`nav.earth.gravity_magnitude` (Somigliana with the
    second-order height correction, TR8350.2 eqs. 4-1 and 4-3) w.r.t. latitude and height,
    (m/s^2 per rad, 1/s^2)."""
    s, c = math.sin(lat), math.cos(lat)
    s2 = s * s
    w = 1.0 - _E2 * s2
    g0 = _GAMMA_E * (1.0 + _K_SOM * s2) / math.sqrt(w)
    dg0_ds2 = _GAMMA_E * (_K_SOM / math.sqrt(w) + (1.0 + _K_SOM * s2) * 0.5 * _E2 / w**1.5)
    B = 1.0 - 2.0 / _A * (1.0 + _F + _M - 2.0 * _F * s2) * h + 3.0 * h * h / (_A * _A)
    dB_ds2 = 4.0 * _F * h / _A
    dB_dh = -2.0 / _A * (1.0 + _F + _M - 2.0 * _F * s2) + 6.0 * h / (_A * _A)
    return (dg0_ds2 * B + g0 * dB_ds2) * 2.0 * s * c, g0 * dB_dh


_A, _E2, _F, _M = earth.A, earth.E2, earth.F, earth.M_GRAV
_GAMMA_E, _K_SOM, _W_IE = earth.GAMMA_E, earth.K_SOMIGLIANA, earth.OMEGA_IE


@njit(cache=True)
def _skew(v):
    out = np.zeros((3, 3))
    out[0, 1], out[0, 2] = -v[2], v[1]
    out[1, 0], out[1, 2] = v[2], -v[0]
    out[2, 0], out[2, 1] = -v[1], v[0]
    return out


@njit(cache=True)
def _mm3(a, b):
    out = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]
    return out


@njit(cache=True)
def _F_into(out, lat, h, v, f_n, C, inv_tau_g, inv_tau_a, k1, k2):
    """Fill ``out`` (15, 15, zeros) with F; the equations of the module docstring. Scalars, not
    3 x 3 temporaries (the filter builds F at every epoch; each array would be an allocation)."""
    vE, vN, vU = v[0], v[1], v[2]
    s, c = math.sin(lat), math.cos(lat)
    t = s / c
    w = 1.0 - _E2 * s * s
    R_N = _A / math.sqrt(w)
    R_M = R_N * (1.0 - _E2) / w
    k = _E2 * s * c / w
    dR_N, dR_M = R_N * k, 3.0 * R_M * k  # d R / d lat
    Rm, Rn = R_M + h, R_N + h
    # Earth rate w_ie = [0, W c, W s], transport rate w_en and their partial derivatives (d_*_dp:
    # columns lat, lon, h; the lon column is zero)
    ie1, ie2 = _W_IE * c, _W_IE * s
    en0, en1, en2 = -vN / Rm, vE / Rn, vE * t / Rn
    ie_l1, ie_l2 = -_W_IE * s, _W_IE * c  # d w_ie / d lat (rows 1, 2)
    en_l0 = vN * dR_M / Rm**2  # d w_en / d lat
    en_l1 = -vE * dR_N / Rn**2
    en_l2 = vE * (1.0 / (c * c * Rn) - t * dR_N / Rn**2)
    en_h0 = vN / Rm**2  # d w_en / d h
    en_h1 = -vE / Rn**2
    en_h2 = -vE * t / Rn**2
    ev01 = -1.0 / Rm  # d w_en / d v: [0, 1], [1, 0], [2, 0]
    ev10 = 1.0 / Rn
    ev20 = t / Rn
    dg_dlat, dg_dh = gravity_derivatives(lat, h)
    # w_in = w_ie + w_en, w_2 = 2 w_ie + w_en, d_2 = 2 d w_ie + d w_en (lat and h columns)
    in0, in1, in2 = 0.0 + en0, ie1 + en1, ie2 + en2
    w20, w21, w22 = 2.0 * 0.0 + en0, 2.0 * ie1 + en1, 2.0 * ie2 + en2
    d2_l0, d2_l1, d2_l2 = 2.0 * 0.0 + en_l0, 2.0 * ie_l1 + en_l1, 2.0 * ie_l2 + en_l2
    d2_h0, d2_h1, d2_h2 = 2.0 * 0.0 + en_h0, 2.0 * 0.0 + en_h1, 2.0 * 0.0 + en_h2
    a0, v0, p0, g0, c0 = ATT.start, VEL.start, POS.start, GYRO.start, ACC.start
    # attitude: phi' = -omega_in x phi + d omega_in - C_nb eps
    out[a0 + 0, a0 + 1] = in2  # -[w_in x]
    out[a0 + 0, a0 + 2] = -in1
    out[a0 + 1, a0 + 0] = -in2
    out[a0 + 1, a0 + 2] = in0
    out[a0 + 2, a0 + 0] = in1
    out[a0 + 2, a0 + 1] = -in0
    out[a0 + 0, v0 + 1] = ev01
    out[a0 + 1, v0 + 0] = ev10
    out[a0 + 2, v0 + 0] = ev20
    out[a0 + 0, p0 + 0] = 0.0 + en_l0
    out[a0 + 1, p0 + 0] = ie_l1 + en_l1
    out[a0 + 2, p0 + 0] = ie_l2 + en_l2
    out[a0 + 0, p0 + 2] = 0.0 + en_h0
    out[a0 + 1, p0 + 2] = 0.0 + en_h1
    out[a0 + 2, p0 + 2] = 0.0 + en_h2
    # velocity: dv' = f_n x phi - (2 w_ie + w_en) x dv + v x (2 d w_ie + d w_en) + dg + C_nb nabla
    f0, f1, f2 = f_n[0], f_n[1], f_n[2]
    out[v0 + 0, a0 + 1] = -f2  # [f_n x]
    out[v0 + 0, a0 + 2] = f1
    out[v0 + 1, a0 + 0] = f2
    out[v0 + 1, a0 + 2] = -f0
    out[v0 + 2, a0 + 0] = -f1
    out[v0 + 2, a0 + 1] = f0
    # [v x] d w_en / d v - [w_2 x]; [v x] = [[0, -vU, vN], [vU, 0, -vE], [-vN, vE, 0]]
    out[v0 + 0, v0 + 0] = (0.0 * 0.0 + -vU * ev10 + vN * ev20) - 0.0
    out[v0 + 0, v0 + 1] = (0.0 * ev01 + -vU * 0.0 + vN * 0.0) - -w22
    out[v0 + 0, v0 + 2] = (0.0 * 0.0 + -vU * 0.0 + vN * 0.0) - w21
    out[v0 + 1, v0 + 0] = (vU * 0.0 + 0.0 * ev10 + -vE * ev20) - w22
    out[v0 + 1, v0 + 1] = (vU * ev01 + 0.0 * 0.0 + -vE * 0.0) - 0.0
    out[v0 + 1, v0 + 2] = (vU * 0.0 + 0.0 * 0.0 + -vE * 0.0) - -w20
    out[v0 + 2, v0 + 0] = (-vN * 0.0 + vE * ev10 + 0.0 * ev20) - -w21
    out[v0 + 2, v0 + 1] = (-vN * ev01 + vE * 0.0 + 0.0 * 0.0) - w20
    out[v0 + 2, v0 + 2] = (-vN * 0.0 + vE * 0.0 + 0.0 * 0.0) - 0.0
    # [v x] d_2 (lat and h columns; the lon column is zero), gravity
    out[v0 + 0, p0 + 0] = 0.0 * d2_l0 + -vU * d2_l1 + vN * d2_l2
    out[v0 + 1, p0 + 0] = vU * d2_l0 + 0.0 * d2_l1 + -vE * d2_l2
    out[v0 + 2, p0 + 0] = (-vN * d2_l0 + vE * d2_l1 + 0.0 * d2_l2) - dg_dlat
    out[v0 + 0, p0 + 2] = 0.0 * d2_h0 + -vU * d2_h1 + vN * d2_h2
    out[v0 + 1, p0 + 2] = vU * d2_h0 + 0.0 * d2_h1 + -vE * d2_h2
    out[v0 + 2, p0 + 2] = (-vN * d2_h0 + vE * d2_h1 + 0.0 * d2_h2) - dg_dh
    for i in range(3):
        for j in range(3):
            out[a0 + i, g0 + j] = -C[i, j]
            out[v0 + i, c0 + j] = C[i, j]
    # position: [lat, lon, h]' = [v_N / (R_M + h), v_E / ((R_N + h) cos lat), v_U]
    out[DLAT, VEL.start + 1] = 1.0 / Rm
    out[DLON, VEL.start + 0] = 1.0 / (Rn * c)
    out[DH, VEL.start + 2] = 1.0
    out[DLAT, DLAT] = -vN * dR_M / Rm**2
    out[DLAT, DH] = -vN / Rm**2
    out[DLON, DLAT] = vE / (Rn * c) * (t - dR_N / Rn)
    out[DLON, DH] = -vE / (Rn * Rn * c)
    # sensor errors: x' = -x / tau (+ driving noise)
    for i in range(3):
        out[GYRO.start + i, GYRO.start + i] = -inv_tau_g[i]
        out[ACC.start + i, ACC.start + i] = -inv_tau_a[i]
    # third-order baro loop of the SINS (optional): h' -= k1 dh, v_U' -= k2 dh
    out[DH, DH] -= k1
    out[VEL.start + 2, DH] -= k2


def _inv_tau(tau) -> np.ndarray:
    # 1 / inf = 0 (random constant); tau > 0 is checked by the specs
    return 1.0 / np.broadcast_to(np.asarray(tau, dtype=float), (3,))


def F(lat, h, v_n, f_n, C_nb, gyro_tau_s=math.inf, acc_tau_s=math.inf, baro_gains=None) -> np.ndarray:
    """System matrix of the 15-state error model at one navigation state.

    Parameters
    ----------
    lat, h : float
        Latitude (rad) and height (m).
    v_n : (3,)
        ENU velocity, m/s.
    f_n : (3,)
        Specific force resolved in n (mean over the interval), m/s^2.
    C_nb : (3, 3)
        Attitude DCM (mean over the interval).
    gyro_tau_s, acc_tau_s : float or (3,)
        Correlation times of the sensor error states, s; ``inf`` = random constant.
    baro_gains : (k1, k2, k3), optional
        With the SINS's third-order baro loop (:func:`nav.sins.baro_loop_gains`), add its
        ``-k1 dh`` (height row) and ``-k2 dh`` (vertical velocity row) feedback terms. The
        loop's integrator and the altimeter error are not states: an approximation, see
        docs/filter.md.

    Returns
    -------
    (15, 15) ndarray
        ``F``, blocks as in the module docstring. The radii of curvature and their latitude
        derivatives ``dR_N/dL = R_N e^2 sin L cos L / (1 - e^2 sin^2 L)``,
        ``dR_M/dL = 3 R_M e^2 sin L cos L / (1 - e^2 sin^2 L)`` are taken at ``lat``.
    """
    out = np.zeros((N_STATES, N_STATES))
    k1, k2 = (0.0, 0.0) if baro_gains is None else (float(baro_gains[0]), float(baro_gains[1]))
    _F_into(out, float(lat), float(h), np.ascontiguousarray(v_n, dtype=float), np.ascontiguousarray(f_n, dtype=float),
            np.ascontiguousarray(C_nb, dtype=float), _inv_tau(gyro_tau_s), _inv_tau(acc_tau_s), k1, k2)
    return out


def G(C_nb) -> np.ndarray:
    """Noise input matrix (15, 12): ``phi' = -C_nb w_g``, ``dv' = C_nb w_a``, sensor states driven by ``u``."""
    C = np.asarray(C_nb, dtype=float)
    out = np.zeros((N_STATES, N_NOISE))
    out[ATT, W_GYRO] = -C
    out[VEL, W_ACC] = C
    out[GYRO, W_GYRO_DRIVE] = _I3
    out[ACC, W_ACC_DRIVE] = _I3
    return out


@njit(cache=True)
def _gqg_into(out, C, qc):
    for i in range(3):
        for j in range(3):
            a = 0.0
            b = 0.0
            for k in range(3):
                a += C[i, k] * qc[W_GYRO.start + k] * C[j, k]
                b += C[i, k] * qc[W_ACC.start + k] * C[j, k]
            out[ATT.start + i, ATT.start + j] = a
            out[VEL.start + i, VEL.start + j] = b
        out[GYRO.start + i, GYRO.start + i] = qc[W_GYRO_DRIVE.start + i]
        out[ACC.start + i, ACC.start + i] = qc[W_ACC_DRIVE.start + i]


def GQG(C_nb, qc) -> np.ndarray:
    """``G Qc G'`` (15, 15) for a diagonal ``Qc`` given by its diagonal ``qc`` (12,), by blocks:
    ``C diag(qc[W_GYRO]) C'`` (attitude), ``C diag(qc[W_ACC]) C'`` (velocity), the driving
    noises on the sensor states."""
    out = np.zeros((N_STATES, N_STATES))
    _gqg_into(out, np.ascontiguousarray(C_nb, dtype=float), np.ascontiguousarray(qc, dtype=float))
    return out


# --------------------------------------------------------------------------------------------
# Sensor error states, process noise, initial covariance
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorStateModel:
    """How the 6 sensor error states model an :class:`nav.sensors.ImuSpec` (module docstring).

    Attributes
    ----------
    sensor_model : str
        ``"markov"`` or ``"random-constant"``.
    gyro_tau_s, acc_tau_s : (3,)
        Correlation times used in ``F`` (``inf``: random constant), s.
    qc : (12,)
        Diagonal of ``Qc``: ARW^2 (rad^2/s), VRW^2 (m^2/s^3), gyro and accelerometer driving
        noise densities (rad^2/s^3, m^2/s^5).
    gyro_var0, acc_var0 : (3,)
        Initial variances of the sensor states, ``b^2 + sigma_b^2 + sigma_m^2``.

    ``"markov"``: ``tau = tau_m var0 / sigma_m^2``, ``q = 2 sigma_m^2 / tau_m``;
    ``"random-constant"``: ``tau = inf``, the same ``q``; axes with ``sigma_m = 0``: ``tau = inf``,
    ``q = 0`` in both.
    """

    sensor_model: str
    gyro_tau_s: np.ndarray
    acc_tau_s: np.ndarray
    qc: np.ndarray
    gyro_var0: np.ndarray
    acc_var0: np.ndarray

    @property
    def Qc(self) -> np.ndarray:
        """(12, 12) diagonal continuous noise matrix."""
        return np.diag(self.qc)


def _one_sensor(bias, bias_sigma, m_sigma, m_tau, sensor_model):
    var0 = bias**2 + bias_sigma**2 + m_sigma**2
    has_m = (m_sigma > 0.0) & np.isfinite(m_tau)
    tau_safe = np.where(has_m, m_tau, 1.0)
    if sensor_model == "markov":
        # stationary variance = the total mean square, driving noise = the Markov part's own:
        # tau_eff = tau var0 / sigma_m^2, q = 2 var0 / tau_eff = 2 sigma_m^2 / tau
        m2 = np.where(has_m, m_sigma**2, 1.0)
        tau = np.where(has_m, tau_safe * var0 / m2, math.inf)
        q = np.where(has_m, 2.0 * m_sigma**2 / tau_safe, 0.0)
    else:
        tau = np.full(3, math.inf)
        q = np.where(has_m, 2.0 * m_sigma**2 / tau_safe, 0.0)
    return tau, q, var0


def sensor_state_model(imu_spec, sensor_model: str = DEFAULT_SENSOR_MODEL) -> SensorStateModel:
    """Sensor-state model of an :class:`nav.sensors.ImuSpec` (module docstring, docs/filter.md).

    Scale-factor errors of the spec are not modelled (the paper has none).
    """
    if sensor_model not in SENSOR_MODELS:
        raise ValueError(f"sensor_model {sensor_model!r}: use one of {', '.join(SENSOR_MODELS)}")
    s = imu_spec
    g_tau, g_q, g_var = _one_sensor(s.gyro_bias_rad_s, s.gyro_bias_sigma_rad_s, s.gyro_markov_sigma_rad_s,
                                    s.gyro_markov_tau_s, sensor_model)
    a_tau, a_q, a_var = _one_sensor(s.acc_bias_m_s2, s.acc_bias_sigma_m_s2, s.acc_markov_sigma_m_s2,
                                    s.acc_markov_tau_s, sensor_model)
    qc = np.zeros(N_NOISE)
    qc[W_GYRO] = s.gyro_arw_rad_sqrt_s**2
    qc[W_ACC] = s.acc_vrw_m_s_sqrt_s**2
    qc[W_GYRO_DRIVE] = g_q
    qc[W_ACC_DRIVE] = a_q
    return SensorStateModel(sensor_model, g_tau, a_tau, qc, g_var, a_var)


def Qc(imu_spec, sensor_model: str = DEFAULT_SENSOR_MODEL) -> np.ndarray:
    """(12, 12) continuous noise matrix of :func:`G`'s inputs for an ImuSpec."""
    return sensor_state_model(imu_spec, sensor_model).Qc


def P0(init_spec, imu_spec, lat, h, q_nb, sensor_model: str = DEFAULT_SENSOR_MODEL, floor=None) -> np.ndarray:
    """Initial covariance (15, 15) from an :class:`nav.sensors.InitialErrorSpec` and an ImuSpec.

    Attitude from :meth:`InitialErrorSpec.covariances` at ``q_nb`` (mean squares: fixed^2 +
    sigma^2); velocity as given; position from ENU metres to (lat, lon, h) with the radii at
    ``lat, h`` (``dlat = dN/(R_M+h)``, ``dlon = dE/((R_N+h) cos L)``); sensor states
    ``b^2 + sigma_b^2 + sigma_m^2`` per axis. Each diagonal is raised to at least the
    ``floor`` 1-sigmas (dict like :data:`P0_FLOOR`, which is the default; ``{}`` for none).
    """
    fl = dict(P0_FLOOR if floor is None else floor)
    P_phi, P_vel, P_pos_n = init_spec.covariances(np.asarray(q_nb, dtype=float))
    R_M, R_N = (float(r) for r in earth.radii(float(lat)))
    sc = np.array([1.0 / (R_M + h), 1.0 / ((R_N + h) * math.cos(lat)), 1.0])  # (lat, lon, h) per (N, E, U) m
    T = np.zeros((3, 3))
    T[0, 1], T[1, 0], T[2, 2] = sc[0], sc[1], sc[2]  # [dlat, dlon, dh] = T [dE, dN, dU]
    sm = sensor_state_model(imu_spec, sensor_model)
    P = np.zeros((N_STATES, N_STATES))
    P[ATT, ATT] = P_phi
    P[VEL, VEL] = P_vel
    P[POS, POS] = T @ P_pos_n @ T.T
    P[GYRO, GYRO] = np.diag(sm.gyro_var0)
    P[ACC, ACC] = np.diag(sm.acc_var0)

    def raise_floor(sl, sig):
        for i in range(sl.start, sl.stop):
            s2 = sig[i - sl.start] ** 2 if np.ndim(sig) else sig**2
            P[i, i] = max(P[i, i], s2)

    if "att_rad" in fl:
        raise_floor(ATT, fl["att_rad"])
    if "vel_m_s" in fl:
        raise_floor(VEL, fl["vel_m_s"])
    if "pos_m" in fl:
        raise_floor(POS, np.array([fl["pos_m"] * sc[0], fl["pos_m"] * sc[1], fl["pos_m"]]))
    if "gyro_rad_s" in fl:
        raise_floor(GYRO, fl["gyro_rad_s"])
    if "acc_m_s2" in fl:
        raise_floor(ACC, fl["acc_m_s2"])
    return P


# --------------------------------------------------------------------------------------------
# Measurement: BDII position (ENU metres) and velocity
# --------------------------------------------------------------------------------------------

#: Measurement rows: position difference E, N, U (m) and velocity difference E, N, U (m/s).
Z_POS = slice(0, 3)
Z_VEL = slice(3, 6)
N_MEAS = 6


def measurement_matrix(lat, h) -> np.ndarray:
    """``H`` (6, 15) of ``Z = [p_SINS - p_BDII (ENU m); v_SINS - v_BDII]``.

    ``dE = (R_N + h) cos L dlon``, ``dN = (R_M + h) dlat``, ``dU = dh``; ``dv = dv_n``.
    """
    R_M, R_N = (float(r) for r in earth.radii(float(lat)))
    H = np.zeros((N_MEAS, N_STATES))
    H[Z_POS.start + 0, DLON] = (R_N + h) * math.cos(lat)
    H[Z_POS.start + 1, DLAT] = R_M + h
    H[Z_POS.start + 2, DH] = 1.0
    H[Z_VEL, VEL] = _I3
    return H


# --------------------------------------------------------------------------------------------
# Discretization
# --------------------------------------------------------------------------------------------

#: Default order of the series of :func:`discretize`.
DISCRETIZATION_ORDER = 5


@njit(cache=True)
def _series(F_c, Q_c, dt, order):
    """:func:`_series_core` for Python callers (``discretize``, the filterpy engine); compiled
    code (``nav.integration._run_block``) calls the core. (With one function for both, a copy
    linked into the block loop's cache before an edit of this file broke the return of arrays
    to Python: "NRT_adapt_ndarray_to_python: descr is NULL".)"""
    return _series_core(F_c, Q_c, dt, order)


@njit(cache=True)
def _series_core(F_c, Q_c, dt, order):
    """:func:`_series_into` with its own outputs and work arrays: ``(Phi, Qd)``."""
    n = F_c.shape[0]
    Phi, Qd = np.empty((n, n)), np.empty((n, n))
    _series_into(F_c, Q_c, dt, order, Phi, Qd, *_series_work(n))
    return Phi, Qd


@njit(cache=True)
def _series_work(n):
    """Work arrays of :func:`_series_into` for ``n`` states (allocated once by a loop that
    discretizes at every epoch)."""
    return (np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n)),
            np.empty(n + 1, dtype=np.int64), np.empty(n * n, dtype=np.int64), np.empty(n * n), np.empty(n * n))


@njit(cache=True)
def _series_into(F_c, Q_c, dt, order, Phi, Qd, term, tmp, L, FL, ptr, idx, val_f, val_a):
    """The truncated series of :func:`discretize` into ``Phi``, ``Qd`` (n, n), with the work
    arrays of :func:`_series_work`.

    Phi = I + A + A^2/2 + ..., A = F dt; Qd = Q dt + L(Q) dt^2/2 + ..., L(X) = F X + (F X)'
    (= F X + X F' for a symmetric X: Q is taken as (Q + Q') / 2, so every L^k(Q) and Qd are
    formed on their upper triangle and mirrored, exactly symmetric). The products have the
    sparse F on the left, A^k/k! = (A/k) (A^(k-1)/(k-1)!) and F L, over F's non-zeros found
    once (:func:`nav.kernels.sparse_rows`, :func:`nav.kernels.sparse_mat_mul_into`: the same
    operations in the same order as :func:`nav.kernels.mat_mul` of ``A / k`` and ``F``, so the
    same numbers, without the 225 tests and the allocation of each product; a term's rows of
    the sensor states, diagonal as F's, enter by their diagonal alone). Loops, not array
    expressions (which take numba several times longer to compile).
    """
    n = F_c.shape[0]
    K.sparse_rows(F_c, ptr, idx, val_f)
    for c in range(ptr[n]):
        val_a[c] = val_f[c] * dt  # = A[i, k]
    for i in range(n):
        for j in range(n):
            a = F_c[i, j] * dt
            term[i, j] = a
            Phi[i, j] = (1.0 if i == j else 0.0) + a
        for j in range(i, n):
            q = 0.5 * (Q_c[i, j] + Q_c[j, i])
            L[i, j] = q
            L[j, i] = q
            Qd[i, j] = q * dt
            Qd[j, i] = q * dt
    s = K.diagonal_tail(ptr, idx)  # F's rows s.. (the sensor states) are diagonal, and so every term's
    for k in range(2, order + 1):
        K.sparse_mat_mul_diag_into(ptr, idx, val_a, 1.0 / k, term, tmp, s, Phi)  # (A / k) term, Phi += it
        term, tmp = tmp, term
    fac = dt
    for k in range(2, order + 1):
        K.sparse_mat_mul_into(ptr, idx, val_f, 1.0, L, FL)  # F L
        fac = fac * dt / k
        for i in range(n):
            for j in range(i, n):
                x = FL[i, j] + FL[j, i]
                L[i, j] = x
                L[j, i] = x
                q = Qd[i, j] + x * fac
                Qd[i, j] = q
                Qd[j, i] = q


def discretize(F_c, Q_c, dt: float, order: int = DISCRETIZATION_ORDER) -> tuple[np.ndarray, np.ndarray]:
    """Transition matrix and process noise over ``dt`` by truncated series.

    ``Phi = sum_{k=0..order} (F dt)^k / k!`` and, from van Loan's integral
    ``Qd = int_0^dt Phi(s) Q Phi(s)' ds = sum_{k>=1} L^(k-1)(Q) dt^k / k!`` with
    ``L(X) = F X + X F'``, the terms ``k = 1 .. order``. Order 2 is the textbook
    ``Phi = I + F dt + (F dt)^2/2``, ``Qd = Q dt + (F Q + Q F') dt^2/2``; it misses the
    ``dt^3`` term of the velocity variance driven by the gyro noise through ``f_n x phi``
    (``g^2 ARW^2 dt^3/3``) and the ``dt^5`` position variance driven by the accelerometer
    error states' noise, which dominates the paper IMU's position noise (its VRW is tiny).
    The default order 5 agrees with :func:`discretize_van_loan` to 1e-9 (Phi, relative per
    block) and 1e-3 (Qd, relative to ``sqrt(Qd_ii Qd_jj)``) at ``dt = 1 s``
    (``tests/test_errorstate.py``).

    Parameters
    ----------
    F_c : (n, n)
        Continuous system matrix (held constant over ``dt``).
    Q_c : (n, n)
        ``G Qc G'``, the continuous noise covariance in state space (:func:`GQG`).
    dt : float
        Interval, s.
    order : int
        Truncation order (>= 1).

    Returns
    -------
    Phi, Qd : (n, n)
        Qd symmetric.
    """
    if order < 1:
        raise ValueError(f"order must be >= 1, got {order}")
    return _series(np.ascontiguousarray(F_c, dtype=float), np.ascontiguousarray(Q_c, dtype=float), float(dt), int(order))


def discretize_van_loan(F_c, Q_c, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ``Phi = expm(F dt)`` and ``Qd`` by van Loan's method (C. F. van Loan, "Computing
    integrals involving the matrix exponential", IEEE Trans. Autom. Control 23 (3), 1978):
    ``expm([[-F, Q], [0, F']] dt) = [[., B12], [0, B22]]``, ``Phi = B22'``, ``Qd = Phi B12``."""
    from scipy.linalg import expm

    n = F_c.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F_c
    M[:n, n:] = Q_c
    M[n:, n:] = F_c.T
    B = expm(M * dt)
    Phi = B[n:, n:].T
    Qd = Phi @ B[:n, n:]
    return Phi, 0.5 * (Qd + Qd.T)


# --------------------------------------------------------------------------------------------
# Error state from two navigation states (truth, tests, finite differences)
# --------------------------------------------------------------------------------------------


def nav_error_state(pos, v_n, q_nb, pos_true, v_n_true, q_nb_true) -> np.ndarray:
    """The first 9 error states (ATT, VEL, POS) of a computed state against a true one.

    ``phi = q2rv(q_true ⊗ q*)`` (exact, :func:`nav.metrics.attitude_error_phi`),
    ``dv = v - v_true``, ``[dlat, dlon, dh] = pos - pos_true`` (``dlon`` wrapped). Shapes
    ``(..., 3)``/``(..., 4)`` in, ``(..., 9)`` out.
    """
    phi = att.q_to_rv(att.q_mult(q_nb_true, att.q_conj(q_nb)))
    dv = np.asarray(v_n, dtype=float) - np.asarray(v_n_true, dtype=float)
    dp = np.asarray(pos, dtype=float) - np.asarray(pos_true, dtype=float)
    dp[..., 1] = np.mod(dp[..., 1] + np.pi, 2.0 * np.pi) - np.pi
    return np.concatenate([phi, dv, dp], axis=-1)


def apply_nav_error(pos, v_n, q_nb, dx9):
    """A navigation state with errors ``dx9`` (ATT, VEL, POS parts) added: the inverse of
    :func:`nav_error_state` (``q' = rv2q(-phi) ⊗ q``, ``v' = v + dv``, ``pos' = pos + dp``)."""
    dx9 = np.asarray(dx9, dtype=float)
    q = att.q_normalize(att.q_mult(att.rv_to_q(-dx9[ATT]), q_nb))
    return np.asarray(pos, dtype=float) + dx9[POS], np.asarray(v_n, dtype=float) + dx9[VEL], q


__all__ = [
    "N_STATES", "ATT", "VEL", "POS", "GYRO", "ACC", "DLAT", "DLON", "DH", "BLOCKS", "STATE_NAMES", "STATE_UNITS",
    "N_NOISE", "W_GYRO", "W_ACC", "W_GYRO_DRIVE", "W_ACC_DRIVE", "SENSOR_MODELS", "DEFAULT_SENSOR_MODEL", "P0_FLOOR",
    "gravity_derivatives", "F", "G", "GQG", "SensorStateModel", "sensor_state_model",
    "Qc", "P0", "Z_POS", "Z_VEL", "N_MEAS", "measurement_matrix", "DISCRETIZATION_ORDER", "discretize",
    "discretize_van_loan", "nav_error_state", "apply_nav_error",
]
