"""Input sources (flightmodel.pilot): sign conventions seen in JSBSim, the virtual pilot's
maneuvers on the C172 and the F16, determinism, protection and the scripted stick.

The flights use :class:`Aircraft` directly with a tiny loop (200 Hz, the source every 8
steps, stopped by ``Aircraft.end_reason``), not the application's flight loop.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import jsbsim
import numpy as np
import pytest

from flightnav.flightmodel.aircraft import (
    Aircraft,
    AircraftState,
    Controls,
    InitialConditions,
)
from flightnav.flightmodel.input_sources import HandsOff, InputSource, ScriptedStick
from flightnav.flightmodel.maneuvers import Maneuver, parse_maneuver
from flightnav.flightmodel.pilot import (
    GAINS,
    VirtualPilot,
    describe_maneuver,
    gains_for,
)
from flightnav.nav.units import DEG, G0

D = DEG  # (short, for the initial conditions)
PAPER_IC = InitialConditions(29.0 * D, -95.0 * D, 1000.0, 321.0 * D, 55.0)
F16_IC = InitialConditions(29.0 * D, -95.0 * D, 3000.0, 321.0 * D, 200.0)
SIM_HZ = 200
DIV = 8  # pilot every 8th step: 25 Hz


# ------------------------------------------------------------------------------------------
# helpers
# ------------------------------------------------------------------------------------------
class Flight:
    """What a test flight recorded at every pilot tick."""

    def __init__(self, states, controls, events, end):
        self.states = states
        self.controls = controls
        self.events = events
        self.end = end
        self.t = np.array([s.t_s for s in states])
        self.h = np.array([s.h_m for s in states])
        self.hdg = np.degrees(np.array([s.heading_rad for s in states]))
        self.V = np.array([s.airspeed_m_s for s in states])
        self.vs = np.array([s.climb_rate_m_s for s in states])
        self.bank = np.degrees(np.array([s.roll_rad for s in states]))
        self.pitch = np.degrees(np.array([s.pitch_rad for s in states]))
        self.p = np.array([s.p for s in states])
        self.q = np.array([s.q for s in states])
        self.r = np.array([s.r for s in states])

    def window(self, t0, t1):
        return (self.t >= t0) & (self.t <= t1)

    def maneuver_starts(self):
        """Start times of the "maneuver" events, in order."""
        return [t for t, kind, _ in self.events if kind == "maneuver"]

    def at(self, t):
        return int(np.searchsorted(self.t, t))


def fly(source: InputSource, duration_s: float, aircraft: str = "c172p", ic: InitialConditions = PAPER_IC) -> Flight:
    ac = Aircraft(aircraft, SIM_HZ)
    trim = ac.initialize(ic)
    row = ac.sample()
    source.reset(trim, ac.state(row))
    states, controls, events = [], [], []
    end = None
    for k in range(int(round(duration_s * SIM_HZ))):
        if k % DIV == 0:
            st = ac.state(row)
            end = ac.end_reason(st)
            if end is not None:
                break
            c = source.controls(st)
            ac.set_controls(c)
            states.append(st)
            controls.append(c)
            events.extend(source.drain_events())
        row = ac.step()
    return Flight(states, controls, events, end)


def pilot(tables, tremor=0.01, seed=7, aircraft="c172p", **kw) -> VirtualPilot:
    mans = [parse_maneuver(t, where=f"test[{i}]") for i, t in enumerate(tables)]
    return VirtualPilot(mans, tremor=tremor, rng=np.random.default_rng(seed), aircraft=aircraft, **kw)


def heading_error_deg(hdg_deg, target_deg):
    return (np.asarray(hdg_deg) - target_deg + 180.0) % 360.0 - 180.0


def fake_state(t=0.0, **kw) -> AircraftState:
    """A level C172-like state at 55 m/s for tests without JSBSim."""
    base = dict(
        t_s=t, lat_rad=0.5, lon_rad=-1.6, h_m=1000.0, v_n=(0.0, 55.0, 0.0), roll_rad=0.0, pitch_rad=0.004,
        heading_rad=0.0, p=0.0, q=0.0, r=0.0, nz=1.0, airspeed_m_s=55.0, calibrated_airspeed_m_s=52.4,
        alpha_rad=0.004, beta_rad=0.0, h_agl_m=1000.0,
    )
    base.update(kw)
    return AircraftState(**base)


TRIM = Controls(0.0, 0.0, 0.0, 0.7)


# ------------------------------------------------------------------------------------------
# sign conventions observed in JSBSim
# ------------------------------------------------------------------------------------------
def _step_input(aircraft, ic, channel, amount, duration=1.5, at=0.5):
    """Trimmed flight, then ``channel`` moved by ``amount`` at ``at`` s (scripted stick)."""
    kw = {channel: [0.0, amount]}
    if channel == "throttle":
        kw = None
    src = ScriptedStick([0.0, at], interpolation="step", **(kw or {}))
    if channel == "throttle":
        src = _ThrottleStep(at, amount)
    return fly(src, duration, aircraft, ic)


class _ThrottleStep(InputSource):
    name = "throttle-step"

    def __init__(self, at, amount):
        super().__init__()
        self.at, self.amount = at, amount

    def reset(self, trim, state):
        self.trim = trim

    def controls(self, state):
        extra = self.amount if state.t_s >= self.at else 0.0
        t = self.trim
        return Controls(t.roll, t.pitch, t.rudder, t.throttle + extra)


@pytest.mark.parametrize("aircraft,ic", [("c172p", PAPER_IC), ("f16", F16_IC)])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_roll_stick_rolls_right(aircraft, ic, sign):
    f = _step_input(aircraft, ic, "roll", 0.1 * sign)
    w = f.window(0.8, 1.5)
    assert sign * f.p[w].mean() > 0.02  # rad/s, rolling the stick's way
    assert sign * (f.bank[-1] - f.bank[f.at(0.5)]) > 2.0  # deg


@pytest.mark.parametrize("aircraft,ic", [("c172p", PAPER_IC), ("f16", F16_IC)])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_pitch_stick_pitches_up(aircraft, ic, sign):
    f = _step_input(aircraft, ic, "pitch", 0.05 * sign)
    w = f.window(0.7, 1.5)
    assert sign * f.q[w].mean() > 0.005  # rad/s
    assert sign * (f.pitch[-1] - f.pitch[f.at(0.5)]) > 0.4  # deg


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_rudder_yaws_nose_right_c172(sign):
    f = _step_input("c172p", PAPER_IC, "rudder", 0.1 * sign, duration=1.3)
    w = f.window(0.55, 1.2)  # the first yaw response, before the dihedral roll takes over
    assert sign * f.r[w].mean() > 0.01  # rad/s
    beta = np.array([s.beta_rad for s in f.states])
    assert sign * beta[-1] < -0.005  # nose right of the relative wind: negative sideslip


def test_more_throttle_more_airspeed_c172():
    base = fly(HandsOff(), 10.0)
    more = _step_input("c172p", PAPER_IC, "throttle", 0.2, duration=10.0)
    less = _step_input("c172p", PAPER_IC, "throttle", -0.2, duration=10.0)
    assert more.V[-1] > base.V[-1] + 0.5
    assert less.V[-1] < base.V[-1] - 0.5


def test_hands_off_holds_trim():
    src = HandsOff()
    src.reset(TRIM, fake_state())
    assert src.controls(fake_state(1.0)) == TRIM
    assert src.drain_events() == []
    f = fly(HandsOff(), 20.0)
    assert f.end is None
    assert all(c == f.controls[0] for c in f.controls)
    assert np.ptp(f.h) < 5.0  # trimmed: stays put for a while


# ------------------------------------------------------------------------------------------
# the virtual pilot on the C172
# ------------------------------------------------------------------------------------------
def test_hold_ten_minutes_c172():
    src = pilot([{"type": "hold", "duration_s": 600.0, "label": "level"}], tremor=0.01)
    f = fly(src, 600.0)
    assert f.end is None
    assert np.max(np.abs(f.h - 1000.0)) < 15.0
    assert np.max(np.abs(heading_error_deg(f.hdg, 321.0))) < 2.0
    assert np.max(np.abs(f.V - 55.0)) < 2.0
    roll = np.array([c.roll for c in f.controls])
    assert roll.std() > 0.002  # tremor moves the stick
    assert np.max(np.abs(np.diff(roll))) < 0.1  # ... smoothly
    assert f.events[0] == (0.0, "maneuver", "hold altitude, heading and speed for 600 s (level)")


def test_hold_with_explicit_targets():
    src = pilot([{"type": "hold", "duration_s": 150.0, "alt_m": 1100.0, "heading_deg": 200.0, "airspeed_m_s": 50.0}])
    f = fly(src, 150.0)
    assert np.max(np.abs(f.bank)) < 27.0  # heading corrections bank at most 25 deg
    end = f.window(120.0, 150.0)
    assert np.all(np.abs(heading_error_deg(f.hdg[end], 200.0)) < 2.0)
    assert np.all(np.abs(f.h[end] - 1100.0) < 5.0)
    assert np.all(np.abs(f.V[end] - 50.0) < 1.5)


@pytest.mark.parametrize("heading,bank,direction,sign,seconds", [
    (90.0, 25.0, "right", 1.0, (20.0, 45.0)),  # 129 deg at ~5 deg/s plus roll in and out
    (200.0, 15.0, "shortest", -1.0, (35.0, 65.0)),  # 121 deg left at ~2.8 deg/s
])
def test_turn_reaches_heading_at_bank(heading, bank, direction, sign, seconds):
    src = pilot([
        {"type": "hold", "duration_s": 10.0},
        {"type": "turn", "heading_deg": heading, "bank_deg": bank, "direction": direction},
        {"type": "hold", "duration_s": 40.0},
    ])
    f = fly(src, 130.0)
    t_turn, t_end = f.maneuver_starts()[1:3]
    assert seconds[0] < t_end - t_turn < seconds[1]
    mid = f.window(t_turn + 0.3 * (t_end - t_turn), t_turn + 0.7 * (t_end - t_turn))
    assert np.all(np.abs(f.bank[mid] - sign * bank) < 3.0)
    beta = np.degrees([s.beta_rad for s in f.states])
    assert np.mean(np.abs(beta[mid])) < 0.4  # coordinated by the rudder (~0.75 deg without)
    assert abs(heading_error_deg(f.hdg[f.at(t_end)], heading)) < 2.0
    after = f.window(t_end, t_end + 40.0)
    assert np.all(np.abs(heading_error_deg(f.hdg[after], heading)) < 2.0)
    assert np.max(np.abs(f.h - 1000.0)) < 15.0  # altitude held through the turn


def test_turn_direction_the_long_way():
    # 321 -> 300 is 21 deg to the left; "right" must go 339 deg round through east and south
    src = pilot([{"type": "turn", "heading_deg": 300.0, "bank_deg": 30.0, "direction": "right"},
                 {"type": "hold", "duration_s": 20.0}], tremor=0.0)
    f = fly(src, 110.0)
    t_end = f.maneuver_starts()[1]
    assert t_end > 50.0
    turning = f.window(5.0, t_end - 10.0)
    assert np.all(f.bank[turning] > 20.0)
    seen = f.hdg[f.t < t_end]
    for h in (90.0, 180.0, 270.0):
        assert np.min(np.abs(heading_error_deg(seen, h))) < 5.0
    assert abs(heading_error_deg(f.hdg[-1], 300.0)) < 2.0


@pytest.mark.parametrize("target,rate", [(1250.0, 2.5), (700.0, 3.0)])
def test_climb_and_descend(target, rate):
    src = pilot([{"type": "hold", "duration_s": 5.0},
                 {"type": "climb", "alt_m": target, "rate_m_s": rate},
                 {"type": "hold", "duration_s": 40.0}])
    f = fly(src, 5.0 + abs(target - 1000.0) / rate + 90.0)
    t0, t_end = f.maneuver_starts()[1:3]
    assert abs(f.h[f.at(t_end)] - target) < 3.5
    sign = 1.0 if target > 1000.0 else -1.0
    lo, hi = sorted((1000.0, target))
    mid = (f.t > t0) & (f.h > lo + 0.2 * (hi - lo)) & (f.h < hi - 0.2 * (hi - lo))
    assert abs(np.mean(f.vs[mid]) - sign * rate) < 0.3
    assert np.all(np.abs(f.vs[mid] - sign * rate) < 1.0)
    assert np.max(sign * f.vs) < rate + 1.0  # no overshoot of the requested rate
    after = f.window(t_end, t_end + 40.0)
    assert np.all(np.abs(f.h[after] - target) < 5.0)
    assert np.max(np.abs(heading_error_deg(f.hdg, 321.0))) < 2.0
    assert not [e for e in f.events if "timed out" in e[2]]


@pytest.mark.parametrize("target", [46.0, 60.0])
def test_speed_change(target):
    src = pilot([{"type": "hold", "duration_s": 5.0},
                 {"type": "speed", "airspeed_m_s": target, "timeout_s": 120.0},
                 {"type": "hold", "duration_s": 30.0}])
    f = fly(src, 160.0)
    t0, t_end = f.maneuver_starts()[1:3]
    assert t_end - t0 < 100.0
    assert not [e for e in f.events if "timed out" in e[2]]
    after = f.window(t_end, t_end + 30.0)
    assert np.all(np.abs(f.V[after] - target) < 1.5)
    assert np.max(np.abs(f.h - 1000.0)) < 15.0
    thr = np.array([c.throttle for c in f.controls])
    assert np.max(np.abs(np.diff(thr))) <= 0.2 / 25 + 1e-9  # throttle moved at a human rate


def test_roll_doublet():
    src = pilot([{"type": "hold", "duration_s": 5.0},
                 {"type": "roll_doublet", "amplitude_deg": 15.0, "period_s": 6.0},
                 {"type": "hold", "duration_s": 20.0}])
    f = fly(src, 40.0)
    t0, t_end = f.maneuver_starts()[1:3]
    assert t_end - t0 == pytest.approx(9.0, abs=0.05)  # period plus half a period wings level
    first, second = f.window(t0, t0 + 3.0), f.window(t0 + 3.0, t0 + 6.0)
    assert 12.0 < f.bank[first].max() < 19.0
    assert -19.0 < f.bank[second].min() < -12.0
    assert abs(f.bank[f.at(t_end)]) < 3.0
    assert np.max(np.abs(f.h - 1000.0)) < 15.0


def test_pitch_doublet():
    src = pilot([{"type": "hold", "duration_s": 10.0},
                 {"type": "pitch_doublet", "amplitude_deg": 3.0, "period_s": 4.0},
                 {"type": "hold", "duration_s": 20.0}])
    f = fly(src, 40.0)
    t0, t_end = f.maneuver_starts()[1:3]
    held = f.pitch[f.at(t0)]
    up, down = f.window(t0, t0 + 2.0), f.window(t0 + 2.0, t0 + 4.0)
    assert 2.0 < f.pitch[up].max() - held < 4.5
    assert 2.0 < held - f.pitch[down].min() < 4.5
    assert np.max(np.abs(f.bank)) < 3.0


def test_s_turns_alternate():
    src = pilot([{"type": "hold", "duration_s": 5.0},
                 {"type": "s_turns", "count": 4, "bank_deg": 20.0, "half_period_s": 20.0},
                 {"type": "hold", "duration_s": 40.0}])
    f = fly(src, 130.0)
    t0, t_end = f.maneuver_starts()[1:3]
    assert t_end - t0 == pytest.approx(80.0, abs=0.05)
    signs = []
    for k in range(4):
        mid = f.window(t0 + 20.0 * k + 8.0, t0 + 20.0 * k + 18.0)
        b = f.bank[mid]
        assert np.all(np.abs(np.abs(b) - 20.0) < 3.0)
        signs.append(np.sign(b.mean()))
    assert signs == [1.0, -1.0, 1.0, -1.0]
    assert np.max(np.abs(f.h - 1000.0)) < 15.0
    assert np.all(np.abs(heading_error_deg(f.hdg[f.window(t_end + 25.0, t_end + 40.0)], 321.0)) < 2.0)


def test_wobble_oscillates():
    src = pilot([{"type": "hold", "duration_s": 5.0},
                 {"type": "wobble", "duration_s": 60.0, "roll_amplitude_deg": 8.0,
                  "pitch_amplitude_deg": 2.0, "period_s": 10.0}])
    f = fly(src, 70.0)
    t0 = f.maneuver_starts()[1]
    w = f.window(t0 + 5.0, t0 + 60.0)
    b = f.bank[w]
    crossings = np.count_nonzero(np.diff(np.sign(b)) != 0)
    assert 9 <= crossings <= 13  # ~11 zero crossings of a 10 s sine in 55 s
    assert 6.0 < np.max(np.abs(b)) < 11.0
    p = f.pitch[w] - f.pitch[w].mean()
    assert 2.5 < np.ptp(p) < 7.0  # pitch swings about +-2 deg too
    assert abs(np.mean(heading_error_deg(f.hdg[w], 321.0))) < 5.0  # mean heading held
    assert np.max(np.abs(f.h - 1000.0)) < 20.0


def test_wings_level():
    src = pilot([{"type": "hold", "duration_s": 10.0}, {"type": "wings_level", "duration_s": 60.0}])
    f = fly(src, 70.0)
    t0 = f.maneuver_starts()[1]
    w = f.window(t0, t0 + 60.0)
    assert np.all(np.abs(f.bank[w]) < 2.0)
    assert np.max(np.abs(f.pitch[w] - f.pitch[f.at(t0)])) < 1.5


def test_list_end_keeps_holding():
    src = pilot([{"type": "climb", "alt_m": 1100.0, "rate_m_s": 3.0},
                 {"type": "turn", "heading_deg": 10.0, "bank_deg": 20.0}])
    f = fly(src, 150.0)
    kinds = [k for _, k, _ in f.events]
    assert kinds.count("maneuver") == 2 and "pilot" in kinds
    t_done = [t for t, k, _ in f.events if k == "pilot"][0]
    after = f.window(t_done + 5.0, 150.0)
    assert t_done < 120.0
    assert np.all(np.abs(f.h[after] - 1100.0) < 5.0)
    assert np.all(np.abs(heading_error_deg(f.hdg[after], 10.0)) < 2.0)
    assert np.all(np.abs(f.V[after] - 55.0) < 1.5)


# ------------------------------------------------------------------------------------------
# the same pilot on the F16 (fly-by-wire: the stick commands roll rate and load factor)
# ------------------------------------------------------------------------------------------
def test_f16_hold_turn_climb():
    src = pilot([{"type": "hold", "duration_s": 60.0},
                 {"type": "turn", "heading_deg": 90.0, "bank_deg": 45.0},
                 {"type": "climb", "alt_m": 4000.0, "rate_m_s": 20.0},
                 {"type": "hold", "duration_s": 30.0}], aircraft="f16")
    f = fly(src, 250.0, "f16", F16_IC)
    assert f.end is None
    t_turn, t_climb, t_hold = f.maneuver_starts()[1:4]
    hold = f.window(0.0, t_turn)
    assert np.max(np.abs(f.h[hold] - 3000.0)) < 15.0
    assert np.max(np.abs(heading_error_deg(f.hdg[hold], 321.0))) < 2.0
    mid = f.window(t_turn + 0.3 * (t_climb - t_turn), t_turn + 0.7 * (t_climb - t_turn))
    assert np.all(np.abs(f.bank[mid] - 45.0) < 5.0)
    assert np.max(np.abs(f.h[f.t < t_climb] - 3000.0)) < 15.0
    assert abs(heading_error_deg(f.hdg[f.at(t_climb)], 90.0)) < 2.0
    mid = (f.t > t_climb) & (f.h > 3200.0) & (f.h < 3800.0)
    assert abs(np.mean(f.vs[mid]) - 20.0) < 2.0
    assert np.max(f.vs) < 25.0
    assert abs(f.h[f.at(t_hold)] - 4000.0) < 3.5
    after = f.window(t_hold, t_hold + 30.0)
    assert np.all(np.abs(f.h[after] - 4000.0) < 10.0)
    assert np.all(np.abs(heading_error_deg(f.hdg[after], 90.0)) < 2.0)


# ------------------------------------------------------------------------------------------
# determinism, events, protection, interface details (most without JSBSim)
# ------------------------------------------------------------------------------------------
SHORT = [{"type": "hold", "duration_s": 10.0}, {"type": "roll_doublet"}, {"type": "s_turns", "count": 2, "half_period_s": 10.0}]


def test_same_seed_same_controls_other_seed_differs():
    a = fly(pilot(SHORT, tremor=0.01, seed=11), 40.0).controls
    b = fly(pilot(SHORT, tremor=0.01, seed=11), 40.0).controls
    c = fly(pilot(SHORT, tremor=0.01, seed=12), 40.0).controls
    assert a == b
    assert a != c
    assert len(a) == len(c) == 1000


def test_tremor_is_band_limited_noise():
    src = VirtualPilot([], tremor=0.02, rng=np.random.default_rng(3))
    src.reset(TRIM, fake_state())
    roll = np.array([src.controls(fake_state(0.04 * (k + 1))).roll for k in range(5000)])
    assert 0.005 < roll.std() < 0.03
    r1 = np.corrcoef(roll[:-1], roll[1:])[0, 1]
    assert r1 > 0.6  # first-order filtered: neighbouring samples are correlated
    quiet = VirtualPilot([], tremor=0.0)
    quiet.reset(TRIM, fake_state())
    assert all(quiet.controls(fake_state(0.04 * (k + 1))).roll == 0.0 for k in range(50))


def test_events_and_descriptions():
    src = VirtualPilot([parse_maneuver({"type": "hold", "duration_s": 1.0, "label": "a"}),
                        parse_maneuver({"type": "turn", "heading_deg": 90.0, "bank_deg": 25.0, "label": "east"})])
    src.reset(TRIM, fake_state())
    assert src.drain_events() == [(0.0, "maneuver", "hold altitude, heading and speed for 1 s (a)")]
    assert src.drain_events() == []
    for k in range(30):
        src.controls(fake_state(0.04 * (k + 1)))
    ev = src.drain_events()
    assert [(round(t, 2), kind, d) for t, kind, d in ev] == [(1.0, "maneuver", "turn to 090 at 25 deg bank (east)")]
    assert describe_maneuver(Maneuver("climb", alt_m=1500.0), 1000.0) == "climb to 1500 m at 3.0 m/s"
    assert describe_maneuver(Maneuver("climb", alt_m=500.0), 1000.0) == "descend to 500 m at 3.0 m/s"


def test_repeat_starts_the_list_again():
    mans = [parse_maneuver({"type": "hold", "duration_s": 2.0, "label": str(i)}) for i in range(2)]
    src = VirtualPilot(mans, repeat=True)
    src.reset(TRIM, fake_state())
    for k in range(250):  # 10 s
        src.controls(fake_state(0.04 * (k + 1)))
    labels = [d[-2] for _, kind, d in src.drain_events() if kind == "maneuver"]
    assert labels == ["0", "1", "0", "1", "0", "1"]
    once = VirtualPilot(mans, repeat=False)
    once.reset(TRIM, fake_state())
    for k in range(250):
        once.controls(fake_state(0.04 * (k + 1)))
    assert [k for _, k, _ in once.drain_events()] == ["maneuver", "maneuver", "pilot"]
    assert once.index == 2


def test_low_speed_protection_pitches_down_and_adds_power():
    def run(cas, v):
        src = VirtualPilot([parse_maneuver({"type": "hold", "duration_s": 100.0})])
        src.reset(TRIM, fake_state())
        for k in range(100):  # 4 s of the same state
            c = src.controls(fake_state(0.04 * (k + 1), calibrated_airspeed_m_s=cas, airspeed_m_s=v))
        return c, src.drain_events()

    normal, ev_n = run(52.4, 55.0)
    slow, ev_s = run(28.0, 29.4)
    assert slow.pitch < normal.pitch - 0.05  # nose down, although the altitude is held
    assert slow.throttle > 0.75 and slow.throttle > normal.throttle + 0.05
    assert [e for e in ev_s if e[1] == "protection"] and not [e for e in ev_n if e[1] == "protection"]


def test_overspeed_protection_pitches_up_and_closes_throttle():
    src = VirtualPilot([parse_maneuver({"type": "hold", "duration_s": 100.0})])
    src.reset(TRIM, fake_state())
    for k in range(150):  # 6 s
        c = src.controls(fake_state(0.04 * (k + 1), calibrated_airspeed_m_s=80.0, airspeed_m_s=84.0))
    assert c.pitch > 0.05
    assert c.throttle == 0.0  # closed (at 0.2 per s, from 0.7)
    assert any(kind == "protection" and "overspeed" in d for _, kind, d in src.drain_events())


def test_bank_limits():
    assert math.degrees(GAINS["c172p"].bank_limit) == pytest.approx(35.0)
    assert math.degrees(GAINS["f16"].bank_limit) == pytest.approx(60.0)
    assert gains_for("c310") is GAINS["generic"]
    f = fly(pilot([{"type": "turn", "heading_deg": 60.0, "bank_deg": 70.0}], tremor=0.0), 40.0)
    assert 33.0 < np.max(f.bank) < 37.0  # the C172's global limit, not the 70 deg asked for


def test_pilot_validation_and_ground_start():
    with pytest.raises(ValueError, match="heading_rad"):
        VirtualPilot([Maneuver("turn")])
    with pytest.raises(TypeError):
        VirtualPilot([{"type": "hold", "duration_s": 1.0}])
    with pytest.raises(ValueError):
        VirtualPilot([], tremor=-1.0)
    src = VirtualPilot([parse_maneuver({"type": "hold", "duration_s": 10.0})])
    with pytest.raises(RuntimeError):
        src.controls(fake_state())
    src.reset(TRIM, fake_state(airspeed_m_s=0.0, calibrated_airspeed_m_s=0.0, h_agl_m=0.0))
    assert src.controls(fake_state(0.04, airspeed_m_s=0.0)) == TRIM
    assert [k for _, k, _ in src.drain_events()] == ["pilot"]


def test_virtual_pilot_wobble_calls():
    """What the calls timed by bench/unit_costs.py compute (its cost, ~1 us per call against a
    10 us target, is measured there): plain Controls inside the stick limits, the wobble
    moving the stick both ways, the same again for the same seed."""
    states = [fake_state(0.04 * (k + 1), roll_rad=0.01 * math.sin(k), q=0.001 * k % 0.01) for k in range(500)]

    def run():
        src = VirtualPilot([parse_maneuver({"type": "wobble", "duration_s": 1000.0})], tremor=0.01,
                           rng=np.random.default_rng(5))
        src.reset(TRIM, fake_state())
        return np.array([tuple(src.controls(s)) for s in states])

    c = run()
    assert c.shape == (500, 4) and np.all(np.isfinite(c))
    assert np.all(np.abs(c[:, :3]) <= 1.0) and np.all((c[:, 3] >= 0.0) & (c[:, 3] <= 1.0))
    assert c[:, 0].min() < -0.01 < 0.01 < c[:, 0].max()  # the wobble rolls both ways
    assert np.array_equal(c, run())


# ------------------------------------------------------------------------------------------
# scripted stick (no JSBSim)
# ------------------------------------------------------------------------------------------
def test_scripted_stick_linear():
    src = ScriptedStick([1.0, 2.0, 4.0], roll=[0.0, 0.2, -0.2], throttle=np.array([0.5, 1.0, 0.0]))
    src.reset(TRIM, fake_state())
    assert src.name == "scripted-stick"
    c = src.controls(fake_state(1.5))
    assert c.roll == pytest.approx(0.1) and c.throttle == pytest.approx(0.75)
    assert c.pitch == TRIM.pitch and c.rudder == TRIM.rudder  # None: the trimmed value
    assert src.controls(fake_state(3.0)).roll == pytest.approx(0.0)
    assert src.controls(fake_state(3.5)).throttle == pytest.approx(0.25)
    assert src.controls(fake_state(0.0)).roll == 0.0 and src.controls(fake_state(0.0)).throttle == 0.5
    assert src.controls(fake_state(2.0)).roll == pytest.approx(0.2)
    assert src.controls(fake_state(100.0)).roll == pytest.approx(-0.2)
    assert src.controls(fake_state(100.0)).throttle == 0.0
    assert src.drain_events() == []


def test_scripted_stick_step():
    src = ScriptedStick([0.0, 5.0, 8.0], pitch=[0.0, 0.1, -0.1], rudder=[0.0, -0.3, 0.0], interpolation="step")
    trim = Controls(0.0, 0.0, 0.0, 0.65)
    src.reset(trim, fake_state())
    assert src.controls(fake_state(4.99)).pitch == 0.0
    assert src.controls(fake_state(5.0)).pitch == pytest.approx(0.1)
    assert src.controls(fake_state(7.9)).pitch == pytest.approx(0.1)
    assert src.controls(fake_state(7.9)).rudder == pytest.approx(-0.3)
    assert src.controls(fake_state(8.0)).pitch == pytest.approx(-0.1)
    assert src.controls(fake_state(1e6)).pitch == pytest.approx(-0.1)
    assert src.controls(fake_state(-1.0)).pitch == 0.0
    assert src.controls(fake_state(6.0)).throttle == 0.65
    one = ScriptedStick([3.0], roll=[0.4])
    one.reset(trim, fake_state())
    assert one.controls(fake_state(0.0)).roll == 0.4 and one.controls(fake_state(9.0)).roll == 0.4


def test_scripted_stick_rejects_bad_tables():
    with pytest.raises(ValueError, match="increasing"):
        ScriptedStick([0.0, 2.0, 2.0], roll=[0.0, 0.1, 0.2])
    with pytest.raises(ValueError, match="values"):
        ScriptedStick([0.0, 1.0], roll=[0.0])
    with pytest.raises(ValueError, match="interpolation"):
        ScriptedStick([0.0, 1.0], interpolation="cubic")
    with pytest.raises(ValueError):
        ScriptedStick([])



# ------------------------------------------------------------------------------------------
# golden traces: the compiled law reproduces, bit for bit, the controls and events recorded
# in tests/data/pilot_golden.npz (by tests/data/make_pilot_golden.py, whose docstring says
# when regenerating them is legitimate)
# ------------------------------------------------------------------------------------------
GOLDEN_FILE = Path(__file__).resolve().parent / "data" / "pilot_golden.npz"

_ALL_TYPES = [
    {"type": "hold", "duration_s": 6.0},
    {"type": "turn", "heading_deg": 200.0, "bank_deg": 30.0, "direction": "left"},
    {"type": "roll_doublet", "amplitude_deg": 12.0, "period_s": 4.0},
    {"type": "climb", "alt_m": 1150.0, "rate_m_s": 3.0},
    {"type": "pitch_doublet", "amplitude_deg": 3.0, "period_s": 4.0},
    {"type": "wings_level", "duration_s": 5.0},
    {"type": "s_turns", "count": 2, "bank_deg": 20.0, "half_period_s": 4.0},
    {"type": "wobble", "duration_s": 12.0},
    {"type": "speed", "airspeed_m_s": 48.0, "timeout_s": 15.0},
    {"type": "hold", "duration_s": 5.0, "alt_m": 900.0, "heading_deg": 10.0, "airspeed_m_s": 60.0},
    {"type": "climb", "alt_m": 1000.0, "rate_m_s": 2.0},
]


class _Recorder(InputSource):
    """Passes ``src``'s controls and events through and keeps the controls (``log``)."""

    def __init__(self, src):
        super().__init__()
        self.src, self.log = src, []

    def reset(self, trim, state):
        self.src.reset(trim, state)
        self._events.extend(self.src.drain_events())

    def controls(self, state):
        c = self.src.controls(state)
        assert type(c) is Controls
        self.log.append(tuple(c))
        self._events.extend(self.src.drain_events())
        return c


