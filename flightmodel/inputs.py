"""Live pilot input: joystick and keyboard, event-driven, as :class:`~flightmodel.pilot.InputSource`.

The layer is independent of pygame's global state (``pygame.key.get_pressed()`` and
``Joystick.get_axis()`` are never read while flying; posted events do not update them
anyway): *events in, state out*.

1. The window's event loop hands every pygame event to a live source,
   ``source.handle_pygame(event, time_s)`` (``time_s``: the simulation time,
   ``FlightLoop.time_s``, so that the events it raises land at the right place in the flight
   file). :class:`PygameTranslator` turns the event into one of our small records
   (:class:`AxisMotion`, :class:`ButtonChange`, :class:`HatMotion`, :class:`KeyChange`,
   :class:`DeviceAdded`, :class:`DeviceRemoved`, :class:`WindowChange`), and
   :meth:`LiveInput.handle` applies the record at once: it updates the axis values, the held
   keys, the connected devices, the warning, and queues *commands*. Tests (and replays of
   recorded input) call :meth:`LiveInput.handle` with records directly, or hand synthetic
   ``pygame.event.Event`` objects to :meth:`LiveInput.handle_pygame`.
2. Keys and buttons that are not controls (P pause, G outage, M mark, R restart, H help,
   ``[``/``]`` slower/faster, Esc and closing the window quit) become :class:`Command`
   records, drained by the application with :meth:`LiveInput.drain_commands`, also while
   the simulation is paused (no pilot tick runs then).
3. Every pilot tick the flight loop calls :meth:`LiveInput.controls` with the latest
   :class:`~flightmodel.aircraft.AircraftState`: the keyboard stick is integrated over the
   simulation time since the last tick (``state.t_s``), the joystick axes are shaped
   (dead zone, expo, inversion) and the result is returned as trimmed controls plus
   deflection.

Sign conventions are flightnav's (:class:`~flightmodel.aircraft.Controls`): roll + = roll
right, pitch + = nose up, rudder + = nose right, each in [-1, 1]; throttle in [0, 1]. Stick
centred = the trimmed controls given to :meth:`LiveInput.reset`: a source returns
``trim + pitch_trim_offset + deflection``, clipped.

Sources
-------
:class:`KeyboardInput`
    The keyboard flies every channel (see :data:`CONTROL_KEYS`, :func:`key_help`).
:class:`JoystickInput`
    Joysticks fly every channel their mapping gives; the keyboard can still move the rudder
    and the throttle when no connected stick maps them. Without a joystick the stick is
    centred and :attr:`LiveInput.warning` says so.
:class:`AutoInput`
    A joystick when one is connected, else the keyboard, switching on hot-plug; the
    keyboard flies any channel the joystick lacks (a gamepad's rudder and throttle).
:func:`make_live_input`
    ``kind="auto" | "joystick" | "keyboard"`` → one of the three.

Hot-plug
--------
Several joysticks may be connected (a stick and a separate throttle): each channel comes
from the first connected device whose mapping gives it (in the order they were
connected). When the device flying a channel is unplugged, the channel goes to the next
device that maps it, else to the keyboard stick, which starts at the last deflection and
returns to centre at ``return_rate`` (0.33 s from full deflection): the stick is centred
(trim), the throttle held where it was. A ``"warning"`` event is raised and
:attr:`LiveInput.warning` holds the text for the HUD until a joystick is plugged in again
(or :meth:`LiveInput.clear_warning`). Plugging a stick in takes over at once (``"input"``
event) for roll, pitch and rudder; its throttle lever takes over once it is moved
(by more than :data:`THROTTLE_PICKUP` of its raw range), so the throttle does not jump to
wherever the lever happens to be, or to the 0 that SDL reports before the first motion.
The same pick-up applies after :meth:`LiveInput.reset` (the trimmed throttle holds until the
lever moves).

Keyboard stick
--------------
:class:`KeyStick` holds the keys down and integrates, against simulation time, a
deflection per stick channel: while a key is held the deflection moves toward
±``max_deflection`` at the channel's rate (``roll_rate``, ``pitch_rate``, ``rudder_rate``,
stick units per second); released, it returns toward centre at ``return_rate``. Reversing
goes back to centre at ``return_rate``, then on at the channel's rate. The motion is
piecewise linear and exact (not a per-tick increment): the same key presses give the same
deflections at any pilot rate. Keys are seen at the pilot ticks: a press or a release takes
effect from the start of the tick interval it falls in (held times are rounded to whole
ticks, not lost), and a tap shorter than one interval counts for one interval, so a tap
between two ticks still nudges the stick. The throttle is a lever: it
moves at ``throttle_rate`` while a throttle key is held and stays where it is left; digit
keys 1..9 and 0 send it (at the same rate) to 10..90 % and 100 %. Pitch trim keys (and a
joystick's hat) move a pitch trim offset at ``trim_rate``, within ±``trim_limit``; the
centre key returns it to zero at ``centre_rate``.

Configuration
-------------
:func:`load_controls` reads ``assets/controls.toml`` and an optional user file that
overrides it key by key; see ``docs/controls.md`` for the format. Unknown keys and bad
values raise :class:`ControlsError` with a one-line message naming the file and the key.

``python -m flightnav.flightmodel.inputs`` lists the connected joysticks and the mapping each gets;
``--watch S`` prints their raw axes and the controls they give for S seconds.
"""

from __future__ import annotations

import math
import os
import pathlib
import tomllib
from dataclasses import dataclass, field, replace
from typing import Iterable, NamedTuple, Sequence

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import pygame  # noqa: E402

from flightnav.flightmodel.aircraft import AircraftState, Controls  # noqa: E402
from flightnav.flightmodel.pilot import InputSource  # noqa: E402

