"""Live input layer (app/live/devices.py, controls.py, keys.py): axis shaping, mapping, hot-plug, keyboard stick,
commands and the controls files, all through synthetic records or pygame events (no device,
no window: SDL's dummy video driver)."""

from __future__ import annotations

import math

import pygame
import pytest

from flightnav.app.live.controls import (
    AxisMap,
    ControlsError,
    KeyboardSettings,
    apply_deadzone,
    apply_expo,
    load_controls,
    parse_controls,
    shape_axis,
    throttle_from_axis,
)
from flightnav.app.live.devices import (
    THROTTLE_PICKUP,
    AutoInput,
    AxisMotion,
    ButtonChange,
    Command,
    DeviceAdded,
    DeviceRemoved,
    HatMotion,
    JoystickInput,
    KeyboardInput,
    KeyChange,
    PygameTranslator,
    WindowChange,
    make_live_input,
)
from flightnav.app.live.keys import CONTROL_KEYS, KeyStick, key_help
from flightnav.assets import path as asset_path
from flightnav.flightmodel.aircraft import AircraftState, Controls
from flightnav.flightmodel.input_sources import InputSource

TRIM = Controls(0.02, -0.1, 0.01, 0.6)
DT = 0.04  # 25 Hz pilot ticks
STICK = "Logitech Extreme 3D"  # matches the shipped [device."Extreme 3D"]


def st(t: float) -> AircraftState:
    """A state at time t (only t_s matters to the live sources)."""
    vals = {f: 0.0 for f in AircraftState._fields}
    vals["t_s"] = t
    vals["v_n"] = (0.0, 0.0, 0.0)
    return AircraftState(**vals)


def started(cls=AutoInput, config=None, t=0.0):
    src = cls(load_controls() if config is None else config)
    src.reset(TRIM, st(t))
    src.drain_events()
    return src


def ticks(src, t0: float, n: int, dt: float = DT):
    """Call controls() n times after t0; returns [(t, Controls)]."""
    out = []
    for k in range(1, n + 1):
        t = t0 + k * dt
        out.append((t, src.controls(st(t))))
    return out


def plug(src, t=0.0, device=3, name=STICK, axes=(0.0, 0.0, 0.0, 0.0)):
    src.handle(DeviceAdded(t, device, name, len(axes), 12, 1, tuple(axes)))


def key(src, k, pressed=True, t=0.0, mod=0):
    src.handle(KeyChange(t, k, pressed, mod))


# ------------------------------------------------------------------------------------------
# shaping
# ------------------------------------------------------------------------------------------
def test_deadzone_zero_inside_and_continuous_rescaled_outside():
    dz = 0.1
    for x in (0.0, 0.05, -0.05, 0.1, -0.1):
        assert apply_deadzone(x, dz) == 0.0
    assert apply_deadzone(1.0, dz) == 1.0 and apply_deadzone(-1.0, dz) == -1.0
    assert apply_deadzone(0.55, dz) == pytest.approx(0.5)
    # continuous at the edge, monotonic and odd outside
    assert apply_deadzone(dz + 1e-9, dz) == pytest.approx(0.0, abs=1e-8)
    xs = [i / 1000 for i in range(-1000, 1001)]
    ys = [apply_deadzone(x, dz) for x in xs]
    assert all(b >= a for a, b in zip(ys, ys[1:], strict=False))
    assert max(abs(b - a) for a, b in zip(ys, ys[1:], strict=False)) <= 0.001 / (1 - dz) + 1e-12
    assert all(apply_deadzone(-x, dz) == -apply_deadzone(x, dz) for x in xs)


@pytest.mark.parametrize("expo", [0.0, 0.3, 0.7, 1.0])
def test_expo_endpoints_and_monotonic(expo):
    assert apply_expo(0.0, expo) == 0.0
    assert apply_expo(1.0, expo) == pytest.approx(1.0)
    assert apply_expo(-1.0, expo) == pytest.approx(-1.0)
    xs = [i / 500 for i in range(-500, 501)]
    ys = [apply_expo(x, expo) for x in xs]
    assert all(b > a for a, b in zip(ys, ys[1:], strict=False))
    if expo > 0:  # softer around centre than linear
        assert abs(apply_expo(0.3, expo)) < 0.3


def test_shape_axis_inversion_clip_and_order():
    m = AxisMap(0, invert=False, deadzone=0.1, expo=0.5)
    mi = AxisMap(0, invert=True, deadzone=0.1, expo=0.5)
    for x in (-1.0, -0.6, -0.05, 0.0, 0.3, 0.9, 1.0):
        assert shape_axis(x, mi) == -shape_axis(x, m)
    assert shape_axis(0.55, m) == pytest.approx(apply_expo(0.5, 0.5))
    assert shape_axis(1.2, m) == 1.0 and shape_axis(-1.00003, m) == -1.0
    assert shape_axis(float("nan"), m) == 0.0


