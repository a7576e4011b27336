"""CSV import: any CSV files, described by a small TOML mapping, as a measured flight.

``flightnav import csv FILES... --mapping MAP.toml -o FLIGHT.h5``. The mapping (checked by
flightnav's one TOML checker, :mod:`flightnav.nav.tomlcheck`: an unknown key, a wrong type or
unit, a column missing from a file's header are one line naming the key and the fix) has a table
per group -- ``[imu]`` (required), ``[gnss]``, ``[reference]``, ``[baro]`` -- naming its file,
its time column and unit, and its columns with their units and frames (docs/interop.md has the
keys and a worked example, the mapping of flightnav's own ``export csv``). Everything is
converted here, once, to flightnav's frames and units: body Right-Forward-Up (from RFU, FRD or
FLU), navigation East-North-Up (from ENU or NED), rad, m, s, m/s; IMU rates become increments
(rate times the interval that ends at the sample).

Files are read by the compiled parser (:func:`.textio.load_numbers`, the header line gives the
column names); a file several groups use is read once. In a file several groups share, a row
whose group columns are all empty belongs to another group and is skipped.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flightnav.nav.attitude import dcm_to_q, q_to_dcm
from flightnav.nav.tomlcheck import Checker, ConfigError, Section, read_toml
from flightnav.nav.units import DEG, G0

from ..flightfile.measured import BaroRecord, GnssRecord, ImuRecord, MeasuredLog, ReferenceRecord
from .common import LogError, rfu_to_frd
from .kfgins_read import q_nb_from_ned_euler_fast
from .textread import TextTableError, data_line, load_numbers

__all__ = ["read", "GROUPS", "UNITS", "BODY_FRAMES"]

#: The mapping's tables.
GROUPS = ("imu", "gnss", "reference", "baro")
#: Units per quantity: name -> factor to SI.
UNITS = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9},
    "angle": {"rad": 1.0, "deg": DEG},
    "rate": {"rad/s": 1.0, "deg/s": DEG},
    "speed": {"m/s": 1.0},
    "accel": {"m/s^2": 1.0, "g": G0},
    "length": {"m": 1.0},
}
#: Body frames of an IMU, and how each becomes Right-Forward-Up.
BODY_FRAMES = ("RFU", "FRD", "FLU")
_NAV_FRAMES = ("ENU", "NED")
_QUAT_FRAMES = ("enu-rfu", "ned-frd")
_TOP_KEYS = ("imu", "gnss", "reference", "baro", "delimiter", "time_system", "gps_week")
#: The keys of each group: key -> (quantity, width, required); ``time`` and ``file`` are everyone's.
_GROUP_KEYS = {
    "imu": {"dtheta": ("angle", 3, False), "dv": ("speed", 3, False), "gyro": ("rate", 3, False), "acc": ("accel", 3, False)},
    "gnss": {"lat": ("angle", 1, True), "lon": ("angle", 1, True), "h": ("length", 1, True), "velocity": ("speed", 3, False),
             "sigma_pos": ("length", 3, False), "sigma_vel": ("speed", 3, False), "quality": (None, 1, False),
             "n_sat": (None, 1, False)},
    "reference": {"lat": ("angle", 1, True), "lon": ("angle", 1, True), "h": ("length", 1, True),
                  "velocity": ("speed", 3, True), "attitude": ("attitude", None, True)},
    "baro": {"h": ("length", 1, True)},
}
_EXTRA_KEYS = {"imu": ("frame", "rate_hz"), "gnss": (), "reference": ("label",), "baro": ()}
_T = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


class MappingError(ConfigError):
    """A mapping (or its use of a CSV header) that cannot be used; one line naming the key and the fix."""


# --------------------------------------------------------------------------------------------
# The mapping
# --------------------------------------------------------------------------------------------


class _Col:
    """One mapped quantity: its key path, its columns, the SI factor, and its frame/kind."""

    def __init__(self, key, columns, factor, frame=None, kind=None, unit=""):
        self.key, self.columns, self.factor, self.frame, self.kind, self.unit = key, columns, factor, frame, kind, unit


def _column_spec(sec: Section, name: str, quantity, width) -> _Col:
    """``name = { column = "..", unit = ".." }`` or ``{ columns = [..], unit = .., frame = .. }``."""
    key = sec.key(name)
    spec = sec.section(name)
    if quantity == "attitude":
        return _attitude_spec(spec, key)
    nav_vector = width == 3 and sec.path != "imu"  # the IMU's frame is its group's
    allowed = ["column" if width == 1 else "columns"] + (["unit"] if quantity else []) + (["frame"] if nav_vector else [])
    spec.keys(allowed)
    if width == 1:
        cols = [spec.string("column", nonempty=True)]
    else:
        if "columns" not in spec:
            spec.fail("columns", f"required (a list of {width} column names, x y z)")
        v = spec["columns"]
        if not (isinstance(v, list) and len(v) == width and all(isinstance(c, str) and c.strip() for c in v)):
            spec.fail("columns", f"must be a list of {width} column names, got {v!r}")
        cols = list(v)
    factor, unit = 1.0, ""
    if quantity:
        units = UNITS[quantity]
        unit = spec.string("unit", choices=tuple(units))
        factor = units[unit]
    frame = spec.string("frame", choices=_NAV_FRAMES) if nav_vector else None
    return _Col(key, cols, factor, frame, unit=unit)


def _attitude_spec(spec: Section, key: str) -> _Col:
    kind = spec.string("kind", choices=("euler", "quaternion"))
    if kind == "euler":
        spec.keys(("columns", "kind", "unit"))
        n, what = 3, "roll, pitch, yaw: NED/FRD ZYX Euler angles, yaw clockwise from north"
        factor = UNITS["angle"][spec.string("unit", choices=tuple(UNITS["angle"]))]
        frame = "ned-frd"
    else:
        spec.keys(("columns", "kind", "frame"))
        n, what = 4, "w, x, y, z of q_nb (body to navigation)"
        factor = 1.0
        frame = spec.string("frame", choices=_QUAT_FRAMES)
    v = spec.table.get("columns")
    if not (isinstance(v, list) and len(v) == n and all(isinstance(c, str) and c.strip() for c in v)):
        spec.fail("columns", f"must be a list of {n} column names ({what}), got {v!r}")
    return _Col(key, list(v), factor, frame, kind)


def _parse_mapping(path: Path) -> dict:
    """The checked mapping: per group ``file``, ``time`` and its quantities (:class:`_Col`)."""
    ck = Checker(str(path), MappingError)
    _text, data = read_toml(path, str(path), MappingError)
    top = ck.section(data)
    top.keys(_TOP_KEYS)
    out = {"delimiter": top.string("delimiter", default=","), "time_system": top.string("time_system", default=""),
           "gps_week": top.integer("gps_week", 0, default=-1), "groups": {}}
    if len(out["delimiter"]) != 1 or out["delimiter"] in "\"\r\n":
        ck.fail("delimiter", f"{out['delimiter']!r}: must be one character (e.g. \",\", \";\", \"\\t\")")
    top.section("imu", required=True)
    for g in GROUPS:
        if g not in data:
            continue
        sec = top.section(g)
        keys = _GROUP_KEYS[g]
        sec.keys(("file", "time", *keys, *_EXTRA_KEYS[g]))
        grp = {"file": sec.string("file", default=None, nonempty=True), "cols": {}}
        if "time" not in sec:
            sec.fail("time", 'required (e.g. time = { column = "time_s", unit = "s" })')
        grp["time"] = _column_spec(sec, "time", "time", 1)
        for name, (quantity, width, required) in keys.items():
            if name in sec:
                grp["cols"][name] = _column_spec(sec, name, quantity, width)
            elif required:
                sec.fail(name, "required" + (" (a table: column(s), unit" + (", frame" if width == 3 else "") + ")"
                                             if quantity != "attitude" else " (kind euler or quaternion, columns...)"))
        if g == "imu":
            inc, rate = "dtheta" in grp["cols"] or "dv" in grp["cols"], "gyro" in grp["cols"] or "acc" in grp["cols"]
            if inc == rate or (inc and not ("dtheta" in grp["cols"] and "dv" in grp["cols"])) or (
                    rate and not ("gyro" in grp["cols"] and "acc" in grp["cols"])):
                sec.fail(None, "give either increments (dtheta and dv) or rates (gyro and acc)")
            grp["frame"] = sec.string("frame", choices=BODY_FRAMES)
            grp["rate_hz"] = sec.number("rate_hz", 0.0, lo_open=True, default=None)
        if g == "reference":
            grp["label"] = sec.string("label", nonempty=True)
        out["groups"][g] = grp
    return out


# --------------------------------------------------------------------------------------------
# The CSV files
# --------------------------------------------------------------------------------------------


def _header(path: Path, delimiter: str) -> tuple[list[str], int]:
    """The column names of the first non-blank line, and how many lines it takes to pass it."""
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            for number, line in enumerate(fh, 1):
                if line.strip():
                    return [c.strip().strip('"').strip() for c in line.rstrip("\r\n").split(delimiter)], number
    except UnicodeDecodeError as exc:
        raise LogError(f"{path}: not UTF-8 text (byte {exc.start}); give the CSV file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot be read ({exc.strerror or exc}); check the path") from None
    raise LogError(f"{path}: empty; give a CSV file with a header line of column names")


#: What an empty field reads as (-2^1023: no log holds it; a literal "nan" stays NaN).
EMPTY = -(2.0**1023)


def _numbers(path: Path, delimiter: str, skip: int, usecols) -> np.ndarray:
    """The CSV's numbers in the columns ``usecols`` (n, k); an empty field is :data:`EMPTY`."""
    try:
        return load_numbers(path, delimiter=delimiter, skiprows=skip, usecols=usecols, empty=EMPTY,
                            fix="a CSV file for import holds one header line, then numbers (empty fields allowed)")
    except TextTableError as exc:
        raise LogError(str(exc)) from None