def _kinematic_flight(source, n_ticks, rng, dt=0.04, on_tick=None):
    """Fly ``source`` on a crude point-mass response to the sticks (roll stick -> roll rate,
    pitch stick -> pitch rate, throttle -> speed), with some noise: good enough for every
    maneuver to end; returns the states."""
    t, h, psi, phi, theta, V = 0.0, 1000.0, 0.0, 0.0, 0.03, 55.0
    p = q = r = 0.0
    states = []
    for k in range(n_ticks):
        gam = theta - 0.03
        st = fake_state(
            t, h_m=h, v_n=(V * math.sin(psi) * math.cos(gam), V * math.cos(psi) * math.cos(gam), V * math.sin(gam)),
            roll_rad=phi, pitch_rad=theta, heading_rad=psi % (2 * math.pi), p=p, q=q, r=r,
            nz=1.0 / max(math.cos(phi), 0.3) + q * V / G0, airspeed_m_s=V, calibrated_airspeed_m_s=0.95 * V,
            beta_rad=rng.normal(0.0, 0.003),
        )
        states.append(st)
        if on_tick is not None:
            on_tick(k)
        c = source.controls(st)
        p = c.roll + rng.normal(0.0, 0.01)
        q = c.pitch / 1.8 + rng.normal(0.0, 0.002)
        phi += p * dt
        theta += q * dt
        r = G0 * math.tan(phi) / V
        psi += r * dt
        h += V * math.sin(gam) * dt
        V += (3.0 * (c.throttle - 0.6) - G0 * math.sin(gam)) * dt
        t = (k + 1) * dt
    return states


