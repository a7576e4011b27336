"""Scenario files: what to fly, for how long, with which pilot and sensors.

A scenario is a TOML file (format reference: ``docs/scenarios.md``). This module reads and
validates it and turns it into an immutable :class:`Scenario` in SI units (radians, metres,
seconds, m/s). The scenario file is an edge of the program: degrees become radians here and
nowhere else, and every problem is reported here, as one line naming the file, the key and
what is allowed (:class:`ScenarioError`), before anything is simulated.

Maneuver tables are validated by :func:`flightmodel.maneuvers.parse_maneuver`; aircraft
names against the installed JSBSim aircraft through
:func:`flightmodel.aircraft.available_aircraft` (skipped if that is unavailable).

Usage::

    s = load_scenario("level")            # a shipped scenario, by name
    s = load_scenario("runs/my.toml")     # or any file
    s = s.with_overrides(duration_s=60)   # command-line flags, re-validated
"""
from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import os
import pathlib
import re
import tomllib
from dataclasses import dataclass, field

import numpy as np

from flightnav.flightmodel.aircraft import InitialConditions
from flightnav.flightmodel.maneuvers import SCHEMA as MANEUVER_SCHEMA
from flightnav.flightmodel.maneuvers import Maneuver, parse_maneuver

__all__ = [
    "ScenarioError",
    "Rates",
    "StickTable",
    "PilotSpec",
    "Scenario",
    "scenarios_dir",
    "list_scenarios",
    "load_scenario",
    "parse_scenario",
    "PILOT_KINDS",
    "INTERPOLATIONS",
]

_DEG = math.pi / 180.0

PILOT_KINDS = ("maneuvers", "stick", "none")
INTERPOLATIONS = ("linear", "step")
DEFAULT_AIRCRAFT = "c172p"
MAX_DURATION_S = 86400.0
#: seeds are stored as int64 in the flight file (``/seed``, docs/flight-file.md)
MAX_SEED = 2**63 - 1

_TOP_KEYS = ("name", "description", "aircraft", "duration_s", "seed", "freeze_fuel",
             "rates", "initial", "pilot", "sensors")
_RATES_KEYS = ("sim_hz", "imu_hz", "pilot_hz")
_INITIAL_KEYS = ("lat_deg", "lon_deg", "alt_m", "heading_deg", "airspeed_m_s", "pitch_deg",
                 "roll_deg", "on_ground", "trim")
_PILOT_KEYS = ("kind", "repeat", "tremor", "maneuvers", "stick")
_STICK_KEYS = ("time_s", "roll", "pitch", "rudder", "throttle", "interpolation")
#: stick channel -> allowed (min, max), normalized units
_STICK_CHANNELS = {"roll": (-1.0, 1.0), "pitch": (-1.0, 1.0), "rudder": (-1.0, 1.0),
                   "throttle": (0.0, 1.0)}
_SENSOR_DEFAULTS = {"imu": "paper", "gnss": "paper", "baro": "default", "initial_errors": "default"}

# JSBSim loads aircraft/<name>/<name>.xml: keep names to plain directory names.
_AIRCRAFT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*\Z")
_TOML_POSITION = re.compile(r"(?s)(.*) \(at line (\d+), column (\d+)\)\Z")
_TOML_AT_END = re.compile(r"(?s)(.*) \(at end of document\)\Z")

_REQUIRED = object()  # sentinel: no default, the key must be present


class ScenarioError(Exception):
    """A scenario that cannot be used; the message is one line.

    The message names the file, the key path and what is allowed, e.g.
    ``paper.toml: initial.lat_deg: 95.0 out of range; allowed -89.5 to 89.5``.
    ``source`` and ``key`` hold the first two parts when known (else ``None``).
    """

    def __init__(self, message: str, source: str | None = None, key: str | None = None):
        message = str(message).replace("\r", "\\r").replace("\n", "\\n")
        super().__init__(message)
        self.source = source
        self.key = key


@dataclass(frozen=True)
class Rates:
    """Loop rates, Hz: the flight model step, the IMU output and the pilot update.

    ``imu_hz`` and ``pilot_hz`` divide ``sim_hz``.
    """

    sim_hz: int = 200
    imu_hz: int = 200
    pilot_hz: int = 25


