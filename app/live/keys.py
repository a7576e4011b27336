"""The keyboard stick of the live input: which key does what, and the stick it integrates.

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
"""

from __future__ import annotations

import os
from typing import Iterable, Sequence

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import pygame  # noqa: E402

from .controls import CHANNELS, KeyboardSettings  # noqa: E402

__all__ = ["CONTROL_KEYS", "COMMAND_KEYS", "NO_COMMAND_MODS", "KeyStick", "key_help", "key_name"]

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

NO_COMMAND_MODS = pygame.KMOD_CTRL | pygame.KMOD_ALT | pygame.KMOD_GUI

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

    def __init__(self, settings: KeyboardSettings | None = None, bindings: dict | None = None):
        self.settings = KeyboardSettings() if settings is None else settings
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


def key_name(key: int) -> str:
    try:
        return pygame.key.name(key).upper() or str(key)
    except (pygame.error, ValueError):
        return str(key)


def _toward(x: float, target: float, step: float) -> float:
    if abs(target - x) <= step:
        return target
    return x + step if target > x else x - step