__all__ = [
    # records
    "AxisMotion",
    "ButtonChange",
    "HatMotion",
    "KeyChange",
    "DeviceAdded",
    "DeviceRemoved",
    "WindowChange",
    "Command",
    "COMMANDS",
    "PygameTranslator",
    # shaping
    "apply_deadzone",
    "apply_expo",
    "shape_axis",
    "throttle_from_axis",
    # configuration
    "AxisMap",
    "DeviceMapping",
    "KeyboardSettings",
    "ControlsConfig",
    "ControlsError",
    "load_controls",
    "parse_controls",
    "shipped_controls_file",
    "user_controls_file",
    # keyboard
    "CONTROL_KEYS",
    "COMMAND_KEYS",
    "KeyStick",
    "key_help",
    # sources
    "LiveInput",
    "KeyboardInput",
    "JoystickInput",
    "AutoInput",
    "make_live_input",
    "THROTTLE_PICKUP",
]

CHANNELS = ("roll", "pitch", "rudder", "throttle")

#: A joystick's throttle lever takes over once it has moved this much, raw axis units
#: (the raw range is -1..1, so 0.05 is 2.5 % of the lever's travel).
THROTTLE_PICKUP = 0.05


# ------------------------------------------------------------------------------------------
# Records: what happened, when (time_s: the feeder's clock, normally the simulation time, s)
# ------------------------------------------------------------------------------------------
class AxisMotion(NamedTuple):
    """Joystick axis ``axis`` of device ``device`` (SDL instance id) moved to ``value``
    (raw, -1..1)."""

    t: float
    device: int
    axis: int
    value: float


class ButtonChange(NamedTuple):
    """Joystick button pressed (``pressed`` True) or released."""

    t: float
    device: int
    button: int
    pressed: bool


class HatMotion(NamedTuple):
    """Joystick hat ``hat`` moved to ``value = (x, y)``, each -1, 0 or 1 (y = +1: up)."""

    t: float
    device: int
    hat: int
    value: tuple


class KeyChange(NamedTuple):
    """Key ``key`` (a pygame key code, ``pygame.K_*``) pressed or released; ``mod``: the
    modifier bits (``pygame.KMOD_*``)."""

    t: float
    key: int
    pressed: bool
    mod: int = 0


class DeviceAdded(NamedTuple):
    """A joystick was connected (or found at start). ``axes``: the raw axis values known at
    connection (may be empty: then all zero)."""

    t: float
    device: int
    name: str
    n_axes: int
    n_buttons: int = 0
    n_hats: int = 0
    axes: tuple = ()
    guid: str = ""


class DeviceRemoved(NamedTuple):
    """The joystick with SDL instance id ``device`` was unplugged."""

    t: float
    device: int


class WindowChange(NamedTuple):
    """``what``: ``"quit"`` (the window was closed) or ``"focus_lost"`` (keys are released)."""

    t: float
    what: str


#: Commands the live window understands (keys: :data:`COMMAND_KEYS`; buttons: the mapping's
#: ``buttons``).
COMMANDS = ("pause", "outage", "mark", "restart", "quit", "help", "faster", "slower")


class Command(NamedTuple):
    """A non-control action for the application: ``name`` in :data:`COMMANDS`; ``detail``
    says where it came from (``"key P"``, ``"button 0 of 'Logitech Extreme 3D'"``,
    ``"window closed"``)."""

    t: float
    name: str
    detail: str = ""


InputRecord = AxisMotion | ButtonChange | HatMotion | KeyChange | DeviceAdded | DeviceRemoved | WindowChange


# ------------------------------------------------------------------------------------------
# pygame events -> records
# ------------------------------------------------------------------------------------------
class PygameTranslator:
    """Translates pygame events into input records, opening joysticks as they appear.

    A real ``JOYDEVICEADDED`` event carries only a ``device_index``: the translator opens the
    device (``pygame.joystick.Joystick``), keeps it open, and reads its name, instance id,
    axis count and current axis values. A synthetic event (one that has a ``name``
    attribute, as a test posts it) is translated from its own attributes, without a device:
    ``instance_id``, ``name``, ``num_axes`` (default 4), ``num_buttons``, ``num_hats``,
    ``axes`` (tuple), ``guid``.

    Parameters
    ----------
    open_devices : bool
        Open real devices on ``JOYDEVICEADDED`` (False: such events are dropped).
    """

    def __init__(self, open_devices: bool = True):
        self.open_devices = open_devices
        self._joysticks: dict[int, object] = {}  # instance id -> pygame Joystick (kept open)

    def translate(self, event, time_s: float) -> InputRecord | None:
        """The record of a pygame ``event`` at ``time_s`` (s), or None if it is not input."""
        et = event.type
        t = float(time_s)
        if et == pygame.JOYAXISMOTION:
            return AxisMotion(t, _instance(event), int(event.axis), float(event.value))
        if et == pygame.KEYDOWN or et == pygame.KEYUP:
            return KeyChange(t, int(event.key), et == pygame.KEYDOWN, int(getattr(event, "mod", 0)))
        if et == pygame.JOYHATMOTION:
            x, y = event.value
            return HatMotion(t, _instance(event), int(event.hat), (int(x), int(y)))
        if et == pygame.JOYBUTTONDOWN or et == pygame.JOYBUTTONUP:
            return ButtonChange(t, _instance(event), int(event.button), et == pygame.JOYBUTTONDOWN)
        if et == pygame.JOYDEVICEADDED:
            return self._added(event, t)
        if et == pygame.JOYDEVICEREMOVED:
            iid = _instance(event)
            self._joysticks.pop(iid, None)
            return DeviceRemoved(t, iid)
        if et == pygame.QUIT:
            return WindowChange(t, "quit")
        if et == pygame.WINDOWFOCUSLOST:
            return WindowChange(t, "focus_lost")
        return None

    def _added(self, event, t: float) -> DeviceAdded | None:
        d = event.__dict__
        if "name" in d:  # synthetic
            n_axes = int(d.get("num_axes", 4))
            axes = tuple(float(v) for v in d.get("axes", ()))
            return DeviceAdded(t, int(d.get("instance_id", d.get("device_index", 0))), str(d["name"]), n_axes,
                               int(d.get("num_buttons", 0)), int(d.get("num_hats", 0)), axes, str(d.get("guid", "")))
        if not self.open_devices:
            return None
        return self._open(int(event.device_index), t)

    def _open(self, index: int, t: float) -> DeviceAdded | None:
        try:
            if not pygame.joystick.get_init():
                pygame.joystick.init()
            js = pygame.joystick.Joystick(index)
            iid = js.get_instance_id()
            if iid in self._joysticks:
                return None  # already open (found by scan, then announced by SDL)
            self._joysticks[iid] = js
            n_axes = js.get_numaxes()
            return DeviceAdded(t, iid, js.get_name(), n_axes, js.get_numbuttons(), js.get_numhats(),
                               tuple(js.get_axis(i) for i in range(n_axes)), js.get_guid())
        except pygame.error:
            return None

    def scan(self, time_s: float) -> list[DeviceAdded]:
        """Records of the joysticks connected now (opened now; those already open are left
        out). SDL also announces present devices with ``JOYDEVICEADDED`` events; they are
        dropped as duplicates."""
        if not self.open_devices:
            return []
        if not pygame.joystick.get_init():
            pygame.joystick.init()
        out = []
        for i in range(pygame.joystick.get_count()):
            rec = self._open(i, float(time_s))
            if rec is not None:
                out.append(rec)
        return out