def test_throttle_axis_mapping():
    m = AxisMap(3)
    assert throttle_from_axis(-1.0, m) == 0.0
    assert throttle_from_axis(0.0, m) == 0.5
    assert throttle_from_axis(1.0, m) == 1.0
    inv = AxisMap(3, invert=True)
    assert throttle_from_axis(-1.0, inv) == 1.0 and throttle_from_axis(1.0, inv) == 0.0
    assert throttle_from_axis(0.5, inv) == 0.25
    part = AxisMap(3, range=(-0.8, 0.6))  # a lever that does not reach the ends
    assert throttle_from_axis(-0.9, part) == 0.0 and throttle_from_axis(0.7, part) == 1.0
    assert throttle_from_axis(-0.1, part) == pytest.approx(0.5)


# ------------------------------------------------------------------------------------------
# joystick mapping
# ------------------------------------------------------------------------------------------
def test_axis_mapping_and_signs_of_the_shipped_stick():
    src = started(JoystickInput)
    plug(src)
    src.handle(AxisMotion(0.0, 3, 0, 1.0))   # stick right
    src.handle(AxisMotion(0.0, 3, 1, 1.0))   # stick back (SDL: +1)
    src.handle(AxisMotion(0.0, 3, 2, -1.0))  # twist left
    c = src.controls(st(DT))
    assert c.roll == 1.0  # trim + 1, clipped
    assert c.pitch == pytest.approx(min(1.0, TRIM.pitch + 1.0))
    assert c.rudder == pytest.approx(TRIM.rudder - 1.0)
    assert c.throttle == TRIM.throttle  # lever not moved yet: held
    src.handle(AxisMotion(0.0, 3, 0, -0.5))  # left, half
    src.handle(AxisMotion(0.0, 3, 1, -0.5))  # forward, half: nose down
    src.handle(AxisMotion(0.0, 3, 2, 0.5))   # twist right
    c = src.controls(st(2 * DT))
    m = load_controls().mapping_for(STICK)
    assert c.roll == pytest.approx(TRIM.roll + shape_axis(-0.5, m.roll)) and c.roll < TRIM.roll
    assert c.pitch == pytest.approx(TRIM.pitch + shape_axis(-0.5, m.pitch)) and c.pitch < TRIM.pitch
    assert c.rudder == pytest.approx(TRIM.rudder + shape_axis(0.5, m.rudder)) and c.rudder > TRIM.rudder
    src.handle(AxisMotion(0.0, 3, 3, -1.0))  # slider forward = full power (inverted)
    assert src.controls(st(3 * DT)).throttle == 1.0
    src.handle(AxisMotion(0.0, 3, 3, 1.0))
    assert src.controls(st(4 * DT)).throttle == 0.0


def test_mapping_and_inversion_come_from_the_file():
    cfg = parse_controls('[device."Odd Stick"]\n'
                         'roll = { axis = 2, invert = true, deadzone = 0.0, expo = 0.0 }\n'
                         'pitch = { axis = 0, deadzone = 0.0, expo = 0.0 }\n'
                         'rudder = { axis = 1 }\n', "user.toml")
    src = started(JoystickInput, cfg)
    plug(src, name="Vendor ODD STICK v2")  # matched ignoring case, as a part of the name
    src.handle(AxisMotion(0.0, 3, 2, 0.4))
    src.handle(AxisMotion(0.0, 3, 0, 0.25))
    src.handle(AxisMotion(0.0, 3, 1, -0.5))
    c = src.controls(st(DT))
    assert c.roll == pytest.approx(TRIM.roll - 0.4)
    assert c.pitch == pytest.approx(TRIM.pitch + 0.25)
    assert c.rudder == pytest.approx(TRIM.rudder - 0.5)


def test_deadzone_through_the_source_gives_exact_trim():
    src = started(JoystickInput)
    plug(src)
    for axis in (0, 1, 2):
        src.handle(AxisMotion(0.0, 3, axis, 0.04))  # inside every shipped dead zone
    c = src.controls(st(DT))
    assert (c.roll, c.pitch, c.rudder) == (TRIM.roll, TRIM.pitch, TRIM.rudder)


