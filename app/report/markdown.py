"""The markdown report: ``report.md`` with its manifest, and report directories built aside and moved in whole.

:func:`write_report` writes ``report.md`` beside the figures: the summary table
(:func:`nav.metrics.run_summary`), the settings, the command that reproduces it, the images and,
on its last line, the manifest of the files the report made (:func:`report_files`).
:func:`staged_report` builds a report in a directory beside its target and moves it in whole,
replacing a previous report (:func:`check_report_dir` says which directories qualify).
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path
from typing import Iterable, Mapping

import numpy as np

from flightnav.nav.metrics import SUMMARY_KEYS

#: Display names and units of the summary keys of :func:`nav.metrics.run_summary`.
SUMMARY_NAMES = {
    "horizontal_position_error_m": "Horizontal position error (m)",
    "vertical_position_error_m": "Vertical position error, magnitude (m)",
    "velocity_error_m_s": "Velocity error, 3-D norm (m/s)",
    "attitude_error_deg": "Attitude error, total angle (deg)",
}


#: Default captions in report.md, by file stem (after any prefix).
FIGURE_CAPTIONS = {
    "fig4_position_error": "Fig. 4: longitude and latitude error",
    "fig5_velocity_error": "Fig. 5: east and north velocity error",
    "fig6_position_error": "Fig. 6: longitude and latitude error after filtering",
    "fig7_velocity_error": "Fig. 7: east and north velocity error after filtering",
    "height_error": "Height error",
    "attitude_error": "Attitude error (roll, pitch, heading)",
    "attitude_error_sins_bdii": "Attitude error (phi_E, phi_N, phi_U) after filtering, with the filter's 3-sigma",
    "sins_vs_sins_bdii_position": "Position error magnitude: pure SINS against SINS/BDII",
    "sins_vs_sins_bdii_velocity": "Velocity error magnitude: pure SINS against SINS/BDII",
    "gyro_errors": "Gyro errors: estimated against true",
    "accelerometer_errors": "Accelerometer errors: estimated against true",
    "innovations": "Filter innovations with their 3-sigma",
    "monte_carlo": "Monte Carlo: RMS error against filter sigma, average NEES",
}


def format_number(v) -> str:
    """How numbers appear in report.md: 4 significant digits (``f"{v:.4g}"``) for floats; None: n/a."""
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.4g}"
    return str(v)


def _cell(v) -> str:
    if isinstance(v, (list, tuple, np.ndarray)):
        s = "[" + ", ".join(format_number(x) for x in np.asarray(v).ravel().tolist()) + "]"
    else:
        s = format_number(v)
    return s.replace("|", "\\|").replace("\n", " ")


def _flatten(d: Mapping, prefix: str = "") -> list[tuple[str, object]]:
    out = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out += _flatten(v, key + ".")
        else:
            out.append((key, v))
    return out


def _is_stats(d) -> bool:
    return isinstance(d, Mapping) and {"rms", "max", "final"} <= set(d)


def _summary_table(summary: Mapping) -> list[str]:
    """Rows for {quantity: stats} or {solution: {quantity: stats}}."""
    nested = summary and all(isinstance(v, Mapping) and not _is_stats(v) for v in summary.values())
    lines = []
    if nested:
        lines += ["| solution | quantity | RMS | max | final |", "| --- | --- | ---: | ---: | ---: |"]
        for sol, q in summary.items():
            for key, st in _ordered(q):
                lines.append(f"| {_cell(sol)} | {_cell(SUMMARY_NAMES.get(key, key))} | {_cell(st['rms'])} | {_cell(st['max'])} "
                             f"| {_cell(st['final'])} |")
    else:
        lines += ["| quantity | RMS | max | final |", "| --- | ---: | ---: | ---: |"]
        for key, st in _ordered(summary):
            lines.append(f"| {_cell(SUMMARY_NAMES.get(key, key))} | {_cell(st['rms'])} | {_cell(st['max'])} "
                         f"| {_cell(st['final'])} |")
    return lines


def _ordered(q: Mapping):
    keys = [k for k in SUMMARY_KEYS if k in q] + [k for k in q if k not in SUMMARY_KEYS]
    for k in keys:
        if not _is_stats(q[k]):
            raise ValueError(f"summary entry {k!r} is not a {{'rms', 'max', 'final'}} dict")
        yield k, q[k]


def _default_caption(stem: str) -> str:
    for key, cap in FIGURE_CAPTIONS.items():
        if stem.endswith(key):
            return cap
    return stem.replace("_", " ")


def write_report(
    out_dir,
    figures: Iterable,
    summary: Mapping,
    settings: Mapping,
    command: str,
    *,
    title: str = "flightnav navigation report",
    notes: str | None = None,
) -> Path:
    """Write ``out_dir/report.md``: summary table, settings, reproducing command, figures.

    Parameters
    ----------
    out_dir : path
        Directory of the report (created if needed); normally where the figures are.
    figures : iterable of path or (caption, path)
        PNGs to link (paths returned by the figure functions); linked relative to ``out_dir``.
        Without a caption, :data:`FIGURE_CAPTIONS` of the stem, else the stem itself.
    summary : dict
        ``{quantity: {"rms", "max", "final"}}`` (:func:`nav.metrics.run_summary` or
        :func:`nav.metrics.monte_carlo_summary`), or ``{solution_label: that}`` for several
        solutions. Numbers are printed by :func:`format_number`.
    settings : dict
        What produced the results (scenario, seeds, sensor models, vertical-channel aid, ...);
        nested dicts are flattened to dotted keys.
    command : str
        The command line that reproduces the report, shown verbatim.
    title : str
        Top heading.
    notes : str, optional
        A paragraph placed under the title.

    Returns
    -------
    Path
        The written ``report.md``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lines = [f"# {title}", ""]
    if notes:
        lines += [notes.strip(), ""]
    lines += ["## Summary", ""]
    lines += _summary_table(summary)
    lines += ["", "RMS over all samples; max of the magnitude; final = last sample "
              "(over several runs: RMS of the runs' final values).", ""]
    lines += ["## Reproduce", "", "```", command.strip(), "```", ""]
    lines += ["## Settings", "", "| setting | value |", "| --- | --- |"]
    for k, v in _flatten(settings):
        lines.append(f"| {_cell(k)} | {_cell(v)} |")
    lines += ["", "## Figures", ""]
    made = []
    for f in figures:
        caption, path = (f if isinstance(f, (tuple, list)) else (None, f))
        path = Path(path)
        caption = caption or _default_caption(path.stem)
        rel = Path(os.path.relpath(path.resolve(), out.resolve())).as_posix()
        lines += [f"![{caption}]({rel})", "", f"*{caption}*", ""]
        made.append(rel)
    # the manifest: what this report made (a later report into the directory replaces these)
    lines += [f"{_MANIFEST_HEAD} {json.dumps({'files': [REPORT_NAME, *made]})} -->", ""]
    path = out / REPORT_NAME
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


