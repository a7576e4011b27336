"""IMU errors: bias, Gauss-Markov drift, white noise and scale factor on error-free increments (paper eqs. 1-4)."""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np
from numba import njit

from .spec import ImuSpec
from .streams import generator, seed_sequence


class ImuTrueErrors(NamedTuple):
    """True sensor errors per IMU sample (measured - true), the states an error-state filter estimates.

    Row ``k`` is the error at the *end* of increment ``k`` (time ``t_{k+1}``): the constant
    bias (fixed plus turn-on) plus the Gauss-Markov state there. White noise and scale-factor
    error are not included.
    """

    gyro: np.ndarray
    """(n, 3) gyro error ``eps_b + eps_r``, rad/s, body axes."""
    acc: np.ndarray
    """(n, 3) accelerometer error ``nabla_b + nabla_r``, m/s^2, body axes."""


def _x_minus_tanh(x):
    """``x - tanh(x)`` without cancellation for small ``x`` (array)."""
    x = np.asarray(x, dtype=float)
    small = x < 1e-2
    xs = np.where(small, x, 0.0)
    series = xs**3 / 3.0 - 2.0 * xs**5 / 15.0 + 17.0 * xs**7 / 315.0
    with np.errstate(invalid="ignore"):
        direct = x - np.tanh(x)
    return np.where(small, series, direct)


def _markov_discrete(sigma, tau, ts):
    """Exact discretization of a first-order Gauss-Markov process and of its integral.

    Over one interval ``ts``: ``x+ = a x + c n1`` and ``int x dt = beta (x + x+) + d n2``
    with independent unit normals ``n1, n2`` (the integral's part correlated with ``n1`` is
    carried by ``x+``): ``a = exp(-ts/tau)``, ``c = sigma sqrt(1 - a^2)``,
    ``beta = tau tanh(ts/(2 tau))`` (-> ts/2, the trapezoid), ``d^2 = 4 sigma^2 tau^2
    (u - tanh u)``, ``u = ts/(2 tau)`` (-> ``sigma^2 ts^3/(6 tau)``). Arrays (k,) in, out.
    """
    sigma = np.asarray(sigma, dtype=float)
    tau = np.asarray(tau, dtype=float)
    on = sigma > 0.0
    tau_s = np.where(on, tau, 1.0)
    a = np.where(on, np.exp(-ts / tau_s), 0.0)
    c = np.where(on, sigma * np.sqrt(-np.expm1(-2.0 * ts / tau_s)), 0.0)
    beta = np.where(on, tau_s * np.tanh(ts / (2.0 * tau_s)), 0.0)
    d2 = np.where(on, 4.0 * sigma**2 * tau_s**2 * _x_minus_tanh(ts / (2.0 * tau_s)), 0.0)
    return a, c, beta, d2


@njit(cache=True)
def _imu_kernel(dth, dv, zw, zm, have_w, have_m, gain, binc, bias, sdw, a, c, beta, x, out_th, out_dv, err):
    # one sample after the other, the same arithmetic for every sample whatever the block
    m = dth.shape[0]
    for k in range(m):
        for i in range(6):
            xi = x[i]
            xn = a[i] * xi
            if have_m:
                xn += c[i] * zm[k, i]
            e = binc[i] + beta[i] * (xi + xn)
            if have_w:
                e += sdw[i] * zw[k, i]
            if i < 3:
                out_th[k, i] = gain[i] * dth[k, i] + e
            else:
                out_dv[k, i - 3] = gain[i] * dv[k, i - 3] + e
            err[k, i] = bias[i] + xn
            x[i] = xn


_POOL: ThreadPoolExecutor | None = None


def _pool() -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="nav-sensors")
    return _POOL