def _golden_pilot(tables, aircraft="c172p", tremor=0.01, seed=3, **kw) -> VirtualPilot:
    return pilot(tables, tremor=tremor, seed=seed, aircraft=aircraft, **kw)


# Each golden flight flies a VirtualPilot, checks what the flight must show whatever the
# law's exact numbers, and returns (controls: float64 (ticks, 4), events). They are the
# flights the compiled law was once held bit-identical on against the pure-Python law.
def _golden_synthetic():
    """States the law can meet and some it should not (both protections, big banks and load
    factors, jittered / zero / long time steps, extreme flight-path angles), every maneuver
    type repeated, the tremor and then the gains changed on the way."""
    rng = np.random.default_rng(42)
    src = _golden_pilot(_ALL_TYPES + [{"type": "hold", "duration_s": 1.0}], repeat=True)
    rec = _Recorder(src)
    rec.reset(TRIM, fake_state())
    t, h, hdg = 0.0, 1000.0, 0.0
    for k in range(6000):
        t += (0.04 + rng.normal(0.0, 1e-13)) if k % 97 else float(rng.choice([0.0, 0.6, 0.02]))
        v = 55.0 + 25.0 * math.sin(k / 400.0) + rng.normal(0.0, 0.5)  # 30..80 m/s: both protections
        hdg = (hdg + rng.normal(0.0, 0.02)) % (2 * math.pi)
        h += rng.normal(0.0, 0.5)
        vz = float(rng.choice([rng.normal(0.0, 2.0), rng.normal(0.0, 60.0)], p=[0.95, 0.05]))
        st = fake_state(
            t, h_m=h, v_n=(0.0, v, vz), roll_rad=rng.normal(0.0, 0.6), pitch_rad=rng.normal(0.03, 0.1),
            heading_rad=hdg, p=rng.normal(0.0, 0.2), q=rng.normal(0.0, 0.1), r=rng.normal(0.0, 0.1),
            nz=rng.normal(1.0, 0.8), airspeed_m_s=v, calibrated_airspeed_m_s=0.95 * v, beta_rad=rng.normal(0.0, 0.02),
        )
        if k == 3000:  # the public knobs
            src.tremor = 0.03
        if k == 4500:
            src.gains = GAINS["f16"]
        rec.controls(st)
    events = rec.drain_events()
    kinds = {kind for _, kind, _ in events}
    assert {"maneuver", "protection"} <= kinds
    details = " ".join(d for _, kind, d in events if kind == "protection")
    assert "low speed" in details and "overspeed" in details
    return np.array(rec.log), events


