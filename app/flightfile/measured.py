"""A recorded (measured) flight: what an importer hands over, and how it becomes a version-2 file.

An importer (:mod:`flightnav.app.interop`) converts a foreign log to flightnav's frames and units
at its edge and fills a :class:`MeasuredLog`: the measured IMU increments with a time per sample
(:class:`ImuRecord`), and where the source has them the receiver's fixes (:class:`GnssRecord`),
barometric heights (:class:`BaroRecord`) and a labelled reference trajectory
(:class:`ReferenceRecord`). Times are the source's own (any origin, s); :func:`write_measured`
checks everything, moves time 0 to the start of the first IMU interval (keeping the source's
origin in ``source_time_origin_s``) and writes a finished format-version-2 file atomically: to
``PATH.part``, then one rename, never replacing a file unless asked.

Frames and units are those of :mod:`flightnav.nav`: ENU navigation frame, Right-Forward-Up body,
quaternions wxyz (``q_nb`` takes b to n), rad, m, s, m/s. A data problem (a NaN in the IMU, times
that go backwards, a shape that does not fit) is a :class:`FlightFileError` whose one line names
the record, the row and the fix.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass, field

import h5py
import numpy as np

from ..text import one_line
from .lock import fsync, publish
from .schema import (
    CHUNK_ROWS,
    COMPRESSION,
    EVENT_CHUNK_ROWS,
    FORMAT,
    FORMAT_VERSION,
    LIBVER,
    MEASURED_SCHEMA,
    FlightFileError,
    _package_version,
    _utc_now,
    h5err,
    part_path,
)

__all__ = ["ImuRecord", "GnssRecord", "BaroRecord", "ReferenceRecord", "MeasuredLog", "write_measured",
           "MEASURED_ATTRS"]

_STR = h5py.string_dtype("utf-8")

#: Root attributes of a measured flight besides ``format``, ``format_version`` and the final ones.
MEASURED_ATTRS = ("flightnav_version", "created_utc", "imu_kind", "imu_rate_hz", "source_format", "source_files",
                  "source_time_origin_s", "source_time_system", "gps_week", "reference_label", "import_notes")


@dataclass
class ImuRecord:
    """Measured IMU increments (sensor errors included), one row per recorded sample.

    Attributes
    ----------
    t_s : (n,)
        End time of each sample's interval, s (source time; strictly increasing).
    dtheta_b, dv_b : (n, 3)
        Angle (rad) and velocity (m/s) increments over the interval, body Right-Forward-Up.
    rate_hz : float or None
        Nominal sample rate, Hz; None: from the median interval.
    dt_s : (n,) or None
        Length of each sample's integration interval, s, when the log records it (PX4's
        ``*_integral_dt``, ``delta_angle_dt``): then a replay knows exactly which span a sample
        after dropped ones covers. None (or NaN rows): unknown, the interval since the previous
        sample is taken (``docs/filter.md``).
    """

    t_s: np.ndarray
    dtheta_b: np.ndarray
    dv_b: np.ndarray
    rate_hz: float | None = None
    dt_s: np.ndarray | None = None


@dataclass
class GnssRecord:
    """Recorded receiver fixes. ``v_n``, the sigmas, ``quality`` and ``n_sat`` may be NaN (unknown).

    Attributes: ``t_s`` (m,) s; ``lat_rad, lon_rad`` (m,) rad; ``h_m`` (m,) m above the ellipsoid;
    ``v_n`` (m, 3) ENU m/s; ``sigma_pos_n`` (m, 3) ENU m; ``sigma_vel_n`` (m, 3) ENU m/s;
    ``quality``, ``n_sat`` (m,).
    """

    t_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray
    v_n: np.ndarray | None = None
    sigma_pos_n: np.ndarray | None = None
    sigma_vel_n: np.ndarray | None = None
    quality: np.ndarray | None = None
    n_sat: np.ndarray | None = None


@dataclass
class BaroRecord:
    """Recorded barometric heights: ``t_s`` (k,) s, ``h_m`` (k,) m."""

    t_s: np.ndarray
    h_m: np.ndarray


@dataclass
class ReferenceRecord:
    """A reference trajectory at its own rate, and what it is (``label``, e.g. "vehicle EKF",
    "post-processed RTK/INS", "truth (simulation)").

    Attributes: ``t_s`` (r,) s; ``lat_rad, lon_rad, h_m`` (r,); ``v_n`` (r, 3) ENU m/s;
    ``q_nb`` (r, 4) wxyz.
    """

    t_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray
    v_n: np.ndarray
    q_nb: np.ndarray
    label: str = "reference"


@dataclass
class MeasuredLog:
    """Everything an importer read from a log, in flightnav's frames and units.

    Attributes
    ----------
    imu : ImuRecord
    gnss, baro, reference : optional records
    source_format : str
        The importer, e.g. ``"kf-gins"``, ``"navego"``, ``"ulog"``, ``"csv"``.
    source_files : list of str
        The files read.
    time_system : str
        What the source's times are, e.g. "GPS seconds of week", "PX4 time since boot".
    gps_week : int
        GPS week of the source's times (-1: unknown or not GPS time).
    imu_model_toml : str or None
        A flightnav IMU sensor spec (TOML, the preset format of docs/sensors.md) describing
        the recorded IMU's noise, when the source has one; replay's default filter model.
    imu_model_origin : str
        Where that model came from (one line).
    notes : list of str
        One line each: what the importer did (dropped rows, assumed frames...), kept in the file.
    """

    imu: ImuRecord
    gnss: GnssRecord | None = None
    baro: BaroRecord | None = None
    reference: ReferenceRecord | None = None
    source_format: str = ""
    source_files: list = field(default_factory=list)
    time_system: str = "unknown"
    gps_week: int = -1
    imu_model_toml: str | None = None
    imu_model_origin: str = ""
    notes: list = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# Checks (a log's problems are the user's: FlightFileError, one line)
# --------------------------------------------------------------------------------------------


def _arr(x, n: int | None, width: int | None, what: str) -> np.ndarray:
    try:
        a = np.ascontiguousarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise FlightFileError(f"{what} is not numeric ({one_line(exc)}); check the log's columns") from None
    want = (n,) if width is None else (n, width)
    if a.ndim == 2 and width is None and a.shape[1] == 1:
        a = a[:, 0].copy()
    if a.shape != want and not (n is None and a.ndim == (1 if width is None else 2)):
        raise FlightFileError(f"{what} has shape {a.shape}, expected {want}; check the log's columns")
    return a


def _times(t, what: str) -> np.ndarray:
    t = _arr(t, None, None, f"{what} times")
    if t.size == 0:
        raise FlightFileError(f"{what} has no rows; import a log that holds {what} data")
    bad = ~np.isfinite(t)
    if bad.any():
        r = int(np.argmax(bad))
        raise FlightFileError(f"{what} time row {r} is not finite; remove that row from the log")
    d = np.diff(t)
    if (d <= 0).any():
        r = int(np.argmax(d <= 0)) + 1
        raise FlightFileError(f"{what} time row {r} ({t[r]:.6f} s) does not follow row {r - 1} ({t[r - 1]:.6f} s); "
                              f"the times must increase: sort the log or remove the repeated rows")
    return t


def _finite(a: np.ndarray, what: str, fix: str) -> None:
    fin = np.isfinite(a)
    if not fin.all():
        r = int(np.argmax(~fin if fin.ndim == 1 else ~fin.all(axis=1)))
        raise FlightFileError(f"{what} row {r} is not finite; {fix}")


def _opt(x, n: int, width: int | None, what: str) -> np.ndarray:
    if x is None:
        return np.full((n,) if width is None else (n, width), np.nan)
    return _arr(x, n, width, what)


def _check(log: MeasuredLog) -> tuple[dict[str, dict[str, np.ndarray]], float]:
    """The groups' arrays in schema order (source times) and the nominal IMU rate."""
    imu = log.imu
    t = _times(imu.t_s, "the IMU")
    n = t.size
    if n < 3:
        raise FlightFileError(f"the IMU has only {n} samples; a replay needs at least 3: import a longer log")
    dth = _arr(imu.dtheta_b, n, 3, "the IMU angle increments")
    dv = _arr(imu.dv_b, n, 3, "the IMU velocity increments")
    _finite(dth, "the IMU angle increments", "remove or repair that row in the log")
    _finite(dv, "the IMU velocity increments", "remove or repair that row in the log")
    rate = imu.rate_hz
    med = float(np.median(np.diff(t)))
    if rate is None:
        rate = 1.0 / med
    if not (np.isfinite(rate) and rate > 0):
        raise FlightFileError(f"the IMU rate {rate!r} Hz is not a positive number; give the log's IMU rate")
    if abs(med * rate - 1.0) > 0.25:
        raise FlightFileError(f"the IMU's median sample interval {med:g} s does not fit its rate {rate:g} Hz; "
                              f"give the log's true IMU rate")
    dt = _opt(imu.dt_s, n, None, "the IMU integration intervals")
    if (dt <= 0).any() or (dt > 1.0).any():
        r = int(np.argmax((dt <= 0) | (dt > 1.0)))
        raise FlightFileError(f"the IMU integration interval row {r} is {dt[r]:g} s; it must be in (0, 1] s "
                              "(check its unit: s, not us)")
    groups = {"imu": {"time_s": t, "dtheta_b": dth, "dv_b": dv, "dt_s": dt}}
    g = log.gnss
    if g is not None:
        tg = _times(g.t_s, "the GNSS")
        m = tg.size
        pos = {k: _arr(getattr(g, k), m, None, f"the GNSS {k}") for k in ("lat_rad", "lon_rad", "h_m")}
        for k, a in pos.items():
            _finite(a, f"the GNSS {k}", "drop fixes without a position from the log")
        if np.abs(pos["lat_rad"]).max() > np.pi / 2 + 1e-9:
            raise FlightFileError("the GNSS latitudes exceed 90 deg in magnitude; the importer expects them in "
                                  "the unit its column table says (check deg against rad)")
        groups["gnss"] = {"time_s": tg, **pos,
                          "v_n": _opt(g.v_n, m, 3, "the GNSS velocity"),
                          "sigma_pos_n": _opt(g.sigma_pos_n, m, 3, "the GNSS position sigmas"),
                          "sigma_vel_n": _opt(g.sigma_vel_n, m, 3, "the GNSS velocity sigmas"),
                          "quality": _opt(g.quality, m, None, "the GNSS quality"),
                          "n_sat": _opt(g.n_sat, m, None, "the GNSS satellite counts")}
        for k in ("sigma_pos_n", "sigma_vel_n"):
            s = groups["gnss"][k]
            if (s <= 0).any():
                r = int(np.argmax((s <= 0).any(axis=1)))
                raise FlightFileError(f"the GNSS {k} row {r} holds a sigma <= 0; sigmas must be positive (NaN: unknown)")
    b = log.baro
    if b is not None:
        tb = _times(b.t_s, "the barometer")
        hb = _arr(b.h_m, tb.size, None, "the barometric heights")
        _finite(hb, "the barometric heights", "drop that row from the log")
        groups["baro"] = {"time_s": tb, "h_m": hb}
    r = log.reference
    if r is not None:
        tr = _times(r.t_s, "the reference")
        k = tr.size
        ref = {"time_s": tr, **{c: _arr(getattr(r, c), k, None, f"the reference {c}") for c in ("lat_rad", "lon_rad", "h_m")},
               "v_n": _arr(r.v_n, k, 3, "the reference velocity"), "q_nb": _arr(r.q_nb, k, 4, "the reference attitude")}
        for c, a in ref.items():
            _finite(a, f"the reference {c}", "drop that row from the log")
        norm = np.linalg.norm(ref["q_nb"], axis=1)
        if (np.abs(norm - 1.0) > 1e-3).any():
            row = int(np.argmax(np.abs(norm - 1.0) > 1e-3))
            raise FlightFileError(f"the reference attitude row {row} is not a unit quaternion (norm {norm[row]:.6f}); "
                                  "the importer must give wxyz unit quaternions")
        ref["q_nb"] = ref["q_nb"] / norm[:, None]
        if not one_line(r.label):
            raise FlightFileError("the reference has no label; say what it is (e.g. 'vehicle EKF', 'post-processed INS')")
        groups["reference"] = ref
    return groups, float(rate)


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _create(g: h5py.Group, name: str, col, data: np.ndarray) -> None:
    rows = EVENT_CHUNK_ROWS if g.name == "/events" else CHUNK_ROWS
    tail = data.shape[1:]
    chunks = (max(1, min(rows, data.shape[0])),) + tail
    kw = COMPRESSION if col.compress else {}
    if col.kind == "str":
        ds = g.create_dataset(name, data=data, dtype=_STR, maxshape=(None,), chunks=chunks, **COMPRESSION)
    else:
        ds = g.create_dataset(name, data=data, maxshape=(None,) + tail, chunks=chunks, **kw)
    ds.attrs["unit"] = col.unit
    ds.attrs["frame"] = col.frame
    if col.width is not None:
        ds.attrs["columns"] = col.columns
    ds.attrs["description"] = col.description


