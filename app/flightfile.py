"""The flightnav flight file (format version 1): truth, IMU, pilot and events in one HDF5 file.

One flight is one HDF5 file that any HDF5 reader opens without flightnav (h5py, MATLAB or
Octave ``h5read``, pandas through h5py). ``docs/flight-file.md`` is the reference for the
layout; :data:`SCHEMA` below is its executable form.

Writing
    :class:`FlightWriter` writes to ``PATH.part`` in SWMR mode, so a run killed with SIGKILL
    leaves a ``.part`` that still holds every row written before its last :meth:`flush
    <FlightWriter.flush>`. :meth:`close <FlightWriter.close>` writes the final attributes and
    renames the ``.part`` to ``PATH`` atomically: a file under the final name is always
    finished. :class:`BackgroundFlightWriter` has the same API but leaves the HDF5 and gzip
    work to a child process, so the simulation loop only pays for pickling each block.
Reading
    :func:`open_flight` validates the file and returns a lazy :class:`Flight`; :func:`info`
    summarizes a file in a dict.
Recovering
    :func:`recover` turns the ``.part`` of a killed run into a finished file
    (``complete = 0``, ``end_reason = "killed"``).

Every problem with a file raises :class:`FlightFileError` whose message is one line that names
the problem and the fix; a misuse of the API (a missing key, a wrong shape) raises
``ValueError``. Everything is SI (s, rad, m, m/s, m/s^2, rad/s); frames are those of
:mod:`nav` (n = East-North-Up, b = Right-Forward-Up, quaternions Hamilton wxyz).

This is the only module of flightnav that imports h5py.
"""

from __future__ import annotations

import atexit
import datetime as _dt
import math
import os
import pathlib
import select
import signal
import socket
import subprocess
import sys
import threading
import time
import weakref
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


def _columns(group: str) -> dict[str, Column]:
    return {c.name: c for c in SCHEMA[group]}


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


