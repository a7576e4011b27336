"""Sources of the navigation pipeline (:mod:`app.pipeline`): a flight file, read in blocks.

:class:`MeasuredFlightSource` streams a measured flight (format version 2: recorded increments
with their times, fixes, heights and an optional reference). :class:`FlightFileSource` streams a finished flight file's error-free increments and truth in
blocks of ``block_rows`` IMU rows, so memory stays bounded whatever the flight's length. Each
block is checked before it is used (:func:`check_block`: no NaN or infinity, truth rows spaced
``1 / imu_rate_hz`` apart); a bad row is named with its row in the file.
"""

from __future__ import annotations

from typing import Iterator

import numpy as np

from .pipeline import REFERENCE_KEYS, Block, PipelineError

__all__ = ["RATE_TOLERANCE", "FlightFileSource", "MeasuredFlightSource", "check_block"]

#: Allowed relative deviation of the truth/time_s spacing from 1 / imu_rate_hz.
RATE_TOLERANCE = 1e-3


class FlightFileSource:
    """The blocks of a flight file (:func:`app.flightfile.open_flight`): error-free increments
    with the truth as the reference.

    Checks the layout at once (enough rows, one fewer IMU row than truth rows, the truth
    starting at 0) and raises :class:`app.pipeline.PipelineError` (one line) otherwise. Only
    whole SINS updates are read (an odd last increment is left out).

    Attributes
    ----------
    ts : float
        IMU sample interval, s.
    n_imu : int
        Increments the source yields.
    start : dict
        The truth's first row (``lat_rad, lon_rad, h_m, v_n, q_nb``): the initial state.
    """

    def __init__(self, flight, block_rows: int):
        self.flight = flight
        self.path = flight.path
        self.block_rows = int(block_rows)
        self.imu_hz = float(flight.attrs["imu_rate_hz"])
        self.ts = 1.0 / self.imu_hz
        n_truth = flight.shape("truth/time_s")[0]
        n_imu = flight.shape("imu/dtheta_b")[0]
        if n_truth < 3 or n_imu < 2:
            raise PipelineError(f"{flight.path}: too short to replay ({n_truth} truth samples); "
                                "fly at least one SINS update (2 IMU samples)")
        if n_imu != n_truth - 1:
            raise PipelineError(f"{flight.path}: {n_imu} IMU rows for {n_truth} truth rows (expected one fewer); "
                                "the file is damaged")
        self.n_imu = n_imu - n_imu % 2  # whole pairs only
        t_first = float(flight.read("truth/time_s", 0, 1)[0])
        if abs(t_first) > 1e-9:
            raise PipelineError(f"{flight.path}: truth starts at t = {t_first} s, not 0; the file is damaged")
        self.start = {k: flight.read(f"truth/{k}", 0, 1)[0] for k in ("lat_rad", "lon_rad", "h_m", "v_n", "q_nb")}

    @property
    def duration_s(self) -> float:
        return float(self.n_imu * self.ts)

    def __iter__(self) -> Iterator[Block]:
        fl = self.flight
        for i0 in range(0, self.n_imu, self.block_rows):
            i1 = min(self.n_imu, i0 + self.block_rows)
            dth = fl.read("imu/dtheta_b", i0, i1)
            dv = fl.read("imu/dv_b", i0, i1)
            # truth rows i0 .. i1 (increment j ends at truth row j + 1)
            tr = {k: fl.read(f"truth/{k}", i0, i1 + 1) for k in REFERENCE_KEYS}
            check_block(self.path, i0, {"imu/dtheta_b": dth, "imu/dv_b": dv, **{f"truth/{k}": v for k, v in tr.items()}},
                        self.imu_hz)
            yield Block(row0=i0, t_s=tr["time_s"][1:], dtheta_b=dth, dv_b=dv, error_free=True, reference=tr)


