"""Reading a finished flight file: :func:`open_flight`, :class:`Flight`, :func:`info`.

:func:`open_h5` opens any flight file (finished or ``.part``) with every failure as a one-line
:class:`FlightFileError`, after :func:`check_size` refused a file shorter than its HDF5
superblock says; :func:`check_format` checks the format attributes.
"""

from __future__ import annotations

import math
import os
import pathlib
from typing import Any

import h5py
import numpy as np

from .lock import check_not_written
from .schema import (
    FORMAT,
    FORMAT_VERSION,
    IMU_KINDS,
    MEASURED_REQUIRED,
    MEASURED_SCHEMA,
    SCHEMA,
    FlightFileError,
    h5err,
    part_path,
)

__all__ = ["Flight", "open_flight", "info"]

def attr_value(v: Any) -> Any:
    """HDF5 attribute -> plain Python value."""
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def _attrs(obj) -> dict[str, Any]:
    return {k: attr_value(v) for k, v in obj.attrs.items()}


RECOVER_HINT = "run `flightnav recover {p}` to make a finished file of it"


def open_h5(p: pathlib.Path, *, swmr: bool = False) -> h5py.File:
    """Open ``p`` read-only, translating every failure into a one-line FlightFileError."""
    if not p.exists():
        hint = ""
        part = part_path(p)
        if part.exists():
            hint = f"; {part} exists, the run did not finish: run `flightnav recover {part}`"
        raise FlightFileError(f"{p}: no such flight file; check the path{hint}")
    if p.is_dir():
        raise FlightFileError(f"{p}: is a directory, not a flight file; pass the .h5 file")
    check_size(p)
    try:
        return h5py.File(p, "r", swmr=swmr) if swmr else h5py.File(p, "r")
    except OSError as exc:
        text = h5err(exc)
        low = text.lower()
        if "signature not found" in low:
            raise FlightFileError(f"{p}: is not an HDF5 file, so not a flightnav flight file; "
                                  f"pass a .h5 file written by flightnav") from None
        if "truncated" in low:
            raise FlightFileError(f"{p}: is truncated (shorter than its HDF5 header says); "
                                  f"copy the file again from its source") from None
        if "already open for write" in low or "consistency flags" in low:
            raise FlightFileError(f"{p}: is an unfinished flight file, its writer was killed; "
                                  + RECOVER_HINT.format(p=p)) from None
        if "permission denied" in low:
            raise FlightFileError(f"{p}: cannot be read (permission denied); fix its permissions") from None
        raise FlightFileError(f"{p}: cannot be opened as HDF5 ({text}); "
                              f"the file is corrupt, copy it again from its source") from None


