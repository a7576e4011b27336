"""Recovering a killed run: :func:`recover` makes a finished file of a ``.part`` and its journal.

The rows of each group are the ``.part``'s durable rows (whole chunks, written once) followed by
its journal's (:class:`~.journal.JournalScan`), up to a record cut short by the kill; the groups
are then cut to consistent lengths and copied, :data:`COPY_ROWS` rows at a time, to a new file
with the same schema.
"""

from __future__ import annotations

import os
import pathlib

import h5py
import numpy as np

from .journal import JOURNAL_GROUP, JournalScan
from .lock import check_not_written, fsync
from .reader import attr_value, check_format, open_h5
from .schema import FINAL_KEYS, LIBVER, ROW_GROUPS, SCHEMA, FlightFileError, create_datasets, h5err

__all__ = ["recover"]

#: Rows copied at a time by :func:`recover` (keeps its memory O(block)).
COPY_ROWS = 1_000_000


def _durable_rows(ds: h5py.Dataset) -> int:
    """Rows of a ``.part`` dataset backed by written chunks (the writer writes whole chunks)."""
    rows = ds.shape[0]
    if rows == 0:
        return 0
    return min(rows, ds.id.get_num_chunks() * ds.chunks[0])


class _GroupSource:
    """Rows of one row group of a ``.part``: the datasets' durable rows, then the journal's.

    The datasets' rows in written chunks (``main``) come first: chunks are written once,
    whole, and HDF5 records a chunk only after writing it. The journal's rows follow when
    they reach that far back, i.e. when the journal's first row of the group is at most
    ``main`` (always so for a writer's journal: a segment is deleted only once its rows were
    flushed to the datasets).
    """

    def __init__(self, src: h5py.File, group: str, journal: JournalScan | None):
        self.group = group
        self.ds = {c.name: src[group][c.name] for c in SCHEMA[group]}
        self.main = min(_durable_rows(d) for d in self.ds.values())
        self.journal: JournalScan | None = None
        base = None if journal is None else journal.base(group)
        # base > main would leave a gap: then the datasets' rows only
        if base is not None and base <= self.main < journal.end(group):
            self.journal = journal
        self.rows = journal.end(group) if self.journal is not None else self.main

    def read(self, name: str, lo: int, hi: int) -> np.ndarray:
        """Rows ``lo:hi`` of dataset ``name`` (O(hi - lo) memory)."""
        parts = []
        if lo < self.main:
            parts.append(self.ds[name][lo:min(hi, self.main)])
        if hi > self.main:
            parts.append(self.journal.read(self.group, name, max(lo, self.main), hi))
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def rows_upto_time(self, upto: int, t_last: float) -> int:
        """Number of leading rows among the first ``upto`` with ``time_s <= t_last`` (ascending)."""
        k = upto
        while k > 0:
            lo = max(0, k - COPY_ROWS)
            i = int(np.searchsorted(self.read("time_s", lo, k), t_last, side="right"))
            if i > 0:
                return lo + i
            k = lo
        return 0


def _events_of(src: h5py.File, journal: JournalScan | None) -> tuple[np.ndarray, list[str], list[str]]:
    """Every event of a ``.part``: the datasets' before the journal's first event, then the
    journal's (the events datasets are rewritten in place at each event, so for the events
    not yet flushed the journal is the one to trust).

    Returns
    -------
    time_s : numpy.ndarray
    kinds, details : list of str
    """
    ev = {c.name: src["events"][c.name] for c in SCHEMA["events"]}
    e = min(d.shape[0] for d in ev.values())
    if journal is not None and journal.events:
        e = min(e, journal.events[0][0])
    t = list(ev["time_s"][:e]) if e else []
    kinds = list(ev["kind"].asstr()[:e]) if e else []
    details = list(ev["detail"].asstr()[:e]) if e else []
    for _, te, k, d in (journal.events if journal is not None else ()):
        t.append(te)
        kinds.append(k)
        details.append(d)
    return np.asarray(t, dtype=np.float64), kinds, details


def _open_for_recover(p: pathlib.Path) -> h5py.File:
    try:
        return open_h5(p, swmr=True)
    except FlightFileError:
        pass
    try:
        return open_h5(p)
    except FlightFileError as exc:
        msg = str(exc)
        if "unfinished" in msg:
            msg = (f"{p}: cannot be read even in SWMR mode; the run was probably killed before its first flush, "
                   f"nothing to recover")
        raise FlightFileError(msg) from None


