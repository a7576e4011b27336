"""The flight file's schema (format versions 1 and 2) and the checks of what a writer is given.

:data:`SCHEMA` is the executable form of ``docs/flight-file.md`` for a simulated flight (format
version 1: truth, error-free IMU, pilot, events); :data:`MEASURED_SCHEMA` for a recorded one
(format version 2, ``imu_kind = "measured"``: measured IMU with a time per sample, and optional
recorded GNSS fixes, barometric heights and a labelled reference). Every group and dataset with
its width, unit, frame and compression. :func:`create_datasets` lays it out in an HDF5 file;
:func:`check_header`, :func:`check_blocks`, :func:`check_event` and :func:`final_attrs` validate
the caller's dicts, arrays and texts (``ValueError``: a programming error, never a file's fault).
Every problem with a file is a :class:`FlightFileError` whose message is one line naming the
problem and the fix. Everything is SI (s, rad, m, m/s, m/s^2, rad/s); frames are those of
:mod:`flightnav.nav` (n = East-North-Up, b = Right-Forward-Up, quaternions Hamilton wxyz).
"""

from __future__ import annotations

import collections.abc as _abc
import datetime as _dt
import pathlib
from dataclasses import dataclass
from typing import Any, Mapping

import h5py
import numpy as np

from ..text import one_line

FORMAT = "flightnav-flight"
#: The newest format version this flightnav reads (and writes for a measured flight). A simulated
#: flight is still written as version 1: nothing in it changed, so older readers keep reading it.
FORMAT_VERSION = 2
#: The version of a simulated flight (truth + error-free increments).
SIMULATED_VERSION = 1
#: ``imu_kind`` root attribute: what the increments in ``/imu`` are (version 1: always error-free).
IMU_KINDS = ("error-free", "measured")

#: HDF5 file-format bounds. SWMR needs at least the 1.10 format; capping it at 1.10 keeps the
#: files readable by every HDF5 library from 1.10 on (MATLAB, Octave, older h5py), whatever
#: newer library writes them.
LIBVER = ("v110", "v110")

#: Rows per chunk of the time-series datasets (32 KiB for a 1-D float64 dataset).
CHUNK_ROWS = 4096
#: Rows per chunk of the events datasets.
EVENT_CHUNK_ROWS = 256
#: Filters of the compressed datasets (``Column.compress``).
COMPRESSION = {"compression": "gzip", "compression_opts": 1, "shuffle": True}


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

#: Groups of a measured flight (format version 2): ``imu`` always, the others when the source has them.
MEASURED_SCHEMA: dict[str, tuple[Column, ...]] = {
    "imu": (
        Column("time_s", None, "s", "", "",
               "end time of each measured interval (per sample: real logs jitter and drop samples), flight time"),
        Column("dtheta_b", 3, "rad", "RFU", "right,forward,up",
               "measured angle increment over the interval (sensor errors included)", compress=False),
        Column("dv_b", 3, "m/s", "RFU", "right,forward,up",
               "measured velocity increment over the interval (sensor errors included)", compress=False),
        Column("dt_s", None, "s", "", "",
               "length of each sample's integration interval when the log records it (PX4 integral dt); NaN: unknown"),
    ),
    "gnss": (
        Column("time_s", None, "s", "", "", "time of each recorded fix, flight time"),
        Column("lat_rad", None, "rad", "", "", "geodetic latitude of the fix, WGS-84"),
        Column("lon_rad", None, "rad", "", "", "longitude of the fix"),
        Column("h_m", None, "m", "", "", "height of the fix above the WGS-84 ellipsoid"),
        Column("v_n", 3, "m/s", "ENU", "east,north,up", "velocity of the fix; NaN where the receiver gave none"),
        Column("sigma_pos_n", 3, "m", "ENU", "east,north,up", "position 1-sigma of the fix; NaN where unknown"),
        Column("sigma_vel_n", 3, "m/s", "ENU", "east,north,up", "velocity 1-sigma of the fix; NaN where unknown"),
        Column("quality", None, "1", "", "", "fix quality as the source codes it (e.g. PX4 fix_type); NaN where unknown"),
        Column("n_sat", None, "1", "", "", "satellites used; NaN where unknown"),
    ),
    "baro": (
        Column("time_s", None, "s", "", "", "time of each barometric height, flight time"),
        Column("h_m", None, "m", "", "", "barometric height (as recorded: its datum is the source's)"),
    ),
    "reference": (
        Column("time_s", None, "s", "", "", "time of each reference sample (its own rate), flight time"),
        Column("lat_rad", None, "rad", "", "", "geodetic latitude, WGS-84"),
        Column("lon_rad", None, "rad", "", "", "longitude"),
        Column("h_m", None, "m", "", "", "height above the WGS-84 ellipsoid"),
        Column("v_n", 3, "m/s", "ENU", "east,north,up", "velocity relative to the Earth"),
        Column("q_nb", 4, "1", "", "w,x,y,z", "attitude quaternion taking body RFU to nav ENU"),
    ),
    "events": SCHEMA["events"],
}
#: Groups a measured flight must have; the others are optional (each complete when present).
MEASURED_REQUIRED = ("imu", "events")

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
#: Groups of rows appended in blocks (the events come one by one).
ROW_GROUPS = ("truth", "imu", "pilot")

