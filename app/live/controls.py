"""The controls mapping of the live input: joystick axes and buttons, keyboard feel (docs/controls.md).

No pygame here: the mapping is data (:class:`ControlsConfig`), read from ``assets/controls.toml``
and an optional user file, and the axis shaping is pure arithmetic.

Configuration
-------------
:func:`load_controls` reads ``assets/controls.toml`` and an optional user file that
overrides it key by key; see ``docs/controls.md`` for the format. Unknown keys and bad
values raise :class:`ControlsError` with a one-line message naming the file and the key.
"""

from __future__ import annotations

import os
import pathlib
from dataclasses import dataclass, replace

from flightnav.nav.tomlcheck import Checker, ConfigError, Section, is_integer, key_path, parse_toml, read_toml, show

__all__ = [
    "CHANNELS",
    "COMMANDS",
    "apply_deadzone",
    "apply_expo",
    "shape_axis",
    "throttle_from_axis",
    "AxisMap",
    "DeviceMapping",
    "KeyboardSettings",
    "ControlsConfig",
    "ControlsError",
    "load_controls",
    "parse_controls",
    "shipped_controls_file",
    "user_controls_file",
]

CHANNELS = ("roll", "pitch", "rudder", "throttle")

#: Commands the live window understands (keys: :data:`COMMAND_KEYS`; buttons: the mapping's
#: ``buttons``).
COMMANDS = ("pause", "outage", "mark", "restart", "quit", "help", "faster", "slower")


# ------------------------------------------------------------------------------------------
# Axis shaping
# ------------------------------------------------------------------------------------------
def apply_deadzone(x: float, deadzone: float) -> float:
    """Dead zone around centre: 0 for ``|x| <= deadzone``, else
    ``sign(x) (|x| - deadzone) / (1 - deadzone)``: continuous, ±1 at ±1.

    Parameters
    ----------
    x : float
        Axis value, -1..1 (stick units).
    deadzone : float
        Half width of the dead zone, 0 <= deadzone < 1 (stick units).
    """
    a = abs(x)
    if a <= deadzone:
        return 0.0
    y = (a - deadzone) / (1.0 - deadzone)
    return y if x > 0 else -y


def apply_expo(x: float, expo: float) -> float:
    """Exponential response (the RC convention): ``(1 - expo) x + expo x**3``.

    ``expo`` in [0, 1]: 0 is linear; larger values soften the response around centre
    (slope ``1 - expo`` at 0) and keep full travel (±1 at ±1); monotonic for every allowed
    ``expo``.
    """
    return (1.0 - expo) * x + expo * x * x * x


def shape_axis(x: float, m: "AxisMap") -> float:
    """Stick channel value (-1..1) of raw axis value ``x``: clipped to [-1, 1], inverted if
    ``m.invert``, then dead zone and expo. A NaN reads as centre."""
    if not (x == x):
        return 0.0
    x = 1.0 if x > 1.0 else (-1.0 if x < -1.0 else x)
    if m.invert:
        x = -x
    return apply_expo(apply_deadzone(x, m.deadzone), m.expo)


def throttle_from_axis(x: float, m: "AxisMap") -> float:
    """Throttle (0..1) of raw axis value ``x``: ``m.range = (lo, hi)`` maps linearly onto
    0..1 (clipped), reversed if ``m.invert`` (``(-1, 1)``, inverted: -1 gives full power).
    A NaN reads as idle."""
    lo, hi = m.range
    u = (x - lo) / (hi - lo) if x == x else 0.0
    u = 1.0 if u > 1.0 else (0.0 if u < 0.0 else u)
    return 1.0 - u if m.invert else u


# ------------------------------------------------------------------------------------------
# Configuration
# ------------------------------------------------------------------------------------------
class ControlsError(ConfigError):
    """A controls file that cannot be used; the message is one line:
    ``FILE: KEY: problem``. ``source`` and ``key`` hold the first two parts (or None)."""


@dataclass(frozen=True)
class AxisMap:
    """One channel's axis: ``axis`` index (None: not mapped), ``invert``, ``deadzone``
    (stick units, 0..0.9), ``expo`` (0..1); ``range``: the raw values (lo, hi) that map to
    throttle 0 and 1 (throttle only)."""

    axis: int | None = None
    invert: bool = False
    deadzone: float = 0.0
    expo: float = 0.0
    range: tuple = (-1.0, 1.0)


