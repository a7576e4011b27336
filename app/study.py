"""Parameter studies: a grid of replays of one or more flights, ``flightnav study STUDY.toml``.

A study file (docs/study.md) names flights (flight files, or a shipped scenario and a duration
flown once into a cache folder) and a grid of axes: IMU and BDII models, BDII outages (lengths x
starts), the filter's sensor states and loop, and the seeds per cell. Every (cell, seed) is one
replay (:func:`app.replay.replay` with ``seed``: the same numbers as ``flightnav replay --seed``),
run on an executor (:func:`app.executors.make_executor`: ``local`` or ``dask://HOST:PORT``) by
:func:`run_cell`, which reduces the run to scalars in the worker (the summary figures, the
error at the end of the outage and the filter's predicted sigma there), so only those travel
back and stay in memory.

The results are a tidy table, one row per run, in ``OUT/runs.csv`` (appended and flushed run by
run as the runs finish: a killed study keeps what it had; run again, it skips the rows there)
and, once every run is in, sorted by (cell, seed), ``OUT/runs.csv`` rewritten in that order and
``OUT/runs.parquet`` (written with pyarrow, which rerun-sdk brings). ``OUT/study.json`` holds
the study as read and its digest: a changed study file with the same ``OUT`` is refused.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import itertools
import json
import math
import os
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightnav.nav.tomlcheck import Checker, ConfigError, Section, read_toml, show

from .consumers import KEYS

#: Names of the table files in the output folder.
CSV_NAME, PARQUET_NAME, STUDY_NAME = "runs.csv", "runs.parquet", "study.json"
#: Allowed values of ``grid.feedback``, ``grid.sensor_states``, ``grid.coupling`` and ``grid.filter_vertical``.
FEEDBACK = ("closed", "open")
SENSOR_STATES = ("markov", "random-constant")
COUPLING = ("loose", "tight")
FILTER_VERTICAL = ("free", "baro")
#: Top-level keys and ``[grid]``/``[replay]``/``[[flights]]`` keys of a study file.
TOP_KEYS = ("name", "description", "seeds_per_cell", "first_seed", "flights", "grid", "replay")
GRID_KEYS = ("imu", "gnss", "outage_length_s", "outage_start_s", "sensor_states", "feedback", "coupling", "filter_vertical")
REPLAY_KEYS = ("initial_errors", "baro", "vertical", "attitude", "baro_tau_s")
FLIGHT_KEYS = ("path", "scenario", "duration_s", "seed", "label")

#: Settings columns of the table, then the figures of every run.
SETTING_COLUMNS = ("cell", "seed", "flight", "imu", "gnss", "baro", "initial_errors", "outage_start_s",
                   "outage_length_s", "sensor_states", "feedback", "coupling", "filter_vertical")
#: The settings columns of tables written before ``coupling`` and ``filter_vertical`` were axes
#: (their runs were loosely coupled, vertical channel free): such a table is migrated on resume.
_SETTING_COLUMNS_V1 = SETTING_COLUMNS[:-2]
_STATS = ("rms", "max", "final")
FIGURE_COLUMNS = tuple(f"{nav}_{k}_{s}" for nav in ("sins", "sins_bdii") for k in KEYS for s in _STATS) + (
    "bdii_horizontal_position_error_m_rms", "nees_mean", "nees_fraction_in_95_band", "rejected_updates",
    "outage_start_horizontal_error_m", "outage_end_t_s", "outage_end_horizontal_error_m",
    "outage_end_horizontal_sigma_m")
COLUMNS = SETTING_COLUMNS + FIGURE_COLUMNS
_INT_COLUMNS = ("cell", "seed", "rejected_updates")
_STR_COLUMNS = ("flight", "imu", "gnss", "baro", "initial_errors", "sensor_states", "feedback", "coupling", "filter_vertical")


class StudyError(ConfigError):
    """A study cannot run; the message is one line naming the problem and the fix."""


@dataclass(frozen=True)
class FlightRef:
    """One flight of a study: a file (``path``), or a scenario flown for ``duration_s`` with ``seed``."""

    label: str
    path: str | None = None
    scenario: str | None = None
    duration_s: float | None = None
    seed: int | None = None

    def cache_name(self) -> str:
        stem = Path(self.scenario).stem if self.scenario else "flight"
        seed = "" if self.seed is None else f"-seed{self.seed}"
        return f"{stem}-{self.duration_s:g}s{seed}.h5"


@dataclass(frozen=True)
class Cell:
    """One point of the grid (None: the flight scenario's sensor / no outage)."""

    index: int
    flight: str
    imu: str | None
    gnss: str | None
    outage_start_s: float | None
    outage_length_s: float | None
    sensor_states: str
    feedback: str
    coupling: str = "loose"
    filter_vertical: str = "free"

    @property
    def outage(self) -> tuple[float, float] | None:
        if self.outage_length_s is None:
            return None
        return (self.outage_start_s, self.outage_start_s + self.outage_length_s)

    def label(self) -> str:
        parts = [self.flight, self.imu or "imu:flight", self.gnss or "gnss:flight"]
        if self.outage is not None:
            parts.append(f"{self.outage_length_s:g} s@{self.outage_start_s:g}")
        parts += [self.sensor_states, self.feedback]
        if self.coupling != "loose":
            parts.append(f"{self.coupling} coupling")
        if self.filter_vertical != "free":
            parts.append(f"vertical {self.filter_vertical}")
        return " ".join(parts)


def _cell_dict(c: Cell) -> dict:
    """A cell's fields for the digest; the newer axes only when not at their default, so that a
    study written before they existed keeps its digest (and its output folder resumes)."""
    d = dataclasses.asdict(c)
    for k in ("coupling", "filter_vertical"):
        if d[k] == Cell.__dataclass_fields__[k].default:
            del d[k]
    return d


@dataclass
class Study:
    """A study as read from its file (:func:`load_study`)."""

    name: str
    source: str
    flights: list[FlightRef]
    cells: list[Cell]
    seeds: list[int]
    replay: dict
    description: str = ""

    def normalized(self) -> dict:
        """The study's content (what its digest covers): flights, cells' axes, seeds, replay settings."""
        return {"name": self.name, "flights": [dataclasses.asdict(f) for f in self.flights],
                "cells": [_cell_dict(c) for c in self.cells], "seeds": self.seeds, "replay": self.replay}

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.normalized(), sort_keys=True).encode()).hexdigest()[:16]

    @property
    def runs(self) -> list[tuple[Cell, int]]:
        return [(c, s) for c in self.cells for s in self.seeds]