def check_block(path, i0: int, arrays: dict, imu_hz: float) -> None:
    """Refuse a block holding NaN or infinity, or truth times not spaced 1 / imu_rate_hz apart.

    ``arrays`` maps dataset names to the rows read from row ``i0`` on. Costs one pass of
    ``isfinite`` and one ``diff`` over the block (milliseconds per 2^18 rows); only a bad
    block is searched for its first bad row. Raises :class:`app.pipeline.PipelineError`.
    """
    bad = []
    for name, a in arrays.items():
        fin = np.isfinite(a)
        if not fin.all():
            rows = ~fin if fin.ndim == 1 else ~fin.all(axis=1)
            r = int(np.argmax(rows))
            v = a[r] if a.ndim == 1 else a[r][~fin[r]][0]
            bad.append((r, name, "NaN" if np.isnan(v) else "infinite"))
    if bad:
        r, name, what = min(bad)
        raise PipelineError(f"{path}: {name} row {i0 + r} is {what}; the file is damaged or was written with gaps: "
                            "fly it again, or repair that row (every row of imu/* and truth/* must be finite)")
    t = arrays["truth/time_s"]
    if t.size > 1:
        ts = 1.0 / imu_hz
        dt = np.diff(t)
        off = np.abs(dt - ts) > RATE_TOLERANCE * ts
        if off.any():
            r = int(np.argmax(off))
            med = float(np.median(dt))
            implied = f" (the rows' median spacing {med:g} s is {1.0 / med:g} Hz)" if med > 0 else ""
            raise PipelineError(f"{path}: truth/time_s rows {i0 + r} and {i0 + r + 1} are {float(dt[r]):g} s apart, "
                                f"not 1/imu_rate_hz = {ts:g} s{implied}; set the root attribute imu_rate_hz "
                                "to the rate of the rows, or resample the file to a constant rate")


# --------------------------------------------------------------------------------------------
# A measured (recorded) flight: format version 2
# --------------------------------------------------------------------------------------------


def _interp_reference(ref_t: np.ndarray, rows: dict, t: np.ndarray) -> dict:
    """The reference at times ``t``: position and velocity linear, attitude normalized-linear
    (with sign continuity); NaN outside the reference's span."""
    out = {"time_s": t}
    inside = (t >= ref_t[0] - 1e-9) & (t <= ref_t[-1] + 1e-9)
    k = np.clip(np.searchsorted(ref_t, t, side="right") - 1, 0, max(ref_t.size - 2, 0))
    k1 = np.minimum(k + 1, ref_t.size - 1)
    span = ref_t[k1] - ref_t[k]
    w = np.where(span > 0, (t - ref_t[k]) / np.where(span > 0, span, 1.0), 0.0)
    w = np.clip(w, 0.0, 1.0)
    for name in ("lat_rad", "lon_rad", "h_m", "v_n", "q_nb"):
        a = rows[name]
        a0, a1 = a[k], a[k1]
        ww = w if a.ndim == 1 else w[:, None]
        if name == "q_nb":
            a1 = np.where((np.sum(a0 * a1, axis=1) < 0)[:, None], -a1, a1)
            v = a0 + ww * (a1 - a0)
            v = v / np.linalg.norm(v, axis=1)[:, None]
        else:
            v = a0 + ww * (a1 - a0)
        if not inside.all():
            v = np.where(inside if v.ndim == 1 else inside[:, None], v, np.nan)
        out[name] = v
    return out