class _File:
    """A CSV file: its header; the columns the groups asked for (:meth:`index`), read once (:attr:`data`)."""

    def __init__(self, path: Path, delimiter: str):
        self.path, self.delimiter = path, delimiter
        self.names, self.skip = _header(path, delimiter)
        self._wanted: dict[int, int] = {}
        self._data = None

    def index(self, ck: Checker, key: str, name: str) -> int:
        """Ask for column ``name`` (``key``: the mapping key naming it); its column in :attr:`data`."""
        if name not in self.names:
            shown = ", ".join(self.names[:12]) + (", ..." if len(self.names) > 12 else "")
            ck.fail(key, f"column {name!r} is not in the header of {self.path.name} ({shown}); correct the name")
        i = self.names.index(name)
        return self._wanted.setdefault(i, len(self._wanted))

    @property
    def data(self) -> np.ndarray:
        """The asked-for columns, in the order asked (n, k)."""
        if self._data is None:
            order = sorted(self._wanted)
            a = _numbers(self.path, self.delimiter, self.skip, order)
            self._data = a[:, [order.index(i) for i in sorted(self._wanted, key=self._wanted.get)]]
        return self._data


def _resolve(name: str | None, key: str, sources: list[Path], mapping: Path, ck: Checker) -> Path:
    files = [p for p in sources if p.is_file()]
    if name is None:
        if len(files) == 1:
            return files[0]
        ck.fail(key, "required (the group's CSV file) when the SOURCE is not one file")
    for p in files:
        if p.name == Path(name).name or p == Path(name):
            return p
    for d in [p for p in sources if p.is_dir()] + [mapping.parent]:
        if (d / name).is_file():
            return d / name
    ck.fail(key, f"{name!r}: no such SOURCE file, nor beside the mapping ({mapping.parent / name}); check the name")