# ----------------------------------------------------------------------------------------------
# Reading a study file
# ----------------------------------------------------------------------------------------------


def studies_dir() -> Path:
    """The shipped studies (``assets/studies`` of the installed package)."""
    from flightnav import assets

    return assets.path("studies")


def list_studies() -> list[str]:
    return sorted(p.stem for p in studies_dir().glob("*.toml"))


def _list(ck: Checker, sec, name: str, one, default):
    """A grid axis: a list (or one value) of items checked by ``one(key, value)``."""
    if name not in sec:
        return default
    v = sec[name]
    vals = v if isinstance(v, list) else [v]
    if not vals:
        ck.fail(sec.key(name), "empty list; give at least one value, or leave the key out")
    out = [one(f"{sec.key(name)}[{i}]", x) for i, x in enumerate(vals)]
    if len(set(out)) != len(out):
        ck.fail(sec.key(name), f"{show(v)} repeats a value; give each value once")
    return out


def _sensor(ck: Checker, base: Path, kind: str):
    """A sensor axis value checked by its loader: a preset name, or a TOML file relative to the
    study file (returned as an absolute path)."""
    from flightnav.nav import sensors as S

    loader = {"imu": S.load_imu_spec, "gnss": S.load_gnss_spec, "baro": S.load_baro_spec,
              "initial_errors": S.load_initial_spec}[kind]

    def one(key: str, value) -> str:
        text = ck.string(key, value, nonempty=True)
        if kind == "gnss" and text == "off":
            ck.fail(key, "'off': the SINS/BDII filter needs the receiver; name a gnss preset or a TOML file")
        try:
            loader(text, base_dir=base)
        except S.SensorSpecError as exc:
            ck.fail(key, str(exc))
        return str((base / text).resolve()) if (base / text).is_file() else text
    return one


