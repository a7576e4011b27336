"""Recorded IMU timing: increments with per-sample timestamps onto flightnav's uniform grid.

A recorded IMU row ``k`` is ``(t_k, dtheta_k, dv_k)``: the angle and velocity increments (body
frame, rad and m/s) over the interval that ends at ``t_k`` (s). Real logs jitter and drop
samples; the SINS (:mod:`nav.sins`) and the filter (:mod:`nav.integration`) run on a uniform
grid of interval ``ts = 1 / rate``. :class:`Regularizer` puts the recorded increments on that
grid by integrating the real intervals:

* row ``k`` covers ``(t_{k-1}, t_k]``, row 0 covers ``(t_0 - ts, t_0]``;
* a *gap* (``t_k - t_{k-1} > gap_factor ts``, dropped samples): row ``k`` covers only its
  nominal ``(t_k - ts, t_k]`` and the missing span ``(t_{k-1}, t_k - ts]`` is bridged at the
  mean of the two neighbouring rows' rates (rate = increment / its interval), so a dropped
  sample costs a second-order error instead of a lost integral;
* within each interval the rate is constant, so the integral is piecewise linear between the
  knots; grid interval ``j`` is ``(t_start + j ts, t_start + (j+1) ts]`` and its increment is
  the integral over it.

A grid interval is summed from the few pieces it overlaps (``np.add.reduceat``), never from a
record-long cumulative sum, so the result keeps the increments' own precision; the pieces not
yet consumed (those after the last emitted grid time, one or two rows) are all the state
carried between calls, so blocks of any sizes give bit-identical output.

Pass-through: a row whose interval is within ``RATE_TOLERANCE`` (relative) of ``ts`` and whose
time sits on the next grid point within ``RATE_TOLERANCE * ts`` is returned unchanged, bit for
bit, as long as the rows before it passed too (or, after irregular rows, once ``PASS_RUN``
regular rows in a row have been seen, so a jittered record does not pass a row by chance), so a
regular record, every simulated flight, is untouched. The decision is made row by row from the
rows themselves, so it does not depend on the block split either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Relative tolerance of the pass-through: interval within ``ts (1 +- tol)``, time within ``tol ts`` of the grid.
RATE_TOLERANCE = 1e-3
#: Regular rows needed in a row before rows pass through again after an irregular one.
PASS_RUN = 8
#: Rows handled at a time inside :meth:`Regularizer.push` (bounds the temporaries; any split gives the same output).
_CHUNK = 1 << 16
#: Resolution of the interval histogram behind the median interval, relative to ``ts``.
_HIST_RES = 1e-4


class TimingError(ValueError):
    """A recorded time column that cannot be put on the grid (one line: the row and the fix)."""


def regular(t, ts) -> bool:
    """Whether sample times are already on a uniform grid of interval ``ts``.

    True when every interval ``t_k - t_{k-1}`` is within ``RATE_TOLERANCE`` (relative) of ``ts``
    and every ``t_k`` within ``RATE_TOLERANCE * ts`` of ``t_0 + k ts`` (no clock drift).

    Parameters
    ----------
    t : (n,)
        Sample times, s.
    ts : float
        Grid interval, s.
    """
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        return bool(t.size == 1 and np.isfinite(t[0]))
    tol = RATE_TOLERANCE * ts
    dt = np.diff(t)
    drift = t - t[0] - np.arange(t.size) * ts
    return bool(np.all(np.abs(dt - ts) <= tol) and np.all(np.abs(drift) <= tol))


def nominal_rate_hz(t) -> float:
    """Sample rate from the median interval of the times ``t`` (s), Hz."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise TimingError(f"the IMU record has {t.size} sample(s): a rate needs at least two timestamps; give the rate")
    med = float(np.median(np.diff(t)))
    if not (med > 0.0 and math.isfinite(med)):
        raise TimingError(f"the IMU timestamps' median interval is {med!r} s: sort the log by time and drop duplicate rows")
    return 1.0 / med