# --------------------------------------------------------------------------------------------
# Groups -> records
# --------------------------------------------------------------------------------------------


def _body_to_rfu(a: np.ndarray, frame: str) -> np.ndarray:
    if frame == "RFU":
        return a
    if frame == "FRD":
        return rfu_to_frd(a)
    return np.stack([-a[:, 1], a[:, 0], a[:, 2]], axis=-1)  # FLU: right = -left


def _nav_to_enu(a: np.ndarray, frame: str, sigma: bool = False) -> np.ndarray:
    if frame == "ENU":
        return a
    out = rfu_to_frd(a)  # NED -> ENU, the same permutation
    return np.abs(out) if sigma else out


def _columns(f: _File, grp: dict, ck: Checker, gname: str) -> dict:
    """The group's quantity -> its columns in ``f.data`` (asked for now, read later, once per file)."""
    cols = {"time": grp["time"], **grp["cols"]}
    return {k: [f.index(ck, c.key + (".column" if len(c.columns) == 1 else ".columns"), n) for n in c.columns]
            for k, c in cols.items()}


def _rows(f: _File, grp: dict, idx: dict, gname: str) -> dict:
    """The group's quantities (SI, the file's frames) at its rows: those where its required
    columns besides the time are filled (all of them and the time: a row with some empty is an
    error). An empty optional column is NaN; a NaN in a required one is an error."""
    required = {"time", *(k for k, (_q, _w, req) in _GROUP_KEYS[gname].items() if req)}
    if gname == "imu":
        required |= set(grp["cols"])
    cols = {"time": grp["time"], **grp["cols"]}
    need = sorted({i for k in required for i in idx[k]})
    data = f.data
    filled = data[:, need] != EMPTY
    own = [need.index(i) for i in sorted({i for k in required - {"time"} for i in idx[k]} - set(idx["time"]))]
    rows = filled[:, own].any(axis=1)  # the time column may be every group's
    partial = rows & ~filled.all(axis=1)
    if partial.any():
        r = int(np.argmax(partial))
        col = _col_name(f, grp, idx, need[int(np.argmax(~filled[r]))])
        raise LogError(f"{f.path}: line {data_line(f.path, r, f.skip, f.delimiter)}: no number in column {col!r} ({gname}); "
                       "fill or remove that line (a line of another group leaves all of this group's columns empty)")
    sel = data[rows]
    bad = ~np.isfinite(sel[:, need]).all(axis=1)
    if bad.any():
        r = int(np.flatnonzero(rows)[int(np.argmax(bad))])
        col = _col_name(f, grp, idx, need[int(np.argmax(~np.isfinite(data[r, need])))])
        raise LogError(f"{f.path}: line {data_line(f.path, r, f.skip, f.delimiter)}: column {col!r} ({gname}) is not a "
                       "number (NaN or inf); remove or repair that line")
    out = {}
    for k, c in cols.items():
        a = sel[:, idx[k]]
        out[k] = np.where(a == EMPTY, np.nan, a) * c.factor
    if not rows.all():
        out["_note"] = f"{gname}: {int(rows.sum())} of {rows.size} lines of {f.path.name} (the others are another group's)"
    return out