def _golden_flight(aircraft, ic, duration):
    """Every maneuver type in JSBSim (the C172 for 150 s, the F16 for 60 s)."""
    f = fly(_golden_pilot(_ALL_TYPES, aircraft=aircraft), duration, aircraft, ic)
    assert f.end is None and len(f.controls) == int(duration * SIM_HZ / DIV)
    return np.array([tuple(c) for c in f.controls]), f.events


def _golden_closed_loop():
    """Every maneuver type flown to its end on a point-mass response, the list repeated, a
    speed change timing out, the tremor changed at some point."""
    rng = np.random.default_rng(5)
    tables = _ALL_TYPES + [{"type": "speed", "airspeed_m_s": 70.0, "timeout_s": 8.0}]  # times out
    src = _golden_pilot(tables, repeat=True)
    rec = _Recorder(src)
    rec.reset(TRIM, fake_state())

    def knobs(k):
        if k == 4000:
            src.tremor = 0.02

    _kinematic_flight(rec, 15000, rng, on_tick=knobs)
    events = rec.drain_events()
    assert [kind for _, kind, _ in events].count("maneuver") >= 2 * len(tables)  # each one ended, twice
    assert any("speed change timed out" in d for _, kind, d in events if kind == "pilot")
    return np.array(rec.log), events