def _check_block(group: str, block: Mapping | None) -> tuple[dict[str, np.ndarray], int] | None:
    """Validate one group's block for ``append``; return (arrays as float64, rows) or None."""
    if block is None:
        return None
    cols = _columns(group)
    _exact_keys(block, list(cols), f"{group} block")
    arrays: dict[str, np.ndarray] = {}
    rows = None
    for name, col in cols.items():
        try:
            a = np.ascontiguousarray(block[name], dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{group}[{name!r}] is not a float array: {_one_line(exc)}") from None
        want = "(n,)" if col.width is None else f"(n, {col.width})"
        if (col.width is None and a.ndim != 1) or (col.width is not None and (a.ndim != 2 or a.shape[1] != col.width)):
            raise ValueError(f"{group}[{name!r}] has shape {a.shape}, expected {want}")
        if rows is None:
            rows = a.shape[0]
        elif a.shape[0] != rows:
            raise ValueError(f"{group} block rows differ: {name!r} has {a.shape[0]}, others {rows}")
        arrays[name] = a
    return arrays, int(rows or 0)


def _pack(group: str, arrays: dict[str, np.ndarray], n: int) -> np.ndarray:
    """Columns of one group's block side by side in one (n, width) float64 array."""
    cols = SCHEMA[group]
    width = sum(c.width or 1 for c in cols)
    out = np.empty((n, width))
    j = 0
    for c in cols:
        w = c.width or 1
        out[:, j:j + w] = arrays[c.name].reshape(n, w)
        j += w
    return out


def _unpack(group: str, data: bytes, n: int) -> dict[str, np.ndarray]:
    """Inverse of :func:`_pack` (views into ``data``)."""
    cols = SCHEMA[group]
    width = sum(c.width or 1 for c in cols)
    a = np.frombuffer(data, dtype=np.float64).reshape(n, width)
    out, j = {}, 0
    for c in cols:
        w = c.width or 1
        out[c.name] = a[:, j] if c.width is None else a[:, j:j + w]
        j += w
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
# Writer
# --------------------------------------------------------------------------------------------


#: Groups whose rows go through the chunk buffer and the ``/_tail`` scratch of the ``.part``.
_ROW_GROUPS = ("truth", "imu", "pilot")
#: Scratch group of a ``.part``: the rows of each group's unfinished chunk (see FlightWriter).
_TAIL = "_tail"


def _tail_width(group: str) -> int:
    """Columns of ``/_tail/<group>``: row index, every dataset's columns in schema order, row index."""
    return 2 + sum(c.width or 1 for c in SCHEMA[group])


def _create_tail(f: h5py.File, rows: int) -> dict[str, h5py.Dataset]:
    g = f.require_group(_TAIL)
    g.attrs["description"] = (
        "scratch of an unfinished .part: rows of each group's last, incomplete chunk, overwritten "
        "in place at each flush; columns: row index, the group's datasets in schema order, row index; "
        "removed at close")
    out = {}
    for grp in _ROW_GROUPS:
        ds = g.create_dataset(grp, shape=(rows, _tail_width(grp)), dtype="f8", fillvalue=np.nan)
        ds[...] = np.nan  # allocate its storage now, so its address is on disk before SWMR starts
        out[grp] = ds
    return out


def _create_part(part: pathlib.Path) -> h5py.File:
    """Create a ``.part`` with no sieve buffer.

    Raw data of contiguous datasets (the ``/_tail`` scratch) then goes to the operating
    system at each write, so :meth:`FlightWriter.flush` needs a whole-file flush (~0.5 ms:
    every dataset's metadata) only after whole chunks were written, not every second.
    """
    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    fapl.set_libver_bounds(h5py.h5f.LIBVER_V110, h5py.h5f.LIBVER_V110)
    fapl.set_sieve_buf_size(0)
    fid = h5py.h5f.create(os.fsencode(str(part)), h5py.h5f.ACC_EXCL, fapl=fapl)
    return h5py.File(fid)


def _write_rows(ds: h5py.Dataset, start: int, rows: np.ndarray) -> None:
    """``ds[start:start+len(rows)] = rows`` through the low-level API (h5py's slicing costs ~0.1 ms)."""
    fspace = ds.id.get_space()
    fspace.select_hyperslab((start, 0), rows.shape)
    mspace = h5py.h5s.create_simple(rows.shape)
    ds.id.write(mspace, fspace, np.ascontiguousarray(rows, dtype=np.float64))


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
    """Write one flight to ``path`` through a temporary ``path.part`` in SWMR mode.

    Parameters
    ----------
    path : str or os.PathLike
        Final file name (conventionally ``*.h5``). Its parent directories are created. An
        existing file of that name is replaced at :meth:`close`.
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

    Raises
    ------
    ValueError
        A key of the dicts is missing, unknown or of the wrong type.
    FlightFileError
        The ``.part`` already exists (an unrecovered killed run) or cannot be created.

    Notes
    -----
    Compressed chunks are written once, whole: rows are buffered in memory until a chunk
    (:data:`CHUNK_ROWS` rows) is full. :meth:`flush` makes the rows of the unfinished chunk
    durable by writing them, uncompressed and in place, to the scratch datasets
    ``/_tail/<group>`` (each row framed by its row index), never by rewriting a compressed
    chunk: HDF5 allocates a rewritten compressed chunk anew and does not reuse the old space,
    which made a file flushed every 200 rows 11 times larger than one flushed at the end.
    :meth:`close` moves the buffered rows into the datasets and deletes ``/_tail``.

    Every row appended before a :meth:`flush` survives a SIGKILL of the process (not a
    power loss: nothing is fsync'ed before :meth:`close`); :func:`recover` makes a finished
    file of the ``.part``. Not thread-safe.
    """

    def __init__(self, path, meta: dict, initial: dict, seeds: dict, imu_attrs: dict, pilot_source: str):
        self.path = pathlib.Path(path)
        self.part_path = _part_path(self.path)
        self._closed = True
        self._f: h5py.File | None = None
        header = _check_header(meta, initial, seeds, imu_attrs, pilot_source)
        part = self.part_path
        if part.exists():
            raise FlightFileError(
                f"{part}: already exists, left by an earlier run that did not finish; "
                f"run `flightnav recover {part}` to keep it, or delete it"
            )
        try:
            part.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise FlightFileError(f"{part.parent}: cannot create the directory ({_h5err(exc)}); choose another output path") from None
        self._chunk = CHUNK_ROWS
        try:
            self._f = _create_part(part)
            self._ds = _create_datasets(self._f)
            self._tail = _create_tail(self._f, self._chunk)
            _write_attrs(self._f, header)
            self._f.swmr_mode = True
        except OSError as exc:
            if self._f is not None:
                try:
                    self._f.close()
                except Exception:
                    pass
            self._f = None
            raise FlightFileError(f"{part}: cannot create the flight file ({_h5err(exc)}); check the path, permissions and free disk space") from None
        self._closed = False
        # Per row group: rows in the datasets (whole chunks), the chunk buffer, its fill, and
        # how many buffer rows /_tail already holds.
        self._main = {g: 0 for g in _ROW_GROUPS}
        self._buf = {g: {c.name: np.empty((self._chunk,) + (() if c.width is None else (c.width,)))
                         for c in SCHEMA[g]} for g in _ROW_GROUPS}
        self._nbuf = {g: 0 for g in _ROW_GROUPS}
        self._ntail = {g: 0 for g in _ROW_GROUPS}
        self._chunks_unflushed = False
        self._events = 0
        self._last_truth_time: float | None = None

    # -- properties ---------------------------------------------------------------------------
    @property
    def rows(self) -> dict[str, int]:
        """Rows appended so far per group (``truth``, ``imu``, ``pilot``, ``events``)."""
        out = {g: self._main[g] + self._nbuf[g] for g in _ROW_GROUPS}
        out["events"] = self._events
        return out

    @property
    def closed(self) -> bool:
        """True after :meth:`close` or :meth:`abort`."""
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"flight writer for {self.path} is closed")

    def _failed(self, what: str, exc: BaseException) -> FlightFileError:
        return FlightFileError(
            f"{self.part_path}: {what} failed ({_h5err(exc)}); check free disk space, "
            f"then run `flightnav recover {self.part_path}`"
        )

    # -- writing ------------------------------------------------------------------------------
    def append(self, truth: dict | None = None, imu: dict | None = None, pilot: dict | None = None) -> None:
        """Append one block of rows to any of the ``truth``, ``imu`` and ``pilot`` groups.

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
        blocks = {"truth": _check_block("truth", truth), "imu": _check_block("imu", imu),
                  "pilot": _check_block("pilot", pilot)}
        self._write_blocks(blocks)

    def _write_blocks(self, blocks: dict) -> None:
        for group, checked in blocks.items():
            if checked is None or checked[1] == 0:
                continue
            arrays, n = checked
            buf, pos = self._buf[group], 0
            while pos < n:
                k = self._nbuf[group]
                take = min(self._chunk - k, n - pos)
                for name, a in arrays.items():
                    buf[name][k:k + take] = a[pos:pos + take]
                self._nbuf[group] = k + take
                pos += take
                if self._nbuf[group] == self._chunk:
                    self._write_chunk(group)
            if group == "truth":
                self._last_truth_time = float(arrays["time_s"][-1])

    def _write_chunk(self, group: str) -> None:
        """Write the full chunk buffer of ``group`` to its datasets (each chunk written once)."""
        n0, rows = self._main[group], self._chunk
        try:
            for name, ds in self._ds[group].items():
                ds.resize(n0 + rows, axis=0)
                ds[n0:n0 + rows] = self._buf[group][name]
        except OSError as exc:
            raise self._failed("writing", exc) from None
        self._main[group] = n0 + rows
        self._nbuf[group] = 0
        self._ntail[group] = 0
        self._chunks_unflushed = True

    def add_event(self, time_s: float, kind: str, detail: str = "") -> None:
        """Record an event (e.g. ``kind="ground impact"``) at simulation time ``time_s`` [s]."""
        self._check_open()
        self._write_event(*_check_event(time_s, kind, detail))

    def _write_event(self, t: float, kind: str, detail: str) -> None:
        n = self._events
        try:
            for name, value in (("time_s", t), ("kind", kind), ("detail", detail)):
                ds = self._ds["events"][name]
                ds.resize(n + 1, axis=0)
                ds[n] = value
        except OSError as exc:
            raise self._failed("writing an event", exc) from None
        self._events = n + 1
        self._chunks_unflushed = True  # an event's row is metadata too: flush it at the next flush()

    def flush(self, wait: bool = True) -> None:
        """Flush to the file: a SIGKILL after this call loses nothing appended before it.

        Parameters
        ----------
        wait : bool
            Accepted for API compatibility with :class:`BackgroundFlightWriter`; this writer
            always flushes before returning.
        """
        self._check_open()
        try:
            if self._chunks_unflushed:
                # Whole chunks first: /_tail may still hold the only durable copy of their rows.
                self._f.flush()
                self._chunks_unflushed = False
            for group in _ROW_GROUPS:
                a, b = self._ntail[group], self._nbuf[group]
                if b > a:
                    # straight to the OS (no sieve buffer, storage allocated at creation)
                    _write_rows(self._tail[group], a, self._tail_rows(group, a, b))
                    self._ntail[group] = b
        except OSError as exc:
            raise self._failed("flushing", exc) from None

    def _tail_rows(self, group: str, a: int, b: int) -> np.ndarray:
        """Rows ``a:b`` of the chunk buffer framed by their row index, for ``/_tail``."""
        idx = np.arange(self._main[group] + a, self._main[group] + b, dtype=np.float64)
        cols = [self._buf[group][c.name][a:b].reshape(b - a, -1) for c in SCHEMA[group]]
        return np.hstack([idx[:, None]] + cols + [idx[:, None]])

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
            The final path. The rename is atomic: the final name never names a half file.
        """
        self._check_open()
        reason = _one_line(_convert(end_reason, str, "end_reason"))
        if not reason:
            raise ValueError("end_reason must not be empty")
        detail = _one_line(_convert(end_detail, str, "end_detail"))
        if duration_s is None:
            duration_s = self._last_truth_time if self._last_truth_time is not None else 0.0
        final = {
            "complete": np.int64(1),
            "end_reason": reason,
            "end_detail": detail,
            "duration_s": _convert(duration_s, float, "duration_s"),
            "samples": np.int64(self._main["truth"] + self._nbuf["truth"]),
        }
        self._closed = True
        f, self._f = self._f, None
        try:
            # Still in SWMR mode (crash-safe): the last, partial chunks go to the datasets.
            for group in _ROW_GROUPS:
                n0, k = self._main[group], self._nbuf[group]
                if k:
                    for name, ds in self._ds[group].items():
                        ds.resize(n0 + k, axis=0)
                        ds[n0:n0 + k] = self._buf[group][name][:k]
            self._ds, self._tail = {}, {}
            f.flush()
            f.close()
            # SWMR forbids new attributes: reopen normally to write the final ones.
            with h5py.File(self.part_path, "r+", libver=LIBVER) as g:
                del g[_TAIL]
                for k, v in final.items():
                    g.attrs[k] = v
            _fsync(self.part_path)
            os.replace(self.part_path, self.path)
        except OSError as exc:
            raise self._failed("closing", exc) from None
        return self.path

    def abort(self) -> None:
        """Close the file without finishing it: the ``.part`` stays, readable by :func:`recover`."""
        if self._closed:
            return
        try:
            self.flush()
        except Exception:
            pass
        self._closed = True
        f, self._f, self._ds, self._tail = self._f, None, {}, {}
        if f is not None:
            try:
                f.close()
            except Exception:
                pass

    def __del__(self):
        try:
            self.abort()
        except Exception:
            pass