def _col_name(f: _File, grp: dict, idx: dict, j: int) -> str:
    """The CSV name of column ``j`` of ``f.data``."""
    cols = {"time": grp["time"], **grp["cols"]}
    for k, c in cols.items():
        if j in idx[k]:
            return c.columns[idx[k].index(j)]
    return f"#{j}"


def _imu(v: dict, grp: dict, rate_hz, notes: list) -> ImuRecord:
    t = v["time"][:, 0]
    frame = grp["frame"]
    if "dtheta" in v:
        dth, dv = v["dtheta"], v["dv"]
    else:
        dt = np.diff(t)
        rate = rate_hz or grp["rate_hz"] or (1.0 / float(np.median(dt)) if len(dt) else None)
        if not rate:
            raise LogError("the IMU has one row: give a longer log")
        interval = np.concatenate([[1.0 / rate], dt])[:, None]
        dth, dv = v["gyro"] * interval, v["acc"] * interval
        notes.append(f"IMU given as rates: increments = rate * interval (the interval that ends at each sample; "
                     f"first row: the nominal 1/{rate:g} s)")
    if frame != "RFU":
        notes.append(f"IMU body frame {frame} -> Right-Forward-Up")
    return ImuRecord(t_s=t, dtheta_b=_body_to_rfu(dth, frame), dv_b=_body_to_rfu(dv, frame), rate_hz=rate_hz or grp["rate_hz"])


