"""Live pilot input: joystick and keyboard, event-driven, as :class:`~flightmodel.input_sources.InputSource`.

The input devices of ``flightnav fly`` (the controls mapping is :mod:`app.live.controls`, the
keyboard stick :mod:`app.live.keys`); flightmodel keeps the input-source protocol and the
scripted sources.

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

``python bench/joysticks.py`` lists the connected joysticks and the mapping each gets;
``--watch S`` prints their raw axes and the controls they give for S seconds.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Iterable, NamedTuple

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import pygame  # noqa: E402

from flightnav.flightmodel.aircraft import AircraftState, Controls  # noqa: E402
from flightnav.flightmodel.input_sources import InputSource  # noqa: E402

from .controls import (  # noqa: E402
    CHANNELS,
    ControlsConfig,
    DeviceMapping,
    load_controls,
    shape_axis,
    throttle_from_axis,
)
from .keys import COMMAND_KEYS, NO_COMMAND_MODS, KeyStick, key_help, key_name  # noqa: E402

__all__ = [
    "AxisMotion",
    "ButtonChange",
    "HatMotion",
    "KeyChange",
    "DeviceAdded",
    "DeviceRemoved",
    "WindowChange",
    "Command",
    "InputRecord",
    "PygameTranslator",
    "LiveInput",
    "KeyboardInput",
    "JoystickInput",
    "AutoInput",
    "make_live_input",
    "THROTTLE_PICKUP",
]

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
            if not rec.mod & NO_COMMAND_MODS:
                self._commands.append(Command(rec.t, cmd, f"key {key_name(rec.key)}"))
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