def test_generic_device_flies_roll_and_pitch_keyboard_keeps_rudder_and_throttle():
    src = started(AutoInput)
    plug(src, name="Generic USB Gamepad", axes=(0.0,) * 6)
    assert src.keyboard_channels == ("rudder", "throttle")
    src.handle(AxisMotion(0.0, 3, 2, -1.0))  # a trigger at rest: must not move the rudder
    src.handle(AxisMotion(0.0, 3, 0, 1.0))
    key(src, pygame.K_x)  # rudder right from the keys
    key(src, pygame.K_PAGEUP)
    key(src, pygame.K_RIGHT)  # roll key ignored: the gamepad flies roll
    out = ticks(src, 0.0, 10)
    c = out[-1][1]
    assert c.roll == 1.0
    assert c.rudder == pytest.approx(TRIM.rudder + 10 * DT * 1.5)
    assert c.throttle == pytest.approx(TRIM.throttle + 10 * DT * 0.5)
    assert "joystick 'Generic USB Gamepad'" in src.active_input and "keyboard (rudder, throttle)" in src.active_input


# ------------------------------------------------------------------------------------------
# hot-plug
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", [JoystickInput, AutoInput])
def test_unplug_centres_holds_throttle_and_warns(cls):
    src = started(cls)
    plug(src)
    src.handle(AxisMotion(0.0, 3, 0, 0.9))
    src.handle(AxisMotion(0.0, 3, 1, -0.8))
    src.handle(AxisMotion(0.0, 3, 3, 0.2))  # lever moved: throttle 0.4
    t, before = ticks(src, 0.0, 3)[-1]
    assert before.throttle == pytest.approx(0.4) and before.roll > 0.7
    assert src.warning is None
    src.drain_events()
    src.handle(DeviceRemoved(t, 3))
    assert src.warning is not None and STICK in src.warning and "centred" in src.warning
    ev = src.drain_events()
    assert [e[1] for e in ev] == ["warning"] and ev[0][0] == t
    out = ticks(src, t, 15)
    seq = [before] + [c for _, c in out]
    rate = load_controls().keyboard.return_rate
    for a, b in zip(seq, seq[1:], strict=False):  # smooth: bounded rate, no jump
        assert abs(b.roll - a.roll) <= rate * DT + 1e-12
        assert abs(b.pitch - a.pitch) <= rate * DT + 1e-12
        assert b.throttle == before.throttle
    last = seq[-1]
    assert (last.roll, last.pitch, last.rudder) == (TRIM.roll, TRIM.pitch, TRIM.rudder)
    assert src.warning is not None  # stays for the HUD


def test_plug_in_takes_over_and_throttle_picks_up_when_moved():
    src = started(AutoInput)
    assert src.active_input == "keyboard"
    key(src, pygame.K_LEFT)
    t, c = ticks(src, 0.0, 5)[-1]
    assert c.roll < TRIM.roll
    key(src, pygame.K_LEFT, False)
    plug(src, t, device=9, axes=(0.5, 0.0, 0.0, 1.0))  # lever at idle (inverted axis)
    ev = src.drain_events()
    assert ev and ev[0][1] == "input" and STICK in ev[0][2]
    t, c = ticks(src, t, 1)[-1]
    m = load_controls().mapping_for(STICK)
    assert c.roll == pytest.approx(TRIM.roll + shape_axis(0.5, m.roll))  # the stick, at once
    assert c.throttle == TRIM.throttle  # not idle: held until the lever moves
    src.handle(AxisMotion(t, 9, 3, 1.0 - THROTTLE_PICKUP / 2))  # jitter: still held
    t, c = ticks(src, t, 1)[-1]
    assert c.throttle == TRIM.throttle
    src.handle(AxisMotion(t, 9, 3, 0.0))
    t, c = ticks(src, t, 1)[-1]
    assert c.throttle == 0.5
    # unplug, plug back: warning cleared, takes over again
    src.handle(DeviceRemoved(t, 9))
    assert src.warning
    ticks(src, t, 3)
    plug(src, t, device=10)
    assert src.warning is None
    assert src.active_input == f"joystick '{STICK}'"


def test_joystick_mode_without_a_stick_warns_and_centres():
    src = JoystickInput(load_controls())
    src.reset(TRIM, st(0.0))
    assert src.warning and "no joystick" in src.warning
    assert src.drain_events()[0][1] == "warning"
    key(src, pygame.K_RIGHT)  # the keys do not fly roll in joystick mode
    c = ticks(src, 0.0, 5)[-1][1]
    assert c == TRIM.clipped()


def test_keyboard_mode_ignores_joysticks():
    src = started(KeyboardInput)
    plug(src)
    src.handle(AxisMotion(0.0, 3, 0, 1.0))
    src.handle(ButtonChange(0.0, 3, 0, True))
    c = ticks(src, 0.0, 2)[-1][1]
    assert c == TRIM.clipped() and src.drain_commands() == []
    src.handle(DeviceRemoved(0.1, 3))
    assert src.warning is None