@dataclass(frozen=True, eq=False)
class StickTable:
    """Scripted stick inputs (normalized units) against time since the start.

    ``time_s`` is strictly increasing, first value >= 0. Each channel is an array of the
    same length, or ``None`` for 'leave at the trim value'. ``interpolation`` is
    ``"linear"`` or ``"step"`` (hold each value until the next time); before the first and
    after the last time the end values hold. Arrays are float64 and read-only.
    """

    time_s: np.ndarray
    roll: np.ndarray | None = None
    pitch: np.ndarray | None = None
    rudder: np.ndarray | None = None
    throttle: np.ndarray | None = None
    interpolation: str = "linear"

    def _key(self):
        arrays = (self.time_s, self.roll, self.pitch, self.rudder, self.throttle)
        return tuple(None if a is None else a.tobytes() for a in arrays) + (self.interpolation,)

    def __eq__(self, other):
        if not isinstance(other, StickTable):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self):
        return hash(self._key())


@dataclass(frozen=True)
class PilotSpec:
    """Who flies: ``kind`` is ``"maneuvers"``, ``"stick"`` or ``"none"`` (hands off).

    ``maneuvers`` is non-empty only for kind ``"maneuvers"`` (``repeat``: start the list
    again when it ends), ``stick`` is set only for kind ``"stick"``; ``tremor`` is the
    standard deviation of the noise added to the stick, normalized stick units.
    """

    kind: str = "none"
    maneuvers: tuple[Maneuver, ...] = ()
    repeat: bool = False
    tremor: float = 0.0
    stick: StickTable | None = None


@dataclass(frozen=True)
class Scenario:
    """A validated scenario, SI units.

    ``text`` is the scenario file verbatim (for the flight record); ``path`` the file it
    came from, or ``None`` when parsed from a string. ``trim`` comes from
    ``[initial] trim``. ``sensors`` maps ``imu``, ``gnss``, ``baro``, ``initial_errors`` to preset names or
    file paths (a relative file path is relative to the scenario file's folder).
    ``overrides`` records what :meth:`with_overrides` changed (scenario-file keys and
    values), since ``text`` does not show it.
    """

    name: str
    description: str
    path: pathlib.Path | None
    text: str = field(repr=False)
    aircraft: str
    duration_s: float
    seed: int
    freeze_fuel: bool
    trim: bool
    rates: Rates
    initial: InitialConditions
    pilot: PilotSpec
    sensors: dict
    overrides: dict = field(default_factory=dict)

    def with_overrides(self, duration_s=None, seed=None, aircraft=None) -> Scenario:
        """A copy with some top-level values replaced (command-line flags), re-validated.

        ``None`` leaves a value as it is. Raises :class:`ScenarioError` for a bad value,
        e.g. a negative ``duration_s`` or an unknown aircraft.
        """
        where = self.path.name if self.path is not None else "<string>"
        ctx = _Context(f"{where} (override)")
        changes: dict[str, object] = {}
        if duration_s is not None:
            changes["duration_s"] = _check_sins_update(ctx, _check_duration(ctx, duration_s), self.rates)
        if seed is not None:
            changes["seed"] = _check_seed(ctx, seed)
        if aircraft is not None:
            changes["aircraft"] = _check_aircraft(ctx, aircraft)
        if not changes:
            return self
        return dataclasses.replace(self, overrides={**self.overrides, **changes}, **changes)


# --------------------------------------------------------------------------- shipped files

def scenarios_dir() -> pathlib.Path:
    """Folder of the shipped scenarios (``assets/scenarios`` of the installed package)."""
    from flightnav import assets

    return assets.path("scenarios")


def list_scenarios() -> list[str]:
    """Names (file stems) of the shipped scenarios, sorted."""
    folder = scenarios_dir()
    if not folder.is_dir():
        return []
    return sorted(p.stem for p in folder.glob("*.toml") if p.is_file())


def _shipped_hint() -> str:
    names = list_scenarios()
    return "shipped scenarios: " + (", ".join(names) if names else "(none found)")


def load_scenario(name_or_path: str | os.PathLike) -> Scenario:
    """Load a scenario from a file path, or a shipped one by name (``"level"``).

    A plain name (no folder, no ``.toml``) is looked up among the shipped scenarios first,
    then as a file; anything else is a file path. Raises :class:`ScenarioError` for a
    missing or unreadable file (listing the shipped names) and for a bad scenario.
    """
    if isinstance(name_or_path, os.PathLike):
        return _load_file(pathlib.Path(name_or_path), os.fspath(name_or_path))
    if not isinstance(name_or_path, str):
        raise TypeError(f"load_scenario: expected a name or a path, got {name_or_path!r}")
    text = name_or_path
    seps = {os.sep} | ({os.altsep} if os.altsep else set())
    plain_name = bool(text) and not any(s in text for s in seps) and not text.endswith(".toml")
    if plain_name:
        if text in list_scenarios():
            return _load_file(scenarios_dir() / f"{text}.toml", f"{text}.toml")
        if not pathlib.Path(text).is_file():
            raise ScenarioError(
                f"{text!r}: neither a scenario file nor a shipped scenario; {_shipped_hint()}",
                source=text)
    return _load_file(pathlib.Path(text), text)