# --------------------------------------------------------------------------------------------
# Background writer
# --------------------------------------------------------------------------------------------

#: Longest time the child waits before honouring a non-waiting flush while it has a backlog.
_FLUSH_LAG_S = 0.5
_MAX_COALESCED = 2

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


def _child_main(conn, path, meta, initial, seeds, imu_attrs, pilot_source) -> None:
    """Body of the background writer process: own the file, apply the parent's calls in order.

    Replies ``("ok", payload)`` to synchronous requests and sends ``("error", message)`` once
    when something fails. On EOF (the parent died or hung up without close), flushes and
    closes the ``.part`` so that it stays readable, and exits.
    """
    # Ctrl-C reaches the whole process group; the parent decides when the flight ends.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        w = FlightWriter(path, meta, initial, seeds, imu_attrs, pilot_source)
    except Exception as exc:
        conn.send(("error", _one_line(exc)))
        conn.close()
        return
    conn.send(("ok", None))
    error: str | None = None
    flush_pending = 0  # flush requests received since the last flush
    poller = select.poll()  # reused: Connection.poll(0) builds a selector per call
    poller.register(conn.fileno(), select.POLLIN)
    last_flush = time.monotonic()

    def fail(exc: BaseException) -> str:
        msg = str(exc) if isinstance(exc, FlightFileError) else (
            f"{w.part_path}: background writer failed ({type(exc).__name__}: {_h5err(exc)}); "
            f"run `flightnav recover {w.part_path}`")
        w.abort()
        return _one_line(msg)

    try:
        while True:
            # flush once caught up, but never coalesce more than _MAX_COALESCED requests
            # (a flight loop asks once per second of flight) nor wait over _FLUSH_LAG_S
            if flush_pending and error is None and (
                    not poller.poll(0) or flush_pending >= _MAX_COALESCED
                    or time.monotonic() - last_flush >= _FLUSH_LAG_S):
                try:
                    w.flush()
                except Exception as exc:
                    error = fail(exc)
                    conn.send(("error", error))
                flush_pending = 0
                last_flush = time.monotonic()
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                w.abort()  # flushes; leaves the .part readable
                return
            op = msg[0]
            if error is not None:
                if op in ("close", "abort") or (op == "flush" and msg[1]):
                    conn.send(("error", error))
                    if op != "flush":
                        return
                continue
            try:
                if op == "append":
                    w._write_blocks(msg[1])
                elif op == "append_packed":
                    blocks = {}
                    for g, n in msg[1]:
                        blocks[g] = (_unpack(g, conn.recv_bytes(), n), n)
                    w._write_blocks(blocks)
                elif op == "event":
                    w._write_event(*msg[1:])
                elif op == "flush":
                    if msg[1]:
                        w.flush()
                        last_flush = time.monotonic()
                        flush_pending = 0
                        conn.send(("ok", None))
                    else:
                        flush_pending += 1
                elif op == "close":
                    p = w.close(*msg[1:])
                    conn.send(("ok", str(p)))
                    return
                elif op == "abort":
                    w.abort()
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
        w.abort()
    finally:
        try:
            conn.close()
        except Exception:
            pass


