"""Measured logs made from simulated flights, for the tests of recorded-data replays.

:func:`measured_log` streams a flight through the replay's own sensor stage
(:class:`app.interop.common.SensorRun`, the flight's seeds or ``seed``) and keeps what a real
log would hold: the measured increments (sensor errors included), the valid fixes with their
sigmas, and the truth as a labelled reference. It is what an export followed by an import gives,
without the text files. :func:`decimate` sums increments (they are integrals, so exactly
additive) to a lower rate; :func:`jitter_and_drop` resamples a log at jittered times and drops
rows, as a real logger does.
"""

from __future__ import annotations

import numpy as np

from flightnav.app.flightfile import GnssRecord, ImuRecord, MeasuredLog, ReferenceRecord
from flightnav.app.interop.common import SensorRun

REF_KEYS = ("time_s", "lat_rad", "lon_rad", "h_m", "v_n", "q_nb")


def measured_log(path, seed=None, imu=None, gnss=None, label="truth (simulation)") -> MeasuredLog:
    T, DTH, DV, FX = [], [], [], []
    ref = {k: [] for k in REF_KEYS}
    with SensorRun(path, imu=imu, gnss=gnss, seed=seed) as run:
        for b, a in run.blocks():
            T.append(b.t_s)
            DTH.append(a.dtheta_b)
            DV.append(a.dv_b)
            if a.fixes is not None:
                FX.append(a.fixes.select(a.fixes.valid))
            for k, v in b.reference_new().items():
                ref[k].append(v)
        rate = 1.0 / run.ts
    r = {k: np.concatenate(v) for k, v in ref.items()}
    g = {k: np.concatenate([getattr(f, k) for f in FX]) for k in ("t", "lat", "lon", "h", "v_n", "sigma_pos_n", "sigma_vel_n")}
    return MeasuredLog(
        ImuRecord(np.concatenate(T), np.concatenate(DTH), np.concatenate(DV), rate),
        GnssRecord(g["t"], g["lat"], g["lon"], g["h"], g["v_n"], g["sigma_pos_n"], g["sigma_vel_n"]),
        reference=ReferenceRecord(r["time_s"], r["lat_rad"], r["lon_rad"], r["h_m"], r["v_n"], r["q_nb"], label),
        source_format="test")


def decimate(log: MeasuredLog, k: int) -> MeasuredLog:
    """The log at ``1/k`` of its IMU rate: ``k`` consecutive increments summed (exact: integrals add)."""
    imu = log.imu
    n = (len(imu.t_s) // k) * k
    dth = imu.dtheta_b[:n].reshape(-1, k, 3).sum(axis=1)
    dv = imu.dv_b[:n].reshape(-1, k, 3).sum(axis=1)
    return MeasuredLog(ImuRecord(imu.t_s[k - 1:n:k].copy(), dth, dv, imu.rate_hz / k), log.gnss, log.baro, log.reference,
                       source_format=log.source_format)


def jitter_and_drop(log: MeasuredLog, jitter_s: float, drop: float, rng, with_dt: bool = False) -> tuple[MeasuredLog, int]:
    """Sample times ``t_k + U(-jitter_s, jitter_s)``; each increment the integral over its own
    real interval (the cumulative integral interpolated linearly between the regular samples);
    then a fraction ``drop`` of rows lost (their integral with them). ``with_dt``: the log
    records each row's integration interval (as PX4 does). Returns the log and the rows dropped."""
    imu = log.imu
    ts = 1.0 / imu.rate_hz
    t0 = imu.t_s[0] - ts
    knots = np.concatenate([[t0], imu.t_s])
    cum = [np.vstack([np.zeros(3), np.cumsum(a, axis=0)]) for a in (imu.dtheta_b, imu.dv_b)]
    n = len(imu.t_s)
    t_new = imu.t_s + rng.uniform(-jitter_s, jitter_s, n)
    t_new[-1] = imu.t_s[-1]
    at = [np.column_stack([np.interp(np.concatenate([[t0], t_new]), knots, c[:, j]) for j in range(3)]) for c in cum]
    dth, dv = (np.diff(a, axis=0) for a in at)
    keep = rng.random(n) >= drop
    keep[:2] = keep[-1] = True
    dt = np.diff(np.concatenate([[t0], t_new]))[keep] if with_dt else None
    return (MeasuredLog(ImuRecord(t_new[keep], dth[keep], dv[keep], imu.rate_hz, dt), log.gnss, log.baro, log.reference,
                        source_format=log.source_format), int(n - keep.sum()))