def _load_file(path: pathlib.Path, source: str) -> Scenario:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ScenarioError(f"{source}: no such file; {_shipped_hint()}", source=source) from None
    except IsADirectoryError:
        raise ScenarioError(f"{source}: is a folder, not a scenario file; {_shipped_hint()}",
                            source=source) from None
    except OSError as exc:
        raise ScenarioError(f"{source}: cannot read: {exc.strerror or exc}", source=source) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{source}: not UTF-8 text (byte {exc.start}); TOML files must be UTF-8: "
                            "save it as UTF-8", source=source) from None
    return parse_scenario(text, source=source, path=path.resolve())


# --------------------------------------------------------------------------- parsing

def parse_scenario(text: str, source: str = "<string>", path=None) -> Scenario:
    """Parse and validate scenario TOML ``text``.

    ``source`` names the text in messages (a file name); ``path`` is recorded in
    :attr:`Scenario.path` and gives the default name (its stem; else the stem of
    ``source``, else ``"scenario"``). Raises :class:`ScenarioError`.
    """
    if not isinstance(text, str):
        raise TypeError(f"parse_scenario: text must be a str, got {type(text).__name__}")
    path = pathlib.Path(path) if path is not None else None
    try:
        data = tomllib.loads(text[1:] if text.startswith("\ufeff") else text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(_toml_error(source, exc), source=source) from None
    if path is not None:
        default_name = path.stem
    elif source and not source.startswith("<"):
        default_name = pathlib.PurePath(source).stem or "scenario"
    else:
        default_name = "scenario"
    return _build(_Context(source), data, text, path, default_name)


def _toml_error(source: str, exc: Exception) -> str:
    message = " ".join(str(exc).split())
    m = _TOML_POSITION.match(message)
    if m:
        return f"{source}: line {m.group(2)}, column {m.group(3)}: TOML syntax error: {m.group(1)}"
    m = _TOML_AT_END.match(message)
    if m:
        return f"{source}: at end of file: TOML syntax error: {m.group(1)}"
    return f"{source}: TOML syntax error: {message}"


class _Context:
    """Where we are (the source name), for messages."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, problem: str):
        prefix = f"{self.source}: {key}: " if key else f"{self.source}: "
        raise ScenarioError(prefix + problem, source=self.source, key=key or None)


def _fmt(x) -> str:
    if isinstance(x, float) and x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _check_keys(ctx: _Context, table: dict, prefix: str, allowed) -> None:
    for key in table:
        if key not in allowed:
            ctx.fail(_join(prefix, key), f"unknown key; allowed: {', '.join(allowed)}")


def _table(ctx: _Context, data: dict, key: str, prefix: str = "", required: bool = False) -> dict:
    name = _join(prefix, key)
    if key not in data:
        if required:
            ctx.fail(name, f"required table [{name}] is missing")
        return {}
    value = data[key]
    if not isinstance(value, dict):
        ctx.fail(name, f"must be a table ([{name}]), got {value!r}")
    return value


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _is_integer(value) -> bool:
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def _number_value(ctx, name, value, lo, hi, lo_open=False) -> float:
    """Check one number against [lo, hi] (or (lo, hi] if lo_open); returns a float."""
    allowed = f"{'> ' if lo_open else ''}{_fmt(lo)} to {_fmt(hi)}"
    if not _is_number(value):
        ctx.fail(name, f"must be a number ({allowed}), got {value!r}")
    v = float(value)
    ok = (lo < v if lo_open else lo <= v) and v <= hi
    if not ok or not math.isfinite(v):
        ctx.fail(name, f"{value!r} out of range; allowed {allowed}")
    return v


def _number(ctx, table, key, prefix, lo, hi, default=_REQUIRED, lo_open=False) -> float:
    name = _join(prefix, key)
    if key not in table:
        if default is _REQUIRED:
            ctx.fail(name, f"required (a number, {'> ' if lo_open else ''}{_fmt(lo)} to {_fmt(hi)})")
        return default
    return _number_value(ctx, name, table[key], lo, hi, lo_open)


def _integer(ctx, table, key, prefix, lo, hi, default=_REQUIRED) -> int:
    name = _join(prefix, key)
    allowed = f"{lo} or more" if hi is None else f"{lo} to {hi}"
    if key not in table:
        if default is _REQUIRED:
            ctx.fail(name, f"required (an integer, {allowed})")
        return default
    value = table[key]
    if not _is_integer(value):
        ctx.fail(name, f"must be an integer ({allowed}), got {value!r}")
    value = int(value)
    if value < lo or (hi is not None and value > hi):
        ctx.fail(name, f"{value!r} out of range; allowed {allowed}")
    return value


def _boolean(ctx, table, key, prefix, default) -> bool:
    if key not in table:
        return default
    value = table[key]
    if not isinstance(value, bool):
        ctx.fail(_join(prefix, key), f"must be true or false, got {value!r}")
    return value


def _string(ctx, table, key, prefix, default, choices=None, nonempty=False) -> str:
    name = _join(prefix, key)
    if key not in table:
        return default
    value = table[key]
    if not isinstance(value, str):
        extra = f" ({', '.join(repr(c) for c in choices)})" if choices else ""
        ctx.fail(name, f"must be a string{extra}, got {value!r}")
    if choices is not None and value not in choices:
        ctx.fail(name, f"{value!r} not allowed; allowed: {', '.join(repr(c) for c in choices)}")
    if nonempty and not value.strip():
        ctx.fail(name, "must not be empty")
    return value


def _check_duration(ctx, value) -> float:
    return _number_value(ctx, "duration_s", value, 0.0, MAX_DURATION_S, lo_open=True)


def _check_seed(ctx, value) -> int:
    return _integer(ctx, {"seed": value}, "seed", "", 0, MAX_SEED)


def _check_sins_update(ctx, duration_s: float, rates: Rates) -> float:
    """A flight must hold one SINS update (two IMU samples) for ``flightnav replay``."""
    shortest = 2.0 / rates.imu_hz
    if duration_s < shortest - 1e-12:
        ctx.fail("duration_s", f"{_fmt(duration_s)} is shorter than one SINS update (two IMU samples at "
                               f"rates.imu_hz = {rates.imu_hz}); allowed {_fmt(shortest)} to {_fmt(MAX_DURATION_S)}")
    return duration_s


def _check_aircraft(ctx, value, key="aircraft") -> str:
    if not isinstance(value, str):
        ctx.fail(key, f"must be a string (a JSBSim aircraft name such as {DEFAULT_AIRCRAFT!r}), got {value!r}")
    if not _AIRCRAFT_NAME.match(value):
        ctx.fail(key, f"{value!r} is not an aircraft name; allowed: a JSBSim stock aircraft "
                      f"name (letters, digits, '_', '-', '.', '+'), e.g. {DEFAULT_AIRCRAFT}")
    try:  # jsbsim is imported only there; skip the check while it is unavailable
        from flightnav.flightmodel.aircraft import available_aircraft

        names = list(available_aircraft())
    except (ImportError, AttributeError):
        return value
    if names and value not in names:
        examples = difflib.get_close_matches(value, names, n=3, cutoff=0.6)
        for common in (DEFAULT_AIRCRAFT, "f16"):
            if common in names and common not in examples:
                examples.append(common)
        examples = examples[:5] or names[:5]
        more = ", ..." if len(names) > len(examples) else ""
        ctx.fail(key, f"{value!r} is not a JSBSim stock aircraft; e.g. {', '.join(examples)}{more}")
    return value


def _divisors(n: int) -> str:
    return ", ".join(str(d) for d in range(1, n + 1) if n % d == 0)


def _parse_rates(ctx, data) -> Rates:
    table = _table(ctx, data, "rates")
    _check_keys(ctx, table, "rates", _RATES_KEYS)
    sim_hz = _integer(ctx, table, "sim_hz", "rates", 100, 1000, default=200)
    imu_hz = _integer(ctx, table, "imu_hz", "rates", 1, sim_hz, default=sim_hz)
    if sim_hz % imu_hz:
        ctx.fail("rates.imu_hz", f"{imu_hz} does not divide rates.sim_hz = {sim_hz}; "
                                 f"allowed: {_divisors(sim_hz)}")
    pilot_hz = _integer(ctx, table, "pilot_hz", "rates", 1, sim_hz, default=25)
    if sim_hz % pilot_hz:
        given = "" if "pilot_hz" in table else " (the default)"
        ctx.fail("rates.pilot_hz", f"{pilot_hz}{given} does not divide rates.sim_hz = {sim_hz}; "
                                   f"allowed: {_divisors(sim_hz)}")
    return Rates(sim_hz=sim_hz, imu_hz=imu_hz, pilot_hz=pilot_hz)


def _parse_initial(ctx, data) -> tuple[InitialConditions, bool]:
    p = "initial"
    table = _table(ctx, data, "initial", required=True)
    _check_keys(ctx, table, p, _INITIAL_KEYS)
    on_ground = _boolean(ctx, table, "on_ground", p, False)
    trim = _boolean(ctx, table, "trim", p, True)
    lat_deg = _number(ctx, table, "lat_deg", p, -89.5, 89.5)
    lon_deg = _number(ctx, table, "lon_deg", p, -180.0, 360.0)
    lon_deg = (lon_deg + 180.0) % 360.0 - 180.0  # to [-180, 180) ...
    if lon_deg == -180.0:
        lon_deg = 180.0  # ... then (-180, 180]
    heading_deg = _number(ctx, table, "heading_deg", p, 0.0, 360.0) % 360.0  # [0, 360)
    if on_ground:
        alt_m = _number(ctx, table, "alt_m", p, 0.0, 20000.0, default=0.0)
        airspeed = _number(ctx, table, "airspeed_m_s", p, 0.0, 700.0, default=0.0)
        if airspeed != 0.0:
            ctx.fail("initial.airspeed_m_s",
                     f"{table['airspeed_m_s']!r} not allowed with initial.on_ground = true; allowed: 0 or absent")
    else:
        alt_m = _number(ctx, table, "alt_m", p, 0.0, 20000.0)
        airspeed = _number(ctx, table, "airspeed_m_s", p, 0.0, 700.0)
    pitch_deg = _number(ctx, table, "pitch_deg", p, -30.0, 30.0, default=0.0)
    roll_deg = _number(ctx, table, "roll_deg", p, -60.0, 60.0, default=0.0)
    initial = InitialConditions(
        lat_rad=lat_deg * _DEG,
        lon_rad=lon_deg * _DEG,
        alt_m=alt_m,
        heading_rad=heading_deg * _DEG,
        airspeed_m_s=airspeed,
        pitch_rad=pitch_deg * _DEG,
        roll_rad=roll_deg * _DEG,
        on_ground=on_ground,
    )
    return initial, trim


def _array(ctx, table, key, prefix, lo, hi) -> np.ndarray | None:
    name = _join(prefix, key)
    if key not in table:
        return None
    values = table[key]
    if not isinstance(values, list) or not values:
        ctx.fail(name, f"must be a non-empty array of numbers ({_fmt(lo)} to {_fmt(hi)}), got {values!r}")
    out = np.array([_number_value(ctx, f"{name}[{i}]", v, lo, hi) for i, v in enumerate(values)],
                   dtype=np.float64)
    out.setflags(write=False)
    return out


def _parse_stick(ctx, pilot) -> StickTable:
    p = "pilot.stick"
    table = _table(ctx, pilot, "stick", "pilot", required=True)
    _check_keys(ctx, table, p, _STICK_KEYS)
    if "time_s" not in table:
        ctx.fail("pilot.stick.time_s", "required (a strictly increasing array of times, >= 0)")
    time_s = _array(ctx, table, "time_s", p, 0.0, MAX_DURATION_S)
    for i in range(1, len(time_s)):
        if not time_s[i] > time_s[i - 1]:
            ctx.fail(f"pilot.stick.time_s[{i}]",
                     f"{table['time_s'][i]!r} is not after time_s[{i - 1}] = {table['time_s'][i - 1]!r}; "
                     "allowed: strictly increasing times")
    channels = {}
    for channel, (lo, hi) in _STICK_CHANNELS.items():
        arr = _array(ctx, table, channel, p, lo, hi)
        if arr is not None and len(arr) != len(time_s):
            ctx.fail(f"pilot.stick.{channel}",
                     f"has {len(arr)} values but pilot.stick.time_s has {len(time_s)}; allowed: the same length")
        channels[channel] = arr
    interpolation = _string(ctx, table, "interpolation", p, "linear", INTERPOLATIONS)
    return StickTable(time_s=time_s, interpolation=interpolation, **channels)


def _parse_maneuvers(ctx, pilot) -> tuple[Maneuver, ...]:
    if "maneuvers" not in pilot:
        ctx.fail("pilot.maneuvers", "required with pilot.kind = 'maneuvers' (one [[pilot.maneuvers]] table or more)")
    items = pilot["maneuvers"]
    if not isinstance(items, list) or not items:
        ctx.fail("pilot.maneuvers", f"must be a non-empty array of tables ([[pilot.maneuvers]]), got {items!r}")
    result = []
    for i, item in enumerate(items):
        where = f"pilot.maneuvers[{i}]"
        if not isinstance(item, dict):
            ctx.fail(where, f"must be a table ([[pilot.maneuvers]]), got {item!r}")
        kind = item.get("type")
        # parse_maneuver looks the type up in a dict: an unhashable value would raise TypeError
        if not isinstance(kind, str):
            problem = "required" if "type" not in item else f"{kind!r} is not a maneuver"
            ctx.fail(f"{where}.type", f"{problem}; allowed: {', '.join(MANEUVER_SCHEMA)}")
        try:
            result.append(parse_maneuver(item, where=where))
        except ValueError as exc:
            raise ScenarioError(f"{ctx.source}: {exc}", source=ctx.source) from None
    return tuple(result)


def _parse_pilot(ctx, data) -> PilotSpec:
    p = "pilot"
    table = _table(ctx, data, "pilot")
    _check_keys(ctx, table, p, _PILOT_KEYS)
    kind = _string(ctx, table, "kind", p, "none", PILOT_KINDS)
    for key, owner in (("repeat", "maneuvers"), ("maneuvers", "maneuvers"), ("stick", "stick")):
        if key in table and kind != owner:
            ctx.fail(f"pilot.{key}", f"not allowed with pilot.kind = {kind!r}; allowed only with "
                                     f"pilot.kind = {owner!r}")
    repeat = _boolean(ctx, table, "repeat", p, False)
    tremor = _number(ctx, table, "tremor", p, 0.0, 0.2, default=0.0)
    if kind == "none" and tremor != 0.0:
        ctx.fail("pilot.tremor", f"{table['tremor']!r} not allowed with pilot.kind = 'none' "
                                 "(hands off, controls stay at trim); allowed: 0")
    maneuvers = _parse_maneuvers(ctx, table) if kind == "maneuvers" else ()
    stick = _parse_stick(ctx, table) if kind == "stick" else None
    return PilotSpec(kind=kind, maneuvers=maneuvers, repeat=repeat, tremor=tremor, stick=stick)


def _parse_sensors(ctx, data) -> dict:
    p = "sensors"
    table = _table(ctx, data, "sensors")
    _check_keys(ctx, table, p, tuple(_SENSOR_DEFAULTS))
    sensors = {key: _string(ctx, table, key, p, default, nonempty=True)
               for key, default in _SENSOR_DEFAULTS.items()}
    if sensors["imu"] == "off":
        ctx.fail("sensors.imu", "'off' not allowed (the navigation needs an IMU); "
                                "allowed: a preset name or a TOML file path")
    return sensors


def _build(ctx: _Context, data: dict, text: str, path, default_name: str) -> Scenario:
    _check_keys(ctx, data, "", _TOP_KEYS)
    name = _string(ctx, data, "name", "", default_name, nonempty=True)
    if any(ord(c) < 32 for c in name):
        ctx.fail("name", f"{name!r} must be one line without control characters")
    description = _string(ctx, data, "description", "", "")
    aircraft = _check_aircraft(ctx, data.get("aircraft", DEFAULT_AIRCRAFT))
    if "duration_s" not in data:
        ctx.fail("duration_s", f"required (a number, > 0 to {_fmt(MAX_DURATION_S)})")
    duration_s = _check_duration(ctx, data["duration_s"])
    seed = _check_seed(ctx, data["seed"]) if "seed" in data else 0
    freeze_fuel = _boolean(ctx, data, "freeze_fuel", "", True)
    rates = _parse_rates(ctx, data)
    _check_sins_update(ctx, duration_s, rates)
    initial, trim = _parse_initial(ctx, data)
    pilot = _parse_pilot(ctx, data)
    sensors = _parse_sensors(ctx, data)
    return Scenario(
        name=name,
        description=description,
        path=path,
        text=text,
        aircraft=aircraft,
        duration_s=duration_s,
        seed=seed,
        freeze_fuel=freeze_fuel,
        trim=trim,
        rates=rates,
        initial=initial,
        pilot=pilot,
        sensors=sensors,
    )