def _check_lat(lat_rad: np.ndarray, col: _Col, ck: Checker) -> None:
    if np.abs(lat_rad).max() > math.pi / 2 + 1e-9:
        ck.fail(col.key + ".unit", f"latitudes reach {np.abs(lat_rad).max() / col.factor:g} {col.unit}, beyond 90 deg; "
                                   "check the unit (deg against rad)")


def _gnss(v: dict, grp: dict, ck: Checker) -> GnssRecord:
    c = grp["cols"]
    lat = v["lat"][:, 0]
    _check_lat(lat, c["lat"], ck)
    g = GnssRecord(t_s=v["time"][:, 0], lat_rad=lat, lon_rad=v["lon"][:, 0], h_m=v["h"][:, 0])
    if "velocity" in v:
        g.v_n = _nav_to_enu(v["velocity"], c["velocity"].frame)
    if "sigma_pos" in v:
        g.sigma_pos_n = _nav_to_enu(v["sigma_pos"], c["sigma_pos"].frame, sigma=True)
    if "sigma_vel" in v:
        g.sigma_vel_n = _nav_to_enu(v["sigma_vel"], c["sigma_vel"].frame, sigma=True)
    if "quality" in v:
        g.quality = v["quality"][:, 0]
    if "n_sat" in v:
        g.n_sat = v["n_sat"][:, 0]
    return g


def _reference(v: dict, grp: dict, ck: Checker) -> ReferenceRecord:
    c = grp["cols"]
    lat = v["lat"][:, 0]
    _check_lat(lat, c["lat"], ck)
    att = c["attitude"]
    a = v["attitude"]
    if att.kind == "euler":
        q = q_nb_from_ned_euler_fast(a[:, 0], a[:, 1], a[:, 2])
    else:
        norm = np.linalg.norm(a, axis=1)
        if (np.abs(norm - 1.0) > 1e-3).any():
            r = int(np.argmax(np.abs(norm - 1.0) > 1e-3))
            ck.fail(att.key, f"row {r + 1}: the quaternion's norm is {norm[r]:.6f}, not 1: are the columns w, x, y, z?")
        q = a / norm[:, None]
        if att.frame == "ned-frd":
            q = dcm_to_q(_T @ q_to_dcm(q) @ _T)
    return ReferenceRecord(t_s=v["time"][:, 0], lat_rad=lat, lon_rad=v["lon"][:, 0], h_m=v["h"][:, 0],
                           v_n=_nav_to_enu(v["velocity"], c["velocity"].frame), q_nb=q, label=grp["label"])