def _check_tight_receivers(grid, gnsss: list, base: Path) -> None:
    """``coupling = "tight"`` needs pseudoranges: every receiver the grid names must be a
    constellation receiver (a flight's own receiver, ``gnss`` left out, is checked by its runs)."""
    from flightnav.nav import sensors as S

    for g in gnsss:
        if g is not None and not isinstance(S.load_gnss_spec(g, base_dir=base), S.ConstellationGnssSpec):
            grid.fail("coupling", f"'tight' needs pseudoranges, and the receiver {Path(g).name!r} of grid.gnss gives "
                      "position fixes; use a constellation receiver (bds2-constellation, bds3-constellation) "
                      "or coupling = [\"loose\"]")


def load_study(name_or_path) -> Study:
    """Read and check a study file (or the name of a shipped one).

    Raises
    ------
    StudyError
        The file cannot be read, or a key is unknown, of the wrong type or out of range (one
        line: ``FILE: KEY: problem; allowed ...``).
    """
    p = Path(name_or_path)
    if not p.suffix and not p.exists() and (studies_dir() / f"{p.name}.toml").is_file():
        p = studies_dir() / f"{p.name}.toml"
    source = str(name_or_path)
    hint = f"give a study TOML file or a shipped study ({', '.join(list_studies())})"
    _, data = read_toml(p, source, StudyError, hint=hint)
    ck = Checker(source, StudyError)
    base = p.resolve().parent
    top = ck.section(data)
    top.keys(TOP_KEYS)
    name = top.string("name", default=p.stem, nonempty=True)
    description = top.string("description", default="")
    n_seeds = top.integer("seeds_per_cell", 1, 100000, default=1)
    first = top.integer("first_seed", 0, 2**63 - 1 - n_seeds, default=1)
    if "flights" not in data:
        ck.fail("flights", "required: one [[flights]] table or more, each with path = \"FILE.h5\" "
                "or scenario = \"NAME\" and duration_s")
    if not isinstance(data["flights"], list) or not data["flights"]:
        ck.fail("flights", f"must be an array of tables ([[flights]]), got {show(data['flights'])}")
    flights = []
    for i, raw in enumerate(data["flights"]):
        key = f"flights[{i}]"
        sec = Section(ck, ck.table(key, raw), key)
        sec.keys(FLIGHT_KEYS)
        if ("path" in sec) == ("scenario" in sec):
            sec.fail(None, "give either path = \"FILE.h5\" or scenario = \"NAME\" with duration_s (one of the two)")
        if "path" in sec:
            for k in ("duration_s", "seed"):
                if k in sec:
                    sec.fail(k, "only with scenario = \"NAME\" (a flight file has its own); leave it out")
            text = sec.string("path", nonempty=True)
            path = (base / text).resolve()
            label = sec.string("label", default=Path(text).stem, nonempty=True)
            flights.append(FlightRef(label=label, path=str(path)))
        else:
            scen = sec.string("scenario", nonempty=True)
            if scen.endswith(".toml"):
                scen = str((base / scen).resolve())
            dur = sec.number("duration_s", 1.0, 1e6)
            seed = sec.integer("seed", 0, 2**63 - 1, default=None)
            label = sec.string("label", default=Path(scen).stem, nonempty=True)
            flights.append(FlightRef(label=label, scenario=scen, duration_s=dur, seed=seed))
    labels = [f.label for f in flights]
    if len(set(labels)) != len(labels):
        ck.fail("flights", f"two flights share the label {next(x for x in labels if labels.count(x) > 1)!r}; "
                "give each a label = \"...\" of its own")
    grid = top.section("grid")
    grid.keys(GRID_KEYS)
    imus = _list(ck, grid, "imu", _sensor(ck, base, "imu"), [None])
    gnsss = _list(ck, grid, "gnss", _sensor(ck, base, "gnss"), [None])
    lengths = _list(ck, grid, "outage_length_s", lambda k, v: ck.number(k, v, 0.0, 1e6, lo_open=True), [None])
    if "outage_length_s" in grid and "outage_start_s" not in grid:
        grid.fail("outage_start_s", "required with outage_length_s: the outages' start times, s of flight (a list)")
    if "outage_start_s" in grid and "outage_length_s" not in grid:
        grid.fail("outage_length_s", "required with outage_start_s: the outages' lengths, s (a list)")
    starts = _list(ck, grid, "outage_start_s", lambda k, v: ck.number(k, v, 0.0, 1e6), [None])
    states = _list(ck, grid, "sensor_states", lambda k, v: ck.string(k, v, SENSOR_STATES), ["markov"])
    loops = _list(ck, grid, "feedback", lambda k, v: ck.string(k, v, FEEDBACK), ["closed"])
    couplings = _list(ck, grid, "coupling", lambda k, v: ck.string(k, v, COUPLING), ["loose"])
    verticals = _list(ck, grid, "filter_vertical", lambda k, v: ck.string(k, v, FILTER_VERTICAL), ["free"])
    if "tight" in couplings and "baro" in verticals:
        grid.fail("filter_vertical", "'baro' is the loosely coupled filter's (the tight filter's pseudoranges observe "
                  "the height); with coupling 'tight' in the grid keep it ['free'], or make two studies")
    if "tight" in couplings:
        _check_tight_receivers(grid, gnsss, base)
    for f in flights:
        if f.duration_s is not None and lengths != [None]:
            late = [(a, b) for a in starts for b in lengths if a + b > f.duration_s]
            if late:
                a, b = late[0]
                ck.fail("grid.outage_start_s", f"an outage of {b:g} s at {a:g} s ends after the flight {f.label!r} "
                        f"({f.duration_s:g} s); start it earlier or fly longer")
    rp = top.section("replay")
    rp.keys(REPLAY_KEYS)
    replay_opts = {}
    for k in ("initial_errors", "baro"):
        if k in rp:
            replay_opts[k] = _sensor(ck, base, k)(rp.key(k), rp[k])
    from flightnav.nav.sins import ALGORITHMS, VERTICAL_MODES

    if "vertical" in rp:
        replay_opts["vertical"] = rp.string("vertical", choices=VERTICAL_MODES)
    if "attitude" in rp:
        replay_opts["attitude"] = rp.string("attitude", choices=ALGORITHMS)
    if "baro_tau_s" in rp:
        replay_opts["baro_tau_s"] = rp.number("baro_tau_s", 0.0, 1e6, lo_open=True)
    cells = [Cell(i, fl.label, imu, gnss, None if ln is None else st, ln, ss, fb, cp, fv)
             for i, (fl, imu, gnss, ln, st, ss, fb, cp, fv) in enumerate(
                 itertools.product(flights, imus, gnsss, lengths, starts, states, loops, couplings, verticals))]
    return Study(name=name, source=str(p), flights=flights, cells=cells, seeds=list(range(first, first + n_seeds)),
                 replay=replay_opts, description=description)


