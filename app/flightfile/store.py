"""The HDF5 side of a ``.part`` being written: chunk buffers, whole-chunk writes, flushes.

:class:`Store` takes the rows in order (from :class:`~flightnav.app.flightfile.FlightWriter`,
or in the background writer's child from the journal), writes every chunk once and whole with
HDF5's direct chunk write (:func:`encode_chunk` applies the datasets' filters), makes them
durable with one flush, deletes the journal segments a flush made redundant, and at close
writes the final attributes and renames the ``.part``. The ``.part`` is in SWMR mode, so a
killed run's file stays readable by :func:`~flightnav.app.flightfile.recover`.
"""

from __future__ import annotations

import collections
import os
import pathlib
import zlib

import h5py
import numpy as np

from .journal import JOURNAL_GROUP, delete_journal, journal_path
from .lock import datasync, fsync, publish
from .schema import COMPRESSION, LIBVER, ROW_GROUPS, SCHEMA, FlightFileError, create_datasets, h5err, part_path, write_attrs

#: Bytes of a ``.part`` written after which the writer has them written back to the disk.
SYNC_BYTES = 8 << 20


def create_part(part: pathlib.Path) -> h5py.File:
    """Create a ``.part`` (HDF5 1.10 format bounds, needed for SWMR)."""
    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    fapl.set_libver_bounds(h5py.h5f.LIBVER_V110, h5py.h5f.LIBVER_V110)
    fid = h5py.h5f.create(os.fsencode(str(part)), h5py.h5f.ACC_EXCL, fapl=fapl)
    return h5py.File(fid)


def _write_rows(ds: h5py.Dataset, start: int, rows: np.ndarray) -> None:
    """Extend ``ds`` to ``start + len(rows)`` rows and write ``rows`` there.

    Through the low-level API: h5py's ``resize`` and slicing cost ~0.15 ms per dataset.
    """
    shape = (start + rows.shape[0],) + rows.shape[1:]
    ds.id.set_extent(shape)
    fspace = ds.id.get_space()
    fspace.select_hyperslab((start,) + (0,) * (rows.ndim - 1), rows.shape)
    ds.id.write(h5py.h5s.create_simple(rows.shape), fspace, np.ascontiguousarray(rows, dtype=np.float64))


def _encode_chunk(chunk: np.ndarray) -> bytes:
    """A whole float64 chunk as the ``shuffle`` then ``gzip`` filters of :data:`COMPRESSION`
    store it: bytes transposed by element (byte 0 of every value, then byte 1, ...), then
    deflated at level 1 in zlib format (what HDF5's deflate filter writes)."""
    shuffled = np.frombuffer(chunk, dtype=np.uint8).reshape(-1, chunk.itemsize).T.tobytes()
    return zlib.compress(shuffled, COMPRESSION["compression_opts"])


