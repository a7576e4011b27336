"""The journal of a flight being written: crc-framed records of every appended row and event.

A writer appends each block to the journal ``PART.journal.NNNNNN`` beside its ``.part``
(:class:`JournalWriter`, one ``writev``) before anything else, so the block survives a SIGKILL
of any process as soon as ``append`` returns. The background writer's child follows it
(:class:`JournalReader`) and :func:`~flightnav.app.flightfile.recover` scans what a killed run
left (:class:`JournalScan`).

A record is a 40-byte header (magic, kind, first row or event index, rows, width, payload bytes,
payload crc32, then the crc32 of those 36 bytes) and its payload: a rows record holds its
group's datasets one after the other, each ``(rows, width)`` float64 in C order; an event holds
its time and UTF-8 texts. Every segment starts with a head record naming its run and, once the
next one exists, ends with an end record. ``docs/flight-file.md`` describes the layout.
"""

from __future__ import annotations

import bisect
import os
import pathlib
import struct
import zlib
from typing import TYPE_CHECKING, Mapping

import numpy as np

from .schema import ROW_GROUPS, SCHEMA, FlightFileError, h5err

if TYPE_CHECKING:
    from .store import Store

#: Group of a ``.part`` naming its journal (attribute ``id``); deleted at close.
JOURNAL_GROUP = "_journal"

#: Bytes after which a journal segment is closed and the next one started. Segments whose
#: rows are all in flushed chunks are deleted, so a flight keeps about two on disk.
SEGMENT_BYTES = 8 << 20
#: Most rows in one journal record (longer appends are split).
RECORD_ROWS = 4096
#: Version of the journal's record layout (in every segment's head record).
JOURNAL_VERSION = 1

_RH = struct.Struct("<4sB3xQIIQI")  # magic, kind, start, rows, width, payload bytes, payload crc32
_U32 = struct.Struct("<I")
HEADER_BYTES = _RH.size + _U32.size        # 40 bytes: the header above and the crc32 of its 36 bytes
_MAGIC = b"FNJR"
KIND_HEAD, KIND_EVENT, KIND_END = 8, 9, 10  # kinds 0, 1, 2: rows of ROW_GROUPS[kind]
_EVENT = struct.Struct("<dII")      # event payload: time_s, len(kind), len(detail), then the UTF-8 texts
_GROUP_ID = {g: i for i, g in enumerate(ROW_GROUPS)}
#: Float64 values per row of each row group (all its datasets' columns).
_WIDTH = {g: sum(c.width or 1 for c in SCHEMA[g]) for g in ROW_GROUPS}
#: Per row group and dataset: (columns before it, width or None) within a record's payload.
_SPLIT: dict[str, tuple[tuple[int, int | None], ...]] = {}
for _g in ROW_GROUPS:
    _p, _cols = 0, []
    for _c in SCHEMA[_g]:
        _cols.append((_p, _c.width))
        _p += _c.width or 1
    _SPLIT[_g] = tuple(_cols)
del _g, _p, _cols, _c


def record_header(kind: int, start: int, rows: int, width: int, nbytes: int, crc: int) -> bytes:
    """Header of one journal record (40 bytes, its own crc32 last)."""
    h = _RH.pack(_MAGIC, kind, start, rows, width, nbytes, crc)
    return h + _U32.pack(zlib.crc32(h))


def parse_header(buf, pos: int) -> tuple[int, int, int, int, int, int] | None:
    """``(kind, start, rows, width, nbytes, crc)`` of the record header at ``buf[pos:]``, or
    None when it is not a whole, intact, plausible header."""
    if len(buf) - pos < HEADER_BYTES:
        return None
    magic, kind, start, rows, width, nbytes, crc = _RH.unpack_from(buf, pos)
    if magic != _MAGIC or _U32.unpack_from(buf, pos + _RH.size)[0] != zlib.crc32(memoryview(buf)[pos:pos + _RH.size]):
        return None
    if kind < len(ROW_GROUPS):
        if width != _WIDTH[ROW_GROUPS[kind]] or nbytes != 8 * rows * width:
            return None
    elif kind == KIND_EVENT:
        if nbytes < _EVENT.size:
            return None
    elif kind == KIND_HEAD:
        if nbytes != 16:
            return None
    elif kind != KIND_END or nbytes:
        return None
    return kind, start, rows, width, nbytes, crc