def _instance(event) -> int:
    d = event.__dict__
    return int(d["instance_id"] if "instance_id" in d else d.get("joy", 0))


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
class ControlsError(ValueError):
    """A controls file that cannot be used; the message is one line:
    ``FILE: KEY: problem``. ``source`` and ``key`` hold the first two parts (or None)."""

    def __init__(self, message: str, source: str | None = None, key: str | None = None):
        message = " ".join(str(message).split())
        super().__init__(message)
        self.source = source
        self.key = key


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
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ControlsError(f"{source}: cannot read: {exc.strerror or exc}", source=source) from None
    except UnicodeDecodeError as exc:
        raise ControlsError(f"{source}: not UTF-8 text ({exc.reason} at byte {exc.start}); TOML files must be UTF-8: "
                            "save it as UTF-8", source=source) from None
    return _parse_partial(text, source)


def _keypath(parts: Sequence[str]) -> str:
    out = []
    for p in parts:
        bare = p and all(c.isalnum() or c in "_-" for c in p)
        out.append(p if bare else '"' + p.replace("\\", "\\\\").replace('"', '\\"') + '"')
    return ".".join(out)


class _Ctx:
    def __init__(self, source: str):
        self.source = source

    def fail(self, parts: Sequence[str], problem: str):
        key = _keypath(parts)
        raise ControlsError(f"{self.source}: {key}: {problem}" if key else f"{self.source}: {problem}",
                            source=self.source, key=key or None)

    def keys(self, table: dict, parts: Sequence[str], allowed: Sequence[str]) -> None:
        for k in table:
            if k not in allowed:
                self.fail([*parts, k], f"unknown key; allowed: {', '.join(allowed)}")

    def table(self, value, parts: Sequence[str]) -> dict:
        if not isinstance(value, dict):
            self.fail(parts, f"must be a table, got {_show(value)}")
        return value


def _show(v) -> str:
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return "an array"
    return repr(v)


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(ctx: _Ctx, v, parts, lo: float, hi: float, lo_open: bool = False) -> float:
    if not _is_number(v) or not math.isfinite(v):
        ctx.fail(parts, f"must be a number, got {_show(v)}")
    if v < lo or v > hi or (lo_open and v == lo):
        ctx.fail(parts, f"{v!r} out of range; allowed {'above' if lo_open else 'from'} {lo:g} to {hi:g}")
    return float(v)


def _index_or_none(ctx: _Ctx, v, parts, hi: int) -> int | None:
    if v == "none":
        return None
    if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= hi:
        ctx.fail(parts, f"must be an index 0 to {hi} or \"none\", got {_show(v)}")
    return int(v)


def _parse_partial(text: str, source: str) -> dict:
    """Validate one file; return its normalized content (only the keys it sets)."""
    ctx = _Ctx(source)
    try:
        data = tomllib.loads(text[1:] if text.startswith("\ufeff") else text)
    except tomllib.TOMLDecodeError as exc:
        raise ControlsError(f"{source}: TOML syntax error: {exc}", source=source) from None
    ctx.keys(data, [], _TOP_KEYS)
    out: dict = {"source": source, "keyboard": {}, "default": {}, "device": {}}
    if "keyboard" in data:
        kb = ctx.table(data["keyboard"], ["keyboard"])
        ctx.keys(kb, ["keyboard"], tuple(_KEYBOARD_KEYS))
        for k, v in kb.items():
            lo, hi, lo_open = _KEYBOARD_KEYS[k]
            out["keyboard"][k] = _number(ctx, v, ["keyboard", k], lo, hi, lo_open)
    if "default" in data:
        out["default"] = _parse_mapping(ctx, ctx.table(data["default"], ["default"]), ["default"])
    if "device" in data:
        devs = ctx.table(data["device"], ["device"])
        seen: dict[str, str] = {}
        for name, sec in devs.items():
            parts = ["device", name]
            if not name.strip():
                ctx.fail(parts, "device name must not be empty")
            if name.casefold() in seen:
                ctx.fail(parts, f"same device as [device.{_keypath([seen[name.casefold()]])}] (names ignore case)")
            seen[name.casefold()] = name
            out["device"][name] = _parse_mapping(ctx, ctx.table(sec, parts), parts)
    return out