def test_separate_throttle_device_and_its_loss():
    cfg = parse_controls('[device."TWCS Throttle"]\n'
                         'roll = { axis = "none" }\npitch = { axis = "none" }\n'
                         'throttle = { axis = 2, invert = true }\n', "user.toml")
    src = started(AutoInput, cfg)
    plug(src, device=1, name="Generic Stick", axes=(0.0, 0.0))
    plug(src, device=2, name="Thrustmaster TWCS Throttle", axes=(0.0, 0.0, 0.0))
    src.handle(AxisMotion(0.0, 2, 2, -0.6))  # 80 %
    src.handle(AxisMotion(0.0, 1, 0, 1.0))
    t, c = ticks(src, 0.0, 1)[-1]
    assert c.throttle == pytest.approx(0.8) and c.roll == 1.0
    src.handle(DeviceRemoved(t, 2))
    assert "TWCS" in src.warning
    key(src, pygame.K_PAGEDOWN)  # the keyboard now has the throttle lever, from 0.8
    t, c = ticks(src, t, 10)[-1]
    assert c.throttle == pytest.approx(0.8 - 10 * DT * 0.5)
    assert c.roll == 1.0  # the stick still flies


def test_reset_holds_trim_throttle_until_the_lever_moves():
    src = started(JoystickInput)
    plug(src, axes=(0.0, 0.0, 0.0, -1.0))
    src.handle(AxisMotion(0.0, 3, 3, 0.0))
    assert ticks(src, 0.0, 1)[-1][1].throttle == 0.5
    src.reset(TRIM, st(0.0))  # restart
    assert src.controls(st(0.0)).throttle == TRIM.throttle
    src.handle(AxisMotion(0.0, 3, 3, -0.6))
    assert src.controls(st(DT)).throttle == pytest.approx(0.8)


def test_hat_trims_pitch():
    src = started(JoystickInput)
    plug(src)
    src.handle(HatMotion(0.0, 3, 0, (0, -1)))  # hat down: nose-up trim
    t, c = ticks(src, 0.0, 10)[-1]
    assert c.pitch == pytest.approx(TRIM.pitch + 10 * DT * 0.1)
    src.handle(HatMotion(t, 3, 0, (0, 0)))
    assert ticks(src, t, 5)[-1][1].pitch == pytest.approx(c.pitch)


# ------------------------------------------------------------------------------------------
# keyboard stick
# ------------------------------------------------------------------------------------------
def _press_script(src, dt, plan, t_end):
    """Run ticks of dt to t_end; plan: {time: [(key, pressed)]} applied before the first tick
    at or after that time. Returns {round(t, 9): Controls}."""
    out = {}
    pending = sorted(plan.items())
    n = int(round(t_end / dt))
    for k in range(1, n + 1):
        t = k * dt
        while pending and pending[0][0] <= t - dt + 1e-9:
            for kk, pressed in pending.pop(0)[1]:
                key(src, kk, pressed)
        out[round(t, 9)] = src.controls(st(t))
    return out


def test_keyboard_ramps_at_a_bounded_rate_and_returns_to_centre():
    kb = load_controls().keyboard
    src = started(KeyboardInput)
    key(src, pygame.K_RIGHT)
    out = ticks(src, 0.0, 30)
    rolls = [TRIM.roll] + [c.roll for _, c in out]
    steps = [b - a for a, b in zip(rolls, rolls[1:], strict=False)]
    assert steps[0] == pytest.approx(kb.roll_rate * DT)  # a ramp, not a jump to full
    assert all(-1e-12 <= s <= kb.roll_rate * DT + 1e-12 for s in steps)
    assert rolls[5] == pytest.approx(TRIM.roll + 5 * DT * kb.roll_rate)
    assert rolls[-1] == 1.0  # saturated (trim + max deflection, clipped)
    key(src, pygame.K_RIGHT, False)
    t0 = out[-1][0]
    back = ticks(src, t0, 20)
    r = [rolls[-1]] + [c.roll for _, c in back]
    assert all(0.0 <= a - b <= kb.return_rate * DT + 1e-12 for a, b in zip(r, r[1:], strict=False))
    assert r[1] < r[0] and r[-1] == TRIM.roll
    assert all(c.pitch == TRIM.pitch and c.rudder == TRIM.rudder for _, c in out + back)