_SLICES: dict[tuple[str, int], list[tuple[slice, tuple[int, int] | None]]] = {}


def _split(group: str, payload, rows: int) -> list[np.ndarray]:
    """The datasets' arrays (views) of one rows record's payload, in schema order."""
    a = np.frombuffer(payload, dtype=np.float64)
    cuts = _SLICES.get((group, rows))
    if cuts is None:
        cuts = _SLICES[(group, rows)] = [
            (slice(rows * p, rows * (p + (w or 1))), None if w is None else (rows, w)) for p, w in _SPLIT[group]]
        if len(_SLICES) > 64:
            _SLICES.clear()
    return [a[s] if shape is None else a[s].reshape(shape) for s, shape in cuts]


def journal_path(part: pathlib.Path, seq: int) -> pathlib.Path:
    """Segment ``seq`` of the journal of ``part``: ``PART.journal.000000``, ``...000001``..."""
    return part.with_name(f"{part.name}.journal.{seq:06d}")


def journal_segments(part: pathlib.Path) -> list[tuple[int, pathlib.Path]]:
    """Existing journal segments of ``part``, as ``(seq, path)`` in ``seq`` order."""
    prefix = part.name + ".journal."
    out = []
    try:
        entries = list(os.scandir(part.parent))
    except OSError:
        return []
    for e in entries:
        rest = e.name[len(prefix):]
        if e.name.startswith(prefix) and rest.isdigit():
            out.append((int(rest), pathlib.Path(e.path)))
    return sorted(out)


def delete_journal(part: pathlib.Path) -> None:
    for _, p in journal_segments(part):
        try:
            p.unlink()
        except FileNotFoundError:
            pass


def _write_all(fd: int, bufs: list, total: int) -> None:
    """Write ``bufs`` (``total`` bytes) at the file position, with one ``writev`` normally."""
    n = os.writev(fd, bufs)
    if n == total:
        return
    rest = memoryview(b"".join(memoryview(b).cast("B") for b in bufs))[n:]  # short write: disk nearly full
    while rest:
        k = os.write(fd, rest)
        if k <= 0:
            raise OSError("short write")
        rest = rest[k:]


def _read_into(fd: int, buf: bytearray, offset: int) -> int:
    """Read up to ``len(buf)`` bytes at ``offset`` into ``buf``; return how many."""
    if hasattr(os, "preadv"):
        return os.preadv(fd, [buf], offset)
    data = os.pread(fd, len(buf), offset)  # platforms without preadv
    buf[:len(data)] = data
    return len(data)