def _parse_mapping(ctx: _Ctx, sec: dict, parts: list) -> dict:
    ctx.keys(sec, parts, _MAPPING_KEYS)
    out: dict = {}
    for ch in CHANNELS:
        if ch not in sec:
            continue
        p = [*parts, ch]
        tab = ctx.table(sec[ch], p)
        allowed = _THROTTLE_KEYS if ch == "throttle" else _STICK_KEYS
        ctx.keys(tab, p, allowed)
        m: dict = {}
        for k, v in tab.items():
            q = [*p, k]
            if k == "axis":
                m[k] = _index_or_none(ctx, v, q, _MAX_AXIS)
            elif k == "invert":
                if not isinstance(v, bool):
                    ctx.fail(q, f"must be true or false, got {_show(v)}")
                m[k] = v
            elif k == "deadzone":
                m[k] = _number(ctx, v, q, 0.0, 0.9)
            elif k == "expo":
                m[k] = _number(ctx, v, q, 0.0, 1.0)
            else:  # range
                if not isinstance(v, list) or len(v) != 2:
                    ctx.fail(q, f"must be an array of two raw axis values [low, high], got {_show(v)}")
                lo = _number(ctx, v[0], q, -1.0, 1.0)
                hi = _number(ctx, v[1], q, -1.0, 1.0)
                if not hi - lo >= 0.1:
                    ctx.fail(q, f"[{lo:g}, {hi:g}]: low must be below high by at least 0.1 (use invert to reverse)")
                m[k] = (lo, hi)
        out[ch] = m
    if "trim_hat" in sec:
        out["trim_hat"] = _index_or_none(ctx, sec["trim_hat"], [*parts, "trim_hat"], _MAX_HAT)
    if "buttons" in sec:
        p = [*parts, "buttons"]
        tab = ctx.table(sec["buttons"], p)
        ctx.keys(tab, p, COMMANDS)
        out["buttons"] = {k: _index_or_none(ctx, v, [*p, k], _MAX_AXIS) for k, v in tab.items()}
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


# ------------------------------------------------------------------------------------------
# Keyboard
# ------------------------------------------------------------------------------------------
def _control_keys() -> dict[int, str]:
    k = {}
    for key in (pygame.K_LEFT, pygame.K_KP_4):
        k[key] = "roll_left"
    for key in (pygame.K_RIGHT, pygame.K_KP_6):
        k[key] = "roll_right"
    for key in (pygame.K_UP, pygame.K_KP_8):
        k[key] = "pitch_down"
    for key in (pygame.K_DOWN, pygame.K_KP_2):
        k[key] = "pitch_up"
    for key in (pygame.K_KP_0, pygame.K_INSERT, pygame.K_z):
        k[key] = "rudder_left"
    for key in (pygame.K_KP_ENTER, pygame.K_x):
        k[key] = "rudder_right"
    for key in (pygame.K_PAGEUP, pygame.K_KP_9, pygame.K_KP_PLUS, pygame.K_PLUS, pygame.K_EQUALS):
        k[key] = "throttle_up"
    for key in (pygame.K_PAGEDOWN, pygame.K_KP_3, pygame.K_KP_MINUS, pygame.K_MINUS):
        k[key] = "throttle_down"
    for key in (pygame.K_HOME, pygame.K_KP_7):
        k[key] = "trim_down"
    for key in (pygame.K_END, pygame.K_KP_1):
        k[key] = "trim_up"
    for key in (pygame.K_KP_5, pygame.K_c):
        k[key] = "centre"
    for i, key in enumerate((pygame.K_1, pygame.K_2, pygame.K_3, pygame.K_4, pygame.K_5,
                             pygame.K_6, pygame.K_7, pygame.K_8, pygame.K_9, pygame.K_0)):
        k[key] = f"throttle_{10 * (i + 1)}"
    return k


#: Key code (``pygame.K_*``) -> control action of the keyboard stick: ``roll_left``,
#: ``roll_right``, ``pitch_down`` (nose down), ``pitch_up``, ``rudder_left``,
#: ``rudder_right``, ``throttle_up``, ``throttle_down``, ``trim_down`` (nose down),
#: ``trim_up``, ``centre``, ``throttle_10`` .. ``throttle_100``.
CONTROL_KEYS: dict[int, str] = _control_keys()

#: Key code -> command (:data:`COMMANDS`). Commands ignore keys pressed with Ctrl, Alt or
#: the system key.
COMMAND_KEYS: dict[int, str] = {
    pygame.K_p: "pause",
    pygame.K_g: "outage",
    pygame.K_m: "mark",
    pygame.K_r: "restart",
    pygame.K_ESCAPE: "quit",
    pygame.K_h: "help",
    pygame.K_F1: "help",
    pygame.K_RIGHTBRACKET: "faster",
    pygame.K_LEFTBRACKET: "slower",
}

_NO_COMMAND_MODS = pygame.KMOD_CTRL | pygame.KMOD_ALT | pygame.KMOD_GUI

# (keys, action) lines of the on-screen help, by group
_HELP_STICK = [
    ("Left/Right, Num 4/6", "roll left / right"),
    ("Up/Down, Num 8/2", "pitch: nose down / nose up"),
]
_HELP_RUDDER = [("Num 0/Enter, Ins, Z/X", "rudder: nose left / right")]
_HELP_THROTTLE = [
    ("PgUp/PgDn, Num 9/3, +/-", "throttle up / down"),
    ("1..9, 0", "throttle 10..90 %, 100 %"),
]
_HELP_TRIM = [
    ("Home/End, Num 7/1", "pitch trim: nose down / nose up"),
    ("Num 5, C", "centre: trim back to zero"),
]
_HELP_COMMANDS = [
    ("P", "pause / resume"),
    ("[ / ]", "slower / faster (time acceleration)"),
    ("G", "BDII outage on / off"),
    ("M", "mark an event"),
    ("R", "restart the flight"),
    ("H, F1", "show / hide this help"),
    ("Esc", "quit (the flight is saved)"),
]