class Store:
    """The HDF5 side of a ``.part``: chunk buffers, whole-chunk writes, events, flushes, and
    the deletion of the journal segments that a flush made redundant.

    Rows come in order (from :class:`FlightWriter` or, in the background writer's child,
    from :class:`JournalReader`) and wait in one chunk buffer per group until a whole chunk
    can be written: every compressed chunk is written once. :meth:`flush` makes the written
    chunks and events durable with one whole-file HDF5 flush; a closed journal segment is
    deleted once every row and event it holds is durable in the datasets.

    Parameters
    ----------
    path : pathlib.Path
        Final name of the flight file; the store writes ``path.part``.
    header : dict
        Attributes to write, from :func:`check_header`.
    run_id : bytes
        Identifier of the run's journal, stored as ``/_journal`` attribute ``id``.
    overwrite : bool
        At close, replace a file that has the final name (else the flight takes another
        name, see :func:`publish`).
    """

    def __init__(self, path, header: dict, run_id: bytes, overwrite: bool = False):
        self.path = pathlib.Path(path)
        self.part_path = part = part_path(self.path)
        self.overwrite = overwrite
        self.f: h5py.File | None = None
        if self.path.is_dir():
            raise FlightFileError(f"{self.path}: is a directory; name a .h5 file as the output path")
        if part.exists():
            raise FlightFileError(
                f"{part}: already exists, left by an earlier run that did not finish; "
                f"run `flightnav recover {part}` to keep it, or delete it"
            )
        try:
            part.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise FlightFileError(f"{part.parent}: cannot create the directory ({h5err(exc)}); "
                                  f"choose another output path") from None
        delete_journal(part)  # segments whose .part is gone: nothing can use them
        try:
            self.f = create_part(part)
            self.ds = create_datasets(self.f)
            g = self.f.require_group(JOURNAL_GROUP)
            g.attrs["id"] = run_id.hex()
            g.attrs["description"] = (
                f"the rows and events of this unfinished .part not yet durable in its datasets are in the journal "
                f"{part.name}.journal.NNNNNN beside it, whose segments carry this id; removed at close")
            write_attrs(self.f, header)
            self.f.swmr_mode = True
        except OSError as exc:
            if self.f is not None:
                try:
                    self.f.close()
                except Exception:
                    pass
            self.f = None
            raise FlightFileError(f"{part}: cannot create the flight file ({h5err(exc)}); "
                                  f"check the path, permissions and free disk space") from None
        self.cols = {g: [self.ds[g][c.name] for c in SCHEMA[g]] for g in ROW_GROUPS}
        self.chunk = self.ds["truth"]["time_s"].chunks[0]  # rows per chunk, as laid out (schema.CHUNK_ROWS)
        self.compress = {g: [c.compress for c in SCHEMA[g]] for g in ROW_GROUPS}
        self.main = {g: 0 for g in ROW_GROUPS}         # rows in written chunks
        self.buf = {g: [np.empty((self.chunk,) + (() if c.width is None else (c.width,))) for c in SCHEMA[g]]
                    for g in ROW_GROUPS}
        self.nbuf = {g: 0 for g in ROW_GROUPS}         # rows waiting in the chunk buffer
        self.events = 0
        self.durable = {g: 0 for g in ROW_GROUPS}      # rows as of the last HDF5 flush
        self.durable_events = 0
        self.dirty = False                              # chunks or events written since then
        self.synced_bytes = 0                           # size of the .part at its last datasync
        self.segments: collections.deque = collections.deque()  # closed: (seq, rows, events)
        self.last_truth_time: float | None = None
        self.failed = False                             # then the journal is never deleted

    def count(self, group: str) -> int:
        """Rows of ``group`` received so far."""
        return self.main[group] + self.nbuf[group]

    def _failed(self, what: str, exc: BaseException) -> FlightFileError:
        self.failed = True
        return FlightFileError(
            f"{self.part_path}: {what} failed ({h5err(exc)}); check free disk space, "
            f"then run `flightnav recover {self.part_path}`"
        )

    def add_rows(self, group: str, start: int, arrays: list[np.ndarray], n: int) -> None:
        """Take rows ``start .. start + n - 1`` of ``group`` (arrays in schema order)."""
        k = self.nbuf[group]
        if start != self.main[group] + k:
            raise FlightFileError(f"{self.part_path}: the journal's {group} rows jump from {self.main[group] + k} "
                                  f"to {start}; run `flightnav recover {self.part_path}`")
        buf, chunk, pos = self.buf[group], self.chunk, 0
        while pos < n:
            take = min(chunk - k, n - pos)
            if take == n:
                for b, a in zip(buf, arrays, strict=True):
                    b[k:k + n] = a
            else:
                for b, a in zip(buf, arrays, strict=True):
                    b[k:k + take] = a[pos:pos + take]
            k += take
            pos += take
            if k == chunk:
                self._write_chunk(group, chunk)
                k = 0
        self.nbuf[group] = k
        if group == "truth" and n:
            self.last_truth_time = float(arrays[0][n - 1])

    def _write_chunk(self, group: str, rows: int) -> None:
        """Write the first ``rows`` rows of the chunk buffer of ``group`` to its datasets.

        A whole chunk goes in with HDF5's direct chunk write, already filtered here as the
        dataset's filters would (:func:`_encode_chunk`): that skips HDF5's chunk cache and
        filter pipeline, which cost about as much again as the gzip itself. A partial chunk
        (at close) goes through the pipeline.
        """
        n0 = self.main[group]
        try:
            for ds, b, compress in zip(self.cols[group], self.buf[group], self.compress[group], strict=True):
                if rows < self.chunk:
                    _write_rows(ds, n0, b[:rows])
                else:
                    ds.id.set_extent((n0 + rows,) + b.shape[1:])
                    ds.id.write_direct_chunk((n0,) + (0,) * (b.ndim - 1), _encode_chunk(b) if compress else b, 0)
        except OSError as exc:
            raise self._failed("writing", exc) from None
        self.main[group] = n0 + rows
        self.nbuf[group] = 0
        self.dirty = True

    def add_event(self, index: int, t: float, kind: str, detail: str) -> None:
        """Write event number ``index``."""
        n = self.events
        if index != n:
            raise FlightFileError(f"{self.part_path}: the journal's events jump from {n} to {index}; "
                                  f"run `flightnav recover {self.part_path}`")
        try:
            for name, value in (("time_s", t), ("kind", kind), ("detail", detail)):
                ds = self.ds["events"][name]
                ds.resize(n + 1, axis=0)
                ds[n] = value
        except OSError as exc:
            raise self._failed("writing an event", exc) from None
        self.events = n + 1
        self.dirty = True

    def segment_closed(self, seq: int) -> None:
        """Journal segment ``seq`` is complete: every record in it has been taken."""
        self.segments.append((seq, {g: self.count(g) for g in ROW_GROUPS}, self.events))

    def reclaimable(self) -> bool:
        """Would a flush now let the oldest closed segment go?"""
        if not self.segments:
            return False
        _, rows, events = self.segments[0]
        return self.events >= events and all(self.main[g] >= rows[g] for g in ROW_GROUPS)

    def flush(self) -> None:
        """Make the written chunks and events durable (one HDF5 flush, only when there are
        some), then delete the journal segments that hold nothing else."""
        if self.dirty:
            try:
                self.f.flush()
            except OSError as exc:
                raise self._failed("flushing", exc) from None
            self.durable = dict(self.main)
            self.durable_events = self.events
            self.dirty = False
            # write the data back as it comes (on the writer's core): the fsync at close then
            # has at most SYNC_BYTES left, not the whole file (0.05 s of a one-hour flight's)
            try:
                size = os.path.getsize(self.part_path)
            except OSError:
                size = self.synced_bytes
            if size - self.synced_bytes >= SYNC_BYTES:
                datasync(self.part_path)
                self.synced_bytes = size
        while self.segments:
            seq, rows, events = self.segments[0]
            if self.durable_events < events or any(self.durable[g] < rows[g] for g in ROW_GROUPS):
                break
            try:
                journal_path(self.part_path, seq).unlink()
            except FileNotFoundError:
                pass
            except OSError as exc:
                raise self._failed("deleting a journal segment", exc) from None
            self.segments.popleft()

    def _finish(self) -> None:
        """Write the last, partial chunks (still in SWMR mode), flush and close the file."""
        for group in ROW_GROUPS:
            if self.nbuf[group]:
                self._write_chunk(group, self.nbuf[group])
        f, self.f = self.f, None
        try:
            f.flush()
        finally:
            f.close()

    def close(self, final: dict) -> pathlib.Path:
        """Finish the file, write ``final`` attributes, delete the journal, rename atomically;
        return the final name (another one if a file appeared at it without ``overwrite``)."""
        part = self.part_path
        try:
            self._finish()
            # SWMR forbids new attributes: reopen normally to write the final ones.
            with h5py.File(part, "r+", libver=LIBVER) as g:
                if JOURNAL_GROUP in g:
                    del g[JOURNAL_GROUP]
                for k, v in final.items():
                    g.attrs[k] = v
            fsync(part)
            delete_journal(part)  # the .part is whole: recover would take it as it is
            return publish(part, self.path, self.overwrite)
        except OSError as exc:
            raise self._failed("closing", exc) from None

    def discard(self) -> None:
        """Close and delete the ``.part`` and its journal (a writer that could not start)."""
        f, self.f = self.f, None
        try:
            if f is not None:
                f.close()
            self.part_path.unlink()
        except Exception:
            pass
        delete_journal(self.part_path)

    def abort(self, keep_journal: bool = False) -> None:
        """Close without finishing: the buffered rows go to the datasets, so the ``.part``
        alone holds everything, then the journal is deleted. With ``keep_journal`` (after a
        failure, or when rows may still come), or if writing fails, the journal stays."""
        if self.f is None:
            return
        if not (keep_journal or self.failed):
            try:
                self._finish()
                delete_journal(self.part_path)
                return
            except Exception:
                pass
        f, self.f = self.f, None
        if f is not None:
            try:
                f.close()
            except Exception:
                pass