class BackgroundFlightWriter(_WriterContext):
    """:class:`FlightWriter` in a child process, so the caller does not pay for HDF5 and gzip.

    Same parameters, methods and file content as :class:`FlightWriter`. Each call is
    validated in the calling process (``ValueError`` at the call site), then pickled into a
    pipe; the child applies the calls in order. The pipe's buffer bounds the backlog: when the
    child falls behind, :meth:`append` blocks.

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
    It ignores SIGINT (Ctrl-C reaches the whole process group; the caller decides when the
    flight ends). If the calling process dies without :meth:`close` (even by SIGKILL), the
    child reads what was already sent, flushes, closes the ``.part`` (readable by
    :func:`recover`) and exits. An error in the child is raised as :class:`FlightFileError`
    at the next call, or at :meth:`close`.
    """

    def __init__(self, path, meta: dict, initial: dict, seeds: dict, imu_attrs: dict, pilot_source: str,
                 *, start_timeout_s: float = 60.0):
        global _atexit_registered
        from multiprocessing.connection import Connection

        self.path = pathlib.Path(path)
        self.part_path = _part_path(self.path)
        _check_header(meta, initial, seeds, imu_attrs, pilot_source)  # ValueError here, not in the child
        self._rows = {g: 0 for g in SCHEMA}
        self._closed = False
        self._error: str | None = None
        ours, theirs = socket.socketpair()
        root = str(pathlib.Path(__file__).resolve().parents[1])
        fd = theirs.fileno()
        code = (f"import sys; sys.path.insert(0, {root!r}); "
                f"from app.flightfile import _child_entry; _child_entry({fd})")
        try:
            self._proc = subprocess.Popen([sys.executable, "-c", code], pass_fds=(fd,), stdin=subprocess.DEVNULL)
        except OSError as exc:
            ours.close()
            theirs.close()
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
            self._send((str(self.path), dict(meta), dict(initial), dict(seeds), dict(imu_attrs), pilot_source))
            self._await("starting", timeout=start_timeout_s)
        except FlightFileError:
            self._closed = True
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
        """Close our end of the pipe (the child then closes the ``.part``) and reap the child."""
        _live_writers.discard(self)
        try:
            self._conn.close()
        except Exception:
            pass
        try:
            self._proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()

    # -- API ----------------------------------------------------------------------------------
    def append(self, truth: dict | None = None, imu: dict | None = None, pilot: dict | None = None) -> None:
        """Queue one block of rows; see :meth:`FlightWriter.append`."""
        self._check_child()
        blocks = {"truth": _check_block("truth", truth), "imu": _check_block("imu", imu),
                  "pilot": _check_block("pilot", pilot)}
        blocks = {g: b for g, b in blocks.items() if b is not None and b[1] > 0}
        if not blocks:
            return
        # One packed (rows, columns) float64 buffer per group, sent as raw bytes rather than
        # a pickled dict of arrays.
        packed = {g: _pack(g, *b) for g, b in blocks.items()}
        self._send(("append_packed", tuple((g, b[1]) for g, b in blocks.items())))
        try:
            for g in blocks:
                self._conn.send_bytes(packed[g])
        except (BrokenPipeError, EOFError, OSError):
            raise self._died() from None
        for g, b in blocks.items():
            self._rows[g] += b[1]

    def add_event(self, time_s: float, kind: str, detail: str = "") -> None:
        """Queue an event; see :meth:`FlightWriter.add_event`."""
        self._check_child()
        self._send(("event",) + _check_event(time_s, kind, detail))
        self._rows["events"] += 1

    def flush(self, wait: bool = False) -> None:
        """Ask the child to flush everything sent so far.

        Parameters
        ----------
        wait : bool
            If True, return only once the child has flushed (durable in the file). If False
            (default), return at once: the child flushes in order as soon as it has written
            what was sent before, and within ~0.5 s even when it has a backlog. Either way a
            SIGKILL of the calling process alone loses nothing sent, because the child drains
            the pipe before closing the ``.part``.
        """
        self._check_child()
        self._send(("flush", bool(wait)))
        if wait:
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
            self._send(("close", end_reason, end_detail, duration_s))
            return pathlib.Path(self._await("closing", timeout=None))
        finally:
            self._hang_up(timeout=30.0)

    def abort(self) -> None:
        """Stop without finishing: the child closes the ``.part`` (for :func:`recover`) and exits."""
        if self._closed:
            return
        self._closed = True
        try:
            self._conn.send(("abort",))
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