@dataclass(frozen=True)
class TimingReport:
    """What a :class:`Regularizer` did, for the replay's summary.

    Attributes
    ----------
    samples : int
        Recorded rows pushed (including those dropped before ``t_start``).
    grid_samples : int
        Uniform-grid rows returned.
    dropped : int
        Rows at or before ``t_start``, dropped.
    gaps : int
        Rows after a gap (``t_k - t_{k-1} > gap_factor ts``).
    longest_gap_s : float
        Longest ``t_k - t_{k-1}`` over the gaps, s (0 without gaps).
    bridged_s : float
        Total span bridged at the neighbours' mean rate, s (gaps, and a first row starting after ``t_start``).
    jitter_rms_s : float
        Standard deviation of ``t_k - t_{k-1}`` over the non-gap rows, s.
    median_interval_s : float
        Median of ``t_k - t_{k-1}``, s (exact to ``1e-4 ts``; exact for a regular record).
    resampled : bool
        Whether any grid row was interpolated (False: every row passed through unchanged).
    rate_hz : float
        The grid's rate, Hz.
    """

    samples: int
    grid_samples: int
    dropped: int
    gaps: int
    longest_gap_s: float
    bridged_s: float
    jitter_rms_s: float
    median_interval_s: float
    resampled: bool
    rate_hz: float

    def line(self) -> str:
        """One human line, e.g. for the replay's output."""
        how = "resampled" if self.resampled else "regular, passed through"
        gaps = f"{self.gaps} gaps (longest {self.longest_gap_s:.3g} s, {self.bridged_s:.3g} s bridged)" if self.gaps else "no gaps"
        drop = f", {self.dropped} before the start dropped" if self.dropped else ""
        return (f"IMU timing: {self.samples} samples -> {self.grid_samples} at {self.rate_hz:g} Hz ({how}); {gaps}; "
                f"interval median {self.median_interval_s * 1e3:.4g} ms, jitter {self.jitter_rms_s * 1e3:.3g} ms RMS{drop}")