class ImuErrors:
    """Stateful IMU error generator: applies an :class:`ImuSpec` to error-free increments.

    For each axis, over the increment interval ``[t_k, t_k + ts]`` (paper eqs. 1-4)::

        dtheta_meas = (1 + s_g 1e-6) dtheta + eps_b ts + int eps_r dt + N sqrt(ts) n
        dv_meas     = (1 + s_a 1e-6) dv     + nabla_b ts + int nabla_r dt + V sqrt(ts) n

    with the Gauss-Markov processes propagated exactly, ``x_{k+1} = exp(-ts/tau) x_k +
    sigma sqrt(1 - exp(-2 ts/tau)) w_k``, and their integrals over the interval exact in
    distribution (:func:`_markov_discrete`: ``beta (x_k + x_{k+1})`` plus an independent
    residual merged into the white term). The Markov states start from their stationary
    distribution ``N(0, sigma^2)`` (or at zero with ``stationary=False``).

    Parameters
    ----------
    spec : ImuSpec
    ts : float
        IMU sample interval, s (``1 / imu_hz``).
    rng : int, numpy.random.SeedSequence or numpy.random.Generator
        Seed of the model's own random streams (see :func:`sensor_seed`). Three independent
        streams are derived: constants (turn-on biases, initial Markov states; 12 deviates
        drawn at construction whatever the spec), white noise and Markov driving noise (6
        deviates per sample each, drawn only if that part of the model is non-zero).
    stationary : bool
        Start the Markov states from ``N(0, sigma^2)`` (default) or from zero.

    Attributes
    ----------
    gyro_bias : (3,) rad/s and acc_bias : (3,) m/s^2
        The constant biases in effect (fixed value plus the drawn turn-on part).
    n_samples : int
        Samples processed so far.
    """

    BLOCK = 1 << 16  # rows per internal chunk (bounds memory, keeps the buffers in cache)
    _THREAD_MIN = 4096  # draw the two streams in parallel from this many rows on

    def __init__(self, spec: ImuSpec, ts: float, rng, *, stationary: bool = True):
        if not isinstance(spec, ImuSpec):
            raise TypeError(f"ImuErrors: spec must be an ImuSpec, not {type(spec).__name__}")
        ts = float(ts)
        if not (ts > 0.0 and math.isfinite(ts)):
            raise ValueError(f"ImuErrors: ts = {ts!r} s; allowed: finite and > 0")
        self.spec = spec
        self.ts = ts
        const_ss, white_ss, markov_ss = seed_sequence(rng).spawn(3)
        z0 = generator(const_ss).standard_normal(12)
        self._rng_white = generator(white_ss)
        self._rng_markov = generator(markov_ss)

        bias = np.concatenate([spec.gyro_bias_rad_s, spec.acc_bias_m_s2])
        bias_sigma = np.concatenate([spec.gyro_bias_sigma_rad_s, spec.acc_bias_sigma_m_s2])
        self._bias = bias + bias_sigma * z0[:6]
        sigma = np.concatenate([spec.gyro_markov_sigma_rad_s, spec.acc_markov_sigma_m_s2])
        tau = np.concatenate([spec.gyro_markov_tau_s, spec.acc_markov_tau_s])
        self._a, self._c, self._beta, d2 = _markov_discrete(sigma, tau, ts)
        density = np.concatenate([spec.gyro_arw_rad_sqrt_s, spec.acc_vrw_m_s_sqrt_s])
        self._sdw = np.sqrt(density**2 * ts + d2)
        self._gain = 1.0 + 1e-6 * np.concatenate([spec.gyro_scale_ppm, spec.acc_scale_ppm])
        self._binc = self._bias * ts
        self._x = sigma * z0[6:] if stationary else np.zeros(6)
        self._have_w = bool(np.any(self._sdw > 0.0))
        self._have_m = bool(np.any(sigma > 0.0))
        self.n_samples = 0

    @property
    def gyro_bias(self) -> np.ndarray:
        """Constant gyro bias in effect (fixed + turn-on), (3,) rad/s."""
        return self._bias[:3].copy()

    @property
    def acc_bias(self) -> np.ndarray:
        """Constant accelerometer bias in effect, (3,) m/s^2."""
        return self._bias[3:].copy()

    @property
    def markov_state(self) -> np.ndarray:
        """Current Gauss-Markov states ``[eps_r (3) rad/s, nabla_r (3) m/s^2]``, (6,)."""
        return self._x.copy()

    def apply(self, dtheta_b, dv_b):
        """Add the sensor errors to a block of error-free increments.

        Parameters
        ----------
        dtheta_b : (n, 3) or (3,)
            True angle increments over consecutive intervals ``ts``, body frame, rad.
        dv_b : (n, 3) or (3,)
            True velocity increments, body frame, m/s.

        Returns
        -------
        dtheta_meas : (n, 3) or (3,)
            Measured angle increments, rad.
        dv_meas : (n, 3) or (3,)
            Measured velocity increments, m/s.
        err : ImuTrueErrors
            ``gyro`` (n, 3) rad/s and ``acc`` (n, 3) m/s^2: the true bias + Gauss-Markov error
            at the end of each interval (see :class:`ImuTrueErrors`); ``(3,)`` each for a
            single-sample call.

        Blocks of any size may follow each other: the output equals that of one call with
        the concatenated input, bit for bit.
        """
        dth = np.asarray(dtheta_b, dtype=float)
        dv = np.asarray(dv_b, dtype=float)
        single = dth.ndim == 1
        if single:
            dth = dth[None, :]
            dv = dv[None, :]
        if dth.ndim != 2 or dth.shape[1] != 3 or dv.shape != dth.shape:
            raise ValueError(f"ImuErrors.apply: dtheta_b {np.shape(dtheta_b)} and dv_b {np.shape(dv_b)}; "
                             "allowed: equal shapes (n, 3) or (3,)")
        n = dth.shape[0]
        out_th = np.empty((n, 3))
        out_dv = np.empty((n, 3))
        err = np.empty((n, 6))
        B = min(n, self.BLOCK)
        zw = np.empty((B, 6)) if self._have_w else np.zeros((1, 6))
        zm = np.empty((B, 6)) if self._have_m else np.zeros((1, 6))
        for s in range(0, n, self.BLOCK):
            e = min(n, s + self.BLOCK)
            m = e - s
            fut = None
            if self._have_w and self._have_m and m >= self._THREAD_MIN:
                fut = _pool().submit(self._rng_white.standard_normal, out=zw[:m])
            elif self._have_w:
                self._rng_white.standard_normal(out=zw[:m])
            if self._have_m:
                self._rng_markov.standard_normal(out=zm[:m])
            if fut is not None:
                fut.result()
            _imu_kernel(np.ascontiguousarray(dth[s:e]), np.ascontiguousarray(dv[s:e]), zw, zm,
                        self._have_w, self._have_m, self._gain, self._binc, self._bias, self._sdw,
                        self._a, self._c, self._beta, self._x, out_th[s:e], out_dv[s:e], err[s:e])
        self.n_samples += n
        if single:
            return out_th[0], out_dv[0], ImuTrueErrors(err[0, :3].copy(), err[0, 3:].copy())
        return out_th, out_dv, ImuTrueErrors(err[:, :3], err[:, 3:])