def recover(part_path, out_path=None) -> pathlib.Path:
    """Make a finished flight file of the ``.part`` left by a killed (or aborted) run.

    The rows of each group are the ``.part``'s durable rows followed by those of its
    journal (``PART.journal.NNNNNN`` beside it, see :class:`FlightWriter`), up to a record
    cut short by the kill. Every group is then cut to consistent lengths: truth to
    N = min(N_truth, M + 1) rows so that every truth row but the last has its increments,
    imu to ``N - 1`` rows, pilot and events to the rows with ``time_s <=`` the last truth
    time. The result has the same schema and compression, with ``complete = 0``,
    ``end_reason = "killed"``, ``duration_s`` = last truth time and ``samples = N``.
    Memory use is O(:data:`COPY_ROWS`).

    Parameters
    ----------
    part_path : str or os.PathLike
        The ``.part`` file (opened read-only in SWMR mode, which reads a file whose writer
        was killed; also a cleanly closed one). Its journal segments, if any, must be
        beside it under their names.
    out_path : str or os.PathLike, optional
        Output file; default ``part_path`` without its ``.part`` suffix. Never overwritten.

    Returns
    -------
    pathlib.Path
        The output file, written to ``out_path.tmp`` then renamed atomically.

    Raises
    ------
    FlightFileError
        Missing, truncated or unreadable input, a ``.part`` whose writer is still running
        (it holds ``FILE.h5.lock``), not a flight file, no truth samples to recover, or the
        output exists.
    """
    src_path = pathlib.Path(part_path)
    if not src_path.exists():
        raise FlightFileError(f"{src_path}: no such file; pass the .part file left by the killed run")
    check_not_written(src_path, "wait for the run to end (it saves the file itself), or stop it first",
                       remove_stale=True)
    if out_path is None:
        if not src_path.name.endswith(".part"):
            raise FlightFileError(f"{src_path}: has no .part suffix, so there is no default output name; "
                                  f"pass an output path (-o OUT)")
        out = src_path.with_name(src_path.name[: -len(".part")])
    else:
        out = pathlib.Path(out_path)
    if out.is_dir():
        raise FlightFileError(f"{out}: is a directory; pass an output file name (-o OUT.h5)")
    if out.exists():
        raise FlightFileError(f"{out}: already exists; "
                              f"recover never overwrites, pass another output path (-o OUT) or move it away")
    tmp = out.with_name(out.name + ".tmp")
    src = _open_for_recover(src_path)
    journal: JournalScan | None = None
    try:
        with src:
            check_format(src, src_path)
            for g, cols in SCHEMA.items():
                for c in cols:
                    if f"{g}/{c.name}" not in src:
                        raise FlightFileError(f"{src_path}: lacks the dataset /{g}/{c.name}; it cannot be recovered")
            if JOURNAL_GROUP in src and "id" in src[JOURNAL_GROUP].attrs:
                try:
                    run_id = bytes.fromhex(attr_value(src[JOURNAL_GROUP].attrs["id"]))
                except (TypeError, ValueError):
                    run_id = b""
                journal = JournalScan(src_path, run_id)
            groups = {g: _GroupSource(src, g, journal) for g in ROW_GROUPS}
            # A kill can land between the truth and imu records of one append: keep only truth
            # rows that have their increments, so the recovered file keeps M = N - 1.
            n = min(groups["truth"].rows, groups["imu"].rows + 1)
            if n == 0:
                raise FlightFileError(f"{src_path}: holds no truth samples (killed before its first append); nothing to recover")
            t_last = float(groups["truth"].read("time_s", n - 1, n)[0])
            lengths = {
                "truth": n,
                "imu": min(groups["imu"].rows, n - 1),
                "pilot": groups["pilot"].rows_upto_time(groups["pilot"].rows, t_last),
            }
            ev_t, ev_kind, ev_detail = _events_of(src, journal)
            ev_keep = np.flatnonzero(np.isfinite(ev_t) & (ev_t <= t_last))
            ev_cols = {"time_s": ev_t[ev_keep],
                       "kind": np.array([ev_kind[i] for i in ev_keep], dtype=object),
                       "detail": np.array([ev_detail[i] for i in ev_keep], dtype=object)}

            root = {k: v for k, v in src.attrs.items() if k not in FINAL_KEYS}
            if all(k in src.attrs for k in FINAL_KEYS) and int(src.attrs["complete"]) == 1 \
                    and int(src.attrs["samples"]) == n:
                final = {k: src.attrs[k] for k in FINAL_KEYS}  # finished; only the rename was lost
            else:
                final = {
                    "complete": np.int64(0),
                    "end_reason": "killed",
                    "end_detail": f"recovered by flightnav recover; last sample t={t_last:.6f} s",
                    "duration_s": np.float64(t_last),
                    "samples": np.int64(n),
                }
            try:
                out.parent.mkdir(parents=True, exist_ok=True)
                if tmp.exists():
                    tmp.unlink()
                with h5py.File(tmp, "w", libver=LIBVER) as dst:
                    dds = create_datasets(dst)
                    for k, v in root.items():
                        dst.attrs[k] = v
                    for g in ("initial", "seeds", "imu", "pilot"):
                        if g in src:
                            for k, v in src[g].attrs.items():
                                dst[g].attrs[k] = v
                    for k, v in final.items():
                        dst.attrs[k] = v
                    for g, rows in lengths.items():
                        for name, d in dds[g].items():
                            d.resize(rows, axis=0)
                            for lo in range(0, rows, COPY_ROWS):
                                hi = min(rows, lo + COPY_ROWS)
                                d[lo:hi] = groups[g].read(name, lo, hi)
                    for name, d in dds["events"].items():
                        d.resize(ev_keep.size, axis=0)
                        if ev_keep.size:
                            d[:] = ev_cols[name]
                fsync(tmp)
                os.replace(tmp, out)
            except OSError as exc:
                try:
                    tmp.unlink()
                except OSError:
                    pass
                raise FlightFileError(f"{out}: writing the recovered file failed ({h5err(exc)}); "
                                      f"check free disk space and permissions") from None
    except (OSError, KeyError, RuntimeError) as exc:
        raise FlightFileError(f"{src_path}: cannot be recovered ({h5err(exc)}); the file is too damaged") from None
    finally:
        if journal is not None:
            journal.close()
    return out