# --------------------------------------------------------------------------------------------
# Report directories: built aside, moved in whole
# --------------------------------------------------------------------------------------------

#: The markdown file of a report, and the start of its last line, the manifest (a comment
#: ``<!-- flightnav-report {"files": [...]} -->`` naming every file the report made).
REPORT_NAME = "report.md"
_MANIFEST_HEAD = "<!-- flightnav-report"


class ReportDirError(ValueError):
    """A report cannot go into that directory; the message says why and what to do."""


def report_files(out_dir) -> list[str] | None:
    """The files a flightnav report made in ``out_dir`` (paths relative to it), or None.

    ``[]`` for an empty or missing directory. A report is recognized by its ``report.md``:
    the manifest line :func:`write_report` writes last, or (reports of older flightnav
    versions) a title starting with "# flightnav" and the figures it links. None: the
    directory holds something else.
    """
    out = Path(out_dir)
    if not out.exists() or not any(out.iterdir()):
        return []
    md = out / REPORT_NAME
    if not md.is_file():
        return None
    try:
        text = md.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    for line in reversed(text.splitlines()):
        if line.startswith(_MANIFEST_HEAD) and line.endswith("-->"):
            try:
                files = json.loads(line[len(_MANIFEST_HEAD):-3])["files"]
            except (ValueError, KeyError, TypeError):
                return None
            return [f for f in map(str, files) if _inside(out, f)]
    if not text.startswith("# flightnav"):
        return None
    import re

    links = re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", text)
    return [REPORT_NAME] + [f for f in links if _inside(out, f)]