@dataclass(frozen=True)
class DeviceMapping:
    """How one joystick flies: an :class:`AxisMap` per channel, the hat that trims pitch
    (``trim_hat``, None: none) and the buttons that give commands (``buttons``: tuple of
    ``(command, button)``). ``name``: ``"default"`` or the device section's name."""

    name: str = "default"
    roll: AxisMap = AxisMap(0)
    pitch: AxisMap = AxisMap(1)
    rudder: AxisMap = AxisMap()
    throttle: AxisMap = AxisMap()
    trim_hat: int | None = None
    buttons: tuple = ()

    def channel(self, i: int) -> AxisMap:
        """The :class:`AxisMap` of channel ``i`` (0 roll, 1 pitch, 2 rudder, 3 throttle)."""
        return (self.roll, self.pitch, self.rudder, self.throttle)[i]

    def command_of_button(self, button: int) -> str | None:
        for name, b in self.buttons:
            if b == button:
                return name
        return None


@dataclass(frozen=True)
class KeyboardSettings:
    """The keyboard stick's feel. Rates in stick units (or throttle fraction) per second of
    simulation time, deflections and trim in stick units."""

    roll_rate: float = 1.5
    pitch_rate: float = 1.0
    rudder_rate: float = 1.5
    return_rate: float = 3.0
    max_deflection: float = 1.0
    throttle_rate: float = 0.5
    trim_rate: float = 0.1
    trim_limit: float = 0.3
    centre_rate: float = 1.0


@dataclass(frozen=True)
class ControlsConfig:
    """Merged controls configuration (:func:`load_controls`).

    ``devices`` are tried in order (user sections first) by :meth:`mapping_for`; ``sources``
    lists the files read.
    """

    keyboard: KeyboardSettings = KeyboardSettings()
    default: DeviceMapping = DeviceMapping()
    devices: tuple = ()
    sources: tuple = ()

    def mapping_for(self, device_name: str) -> DeviceMapping:
        """The mapping of a joystick: the first device section whose name is contained in
        ``device_name`` (ignoring case), else the default."""
        low = device_name.casefold()
        for m in self.devices:
            if m.name.casefold() in low:
                return m
        return self.default


_KEYBOARD_KEYS = {  # key: (low, high, low bound open)
    "roll_rate": (0.0, 100.0, True),
    "pitch_rate": (0.0, 100.0, True),
    "rudder_rate": (0.0, 100.0, True),
    "return_rate": (0.0, 100.0, True),
    "max_deflection": (0.0, 1.0, True),
    "throttle_rate": (0.0, 100.0, True),
    "trim_rate": (0.0, 100.0, True),
    "trim_limit": (0.0, 1.0, False),
    "centre_rate": (0.0, 100.0, True),
}
_TOP_KEYS = ("keyboard", "default", "device")
_MAPPING_KEYS = ("roll", "pitch", "rudder", "throttle", "trim_hat", "buttons")
_STICK_KEYS = ("axis", "invert", "deadzone", "expo")
_THROTTLE_KEYS = ("axis", "invert", "range")
_MAX_AXIS = 255
_MAX_HAT = 15


def shipped_controls_file() -> pathlib.Path:
    """``assets/controls.toml``."""
    from flightnav.assets import path

    return path("controls.toml")


def user_controls_file() -> pathlib.Path | None:
    """The user's controls file if it exists: ``$FLIGHTNAV_CONTROLS`` if set, else
    ``$XDG_CONFIG_HOME/flightnav/controls.toml`` (``~/.config/flightnav/controls.toml``).
    None if there is none (a ``$FLIGHTNAV_CONTROLS`` that does not exist is returned as is,
    so that loading it reports the error)."""
    env = os.environ.get("FLIGHTNAV_CONTROLS")
    if env:
        return pathlib.Path(env)
    base = os.environ.get("XDG_CONFIG_HOME") or os.path.join(os.path.expanduser("~"), ".config")
    p = pathlib.Path(base) / "flightnav" / "controls.toml"
    return p if p.is_file() else None


def load_controls(user_file: str | os.PathLike | None = None) -> ControlsConfig:
    """Read ``assets/controls.toml``, overridden key by key by ``user_file`` (if given).

    Raises
    ------
    ControlsError
        One line naming the file and the key: unknown keys, bad values, TOML syntax, a file
        that cannot be read.
    """
    shipped = shipped_controls_file()
    parts = [_read_file(shipped, "assets/controls.toml")]
    if user_file is not None:
        parts.append(_read_file(pathlib.Path(user_file), str(user_file)))
    return _build(parts)


def parse_controls(text: str, source: str = "<string>", base: bool = True) -> ControlsConfig:
    """Configuration from TOML ``text`` (named ``source`` in messages) over the shipped file
    (``base`` True) or over the built-in defaults only (``base`` False)."""
    parts = [_read_file(shipped_controls_file(), "assets/controls.toml")] if base else []
    parts.append(_parse_partial(text, source))
    return _build(parts)


def _read_file(p: pathlib.Path, source: str) -> dict:
    _text, data = read_toml(p, source, ControlsError)
    return _parse_data(data, source)