# ----------------------------------------------------------------------------------------------
# One run (in a worker)
# ----------------------------------------------------------------------------------------------


def settings_of(study: Study, cell: Cell, seed: int):
    """The :class:`app.replay.ReplaySettings` of one run (what ``flightnav replay`` would be given)."""
    from .replay import ReplaySettings

    s = ReplaySettings(imu=cell.imu, gnss=cell.gnss, seed=int(seed), sensor_model=cell.sensor_states,
                       feedback=cell.feedback == "closed", outages=[] if cell.outage is None else [cell.outage],
                       coupling=cell.coupling, filter_vertical=cell.filter_vertical)
    for k, v in study.replay.items():
        setattr(s, k, v)
    return s


def figures_of(result, outage: tuple[float, float] | None) -> dict:
    """A replay's summary figures as scalars (the table's figure columns; None where undefined).

    The outage columns come from the filter's epochs of run 0: the horizontal estimation
    error at the first epoch of the outage, and at its last epoch (the last prediction before
    the next fix, ``[start, end)``) with the filter's predicted 1-sigma there (the RSS of its
    latitude and longitude sigmas), in metres at the flight's mean latitude and height.
    """
    from flightnav.nav import earth
    from flightnav.nav import errorstate as E

    sm = result.summary
    out = {}
    for nav in ("sins", "sins_bdii"):
        for k in KEYS:
            for s in _STATS:
                out[f"{nav}_{k}_{s}"] = sm[nav][k][s] if nav in sm else None
    sb = sm.get("sins_bdii", {})
    out["bdii_horizontal_position_error_m_rms"] = sm["bdii"]["horizontal_position_error_m"]["rms"] if "bdii" in sm else None
    nees = sb.get("nees") or {}
    out["nees_mean"] = nees.get("mean")
    out["nees_fraction_in_95_band"] = nees.get("fraction_in_95_band")
    out["rejected_updates"] = sb.get("rejected_updates")
    for k in ("outage_start_horizontal_error_m", "outage_end_t_s", "outage_end_horizontal_error_m",
              "outage_end_horizontal_sigma_m"):
        out[k] = None
    ep = result.runs[0].ep
    if outage is not None and ep is not None and "err" in ep and len(ep["t"]):
        R_M, R_N = earth.radii(result.lat_rad)
        k_n, k_e = R_M + result.h_m, (R_N + result.h_m) * math.cos(result.lat_rad)
        t = ep["t"]
        inside = np.flatnonzero((t >= outage[0]) & (t < outage[1]) & ~np.asarray(ep["fix"], bool))
        if inside.size:
            err, sig = ep["err"], ep["sigma"]
            j0, j1 = inside[0], inside[-1]
            out["outage_start_horizontal_error_m"] = float(math.hypot(err[j0, E.DLAT] * k_n, err[j0, E.DLON] * k_e))
            out["outage_end_t_s"] = float(t[j1])
            out["outage_end_horizontal_error_m"] = float(math.hypot(err[j1, E.DLAT] * k_n, err[j1, E.DLON] * k_e))
            out["outage_end_horizontal_sigma_m"] = float(math.hypot(sig[j1, E.DLAT] * k_n, sig[j1, E.DLON] * k_e))
    return out