def _golden_timeouts():
    """Climbs, turns and speed changes that cannot finish (the state never changes): their
    timeout events, then the final hold."""
    tables = [{"type": "climb", "alt_m": 1100.0, "rate_m_s": 3.0},
              {"type": "turn", "heading_deg": 90.0, "bank_deg": 20.0},
              {"type": "speed", "airspeed_m_s": 60.0, "timeout_s": 5.0},
              {"type": "hold", "duration_s": 2.0}]
    rec = _Recorder(_golden_pilot(tables, tremor=0.0))
    rec.reset(TRIM, fake_state())
    for k in range(int(360.0 / 0.04)):
        rec.controls(fake_state(0.04 * (k + 1)))
    events = rec.drain_events()
    details = [d for _, kind, d in events if kind == "pilot"]
    assert details[:3] == ["climb timed out 100 m short", "turn timed out 90 deg short",
                           "speed change timed out at 55.0 m/s"]
    assert details[3].startswith("maneuver list complete")
    return np.array(rec.log), events


def _golden_tremor_change():
    """A constant time step (0.0625 s, exact), the tremor changed at tick 100 and the gains
    at tick 150: each change takes effect at the next tick."""
    src = _golden_pilot([{"type": "hold", "duration_s": 100.0}], tremor=0.01)
    rec = _Recorder(src)
    rec.reset(TRIM, fake_state())
    for k in range(200):
        if k == 100:
            src.tremor = 0.04
        if k == 150:
            src.gains = GAINS["f16"]
        rec.controls(fake_state(0.0625 * (k + 1)))
    assert src.tremor == 0.04 and src.gains is GAINS["f16"]
    return np.array(rec.log), rec.drain_events()