def test_keyboard_each_channel_and_sign():
    for k, ch, sign in [(pygame.K_KP_6, "roll", 1), (pygame.K_KP_4, "roll", -1), (pygame.K_UP, "pitch", -1),
                        (pygame.K_KP_8, "pitch", -1), (pygame.K_DOWN, "pitch", 1), (pygame.K_KP_2, "pitch", 1),
                        (pygame.K_KP_0, "rudder", -1), (pygame.K_z, "rudder", -1),
                        (pygame.K_KP_ENTER, "rudder", 1), (pygame.K_x, "rudder", 1)]:
        src = started(KeyboardInput)
        key(src, k)
        c = ticks(src, 0.0, 3)[-1][1]
        i = ("roll", "pitch", "rudder").index(ch)
        assert (c[i] - TRIM[i]) * sign > 0, (pygame.key.name(k), ch)


def test_keyboard_reversal_goes_through_centre_at_the_return_rate():
    kb = load_controls().keyboard
    src = started(KeyboardInput)
    key(src, pygame.K_RIGHT)
    t, c = ticks(src, 0.0, 10)[-1]  # deflection 0.6
    key(src, pygame.K_RIGHT, False)
    key(src, pygame.K_LEFT)
    out = [c] + [x for _, x in ticks(src, t, 30)]
    d = [x.roll - TRIM.roll for x in out]
    assert d[0] == pytest.approx(0.6)
    assert d[1] == pytest.approx(0.6 - kb.return_rate * DT)  # back to centre at the return rate
    assert d[5] == pytest.approx(0.0, abs=1e-12)  # 0.6 / 3.0 = 0.2 s = 5 ticks
    assert d[6] == pytest.approx(-kb.roll_rate * DT)  # then on at the roll rate
    assert d[-1] == pytest.approx(-kb.max_deflection)
    assert all(abs(b - a) <= kb.return_rate * DT + 1e-12 for a, b in zip(d, d[1:], strict=False))


def test_keyboard_is_deterministic_and_independent_of_the_tick_rate():
    plan = {0.1: [(pygame.K_RIGHT, True), (pygame.K_DOWN, True)], 0.7: [(pygame.K_RIGHT, False)],
            1.0: [(pygame.K_LEFT, True), (pygame.K_PAGEUP, True)], 1.4: [(pygame.K_PAGEUP, False)],
            1.5: [(pygame.K_DOWN, False)], 1.9: [(pygame.K_LEFT, False)]}
    a = _press_script(started(KeyboardInput), 0.02, plan, 3.0)
    b = _press_script(started(KeyboardInput), 0.02, plan, 3.0)
    assert a == b  # bit-identical
    c = _press_script(started(KeyboardInput), 0.1, plan, 3.0)
    for t, ctl in c.items():
        assert ctl == pytest.approx(a[t], abs=1e-12)
    assert a[1.0] != a[0.1]  # something happened
    assert a[1.9][0] < TRIM.roll and a[1.5][1] > TRIM.pitch
    assert a[3.0] == pytest.approx(Controls(TRIM.roll, TRIM.pitch, TRIM.rudder, TRIM.throttle + 0.4 * 0.5), abs=1e-12)


def test_a_tap_between_ticks_nudges_the_stick():
    kb = load_controls().keyboard
    src = started(KeyboardInput)
    key(src, pygame.K_RIGHT)
    key(src, pygame.K_RIGHT, False)  # released before the tick
    c = src.controls(st(DT))
    assert c.roll == pytest.approx(TRIM.roll + kb.roll_rate * DT)


def test_key_repeat_and_two_keys_for_one_action():
    src = started(KeyboardInput)
    key(src, pygame.K_RIGHT)
    key(src, pygame.K_KP_6)
    key(src, pygame.K_RIGHT)  # key repeat: nothing new
    key(src, pygame.K_RIGHT, False)  # numpad 6 still held
    t, c = ticks(src, 0.0, 5)[-1]
    assert c.roll == pytest.approx(TRIM.roll + 5 * DT * 1.5)


def test_focus_loss_releases_keys():
    src = started(KeyboardInput)
    key(src, pygame.K_RIGHT)
    t, c = ticks(src, 0.0, 5)[-1]
    src.handle(WindowChange(t, "focus_lost"))
    out = ticks(src, t, 20)
    assert out[-1][1].roll == TRIM.roll


def test_keyboard_throttle_lever_and_setpoints():
    src = started(KeyboardInput)
    key(src, pygame.K_PAGEUP)
    t, c = ticks(src, 0.0, 10)[-1]
    assert c.throttle == pytest.approx(TRIM.throttle + 0.2)
    key(src, pygame.K_PAGEUP, False)
    t, c = ticks(src, t, 10)[-1]
    assert c.throttle == pytest.approx(TRIM.throttle + 0.2)  # a lever: stays
    key(src, pygame.K_2)  # 20 %
    out = ticks(src, t, 40)
    th = [c.throttle] + [x.throttle for _, x in out]
    assert all(0 <= a - b <= 0.5 * DT + 1e-12 for a, b in zip(th, th[1:], strict=False))  # slews, no jump
    assert th[-1] == pytest.approx(0.2)
    key(src, pygame.K_0)
    t, c = ticks(src, out[-1][0], 100)[-1]
    assert c.throttle == 1.0
    key(src, pygame.K_EQUALS)
    assert ticks(src, t, 5)[-1][1].throttle == 1.0  # clipped


