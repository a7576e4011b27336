"""``flightnav import FORMAT SOURCE... -o FLIGHT.h5``: a foreign log as a measured flight file.

Each format's module has ``read(sources, *, config=None, mapping=None, rate_hz=None) ->
MeasuredLog`` (:class:`flightnav.app.flightfile.MeasuredLog`): it reads the files, converts them
to flightnav's frames and units at this edge (ENU / Right-Forward-Up, SI; docs/interop.md has
every column table) and raises :class:`.common.LogError` (one line) for a log it cannot use.
:func:`import_log` then writes the version-2 flight file atomically (docs/flight-file.md).
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path

from .common import LogError

__all__ = ["IMPORTERS", "import_log", "summary_lines"]

#: Format -> (module of this package, what it reads). Modules are imported when used.
IMPORTERS = {
    "kf-gins": ("kfgins", "KF-GINS text files: IMU, GNSS (7 or 13 columns), a reference .nav; or its kf-gins.yaml"),
    "navego": ("navego", "NaveGo MATLAB .mat files with the structures imu, gnss and ref"),
    "ulog": ("ulog", "a PX4 ULog (.ulg): sensor_combined or vehicle_imu, GPS, baro, the vehicle EKF as reference"),
    "csv": ("csvfmt", "CSV files described by a TOML mapping (--mapping): IMU, GNSS, reference"),
}


def reader(fmt: str):
    """The ``read`` function of a format."""
    if fmt not in IMPORTERS:
        raise LogError(f"import format {fmt!r}: allowed: {', '.join(IMPORTERS)}")
    module = importlib.import_module(f"{__package__}.{IMPORTERS[fmt][0]}")
    return module.read


def import_log(fmt: str, sources, out, *, config=None, mapping=None, rate_hz=None, force: bool = False):
    """Read ``sources`` as ``fmt`` and write the measured flight file ``out``; return ``(path, log)``.

    Raises :class:`LogError` (one line) for a log that cannot be used or an output that is taken.
    """
    from ..flightfile import FlightFileError, write_measured

    out = Path(out)
    if out.exists() and not force:
        raise LogError(f"-o {out}: exists; choose another name, or pass --force to replace it")
    paths = [Path(s) for s in sources]
    for p in paths:
        if not p.exists():
            raise LogError(f"{p}: no such file or directory; check the path")
    for p, what in ((config, "--config"), (mapping, "--mapping")):
        if p is not None and not Path(p).is_file():
            raise LogError(f"{what} {p}: no such file; check the path")
    read = reader(fmt)
    try:
        log = read(paths, config=None if config is None else Path(config), mapping=None if mapping is None else Path(mapping),
                   rate_hz=rate_hz)
    except FlightFileError as exc:
        raise LogError(str(exc)) from None
    if not log.source_format:
        log.source_format = fmt
    if not log.source_files:
        log.source_files = [p.name for p in paths]
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        path = write_measured(out, log, overwrite=force)
    except FlightFileError as exc:
        raise LogError(f"{', '.join(p.name for p in paths)}: {exc}") from None
    return path, log


def summary_lines(log) -> list[str]:
    """What was imported, a line per record (for the command's output)."""
    imu = log.imu
    n = len(imu.t_s)
    span = float(imu.t_s[-1] - imu.t_s[0]) if n else 0.0
    rate = imu.rate_hz if imu.rate_hz else (n - 1) / span if span > 0 else math.nan
    lines = [f"imu: {n} samples over {span:.1f} s ({rate:.6g} Hz), measured increments"]
    if log.gnss is not None:
        lines.append(f"gnss: {len(log.gnss.t_s)} fixes")
    if log.baro is not None:
        lines.append(f"baro: {len(log.baro.t_s)} heights")
    if log.reference is not None:
        lines.append(f"reference: {len(log.reference.t_s)} samples ({log.reference.label})")
    else:
        lines.append("reference: none (replay reports innovations, NIS and the filter's sigmas, not errors)")
    if log.imu_model_toml:
        lines.append(f"imu noise model: from {log.imu_model_origin or log.source_format}")
    lines.extend(log.notes)
    return lines