#: name -> (flight, flown in JSBSim, stride): what tests/data/make_pilot_golden.py records. The
#: file keeps every ``stride``-th tick's controls (every tick of the short flights) and a
#: SHA-256 of all of them, so the comparison is exact at every tick and the file stays small.
GOLDEN_FLIGHTS = {
    "synthetic": (_golden_synthetic, False, 4),
    "flight_c172p": (lambda: _golden_flight("c172p", PAPER_IC, 150.0), True, 1),
    "flight_f16": (lambda: _golden_flight("f16", F16_IC, 60.0), True, 1),
    "closed_loop": (_golden_closed_loop, False, 10),
    "timeouts": (_golden_timeouts, False, 1),
    "tremor_change": (_golden_tremor_change, False, 1),
}


def golden_arrays(name, controls, events, stride) -> dict:
    """The npz entries of one golden flight (events as three arrays: no pickles)."""
    c = np.ascontiguousarray(controls, dtype="<f8")
    assert c.ndim == 2 and c.shape[1] == 4
    return {
        f"{name}.ticks": np.array(len(c)),
        f"{name}.stride": np.array(stride),
        f"{name}.controls": c[::stride],
        f"{name}.sha256": np.array(hashlib.sha256(c.tobytes()).hexdigest()),
        f"{name}.event_t": np.array([e[0] for e in events], dtype="<f8"),
        f"{name}.event_kind": np.array([e[1] for e in events], dtype=np.str_),
        f"{name}.event_detail": np.array([e[2] for e in events], dtype=np.str_),
    }


