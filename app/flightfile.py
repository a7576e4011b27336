"""The flightnav flight file (format version 1): truth, IMU, pilot and events in one HDF5 file.

One flight is one HDF5 file that any HDF5 reader opens without flightnav (h5py, MATLAB or
Octave ``h5read``, pandas through h5py). ``docs/flight-file.md`` is the reference for the
layout; :data:`SCHEMA` below is its executable form.

Writing
    :class:`FlightWriter` writes to ``PATH.part`` in SWMR mode, whole chunks only, and first
    writes every appended row to the journal ``PATH.part.journal.NNNNNN`` beside it, so a run
    killed with SIGKILL leaves a ``.part`` and a journal that together hold every row appended.
    :meth:`close <FlightWriter.close>` writes the last rows and the final attributes, deletes
    the journal and renames the ``.part`` to ``PATH`` atomically: a file under the final name
    is always finished, and the rename never replaces a file unless asked (``overwrite``). A
    writer holds the lock ``PATH.lock`` for its lifetime (:class:`_WriteLock`), so a second
    writer and :func:`recover` refuse a flight still being written.
    :class:`BackgroundFlightWriter` has the same API but leaves the HDF5
    and gzip work to a child process that follows the journal, so the simulation loop only
    pays for checking each block and one ``writev``.
Reading
    :func:`open_flight` validates the file and returns a lazy :class:`Flight`; :func:`info`
    summarizes a file in a dict.
Recovering
    :func:`recover` turns the ``.part`` of a killed run (and its journal) into a finished
    file (``complete = 0``, ``end_reason = "killed"``).

Every problem with a file raises :class:`FlightFileError` whose message is one line that names
the problem and the fix; a misuse of the API (a missing key, a wrong shape) raises
``ValueError``. Everything is SI (s, rad, m, m/s, m/s^2, rad/s); frames are those of
:mod:`nav` (n = East-North-Up, b = Right-Forward-Up, quaternions Hamilton wxyz).

This is the only module of flightnav that imports h5py.
"""

from __future__ import annotations

import atexit
import bisect
import collections
import collections.abc as _abc
import datetime as _dt
import errno
import fcntl
import math
import os
import pathlib
import select
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import weakref
import zlib
from dataclasses import dataclass
from typing import Any, Mapping

import h5py
import numpy as np

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "SCHEMA",
    "FlightFileError",
    "FlightWriter",
    "BackgroundFlightWriter",
    "Flight",
    "open_flight",
    "recover",
    "info",
]

FORMAT = "flightnav-flight"
FORMAT_VERSION = 1

#: HDF5 file-format bounds. SWMR needs at least the 1.10 format; capping it at 1.10 keeps the
#: files readable by every HDF5 library from 1.10 on (MATLAB, Octave, older h5py), whatever
#: newer library writes them.
LIBVER = ("v110", "v110")

#: Rows per chunk of the time-series datasets (32 KiB for a 1-D float64 dataset).
CHUNK_ROWS = 4096
#: Rows per chunk of the events datasets.
EVENT_CHUNK_ROWS = 256
#: Rows copied at a time by :func:`recover` (keeps its memory O(block)).
COPY_ROWS = 1_000_000
_COMPRESSION = {"compression": "gzip", "compression_opts": 1, "shuffle": True}


class FlightFileError(Exception):
    """A problem with a flight file; the message is one line naming the problem and the fix."""


# --------------------------------------------------------------------------------------------
# Schema
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Column:
    """One dataset of the schema.

    Attributes
    ----------
    name : str
        Dataset name within its group.
    width : int or None
        Number of columns; None for a 1-D dataset.
    unit : str
        Unit of every element ("1" for dimensionless, "" for strings).
    frame : str
        Frame the vector is resolved in ("" when not applicable).
    columns : str
        Comma-separated column names (2-D datasets only).
    description : str
        One-line meaning.
    kind : str
        "f8" for float64, "str" for variable-length UTF-8 strings.
    compress : bool
        gzip + shuffle this dataset. Only where it pays: times, controls and positions
        compress to 2-35% at 100-600 MB/s; the noisy float channels (velocities, attitude,
        rates, increments) only to 65-80% at ~60 MB/s, which would cost ~10 s of CPU on a
        5-hour flight, so they are stored chunked but unfiltered.
    """

    name: str
    width: int | None
    unit: str
    frame: str
    columns: str
    description: str
    kind: str = "f8"
    compress: bool = True


SCHEMA: dict[str, tuple[Column, ...]] = {
    "truth": (
        Column("time_s", None, "s", "", "", "simulation time of each truth sample (IMU rate), from 0"),
        Column("lat_rad", None, "rad", "", "", "geodetic latitude, WGS-84, north positive"),
        Column("lon_rad", None, "rad", "", "", "longitude, east positive"),
        Column("h_m", None, "m", "", "", "height above the WGS-84 ellipsoid"),
        Column("v_n", 3, "m/s", "ENU", "east,north,up", "velocity relative to the Earth, resolved in n", compress=False),
        Column("q_nb", 4, "1", "", "w,x,y,z",
               "attitude quaternion (Hamilton, scalar first) taking body RFU to nav ENU: x_n = q_nb x_b q_nb*", compress=False),
        Column("euler_rad", 3, "rad", "", "roll,pitch,heading",
               "Euler angles, C_nb = Rz(-heading) Rx(pitch) Ry(roll); heading true, clockwise from north", compress=False),
        Column("omega_ib_b", 3, "rad/s", "RFU", "right,forward,up",
               "angular rate of the body relative to inertial space, resolved in b", compress=False),
        Column("f_b", 3, "m/s^2", "RFU", "right,forward,up", "specific force, resolved in b", compress=False),
    ),
    "imu": (
        Column("time_s", None, "s", "", "", "end time of each IMU interval"),
        Column("dtheta_b", 3, "rad", "RFU", "right,forward,up",
               "angle increment over the interval (integral of omega_ib_b in the moving body frame)", compress=False),
        Column("dv_b", 3, "m/s", "RFU", "right,forward,up",
               "velocity increment over the interval (integral of f_b in the moving body frame)", compress=False),
    ),
    "pilot": (
        Column("time_s", None, "s", "", "", "simulation time of each control sample (simulation rate)"),
        Column("controls", 4, "1", "", "roll,pitch,rudder,throttle",
               "normalized pilot controls: roll, pitch, rudder in [-1, 1], throttle in [0, 1]"),
    ),
    "events": (
        Column("time_s", None, "s", "", "", "simulation time of the event"),
        Column("kind", None, "", "", "", "event kind, e.g. 'ground impact'", "str"),
        Column("detail", None, "", "", "", "one-line detail of the event", "str"),
    ),
}

#: Root attributes given by the caller in ``meta``: name -> Python type.
META_KEYS: dict[str, type] = {
    "flightnav_version": str,
    "jsbsim_version": str,
    "created_utc": str,
    "aircraft": str,
    "sim_rate_hz": float,
    "imu_rate_hz": float,
    "pilot_rate_hz": float,
    "scenario_name": str,
    "scenario_toml": str,
    "seed": int,
}
#: ``meta`` keys that may be omitted (filled in by the writer).
META_OPTIONAL = ("flightnav_version", "created_utc")
#: Root attributes written at close (or by :func:`recover`).
FINAL_KEYS: dict[str, type] = {
    "complete": int,
    "end_reason": str,
    "end_detail": str,
    "duration_s": float,
    "samples": int,
}
#: Attributes of ``/initial``: name -> Python type.
INITIAL_KEYS: dict[str, type] = {
    "lat_rad": float,
    "lon_rad": float,
    "alt_m": float,
    "heading_rad": float,
    "airspeed_m_s": float,
    "pitch_rad": float,
    "roll_rad": float,
    "on_ground": int,
}
#: Attributes of ``/imu`` given by the caller.
IMU_ATTR_KEYS = ("method", "pairing")

_STR = h5py.string_dtype("utf-8")


def _one_line(text: object) -> str:
    """Collapse ``text`` to a single line (messages and attributes promise one line)."""
    return " ".join(str(text).split())


def _h5err(exc: BaseException) -> str:
    """The useful part of an h5py error, on one line."""
    return _one_line(exc) or type(exc).__name__


# --------------------------------------------------------------------------------------------
# Validation of the caller's dicts (ValueError: programming errors)
# --------------------------------------------------------------------------------------------


def _convert(value: Any, typ: type, where: str) -> Any:
    """Convert a caller's value to the attribute type of the schema."""
    if typ is str:
        if not isinstance(value, str):
            raise ValueError(f"{where} must be a str, got {type(value).__name__}")
        return value
    if typ is int:
        if isinstance(value, (bool, np.bool_)):
            return np.int64(int(value))
        if not isinstance(value, (int, np.integer)):
            raise ValueError(f"{where} must be an int, got {type(value).__name__}")
        value = int(value)
        if -(2**63) <= value < 2**63:
            return np.int64(value)
        if 0 <= value < 2**64:
            return np.uint64(value)
        raise ValueError(f"{where} = {value} does not fit in 64 bits")
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{where} must be a number, got {type(value).__name__}")
    return np.float64(value)


def _exact_keys(d: Mapping, keys, where: str, optional=()) -> None:
    if not isinstance(d, Mapping):
        raise ValueError(f"{where} must be a dict, got {type(d).__name__}")
    missing = [k for k in keys if k not in d and k not in optional]
    extra = [k for k in d if k not in keys]
    if missing:
        raise ValueError(f"{where} lacks {', '.join(missing)}")
    if extra:
        raise ValueError(f"{where} has unknown key(s) {', '.join(map(str, extra))}; expected {', '.join(keys)}")


