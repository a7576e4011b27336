"""Sources of the navigation pipeline (:mod:`app.pipeline`): a flight file, read in blocks.

:class:`FlightFileSource` streams a finished flight file's error-free increments and truth in
blocks of ``block_rows`` IMU rows, so memory stays bounded whatever the flight's length. Each
block is checked before it is used (:func:`check_block`: no NaN or infinity, truth rows spaced
``1 / imu_rate_hz`` apart); a bad row is named with its row in the file.
"""

from __future__ import annotations

from typing import Iterator

import numpy as np

from .pipeline import REFERENCE_KEYS, Block, PipelineError

__all__ = ["RATE_TOLERANCE", "FlightFileSource", "check_block"]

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