@pytest.fixture(scope="module")
def golden():
    assert GOLDEN_FILE.exists(), f"{GOLDEN_FILE} is missing: python tests/data/make_pilot_golden.py records it"
    with np.load(GOLDEN_FILE) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize("name", list(GOLDEN_FLIGHTS))
def test_pilot_reproduces_golden_trace(golden, name):
    make, in_jsbsim, stride = GOLDEN_FLIGHTS[name]
    recorded_on = str(golden["jsbsim_version"])
    if in_jsbsim and recorded_on != jsbsim.__version__:
        pytest.skip(f"{name} was recorded on JSBSim {recorded_on}, this is JSBSim {jsbsim.__version__}: "
                    "the flight itself differs (re-record with tests/data/make_pilot_golden.py)")
    assert int(golden[f"{name}.stride"]) == stride
    controls, events = make()
    got = golden_arrays(name, controls, events, stride)
    assert int(got[f"{name}.ticks"]) == int(golden[f"{name}.ticks"])
    got_c, want_c = got[f"{name}.controls"], golden[f"{name}.controls"]
    if not np.array_equal(got_c, want_c):
        bad = np.flatnonzero(np.any(got_c != want_c, axis=1))
        k = int(bad[0])
        pytest.fail(f"{name}: {bad.size} of the {len(want_c)} ticks kept differ from the golden trace, the first at "
                    f"tick {k * stride}: {tuple(map(float, got_c[k]))} != {tuple(map(float, want_c[k]))}")
    assert str(got[f"{name}.sha256"]) == str(golden[f"{name}.sha256"]), "a tick between those kept differs"
    for part in ("event_t", "event_kind", "event_detail"):
        assert np.array_equal(got[f"{name}.{part}"], golden[f"{name}.{part}"]), part