def test_keyboard_trim_and_centre():
    kb = load_controls().keyboard
    src = started(KeyboardInput)
    key(src, pygame.K_END)  # nose-up trim
    t, c = ticks(src, 0.0, 100)[-1]
    assert c.pitch == pytest.approx(TRIM.pitch + kb.trim_limit)
    key(src, pygame.K_END, False)
    key(src, pygame.K_DOWN)  # the stick works around the trimmed position
    t, c2 = ticks(src, t, 5)[-1]
    assert c2.pitch == pytest.approx(TRIM.pitch + kb.trim_limit + 5 * DT * kb.pitch_rate)
    key(src, pygame.K_DOWN, False)
    key(src, pygame.K_c)
    out = ticks(src, t, 40)
    p = [c2.pitch] + [x.pitch for _, x in out]
    assert all(0 <= a - b <= (kb.return_rate + kb.centre_rate) * DT + 1e-12 for a, b in zip(p, p[1:], strict=False))
    assert p[-1] == pytest.approx(TRIM.pitch, abs=1e-12)


def test_keystick_alone_with_dt():
    ks = KeyStick(KeyboardSettings(roll_rate=2.0, return_rate=4.0))
    ks.reset(0.5)
    assert ks.key(CONTROL_KEYS_INV["roll_right"], True)
    ks.advance(0.25)
    assert ks.deflection[0] == pytest.approx(0.5)
    ks.key(CONTROL_KEYS_INV["roll_right"], False)
    ks.advance(0.1)
    assert ks.deflection[0] == pytest.approx(0.1)
    ks.advance(-1.0)  # negative time: nothing
    assert ks.deflection[0] == pytest.approx(0.1)
    assert ks.key(pygame.K_p, True) is False


CONTROL_KEYS_INV = {}
for _k, _a in CONTROL_KEYS.items():
    CONTROL_KEYS_INV.setdefault(_a, _k)


def test_key_help_lines():
    lines = key_help()
    text = " ".join(k + " " + a for k, a in lines)
    for word in ("roll", "pitch", "rudder", "throttle", "trim", "centre", "pause", "outage", "mark",
                 "restart", "quit", "PgUp", "Num 0/Enter", "Esc"):
        assert word in text
    assert all(isinstance(k, str) and isinstance(a, str) for k, a in lines)
    src = started(AutoInput)
    plug(src)
    assert not any("roll left" in a for _, a in src.key_help)  # the stick flies roll
    assert any("pause" in a for _, a in src.key_help)


# ------------------------------------------------------------------------------------------
# commands
# ------------------------------------------------------------------------------------------
def test_command_keys_become_commands_not_controls():
    src = started(AutoInput)
    for k in (pygame.K_p, pygame.K_g, pygame.K_m, pygame.K_r, pygame.K_ESCAPE, pygame.K_h,
              pygame.K_RIGHTBRACKET, pygame.K_LEFTBRACKET):
        key(src, k, t=1.5)
        key(src, k, t=1.5)  # key repeat
        key(src, k, False, t=1.6)
    key(src, pygame.K_r, mod=pygame.KMOD_LCTRL)  # Ctrl+R: not a restart
    cmds = src.drain_commands()
    assert [c.name for c in cmds] == ["pause", "outage", "mark", "restart", "quit", "help", "faster", "slower"]
    assert all(isinstance(c, Command) and c.t == 1.5 for c in cmds)
    assert cmds[0].detail == "key P"
    assert src.drain_commands() == []
    assert ticks(src, 0.0, 5)[-1][1] == TRIM.clipped()


def test_joystick_button_and_window_close_commands():
    src = started(AutoInput)
    plug(src)
    src.handle(ButtonChange(2.0, 3, 0, True))  # trigger: mark
    src.handle(ButtonChange(2.1, 3, 0, False))
    src.handle(ButtonChange(2.2, 3, 5, True))  # unmapped
    src.handle(WindowChange(3.0, "quit"))
    assert [(c.t, c.name) for c in src.drain_commands()] == [(2.0, "mark"), (3.0, "quit")]


# ------------------------------------------------------------------------------------------
# pygame events
# ------------------------------------------------------------------------------------------
@pytest.fixture
def pg():
    pygame.display.init()
    yield pygame
    pygame.display.quit()