def _parse_partial(text: str, source: str) -> dict:
    return _parse_data(parse_toml(text, source, ControlsError), source)


def _index_or_none(sec: Section, name: str, hi: int) -> int | None:
    v = sec[name]
    if v == "none":
        return None
    if not is_integer(v) or not 0 <= v <= hi:
        sec.fail(name, f"must be an index 0 to {hi} or \"none\", got {show(v)}")
    return int(v)


def _parse_data(data: dict, source: str) -> dict:
    """Validate one file (the checks of :mod:`flightnav.nav.tomlcheck`); return its normalized
    content (only the keys it sets)."""
    top = Checker(source, ControlsError).section(data)
    top.keys(_TOP_KEYS)
    out: dict = {"source": source, "keyboard": {}, "default": {}, "device": {}}
    kb = top.section("keyboard")
    kb.keys(tuple(_KEYBOARD_KEYS))
    for k in kb.table:
        lo, hi, lo_open = _KEYBOARD_KEYS[k]
        out["keyboard"][k] = kb.number(k, lo, hi, lo_open=lo_open)
    out["default"] = _parse_mapping(top.section("default"))
    devs = top.section("device")
    seen: dict[str, str] = {}
    for name in devs.table:
        if not name.strip():
            devs.fail(name, "device name must not be empty")
        if name.casefold() in seen:
            devs.fail(name, f"same device as [{key_path('device', seen[name.casefold()])}] (names ignore case)")
        seen[name.casefold()] = name
        out["device"][name] = _parse_mapping(devs.section(name))
    return out


def _parse_mapping(sec: Section) -> dict:
    sec.keys(_MAPPING_KEYS)
    out: dict = {}
    for ch in CHANNELS:
        if ch not in sec:
            continue
        tab = sec.section(ch)
        tab.keys(_THROTTLE_KEYS if ch == "throttle" else _STICK_KEYS)
        m: dict = {}
        for k, v in tab.table.items():
            if k == "axis":
                m[k] = _index_or_none(tab, k, _MAX_AXIS)
            elif k == "invert":
                m[k] = tab.boolean(k)
            elif k == "deadzone":
                m[k] = tab.number(k, 0.0, 0.9)
            elif k == "expo":
                m[k] = tab.number(k, 0.0, 1.0)
            else:  # range
                if not isinstance(v, list) or len(v) != 2:
                    tab.fail(k, f"must be an array of two raw axis values [low, high], got {show(v)}")
                lo, hi = (tab.check.number(tab.key(k), x, -1.0, 1.0) for x in v)
                if not hi - lo >= 0.1:
                    tab.fail(k, f"[{lo:g}, {hi:g}]: low must be below high by at least 0.1 (use invert to reverse)")
                m[k] = (lo, hi)
        out[ch] = m
    if "trim_hat" in sec:
        out["trim_hat"] = _index_or_none(sec, "trim_hat", _MAX_HAT)
    if "buttons" in sec:
        buttons = sec.section("buttons")
        buttons.keys(COMMANDS)
        out["buttons"] = {k: _index_or_none(buttons, k, _MAX_AXIS) for k in buttons.table}
    return out


def _merge_mapping(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        out[k] = {**out.get(k, {}), **v} if isinstance(v, dict) else v
    return out


def _build(parts: list[dict]) -> ControlsConfig:
    keyboard: dict = {}
    default: dict = {}
    devices: dict[str, tuple[str, dict]] = {}  # casefolded name -> (name, partial)
    order: list[str] = []
    for part in parts:
        keyboard.update(part["keyboard"])
        default = _merge_mapping(default, part["default"])
        new = []
        for name, sec in part["device"].items():
            key = name.casefold()
            if key in devices:
                devices[key] = (devices[key][0], _merge_mapping(devices[key][1], sec))
                order.remove(key)
            else:
                devices[key] = (name, sec)
            new.append(key)
        order = new + order  # a later file's sections are tried first
    default_map = _mapping("default", default)
    dev_maps = tuple(_mapping(devices[k][0], _merge_mapping(default, devices[k][1])) for k in order)
    return ControlsConfig(KeyboardSettings(**keyboard), default_map, dev_maps, tuple(p["source"] for p in parts))


def _mapping(name: str, d: dict) -> DeviceMapping:
    base = DeviceMapping()
    chans = {ch: replace(base.channel(i), **d.get(ch, {})) for i, ch in enumerate(CHANNELS)}
    buttons = tuple(sorted((k, v) for k, v in d.get("buttons", {}).items() if v is not None))
    return DeviceMapping(name, chans["roll"], chans["pitch"], chans["rudder"], chans["throttle"],
                         d.get("trim_hat", base.trim_hat), buttons)