class JournalWriter:
    """The append side of the journal of a ``.part``: one ``writev`` per call.

    Every record is framed by a header carrying its kind (rows of a group, an event, a
    segment's head or end), its first row (or event index), its row count, and the crc32 of
    its payload and of the header itself, so a record cut by a kill is recognized. A rows
    record's payload is the group's datasets one after the other, each ``(rows, width)``
    float64 in C order: the caller's arrays are written as they are, without a copy.

    Parameters
    ----------
    part : pathlib.Path
        The ``.part`` whose journal this is.
    run_id : bytes
        16 random bytes, also stored in the ``.part`` (``/_journal`` attribute ``id``), so
        that :func:`recover` never takes another run's segments.
    """

    def __init__(self, part: pathlib.Path, run_id: bytes):
        self.part = part
        self.run_id = run_id
        self.seq = 0
        self.off = 0
        self.fd = -1
        self.broken: str | None = None
        self.fd = self._create(0)

    @property
    def position(self) -> tuple[int, int]:
        """``(segment, byte offset)`` just past the last record written whole."""
        return self.seq, self.off

    def _fail(self, what: str, exc: BaseException) -> FlightFileError:
        self.broken = (f"{journal_path(self.part, self.seq)}: {what} failed ({h5err(exc)}); check free disk space, "
                       f"then run `flightnav recover {self.part}`")
        return FlightFileError(self.broken)

    def _create(self, seq: int) -> int:
        path = journal_path(self.part, seq)
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise self._fail("creating the journal", exc) from None
        try:
            head = record_header(KIND_HEAD, seq, 0, JOURNAL_VERSION, 16, zlib.crc32(self.run_id))
            _write_all(fd, [head, self.run_id], HEADER_BYTES + 16)
        except OSError as exc:
            os.close(fd)
            raise self._fail("writing the journal", exc) from None
        return fd

    def _rotate(self) -> int | None:
        """Start the next segment once this one is full; return the closed segment's number."""
        if self.off < SEGMENT_BYTES:
            return None
        old, fd = self.seq, self.fd
        new = self._create(old + 1)  # the next segment exists before this one says it ended
        try:
            _write_all(fd, [record_header(KIND_END, old + 1, 0, 0, 0, 0)], HEADER_BYTES)
        except OSError as exc:
            os.close(new)
            raise self._fail("writing the journal", exc) from None
        os.close(fd)
        self.fd, self.seq, self.off = new, old + 1, HEADER_BYTES + 16
        return old

    def rows(self, blocks: dict[str, tuple[list[np.ndarray], int]], starts: Mapping[str, int]) -> int | None:
        """Append the rows of one ``append`` call.

        Parameters
        ----------
        blocks : dict
            Group -> (arrays in schema order, rows), as from :func:`check_blocks`.
        starts : mapping
            Group -> index of the block's first row.

        Returns
        -------
        int or None
            The segment closed before writing (its rows all precede these), or None.
        """
        if self.broken:
            raise FlightFileError(self.broken)
        closed = self._rotate()
        bufs: list = []
        total = 0
        try:
            for group, (arrays, n) in blocks.items():
                kind, width, start = _GROUP_ID[group], _WIDTH[group], starts[group]
                for lo in range(0, n, RECORD_ROWS):
                    hi = min(n, lo + RECORD_ROWS)
                    parts = arrays if hi - lo == n else [a[lo:hi] for a in arrays]
                    crc = 0
                    for a in parts:
                        crc = zlib.crc32(a, crc)
                    nbytes = 8 * (hi - lo) * width
                    bufs.append(record_header(kind, start + lo, hi - lo, width, nbytes, crc))
                    bufs.extend(parts)
                    total += HEADER_BYTES + nbytes
                    if len(bufs) > 512:  # below IOV_MAX
                        _write_all(self.fd, bufs, total)
                        self.off += total
                        bufs, total = [], 0
            if bufs:
                _write_all(self.fd, bufs, total)
                self.off += total
        except OSError as exc:
            raise self._fail("writing the journal", exc) from None
        return closed

    def event(self, index: int, t: float, kind: str, detail: str) -> int | None:
        """Append event number ``index``; return the segment closed before it, or None."""
        if self.broken:
            raise FlightFileError(self.broken)
        closed = self._rotate()
        k, d = kind.encode("utf-8"), detail.encode("utf-8")
        payload = _EVENT.pack(t, len(k), len(d)) + k + d
        try:
            _write_all(self.fd, [record_header(KIND_EVENT, index, 0, 0, len(payload), zlib.crc32(payload)), payload],
                       HEADER_BYTES + len(payload))
        except OSError as exc:
            raise self._fail("writing the journal", exc) from None
        self.off += HEADER_BYTES + len(payload)
        return closed

    def close(self) -> None:
        """Close the segment being written (idempotent); the segments stay."""
        if self.fd >= 0:
            try:
                os.close(self.fd)
            except OSError:
                pass
            self.fd = -1