def check_format(f: h5py.File, p: pathlib.Path) -> int:
    """Check the ``format`` and ``format_version`` attributes; return the version."""
    fmt = attr_value(f.attrs.get("format", None))
    if fmt != FORMAT:
        raise FlightFileError(
            f"{p}: is an HDF5 file but not a flightnav flight file (no format = {FORMAT!r} attribute); "
            f"pass a file written by flightnav")
    version = attr_value(f.attrs.get("format_version", None))
    if not isinstance(version, int):
        raise FlightFileError(f"{p}: has no valid format_version attribute ({version!r}); the file is damaged, copy it again")
    if version > FORMAT_VERSION:
        raise FlightFileError(
            f"{p}: is flight file format version {version}, this flightnav reads versions 1 to {FORMAT_VERSION}; "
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
        ``/pilot`` attributes (``source``); empty for a measured flight.
    kind : str
        ``"error-free"`` (a simulated flight: exact increments and the truth) or ``"measured"``
        (format version 2: recorded increments, fixes, heights and an optional reference).
    schema : dict
        The schema of its kind (:data:`SCHEMA` or :data:`MEASURED_SCHEMA`).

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
        self.pilot_attrs = _attrs(f["pilot"]) if "pilot" in f else {}
        self.kind = str(self.attrs.get("imu_kind", "error-free"))
        self.schema = MEASURED_SCHEMA if self.kind == "measured" else SCHEMA
        self._names = tuple(f"{g}/{c.name}" for g, cols in self.schema.items() if g in f for c in cols)
        m = f.get("imu_model")
        self.imu_model = _attrs(m) if m is not None else {}

    @property
    def measured(self) -> bool:
        """True for a recorded flight (measured increments, no truth)."""
        return self.kind == "measured"

    @property
    def names(self) -> tuple[str, ...]:
        """Dataset names in the file, e.g. ``"truth/v_n"`` (those of its kind's schema)."""
        return self._names

    def has(self, group: str) -> bool:
        """Whether the file has ``group`` (e.g. ``"gnss"``, ``"reference"``)."""
        return any(n.startswith(group.strip("/") + "/") for n in self._names)

    def group(self, group: str) -> dict[str, np.ndarray]:
        """Every dataset of ``group`` read whole: name -> array (``{}`` if the file lacks it)."""
        return {n.split("/", 1)[1]: self.dataset(n) for n in self._names if n.startswith(group + "/")}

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
            raise FlightFileError(f"{self.path}: reading {_norm(name)} failed ({h5err(exc)}); "
                                  f"the file is corrupt, copy it again from its source") from None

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
        t, kinds, details = (self.dataset(f"events/{n}").tolist() for n in ("time_s", "kind", "detail"))
        return list(zip(t, kinds, details, strict=True))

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
        check_not_written(p, "wait for the run to end, then open the file it saves")
        raise FlightFileError(f"{p}: is an unfinished flight file (.part) left by a run that did not close; "
                              + RECOVER_HINT.format(p=p))
    f = open_h5(p)
    try:
        version = check_format(f, p)
        if "complete" not in f.attrs:
            raise FlightFileError(f"{p}: is an unfinished flight file (no completion record); " + RECOVER_HINT.format(p=p))
        kind = attr_value(f.attrs.get("imu_kind", "error-free")) if version >= 2 else "error-free"
        if kind not in IMU_KINDS:
            raise FlightFileError(f"{p}: has imu_kind {kind!r}, expected one of {', '.join(IMU_KINDS)}; "
                                  "the file is damaged, copy it again from its source")
        schema = MEASURED_SCHEMA if kind == "measured" else SCHEMA
        for g, cols in schema.items():
            if kind == "measured" and g not in MEASURED_REQUIRED and g not in f:
                continue
            for c in cols:
                if f"{g}/{c.name}" not in f:
                    raise FlightFileError(f"{p}: lacks the dataset /{g}/{c.name}; "
                                          f"the file is damaged, copy it again from its source")
        if kind == "measured":
            rows = {g: {f[f"{g}/{c.name}"].shape[0] for c in cols} for g, cols in schema.items() if g in f}
            for g, counts in rows.items():
                if len(counts) > 1:
                    raise FlightFileError(f"{p}: the datasets of /{g} have different row counts ({sorted(counts)}); "
                                          "the file is damaged, write it again with flightnav import")
        return Flight(f, p)
    except FlightFileError:
        f.close()
        raise
    except (OSError, KeyError, RuntimeError) as exc:
        f.close()
        raise FlightFileError(f"{p}: cannot be read ({h5err(exc)}); the file is corrupt, copy it again from its source") from None


def info(path) -> dict[str, Any]:
    """Summarize a flight file.

    Returns
    -------
    dict
        ``path, format_version, flightnav_version, jsbsim_version, created_utc, aircraft,
        scenario_name, seed, sim_rate_hz, imu_rate_hz, pilot_rate_hz, duration_s, samples,
        imu_samples, pilot_samples, imu_kind, gnss_fixes, baro_samples, reference (its label or
        None), source_format, events, complete (bool), end_reason, end_detail, file_size_bytes`` and ``start`` = ``{lat_deg, lon_deg, alt_m, heading_deg,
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
            "pilot_samples": fl.shape("pilot/time_s")[0] if fl.has("pilot") else 0,
            "imu_kind": fl.kind,
            "gnss_fixes": fl.shape("gnss/time_s")[0] if fl.has("gnss") else 0,
            "baro_samples": fl.shape("baro/time_s")[0] if fl.has("baro") else 0,
            "reference": (a.get("reference_label") or "reference") if fl.has("reference") else
                         ("truth (simulation)" if fl.has("truth") else None),
            "source_format": a.get("source_format"),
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


def check_size(p: pathlib.Path) -> None:
    """Refuse a file shorter than its HDF5 superblock says, before HDF5 opens it: HDF5 refuses
    it in a plain open, but in a SWMR read (what :func:`recover` uses) it skips that check and
    then retries its reads past the end for ever."""
    got = _superblock_eof(p)
    if got is not None and got[0] < got[1]:
        size, eof = got
        what = "copy it again from its source, with its journal segments" if p.name.endswith(".part") else \
            "copy the file again from its source"
        raise FlightFileError(f"{p}: is truncated ({size} bytes, its HDF5 header says {eof}); {what}")
