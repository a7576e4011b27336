"""The one checker of flightnav's TOML files: scenarios, sensor specs and controls.

Every file a user writes is read and checked here, and every problem becomes one line that
names the file, the key and what is allowed (the fix), e.g.::

    paper.toml: initial.lat_deg: 95.0 out of range; allowed -89.5 to 89.5
    my-imu.toml: gyro_bias_deg_hr: unknown key; allowed: name, ...; did you mean 'gyro_bias_deg_h'?
    controls.toml: line 3, column 7: TOML syntax error: Expected '=' after a key in a key/value pair

Each kind of file has its own exception class (``ScenarioError``, ``SensorSpecError``,
``ControlsError``), all subclasses of :class:`ConfigError`. A :class:`Checker` reports the
problems of one file; a :class:`Section` is one TOML table in it, whose getters check a key
and return its value, or a default when it is absent::

    check = Checker("paper.toml", ScenarioError)
    initial = check.section(data, "initial", required=True)
    initial.keys(("lat_deg", "lon_deg"))
    lat_deg = initial.number("lat_deg", -89.5, 89.5)            # required
    pitch_deg = initial.number("pitch_deg", -30, 30, default=0)

Key paths are written as TOML writes them: ``pilot.maneuvers[0].type``,
``device."Extreme 3D".roll``.
"""

from __future__ import annotations

import difflib
import math
import numbers
import os
import re
import tomllib
from typing import NoReturn

__all__ = [
    "ConfigError", "Checker", "Section", "REQUIRED",
    "is_number", "is_integer", "show", "fmt_number", "key_path", "read_toml", "parse_toml",
]

#: Default of a getter whose key must be present.
REQUIRED = object()

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+\Z")
_TOML_POSITION = re.compile(r"(?s)(.*) \(at line (\d+), column (\d+)\)\Z")
_TOML_AT_END = re.compile(r"(?s)(.*) \(at end of document\)\Z")


class ConfigError(ValueError):
    """A TOML file (or value) that cannot be used; the message is one line (line breaks in it,
    e.g. from a key or a value, are written ``\\n`` and ``\\r``).

    ``source`` (the file) and ``key`` (the key path) hold the message's first two parts when
    known, else ``None``.
    """

    def __init__(self, message: str, source: str | None = None, key: str | None = None):
        super().__init__(str(message).replace("\r", "\\r").replace("\n", "\\n"))
        self.source = source
        self.key = key


def is_number(x) -> bool:
    """A real number (int, float, numpy scalar), not a bool."""
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def is_integer(x) -> bool:
    """An integer (int, numpy integer), not a bool."""
    return isinstance(x, numbers.Integral) and not isinstance(x, bool)


def show(x, limit: int = 40) -> str:
    """A value for a message: ``a table`` for a table, else its repr, cut to ``limit`` characters."""
    if isinstance(x, dict):
        return "a table"
    r = repr(x)
    return r if len(r) <= limit else r[:limit - 3] + "..."


def fmt_number(x) -> str:
    """``5`` for 5.0, else the repr."""
    if isinstance(x, float) and x.is_integer() and abs(x) < 1e15:
        return str(int(x))
    return repr(x)


def key_path(*parts) -> str:
    """A TOML key path: ``key_path("device", "Extreme 3D", "roll")`` is ``device."Extreme 3D".roll``;
    an int part is an array index (``pilot.maneuvers[0]``)."""
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
            continue
        name = p if _BARE_KEY.match(p) else '"' + p.replace("\\", "\\\\").replace('"', '\\"') + '"'
        out = f"{out}.{name}" if out else name
    return out


def _join(prefix: str, name) -> str:
    tail = key_path(name)
    if not prefix:
        return tail
    return prefix + tail if isinstance(name, int) else f"{prefix}.{tail}"


# --------------------------------------------------------------------------------------------
# Reading TOML
# --------------------------------------------------------------------------------------------