class MeasuredFlightSource:
    """The blocks of a measured flight file (format version 2): recorded increments, fixes and
    heights, and the reference (if any) at the increments' end times.

    The recorded increments carry a time per sample; :class:`nav.timing.Regularizer` puts them
    on the uniform grid ``t0 + (j + 1) ts`` the SINS and the filter run on by integrating the
    real intervals (bridging dropped samples), and :attr:`timing` reports the gaps and jitter.
    Blocks are ``error_free = False``: the sensor stage passes them through.

    Parameters
    ----------
    flight : app.flightfile.Flight
        A measured flight (``flight.measured``).
    block_rows : int
        Recorded IMU rows read per block.
    t0 : float
        Flight time the navigation starts at (the initial state's time), s.
    fix_sigmas : (sigma_pos_n (3,), sigma_vel_n (3,)) or None
        Replace every recorded fix's sigmas (a ``--gnss`` preset); None: the recorded ones.
    use_gnss, use_baro : bool
        Hand the recorded fixes / heights to the pipeline.
    baro_offset_m : float
        Added to every recorded barometric height (its datum moved onto the ellipsoidal height).
    """

    def __init__(self, flight, block_rows: int, t0: float = 0.0, *, fix_sigmas=None, use_gnss: bool = True,
                 use_baro: bool = True, baro_offset_m: float = 0.0):
        from flightnav.nav.timing import Regularizer

        self.flight = flight
        self.path = flight.path
        self.block_rows = int(block_rows)
        self.imu_hz = float(flight.attrs["imu_rate_hz"])
        self.ts = 1.0 / self.imu_hz
        self.t0 = float(t0)
        self.n_raw = flight.shape("imu/time_s")[0]
        t_raw = flight.read("imu/time_s")
        self._t_last = float(t_raw[-1]) if t_raw.size else 0.0
        if self._t_last - self.t0 < 2 * self.ts:
            raise PipelineError(f"{flight.path}: the IMU record ends at {self._t_last:g} s, before the navigation can start "
                                f"(at {self.t0:g} s); import a longer log")
        # the number of whole grid increments the record gives (an odd last one is left out)
        n = int(np.floor((self._t_last - self.t0) / self.ts + 1e-9))
        self.n_imu = n - n % 2
        self._i_first = int(np.searchsorted(t_raw, self.t0, side="right"))
        self._regularizer = Regularizer(self.imu_hz, self.t0)
        self._has_dt = "imu/dt_s" in flight.names
        self.fixes = self._read_fixes(fix_sigmas) if use_gnss and flight.has("gnss") else None
        self.baro = None
        if use_baro and flight.has("baro"):
            b = flight.group("baro")
            self.baro = (b["time_s"], b["h_m"] + float(baro_offset_m))
        self.has_reference = flight.has("reference")
        self._ref_t = flight.read("reference/time_s") if self.has_reference else None
        self.timing = None

    @property
    def duration_s(self) -> float:
        return float(self.n_imu * self.ts)

    @property
    def reference_t0(self) -> float | None:
        """Time of the reference's first sample, s (None without a reference)."""
        return float(self._ref_t[0]) if self.has_reference else None

    def _read_fixes(self, fix_sigmas):
        from flightnav.nav import sensors as S

        g = self.flight.group("gnss")
        m = g["time_s"].shape[0]
        sp, sv = g["sigma_pos_n"], g["sigma_vel_n"]
        if fix_sigmas is not None:
            sp = np.tile(np.asarray(fix_sigmas[0], float), (m, 1))
            sv = np.tile(np.asarray(fix_sigmas[1], float), (m, 1))
        nan3 = np.full((m, 3), np.nan)
        valid = np.isfinite(g["lat_rad"]) & np.isfinite(g["lon_rad"]) & np.isfinite(g["h_m"])
        return S.GnssFixes(t=g["time_s"], lat=g["lat_rad"], lon=g["lon_rad"], h=g["h_m"], v_n=g["v_n"],
                           sigma_pos_n=sp, sigma_vel_n=sv, valid=valid, err_pos_n=nan3, err_vel_n=nan3.copy(),
                           index=np.full(m, -1, np.int64))

    def reference_at(self, t: np.ndarray) -> dict | None:
        """The reference interpolated at times ``t`` (NaN outside its span); None without one."""
        if not self.has_reference:
            return None
        i0 = max(int(np.searchsorted(self._ref_t, t[0], side="right")) - 1, 0)
        i1 = min(int(np.searchsorted(self._ref_t, t[-1], side="left")) + 1, self._ref_t.size)
        rows = {k: self.flight.read(f"reference/{k}", i0, i1) for k in ("lat_rad", "lon_rad", "h_m", "v_n", "q_nb")}
        return _interp_reference(self._ref_t[i0:i1], rows, t)

    def __iter__(self) -> Iterator[Block]:
        from flightnav.nav import sensors as S

        fl = self.flight
        reg = self._regularizer
        row0 = 0
        t_prev = self.t0
        i = max(self._i_first - 1, 0)  # the row whose interval holds t0 (its part after t0 counts)
        while row0 < self.n_imu and i < self.n_raw:
            i1 = min(self.n_raw, i + self.block_rows)
            t = fl.read("imu/time_s", i, i1)
            dth = fl.read("imu/dtheta_b", i, i1)
            dv = fl.read("imu/dv_b", i, i1)
            dt = fl.read("imu/dt_s", i, i1) if self._has_dt else None
            i = i1
            tg, dthg, dvg = reg.push(t, dth, dv, dt)
            take = min(tg.shape[0], self.n_imu - row0)
            if take <= 0:
                continue
            tg, dthg, dvg = tg[:take], dthg[:take], dvg[:take]
            ref = None
            if self.has_reference:
                ref = self.reference_at(np.concatenate([[t_prev], tg]))
            fx = None
            if self.fixes is not None:
                sel = (self.fixes.t > t_prev) & (self.fixes.t <= tg[-1])
                if row0 == 0:
                    sel |= np.abs(self.fixes.t - t_prev) < 1e-9
                fx = self.fixes.select(sel)
            baro = None
            if self.baro is not None:
                bt, bh = self.baro
                sel = (bt > t_prev) & (bt <= tg[-1])
                z = np.zeros(int(sel.sum()))
                baro = S.BaroSamples(bt[sel], bh[sel], z, np.full(z.shape, np.nan), np.full(z.shape, -1, np.int64))
            yield Block(row0=row0, t_s=tg, dtheta_b=dthg, dv_b=dvg, error_free=False, reference=ref, fixes=fx, baro=baro)
            row0 += take
            t_prev = float(tg[-1])
        self.timing = reg.report()