def key_help(keyboard_channels: Iterable[str] = CHANNELS) -> list[tuple[str, str]]:
    """(keys, action) lines for the HUD's on-screen help.

    Parameters
    ----------
    keyboard_channels : iterable of str
        The channels the keyboard flies (of ``"roll"``, ``"pitch"``, ``"rudder"``,
        ``"throttle"``); the pitch trim and the commands are always listed.
    """
    ch = set(keyboard_channels)
    lines: list[tuple[str, str]] = []
    if "roll" in ch:
        lines.append(_HELP_STICK[0])
    if "pitch" in ch:
        lines.append(_HELP_STICK[1])
    if "rudder" in ch:
        lines += _HELP_RUDDER
    if "throttle" in ch:
        lines += _HELP_THROTTLE
    return lines + _HELP_TRIM + _HELP_COMMANDS


def _slew(x: float, target: float, dt: float, rate_away: float, rate_back: float) -> float:
    """``x`` moved toward ``target`` for ``dt`` seconds: at ``rate_back`` while ``|x|``
    decreases (toward centre), at ``rate_away`` while it grows; exact piecewise linear."""
    if dt <= 0.0 or x == target:
        return x
    s = 1.0 if target > x else -1.0
    if x * s < 0.0:  # on the far side of centre: back toward it first
        stop = target if target * s <= 0.0 else 0.0  # the target if it lies before centre
        need = (stop - x) * s / rate_back
        if need >= dt:
            return x + s * rate_back * dt
        x = stop
        dt -= need
        if x == target:
            return x
    step = rate_away * dt
    return target if step >= (target - x) * s else x + s * step


class KeyStick:
    """The keyboard stick: keys in, deflections out, integrated over time (see the module
    docstring, "Keyboard stick").

    Parameters
    ----------
    settings : KeyboardSettings
        Rates (per second) and limits (stick units).
    bindings : dict, optional
        Key code -> action (default :data:`CONTROL_KEYS`).

    Attributes
    ----------
    deflection : list of float
        Roll, pitch, rudder deflections from centre, stick units.
    throttle : float
        Throttle lever, 0..1.
    trim : float
        Pitch trim offset, stick units (+ = nose up).
    """

    def __init__(self, settings: KeyboardSettings = KeyboardSettings(), bindings: dict | None = None):
        self.settings = settings
        self.bindings = CONTROL_KEYS if bindings is None else bindings
        self._held: dict[int, str] = {}  # key -> action
        self._touched: set[str] = set()  # actions down at some time since the last advance
        self.deflection = [0.0, 0.0, 0.0]
        self.throttle = 0.0
        self.trim = 0.0
        self._setpoint: float | None = None
        self._centring = False

    def reset(self, throttle: float) -> None:
        """Centre the stick, zero the trim, put the throttle lever at ``throttle`` (0..1).
        Keys still held stay held."""
        self.deflection = [0.0, 0.0, 0.0]
        self.trim = 0.0
        self.throttle = throttle
        self._setpoint = None
        self._centring = False
        self._touched = set(self._held.values())

    def key(self, key: int, pressed: bool) -> bool:
        """A key went down or up; True if it is one of the stick's keys. Repeated presses of
        a key already down (key repeat) change nothing."""
        action = self.bindings.get(key)
        if action is None:
            return False
        if pressed:
            if key in self._held:
                return True
            self._held[key] = action
            self._touched.add(action)
            if action == "centre":
                self._centring = True
            elif action.startswith("throttle_") and action[9:].isdigit():
                self._setpoint = int(action[9:]) / 100.0
        else:
            self._held.pop(key, None)
        return True

    def release_all(self) -> None:
        """Release every key (the window lost the focus)."""
        self._held.clear()

    def set_throttle(self, throttle: float) -> None:
        """Put the lever at ``throttle`` (0..1), cancelling a digit-key setpoint."""
        self.throttle = throttle
        self._setpoint = None

    @property
    def held(self) -> frozenset:
        """The actions whose keys are down now."""
        return frozenset(self._held.values())

    def advance(self, dt: float, enabled: Sequence[bool] = (True, True, True, True), trim_input: int = 0) -> None:
        """Integrate ``dt`` seconds (negative counts as 0).

        Parameters
        ----------
        dt : float
            Time step, s (simulation time).
        enabled : sequence of 4 bool
            Whether the keys move roll, pitch, rudder and throttle (a disabled stick channel
            returns to centre; a disabled throttle stays).
        trim_input : int
            Extra pitch trim command from a joystick hat: +1 nose up, -1 nose down, 0.
        """
        st = self.settings
        acts = self._touched | set(self._held.values())
        self._touched = set()
        dt = dt if dt > 0.0 else 0.0
        rates = (st.roll_rate, st.pitch_rate, st.rudder_rate)
        lim = st.max_deflection
        for i, (neg, pos) in enumerate((("roll_left", "roll_right"), ("pitch_down", "pitch_up"),
                                        ("rudder_left", "rudder_right"))):
            d = ((pos in acts) - (neg in acts)) if enabled[i] else 0
            self.deflection[i] = _slew(self.deflection[i], d * lim, dt, rates[i], st.return_rate)
        if enabled[3]:
            d = ("throttle_up" in acts) - ("throttle_down" in acts)
            if d:
                self._setpoint = None
                self.throttle = _toward(self.throttle, 1.0 if d > 0 else 0.0, st.throttle_rate * dt)
            elif self._setpoint is not None:
                self.throttle = _toward(self.throttle, self._setpoint, st.throttle_rate * dt)
                if self.throttle == self._setpoint:
                    self._setpoint = None
        d = ("trim_up" in acts) - ("trim_down" in acts) + trim_input
        if d:
            self._centring = False
            d = 1 if d > 0 else -1
            self.trim = _toward(self.trim, d * st.trim_limit, st.trim_rate * dt)
        elif self._centring:
            self.trim = _toward(self.trim, 0.0, st.centre_rate * dt)
            if self.trim == 0.0:
                self._centring = False