def _syntax_message(source: str, exc: tomllib.TOMLDecodeError) -> str:
    message = " ".join(str(exc).split())
    m = _TOML_POSITION.match(message)
    if m:
        return f"{source}: line {m.group(2)}, column {m.group(3)}: TOML syntax error: {m.group(1)}"
    m = _TOML_AT_END.match(message)
    if m:
        return f"{source}: at end of file: TOML syntax error: {m.group(1)}"
    return f"{source}: TOML syntax error: {message}"


def parse_toml(text: str, source: str, error: type[ConfigError] = ConfigError) -> dict:
    """Parse TOML ``text`` (a leading BOM is allowed); a syntax error raises ``error`` with the
    line and column: ``SOURCE: line L, column C: TOML syntax error: ...``."""
    try:
        return tomllib.loads(text[1:] if text.startswith("\ufeff") else text)
    except tomllib.TOMLDecodeError as exc:
        raise error(_syntax_message(source, exc), source=source) from None


def read_toml(path: str | os.PathLike, source: str, error: type[ConfigError] = ConfigError,
              hint: str = "") -> tuple[str, dict]:
    """Read and parse a UTF-8 TOML file: ``(text, data)``.

    ``source`` names the file in messages; ``hint`` (e.g. the names of the shipped files) is
    added to the message of a file that does not exist or is a folder. Raises ``error``.
    """
    more = f"; {hint}" if hint else ""
    try:
        with open(path, "rb") as fh:
            raw = fh.read()
    except FileNotFoundError:
        raise error(f"{source}: cannot read: no such file{more}", source=source) from None
    except IsADirectoryError:
        raise error(f"{source}: cannot read: is a folder, not a TOML file{more}", source=source) from None
    except OSError as exc:
        raise error(f"{source}: cannot read: {exc.strerror or exc}", source=source) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{source}: not UTF-8 text (byte {exc.start}); TOML files must be UTF-8: save it as UTF-8",
                    source=source) from None
    return text, parse_toml(text, source, error)


# --------------------------------------------------------------------------------------------
# Checking values
# --------------------------------------------------------------------------------------------


def _range_text(lo, hi, lo_open: bool) -> str:
    if hi == math.inf:
        return f"{'above' if lo_open else 'at least'} {fmt_number(lo)}"
    return f"{'> ' if lo_open else ''}{fmt_number(lo)} to {fmt_number(hi)}"