class Regularizer:
    """Measured increments with per-sample timestamps -> increments on a uniform grid, block by block.

    Parameters
    ----------
    rate_hz : float
        Grid rate, Hz (``ts = 1 / rate_hz``).
    t_start : float
        Start of the grid, s: grid row ``j`` covers ``(t_start + j ts, t_start + (j+1) ts]``.
        Rows at or before ``t_start`` are dropped (their times still bound the next row's interval).
    gap_factor : float
        An interval longer than ``gap_factor * ts`` is a gap (dropped samples).
    """

    def __init__(self, rate_hz: float, t_start: float, gap_factor: float = 1.5):
        rate_hz, t_start, gap_factor = float(rate_hz), float(t_start), float(gap_factor)
        if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
            raise TimingError(f"IMU rate {rate_hz!r} Hz: give a finite rate > 0")
        if not math.isfinite(t_start):
            raise TimingError(f"grid start {t_start!r} s: give a finite time")
        if not gap_factor > 1.0 + RATE_TOLERANCE:
            raise TimingError(f"gap_factor {gap_factor!r}: give a factor > 1 (intervals longer than gap_factor/rate are gaps)")
        self.rate_hz, self.t_start, self.gap_factor = rate_hz, t_start, gap_factor
        self.ts = 1.0 / rate_hz
        # pending pieces (times relative to t_start): knots T (P+1), increments I (P, 6)
        self._T = np.zeros(0)
        self._I = np.zeros((0, 6))
        self._r_last = np.zeros(6)  # rate of the last row's own piece
        self._j = 0  # grid rows emitted
        self._pass, self._run = True, 0  # pass-through chain state
        self._rows = 0
        self._t_last = -math.inf  # time of the last row pushed, s
        # statistics
        self._dropped = self._gaps = 0
        self._longest = self._bridged = 0.0
        self._n_dt = 0
        self._s1 = self._s2 = 0.0  # sums of (dt - ts), (dt - ts)^2 over non-gap rows
        self._hist_n = np.zeros(int(round(2.0 * gap_factor / _HIST_RES)) + 1, np.int64)
        self._hist_s = np.zeros_like(self._hist_n, dtype=float)
        self._resampled = False

    # ------------------------------------------------------------------ the work
    def push(self, t, dtheta, dv, dt=None):
        """Add a block of recorded rows; returns every grid row completed so far.

        Parameters
        ----------
        t : (n,)
            End time of each row's interval, s, strictly increasing within and across calls.
        dtheta, dv : (n, 3)
            Angle (rad) and velocity (m/s) increments, body frame.
        dt : (n,), optional
            Each row's own integration interval, s, when the log records it (PX4's integral dt;
            NaN: unknown). A row whose interval starts more than ``ts / 2`` after the previous
            row's time follows dropped rows: it covers exactly its own ``(t_k - dt_k, t_k]``
            and only the rest is bridged, so jitter after a gap costs nothing. Without it a
            row after a gap is taken to cover its nominal ``ts``.

        Returns
        -------
        t_grid : (m,)
            End times of the completed grid intervals, ``t_start + (j+1) ts``, s.
        dtheta_grid, dv_grid : (m, 3)
            Their increments, rad and m/s (the input arrays themselves when every row passed through).
        """
        t = np.asarray(t, dtype=float)
        dtheta = np.asarray(dtheta, dtype=float)
        dv = np.asarray(dv, dtype=float)
        n = t.shape[0] if t.ndim == 1 else -1
        if n < 0 or dtheta.shape != (n, 3) or dv.shape != (n, 3):
            raise TimingError(f"IMU block shapes t {t.shape}, dtheta {dtheta.shape}, dv {dv.shape}: give t (n,), dtheta and dv (n, 3)")
        bad = ~np.isfinite(t)
        if bad.any():
            k = int(np.argmax(bad))
            raise TimingError(f"IMU row {self._rows + k}: time is {float(t[k])}: drop the rows without a timestamp")
        back = np.flatnonzero(t[1:] <= t[:-1])
        if n and t[0] <= self._t_last:
            back = np.concatenate([[-1], back])
        if back.size:
            k = int(back[0]) + 1
            before = t[k - 1] if k else self._t_last
            raise TimingError(f"IMU row {self._rows + k}: time {float(t[k]):.9g} s is not after the previous row's {float(before):.9g} s; "
                              "sort the log by time and drop duplicate rows")
        if dt is not None:
            dt = np.asarray(dt, dtype=float).reshape(-1)
            if dt.shape != (n,):
                raise TimingError(f"IMU block dt has shape {dt.shape}, expected ({n},)")
            if not np.isfinite(dt).any():
                dt = None
        outs = [self._push(t[a:a + _CHUNK], dtheta[a:a + _CHUNK], dv[a:a + _CHUNK],
                           None if dt is None else dt[a:a + _CHUNK]) for a in range(0, n, _CHUNK)]
        if not outs:
            return np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))
        if len(outs) == 1:
            return outs[0][:3]
        t_grid = np.concatenate([o[0] for o in outs])
        if all(o[3] for o in outs):  # every row passed through: the input itself
            return t_grid, dtheta, dv
        return t_grid, np.concatenate([o[1] for o in outs]), np.concatenate([o[2] for o in outs])

    def _push(self, t, dtheta, dv, dt_rec=None):
        """One chunk of checked rows -> (t_grid, dtheta_grid, dv_grid, all rows passed and none dropped)."""
        n, ts, tol = t.shape[0], self.ts, RATE_TOLERANCE * self.ts
        tau = t - self.t_start
        first = self._rows == 0
        self._rows += n
        lead = 0.0
        if first:  # row 0 covers (t_0 - ts, t_0]; a short lead-in after t_start is bridged at its rate
            lead = tau[0] - ts
            if lead > (self.gap_factor - 1.0) * ts:
                raise TimingError(f"the first IMU row (t = {float(t[0]):.9g} s) is {tau[0]:.6g} s after the grid start t_start = {self.t_start!r} s: "
                                  "start the grid at the first row's interval (t_start = t_0 - 1/rate) or later")
            lead = max(lead, 0.0)
            prev = np.concatenate([[tau[0] - ts], tau[:-1]])
        else:
            prev = np.concatenate([[self._T[-1]], tau[:-1]])
        dt = tau - prev
        gap = dt > self.gap_factor * ts
        own = np.full(n, ts)  # a gap row's own interval: nominal, or the recorded one
        if dt_rec is not None:
            known = np.isfinite(dt_rec) & (dt_rec > 0.0)
            own = np.where(known, np.minimum(np.where(known, dt_rec, ts), dt), ts)
            gap = np.where(known, dt - own > 0.5 * ts, gap)
            if first:
                gap[0] = False
        start = np.where(gap, tau - own, prev)
        bridge_len = np.where(gap, start - prev, 0.0)

        # pass-through flags, row by row (rows at or before t_start are neutral)
        kept = tau > 0.0
        m = np.rint(tau / ts).astype(np.int64) - 1  # grid row each row would be
        reg = kept & ~gap & (np.abs(dt - ts) <= tol) & (np.abs(tau - (m + 1) * ts) <= tol) & (m >= self._j)
        irregular = kept & ~reg
        idx = np.arange(n)
        last_irr = np.maximum.accumulate(np.where(irregular, idx, -1))
        kept_cum = np.cumsum(kept)  # regular rows in a row: kept rows since the last irregular one
        run = np.where(last_irr < 0, self._run + kept_cum, kept_cum - kept_cum[np.maximum(last_irr, 0)])
        passed = reg & (((last_irr < 0) & self._pass) | (run >= PASS_RUN))
        if kept.any():
            lk = np.flatnonzero(kept)[-1]
            self._pass, self._run = bool(passed[lk]), int(run[lk])
        self._stats(dt, gap, kept, bridge_len, first, lead)
        self._t_last = float(t[-1])

        if passed.all() and m[0] == self._j:  # pass-through: the rows themselves; keep the last row's piece
            j = m
            self._T, self._I = np.array([prev[-1], tau[-1]]), np.concatenate([dtheta[-1], dv[-1]])[None]
            self._r_last = self._I[0] / (tau[-1] - start[-1])
            self._j = int(m[-1]) + 1
            return self.t_start + (j + 1) * ts, dtheta, dv, True

        # pieces: per row [bridge (t_{k-1}, t_k - ts] if gap], the row's own (start, t_k]
        inc = np.concatenate([dtheta, dv], axis=1)
        gk = np.flatnonzero(gap)
        rate_k = inc[gk] / own[gk, None]
        rate_p = np.where((gk > 0)[:, None], inc[np.maximum(gk - 1, 0)] / (tau - start)[np.maximum(gk - 1, 0), None], self._r_last)
        pos = idx + np.cumsum(gap)  # index of each row's own piece among the new pieces
        T_new = np.empty(n + gk.size)
        T_new[pos] = tau
        T_new[pos[gk] - 1] = start[gk]
        if gk.size:
            K_new = np.empty((T_new.size, 6))
            K_new[pos] = inc
            K_new[pos[gk] - 1] = 0.5 * (rate_p + rate_k) * bridge_len[gk, None]
        else:
            K_new = inc
        if first:
            T0, K0 = np.array([tau[0] - ts]), np.zeros((0, 6))
            if lead > 0.0:  # lead-in (0, t_0 - ts] at row 0's rate
                T0, K0 = np.array([0.0, lead]), inc[:1] / ts * lead
        else:
            T0, K0 = self._T, self._I
        T = np.concatenate([T0, T_new])
        K = np.concatenate([K0, K_new])
        self._r_last = inc[-1] / (tau[-1] - start[-1])

        # grid rows to emit: up to the last passed row, or every grid point covered by the pieces
        j_end = max(int(np.floor(tau[-1] / ts)) + 2, 0)
        while j_end > 0 and j_end * ts > tau[-1]:
            j_end -= 1
        if passed.any():
            j_end = max(j_end, int(m[passed][-1]) + 1)
        j = np.arange(self._j, max(j_end, self._j))
        out = np.empty((j.size, 6))
        is_pass = np.zeros(j.size, bool)
        if passed.any():
            slot = m[passed] - self._j
            out[slot] = inc[passed]
            is_pass[slot] = True
        if not is_pass.all():
            lo, hi = int(np.flatnonzero(~is_pass)[0]), int(np.flatnonzero(~is_pass)[-1]) + 1
            sub = _integrate(T, K, np.arange(j[lo], j[hi - 1] + 2) * ts)
            out[lo:hi][~is_pass[lo:hi]] = sub[~is_pass[lo:hi]]
            self._resampled = True
        self._j = max(int(j_end), self._j)
        # keep the pieces from the one holding the last emitted grid time on
        p = min(max(int(np.searchsorted(T, self._j * ts, "left")) - 1, 0), K.shape[0] - 1)
        self._T, self._I = T[p:].copy(), K[p:].copy()
        return self.t_start + (j + 1) * ts, out[:, :3], out[:, 3:], False

    def _stats(self, dt, gap, kept, bridge_len, first, lead):
        self._bridged += lead
        self._dropped += int(np.count_nonzero(~kept))
        self._gaps += int(np.count_nonzero(gap))
        if gap.any():
            self._longest = max(self._longest, float(dt[gap].max()))
        self._bridged += float(bridge_len.sum())
        d = dt[1:] if first else dt  # row 0 has no measured interval
        ok = d[~(gap[1:] if first else gap)] - self.ts
        self._n_dt += ok.size
        self._s1 += float(ok.sum())
        self._s2 += float(ok @ ok)
        b = np.minimum(np.rint(d / (self.ts * _HIST_RES)).astype(np.int64), self._hist_n.size - 1)
        self._hist_n += np.bincount(b, minlength=self._hist_n.size)
        self._hist_s += np.bincount(b, weights=d, minlength=self._hist_n.size)

    def report(self) -> TimingReport:
        """The statistics so far (:class:`TimingReport`)."""
        n = self._n_dt
        jit = math.sqrt(max(self._s2 / n - (self._s1 / n) ** 2, 0.0)) if n else 0.0
        tot = int(self._hist_n.sum())
        med = self.ts
        if tot:
            b = int(np.searchsorted(np.cumsum(self._hist_n), (tot + 1) // 2))
            med = float(self._hist_s[b] / self._hist_n[b])
        return TimingReport(samples=self._rows, grid_samples=self._j, dropped=self._dropped, gaps=self._gaps,
                            longest_gap_s=self._longest, bridged_s=self._bridged, jitter_rms_s=jit,
                            median_interval_s=med, resampled=self._resampled, rate_hz=self.rate_hz)


def _integrate(T, K, g):
    """Integrals over consecutive grid intervals ``(g[i], g[i+1]]`` of the piecewise-constant rate.

    ``T`` (P+1,) increasing knots, ``K`` (P, k) the pieces' increments, ``g`` (m+1,) increasing
    grid times inside ``[T[0], T[-1]]`` up to a sliver (extrapolated at the end pieces' rates).
    Each integral is the sum of the whole pieces from the one holding ``g[i]`` to the one before
    the one holding ``g[i+1]``, minus the first piece's part before ``g[i]``, plus the last
    piece's part before ``g[i+1]``: a handful of terms, never a long cumulative sum. (m, k).
    """
    P = K.shape[0]
    p = np.clip(np.searchsorted(T, g, "left") - 1, 0, P - 1)
    f = ((g - T[p]) / (T[p + 1] - T[p]))[:, None]
    Kp = K[p]
    p0, p1 = p[:-1], p[1:]
    n_whole = p1 - p0
    D = int(n_whole.max()) if n_whole.size else 0
    if D <= 8:
        whole = np.zeros((p0.size, K.shape[1]))
        for d in range(D):  # the pieces p0 + d < p1, in order
            has = n_whole > d
            whole[has] += K[p0[has] + d]
    else:
        idx = np.empty(2 * p0.size, np.int64)
        idx[0::2], idx[1::2] = p0, p1
        whole = np.add.reduceat(np.concatenate([K, np.zeros((1, K.shape[1]))]), idx, axis=0)[0::2]
        whole[n_whole == 0] = 0.0
    return whole - Kp[:-1] * f[:-1] + Kp[1:] * f[1:]
