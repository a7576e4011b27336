"""Receiver epochs and the variable-step Gauss-Markov process shared by the GNSS receiver and the altimeter."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


class EpochClock:
    """Picks, from a stream of truth samples, the first sample at or after each receiver epoch.

    Epochs are at ``offset + k / rate`` (k integer). A sample belongs to epoch
    ``floor((t - offset) rate + 1e-6)``; it is an epoch sample if that index is larger than the
    previous sample's (the first sample counts if it lies on an epoch). The state is the last
    index, so blocks may be split anywhere.
    """

    TOL = 1e-6

    def __init__(self, rate_hz: float, offset_s: float, owner: str):
        self.rate = float(rate_hz)
        self.offset = float(offset_s)
        self.owner = owner
        self._prev = None
        self._t_last = -math.inf

    def select(self, t: np.ndarray) -> np.ndarray:
        if t.size == 0:
            return np.zeros(0, dtype=np.int64)
        if not np.all(np.isfinite(t)) or t[0] < self._t_last or np.any(np.diff(t) < 0.0):
            raise ValueError(f"{self.owner}: truth times must be finite and non-decreasing across calls")
        u = (t - self.offset) * self.rate
        idx = np.floor(u + self.TOL)
        prev = math.ceil(u[0] - self.TOL) - 1.0 if self._prev is None else self._prev
        prevs = np.concatenate([[prev], idx[:-1]])
        self._prev = float(idx[-1])
        self._t_last = float(t[-1])
        return np.nonzero(idx > prevs)[0]


@njit(cache=True)
def gm_steps(x, a, c, z, out):
    # x (k,) state in/out; a, c, z (m, k); out (m, k) states after each step
    for j in range(a.shape[0]):
        for i in range(x.shape[0]):
            x[i] = a[j, i] * x[i] + c[j, i] * z[j, i]
            out[j, i] = x[i]


def gm_coefficients(sigma, tau, dt):
    """Per-step ``a = exp(-dt/tau)``, ``c = sigma sqrt(1 - a^2)`` for steps dt (m,) and axes (k,)."""
    sigma = np.asarray(sigma, dtype=float)[None, :]
    on = sigma > 0.0
    tau = np.where(on, np.asarray(tau, dtype=float)[None, :], 1.0)
    r = dt[:, None] / tau
    a = np.where(on, np.exp(-r), 0.0)
    c = np.where(on, sigma * np.sqrt(-np.expm1(-2.0 * r)), 0.0)
    return a, c


def in_intervals(t, intervals) -> np.ndarray:
    """``start <= t < end`` for any of ``intervals`` (the receiver's outage test; live outages too)."""
    out = np.zeros(t.shape, dtype=bool)
    for start, end in intervals:
        out |= (t >= start) & (t < end)
    return out


def check_truth(owner: str, t, *arrays):
    """``t`` (n,) and each ``(name, array, tail_shape)`` as float arrays of shape ``(n,) + tail_shape``."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"{owner}: t has shape {t.shape}; allowed: (n,)")
    out = [t]
    for name, a, tail in arrays:
        a = np.asarray(a, dtype=float)
        if a.shape != t.shape + tail:
            raise ValueError(f"{owner}: {name} has shape {a.shape}; allowed: {t.shape + tail}")
        out.append(a)
    return out