class JournalReader:
    """The reading side of the journal, in the background writer's child: apply each whole
    record to a :class:`Store`, in order, as the parent writes them.

    A record is taken when all of its bytes are there and either the parent vouched for it
    (``upto``), or the next record's header follows it intact, or its payload's crc32
    matches. A record failing all three is being written (or, once the parent is dead, was
    cut by its death), so reading stops before it.
    """

    READ_BYTES = 1 << 20

    def __init__(self, part: pathlib.Path, run_id: bytes, store: Store):
        self.part = part
        self.run_id = run_id
        self.store = store
        self.seq = 0
        self.off = 0
        self.fd = -1
        self.buf = bytearray(self.READ_BYTES)

    def _corrupt(self, what: str) -> FlightFileError:
        return FlightFileError(f"{journal_path(self.part, self.seq)}: {what} at byte {self.off}; "
                               f"run `flightnav recover {self.part}`")

    def pump(self, upto: tuple[int, int] | None = None) -> bool:
        """Apply every complete record; return True if there was any.

        Parameters
        ----------
        upto : (int, int), optional
            The parent's :attr:`JournalWriter.position`: everything before it is whole and
            must be applied (``FlightFileError`` if it cannot be).
        """
        progressed = False
        while True:
            if self.fd < 0:
                try:
                    self.fd = os.open(journal_path(self.part, self.seq), os.O_RDONLY | os.O_CLOEXEC)
                except FileNotFoundError:
                    if upto is not None and (self.seq, self.off) < upto:
                        raise self._corrupt("journal segment missing") from None
                    return progressed
                self.off = 0
            n = _read_into(self.fd, self.buf, self.off)
            buf = self.buf
            view = memoryview(buf)[:n]
            pos, kind, grow = 0, -1, 0
            h = parse_header(view, 0)
            while h is not None:
                kind, start, rows, width, nbytes, crc = h
                end = pos + HEADER_BYTES + nbytes
                if end > n:
                    if pos == 0 and end > len(buf):
                        grow = end
                    kind = -1
                    break
                h = parse_header(view, end)  # the next record's, needed next round anyway
                if h is None and not (upto is not None and (self.seq < upto[0] or self.off + end <= upto[1])
                                      or zlib.crc32(view[pos + HEADER_BYTES:end]) == crc):
                    kind = -1
                    break
                self._apply(kind, start, rows, view[pos + HEADER_BYTES:end], self.off + pos)
                pos = end
                if kind == KIND_END:
                    break
            else:
                kind = -1
            del view
            self.off += pos
            progressed = progressed or pos > 0
            if kind == KIND_END:
                os.close(self.fd)
                self.fd, self.seq, self.off = -1, self.seq + 1, 0
                continue
            if grow:
                self.buf = bytearray(grow)
                continue
            if pos and n == len(buf):
                continue  # the buffer was full: there may be more
            if upto is not None and (self.seq, self.off) < upto:
                raise self._corrupt("journal record unreadable")
            return progressed

    def _apply(self, kind: int, start: int, rows: int, payload, at: int) -> None:
        """Apply one record found at byte ``at`` of the current segment."""
        if (kind == KIND_HEAD) != (at == 0):
            raise self._corrupt("journal segment without its head record")
        if kind < len(ROW_GROUPS):
            group = ROW_GROUPS[kind]
            self.store.add_rows(group, start, _split(group, payload, rows), rows)
        elif kind == KIND_EVENT:
            t, lk, ld = _EVENT.unpack_from(payload)
            text = bytes(payload[_EVENT.size:])
            self.store.add_event(start, t, text[:lk].decode("utf-8"), text[lk:lk + ld].decode("utf-8"))
        elif kind == KIND_END:
            self.store.segment_closed(self.seq)
        elif kind == KIND_HEAD:
            if start != self.seq or bytes(payload) != self.run_id:
                raise self._corrupt("journal segment of another run")

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


