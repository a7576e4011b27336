"""Allan deviation of a rate signal given as increments (IEEE Std 952-1997, Annex C)."""

from __future__ import annotations

import numpy as np


def allan_deviation(increments, ts: float, m=None):
    """Overlapping Allan deviation of a rate signal given as increments (IEEE Std 952-1997, Annex C).

    Parameters
    ----------
    increments : (n,) or (n, k)
        Per-sample increments (``dtheta`` rad or ``dv`` m/s, or rate times ``ts``), e.g. a
        static record's measured increments.
    ts : float
        Sample interval, s.
    m : int or sequence of int, optional
        Cluster sizes (averaging time ``T = m ts``); default about 60 log-spaced sizes from 1
        to ``n // 10``.

    Returns
    -------
    T : (j,)
        Averaging times, s.
    adev : (j,) or (j, k)
        Allan deviation of the rate, in the increments' unit per second (rad/s, m/s^2):
        ``sigma^2(T) = < (theta_{i+2m} - 2 theta_{i+m} + theta_i)^2 > / (2 T^2)`` with
        ``theta`` the cumulated increments. White rate noise of density ``N`` gives
        ``N / sqrt(T)``.
    """
    x = np.asarray(increments, dtype=float)
    squeeze = x.ndim == 1
    x = x.reshape(x.shape[0], -1)
    n = x.shape[0]
    if m is None:
        m = np.unique(np.round(np.logspace(0, np.log10(max(n // 10, 1)), 60)).astype(int))
    m = np.atleast_1d(np.asarray(m, dtype=int))
    if np.any(m < 1) or np.any(2 * m >= n):
        raise ValueError(f"allan_deviation: cluster sizes must be in 1 .. {(n - 1) // 2}")
    theta = np.zeros((n + 1, x.shape[1]))
    np.cumsum(x - x.mean(axis=0), axis=0, out=theta[1:])  # a constant rate does not change it
    out = np.empty((m.size, x.shape[1]))
    for j, mj in enumerate(m):
        d = theta[2 * mj:] - 2.0 * theta[mj:-mj] + theta[:-2 * mj]
        out[j] = np.sqrt(np.mean(d * d, axis=0) / 2.0) / (mj * ts)
    T = m * ts
    return T, (out[:, 0] if squeeze else out)