def test_synthetic_pygame_events_through_the_queue(pg):
    src = started(AutoInput)
    pg.event.clear()
    E = pg.event.Event
    posted = [
        E(pg.JOYDEVICEADDED, device_index=0, instance_id=4, name=STICK, num_axes=4, num_buttons=12, num_hats=1),
        E(pg.JOYAXISMOTION, instance_id=4, axis=0, value=1.0),
        E(pg.JOYAXISMOTION, instance_id=4, axis=3, value=-1.0),
        E(pg.JOYHATMOTION, instance_id=4, hat=0, value=(0, 0)),
        E(pg.JOYBUTTONDOWN, instance_id=4, button=0),
        E(pg.KEYDOWN, key=pg.K_p, mod=0),
        E(pg.KEYUP, key=pg.K_p, mod=0),
    ]
    for e in posted:
        pg.event.post(e)
    events = pg.event.get()
    n = sum(src.handle_pygame(e, 5.0) for e in events)
    assert n == len(posted)
    c = src.controls(st(DT))
    assert c.roll == 1.0 and c.throttle == 1.0
    assert [x.name for x in src.drain_commands()] == ["mark", "pause"]
    assert src.handle_pygame(E(pg.JOYDEVICEREMOVED, instance_id=4), 6.0)
    assert src.warning and src.drain_events()[-1][:2] == (6.0, "warning")
    assert src.handle_pygame(E(pg.QUIT), 7.0)
    assert src.drain_commands() == [Command(7.0, "quit", "window closed")]
    assert not src.handle_pygame(E(pg.MOUSEMOTION, pos=(1, 2), rel=(0, 0), buttons=(0, 0, 0)), 7.0)


def test_translator_records():
    tr = PygameTranslator()
    E = pygame.event.Event
    assert tr.translate(E(pygame.JOYAXISMOTION, instance_id=2, axis=1, value=-0.5), 1.0) == AxisMotion(1.0, 2, 1, -0.5)
    assert tr.translate(E(pygame.KEYUP, key=pygame.K_LEFT, mod=0), 2.0) == KeyChange(2.0, pygame.K_LEFT, False, 0)
    assert tr.translate(E(pygame.JOYHATMOTION, instance_id=2, hat=0, value=(1, -1)), 3.0) == HatMotion(3.0, 2, 0, (1, -1))
    assert tr.translate(E(pygame.JOYBUTTONUP, instance_id=2, button=3), 4.0) == ButtonChange(4.0, 2, 3, False)
    rec = tr.translate(E(pygame.JOYDEVICEADDED, device_index=0, instance_id=8, name="X", axes=(0.1, 0.2)), 5.0)
    assert rec == DeviceAdded(5.0, 8, "X", 4, 0, 0, (0.1, 0.2), "")
    assert tr.translate(E(pygame.JOYDEVICEREMOVED, instance_id=8), 6.0) == DeviceRemoved(6.0, 8)
    assert tr.translate(E(pygame.WINDOWFOCUSLOST), 7.0) == WindowChange(7.0, "focus_lost")


# ------------------------------------------------------------------------------------------
# controls files
# ------------------------------------------------------------------------------------------
def test_shipped_controls_file_loads():
    assert asset_path("controls.toml").is_file()
    cfg = load_controls()
    assert cfg.sources == ("assets/controls.toml",)
    for name in ("Logitech Extreme 3D", "Logitech Logitech Extreme 3D", "Thrustmaster T.16000M"):
        m = cfg.mapping_for(name)
        assert m.name != "default"
        assert (m.roll.axis, m.pitch.axis, m.rudder.axis, m.throttle.axis) == (0, 1, 2, 3)
        assert m.throttle.invert and not m.roll.invert and not m.pitch.invert
    d = cfg.mapping_for("Some Gamepad")
    assert d.name == "default" and (d.roll.axis, d.pitch.axis, d.rudder.axis, d.throttle.axis) == (0, 1, None, None)
    assert 0 < cfg.keyboard.roll_rate and cfg.keyboard.return_rate > cfg.keyboard.pitch_rate