class JournalScan:
    """The valid records of a ``.part``'s journal, for :func:`recover`.

    Segments are taken in order from the oldest one left, as long as their numbers follow
    each other, their head record names this run and each ended with an end record; within
    a segment, records are taken up to the first one that is cut short or fails its crc32
    (the one a kill interrupted). Per group, rows are taken while each record starts where
    the previous one ended. Row payloads are not kept in memory: :meth:`read` reads them
    again from the segments.

    Parameters
    ----------
    part : pathlib.Path
    run_id : bytes
        The ``.part``'s ``/_journal`` ``id``.

    Attributes
    ----------
    pieces : dict
        Per row group, ``(start, rows, file index, payload offset)`` of each record, in row order.
    events : list
        ``(index, time_s, kind, detail)`` of each event record, indices consecutive.
    torn : bool
        A record was cut short or damaged (reading stopped there).
    """

    def __init__(self, part: pathlib.Path, run_id: bytes):
        self.pieces: dict[str, list[tuple[int, int, int, int]]] = {g: [] for g in ROW_GROUPS}
        self.events: list[tuple[int, float, str, str]] = []
        self.files: list = []
        self.torn = False
        self._broken: set[str] = set()
        expect = None
        for seq, path in journal_segments(part):
            if expect is not None and seq != expect:
                break
            try:
                f = open(path, "rb")
            except OSError:
                break
            self.files.append(f)
            if not self._scan(f, len(self.files) - 1, seq, run_id):
                break
            expect = seq + 1

    def _scan(self, f, index: int, seq: int, run_id: bytes) -> bool:
        """Take the records of one segment; True if it ended with its end record."""
        fd, off = f.fileno(), 0
        while True:
            head = os.pread(fd, HEADER_BYTES, off)
            h = parse_header(head, 0)
            if h is None:
                self.torn = self.torn or len(head) > 0
                return False
            kind, start, rows, width, nbytes, crc = h
            payload = os.pread(fd, nbytes, off + HEADER_BYTES)
            if len(payload) != nbytes or zlib.crc32(payload) != crc:
                self.torn = True
                return False
            if off == 0:
                if kind != KIND_HEAD or start != seq or payload != run_id:
                    return False
            elif kind < len(ROW_GROUPS):
                g = ROW_GROUPS[kind]
                p = self.pieces[g]
                if g not in self._broken:
                    if p and start != p[-1][0] + p[-1][1]:
                        self._broken.add(g)
                    elif rows:
                        p.append((start, rows, index, off + HEADER_BYTES))
            elif kind == KIND_EVENT:
                t, lk, ld = _EVENT.unpack_from(payload)
                text = payload[_EVENT.size:]
                if "events" not in self._broken:
                    if self.events and start != self.events[-1][0] + 1:
                        self._broken.add("events")
                    else:
                        self.events.append((start, t, text[:lk].decode("utf-8", "replace"),
                                            text[lk:lk + ld].decode("utf-8", "replace")))
            elif kind == KIND_END:
                return True
            else:
                return False
            off += HEADER_BYTES + nbytes

    def base(self, group: str) -> int | None:
        """First row of ``group`` in the journal (None: no rows)."""
        p = self.pieces[group]
        return p[0][0] if p else None

    def end(self, group: str) -> int:
        """One past the last row of ``group`` in the journal."""
        s, n, _, _ = self.pieces[group][-1]
        return s + n

    def read(self, group: str, name: str, lo: int, hi: int) -> np.ndarray:
        """Rows ``lo:hi`` (within the journal's rows) of dataset ``name`` of ``group``."""
        cols = SCHEMA[group]
        j = [c.name for c in cols].index(name)
        before, width = _SPLIT[group][j]
        w = width or 1
        out = np.empty((hi - lo, w))
        pieces = self.pieces[group]
        i = max(0, bisect.bisect_right([p[0] for p in pieces], lo) - 1)
        while i < len(pieces) and pieces[i][0] < hi:
            start, rows, fi, poff = pieces[i]
            a, b = max(lo, start), min(hi, start + rows)
            if a < b:
                data = os.pread(self.files[fi].fileno(), 8 * (b - a) * w, poff + 8 * (rows * before + (a - start) * w))
                out[a - lo:b - lo] = np.frombuffer(data, dtype=np.float64).reshape(b - a, w)
            i += 1
        return out[:, 0] if width is None else out

    def close(self) -> None:
        for f in self.files:
            f.close()
        self.files = []