def test_tremor_change_applies_from_the_next_tick():
    # a constant time step, so nothing but the change itself can renew the tremor filter's
    # coefficients: the controls are those of an unchanged pilot up to the change and differ
    # from the very next tick on
    def run(change_at):
        src = pilot([{"type": "hold", "duration_s": 100.0}], tremor=0.01, seed=3)
        src.reset(TRIM, fake_state())
        out = []
        for k in range(120):
            if k == change_at:
                src.tremor = 0.04
            out.append(tuple(src.controls(fake_state(0.0625 * (k + 1)))))
        return np.array(out)

    same, changed = run(None), run(100)
    assert np.array_equal(same[:100], changed[:100])
    assert np.all(same[100:, 0] != changed[100:, 0])
    assert np.all(same[100:, 1] != changed[100:, 1])


def test_states_of_another_layout_or_type():
    # the compiled law reads an AircraftState's fields in place; other objects with the same
    # attributes (here without the fields the pilot does not read, v_n a numpy array) are
    # converted and give the same controls
    import types

    import flightnav.flightmodel.pilot as P

    assert P._STATE_AS_IS is AircraftState  # it has the layout of flightmodel._pilot_law.STATE_FIELDS
    a = _golden_pilot(SHORT)
    a.reset(TRIM, fake_state())
    b = VirtualPilot(a.maneuvers, tremor=0.01, rng=np.random.default_rng(3))
    b.reset(TRIM, fake_state())
    unread = ("lat_rad", "lon_rad", "alpha_rad", "h_agl_m")
    for k in range(300):
        s = fake_state(0.04 * (k + 1), roll_rad=0.1 * math.sin(k / 20.0), v_n=(1.0, 55.0, 0.5 * math.sin(k / 30.0)))
        other = types.SimpleNamespace(**{n: v for n, v in s._asdict().items() if n not in unread})
        other.v_n = np.array(s.v_n)
        assert a.controls(s) == b.controls(other)
    assert a.drain_events() == b.drain_events()
    with pytest.raises((TypeError, AttributeError)):
        b.controls(types.SimpleNamespace(t_s=1.0))
    with pytest.raises(IndexError):  # not handed to the compiled law (that would crash)
        b.controls(tuple.__new__(AircraftState, (1.0, 2.0)))
    assert a.controls(fake_state(12.04)) == b.controls(fake_state(12.04))  # nothing changed


def test_same_seed_twice_gives_identical_arrays():
    def run(seed):
        src = pilot(_ALL_TYPES, tremor=0.02, seed=seed, repeat=True)
        src.reset(TRIM, fake_state())
        rec = _Recorder(src)
        _kinematic_flight(rec, 3000, np.random.default_rng(1))
        return np.array(rec.log)

    a, b, c = run(9), run(9), run(10)
    assert a.shape == (3000, 4) and np.array_equal(a, b)
    assert not np.array_equal(a, c)