def run_cell(flight_path: str, settings, outage) -> dict:
    """The per-run work (picklable, runs in a worker): one replay reduced to its figures.

    Returns the figure columns (:func:`figures_of`) and ``_settings``, the sensors the replay used.
    """
    from .replay import replay

    result = replay(flight_path, settings, warn=None)
    out = figures_of(result, outage)
    st = result.summary["settings"]
    out["_settings"] = {k: str(st[k]) for k in ("imu", "gnss", "baro", "initial_errors")}
    return out


# ----------------------------------------------------------------------------------------------
# The table
# ----------------------------------------------------------------------------------------------


def _cell_text(v) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def row_of(cell: Cell, seed: int, figures: dict, flight_label: str) -> dict:
    used = figures.get("_settings", {})
    row = {"cell": cell.index, "seed": seed, "flight": flight_label,
           "imu": cell.imu if cell.imu is not None else used.get("imu", ""),
           "gnss": cell.gnss if cell.gnss is not None else used.get("gnss", ""),
           "baro": used.get("baro", ""), "initial_errors": used.get("initial_errors", ""),
           "outage_start_s": cell.outage_start_s, "outage_length_s": cell.outage_length_s,
           "sensor_states": cell.sensor_states, "feedback": cell.feedback,
           "coupling": cell.coupling, "filter_vertical": cell.filter_vertical}
    row.update({k: figures.get(k) for k in FIGURE_COLUMNS})
    return row