class _GroupSource:
    """Rows of one row group of a ``.part``: whole chunks in the datasets, then ``/_tail``.

    A tail row ``i`` is valid when both of its row-index columns equal ``main + i``, for
    consecutive ``i`` from 0: rows of an older chunk left in the scratch, or a row cut by the
    kill, do not match.
    """

    def __init__(self, src: h5py.File, group: str):
        self.ds = {c.name: src[group][c.name] for c in SCHEMA[group]}
        self.main = min(_durable_rows(d) for d in self.ds.values())
        self.tail: dict[str, np.ndarray] = {c.name: np.empty((0,) + (() if c.width is None else (c.width,)))
                                            for c in SCHEMA[group]}
        key = f"{_TAIL}/{group}"
        if key in src and src[key].shape[1] == _tail_width(group):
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
            parts.append(self.tail[name][max(lo, self.main) - self.main:hi - self.main])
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

    Every group is cut to consistent lengths: truth to the rows durable in every truth
    dataset and covered by the durable imu rows (N = min(N_truth, M + 1)), imu to ``N - 1``
    rows, pilot and events to the rows with
    ``time_s <=`` the last truth time. The result has the same schema and compression, with
    ``complete = 0``, ``end_reason = "killed"``, ``duration_s`` = last truth time and
    ``samples = N``. Memory use is O(:data:`COPY_ROWS`).

    Parameters
    ----------
    part_path : str or os.PathLike
        The ``.part`` file (opened read-only in SWMR mode, which reads a file whose writer
        was killed; also a cleanly closed one).
    out_path : str or os.PathLike, optional
        Output file; default ``part_path`` without its ``.part`` suffix. Never overwritten.

    Returns
    -------
    pathlib.Path
        The output file, written to ``out_path.tmp`` then renamed atomically.

    Raises
    ------
    FlightFileError
        Missing or unreadable input, not a flight file, no truth samples to recover, or the
        output exists.
    """
    src_path = pathlib.Path(part_path)
    if not src_path.exists():
        raise FlightFileError(f"{src_path}: no such file; pass the .part file left by the killed run")
    if out_path is None:
        if not src_path.name.endswith(".part"):
            raise FlightFileError(f"{src_path}: has no .part suffix, so there is no default output name; pass an output path (-o OUT)")
        out = src_path.with_name(src_path.name[: -len(".part")])
    else:
        out = pathlib.Path(out_path)
    if out.exists():
        raise FlightFileError(f"{out}: already exists; recover never overwrites, pass another output path (-o OUT) or move it away")
    tmp = out.with_name(out.name + ".tmp")
    src = _open_for_recover(src_path)
    try:
        with src:
            _check_format(src, src_path)
            for g, cols in SCHEMA.items():
                for c in cols:
                    if f"{g}/{c.name}" not in src:
                        raise FlightFileError(f"{src_path}: lacks the dataset /{g}/{c.name}; it cannot be recovered")
            groups = {g: _GroupSource(src, g) for g in _ROW_GROUPS}
            # A kill can land between a flush's truth and imu writes: keep only truth rows that
            # have their increments, so the recovered file keeps M = N - 1.
            n = min(groups["truth"].rows, groups["imu"].rows + 1)
            if n == 0:
                raise FlightFileError(f"{src_path}: holds no truth samples (killed before its first flush); nothing to recover")
            t_last = float(groups["truth"].read("time_s", n - 1, n)[0])
            lengths = {
                "truth": n,
                "imu": min(groups["imu"].rows, n - 1),
                "pilot": groups["pilot"].rows_upto_time(groups["pilot"].rows, t_last),
            }
            ev = {c.name: src["events"][c.name] for c in SCHEMA["events"]}
            e = min(d.shape[0] for d in ev.values())
            ev_t = ev["time_s"][:e]
            ev_keep = np.flatnonzero(np.isfinite(ev_t) & (ev_t <= t_last))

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
                            d[:] = ev[name][:e][ev_keep]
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
    return out