def _package_version() -> str:
    try:
        from importlib.metadata import version

        return version("flightnav")
    except Exception:
        pass
    try:
        import tomllib

        pyproject = pathlib.Path(__file__).resolve().parents[1] / "pyproject.toml"
        return str(tomllib.loads(pyproject.read_text())["project"]["version"])
    except Exception:
        return "unknown"


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def _check_header(meta, initial, seeds, imu_attrs, pilot_source) -> dict:
    """Validate the constructor's arguments; return the attributes to write, per object."""
    _exact_keys(meta, list(META_KEYS), "meta", META_OPTIONAL)
    root: dict[str, Any] = {"format": FORMAT, "format_version": np.int64(FORMAT_VERSION)}
    for k, typ in META_KEYS.items():
        if k in meta:
            root[k] = _convert(meta[k], typ, f"meta[{k!r}]")
    root.setdefault("flightnav_version", _package_version())
    root.setdefault("created_utc", _utc_now())
    _exact_keys(initial, list(INITIAL_KEYS), "initial")
    init = {k: _convert(initial[k], typ, f"initial[{k!r}]") for k, typ in INITIAL_KEYS.items()}
    if not isinstance(seeds, Mapping):
        raise ValueError(f"seeds must be a dict of name -> int, got {type(seeds).__name__}")
    seed_attrs = {}
    for k, v in seeds.items():
        if not isinstance(k, str) or not k or "/" in k:
            raise ValueError(f"seeds key {k!r} must be a non-empty str without '/'")
        seed_attrs[k] = _convert(v, int, f"seeds[{k!r}]")
    _exact_keys(imu_attrs, list(IMU_ATTR_KEYS), "imu_attrs")
    imu = {k: _convert(imu_attrs[k], str, f"imu_attrs[{k!r}]") for k in IMU_ATTR_KEYS}
    pilot = {"source": _convert(pilot_source, str, "pilot_source")}
    return {"/": root, "initial": init, "seeds": seed_attrs, "imu": imu, "pilot": pilot}


_F8 = np.dtype(np.float64)
#: Per group: (name, width or None) of every dataset, in schema order.
_LAYOUT: dict[str, tuple[tuple[str, int | None], ...]] = {g: tuple((c.name, c.width) for c in cols) for g, cols in SCHEMA.items()}
_KEYS: dict[str, frozenset] = {g: frozenset(c.name for c in cols) for g, cols in SCHEMA.items()}


def _check_block(group: str, block: Mapping | None) -> tuple[list[np.ndarray], int] | None:
    """Validate one group's block for ``append``.

    Parameters
    ----------
    group : str
        ``truth``, ``imu`` or ``pilot``.
    block : dict of array_like or None

    Returns
    -------
    tuple of (list of numpy.ndarray, int) or None
        The group's arrays in schema order, each C-contiguous float64 (the caller's own
        arrays when they already are, so no copy), and the number of rows; None for no block.

    Raises
    ------
    ValueError
        A key is missing or unknown, an array is not numeric, a shape is wrong or the row
        counts differ.
    """
    if block is None:
        return None
    if (type(block) is not dict and not isinstance(block, _abc.Mapping)) or block.keys() != _KEYS[group]:
        _exact_keys(block, [c.name for c in SCHEMA[group]], f"{group} block")
    arrays: list[np.ndarray] = []
    rows = -1
    for name, width in _LAYOUT[group]:
        a = block[name]
        if type(a) is not np.ndarray or a.dtype is not _F8 or not a.flags.c_contiguous:
            try:
                a = np.ascontiguousarray(a, dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{group}[{name!r}] is not a float array: {_one_line(exc)}") from None
        shape = a.shape
        if (len(shape) != 1) if width is None else (len(shape) != 2 or shape[1] != width):
            want = "(n,)" if width is None else f"(n, {width})"
            raise ValueError(f"{group}[{name!r}] has shape {shape}, expected {want}")
        if rows < 0:
            rows = shape[0]
        elif shape[0] != rows:
            raise ValueError(f"{group} block rows differ: {name!r} has {shape[0]}, others {rows}")
        arrays.append(a)
    return arrays, max(rows, 0)


def _check_blocks(truth, imu, pilot) -> dict[str, tuple[list[np.ndarray], int]]:
    """Validate the blocks of one ``append`` (all of them before anything is written); drop empty ones."""
    out = {}
    for group, block in (("truth", truth), ("imu", imu), ("pilot", pilot)):
        checked = _check_block(group, block)
        if checked is not None and checked[1]:
            out[group] = checked
    return out


def _check_event(time_s, kind, detail) -> tuple[float, str, str]:
    t = float(_convert(time_s, float, "time_s"))
    return t, _convert(kind, str, "kind"), _convert(detail, str, "detail")


# --------------------------------------------------------------------------------------------
# Layout
# --------------------------------------------------------------------------------------------


def _create_datasets(f: h5py.File) -> dict[str, dict[str, h5py.Dataset]]:
    """Create every group and empty dataset of the schema, with their attributes."""
    out: dict[str, dict[str, h5py.Dataset]] = {}
    for group, cols in SCHEMA.items():
        g = f.require_group(group)
        out[group] = {}
        for c in cols:
            tail = () if c.width is None else (c.width,)
            rows = EVENT_CHUNK_ROWS if group == "events" else CHUNK_ROWS
            if c.kind == "str":
                ds = g.create_dataset(c.name, shape=(0,), maxshape=(None,), dtype=_STR, chunks=(rows,), **_COMPRESSION)
            else:
                ds = g.create_dataset(
                    c.name, shape=(0,) + tail, maxshape=(None,) + tail, dtype="f8",
                    chunks=(rows,) + tail, fillvalue=np.nan, **(_COMPRESSION if c.compress else {}),
                )
            ds.attrs["unit"] = c.unit
            ds.attrs["frame"] = c.frame
            if c.width is not None:
                ds.attrs["columns"] = c.columns
            ds.attrs["description"] = c.description
            out[group][c.name] = ds
    f.require_group("initial")
    f.require_group("seeds")
    return out


def _write_attrs(f: h5py.File, header: dict) -> None:
    for where, attrs in header.items():
        obj = f if where == "/" else f[where]
        for k, v in attrs.items():
            obj.attrs[k] = v


def _part_path(path: pathlib.Path) -> pathlib.Path:
    return path.with_name(path.name + ".part")


def _fsync(path: pathlib.Path) -> None:
    """Push a file (and its directory entry) to the disk; best effort."""
    try:
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


# --------------------------------------------------------------------------------------------
# Writer lock and final rename
# --------------------------------------------------------------------------------------------


def _lock_path(path: pathlib.Path) -> pathlib.Path:
    """The lock file of a flight being written to ``path``: ``path.lock`` (``FILE.h5.lock``)."""
    return path.with_name(path.name + ".lock")


def _lock_of_part(part: pathlib.Path) -> pathlib.Path | None:
    """The lock file of the writer of ``part`` (``FILE.h5.part`` -> ``FILE.h5.lock``); None
    for a file without the ``.part`` suffix."""
    if not part.name.endswith(".part") or len(part.name) == len(".part"):
        return None
    return _lock_path(part.with_name(part.name[: -len(".part")]))


def _same_file(fd: int, path: pathlib.Path) -> bool:
    """Is ``path`` still the file open as ``fd`` (not deleted or replaced meanwhile)?"""
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _lock_holder(fd: int) -> str:
    """`` (process N)`` from the pid the lock's holder wrote in it, or ``""``."""
    try:
        pid = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return ""
    return f" (process {pid})" if pid.isdigit() else ""


def _still_written(part: pathlib.Path, holder: str, fix: str) -> FlightFileError:
    return FlightFileError(f"{part}: a flight is still being written to it{holder}; {fix}")


class _WriteLock:
    """The lock a flight holds on its output path for as long as it is being written.

    An exclusive ``flock`` on ``FILE.h5.lock`` beside the ``.part``, taken by the process that
    creates the writer, before the ``.part`` exists. A :class:`BackgroundFlightWriter` hands
    the same open file to its child, so the lock lasts while either process lives: a second
    writer to the same path and :func:`recover` of its ``.part`` see it and refuse. The kernel
    drops the lock when both are gone, however they end (SIGKILL included); the file itself
    is deleted at :meth:`release`, and one left by a killed run is only a name (no lock).

    Parameters
    ----------
    path : pathlib.Path
        The flight's final path.
    fd : int, optional
        An open descriptor of the lock file that already holds the lock (in the child).
    """

    def __init__(self, path: pathlib.Path, fd: int | None = None):
        self.path = _lock_path(path)
        self.fd = -1
        if fd is not None:
            self.fd = fd
            return
        part = _part_path(path)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise FlightFileError(f"{path.parent}: cannot create the directory ({_h5err(exc)}); "
                                  f"choose another output path") from None
        for _ in range(100):  # another writer may delete the file between our open and flock
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                raise FlightFileError(f"{self.path}: cannot create the lock file ({_h5err(exc)}); "
                                      f"check the output path and its permissions") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                holder = _lock_holder(fd)
                os.close(fd)
                if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES):
                    raise _still_written(part, holder, "wait for that run to end, or choose another output path "
                                                       "with -o") from None
                return  # no locks on this file system: write unlocked
            if _same_file(fd, self.path):
                break
            os.close(fd)
        else:
            return
        self.fd = fd
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        except OSError:
            pass

    def release(self) -> None:
        """Delete the lock file (if it is still ours) and close it: the lock goes once every
        process sharing it has closed it (idempotent)."""
        if self.fd < 0:
            return
        if _same_file(self.fd, self.path):
            try:
                self.path.unlink()
            except OSError:
                pass
        try:
            os.close(self.fd)
        except OSError:
            pass
        self.fd = -1