_STR = h5py.string_dtype("utf-8")



def h5err(exc: BaseException) -> str:
    """The useful part of an h5py error, on one line."""
    return one_line(exc) or type(exc).__name__


# --------------------------------------------------------------------------------------------
# Validation of the caller's dicts (ValueError: programming errors)
# --------------------------------------------------------------------------------------------


def convert(value: Any, typ: type, where: str) -> Any:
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

        pyproject = pathlib.Path(__file__).resolve().parents[2] / "pyproject.toml"
        return str(tomllib.loads(pyproject.read_text())["project"]["version"])
    except Exception:
        return "unknown"


def _utc_now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


def check_header(meta, initial, seeds, imu_attrs, pilot_source) -> dict:
    """Validate the constructor's arguments; return the attributes to write, per object."""
    _exact_keys(meta, list(META_KEYS), "meta", META_OPTIONAL)
    root: dict[str, Any] = {"format": FORMAT, "format_version": np.int64(SIMULATED_VERSION)}
    for k, typ in META_KEYS.items():
        if k in meta:
            root[k] = convert(meta[k], typ, f"meta[{k!r}]")
    root.setdefault("flightnav_version", _package_version())
    root.setdefault("created_utc", _utc_now())
    _exact_keys(initial, list(INITIAL_KEYS), "initial")
    init = {k: convert(initial[k], typ, f"initial[{k!r}]") for k, typ in INITIAL_KEYS.items()}
    if not isinstance(seeds, Mapping):
        raise ValueError(f"seeds must be a dict of name -> int, got {type(seeds).__name__}")
    seed_attrs = {}
    for k, v in seeds.items():
        if not isinstance(k, str) or not k or "/" in k:
            raise ValueError(f"seeds key {k!r} must be a non-empty str without '/'")
        seed_attrs[k] = convert(v, int, f"seeds[{k!r}]")
    _exact_keys(imu_attrs, list(IMU_ATTR_KEYS), "imu_attrs")
    imu = {k: convert(imu_attrs[k], str, f"imu_attrs[{k!r}]") for k in IMU_ATTR_KEYS}
    pilot = {"source": convert(pilot_source, str, "pilot_source")}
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
                raise ValueError(f"{group}[{name!r}] is not a float array: {one_line(exc)}") from None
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


def check_blocks(truth, imu, pilot) -> dict[str, tuple[list[np.ndarray], int]]:
    """Validate the blocks of one ``append`` (all of them before anything is written); drop empty ones."""
    out = {}
    for group, block in (("truth", truth), ("imu", imu), ("pilot", pilot)):
        checked = _check_block(group, block)
        if checked is not None and checked[1]:
            out[group] = checked
    return out


def check_event(time_s, kind, detail) -> tuple[float, str, str]:
    t = float(convert(time_s, float, "time_s"))
    return t, convert(kind, str, "kind"), convert(detail, str, "detail")


def final_attrs(end_reason, end_detail, duration_s, samples: int, last_truth_time: float | None) -> dict:
    """The attributes :meth:`FlightWriter.close` writes last (validated)."""
    reason = one_line(convert(end_reason, str, "end_reason"))
    if not reason:
        raise ValueError("end_reason must not be empty")
    detail = one_line(convert(end_detail, str, "end_detail"))
    if duration_s is None:
        duration_s = last_truth_time if last_truth_time is not None else 0.0
    return {
        "complete": np.int64(1),
        "end_reason": reason,
        "end_detail": detail,
        "duration_s": convert(duration_s, float, "duration_s"),
        "samples": np.int64(samples),
    }


# --------------------------------------------------------------------------------------------
# Layout
# --------------------------------------------------------------------------------------------


def create_datasets(f: h5py.File) -> dict[str, dict[str, h5py.Dataset]]:
    """Create every group and empty dataset of the schema, with their attributes."""
    out: dict[str, dict[str, h5py.Dataset]] = {}
    for group, cols in SCHEMA.items():
        g = f.require_group(group)
        out[group] = {}
        for c in cols:
            tail = () if c.width is None else (c.width,)
            rows = EVENT_CHUNK_ROWS if group == "events" else CHUNK_ROWS
            if c.kind == "str":
                ds = g.create_dataset(c.name, shape=(0,), maxshape=(None,), dtype=_STR, chunks=(rows,), **COMPRESSION)
            else:
                ds = g.create_dataset(
                    c.name, shape=(0,) + tail, maxshape=(None,) + tail, dtype="f8",
                    chunks=(rows,) + tail, fillvalue=np.nan, **(COMPRESSION if c.compress else {}),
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


def write_attrs(f: h5py.File, header: dict) -> None:
    for where, attrs in header.items():
        obj = f if where == "/" else f[where]
        for k, v in attrs.items():
            obj.attrs[k] = v


def part_path(path: pathlib.Path) -> pathlib.Path:
    return path.with_name(path.name + ".part")
