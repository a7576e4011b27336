"""``flightnav export FORMAT FLIGHT -o DIR``: a flight in a peer tool's format, built aside and moved in whole.

:func:`export` streams the flight through the sensor stage (:class:`.common.SensorRun`), lets the
format's writer (:data:`EXPORTERS`) fill a staging directory beside ``DIR``, writes
``README.md`` (what was done: command, flight, sensors, seeds, frames, units, caveats) and moves
the directory into place with one rename. A failed export leaves ``DIR`` as it was.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
from pathlib import Path

from . import csvfmt, gnssinssim, kfgins, psins, tracks
from .common import ExportError, SensorRun

__all__ = ["EXPORTERS", "README_NAME", "GRAVITY_CAVEAT", "export", "check_output_dir"]

#: Writer per format: ``write(run, out_dir, **options) -> README lines``.
EXPORTERS = {"kf-gins": kfgins.write, "psins": psins.write, "csv": csvfmt.write, "kml": tracks.write_kml,
             "gpx": tracks.write_gpx, "gnss-ins-sim": gnssinssim.write}
README_NAME = "README.md"
GRAVITY_CAVEAT = (
    "Gravity: flightnav's IMU increments are made by inverting its own strapdown (Somigliana normal gravity with a "
    "second-order free-air term, nav.earth.gravity_magnitude; docs/peer-checks.md), so a peer tool navigating them "
    "with its own gravity model differs by about 1-2e-5 m/s^2 vertically (a slow height drift in a free vertical "
    "channel, absorbed by the accelerometer bias states of an integrated filter)."
)


def check_output_dir(out_dir, force: bool) -> None:
    """Refuse a file, or a non-empty directory without ``force`` (one-line :class:`ExportError`)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ExportError(f"-o {out}: exists and is not a directory; name a directory")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise ExportError(f"-o {out}: is not empty; name a new or empty directory, or pass --force to replace it")


@contextlib.contextmanager
def _staged_dir(out: Path, force: bool):
    """A new directory beside ``out``, moved into its place when the block ends normally.

    (The report's :func:`app.report.staged_report` only replaces a previous report; an export
    with ``--force`` replaces any directory, so it has its own two renames.)
    """
    check_output_dir(out, force)
    out.parent.mkdir(parents=True, exist_ok=True)
    tag = f"{os.getpid()}-{secrets.token_hex(4)}"
    tmp = out.parent / f".{out.name}.tmp-{tag}"
    os.mkdir(tmp)
    try:
        yield tmp
        check_output_dir(out, force)
        old = out.parent / f".{out.name}.old-{tag}"
        if out.exists():
            os.rename(out, old)
        os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old.exists():
        shutil.rmtree(old, ignore_errors=True)


def export(fmt: str, flight_path, out_dir, *, imu=None, gnss=None, seed=None, force: bool = False,
           gnss_velocity: bool = False, command: str = "") -> list[Path]:
    """Export a flight file as ``fmt`` into ``out_dir``; returns the files written (README first).

    Raises :class:`ExportError` (one line) for a bad format, directory, flight or sensor choice.
    """
    if fmt not in EXPORTERS:
        raise ExportError(f"format {fmt!r}: allowed: {', '.join(EXPORTERS)}")
    if gnss_velocity and fmt != "kf-gins":
        raise ExportError(f"--gnss-velocity: only for kf-gins (the {fmt} export always has the velocity)")
    out = Path(out_dir)
    check_output_dir(out, force)
    try:
        with SensorRun(flight_path, imu=imu, gnss=gnss, seed=seed) as run, _staged_dir(out, force) as tmp:
            lines = EXPORTERS[fmt](run, tmp, gnss_velocity=gnss_velocity)
            (tmp / README_NAME).write_text(_readme(fmt, run, command, lines), encoding="utf-8")
            names = sorted(p.name for p in tmp.iterdir())
    except OSError as exc:
        raise ExportError(f"-o {out}: writing the export failed ({exc.strerror or exc}); nothing was changed there: "
                          "free some space or choose another directory") from None
    return [out / README_NAME] + [out / n for n in names if n != README_NAME]


def _readme(fmt: str, run: SensorRun, command: str, format_lines: list[str]) -> str:
    a = run.attrs
    sensors = ", ".join(f"{k} `{run.choice[k]}` (from {run.sources[k]})" for k in ("imu", "gnss", "initial_errors"))
    seeds = ", ".join(f"{k} {v}" for k, v in sorted(run.seeds.items()))
    outages = ", ".join(f"{s:g}-{e:g} s" for s, e in run.outages_s) or "none"
    lines = [
        f"# flightnav export: {fmt}",
        "",
        f"- Command: `{command}`" if command else "- Command: (Python API)",
        f"- Flight: `{run.flight.path.name}` (scenario {a.get('scenario_name', '')!s}, aircraft {a.get('aircraft', '')!s}, "
        f"created {a.get('created_utc', 'unknown')!s}, IMU {1.0 / run.ts:g} Hz, {run.source.duration_s:g} s exported: whole "
        "SINS updates, an odd last increment left out)",
        f"- Sensors: {sensors}; the BDII outages of the flight's events: {outages}",
        (f"- Measured flight (imported from {a.get('source_format', '')!s}): the recorded increments and fixes are written "
         f"as they are (no error drawn), its reference ({a.get('reference_label', '')!s}) as the truth; the navigation "
         f"starts at {run.start_method}." if run.measured else
         f"- Seeds: {run.seed_text}: {seeds}. The sensor errors are drawn by flightnav's models exactly as "
         "`flightnav replay` draws them with these seeds, so the export is reproducible."),
        "- Frames and units: flightnav's are navigation East-North-Up, body Right-Forward-Up, SI "
        "(flightnav/nav/__init__.py); each file's frames and units are listed below and in docs/interop.md.",
        f"- {GRAVITY_CAVEAT}",
        "",
        *format_lines,
        "",
    ]
    return "\n".join(lines)