def _check_not_written(part: pathlib.Path, fix: str, remove_stale: bool = False) -> None:
    """Raise :class:`FlightFileError` if a writer holds the lock of ``part``; with
    ``remove_stale``, delete a lock file nobody holds (left by a killed run)."""
    lock = _lock_of_part(part)
    if lock is None:
        return
    try:
        fd = os.open(lock, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return  # no lock file: no writer (every writer creates it before its .part)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.EACCES):
                raise _still_written(part, _lock_holder(fd), fix) from None
            return
        if remove_stale and _same_file(fd, lock):
            try:
                lock.unlink()
            except OSError:
                pass
    finally:
        os.close(fd)


def _numbered_path(path: pathlib.Path, n: int) -> pathlib.Path:
    """``FILE-n.h5`` beside ``FILE.h5``."""
    return path.with_name(f"{path.stem}-{n}{path.suffix}")


def _publish(part: pathlib.Path, path: pathlib.Path, overwrite: bool) -> pathlib.Path:
    """Give the finished ``part`` its final name; return that name.

    With ``overwrite``, one atomic ``os.replace``. Otherwise never replaces a file: a hard
    link to ``path`` (which fails if anything appeared there since the run started), then the
    ``.part`` is unlinked; if ``path`` is taken, the flight gets the first free
    ``FILE-2.h5``, ``FILE-3.h5``... instead. On a file system without hard links: a check,
    then ``os.replace`` (not atomic against another process creating the name meanwhile).
    """
    if overwrite:
        os.replace(part, path)
        return path
    target, n = path, 2
    while True:
        try:
            os.link(part, target)
        except FileExistsError:
            pass
        except OSError:
            if not os.path.lexists(target):
                os.replace(part, target)
                return target
        else:
            os.unlink(part)
            return target
        if n > 10_000:
            raise FileExistsError(errno.EEXIST, f"{path} and {n - 2} numbered names beside it exist")
        target, n = _numbered_path(path, n), n + 1


def _superblock_eof(p: pathlib.Path) -> tuple[int, int] | None:
    """``(physical size, end of file the HDF5 superblock records)`` of ``p``, or None if no
    superblock is found (not HDF5: HDF5's own open says so)."""
    try:
        with open(p, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            at = 0
            while at + 64 <= size:  # the superblock is at 0, 512, 1024, 2048... (after a user block)
                f.seek(at)
                head = f.read(128)
                if head[:8] == b"\x89HDF\r\n\x1a\n":
                    version = head[8]
                    if version >= 2:  # signature, version, offset and length sizes, flags, then addresses
                        off, pos = head[9], 12
                    elif version in (0, 1):
                        off, pos = head[13], 24 + (4 if version == 1 else 0)
                    else:
                        return None
                    if off not in (2, 4, 8) or len(head) < pos + 3 * off:
                        return None
                    # base address, then (v2+) the extension's or (v0/1) the free space's, then the end of file
                    # (HDF5 compares it with the file's size as it is, user block included)
                    eof = int.from_bytes(head[pos + 2 * off:pos + 3 * off], "little")
                    return size, eof
                at = 512 if at == 0 else 2 * at
    except OSError:
        return None
    return None


def _check_size(p: pathlib.Path) -> None:
    """Refuse a file shorter than its HDF5 superblock says, before HDF5 opens it: HDF5 refuses
    it in a plain open, but in a SWMR read (what :func:`recover` uses) it skips that check and
    then retries its reads past the end for ever."""
    got = _superblock_eof(p)
    if got is not None and got[0] < got[1]:
        size, eof = got
        what = "copy it again from its source, with its journal segments" if p.name.endswith(".part") else \
            "copy the file again from its source"
        raise FlightFileError(f"{p}: is truncated ({size} bytes, its HDF5 header says {eof}); {what}")


# --------------------------------------------------------------------------------------------
# Journal
# --------------------------------------------------------------------------------------------

#: Groups whose rows go through the journal and the chunk buffers.
_ROW_GROUPS = ("truth", "imu", "pilot")
#: Scratch group of a ``.part`` written by flightnav before the journal existed (rows of each
#: group's unfinished chunk, framed by their row index); :func:`recover` still reads it.
_TAIL = "_tail"
#: Group of a ``.part`` naming its journal (attribute ``id``); deleted at close.
_JOURNAL = "_journal"

#: Bytes after which a journal segment is closed and the next one started. Segments whose
#: rows are all in flushed chunks are deleted, so a flight keeps about two on disk.
SEGMENT_BYTES = 8 << 20
#: Most rows in one journal record (longer appends are split).
RECORD_ROWS = 4096
#: Version of the journal's record layout (in every segment's head record).
JOURNAL_VERSION = 1

_RH = struct.Struct("<4sB3xQIIQI")  # magic, kind, start, rows, width, payload bytes, payload crc32
_U32 = struct.Struct("<I")
_REC = _RH.size + _U32.size        # 40 bytes: the header above and the crc32 of its 36 bytes
_MAGIC = b"FNJR"
_K_HEAD, _K_EVENT, _K_END = 8, 9, 10  # kinds 0, 1, 2: rows of _ROW_GROUPS[kind]
_EVENT = struct.Struct("<dII")      # event payload: time_s, len(kind), len(detail), then the UTF-8 texts
_GROUP_ID = {g: i for i, g in enumerate(_ROW_GROUPS)}
#: Float64 values per row of each row group (all its datasets' columns).
_WIDTH = {g: sum(c.width or 1 for c in SCHEMA[g]) for g in _ROW_GROUPS}
#: Per row group and dataset: (columns before it, width or None) within a record's payload.
_SPLIT: dict[str, tuple[tuple[int, int | None], ...]] = {}
for _g in _ROW_GROUPS:
    _p, _cols = 0, []
    for _c in SCHEMA[_g]:
        _cols.append((_p, _c.width))
        _p += _c.width or 1
    _SPLIT[_g] = tuple(_cols)
del _g, _p, _cols, _c


def _header(kind: int, start: int, rows: int, width: int, nbytes: int, crc: int) -> bytes:
    """Header of one journal record (40 bytes, its own crc32 last)."""
    h = _RH.pack(_MAGIC, kind, start, rows, width, nbytes, crc)
    return h + _U32.pack(zlib.crc32(h))


def _parse_header(buf, pos: int) -> tuple[int, int, int, int, int, int] | None:
    """``(kind, start, rows, width, nbytes, crc)`` of the record header at ``buf[pos:]``, or
    None when it is not a whole, intact, plausible header."""
    if len(buf) - pos < _REC:
        return None
    magic, kind, start, rows, width, nbytes, crc = _RH.unpack_from(buf, pos)
    if magic != _MAGIC or _U32.unpack_from(buf, pos + _RH.size)[0] != zlib.crc32(memoryview(buf)[pos:pos + _RH.size]):
        return None
    if kind < len(_ROW_GROUPS):
        if width != _WIDTH[_ROW_GROUPS[kind]] or nbytes != 8 * rows * width:
            return None
    elif kind == _K_EVENT:
        if nbytes < _EVENT.size:
            return None
    elif kind == _K_HEAD:
        if nbytes != 16:
            return None
    elif kind != _K_END or nbytes:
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


def _journal_path(part: pathlib.Path, seq: int) -> pathlib.Path:
    """Segment ``seq`` of the journal of ``part``: ``PART.journal.000000``, ``...000001``..."""
    return part.with_name(f"{part.name}.journal.{seq:06d}")


def _journal_segments(part: pathlib.Path) -> list[tuple[int, pathlib.Path]]:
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


def _delete_journal(part: pathlib.Path) -> None:
    for _, p in _journal_segments(part):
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


class _JournalWriter:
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
        self.broken = (f"{_journal_path(self.part, self.seq)}: {what} failed ({_h5err(exc)}); check free disk space, "
                       f"then run `flightnav recover {self.part}`")
        return FlightFileError(self.broken)

    def _create(self, seq: int) -> int:
        path = _journal_path(self.part, seq)
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise self._fail("creating the journal", exc) from None
        try:
            _write_all(fd, [_header(_K_HEAD, seq, 0, JOURNAL_VERSION, 16, zlib.crc32(self.run_id)), self.run_id], _REC + 16)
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
            _write_all(fd, [_header(_K_END, old + 1, 0, 0, 0, 0)], _REC)
        except OSError as exc:
            os.close(new)
            raise self._fail("writing the journal", exc) from None
        os.close(fd)
        self.fd, self.seq, self.off = new, old + 1, _REC + 16
        return old

    def rows(self, blocks: dict[str, tuple[list[np.ndarray], int]], starts: Mapping[str, int]) -> int | None:
        """Append the rows of one ``append`` call.

        Parameters
        ----------
        blocks : dict
            Group -> (arrays in schema order, rows), as from :func:`_check_blocks`.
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
                    bufs.append(_header(kind, start + lo, hi - lo, width, nbytes, crc))
                    bufs.extend(parts)
                    total += _REC + nbytes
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
            _write_all(self.fd, [_header(_K_EVENT, index, 0, 0, len(payload), zlib.crc32(payload)), payload],
                       _REC + len(payload))
        except OSError as exc:
            raise self._fail("writing the journal", exc) from None
        self.off += _REC + len(payload)
        return closed

    def close(self) -> None:
        """Close the segment being written (idempotent); the segments stay."""
        if self.fd >= 0:
            try:
                os.close(self.fd)
            except OSError:
                pass
            self.fd = -1


class _JournalReader:
    """The reading side of the journal, in the background writer's child: apply each whole
    record to a :class:`_Store`, in order, as the parent writes them.

    A record is taken when all of its bytes are there and either the parent vouched for it
    (``upto``), or the next record's header follows it intact, or its payload's crc32
    matches. A record failing all three is being written (or, once the parent is dead, was
    cut by its death), so reading stops before it.
    """

    READ_BYTES = 1 << 20

    def __init__(self, part: pathlib.Path, run_id: bytes, store: "_Store"):
        self.part = part
        self.run_id = run_id
        self.store = store
        self.seq = 0
        self.off = 0
        self.fd = -1
        self.buf = bytearray(self.READ_BYTES)

    def _corrupt(self, what: str) -> FlightFileError:
        return FlightFileError(f"{_journal_path(self.part, self.seq)}: {what} at byte {self.off}; "
                               f"run `flightnav recover {self.part}`")

    def pump(self, upto: tuple[int, int] | None = None) -> bool:
        """Apply every complete record; return True if there was any.

        Parameters
        ----------
        upto : (int, int), optional
            The parent's :attr:`_JournalWriter.position`: everything before it is whole and
            must be applied (``FlightFileError`` if it cannot be).
        """
        progressed = False
        while True:
            if self.fd < 0:
                try:
                    self.fd = os.open(_journal_path(self.part, self.seq), os.O_RDONLY | os.O_CLOEXEC)
                except FileNotFoundError:
                    if upto is not None and (self.seq, self.off) < upto:
                        raise self._corrupt("journal segment missing") from None
                    return progressed
                self.off = 0
            n = _read_into(self.fd, self.buf, self.off)
            buf = self.buf
            view = memoryview(buf)[:n]
            pos, kind, grow = 0, -1, 0
            h = _parse_header(view, 0)
            while h is not None:
                kind, start, rows, width, nbytes, crc = h
                end = pos + _REC + nbytes
                if end > n:
                    if pos == 0 and end > len(buf):
                        grow = end
                    kind = -1
                    break
                h = _parse_header(view, end)  # the next record's, needed next round anyway
                if h is None and not (upto is not None and (self.seq < upto[0] or self.off + end <= upto[1])
                                      or zlib.crc32(view[pos + _REC:end]) == crc):
                    kind = -1
                    break
                self._apply(kind, start, rows, view[pos + _REC:end], self.off + pos)
                pos = end
                if kind == _K_END:
                    break
            else:
                kind = -1
            del view
            self.off += pos
            progressed = progressed or pos > 0
            if kind == _K_END:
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
        if (kind == _K_HEAD) != (at == 0):
            raise self._corrupt("journal segment without its head record")
        if kind < len(_ROW_GROUPS):
            group = _ROW_GROUPS[kind]
            self.store.add_rows(group, start, _split(group, payload, rows), rows)
        elif kind == _K_EVENT:
            t, lk, ld = _EVENT.unpack_from(payload)
            text = bytes(payload[_EVENT.size:])
            self.store.add_event(start, t, text[:lk].decode("utf-8"), text[lk:lk + ld].decode("utf-8"))
        elif kind == _K_END:
            self.store.segment_closed(self.seq)
        elif kind == _K_HEAD:
            if start != self.seq or bytes(payload) != self.run_id:
                raise self._corrupt("journal segment of another run")

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


# --------------------------------------------------------------------------------------------
# Writer
# --------------------------------------------------------------------------------------------


def _create_part(part: pathlib.Path) -> h5py.File:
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
    """A whole float64 chunk as the ``shuffle`` then ``gzip`` filters of :data:`_COMPRESSION`
    store it: bytes transposed by element (byte 0 of every value, then byte 1, ...), then
    deflated at level 1 in zlib format (what HDF5's deflate filter writes)."""
    shuffled = np.frombuffer(chunk, dtype=np.uint8).reshape(-1, chunk.itemsize).T.tobytes()
    return zlib.compress(shuffled, _COMPRESSION["compression_opts"])


class _Store:
    """The HDF5 side of a ``.part``: chunk buffers, whole-chunk writes, events, flushes, and
    the deletion of the journal segments that a flush made redundant.

    Rows come in order (from :class:`FlightWriter` or, in the background writer's child,
    from :class:`_JournalReader`) and wait in one chunk buffer per group until a whole chunk
    can be written: every compressed chunk is written once. :meth:`flush` makes the written
    chunks and events durable with one whole-file HDF5 flush; a closed journal segment is
    deleted once every row and event it holds is durable in the datasets.

    Parameters
    ----------
    path : pathlib.Path
        Final name of the flight file; the store writes ``path.part``.
    header : dict
        Attributes to write, from :func:`_check_header`.
    run_id : bytes
        Identifier of the run's journal, stored as ``/_journal`` attribute ``id``.
    overwrite : bool
        At close, replace a file that has the final name (else the flight takes another
        name, see :func:`_publish`).
    """

    def __init__(self, path, header: dict, run_id: bytes, overwrite: bool = False):
        self.path = pathlib.Path(path)
        self.part_path = part = _part_path(self.path)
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
            raise FlightFileError(f"{part.parent}: cannot create the directory ({_h5err(exc)}); choose another output path") from None
        _delete_journal(part)  # segments whose .part is gone: nothing can use them
        self.chunk = CHUNK_ROWS
        try:
            self.f = _create_part(part)
            self.ds = _create_datasets(self.f)
            g = self.f.require_group(_JOURNAL)
            g.attrs["id"] = run_id.hex()
            g.attrs["description"] = (
                f"the rows and events of this unfinished .part not yet durable in its datasets are in the journal "
                f"{part.name}.journal.NNNNNN beside it, whose segments carry this id; removed at close")
            _write_attrs(self.f, header)
            self.f.swmr_mode = True
        except OSError as exc:
            if self.f is not None:
                try:
                    self.f.close()
                except Exception:
                    pass
            self.f = None
            raise FlightFileError(f"{part}: cannot create the flight file ({_h5err(exc)}); check the path, permissions and free disk space") from None
        self.cols = {g: [self.ds[g][c.name] for c in SCHEMA[g]] for g in _ROW_GROUPS}
        self.compress = {g: [c.compress for c in SCHEMA[g]] for g in _ROW_GROUPS}
        self.main = {g: 0 for g in _ROW_GROUPS}         # rows in written chunks
        self.buf = {g: [np.empty((self.chunk,) + (() if c.width is None else (c.width,))) for c in SCHEMA[g]]
                    for g in _ROW_GROUPS}
        self.nbuf = {g: 0 for g in _ROW_GROUPS}         # rows waiting in the chunk buffer
        self.events = 0
        self.durable = {g: 0 for g in _ROW_GROUPS}      # rows as of the last HDF5 flush
        self.durable_events = 0
        self.dirty = False                              # chunks or events written since then
        self.segments: collections.deque = collections.deque()  # closed: (seq, rows, events)
        self.last_truth_time: float | None = None
        self.failed = False                             # then the journal is never deleted

    def count(self, group: str) -> int:
        """Rows of ``group`` received so far."""
        return self.main[group] + self.nbuf[group]

    def _failed(self, what: str, exc: BaseException) -> FlightFileError:
        self.failed = True
        return FlightFileError(
            f"{self.part_path}: {what} failed ({_h5err(exc)}); check free disk space, "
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
                for b, a in zip(buf, arrays):
                    b[k:k + n] = a
            else:
                for b, a in zip(buf, arrays):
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
            for ds, b, compress in zip(self.cols[group], self.buf[group], self.compress[group]):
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
        self.segments.append((seq, {g: self.count(g) for g in _ROW_GROUPS}, self.events))

    def reclaimable(self) -> bool:
        """Would a flush now let the oldest closed segment go?"""
        if not self.segments:
            return False
        _, rows, events = self.segments[0]
        return self.events >= events and all(self.main[g] >= rows[g] for g in _ROW_GROUPS)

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
        while self.segments:
            seq, rows, events = self.segments[0]
            if self.durable_events < events or any(self.durable[g] < rows[g] for g in _ROW_GROUPS):
                break
            try:
                _journal_path(self.part_path, seq).unlink()
            except FileNotFoundError:
                pass
            except OSError as exc:
                raise self._failed("deleting a journal segment", exc) from None
            self.segments.popleft()

    def _finish(self) -> None:
        """Write the last, partial chunks (still in SWMR mode), flush and close the file."""
        for group in _ROW_GROUPS:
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
                if _JOURNAL in g:
                    del g[_JOURNAL]
                for k, v in final.items():
                    g.attrs[k] = v
            _fsync(part)
            _delete_journal(part)  # the .part is whole: recover would take it as it is
            return _publish(part, self.path, self.overwrite)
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
        _delete_journal(self.part_path)

    def abort(self, keep_journal: bool = False) -> None:
        """Close without finishing: the buffered rows go to the datasets, so the ``.part``
        alone holds everything, then the journal is deleted. With ``keep_journal`` (after a
        failure, or when rows may still come), or if writing fails, the journal stays."""
        if self.f is None:
            return
        if not (keep_journal or self.failed):
            try:
                self._finish()
                _delete_journal(self.part_path)
                return
            except Exception:
                pass
        f, self.f = self.f, None
        if f is not None:
            try:
                f.close()
            except Exception:
                pass


def _final_attrs(end_reason, end_detail, duration_s, samples: int, last_truth_time: float | None) -> dict:
    """The attributes :meth:`FlightWriter.close` writes last (validated)."""
    reason = _one_line(_convert(end_reason, str, "end_reason"))
    if not reason:
        raise ValueError("end_reason must not be empty")
    detail = _one_line(_convert(end_detail, str, "end_detail"))
    if duration_s is None:
        duration_s = last_truth_time if last_truth_time is not None else 0.0
    return {
        "complete": np.int64(1),
        "end_reason": reason,
        "end_detail": detail,
        "duration_s": _convert(duration_s, float, "duration_s"),
        "samples": np.int64(samples),
    }


class _WriterContext:
    """``with`` support shared by both writers: an exception aborts (keeps the ``.part``),
    a normal exit closes a writer that was not closed yet."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._closed:
            return
        if exc_type is not None:
            self.abort()
        else:
            self.close("unspecified", "the writer left its with-block without close()")


class FlightWriter(_WriterContext):
    """Write one flight to ``path`` through a temporary ``path.part`` and its journal.

    Parameters
    ----------
    path : str or os.PathLike
        Final file name (conventionally ``*.h5``). Its parent directories are created. A file
        of that name is replaced at :meth:`close` only with ``overwrite``; otherwise the
        flight is saved as ``FILE-2.h5`` (the first free number) and :meth:`close` returns
        that name.
    meta : dict
        Root attributes: ``jsbsim_version``, ``aircraft``, ``sim_rate_hz``, ``imu_rate_hz``,
        ``pilot_rate_hz``, ``scenario_name``, ``scenario_toml`` (full text), ``seed`` (int), and
        optionally ``flightnav_version`` (default: the installed version) and
        ``created_utc`` (ISO 8601; default: now).
    initial : dict
        ``lat_rad, lon_rad, alt_m, heading_rad, airspeed_m_s, pitch_rad, roll_rad, on_ground``.
    seeds : dict
        Name of each random stream -> its int seed, e.g. ``{"pilot": 123, "imu": 456}``.
    imu_attrs : dict
        ``method`` and ``pairing`` (str) of the IMU synthesis, stored on ``/imu``.
    pilot_source : str
        Where the controls came from (e.g. "autopilot", "joystick"), stored on ``/pilot``.
    overwrite : bool
        Replace a file named ``path`` at :meth:`close` (default False: never replace one).

    Raises
    ------
    ValueError
        A key of the dicts is missing, unknown or of the wrong type.
    FlightFileError
        Another writer is writing to ``path`` (it holds ``path.lock``), the ``.part`` already
        exists (an unrecovered killed run), ``path`` is a directory, or the file cannot be
        created.

    Notes
    -----
    :meth:`append` first writes the rows, as they are, to the journal
    ``path.part.journal.NNNNNN`` (one ``writev`` and a crc32 per record: about 60 µs of CPU
    per second of flight, checks included), which makes them survive a SIGKILL of the
    process at once. They then wait in memory until a
    whole chunk (:data:`CHUNK_ROWS` rows) can be written to the datasets: every compressed
    chunk is written once (HDF5 allocates a rewritten compressed chunk anew and does not
    reuse the old space, which made a file flushed every 200 rows 11 times larger).
    :meth:`flush` makes the written chunks durable with one HDF5 flush and deletes the
    journal segments then redundant; :meth:`close` writes the last partial chunks, deletes
    the journal and renames the ``.part``. Nothing is fsync'ed before :meth:`close`, so a
    power loss is not covered. :func:`recover` makes a finished file of a killed run's
    ``.part`` and journal. The writer holds the lock ``path.lock`` (:class:`_WriteLock`)
    from its start to :meth:`close` or :meth:`abort`. Not thread-safe.
    """

    def __init__(self, path, meta: dict, initial: dict, seeds: dict, imu_attrs: dict, pilot_source: str,
                 *, overwrite: bool = False):
        self.path = pathlib.Path(path)
        self.part_path = _part_path(self.path)
        self._closed = True
        self._store: _Store | None = None
        self._journal: _JournalWriter | None = None
        self._lock: _WriteLock | None = None
        header = _check_header(meta, initial, seeds, imu_attrs, pilot_source)
        run_id = os.urandom(16)
        self._lock = _WriteLock(self.path)
        try:
            self._store = _Store(self.path, header, run_id, overwrite)
        except FlightFileError:
            self._lock.release()
            raise
        try:
            self._journal = _JournalWriter(self.part_path, run_id)
        except FlightFileError:
            self._store.discard()
            self._lock.release()
            raise
        self._closed = False

    # -- properties ---------------------------------------------------------------------------
    @property
    def rows(self) -> dict[str, int]:
        """Rows appended so far per group (``truth``, ``imu``, ``pilot``, ``events``)."""
        out = {g: self._store.count(g) for g in _ROW_GROUPS}
        out["events"] = self._store.events
        return out

    @property
    def closed(self) -> bool:
        """True after :meth:`close` or :meth:`abort`."""
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"flight writer for {self.path} is closed")

    # -- writing ------------------------------------------------------------------------------
    def append(self, truth: dict | None = None, imu: dict | None = None, pilot: dict | None = None) -> None:
        """Append one block of rows to any of the ``truth``, ``imu`` and ``pilot`` groups.

        The rows survive a SIGKILL of the process as soon as this returns.

        Parameters
        ----------
        truth, imu, pilot : dict of array_like, optional
            Arrays keyed by dataset name within the group (every name of :data:`SCHEMA`
            ``[group]``), all with the same number of rows, e.g. ``truth={"time_s": (n,),
            "lat_rad": (n,), ..., "v_n": (n, 3), "q_nb": (n, 4), ...}``.

        Raises
        ------
        ValueError
            A key is missing or unknown, a shape is wrong, or row counts differ (nothing is
            written then).
        FlightFileError
            The file could not be written.
        """
        self._check_open()
        blocks = _check_blocks(truth, imu, pilot)
        if not blocks:
            return
        store = self._store
        starts = {g: store.count(g) for g in blocks}
        closed = self._journal.rows(blocks, starts)
        if closed is not None:
            store.segment_closed(closed)
        for group, (arrays, n) in blocks.items():
            store.add_rows(group, starts[group], arrays, n)
        if store.dirty and store.reclaimable():
            store.flush()  # keeps the journal short even if the caller never flushes

    def add_event(self, time_s: float, kind: str, detail: str = "") -> None:
        """Record an event (e.g. ``kind="ground impact"``) at simulation time ``time_s`` [s]."""
        self._check_open()
        t, kind, detail = _check_event(time_s, kind, detail)
        closed = self._journal.event(self._store.events, t, kind, detail)
        if closed is not None:
            self._store.segment_closed(closed)
        self._store.add_event(self._store.events, t, kind, detail)

    def flush(self, wait: bool = True) -> None:
        """Make the whole chunks written so far durable in the datasets.

        Rows and events survive a SIGKILL as soon as they are appended (through the
        journal); a flush only moves that duty from the journal to the datasets, with one
        HDF5 flush when chunks or events were written since the last one, and deletes the
        journal segments then redundant.

        Parameters
        ----------
        wait : bool
            Accepted for API compatibility with :class:`BackgroundFlightWriter`; this writer
            always flushes before returning.
        """
        self._check_open()
        self._store.flush()

    def close(self, end_reason: str, end_detail: str = "", duration_s: float | None = None) -> pathlib.Path:
        """Finish the file: write the final attributes and rename ``.part`` to the final name.

        Parameters
        ----------
        end_reason : str
            Short reason the flight ended, e.g. "duration", "ground impact", "quit".
        end_detail : str
            One line of detail (newlines are collapsed to spaces).
        duration_s : float, optional
            Flight duration [s]; default the time of the last truth sample (0 without any).

        Returns
        -------
        pathlib.Path
            The final path: ``path``, or ``FILE-N.h5`` if a file appeared at ``path`` while
            flying and ``overwrite`` was not given. The rename is atomic: the final name never
            names a half file.
        """
        self._check_open()
        store = self._store
        final = _final_attrs(end_reason, end_detail, duration_s, store.count("truth"), store.last_truth_time)
        self._closed = True
        self._journal.close()
        try:
            return store.close(final)
        finally:
            self._lock.release()

    def abort(self) -> None:
        """Close the file without finishing it: the ``.part`` stays, readable by :func:`recover`."""
        if self._closed:
            return
        self._closed = True
        if self._journal is not None:
            self._journal.close()
        try:
            if self._store is not None:
                self._store.abort(keep_journal=self._journal is None)
        finally:
            if self._lock is not None:
                self._lock.release()

    def __del__(self):
        try:
            self.abort()
        except Exception:
            pass


# --------------------------------------------------------------------------------------------
# Background writer
# --------------------------------------------------------------------------------------------

#: How often the child looks for new journal records while rows come in; idle, it backs
#: off to :data:`_POLL_MAX_S`.
_POLL_S = 0.1
_POLL_MAX_S = 1.0

_live_writers: "weakref.WeakSet[BackgroundFlightWriter]" = weakref.WeakSet()
_atexit_registered = False
_atexit_lock = threading.Lock()


def _close_live_writers() -> None:
    """atexit: hang up on the children of unclosed background writers and wait for them.

    Each child then closes its ``.part`` (readable by :func:`recover`) before this process
    ends; without the wait it would do so anyway, only later.
    """
    for w in list(_live_writers):
        w._hang_up(timeout=60.0)


def _child_entry(fd: int) -> None:
    """Entry point of the background writer process (``python -c``): serve the pipe ``fd``."""
    from multiprocessing.connection import Connection

    conn = Connection(fd)
    try:
        args = conn.recv()
    except (EOFError, OSError):
        return
    _child_main(conn, *args)


def _child_main(conn, path, meta, initial, seeds, imu_attrs, pilot_source, run_id_hex, overwrite=False,
                lock_fd=-1) -> None:
    """Body of the background writer process: own the ``.part``, follow the parent's journal.

    The rows and events come through the journal, which the parent writes; the pipe only
    carries the start, ``("sync", position)``, ``("close", reason, detail, duration,
    position)`` and ``("abort", position)``. Replies ``("ok", payload)`` to them and sends
    ``("error", message)`` once when something fails. On EOF (the parent died or hung up
    without close), takes the journal's remaining whole records, writes them to the
    ``.part``, closes it so that it stays readable, and exits.

    SIGINT and SIGTERM are ignored: Ctrl-C, ``timeout``, systemd, Slurm and ``docker stop``
    signal the whole process group, and the parent decides when the flight ends (it closes
    the file, or dies and so hangs up). ``lock_fd`` is the parent's :class:`_WriteLock`,
    shared: the lock lasts while this process lives, and is released when it exits.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    lock = _WriteLock(pathlib.Path(path), fd=lock_fd) if lock_fd >= 0 else None
    try:
        store = _Store(path, _check_header(meta, initial, seeds, imu_attrs, pilot_source), bytes.fromhex(run_id_hex),
                       overwrite)
    except Exception as exc:
        conn.send(("error", _one_line(exc)))
        conn.close()
        if lock is not None:
            lock.release()
        return
    conn.send(("ok", None))
    reader = _JournalReader(store.part_path, bytes.fromhex(run_id_hex), store)
    error: str | None = None
    poller = select.poll()  # reused: Connection.poll(0) builds a selector per call
    poller.register(conn.fileno(), select.POLLIN)
    wait_s = _POLL_S

    def fail(exc: BaseException) -> str:
        msg = str(exc) if isinstance(exc, FlightFileError) else (
            f"{store.part_path}: background writer failed ({type(exc).__name__}: {_h5err(exc)}); "
            f"run `flightnav recover {store.part_path}`")
        store.abort(keep_journal=True)  # the parent goes on journaling until it learns of it
        return _one_line(msg)

    try:
        while True:
            if not poller.poll(int(wait_s * 1000)):
                if error is None:
                    try:
                        got = reader.pump()
                        store.flush()
                    except Exception as exc:
                        error = fail(exc)
                        conn.send(("error", error))
                        continue
                    wait_s = _POLL_S if got else min(_POLL_MAX_S, 2 * wait_s)
                continue
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                if error is None:
                    try:
                        reader.pump()  # the parent is gone: a record it did not finish is left out
                        store.abort()
                    except Exception:
                        store.abort(keep_journal=True)
                return
            op = msg[0]
            if error is not None:
                if op in ("close", "abort", "sync"):
                    conn.send(("error", error))
                    if op != "sync":
                        return
                continue
            try:
                if op == "sync":
                    reader.pump(msg[1])
                    store.flush()
                    conn.send(("ok", None))
                elif op == "close":
                    reason, detail, duration_s, upto = msg[1:]
                    reader.pump(upto)
                    final = _final_attrs(reason, detail, duration_s, store.count("truth"), store.last_truth_time)
                    conn.send(("ok", str(store.close(final))))
                    return
                elif op == "abort":
                    reader.pump(msg[1])
                    store.abort()
                    conn.send(("ok", None))
                    return
                else:
                    raise ValueError(f"unknown request {op!r}")
            except Exception as exc:
                error = fail(exc)
                conn.send(("error", error))
                if op in ("close", "abort"):
                    return
    except (BrokenPipeError, EOFError, OSError):
        store.abort(keep_journal=True)
    finally:
        reader.close()
        try:
            conn.close()
        except Exception:
            pass
        if lock is not None:
            lock.release()


class BackgroundFlightWriter(_WriterContext):
    """:class:`FlightWriter` with the HDF5 and gzip work in a child process.

    Same parameters, methods and file content as :class:`FlightWriter`. Each call is
    validated in the calling process (``ValueError`` at the call site); :meth:`append` and
    :meth:`add_event` then write their rows to the journal themselves (one ``writev``: about
    60 µs of CPU per second of flight, checks and crc32s included), which makes them survive
    a SIGKILL of either process or of both at once. The child reads the journal as it grows,
    writes whole chunks to the
    ``.part`` and deletes the journal segments its flushes make redundant; nothing goes
    through the pipe per block.

    Parameters
    ----------
    path, meta, initial, seeds, imu_attrs, pilot_source
        As for :class:`FlightWriter`.
    start_timeout_s : float
        How long to wait for the child to start and create the file.

    Notes
    -----
    The child is ``sys.executable -c ...`` started with :mod:`subprocess`, importing only
    this module: unlike multiprocessing's "spawn" and "forkserver" it never re-imports the
    caller's ``__main__`` (which re-runs a script without an ``if __name__ == "__main__"``
    guard), and unlike "fork" it is safe with the threads of jsbsim, pygame and rerun.
    It ignores SIGINT and SIGTERM (Ctrl-C, ``timeout``, systemd and ``docker stop`` signal the
    whole process group; the caller decides when the flight ends). It shares the caller's
    lock ``path.lock``, which so lasts until both have finished with the file. If the calling
    process dies without :meth:`close` (even by SIGKILL), the
    child takes what the journal holds, writes it to the ``.part``, closes it (readable by
    :func:`recover`) and exits. An error in the child is raised as :class:`FlightFileError`
    at the next call, or at :meth:`close`. The child lags the journal by up to
    :data:`_POLL_S` (more when it is busy): that costs disk (journal segments), never memory.
    """

    def __init__(self, path, meta: dict, initial: dict, seeds: dict, imu_attrs: dict, pilot_source: str,
                 *, start_timeout_s: float = 60.0, overwrite: bool = False):
        global _atexit_registered
        from multiprocessing.connection import Connection

        self.path = pathlib.Path(path)
        self.part_path = _part_path(self.path)
        _check_header(meta, initial, seeds, imu_attrs, pilot_source)  # ValueError here, not in the child
        self._rows = {g: 0 for g in SCHEMA}
        self._closed = False
        self._error: str | None = None
        self._journal: _JournalWriter | None = None
        self._lock: _WriteLock | None = None
        run_id = os.urandom(16)
        self._lock = _WriteLock(self.path)
        ours, theirs = socket.socketpair()
        fd = theirs.fileno()
        # the signals are ignored first thing, before the imports: a group's SIGTERM may come at once
        code = (f"import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); "
                f"signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                f"from {__name__} import _child_entry; _child_entry({fd})")
        fds = (fd,) if self._lock.fd < 0 else (fd, self._lock.fd)
        try:
            self._proc = subprocess.Popen([sys.executable, "-c", code], pass_fds=fds, stdin=subprocess.DEVNULL)
        except OSError as exc:
            ours.close()
            theirs.close()
            self._lock.release()
            raise FlightFileError(f"{self.part_path}: cannot start the background writer ({_h5err(exc)}); use FlightWriter instead") from None
        theirs.close()
        self._conn = Connection(ours.detach())
        # one poll object, reused: Connection.poll(0) builds a selector per call (~30 us)
        self._poller = select.poll()
        self._poller.register(self._conn.fileno(), select.POLLIN)
        with _atexit_lock:
            if not _atexit_registered:
                atexit.register(_close_live_writers)
                _atexit_registered = True
        _live_writers.add(self)
        try:
            self._send((str(self.path), dict(meta), dict(initial), dict(seeds), dict(imu_attrs), pilot_source,
                        run_id.hex(), bool(overwrite), self._lock.fd))
            self._await("starting", timeout=start_timeout_s)
            self._journal = _JournalWriter(self.part_path, run_id)
        except FlightFileError:
            self._closed = True
            try:
                self._conn.send(("abort", (0, 0)))
            except Exception:
                pass
            self._hang_up(timeout=5.0)
            raise

    @property
    def pid(self) -> int:
        """Process id of the child that owns the file."""
        return self._proc.pid

    @property
    def rows(self) -> dict[str, int]:
        """Rows sent so far per group (``truth``, ``imu``, ``pilot``, ``events``)."""
        return dict(self._rows)

    @property
    def closed(self) -> bool:
        """True after :meth:`close` or :meth:`abort`."""
        return self._closed

    # -- plumbing -----------------------------------------------------------------------------
    def _died(self) -> FlightFileError:
        try:
            code = self._proc.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            code = None
        return FlightFileError(
            f"{self.part_path}: the background writer process died (exit code {code}); "
            f"run `flightnav recover {self.part_path}` to keep what it wrote"
        )

    def _check_child(self) -> None:
        if self._closed:
            raise ValueError(f"flight writer for {self.path} is closed")
        if self._error is None:
            try:
                while self._poller.poll(0):
                    kind, payload = self._conn.recv()
                    if kind == "error":
                        self._error = payload
            except (EOFError, OSError):
                raise self._died() from None
        if self._error is not None:
            raise FlightFileError(self._error)

    def _send(self, msg) -> None:
        try:
            self._conn.send(msg)
        except (BrokenPipeError, EOFError, OSError):
            raise self._died() from None

    def _await(self, what: str, timeout: float | None = None):
        """Wait for the child's reply to a synchronous request; return its payload."""
        deadline = None if timeout is None else time.monotonic() + timeout
        try:
            while True:
                if self._conn.poll(0.5):
                    kind, payload = self._conn.recv()
                    if kind == "ok":
                        return payload
                    self._error = payload
                    raise FlightFileError(payload)
                if self._proc.poll() is not None and not self._conn.poll(0):
                    raise self._died()
                if deadline is not None and time.monotonic() > deadline:
                    raise FlightFileError(
                        f"{self.part_path}: the background writer did not answer while {what} "
                        f"within {timeout:.0f} s; check the machine's load and retry")
        except (EOFError, OSError):
            raise self._died() from None

    def _hang_up(self, timeout: float) -> None:
        """Close our end of the pipe (the child then closes the ``.part``), reap the child, then
        release the lock (the child has let go of it by then)."""
        _live_writers.discard(self)
        if self._journal is not None:
            self._journal.close()
        try:
            self._conn.close()
        except Exception:
            pass
        try:
            self._proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()  # it ignores SIGTERM; the journal keeps what it had not written
            self._proc.wait()
        if self._lock is not None:
            self._lock.release()

    # -- API ----------------------------------------------------------------------------------
    def append(self, truth: dict | None = None, imu: dict | None = None, pilot: dict | None = None) -> None:
        """Write one block of rows to the journal; see :meth:`FlightWriter.append`."""
        self._check_child()
        blocks = _check_blocks(truth, imu, pilot)
        if not blocks:
            return
        rows = self._rows
        self._journal.rows(blocks, rows)
        for g, (_, n) in blocks.items():
            rows[g] += n

    def add_event(self, time_s: float, kind: str, detail: str = "") -> None:
        """Write an event to the journal; see :meth:`FlightWriter.add_event`."""
        self._check_child()
        t, kind, detail = _check_event(time_s, kind, detail)
        self._journal.event(self._rows["events"], t, kind, detail)
        self._rows["events"] += 1

    def flush(self, wait: bool = False) -> None:
        """Check on the child; with ``wait``, also have it bring the datasets up to date.

        Parameters
        ----------
        wait : bool
            If True, return only once the child has written everything appended so far to
            the ``.part`` and flushed it (then the datasets hold every whole chunk and every
            event). If False (default), only raise the child's error, if any: rows are
            durable as soon as :meth:`append` returns, through the journal, and the child
            writes them to the ``.part`` within about :data:`_POLL_S`.
        """
        self._check_child()
        if wait:
            self._send(("sync", self._journal.position))
            self._await("flushing", timeout=None)

    def close(self, end_reason: str, end_detail: str = "", duration_s: float | None = None) -> pathlib.Path:
        """Finish the file once the child has written everything; see :meth:`FlightWriter.close`.

        Raises
        ------
        FlightFileError
            The child failed at some point (the ``.part`` is left for :func:`recover`).
        """
        if self._closed:
            raise ValueError(f"flight writer for {self.path} is closed")
        _convert(end_reason, str, "end_reason")
        if not _one_line(end_reason):
            raise ValueError("end_reason must not be empty")
        _convert(end_detail, str, "end_detail")
        if duration_s is not None:
            duration_s = float(_convert(duration_s, float, "duration_s"))
        self._closed = True
        try:
            if self._error is not None:
                raise FlightFileError(self._error)
            if self._journal.broken:
                raise FlightFileError(self._journal.broken)
            self._journal.close()
            self._send(("close", end_reason, end_detail, duration_s, self._journal.position))
            return pathlib.Path(self._await("closing", timeout=None))
        finally:
            self._hang_up(timeout=30.0)

    def abort(self) -> None:
        """Stop without finishing: the child closes the ``.part`` (for :func:`recover`) and exits."""
        if self._closed:
            return
        self._closed = True
        try:
            self._journal.close()
            self._conn.send(("abort", self._journal.position))
            self._await("aborting", timeout=60.0)
        except Exception:
            pass
        finally:
            self._hang_up(timeout=30.0)


# --------------------------------------------------------------------------------------------
# Reader
# --------------------------------------------------------------------------------------------


def _attr_value(v: Any) -> Any:
    """HDF5 attribute -> plain Python value."""
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def _attrs(obj) -> dict[str, Any]:
    return {k: _attr_value(v) for k, v in obj.attrs.items()}


_RECOVER_HINT = "run `flightnav recover {p}` to make a finished file of it"


def _open_h5(p: pathlib.Path, *, swmr: bool = False) -> h5py.File:
    """Open ``p`` read-only, translating every failure into a one-line FlightFileError."""
    if not p.exists():
        hint = ""
        part = _part_path(p)
        if part.exists():
            hint = f"; {part} exists, the run did not finish: run `flightnav recover {part}`"
        raise FlightFileError(f"{p}: no such flight file; check the path{hint}")
    if p.is_dir():
        raise FlightFileError(f"{p}: is a directory, not a flight file; pass the .h5 file")
    _check_size(p)
    try:
        return h5py.File(p, "r", swmr=swmr) if swmr else h5py.File(p, "r")
    except OSError as exc:
        text = _h5err(exc)
        low = text.lower()
        if "signature not found" in low:
            raise FlightFileError(f"{p}: is not an HDF5 file, so not a flightnav flight file; pass a .h5 file written by flightnav") from None
        if "truncated" in low:
            raise FlightFileError(f"{p}: is truncated (shorter than its HDF5 header says); copy the file again from its source") from None
        if "already open for write" in low or "consistency flags" in low:
            raise FlightFileError(f"{p}: is an unfinished flight file, its writer was killed; " + _RECOVER_HINT.format(p=p)) from None
        if "permission denied" in low:
            raise FlightFileError(f"{p}: cannot be read (permission denied); fix its permissions") from None
        raise FlightFileError(f"{p}: cannot be opened as HDF5 ({text}); the file is corrupt, copy it again from its source") from None


def _check_format(f: h5py.File, p: pathlib.Path) -> int:
    """Check the ``format`` and ``format_version`` attributes; return the version."""
    fmt = _attr_value(f.attrs.get("format", None))
    if fmt != FORMAT:
        raise FlightFileError(
            f"{p}: is an HDF5 file but not a flightnav flight file (no format = {FORMAT!r} attribute); "
            f"pass a file written by flightnav")
    version = _attr_value(f.attrs.get("format_version", None))
    if not isinstance(version, int):
        raise FlightFileError(f"{p}: has no valid format_version attribute ({version!r}); the file is damaged, copy it again")
    if version > FORMAT_VERSION:
        raise FlightFileError(
            f"{p}: is flight file format version {version}, this flightnav reads only version {FORMAT_VERSION}; "
            f"upgrade flightnav")
    if version < 1:
        raise FlightFileError(f"{p}: has unsupported format_version {version}; the file is damaged, copy it again")
    return version


def _norm(name: str) -> str:
    return name.strip("/")


class Flight:
    """A finished flight file, open for lazy reading (use :func:`open_flight`).

    Attributes
    ----------
    path : pathlib.Path
        The file.
    attrs : dict
        Root attributes (format, versions, rates, scenario, seed, end_reason, samples...).
    initial : dict
        ``/initial`` attributes (SI units).
    seeds : dict
        ``/seeds``: stream name -> seed.
    imu_attrs : dict
        ``/imu`` attributes (``method``, ``pairing``).
    pilot_attrs : dict
        ``/pilot`` attributes (``source``).

    Notes
    -----
    Datasets are read only when asked: ``flight["truth/v_n"]`` or
    ``flight.dataset("truth/v_n")`` read a whole dataset, ``flight.read("imu/dv_b", start,
    stop)`` a slice of rows. String datasets come back as object arrays of ``str``.
    """

    def __init__(self, f: h5py.File, path: pathlib.Path):
        self._f = f
        self.path = path
        self.attrs = _attrs(f)
        self.initial = _attrs(f["initial"]) if "initial" in f else {}
        self.seeds = _attrs(f["seeds"]) if "seeds" in f else {}
        self.imu_attrs = _attrs(f["imu"])
        self.pilot_attrs = _attrs(f["pilot"])

    @property
    def names(self) -> tuple[str, ...]:
        """Dataset names of the schema, e.g. ``"truth/v_n"``."""
        return tuple(f"{g}/{c.name}" for g, cols in SCHEMA.items() for c in cols)

    def _ds(self, name: str) -> h5py.Dataset:
        if self._f is None:
            raise ValueError(f"flight file {self.path} is closed")
        key = _norm(name)
        if key not in self.names:
            raise KeyError(f"{name!r} is not a dataset of the flight file; expected one of {', '.join(self.names)}")
        return self._f[key]

    def _read(self, name: str, sel) -> np.ndarray:
        ds = self._ds(name)
        try:
            if ds.dtype.kind == "O":
                return np.asarray(ds.asstr()[sel], dtype=object)
            return ds[sel]
        except OSError as exc:
            raise FlightFileError(f"{self.path}: reading {_norm(name)} failed ({_h5err(exc)}); the file is corrupt, copy it again from its source") from None

    def dataset(self, name: str) -> np.ndarray:
        """Read a whole dataset, e.g. ``"truth/v_n"`` -> (N, 3) float64 array."""
        return self._read(name, slice(None))

    __getitem__ = dataset

    def read(self, name: str, start: int | None = None, stop: int | None = None) -> np.ndarray:
        """Read rows ``start:stop`` of a dataset (Python slice semantics)."""
        return self._read(name, slice(start, stop))

    def shape(self, name: str) -> tuple[int, ...]:
        """Shape of a dataset, without reading it."""
        return tuple(self._ds(name).shape)

    def dataset_attrs(self, name: str) -> dict[str, Any]:
        """Attributes of a dataset: ``unit``, ``frame``, ``description``, ``columns`` (2-D)."""
        return _attrs(self._ds(name))

    def columns(self, name: str) -> list[str]:
        """Column names of a 2-D dataset (``[]`` for 1-D)."""
        cols = self.dataset_attrs(name).get("columns", "")
        return cols.split(",") if cols else []

    @property
    def events(self) -> list[tuple[float, str, str]]:
        """All events as ``(time_s, kind, detail)``."""
        t = self.dataset("events/time_s")
        return list(zip(t.tolist(), self.dataset("events/kind").tolist(), self.dataset("events/detail").tolist()))

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._f is not None:
            self._f.close()
            self._f = None

    def __enter__(self) -> "Flight":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        a = self.attrs
        return (f"<Flight {self.path.name}: {a.get('aircraft')} {a.get('scenario_name')!r}, "
                f"{a.get('samples')} samples, {a.get('duration_s')} s, {a.get('end_reason')}>")


def open_flight(path) -> Flight:
    """Open a finished flight file for reading.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    Flight
        Lazy reader; use it as a context manager or call ``close()``.

    Raises
    ------
    FlightFileError
        Missing file, not HDF5, truncated or corrupt, an HDF5 file that is not a flight
        file, a newer format version, or an unfinished ``.part`` (with the recover command).
    """
    p = pathlib.Path(path)
    if p.name.endswith(".part") and p.exists() and not p.is_dir():
        _check_not_written(p, "wait for the run to end, then open the file it saves")
        raise FlightFileError(f"{p}: is an unfinished flight file (.part) left by a run that did not close; " + _RECOVER_HINT.format(p=p))
    f = _open_h5(p)
    try:
        _check_format(f, p)
        if "complete" not in f.attrs:
            raise FlightFileError(f"{p}: is an unfinished flight file (no completion record); " + _RECOVER_HINT.format(p=p))
        for g, cols in SCHEMA.items():
            for c in cols:
                if f"{g}/{c.name}" not in f:
                    raise FlightFileError(f"{p}: lacks the dataset /{g}/{c.name}; the file is damaged, copy it again from its source")
        return Flight(f, p)
    except FlightFileError:
        f.close()
        raise
    except (OSError, KeyError, RuntimeError) as exc:
        f.close()
        raise FlightFileError(f"{p}: cannot be read ({_h5err(exc)}); the file is corrupt, copy it again from its source") from None


def info(path) -> dict[str, Any]:
    """Summarize a flight file.

    Returns
    -------
    dict
        ``path, format_version, flightnav_version, jsbsim_version, created_utc, aircraft,
        scenario_name, seed, sim_rate_hz, imu_rate_hz, pilot_rate_hz, duration_s, samples,
        imu_samples, pilot_samples, events, complete (bool), end_reason, end_detail,
        file_size_bytes`` and ``start`` = ``{lat_deg, lon_deg, alt_m, heading_deg,
        airspeed_m_s, on_ground}`` (from ``/initial``).
    """
    with open_flight(path) as fl:
        a, ini = fl.attrs, fl.initial

        def deg(k):
            v = ini.get(k)
            return None if v is None else math.degrees(v)

        return {
            "path": str(fl.path),
            "format_version": a.get("format_version"),
            "flightnav_version": a.get("flightnav_version"),
            "jsbsim_version": a.get("jsbsim_version"),
            "created_utc": a.get("created_utc"),
            "aircraft": a.get("aircraft"),
            "scenario_name": a.get("scenario_name"),
            "seed": a.get("seed"),
            "sim_rate_hz": a.get("sim_rate_hz"),
            "imu_rate_hz": a.get("imu_rate_hz"),
            "pilot_rate_hz": a.get("pilot_rate_hz"),
            "duration_s": a.get("duration_s"),
            "samples": a.get("samples"),
            "imu_samples": fl.shape("imu/time_s")[0],
            "pilot_samples": fl.shape("pilot/time_s")[0],
            "events": fl.shape("events/time_s")[0],
            "complete": bool(a.get("complete")),
            "end_reason": a.get("end_reason"),
            "end_detail": a.get("end_detail"),
            "file_size_bytes": fl.path.stat().st_size,
            "start": {
                "lat_deg": deg("lat_rad"),
                "lon_deg": deg("lon_rad"),
                "alt_m": ini.get("alt_m"),
                "heading_deg": deg("heading_rad"),
                "airspeed_m_s": ini.get("airspeed_m_s"),
                "on_ground": None if ini.get("on_ground") is None else bool(ini.get("on_ground")),
            },
        }


# --------------------------------------------------------------------------------------------
# Recovery
# --------------------------------------------------------------------------------------------


def _durable_rows(ds: h5py.Dataset) -> int:
    """Rows of a ``.part`` dataset backed by written chunks (the writer writes whole chunks)."""
    rows = ds.shape[0]
    if rows == 0:
        return 0
    return min(rows, ds.id.get_num_chunks() * ds.chunks[0])


def _tail_width(group: str) -> int:
    """Columns of a legacy ``/_tail/<group>``: row index, the group's columns, row index."""
    return 2 + _WIDTH[group]


class _JournalScan:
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
        self.pieces: dict[str, list[tuple[int, int, int, int]]] = {g: [] for g in _ROW_GROUPS}
        self.events: list[tuple[int, float, str, str]] = []
        self.files: list = []
        self.torn = False
        self._broken: set[str] = set()
        expect = None
        for seq, path in _journal_segments(part):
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
            head = os.pread(fd, _REC, off)
            h = _parse_header(head, 0)
            if h is None:
                self.torn = self.torn or len(head) > 0
                return False
            kind, start, rows, width, nbytes, crc = h
            payload = os.pread(fd, nbytes, off + _REC)
            if len(payload) != nbytes or zlib.crc32(payload) != crc:
                self.torn = True
                return False
            if off == 0:
                if kind != _K_HEAD or start != seq or payload != run_id:
                    return False
            elif kind < len(_ROW_GROUPS):
                g = _ROW_GROUPS[kind]
                p = self.pieces[g]
                if g not in self._broken:
                    if p and start != p[-1][0] + p[-1][1]:
                        self._broken.add(g)
                    elif rows:
                        p.append((start, rows, index, off + _REC))
            elif kind == _K_EVENT:
                t, lk, ld = _EVENT.unpack_from(payload)
                text = payload[_EVENT.size:]
                if "events" not in self._broken:
                    if self.events and start != self.events[-1][0] + 1:
                        self._broken.add("events")
                    else:
                        self.events.append((start, t, text[:lk].decode("utf-8", "replace"),
                                            text[lk:lk + ld].decode("utf-8", "replace")))
            elif kind == _K_END:
                return True
            else:
                return False
            off += _REC + nbytes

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


class _GroupSource:
    """Rows of one row group of a ``.part``: the datasets' durable rows, then the journal's.

    The datasets' rows in written chunks (``main``) come first: chunks are written once,
    whole, and HDF5 records a chunk only after writing it. The journal's rows follow when
    they reach that far back, i.e. when the journal's first row of the group is at most
    ``main`` (always so for a writer's journal: a segment is deleted only once its rows were
    flushed to the datasets). A ``.part`` of an older flightnav has a ``/_tail`` scratch
    instead: a tail row ``i`` is valid when both of its row-index columns equal
    ``main + i``, for consecutive ``i`` from 0.
    """

    def __init__(self, src: h5py.File, group: str, journal: _JournalScan | None):
        self.group = group
        self.ds = {c.name: src[group][c.name] for c in SCHEMA[group]}
        self.main = min(_durable_rows(d) for d in self.ds.values())
        self.journal: _JournalScan | None = None
        self.tail: dict[str, np.ndarray] = {c.name: np.empty((0,) + (() if c.width is None else (c.width,)))
                                            for c in SCHEMA[group]}
        key = f"{_TAIL}/{group}"
        base = None if journal is None else journal.base(group)
        if base is not None:
            # base > main would leave a gap: then the datasets' rows only
            if base <= self.main < journal.end(group):
                self.journal = journal
            self.rows = journal.end(group) if self.journal is not None else self.main
            return
        if journal is None and key in src and src[key].shape[1] == _tail_width(group):
            t = src[key][...]
            want = self.main + np.arange(t.shape[0], dtype=np.float64)
            ok = (t[:, 0] == want) & (t[:, -1] == want)
            n = int(np.argmin(ok)) if not ok.all() else t.shape[0]
            col = 1
            for c in SCHEMA[group]:
                w = c.width or 1
                block = t[:n, col:col + w]
                self.tail[c.name] = block[:, 0].copy() if c.width is None else block.copy()
                col += w
        self.rows = self.main + self.tail["time_s"].shape[0]

    def read(self, name: str, lo: int, hi: int) -> np.ndarray:
        """Rows ``lo:hi`` of dataset ``name`` (O(hi - lo) memory)."""
        parts = []
        if lo < self.main:
            parts.append(self.ds[name][lo:min(hi, self.main)])
        if hi > self.main:
            a, b = max(lo, self.main), hi
            if self.journal is not None:
                parts.append(self.journal.read(self.group, name, a, b))
            else:
                parts.append(self.tail[name][a - self.main:b - self.main])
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


def _events_of(src: h5py.File, journal: _JournalScan | None) -> tuple[np.ndarray, list[str], list[str]]:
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
        return _open_h5(p, swmr=True)
    except FlightFileError:
        pass
    try:
        return _open_h5(p)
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
    _check_not_written(src_path, "wait for the run to end (it saves the file itself), or stop it first",
                       remove_stale=True)
    if out_path is None:
        if not src_path.name.endswith(".part"):
            raise FlightFileError(f"{src_path}: has no .part suffix, so there is no default output name; pass an output path (-o OUT)")
        out = src_path.with_name(src_path.name[: -len(".part")])
    else:
        out = pathlib.Path(out_path)
    if out.is_dir():
        raise FlightFileError(f"{out}: is a directory; pass an output file name (-o OUT.h5)")
    if out.exists():
        raise FlightFileError(f"{out}: already exists; recover never overwrites, pass another output path (-o OUT) or move it away")
    tmp = out.with_name(out.name + ".tmp")
    src = _open_for_recover(src_path)
    journal: _JournalScan | None = None
    try:
        with src:
            _check_format(src, src_path)
            for g, cols in SCHEMA.items():
                for c in cols:
                    if f"{g}/{c.name}" not in src:
                        raise FlightFileError(f"{src_path}: lacks the dataset /{g}/{c.name}; it cannot be recovered")
            if _JOURNAL in src and "id" in src[_JOURNAL].attrs:
                try:
                    run_id = bytes.fromhex(_attr_value(src[_JOURNAL].attrs["id"]))
                except (TypeError, ValueError):
                    run_id = b""
                journal = _JournalScan(src_path, run_id)
            groups = {g: _GroupSource(src, g, journal) for g in _ROW_GROUPS}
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
                    dds = _create_datasets(dst)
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
                _fsync(tmp)
                os.replace(tmp, out)
            except OSError as exc:
                try:
                    tmp.unlink()
                except OSError:
                    pass
                raise FlightFileError(f"{out}: writing the recovered file failed ({_h5err(exc)}); check free disk space and permissions") from None
    except (OSError, KeyError, RuntimeError) as exc:
        raise FlightFileError(f"{src_path}: cannot be recovered ({_h5err(exc)}); the file is too damaged") from None
    finally:
        if journal is not None:
            journal.close()
    return out