class Checker:
    """Reports the problems of one file (``source``) as ``error``: ``SOURCE: KEY: problem``.

    The value checks take the key path (a string) and the value, and return the value
    converted (a float for a number); :meth:`section` gives the getters of one table.
    """

    def __init__(self, source: str, error: type[ConfigError] = ConfigError):
        self.source = source
        self.error = error

    def fail(self, key: str, problem: str) -> NoReturn:
        """Raise ``SOURCE: KEY: problem`` (``SOURCE: problem`` without a key)."""
        parts = [p for p in (self.source, key) if p]
        raise self.error(": ".join([*parts, problem]), source=self.source or None, key=key or None)

    def section(self, data: dict, name=None, prefix: str = "", required: bool = False) -> Section:
        """The table ``name`` of ``data`` (under the key path ``prefix``), or ``data`` itself
        (``name`` None). An absent table is empty, or an error if ``required``."""
        if name is None:
            return Section(self, data, prefix)
        key = _join(prefix, name)
        if name not in data:
            if required:
                self.fail(key, f"required table [{key}] is missing")
            return Section(self, {}, key)
        return Section(self, self.table(key, data[name]), key)

    def table(self, key: str, value) -> dict:
        if not isinstance(value, dict):
            self.fail(key, f"must be a table ([{key}]), got {show(value)}")
        return value

    def unknown_keys(self, table: dict, prefix: str, allowed) -> None:
        """Fail on the first key of ``table`` not in ``allowed`` (:meth:`unknown_key`)."""
        allowed = list(allowed)
        for name in table:
            if name not in allowed:
                self.unknown_key(_join(prefix, name), allowed, name=name)

    def unknown_key(self, key: str, allowed, candidates=None, name=None) -> NoReturn:
        """Fail on the unknown key ``key``: list ``allowed`` and suggest the closest of
        ``candidates`` (default: ``allowed``) to ``name`` (default: ``key``)."""
        name = key if name is None else name
        close = difflib.get_close_matches(name, list(allowed if candidates is None else candidates), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        self.fail(key, f"unknown key; allowed: {', '.join(allowed)}{hint}")

    def number(self, key: str, value, lo=-math.inf, hi=math.inf, lo_open: bool = False) -> float:
        """A finite number in ``[lo, hi]`` (``(lo, hi]`` if ``lo_open``), as a float."""
        allowed = _range_text(lo, hi, lo_open)
        if not is_number(value):
            self.fail(key, f"must be a number ({allowed}), got {show(value)}")
        v = float(value)
        if not ((lo < v if lo_open else lo <= v) and v <= hi and math.isfinite(v)):
            self.fail(key, f"{value!r} out of range; allowed {allowed}")
        return v

    def integer(self, key: str, value, lo: int, hi: int | None = None) -> int:
        """An integer in ``[lo, hi]`` (no upper bound if ``hi`` is None)."""
        allowed = f"{lo} or more" if hi is None else f"{lo} to {hi}"
        if not is_integer(value):
            self.fail(key, f"must be an integer ({allowed}), got {show(value)}")
        value = int(value)
        if value < lo or (hi is not None and value > hi):
            self.fail(key, f"{value!r} out of range; allowed {allowed}")
        return value

    def boolean(self, key: str, value) -> bool:
        if not isinstance(value, bool):
            self.fail(key, f"must be true or false, got {show(value)}")
        return value

    def string(self, key: str, value, choices=None, nonempty: bool = False) -> str:
        """A string, one of ``choices`` if given, not blank if ``nonempty``."""
        if not isinstance(value, str):
            extra = f" ({', '.join(repr(c) for c in choices)})" if choices else ""
            self.fail(key, f"must be a string{extra}, got {show(value)}")
        if choices is not None and value not in choices:
            self.fail(key, f"{value!r} not allowed; allowed: {', '.join(repr(c) for c in choices)}")
        if nonempty and not value.strip():
            self.fail(key, "must not be empty")
        return value


class Section:
    """One table of a file: ``table`` at the key path ``path``, with getters that check a key.

    A getter returns ``default`` when the key is absent; with ``default=REQUIRED`` an absent
    key is an error that says what is wanted.
    """

    def __init__(self, check: Checker, table: dict, path: str = ""):
        self.check = check
        self.table = table
        self.path = path

    def __contains__(self, name) -> bool:
        return name in self.table

    def __getitem__(self, name):
        return self.table[name]

    def key(self, name) -> str:
        """The key path of ``name`` in this table."""
        return _join(self.path, name)

    def fail(self, name, problem: str) -> NoReturn:
        self.check.fail(self.key(name) if name is not None else self.path, problem)

    def keys(self, allowed) -> None:
        """Fail on a key that is not in ``allowed``."""
        self.check.unknown_keys(self.table, self.path, allowed)

    def section(self, name, required: bool = False) -> Section:
        """The sub-table ``name`` (see :meth:`Checker.section`)."""
        return self.check.section(self.table, name, self.path, required)

    def _missing(self, name, default, what: str):
        if default is REQUIRED:
            self.fail(name, f"required ({what})")
        return default

    def number(self, name, lo=-math.inf, hi=math.inf, default=REQUIRED, lo_open: bool = False):
        if name not in self.table:
            return self._missing(name, default, f"a number, {_range_text(lo, hi, lo_open)}")
        return self.check.number(self.key(name), self.table[name], lo, hi, lo_open)

    def integer(self, name, lo: int, hi: int | None = None, default=REQUIRED):
        if name not in self.table:
            return self._missing(name, default, f"an integer, {lo} or more" if hi is None else f"an integer, {lo} to {hi}")
        return self.check.integer(self.key(name), self.table[name], lo, hi)

    def boolean(self, name, default=REQUIRED):
        if name not in self.table:
            return self._missing(name, default, "true or false")
        return self.check.boolean(self.key(name), self.table[name])

    def string(self, name, default=REQUIRED, choices=None, nonempty: bool = False):
        if name not in self.table:
            return self._missing(name, default, "a string")
        return self.check.string(self.key(name), self.table[name], choices, nonempty)