def _inside(out: Path, rel: str) -> bool:
    """``rel`` names a path strictly inside ``out`` (no absolute path, no ``..``)."""
    q = Path(rel)
    return bool(rel) and not q.is_absolute() and ".." not in q.parts


def _all_files(out: Path) -> list[str]:
    return sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if not p.is_dir())


def check_report_dir(out_dir) -> None:
    """Raise :class:`ReportDirError` unless a report may replace what ``out_dir`` holds.

    Allowed: a missing or empty directory, or one holding a previous flightnav report and
    nothing else. Refused: a file, a directory with files no flightnav report made (they
    would be left beside a report they do not belong to, or lost).
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ReportDirError(f"{out}: exists and is not a directory; name a directory")
    made = report_files(out)
    if made is None:
        some = _all_files(out)
        raise ReportDirError(f"{out}: is not empty and holds no flightnav report (e.g. {some[0] if some else 'a subdirectory'}); "
                             "name a new or empty directory")
    others = [f for f in _all_files(out) if f not in set(made)]
    if others:
        raise ReportDirError(f"{out}: holds {len(others)} file(s) the previous report did not make (e.g. {others[0]}); "
                             "move them away or name another directory")


@contextlib.contextmanager
def staged_report(out_dir):
    """Build a report aside and move it into ``out_dir`` whole.

    Yields a new, empty directory beside ``out_dir`` (``.NAME.tmp-...``, same filesystem):
    write every figure and ``report.md`` there. When the block ends normally the directory
    takes ``out_dir``'s place in one rename (Linux: an atomic exchange with the previous report
    directory, which is then deleted; elsewhere two renames a moment apart). When the block
    raises, the staging directory is deleted and ``out_dir`` is left as it was. A reader of
    ``out_dir`` sees the old report or the new one, never a mix or a half-written PNG.

    ``out_dir`` must pass :func:`check_report_dir` (checked before and again at the move).
    """
    import secrets
    import shutil

    out = Path(out_dir)
    if out.is_symlink():
        out = out.resolve()
    check_report_dir(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tag = f"{os.getpid()}-{secrets.token_hex(4)}"
    tmp = out.parent / f".{out.name}.tmp-{tag}"
    os.mkdir(tmp)  # the umask's permissions, as a plain mkdir of out_dir would have
    try:
        yield tmp
        check_report_dir(out)  # again: something may have been written there meanwhile
        if out.exists():
            try:
                os.chmod(tmp, os.stat(out).st_mode & 0o7777)
            except OSError:
                pass
        old = out.parent / f".{out.name}.old-{tag}"
        if not out.exists():
            os.rename(tmp, out)
        elif _exchange(tmp, out):
            old = tmp  # the previous report is now at the staging name
        else:
            os.rename(out, old)
            try:
                os.rename(tmp, out)
            except BaseException:
                os.rename(old, out)
                raise
    except BaseException:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old.exists():  # delete the previous report: the files it made, then its emptied folders
        for f in report_files(old) or []:
            with contextlib.suppress(OSError):
                (old / f).unlink()
        for d in sorted((q for q in old.rglob("*") if q.is_dir()), key=lambda q: len(q.parts), reverse=True):
            with contextlib.suppress(OSError):
                d.rmdir()
        with contextlib.suppress(OSError):
            old.rmdir()  # anything else (written there during the move) stays, at this name


def _exchange(a: Path, b: Path) -> bool:
    """Swap two directories atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False if unsupported."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    return fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0