def _key_name(key: int) -> str:
    try:
        return pygame.key.name(key).upper() or str(key)
    except (pygame.error, ValueError):
        return str(key)


def _toward(x: float, target: float, step: float) -> float:
    if abs(target - x) <= step:
        return target
    return x + step if target > x else x - step


# ------------------------------------------------------------------------------------------
# Live sources
# ------------------------------------------------------------------------------------------
@dataclass(eq=False)
class _Device:
    id: int
    name: str
    mapping: DeviceMapping
    axes: list
    hats: dict = field(default_factory=dict)
    throttle_live: bool = False
    throttle_raw0: float = 0.0
    fresh: bool = True  # connected since the last pilot tick (its lever pick-up started then)

    def axis(self, i: int) -> float:
        return self.axes[i] if i < len(self.axes) else 0.0

    def maps(self, ch: int) -> bool:
        a = self.mapping.channel(ch).axis
        return a is not None and a < len(self.axes)


class LiveInput(InputSource):
    """Base of the live sources: joysticks and keyboard through input records.

    Parameters
    ----------
    config : ControlsConfig, optional
        Mapping and keyboard feel (default: :func:`load_controls` of the shipped file).
    translator : PygameTranslator, optional
        Used by :meth:`handle_pygame` and :meth:`scan_devices` (default: a new one).

    Notes
    -----
    Subclasses only choose the mode (``"keyboard"``, ``"joystick"``, ``"auto"``); see the
    module docstring for what each mode flies.
    """

    name = "live"
    mode = "auto"

    def __init__(self, config: ControlsConfig | None = None, *, translator: PygameTranslator | None = None):
        super().__init__()
        self.config = load_controls() if config is None else config
        self.translator = PygameTranslator() if translator is None else translator
        self.keys = KeyStick(self.config.keyboard)
        self._devices: dict[int, _Device] = {}  # connection order
        self._commands: list[Command] = []
        self._down: set[int] = set()  # keys down (for key repeat)
        self._trim = Controls()
        self._t: float | None = None
        self._out = Controls()
        self._owner: list[_Device | None] = [None, None, None, None]
        self._thr_hold = 0.0
        self._warning: str | None = None
        self.keys.reset(0.0)

    # -- events in ----------------------------------------------------------------------
    def handle_pygame(self, event, time_s: float) -> bool:
        """Translate a pygame event (:class:`PygameTranslator`) and :meth:`handle` it.

        Parameters
        ----------
        event : pygame.event.Event
        time_s : float
            Time stamp of the record, s (the simulation time).

        Returns
        -------
        bool
            True if the event was input (joystick, key, window close or focus loss).
        """
        rec = self.translator.translate(event, time_s)
        if rec is None:
            return False
        self.handle(rec)
        return True

    def scan_devices(self, time_s: float) -> None:
        """Connect the joysticks plugged in now (call once after ``pygame.init()``)."""
        for rec in self.translator.scan(time_s):
            self.handle(rec)

    def feed(self, records: Iterable[InputRecord]) -> None:
        """:meth:`handle` each record, in order."""
        for r in records:
            self.handle(r)

    def handle(self, rec: InputRecord) -> None:
        """Apply one input record now (state, warning, commands, events)."""
        if isinstance(rec, AxisMotion):
            dev = self._devices.get(rec.device)
            if dev is not None:
                if rec.axis >= len(dev.axes):
                    dev.axes.extend([0.0] * (rec.axis + 1 - len(dev.axes)))
                dev.axes[rec.axis] = rec.value
                tm = dev.mapping.throttle
                if rec.axis == tm.axis and not dev.throttle_live and abs(rec.value - dev.throttle_raw0) > THROTTLE_PICKUP:
                    dev.throttle_live = True
        elif isinstance(rec, KeyChange):
            self._key(rec)
        elif isinstance(rec, HatMotion):
            dev = self._devices.get(rec.device)
            if dev is not None:
                dev.hats[rec.hat] = tuple(rec.value)
        elif isinstance(rec, ButtonChange):
            dev = self._devices.get(rec.device)
            if dev is not None and rec.pressed and self.mode != "keyboard":
                cmd = dev.mapping.command_of_button(rec.button)
                if cmd is not None:
                    self._commands.append(Command(rec.t, cmd, f"button {rec.button} of '{dev.name}'"))
        elif isinstance(rec, DeviceAdded):
            self._added(rec)
        elif isinstance(rec, DeviceRemoved):
            self._removed(rec)
        elif isinstance(rec, WindowChange):
            if rec.what == "quit":
                self._commands.append(Command(rec.t, "quit", "window closed"))
            elif rec.what == "focus_lost":
                self._down.clear()
                self.keys.release_all()
        else:
            raise TypeError(f"not an input record: {rec!r}")

    def _key(self, rec: KeyChange) -> None:
        if not rec.pressed:
            self._down.discard(rec.key)
            self.keys.key(rec.key, False)
            return
        if rec.key in self._down:  # key repeat
            return
        self._down.add(rec.key)
        cmd = COMMAND_KEYS.get(rec.key)
        if cmd is not None:
            if not rec.mod & _NO_COMMAND_MODS:
                self._commands.append(Command(rec.t, cmd, f"key {_key_name(rec.key)}"))
            return
        self.keys.key(rec.key, True)

    def _added(self, rec: DeviceAdded) -> None:
        if rec.device in self._devices:
            return
        axes = [float(v) for v in rec.axes[:rec.n_axes]]
        axes += [0.0] * (rec.n_axes - len(axes))
        dev = _Device(rec.device, rec.name, self.config.mapping_for(rec.name), axes)
        self._pickup(dev)
        self._devices[rec.device] = dev
        if self.mode == "keyboard":
            self._events.append((rec.t, "input", f"joystick '{rec.name}' connected; not used (keyboard input)"))
            return
        chans = [CHANNELS[i] for i in range(4) if dev.maps(i)]
        if not chans:
            self._events.append((rec.t, "warning", f"joystick '{rec.name}' connected but its mapping "
                                                   f"'{dev.mapping.name}' gives none of its {rec.n_axes} axes"))
            return
        self._warning = None
        self._events.append((rec.t, "input", f"joystick '{rec.name}' connected (mapping '{dev.mapping.name}'): "
                                             f"flies {', '.join(chans)}"))

    def _removed(self, rec: DeviceRemoved) -> None:
        dev = self._devices.pop(rec.device, None)
        if dev is None or self.mode == "keyboard":
            return
        lost = [CHANNELS[i] for i in range(4) if self._owner[i] is dev or (self._owner[i] is None and dev.maps(i))]
        if not lost:
            self._events.append((rec.t, "input", f"joystick '{dev.name}' disconnected"))
            return
        owners = self._resolve()
        orphan = [CHANNELS[i] for i in range(4) if CHANNELS[i] in lost and owners[i] is None]
        if not orphan:
            self._events.append((rec.t, "input", f"joystick '{dev.name}' disconnected; "
                                                 f"{', '.join(lost)} taken over by another joystick"))
            return
        lost_stick = [c for c in orphan if c != "throttle"]
        what = []
        if lost_stick:
            what.append("stick centred" if ("roll" in lost_stick or "pitch" in lost_stick) else "rudder centred")
        if "throttle" in orphan:
            what.append("throttle held")
        text = f"joystick '{dev.name}' disconnected: {', '.join(what)}"
        if self.mode == "auto":
            text += "; the keys take over"
        self._warning = text
        self._events.append((rec.t, "warning", text))

    # -- state out ------------------------------------------------------------------------
    def drain_commands(self) -> list[Command]:
        """Commands since the last call (oldest first)."""
        if not self._commands:
            return []
        out, self._commands = self._commands, []
        return out

    @property
    def warning(self) -> str | None:
        """Text for the HUD while the input is degraded (a joystick lost, none connected in
        joystick mode), else None."""
        return self._warning

    def clear_warning(self) -> None:
        """Forget the warning (the HUD acknowledged it)."""
        self._warning = None

    @property
    def devices(self) -> list[tuple[int, str, str]]:
        """Connected joysticks: ``(instance id, name, mapping name)``, in connection order."""
        return [(d.id, d.name, d.mapping.name) for d in self._devices.values()]

    @property
    def keyboard_channels(self) -> tuple[str, ...]:
        """The channels the keys move now."""
        en = self._enabled(self._resolve())
        return tuple(CHANNELS[i] for i in range(4) if en[i])

    @property
    def active_input(self) -> str:
        """What flies now, for the HUD: ``"keyboard"``, ``"joystick 'NAME'"`` or
        ``"joystick 'NAME' + keyboard (rudder, throttle)"``."""
        owners = self._resolve()
        names = []
        for d in owners:
            if d is not None and d.name not in names:
                names.append(d.name)
        kb = self.keyboard_channels
        if not names:
            return "keyboard" if len(kb) == 4 else (f"keyboard ({', '.join(kb)})" if kb else "none (stick centred)")
        text = " + ".join(f"joystick '{n}'" for n in names)
        return text + (f" + keyboard ({', '.join(kb)})" if kb else "")

    @property
    def key_help(self) -> list[tuple[str, str]]:
        """(keys, action) lines of the on-screen help for what the keyboard does now."""
        return key_help(self.keyboard_channels)

    @property
    def last_controls(self) -> Controls:
        """The controls returned by the last :meth:`controls` (or :meth:`reset`)."""
        return self._out

    # -- InputSource ------------------------------------------------------------------------
    def reset(self, trim: Controls, state: AircraftState) -> None:
        """Start (or restart) a flight: stick centred on ``trim``, trim offset zero, throttle
        at ``trim.throttle`` until a joystick lever is moved."""
        self._trim = trim
        self._t = state.t_s
        self.keys.reset(trim.throttle)
        self._out = trim.clipped()
        self._thr_hold = self._out.throttle
        self._owner = self._resolve()
        for d in self._devices.values():
            self._pickup(d)
        if self.mode == "joystick" and not any(self._owner):
            self._warning = "no joystick connected: stick centred (plug one in, or fly with the keyboard input)"
            self._events.append((state.t_s, "warning", self._warning))
        else:
            self._events.append((state.t_s, "input", f"{self.name} input: flying with {self.active_input}"))

    def controls(self, state: AircraftState) -> Controls:
        """Controls at ``state.t_s``: joystick channels shaped now, the keyboard stick
        integrated since the last call."""
        t = state.t_s
        dt = 0.0 if self._t is None else t - self._t
        self._t = t
        owners = self._resolve()
        for i in range(4):
            if owners[i] is not self._owner[i]:
                self._handover(i, owners[i])
        self._owner = owners
        for d in self._devices.values():
            d.fresh = False
        self.keys.advance(dt, self._enabled(owners), self._hat_trim())
        tr = self._trim
        kd = self.keys.deflection
        v = [0.0, 0.0, 0.0]
        for i in range(3):
            d = owners[i]
            v[i] = shape_axis(d.axis(d.mapping.channel(i).axis), d.mapping.channel(i)) if d is not None else kd[i]
        d = owners[3]
        if d is None:
            thr = self.keys.throttle
        elif d.throttle_live:
            m = d.mapping.throttle
            thr = throttle_from_axis(d.axis(m.axis), m)
        else:
            thr = self._thr_hold
        out = Controls(tr.roll + v[0], tr.pitch + self.keys.trim + v[1], tr.rudder + v[2], thr).clipped()
        self._out = out
        return out

    # -- internals ------------------------------------------------------------------------
    def _resolve(self) -> list[_Device | None]:
        """The device flying each channel (None: the keyboard stick)."""
        owners: list[_Device | None] = [None, None, None, None]
        if self.mode == "keyboard":
            return owners
        for i in range(4):
            for d in self._devices.values():
                if d.maps(i):
                    owners[i] = d
                    break
        return owners

    def _enabled(self, owners) -> tuple[bool, bool, bool, bool]:
        if self.mode == "keyboard":
            return (True, True, True, True)
        if self.mode == "auto":
            return tuple(o is None for o in owners)
        return (False, False, owners[2] is None, owners[3] is None)

    def _handover(self, i: int, new: _Device | None) -> None:
        out = self._out
        if i < 3:
            if new is None:  # back to the keyboard stick, from the last deflection
                base = (self._trim.roll, self._trim.pitch + self.keys.trim, self._trim.rudder)[i]
                self.keys.deflection[i] = out[i] - base
        elif new is None:
            self.keys.set_throttle(out.throttle)
        else:
            self._thr_hold = out.throttle
            if not new.fresh:  # a joystick connected before: its lever may sit anywhere
                self._pickup(new)

    def _pickup(self, d: _Device) -> None:
        a = d.mapping.throttle.axis
        d.throttle_live = False
        d.throttle_raw0 = d.axis(a) if a is not None else 0.0

    def _hat_trim(self) -> int:
        """+1 (nose up) / -1 / 0 from the first joystick hat mapped to trim that is off centre."""
        if self.mode == "keyboard":
            return 0
        for d in self._devices.values():
            h = d.mapping.trim_hat
            if h is not None:
                y = d.hats.get(h, (0, 0))[1]
                if y:
                    return -1 if y > 0 else 1  # hat up = push = nose-down trim
        return 0