def write_measured(path, log: MeasuredLog, *, overwrite: bool = False) -> pathlib.Path:
    """Check ``log`` and write it as a finished format-version-2 flight file; return its path.

    Time 0 of the file is the start of the first IMU interval (its end time minus one nominal
    interval); every group's times are shifted by the same ``source_time_origin_s``. Raises
    :class:`FlightFileError` (one line) for a bad log or a path that is taken (without
    ``overwrite``); nothing is left behind then, and no file is ever replaced unless asked.
    """
    path = pathlib.Path(path)
    if path.exists() and not overwrite:
        raise FlightFileError(f"{path}: exists; choose another output name, or pass --force to replace it")
    if path.is_dir():
        raise FlightFileError(f"{path}: is a directory; give a file name such as flight.h5")
    if not path.parent.is_dir():
        raise FlightFileError(f"{path.parent}: no such directory; create it or choose another output path")
    groups, rate = _check(log)
    origin = float(groups["imu"]["time_s"][0] - 1.0 / rate)
    for arrays in groups.values():
        arrays["time_s"] = arrays["time_s"] - origin
    t_imu = groups["imu"]["time_s"]
    duration = float(t_imu[-1])
    root = {
        "format": FORMAT, "format_version": np.int64(FORMAT_VERSION),
        "flightnav_version": _package_version(), "created_utc": _utc_now(),
        "imu_kind": "measured", "imu_rate_hz": np.float64(rate),
        "source_format": one_line(log.source_format) or "unknown",
        "source_files": "; ".join(str(s) for s in log.source_files),
        "source_time_origin_s": np.float64(origin), "source_time_system": one_line(log.time_system) or "unknown",
        "gps_week": np.int64(int(log.gps_week)),
        "reference_label": one_line(log.reference.label) if log.reference is not None else "",
        "import_notes": "\n".join(one_line(s) for s in log.notes if one_line(s)),
        "complete": np.int64(1), "end_reason": "imported",
        "end_detail": f"imported from {one_line(log.source_format) or 'a log'}",
        "duration_s": np.float64(duration), "samples": np.int64(t_imu.size),
    }
    part = part_path(path)
    try:
        if part.exists():
            part.unlink()
        with h5py.File(part, "w", libver=LIBVER) as f:
            for k, v in root.items():
                f.attrs[k] = v
            for gname, cols in MEASURED_SCHEMA.items():
                if gname == "events":
                    g = f.create_group("events")
                    for c in cols:
                        data = np.zeros(0) if c.kind == "f8" else np.zeros(0, dtype=object)
                        _create(g, c.name, c, data)
                    continue
                if gname not in groups:
                    continue
                g = f.create_group(gname)
                for c in cols:
                    _create(g, c.name, c, groups[gname][c.name])
                if gname == "reference":
                    g.attrs["label"] = root["reference_label"]
            f["imu"].attrs["method"] = "recorded"
            f["imu"].attrs["source"] = root["source_format"]
            if log.imu_model_toml:
                m = f.create_group("imu_model")
                m.attrs["toml"] = str(log.imu_model_toml)
                m.attrs["origin"] = one_line(log.imu_model_origin) or root["source_format"]
        fsync(part)
        return publish(part, path, overwrite)
    except OSError as exc:
        try:
            part.unlink()
        except OSError:
            pass
        raise FlightFileError(f"{path}: cannot be written ({h5err(exc)}); "
                              "check the disk space and the directory's permissions") from None
    except BaseException:
        try:
            part.unlink()
        except OSError:
            pass
        raise