def read_rows(path) -> list[dict]:
    """The rows of a study's ``runs.csv`` as typed values (int, float or None, str)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return [_typed(r) for r in rows]


def _typed(r: dict) -> dict:
    out = {}
    for k, v in r.items():
        if k in _STR_COLUMNS:
            out[k] = v
        elif v == "":
            out[k] = None
        elif k in _INT_COLUMNS:
            out[k] = int(v)
        else:
            out[k] = float(v)
    return out


def _open_table(out: Path, study: Study) -> tuple[set, int]:
    """Check or start ``out``; the (cell, seed) keys already in its table."""
    out.mkdir(parents=True, exist_ok=True)
    meta, table = out / STUDY_NAME, out / CSV_NAME
    if meta.exists():
        try:
            old = json.loads(meta.read_text())
            digest = old["digest"]
        except (OSError, ValueError, KeyError, TypeError):
            raise StudyError(f"{meta}: not a flightnav study record; delete {out} or choose another -o DIR") from None
        if digest != study.digest():
            raise StudyError(f"{out}: holds the runs of another version of the study {old.get('name', '?')!r} "
                             f"(the study file changed since); give a new -o DIR, or delete {out} to start over")
    elif table.exists():
        raise StudyError(f"{table}: a table without its {STUDY_NAME}; give a new -o DIR, or delete {table}")
    else:
        tmp = meta.with_name(meta.name + ".tmp")
        tmp.write_text(json.dumps({"format": "flightnav-study", "version": 1, "digest": study.digest(),
                                   **study.normalized(), "description": study.description}, indent=1) + "\n")
        tmp.replace(meta)
    if not table.exists():
        return set(), 0
    raw = table.read_bytes()
    if raw and not raw.endswith(b"\n"):  # a row cut by a kill: dropped, its run is run again
        raw = raw[:raw.rfind(b"\n") + 1]
        table.write_bytes(raw)
    reader = csv.reader(io.StringIO(raw.decode()))
    header = next(reader, None)
    if header is None:
        table.unlink()
        return set(), 0
    rows = list(reader)
    if tuple(header) == _SETTING_COLUMNS_V1 + FIGURE_COLUMNS:
        rows = _migrate_v1(table, rows)
    elif tuple(header) != COLUMNS:
        raise StudyError(f"{table}: its columns are not this flightnav's; give a new -o DIR, or delete {table}")
    keys = set()
    for r in rows:
        if len(r) == len(COLUMNS):
            keys.add((int(r[0]), int(r[1])))
    return keys, len(keys)


def _migrate_v1(table: Path, rows: list[list[str]]) -> list[list[str]]:
    """A table written before the ``coupling`` and ``filter_vertical`` columns: rewritten (to a
    temporary file, then renamed) with them, ``loose`` and ``free`` as its runs were; its rows."""
    k = len(_SETTING_COLUMNS_V1)
    new = [r[:k] + ["loose", "free"] + r[k:] for r in rows if len(r) == k + len(FIGURE_COLUMNS)]
    tmp = table.with_name(table.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(COLUMNS)
        w.writerows(new)
    tmp.replace(table)
    return new


def _finish_table(out: Path) -> list[dict]:
    """Rewrite ``runs.csv`` sorted by (cell, seed) and write ``runs.parquet``; the typed rows."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = out / CSV_NAME
    with open(table, newline="") as fh:
        rows = list(csv.DictReader(fh))
    rows.sort(key=lambda r: (int(r["cell"]), int(r["seed"])))
    tmp = table.with_name(table.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    tmp.replace(table)
    typed = [_typed(r) for r in rows]
    types = {k: pa.int64() if k in _INT_COLUMNS else pa.string() if k in _STR_COLUMNS else pa.float64() for k in COLUMNS}
    arrow = pa.table({k: pa.array([r[k] for r in typed], type=types[k]) for k in COLUMNS})
    ptmp = out / (PARQUET_NAME + ".tmp")
    pq.write_table(arrow, ptmp)
    ptmp.replace(out / PARQUET_NAME)
    return typed


# ----------------------------------------------------------------------------------------------
# Running a study
# ----------------------------------------------------------------------------------------------


def prepare_flights(study: Study, cache: Path, log=None, show_progress: bool = False) -> dict[str, str]:
    """``{label: flight file}``: the files named, and the scenarios flown into ``cache`` on first use."""
    from .flightfile import FlightFileError
    from .run import fly_scenario
    from .scenario import ScenarioError, load_scenario

    out = {}
    for f in study.flights:
        if f.path is not None:
            if not Path(f.path).is_file():
                raise StudyError(f"{study.source}: flight {f.label!r}: {f.path}: no such file; fly it with "
                                 "'flightnav run' or give its path relative to the study file")
            out[f.label] = f.path
            continue
        target = cache / f.cache_name()
        if not target.is_file():
            try:
                sc = load_scenario(f.scenario).with_overrides(duration_s=f.duration_s, seed=f.seed)
            except ScenarioError as exc:
                raise StudyError(f"{study.source}: flight {f.label!r}: {exc}") from None
            cache.mkdir(parents=True, exist_ok=True)
            if log:
                log(f"flying {f.scenario} for {f.duration_s:g} s into {target} (once; later runs of the study reuse it)")
            try:
                path, (reason, detail), _ = fly_scenario(sc, target, progress=show_progress)
            except FlightFileError as exc:
                raise StudyError(str(exc)) from None
            if reason != "duration":
                Path(path).unlink(missing_ok=True)
                raise StudyError(f"flight {f.label!r}: {f.scenario} ended after less than {f.duration_s:g} s "
                                 f"({reason}{': ' + detail if detail else ''}); choose a shorter duration_s")
        out[f.label] = str(target.resolve())
    return out


@dataclass
class StudyOutcome:
    """What :func:`run_study` did: the table's rows (sorted), runs resumed, run and failed, the files."""

    rows: list[dict]
    resumed: int
    ran: int
    failed: list[dict]
    csv: Path
    parquet: Path | None
    figures: list[Path]


def run_study(study: Study, out, *, executor="local", workers: int = 1, cache=None, progress=None, log=None,
              on_row=None, figures: bool = True) -> StudyOutcome:
    """Run every (cell, seed) of ``study`` not yet in ``out``'s table.

    Parameters
    ----------
    study : Study
    out : path
        Output folder: ``runs.csv``, ``runs.parquet``, ``study.json``, the figures.
    executor : str or concurrent.futures.Executor
        ``"local"`` (a process pool of ``workers``), ``"dask://HOST:PORT"``, or an executor of
        the caller's (left running).
    cache : path, optional
        Where scenario flights are flown (default ``out/flights``).
    progress : callable, optional
        ``progress(done_s, total_s)`` in seconds of flight, once as each run finishes.
    log : callable, optional
        One-line messages (resuming, flying a flight, a failed run).
    on_row : callable, optional
        Called with each row once it is written and flushed (tests stop a study here).
    figures : bool
        Draw the figures (:mod:`app.studyfigures`) when every run is in.

    Raises
    ------
    StudyError
        A flight that cannot be had, an output of another study, an executor that cannot be
        made, or every run failed (one line).
    """
    from flightnav.app.flightfile import FlightFileError, open_flight

    from .executors import ExecutorError, make_executor

    out = Path(out)
    done, resumed = _open_table(out, study)
    if resumed and log:
        log(f"resuming from {resumed} of {len(study.runs)} runs already in {out / CSV_NAME}")
    paths = prepare_flights(study, Path(cache) if cache is not None else out / "flights", log, progress is not None)
    durations = {}
    for label, p in paths.items():
        try:
            with open_flight(p) as fl:
                n = fl.shape("truth/time_s")[0]
                durations[label] = float(fl.read("truth/time_s", n - 1, n)[0]) if n else 0.0
        except FlightFileError as exc:
            raise StudyError(str(exc)) from None
    todo = [(c, s) for c, s in study.runs if (c.index, s) not in done]
    failed: list[dict] = []
    ran = 0
    if todo:
        try:
            ex, own = make_executor(executor, workers)
        except ExecutorError as exc:
            raise StudyError(str(exc)) from None
        try:
            if hasattr(ex, "check_flight"):
                try:
                    paths = {k: ex.check_flight(p) for k, p in paths.items()}
                except ExecutorError as exc:
                    raise StudyError(str(exc)) from None
            futs = {ex.submit(run_cell, paths[c.flight], settings_of(study, c, s), c.outage): (c, s) for c, s in todo}
            total_s = sum(durations[c.flight] for c, _ in todo)
            done_s = 0.0
            if progress is not None:
                progress(0.0, total_s)
            new = not (out / CSV_NAME).exists()
            with open(out / CSV_NAME, "a", newline="") as fh:
                w = csv.writer(fh, lineterminator="\n")
                if new:
                    w.writerow(COLUMNS)
                    fh.flush()
                for fut in as_completed(futs):
                    c, s = futs[fut]
                    try:
                        figs = fut.result()
                    except Exception as exc:  # one run's failure: reported, the others go on; a rerun retries it
                        from .replay import _one_line

                        failed.append({"cell": c.index, "seed": s, "error": _one_line(exc)})
                        if log:
                            log(f"run of cell {c.index} ({c.label()}) seed {s} failed: {failed[-1]['error']}; "
                                "it is left out of the table (running the study again retries it)")
                    else:
                        row = row_of(c, s, figs, c.flight)
                        w.writerow([_cell_text(row[k]) for k in COLUMNS])
                        fh.flush()
                        os.fsync(fh.fileno())
                        ran += 1
                        if on_row is not None:
                            on_row(row)
                    done_s += durations[c.flight]
                    if progress is not None:
                        progress(done_s, total_s)
        finally:
            if own:
                ex.shutdown(cancel_futures=True)
    if failed and len(failed) == len(todo) and not done:
        f = failed[0]
        raise StudyError(f"all {len(todo)} runs failed; cell {f['cell']} seed {f['seed']}: {f['error']}")
    rows = _finish_table(out) if (out / CSV_NAME).exists() else []
    figs: list[Path] = []
    if figures and rows and not failed:
        from .studyfigures import study_figures

        figs = study_figures(rows, out, title=study.name)
    return StudyOutcome(rows=rows, resumed=resumed, ran=ran, failed=failed, csv=out / CSV_NAME,
                        parquet=(out / PARQUET_NAME) if rows else None, figures=figs)


def summary_table(rows: list[dict]) -> list[dict]:
    """Median over seeds per (imu, coupling, outage length): the horizontal error at the end of
    the outage, the filter's 3-sigma there and the NEES mean (the table of docs/study.md)."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["imu"], r.get("coupling", "loose"), r["outage_length_s"]), []).append(r)

    def med(rs, k, f=1.0):
        v = [r[k] for r in rs if r[k] is not None]
        return float(np.median(v)) * f if v else None

    return [{"imu": imu, "coupling": cp, "outage_length_s": ln, "runs": len(rs),
             "outage_end_horizontal_error_m": med(rs, "outage_end_horizontal_error_m"),
             "outage_end_3sigma_m": med(rs, "outage_end_horizontal_sigma_m", 3.0),
             "nees_mean": med(rs, "nees_mean")}
            for (imu, cp, ln), rs in sorted(groups.items(), key=lambda kv: (str(kv[0][0]), kv[0][1], kv[0][2] or 0.0))]


__all__ = ["Study", "Cell", "FlightRef", "StudyError", "StudyOutcome", "load_study", "run_study", "run_cell",
           "settings_of", "figures_of", "read_rows", "summary_table", "list_studies", "COLUMNS"]