class KeyboardInput(LiveInput):
    """The keyboard flies every channel; joysticks are ignored (see :class:`LiveInput` for
    the constructor and methods, :data:`CONTROL_KEYS` and :func:`key_help` for the keys)."""

    name = "keyboard"
    mode = "keyboard"


class JoystickInput(LiveInput):
    """Joysticks fly (axis mapping, inversion, dead zone, expo from the configuration); the
    keys move only the rudder and throttle no stick maps. Without a joystick the stick is
    centred and :attr:`warning` says so; plugging one in takes over."""

    name = "joystick"
    mode = "joystick"


class AutoInput(LiveInput):
    """A joystick when one is connected, else the keyboard, switching on hot-plug; the keys
    fly the channels no joystick maps."""

    name = "auto"
    mode = "auto"


_KINDS = {"auto": AutoInput, "joystick": JoystickInput, "keyboard": KeyboardInput}


def make_live_input(kind: str = "auto", config: ControlsConfig | None = None, user_file=None,
                    translator: PygameTranslator | None = None) -> LiveInput:
    """A live input source.

    Parameters
    ----------
    kind : {"auto", "joystick", "keyboard"}
    config : ControlsConfig, optional
        Default: :func:`load_controls` of ``user_file``.
    user_file : path, optional
        User controls file over the shipped one (ignored when ``config`` is given).
    translator : PygameTranslator, optional

    Raises
    ------
    ValueError
        An unknown ``kind``. :class:`ControlsError` (a ValueError) for a bad controls file.
    """
    cls = _KINDS.get(kind)
    if cls is None:
        raise ValueError(f"input {kind!r} not allowed; allowed: {', '.join(_KINDS)}")
    if config is None:
        config = load_controls(user_file)
    return cls(config, translator=translator)