#: The mapping a ``flightnav export csv`` directory carries (the worked example of docs/interop.md).
MAPPING_NAME = "mapping.toml"
FLIGHTNAV_MAPPING = """# flightnav's own csv export, read back (docs/interop.md)
[imu]
file = "imu.csv"
frame = "RFU"
time = { column = "time_s", unit = "s" }
dtheta = { columns = ["dtheta_b_r_rad", "dtheta_b_f_rad", "dtheta_b_u_rad"], unit = "rad" }
dv = { columns = ["dv_b_r_m_s", "dv_b_f_m_s", "dv_b_u_m_s"], unit = "m/s" }

[gnss]
file = "gnss.csv"
time = { column = "time_s", unit = "s" }
lat = { column = "lat_deg", unit = "deg" }
lon = { column = "lon_deg", unit = "deg" }
h = { column = "h_m", unit = "m" }
velocity = { columns = ["v_e_m_s", "v_n_m_s", "v_u_m_s"], unit = "m/s", frame = "ENU" }
sigma_pos = { columns = ["sigma_pos_e_m", "sigma_pos_n_m", "sigma_pos_u_m"], unit = "m", frame = "ENU" }
sigma_vel = { columns = ["sigma_vel_e_m_s", "sigma_vel_n_m_s", "sigma_vel_u_m_s"], unit = "m/s", frame = "ENU" }

[reference]
file = "truth.csv"
label = "truth (flightnav simulation)"
time = { column = "time_s", unit = "s" }
lat = { column = "lat_deg", unit = "deg" }
lon = { column = "lon_deg", unit = "deg" }
h = { column = "h_m", unit = "m" }
velocity = { columns = ["v_e_m_s", "v_n_m_s", "v_u_m_s"], unit = "m/s", frame = "ENU" }
attitude = { kind = "quaternion", columns = ["q_nb_w", "q_nb_x", "q_nb_y", "q_nb_z"], frame = "enu-rfu" }
"""


def read(sources, *, config=None, mapping=None, rate_hz=None) -> MeasuredLog:
    """Read CSV files through a mapping (module docstring) as a :class:`MeasuredLog`.

    Raises :class:`LogError` (one line naming the file or the mapping key, the problem and the fix).
    """
    if mapping is None:  # a directory written by `flightnav export csv` carries its own mapping
        own = [Path(s) / MAPPING_NAME for s in sources if Path(s).is_dir() and (Path(s) / MAPPING_NAME).is_file()]
        if len(own) != 1:
            raise LogError("csv needs --mapping MAP.toml: which column is what, its unit and frame (docs/interop.md "
                           f"has the keys and an example; a flightnav csv export directory has its own {MAPPING_NAME})")
        mapping = own[0]
    if config is not None:
        raise LogError("--config is for kf-gins; csv takes --mapping MAP.toml")
    mapping = Path(mapping)
    sources = [Path(s) for s in sources]
    ck = Checker(str(mapping), MappingError)
    try:
        m = _parse_mapping(mapping)
        files: dict[Path, _File] = {}
        per_group = {}
        for g, grp in m["groups"].items():
            p = _resolve(grp["file"], f"{g}.file", sources, mapping, ck)
            key = p.resolve()
            if key not in files:
                files[key] = _File(p, m["delimiter"])
            per_group[g] = files[key]
        used = {p.resolve() for p in files}
        for p in sources:
            if p.is_file() and p.resolve() not in used:
                raise LogError(f"{p}: no group of {mapping.name} reads it; name it in a group's file (or leave it out)")
        notes = [f"read through the mapping {mapping.name}"]
        idx = {g: _columns(per_group[g], grp, ck, g) for g, grp in m["groups"].items()}
        values = {g: _rows(per_group[g], grp, idx[g], g) for g, grp in m["groups"].items()}
        notes += [v.pop("_note") for v in values.values() if "_note" in v]
        log = MeasuredLog(imu=_imu(values["imu"], m["groups"]["imu"], rate_hz, notes), source_format="csv",
                          time_system=m["time_system"] or "as the CSV files give them", gps_week=m["gps_week"])
        if "gnss" in values:
            log.gnss = _gnss(values["gnss"], m["groups"]["gnss"], ck)
        if "baro" in values:
            log.baro = BaroRecord(t_s=values["baro"]["time"][:, 0], h_m=values["baro"]["h"][:, 0])
        if "reference" in values:
            log.reference = _reference(values["reference"], m["groups"]["reference"], ck)
    except MappingError as exc:
        raise LogError(f"{exc}; docs/interop.md (Import csv) has the mapping's keys") from None
    log.notes = notes
    log.source_files = [f.path.name for f in files.values()] + [mapping.name]
    return log