def test_user_file_merges_key_by_key(tmp_path):
    f = tmp_path / "mine.toml"
    f.write_text('[keyboard]\nroll_rate = 0.5\n'
                 '[default.roll]\nexpo = 0.0\n'
                 '[device."extreme 3d"]\nthrottle = { invert = false }\nbuttons = { mark = "none", pause = 2 }\n'
                 '[device."My Yoke"]\nrudder = { axis = 3 }\n')
    cfg = load_controls(f)
    assert cfg.sources == ("assets/controls.toml", str(f))
    assert cfg.keyboard.roll_rate == 0.5 and cfg.keyboard.pitch_rate == load_controls().keyboard.pitch_rate
    assert cfg.default.roll.expo == 0.0 and cfg.default.roll.deadzone == 0.05
    m = cfg.mapping_for(STICK)
    assert m.throttle.axis == 3 and m.throttle.invert is False  # merged, not replaced
    assert m.roll.expo == 0.0  # inherits the user's default
    assert dict(m.buttons) == {"pause": 2}
    assert [d.name for d in cfg.devices] == ["Extreme 3D", "My Yoke", "T.16000M"]  # the user's first
    assert cfg.mapping_for("Acme My Yoke").rudder.axis == 3


@pytest.mark.parametrize("text, key, words", [
    ("[joystick]\n", "joystick", "unknown key"),
    ("[keyboard]\nrol_rate = 1\n", "keyboard.rol_rate", "allowed: roll_rate"),
    ('[device."Extreme 3D"]\nroll = { axis = 0, expoo = 0.2 }\n', 'device."Extreme 3D".roll.expoo',
     "allowed: axis, invert, deadzone, expo"),
    ("[default.throttle]\ndeadzone = 0.1\n", "default.throttle.deadzone", "allowed: axis, invert, range"),
    ("[default.buttons]\nfire = 1\n", "default.buttons.fire", "allowed: pause"),
    ("[default.roll]\nexpo = 1.5\n", "default.roll.expo", "out of range"),
    ("[default.roll]\naxis = -1\n", "default.roll.axis", '"none"'),
    ("[default.roll]\ninvert = 1\n", "default.roll.invert", "true or false"),
    ("[default.throttle]\nrange = [1.0, -1.0]\n", "default.throttle.range", "low must be below high"),
    ("[keyboard]\nreturn_rate = 0\n", "keyboard.return_rate", "out of range"),
    ("[keyboard]\nroll_rate = true\n", "keyboard.roll_rate", "must be a number"),
    ("default = 3\n", "default", "must be a table"),
])
def test_controls_errors_are_one_line_naming_file_and_key(tmp_path, text, key, words):
    f = tmp_path / "user.toml"
    f.write_text(text)
    with pytest.raises(ControlsError) as ei:
        load_controls(f)
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(f"{f}: {key}: "), msg
    assert words in msg
    assert ei.value.source == str(f) and ei.value.key == key


def test_controls_syntax_and_file_errors(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("[keyboard\nroll_rate = 1\n")
    with pytest.raises(ControlsError) as ei:
        load_controls(f)
    assert "\n" not in str(ei.value) and str(ei.value).startswith(f"{f}: line 1, column ")
    assert ": TOML syntax error: " in str(ei.value)
    with pytest.raises(ControlsError) as ei:
        load_controls(tmp_path / "missing.toml")
    assert "missing.toml: cannot read" in str(ei.value) and "\n" not in str(ei.value)
    with pytest.raises(ControlsError, match="same device"):
        parse_controls('[device."A b"]\n[device."a B"]\n', "dup.toml")


def test_make_live_input_kinds(tmp_path):
    assert isinstance(make_live_input("auto"), AutoInput)
    assert isinstance(make_live_input("joystick"), JoystickInput)
    k = make_live_input("keyboard")
    assert isinstance(k, KeyboardInput) and isinstance(k, InputSource)
    with pytest.raises(ValueError, match="allowed: auto, joystick, keyboard"):
        make_live_input("mouse")
    f = tmp_path / "c.toml"
    f.write_text("[keyboard]\nroll_rate = 0.25\n")
    assert make_live_input("keyboard", user_file=f).config.keyboard.roll_rate == 0.25


def test_keyboard_flies_jsbsim_with_flightnav_signs():
    """Through the real flight loop: a second of Right banks the C172 right, and it keeps
    flying (the key layer is an InputSource like any other)."""
    from flying import PAPER_IC, Collect

    from flightnav.app.loop import FlightLoop
    from flightnav.flightmodel.aircraft import Aircraft

    ac = Aircraft("c172p", 200)
    ac.initialize(PAPER_IC)
    src = KeyboardInput(load_controls())
    sink = Collect()
    loop = FlightLoop(ac, src, 200, 25, 6.0, [sink])
    loop.advance(200)
    src.handle(KeyChange(loop.time_s, pygame.K_RIGHT, True))
    loop.advance(200)
    src.handle(KeyChange(loop.time_s, pygame.K_RIGHT, False))
    loop.advance(200)
    assert math.degrees(loop.state.roll_rad) > 20.0
    assert loop.controls == ac.trim_controls.clipped()  # released: back to trim
    assert loop.run()[0] == "duration"
    assert sink.events[0][1] == "input"