# ------------------------------------------------------------------------------------------
# python -m flightnav.flightmodel.inputs: list joysticks, watch their axes
# ------------------------------------------------------------------------------------------
class _Clock(NamedTuple):
    t_s: float


def _main(argv=None) -> int:
    import argparse
    import sys
    import time

    ap = argparse.ArgumentParser(prog="python -m flightnav.flightmodel.inputs",
                                 description="List the joysticks and the mapping each gets; --watch shows their axes.")
    ap.add_argument("--controls", metavar="FILE", help="user controls file (default: ~/.config/flightnav/controls.toml if any)")
    ap.add_argument("--watch", type=float, metavar="S", default=0.0, help="print raw axes and controls for S seconds")
    args = ap.parse_args(argv)
    try:
        cfg = load_controls(args.controls or user_controls_file())
    except ControlsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    pygame.display.init()
    pygame.joystick.init()
    src = AutoInput(cfg)
    src.scan_devices(0.0)
    if not src.devices:
        print("no joystick connected")
    for iid, name, mapping in src.devices:
        d = src._devices[iid]
        chans = ", ".join(f"{CHANNELS[i]}=axis {d.mapping.channel(i).axis}" for i in range(4) if d.maps(i)) or "nothing"
        print(f"[{iid}] {name!r}: {len(d.axes)} axes, mapping '{mapping}': {chans}")
    if args.watch > 0:
        src.reset(Controls(0.0, 0.0, 0.0, 0.0), _Clock(0.0))
        t0 = time.monotonic()
        while (t := time.monotonic() - t0) < args.watch:
            for ev in pygame.event.get():
                src.handle_pygame(ev, t)
            c = src.controls(_Clock(t))
            raw = "  ".join(" ".join(f"{v:+.2f}" for v in d.axes) for d in src._devices.values())
            print(f"\r{t:6.1f} s  raw {raw}  ->  roll {c.roll:+.2f} pitch {c.pitch:+.2f} "
                  f"rudder {c.rudder:+.2f} throttle {c.throttle:.2f}   ", end="", flush=True)
            time.sleep(0.1)
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
