"""Pilot input sources: what moves the stick, called by the flight loop at the pilot rate.

The flight loop (``app.loop.FlightLoop``, or any small loop) owns time. After the aircraft
is trimmed it calls :meth:`InputSource.reset` once with the trimmed controls and the state,
then, every pilot tick (``pilot_hz``, default 25 Hz: every 8th step at 200 Hz),
:meth:`InputSource.controls` with the latest :class:`~flightmodel.aircraft.AircraftState`,
and applies the returned :class:`~flightmodel.aircraft.Controls` (flightnav's sign
convention: positive roll = rolls right, positive pitch = nose up, positive rudder = nose
right, throttle 0..1; stick centred = trimmed) until the next tick. Events
(``(time_s, kind, detail)``) are collected with :meth:`InputSource.drain_events`.

Sources here:

:class:`HandsOff`
    Holds the trimmed controls.
:class:`ScriptedStick`
    Plays a table of stick positions against simulation time (linear or step
    interpolation; the end values are held before the first and after the last time).
:class:`VirtualPilot`
    Flies a list of :class:`~flightmodel.maneuvers.Maneuver` records in closed loop, like a
    human pilot would: smooth, rate-limited stick movements through cascaded loops.

The virtual pilot
-----------------
Cascaded loops, outer to inner, all in plain Python floats (one call costs ~8-10 µs)::

    heading error ─> turn-rate command ψ̇c = kψ·Δψ + ∫ ─> bank command φc = atan(V·ψ̇c/g)
    bank error    ─> roll-rate command pc = kφ·Δφ (|pc| ≤ p_max)
                  ─> roll stick = Sp(V)·(pc + kp·(pc − p)) + ∫Δφ
    altitude error─> vertical-speed command vsc = kh·Δh, no faster than a level-off at
                     0.8·vs_accel can stop, |vsc| ≤ the climb rate (or vs_max when holding),
                     rate-limited by vs_accel and kept within vs_track of the actual vs
    vs command    ─> pitch command θc = asin(vsc/V) + LP(θ − γ) + kvs·(vsc − vs)/V + ∫
                     (LP: 2 s low-pass of the attitude's offset from the flight path, i.e.
                     angle of attack and sideslip, so θc − θ is a flight-path-angle error at
                     low frequency and a pitch-attitude error at high frequency)
    pitch error   ─> pitch-rate command qc = kθ·Δθ (|qc| ≤ q_max) + level-turn rate g/V·sin φ·tan φ
                  ─> pitch stick = Sq(V)·(qc + kq·(qc − q)) + ∫Δθ
    airspeed error─> throttle = ∫ + kv·ΔV (|kv·ΔV| ≤ 0.3) + climb-power feed-forward·vsc
    sideslip β, yaw rate r ─> rudder = ∫β + kβ·β − kr·(r − g·sin φ·cos θ/V)

``S(V)`` is the stick per unit rate at the reference airspeed ``v_ref``, times
``(v_ref/V) ** speed_exp``: 1 for a mechanical aircraft (control power grows with dynamic
pressure: the C172), 0 for a fly-by-wire aircraft whose stick commands roll rate and load
factor (the F16's FCS). The per-aircraft numbers are in :data:`GAINS` (keyed by
``Aircraft.name``; other aircraft get ``"generic"``, the light-aircraft set), from responses
measured on JSBSim 1.3.3: per unit stick the C172 rolls ~1 rad/s and pulls ~3.2 g at 55 m/s,
the F16 rolls ~2.6 rad/s and pulls ~7 g. The F16's FCS coordinates its turns itself, so its
rudder gains are zero.

Every stick moves at a limited rate (no bang-bang); integrators integrate only near their
set point and freeze while their output saturates (anti-windup); the transfer from pitch
hold back to altitude hold is bumpless. Bank commands obey the maneuver's bank and a global
limit (``bank_limit``: 35 deg C172, 60 deg F16); heading corrections while holding, climbing
or changing speed bank at most ``hold_bank`` (25 deg, 45 deg); pitch commands obey
``pitch_min``/``pitch_max``. When the
airspeed falls (rises) more than ``speed_margin`` of the target, the pilot gives up climb
(descent) rate rather than speed.

Protection takes priority over the maneuver, on calibrated airspeed: the speed target is
kept 5 m/s above ``v_low`` and 8 m/s below ``v_high``; from 3 m/s above ``v_low`` the nose
is lowered (``k_prot`` rad per m/s), and below ``v_low`` the pilot also applies full power
and halves the bank limit; from 5 m/s below ``v_high`` the nose is raised, and above it the
throttle is closed. Load factors beyond ``nz_max``/``nz_min`` are relieved with the pitch
stick. Each engagement and release is an event of kind ``"protection"``.

References (``alt``, ``heading``, ``airspeed``) persist between maneuvers: a maneuver's
"value when the maneuver starts" is the pilot's current reference, i.e. the target of the
last maneuver that set it (a climb to 1500 m leaves 1500 m as the held altitude, a turn to
090 leaves 090), or the state at :meth:`VirtualPilot.reset`, or the state at the end of a
``wings_level`` (which lets heading and altitude wander). ``wings_level`` and
``pitch_doublet`` hold the pitch the pilot was commanding when they start. A ``turn`` ends
within 1 deg of its heading, a ``climb`` within 3 m of its altitude; turns and climbs also
end, with a ``"pilot"`` event, after a generous timeout (twice the expected time plus a
minute or two). A ``roll_doublet``/``pitch_doublet`` lasts 1.5 periods (the last half
wings level / at the held pitch); the ``wobble`` pitches at a period ``WOBBLE_PITCH_RATIO``
(the golden ratio) times the roll period. When the list ends (``repeat`` False) the pilot
keeps holding its references (a ``"pilot"`` event says so). A ``"maneuver"`` event with
:func:`describe_maneuver` is emitted at the start of each maneuver.

``tremor`` (stick units, standard deviation) adds first-order low-pass filtered Gaussian
noise (time constant ``tremor_tau_s``, 0.3 s) to the roll and pitch sticks, and half of it to
the rudder, drawn from ``rng`` in blocks: the same maneuvers and seed give the same
controls. The virtual pilot needs an airborne start: below ``MIN_AIRSPEED_M_S`` at reset it
holds the trimmed controls (with a ``"pilot"`` event).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from flightmodel.aircraft import AircraftState, Controls
from flightmodel.maneuvers import _KEYS, SCHEMA, Maneuver

__all__ = [
    "InputSource",
    "HandsOff",
    "ScriptedStick",
    "VirtualPilot",
    "PilotGains",
    "GAINS",
    "gains_for",
    "describe_maneuver",
]

_G = 9.80665
_DEG = math.pi / 180.0
_TWO_PI = 2.0 * math.pi


def _wrap(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


# ------------------------------------------------------------------------------------------
# The interface
# ------------------------------------------------------------------------------------------
class InputSource:
    """Base class of pilot input sources (see the module docstring for the call protocol).

    Subclasses set ``name`` and implement :meth:`reset` and :meth:`controls`; events are
    appended to ``self._events`` as ``(time_s, kind, detail)`` and handed out by
    :meth:`drain_events`.
    """

    name: str = "input"

    def __init__(self) -> None:
        self._events: list[tuple[float, str, str]] = []

    def reset(self, trim: Controls, state: AircraftState) -> None:
        """Called once after the trim, before the first step."""
        raise NotImplementedError

    def controls(self, state: AircraftState) -> Controls:
        """Called every pilot tick with the latest state; returns the controls to apply."""
        raise NotImplementedError

    def drain_events(self) -> list[tuple[float, str, str]]:
        """Events ``(time_s, kind, detail)`` since the last call (oldest first)."""
        if not self._events:
            return []
        ev, self._events = self._events, []
        return ev


class HandsOff(InputSource):
    """Holds the trimmed controls (stick centred, trimmed throttle)."""

    name = "hands-off"

    def __init__(self) -> None:
        super().__init__()
        self._trim = Controls()

    def reset(self, trim: Controls, state: AircraftState) -> None:
        self._trim = trim

    def controls(self, state: AircraftState) -> Controls:
        return self._trim


class ScriptedStick(InputSource):
    """Stick positions from a table against simulation time (``state.t_s``).

    Parameters
    ----------
    time_s : array_like
        Strictly increasing times, s (at least one).
    roll, pitch, rudder, throttle : array_like or None
        Values at ``time_s`` (same length) in flightnav's convention; ``None`` holds the
        trimmed value of that channel.
    interpolation : "linear" or "step"
        ``step`` holds each value until the next time (zero-order hold). Before the first
        time and after the last the end values are held.
    """

    name = "scripted-stick"

    def __init__(self, time_s, roll=None, pitch=None, rudder=None, throttle=None, interpolation: str = "linear"):
        super().__init__()
        if interpolation not in ("linear", "step"):
            raise ValueError(f"interpolation {interpolation!r} not allowed; allowed: linear, step")
        t = [float(v) for v in np.asarray(time_s, dtype=float).ravel()]
        if not t:
            raise ValueError("time_s must hold at least one time")
        if not all(math.isfinite(v) for v in t):
            raise ValueError("time_s must be finite")
        if any(not (b > a) for a, b in zip(t, t[1:])):
            raise ValueError("time_s must be strictly increasing")
        self._t = t
        self._step = interpolation == "step"
        self.interpolation = interpolation
        self._channels = []
        for name, arr in (("roll", roll), ("pitch", pitch), ("rudder", rudder), ("throttle", throttle)):
            if arr is None:
                self._channels.append(None)
                continue
            vals = [float(v) for v in np.asarray(arr, dtype=float).ravel()]
            if len(vals) != len(t):
                raise ValueError(f"{name} has {len(vals)} values but time_s has {len(t)}")
            if not all(math.isfinite(v) for v in vals):
                raise ValueError(f"{name} must be finite")
            self._channels.append(vals)
        self._trim = Controls()

    def reset(self, trim: Controls, state: AircraftState) -> None:
        self._trim = trim

    def value_at(self, t: float) -> tuple[float, float, float, float]:
        """(roll, pitch, rudder, throttle) at time ``t``, s."""
        ts = self._t
        n = len(ts)
        i = bisect.bisect_right(ts, t)  # ts[i-1] <= t < ts[i]
        trim = self._trim
        defaults = (trim.roll, trim.pitch, trim.rudder, trim.throttle)
        out = []
        for ch, d in zip(self._channels, defaults):
            if ch is None:
                out.append(d)
            elif i == 0:
                out.append(ch[0])
            elif i >= n or self._step:
                out.append(ch[i - 1])
            else:
                t0 = ts[i - 1]
                w = (t - t0) / (ts[i] - t0)
                out.append(ch[i - 1] + w * (ch[i] - ch[i - 1]))
        return out[0], out[1], out[2], out[3]

    def controls(self, state: AircraftState) -> Controls:
        return Controls(*self.value_at(state.t_s))


# ------------------------------------------------------------------------------------------
# Virtual pilot: gains
# ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PilotGains:
    """Per-aircraft tuning of :class:`VirtualPilot` (SI units, radians, stick units).

    Stick sensitivities (``roll_stick_per_p``, ``pitch_stick_per_q``) are stick per rad/s
    at ``v_ref``, scaled by ``(v_ref / V) ** speed_exp`` (1 for a mechanical aircraft, 0 for
    a fly-by-wire rate/g command system).
    """

    v_ref: float  # m/s, reference true airspeed of the stick sensitivities
    speed_exp: float  # 1: mechanical controls, 0: rate-command FCS
    bank_limit: float  # rad, global safety bank limit
    hold_bank: float  # rad, bank limit of heading corrections (holds, climbs, speed changes)
    pitch_min: float  # rad
    pitch_max: float  # rad
    # heading -> bank
    k_psi: float  # 1/s, turn-rate command per rad of heading error
    ki_psi: float  # 1/s^2
    # bank -> roll stick
    k_bank: float  # 1/s, roll-rate command per rad of bank error
    p_max: float  # rad/s
    roll_stick_per_p: float  # stick per rad/s at v_ref
    k_p: float  # extra rate-error feedback (dimensionless)
    ki_bank: float  # stick per rad*s of bank error
    roll_rate: float  # stick units per s
    # altitude / vs -> pitch
    k_h: float  # 1/s, vertical-speed command per m of altitude error
    vs_max: float  # m/s, vertical speed limit when holding/capturing an altitude
    vs_accel: float  # m/s^2, rate limit of the vertical-speed command
    vs_track: float  # m/s, the vertical-speed command stays this close to the actual one
    speed_margin: float  # fraction of the target speed: slower (1.5x faster) trades climb (descent) rate
    k_vs: float  # rad of pitch per rad of flight-path error (on top of the direct path)
    offset_tau_s: float  # s, low-pass of the pitch - flight-path offset
    ki_vs: float  # 1/s
    # pitch -> pitch stick
    k_theta: float  # 1/s
    q_max: float  # rad/s
    pitch_stick_per_q: float  # stick per rad/s at v_ref
    k_q: float
    ki_theta: float  # stick per rad*s
    pitch_rate: float  # stick units per s
    # yaw
    k_beta: float  # rudder per rad of sideslip
    ki_beta: float  # rudder per rad*s
    k_r: float  # rudder per rad/s of yaw-rate error (yaw damper)
    rudder_rate: float  # per s
    # speed -> throttle
    k_v: float  # throttle per m/s
    ki_v: float  # throttle per m
    thr_per_vs: float  # throttle per m/s of commanded climb (power feed-forward)
    throttle_rate: float  # per s
    # protection
    v_low: float  # m/s calibrated: below, nose down + full power
    v_high: float  # m/s calibrated: above, nose up + idle
    k_prot: float  # rad of pitch per m/s beyond the limit
    nz_max: float  # g
    nz_min: float  # g
    k_nz: float  # stick per g beyond the comfort range
    # tremor
    tremor_tau_s: float


_C172 = PilotGains(
    v_ref=55.0, speed_exp=1.0, bank_limit=35 * _DEG, hold_bank=25 * _DEG, pitch_min=-10 * _DEG, pitch_max=15 * _DEG,
    k_psi=0.5, ki_psi=0.003,
    k_bank=1.5, p_max=15 * _DEG, roll_stick_per_p=1.0, k_p=1.0, ki_bank=0.1, roll_rate=1.0,
    k_h=0.12, vs_max=3.0, vs_accel=0.5, vs_track=2.0, speed_margin=0.07, k_vs=0.5, offset_tau_s=2.0, ki_vs=0.1,
    k_theta=1.5, q_max=5 * _DEG, pitch_stick_per_q=1.8, k_q=1.0, ki_theta=0.3, pitch_rate=0.5,
    k_beta=2.0, ki_beta=0.5, k_r=0.5, rudder_rate=1.0,
    k_v=0.04, ki_v=0.004, thr_per_vs=0.05, throttle_rate=0.2,
    v_low=33.0, v_high=72.0, k_prot=1.0 * _DEG, nz_max=2.0, nz_min=0.3, k_nz=0.2,
    tremor_tau_s=0.3,
)

_F16 = PilotGains(
    v_ref=200.0, speed_exp=0.0, bank_limit=60 * _DEG, hold_bank=45 * _DEG, pitch_min=-20 * _DEG, pitch_max=25 * _DEG,
    k_psi=0.5, ki_psi=0.003,
    k_bank=1.5, p_max=20 * _DEG, roll_stick_per_p=0.38, k_p=0.5, ki_bank=0.05, roll_rate=0.3,
    k_h=0.2, vs_max=15.0, vs_accel=2.0, vs_track=8.0, speed_margin=0.07, k_vs=0.5, offset_tau_s=2.0, ki_vs=0.1,
    k_theta=1.5, q_max=5 * _DEG, pitch_stick_per_q=2.9, k_q=0.5, ki_theta=0.3, pitch_rate=0.5,
    k_beta=0.0, ki_beta=0.0, k_r=0.0, rudder_rate=1.0,
    k_v=0.01, ki_v=0.001, thr_per_vs=0.005, throttle_rate=0.2,
    v_low=100.0, v_high=400.0, k_prot=0.3 * _DEG, nz_max=4.0, nz_min=-0.5, k_nz=0.05,
    tremor_tau_s=0.3,
)

#: Gain sets by ``Aircraft.name``; unknown aircraft use ``"generic"``.
GAINS: dict[str, PilotGains] = {"c172p": _C172, "c172x": _C172, "f16": _F16, "generic": _C172}


def gains_for(aircraft: str) -> PilotGains:
    """The gain set for an aircraft name (``"generic"`` if it has none of its own)."""
    return GAINS.get(aircraft, GAINS["generic"])


# ------------------------------------------------------------------------------------------
# Maneuver helpers
# ------------------------------------------------------------------------------------------
_FIELD_DEFAULTS: dict[tuple[str, str], float] = {}
for _type, (_req, _opt) in SCHEMA.items():
    for _key, _val in _opt.items():
        if _val is None:
            continue
        _name, _scale, _kind = _KEYS[_key]
        _FIELD_DEFAULTS[(_type, _name)] = _val if _scale is None else float(_val) * _scale
_REQUIRED: dict[str, tuple[str, ...]] = {t: tuple(_KEYS[k][0] for k in req) for t, (req, _o) in SCHEMA.items()}


def _field(m: Maneuver, name: str):
    """A maneuver field, or its schema default when None."""
    v = getattr(m, name)
    if v is None:
        v = _FIELD_DEFAULTS.get((m.type, name))
    return v


def describe_maneuver(m: Maneuver, alt_m: float | None = None) -> str:
    """One-line description of a maneuver (the detail of its ``"maneuver"`` event).

    ``alt_m`` (the altitude when it starts) tells a climb from a descent.
    """
    f = lambda n: _field(m, n)  # noqa: E731
    k = m.type
    if k == "hold":
        parts = []
        if m.alt_m is not None:
            parts.append(f"{m.alt_m:.0f} m")
        if m.heading_rad is not None:
            parts.append(f"heading {math.degrees(m.heading_rad) % 360:03.0f}")
        if m.airspeed_m_s is not None:
            parts.append(f"{m.airspeed_m_s:.1f} m/s")
        what = ", ".join(parts) if parts else "altitude, heading and speed"
        text = f"hold {what} for {f('duration_s'):.0f} s"
    elif k == "wings_level":
        text = f"wings level for {f('duration_s'):.0f} s"
    elif k == "turn":
        d = "" if m.direction == "shortest" else f"{m.direction} "
        text = f"turn {d}to {math.degrees(m.heading_rad) % 360:03.0f} at {math.degrees(f('bank_rad')):.0f} deg bank"
    elif k == "climb":
        verb = "climb/descend" if alt_m is None else ("climb" if m.alt_m >= alt_m else "descend")
        text = f"{verb} to {m.alt_m:.0f} m at {f('rate_m_s'):.1f} m/s"
    elif k == "speed":
        text = f"speed to {m.airspeed_m_s:.1f} m/s"
    elif k == "roll_doublet":
        text = f"roll doublet {math.degrees(f('amplitude_rad')):.0f} deg, {f('period_s'):.0f} s period"
    elif k == "pitch_doublet":
        text = f"pitch doublet {math.degrees(f('amplitude_rad')):.1f} deg, {f('period_s'):.0f} s period"
    elif k == "s_turns":
        text = f"{f('count')} s-turns at {math.degrees(f('bank_rad')):.0f} deg bank, {f('half_period_s'):.0f} s each"
    elif k == "wobble":
        text = (f"wobble {math.degrees(f('roll_amplitude_rad')):.0f} deg roll, "
                f"{math.degrees(f('pitch_amplitude_rad')):.1f} deg pitch, {f('period_s'):.0f} s period "
                f"for {f('duration_s'):.0f} s")
    else:
        text = k
    if m.label:
        text += f" ({m.label})"
    return text


#: Below this true airspeed at reset (a ground start) the virtual pilot holds the trim.
MIN_AIRSPEED_M_S = 15.0
#: Ratio of the wobble's pitch period to its roll period (golden ratio: incommensurate).
WOBBLE_PITCH_RATIO = (1.0 + math.sqrt(5.0)) / 2.0
_NOISE_BLOCK = 3 * 1024


# ------------------------------------------------------------------------------------------
# Virtual pilot
# ------------------------------------------------------------------------------------------
class VirtualPilot(InputSource):
    """A closed-loop pilot flying a maneuver list (see the module docstring).

    Parameters
    ----------
    maneuvers : sequence of Maneuver
        Flown in order (may be empty: then it holds the initial state).
    repeat : bool
        Start the list again when it ends (otherwise hold the last references).
    tremor : float
        Standard deviation of the stick noise, stick units (0 = none).
    rng : numpy.random.Generator, optional
        Noise source (default ``numpy.random.default_rng(0)``); used only with tremor.
    aircraft : str
        ``Aircraft.name``, selects the :data:`GAINS` set.
    gains : PilotGains, optional
        Explicit gains (overrides ``aircraft``).
    """

    name = "virtual-pilot"

    def __init__(
        self,
        maneuvers: Sequence[Maneuver] = (),
        repeat: bool = False,
        tremor: float = 0.0,
        rng: np.random.Generator | None = None,
        aircraft: str = "c172p",
        gains: PilotGains | None = None,
    ):
        super().__init__()
        self.maneuvers = tuple(maneuvers)
        for i, m in enumerate(self.maneuvers):
            if not isinstance(m, Maneuver):
                raise TypeError(f"maneuvers[{i}] is {type(m).__name__}, not a Maneuver")
            if m.type not in SCHEMA:
                raise ValueError(f"maneuvers[{i}]: unknown type {m.type!r}")
            for name in _REQUIRED[m.type]:
                if getattr(m, name) is None:
                    raise ValueError(f"maneuvers[{i}] ({m.type}): {name} is required")
        if not (tremor >= 0.0 and math.isfinite(tremor)):
            raise ValueError(f"tremor must be >= 0, got {tremor!r}")
        self.repeat = bool(repeat) and bool(self.maneuvers)
        self.tremor = float(tremor)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.aircraft = aircraft
        self.gains = gains if gains is not None else gains_for(aircraft)
        self.index = -1  #: index of the maneuver being flown (len(maneuvers) when done)
        self.maneuver: Maneuver | None = None
        self._reset_done = False

    # -- protocol ---------------------------------------------------------------------------
    def reset(self, trim: Controls, state: AircraftState) -> None:
        g = self.gains
        self._t = state.t_s
        self.alt_ref = state.h_m
        self.hdg_ref = state.heading_rad
        self.spd_ref = state.airspeed_m_s
        # stick positions (after rate limiting, before tremor)
        self._roll = trim.roll
        self._pitch = trim.pitch
        self._rudder = trim.rudder
        self._thr = trim.throttle
        # integrators
        self._i_roll = 0.0
        self._i_pitch = 0.0
        self._i_rud = 0.0
        self._i_thr = trim.throttle
        self._i_vs = 0.0
        self._i_psi = 0.0
        x = state.v_n[2] / max(state.airspeed_m_s, 5.0)
        self._off_lp = state.pitch_rad - math.asin(max(-0.99, min(0.99, x)))
        self._theta_c = state.pitch_rad
        self._pitch_mode_prev = False
        self._vs_cmd = state.v_n[2]
        # tremor
        self._n_roll = self._n_pitch = self._n_rud = 0.0
        self._noise: list[float] = []
        self._ni = 0
        self._tremor_dt = -1.0
        self._tremor_a = self._tremor_b = 0.0
        # protection state (hysteresis)
        self._prot_low = False
        self._prot_high = False
        self.index = -1
        self.maneuver = None
        self._reset_done = True
        self._trim = trim
        self._grounded = state.airspeed_m_s < MIN_AIRSPEED_M_S
        if self._grounded:
            self._events.append((state.t_s, "pilot", f"virtual pilot needs an airborne start ({state.airspeed_m_s:.1f} m/s): "
                                                     "holding the trimmed controls"))
            return
        self._advance(state)

    def controls(self, s: AircraftState) -> Controls:
        if not self._reset_done:
            raise RuntimeError("VirtualPilot.controls() called before reset()")
        if self._grounded:
            return self._trim
        g = self.gains
        t = s.t_s
        dt = t - self._t
        if dt < 0.0:
            dt = 0.0
        elif dt > 0.5:
            dt = 0.5
        self._t = t
        V = s.airspeed_m_s
        if V < 5.0:
            V = 5.0
        phi = s.roll_rad
        theta = s.pitch_rad
        h = s.h_m

        # -- maneuver logic: bank/pitch additions and modes --------------------------------
        upd = self._update(s, t)
        n_adv = 0
        while upd is None:  # maneuver finished: next one, same tick
            n_adv += 1
            if n_adv > len(self.maneuvers):  # a repeated list of zero-length maneuvers
                self.repeat = False
                self._events.append((t, "pilot", "repeated maneuver list takes no time: repeat stopped"))
            self._advance(s)
            upd = self._update(s, t)
        bank_add, hdg_hold, pitch_add, pitch_mode = upd
        bank_lim = self._bank_lim

        # -- protection (calibrated airspeed) -------------------------------------------
        cas = s.calibrated_airspeed_m_s
        low = g.v_low - cas  # > 0: below the low-speed limit
        high = cas - g.v_high  # > 0: above the high-speed limit
        if self._prot_low:
            if low < -3.0:
                self._prot_low = False
                self._events.append((t, "protection", f"speed recovered: {cas:.1f} m/s calibrated"))
        elif low > 0.0:
            self._prot_low = True
            self._events.append((t, "protection", f"low speed: {cas:.1f} m/s calibrated, nose down and full power"))
        if self._prot_high:
            if high < -5.0:
                self._prot_high = False
                self._events.append((t, "protection", f"speed back in range: {cas:.1f} m/s calibrated"))
        elif high > 0.0:
            self._prot_high = True
            self._events.append((t, "protection", f"overspeed: {cas:.1f} m/s calibrated, nose up and idle"))
        prot = self._prot_low or self._prot_high
        if self._prot_low:
            bank_lim *= 0.5

        # -- lateral: heading -> bank command --------------------------------------------
        phi_c = bank_add
        if hdg_hold:
            e_psi = _wrap(self.hdg_ref - s.heading_rad)
            rate_c = g.k_psi * e_psi + self._i_psi
            if -0.05 < e_psi < 0.05:
                self._i_psi += g.ki_psi * e_psi * dt
                lim_i = 0.2 * _DEG
                if self._i_psi > lim_i:
                    self._i_psi = lim_i
                elif self._i_psi < -lim_i:
                    self._i_psi = -lim_i
            phi_c += math.atan(V * rate_c / _G)
        if phi_c > bank_lim:
            phi_c = bank_lim
        elif phi_c < -bank_lim:
            phi_c = -bank_lim

        # -- bank -> roll stick -------------------------------------------------------------
        scale = (g.v_ref / V) ** g.speed_exp
        e_phi = phi_c - phi
        p_c = g.k_bank * e_phi
        if p_c > g.p_max:
            p_c = g.p_max
        elif p_c < -g.p_max:
            p_c = -g.p_max
        roll_raw = g.roll_stick_per_p * scale * (p_c + g.k_p * (p_c - s.p)) + self._i_roll
        if -0.1 < e_phi < 0.1 and -0.9 < roll_raw < 0.9:
            self._i_roll += g.ki_bank * e_phi * dt
            if self._i_roll > 0.3:
                self._i_roll = 0.3
            elif self._i_roll < -0.3:
                self._i_roll = -0.3

        # -- speed target, kept inside the protection limits (5 and 8 m/s calibrated) --------
        spd = self.spd_ref
        if cas > 1.0:
            x = V / cas  # true / calibrated airspeed
            if spd < (g.v_low + 5.0) * x:
                spd = (g.v_low + 5.0) * x
            elif spd > (g.v_high - 8.0) * x:
                spd = (g.v_high - 8.0) * x

        # -- vertical: altitude -> vs -> pitch command ------------------------------------
        vs = s.v_n[2]
        # attitude offset of the flight path (angle of attack and sideslip seen in pitch),
        # low-passed: theta_c - theta is a flight-path error below ~0.1 Hz, a pitch
        # attitude error above
        x = vs / V
        off = theta - math.asin(x if -0.99 < x < 0.99 else (0.99 if x > 0 else -0.99))
        self._off_lp += (off - self._off_lp) * (dt / g.offset_tau_s if dt < g.offset_tau_s else 1.0)
        if pitch_mode:
            theta_c = self._theta_hold + pitch_add
            vs_c = vs_base = 0.0
            self._vs_cmd = vs
            self._pitch_mode_prev = True
        else:
            vs_lim = self._vs_lim
            e_h = self.alt_ref - h
            vs_c = g.k_h * e_h
            if e_h > 0.0:  # no faster than a level-off at 0.8 vs_accel can stop
                x = math.sqrt(1.6 * g.vs_accel * e_h)
                if vs_c > x:
                    vs_c = x
            else:
                x = -math.sqrt(-1.6 * g.vs_accel * e_h)
                if vs_c < x:
                    vs_c = x
            if vs_c > vs_lim:
                vs_c = vs_lim
            elif vs_c < -vs_lim:
                vs_c = -vs_lim
            # energy: give up climb (descent) rate when the speed falls (rises) too far
            dv = spd - V
            m = g.speed_margin * spd
            if vs_c > 0.0 and dv > m:
                vs_c *= max(0.0, 1.0 - (dv - m) / m)
            elif vs_c < 0.0 and dv < -1.5 * m:
                vs_c *= max(0.0, 1.0 - (-dv - 1.5 * m) / (1.5 * m))
            d = g.vs_accel * dt  # vertical acceleration limit: smooth pitch-overs
            x = vs_c - self._vs_cmd
            vs_c = self._vs_cmd + (d if x > d else (-d if x < -d else x))
            if pitch_add == 0.0:  # ... that does not run away from what the aircraft achieves
                d = g.vs_track
                if vs_c > vs + d:
                    vs_c = vs + d
                elif vs_c < vs - d:
                    vs_c = vs - d
            self._vs_cmd = vs_c
            vs_base = vs_c
            if pitch_add != 0.0:  # pitch excitation on top of the path: do not fight it
                vs_c += V * math.sin(pitch_add)
            x = vs_c / V
            gamma_c = math.asin(x if -0.9 < x < 0.9 else (0.9 if x > 0 else -0.9))
            base = gamma_c + self._off_lp + g.k_vs * (vs_c - vs) / V
            if self._pitch_mode_prev:  # bumpless transfer from pitch hold
                x = self._theta_c - base
                self._i_vs = 0.15 if x > 0.15 else (-0.15 if x < -0.15 else x)
                self._pitch_mode_prev = False
            theta_c = base + self._i_vs
            if not prot and g.pitch_min < theta_c < g.pitch_max:
                self._i_vs += g.ki_vs * (vs_c - vs) / V * dt
                if self._i_vs > 0.15:
                    self._i_vs = 0.15
                elif self._i_vs < -0.15:
                    self._i_vs = -0.15
        # nose down from 3 m/s above the low limit, nose up from 5 m/s below the high one
        if low > -3.0:
            theta_c -= g.k_prot * (low + 3.0)
        elif high > -5.0:
            theta_c += g.k_prot * (high + 5.0)
        if theta_c > g.pitch_max:
            theta_c = g.pitch_max
        elif theta_c < g.pitch_min:
            theta_c = g.pitch_min
        self._theta_c = theta_c

        # -- pitch -> pitch stick -----------------------------------------------------------
        e_th = theta_c - theta
        q_c = g.k_theta * e_th
        if q_c > g.q_max:
            q_c = g.q_max
        elif q_c < -g.q_max:
            q_c = -g.q_max
        if -1.2 < phi < 1.2:
            q_c += _G / V * math.sin(phi) * math.tan(phi)
        pitch_raw = g.pitch_stick_per_q * scale * (q_c + g.k_q * (q_c - s.q)) + self._i_pitch
        nz = s.nz
        if nz > g.nz_max:
            pitch_raw -= g.k_nz * (nz - g.nz_max)
        elif nz < g.nz_min:
            pitch_raw += g.k_nz * (g.nz_min - nz)
        if -0.05 < e_th < 0.05 and -0.9 < pitch_raw < 0.9:
            self._i_pitch += g.ki_theta * e_th * dt
            if self._i_pitch > 0.5:
                self._i_pitch = 0.5
            elif self._i_pitch < -0.5:
                self._i_pitch = -0.5

        # -- rudder: coordination and yaw damping ---------------------------------------
        beta = s.beta_rad
        r_c = _G * math.sin(phi) * math.cos(theta) / V
        rud_raw = self._i_rud + g.k_beta * beta - g.k_r * (s.r - r_c)
        if -0.9 < rud_raw < 0.9:
            self._i_rud += g.ki_beta * beta * dt
            if self._i_rud > 0.3:
                self._i_rud = 0.3
            elif self._i_rud < -0.3:
                self._i_rud = -0.3

        # -- throttle: airspeed ---------------------------------------------------------
        e_v = spd - V
        p_thr = g.k_v * e_v
        if p_thr > 0.3:
            p_thr = 0.3
        elif p_thr < -0.3:
            p_thr = -0.3
        thr_raw = self._i_thr + p_thr + g.thr_per_vs * vs_base
        if -0.1 * spd < e_v < 0.1 * spd and not (
            (thr_raw >= 1.0 and e_v > 0.0) or (thr_raw <= 0.0 and e_v < 0.0) or prot
        ):
            self._i_thr += g.ki_v * e_v * dt
            if self._i_thr > 1.0:
                self._i_thr = 1.0
            elif self._i_thr < 0.0:
                self._i_thr = 0.0
        if self._prot_low:
            thr_raw = 1.0
        elif self._prot_high:
            thr_raw = 0.0

        # -- rate limits ------------------------------------------------------------------
        d = g.roll_rate * dt
        x = roll_raw - self._roll
        self._roll += d if x > d else (-d if x < -d else x)
        d = g.pitch_rate * dt
        x = pitch_raw - self._pitch
        self._pitch += d if x > d else (-d if x < -d else x)
        d = g.rudder_rate * dt
        x = rud_raw - self._rudder
        self._rudder += d if x > d else (-d if x < -d else x)
        d = g.throttle_rate * dt
        x = thr_raw - self._thr
        self._thr += d if x > d else (-d if x < -d else x)
        # keep the held positions inside the travel
        self._roll = 1.0 if self._roll > 1.0 else (-1.0 if self._roll < -1.0 else self._roll)
        self._pitch = 1.0 if self._pitch > 1.0 else (-1.0 if self._pitch < -1.0 else self._pitch)
        self._rudder = 1.0 if self._rudder > 1.0 else (-1.0 if self._rudder < -1.0 else self._rudder)
        self._thr = 1.0 if self._thr > 1.0 else (0.0 if self._thr < 0.0 else self._thr)

        roll, pitch, rudder = self._roll, self._pitch, self._rudder
        if self.tremor > 0.0 and dt > 0.0:
            i = self._ni
            nb = self._noise
            if i + 3 > len(nb):
                nb = self._noise = self.rng.standard_normal(_NOISE_BLOCK).tolist()
                i = 0
            if dt != self._tremor_dt:
                self._tremor_dt = dt
                self._tremor_a = math.exp(-dt / g.tremor_tau_s)
                self._tremor_b = self.tremor * math.sqrt(1.0 - self._tremor_a ** 2)
            a = self._tremor_a
            b = self._tremor_b
            self._n_roll = a * self._n_roll + b * nb[i]
            self._n_pitch = a * self._n_pitch + b * nb[i + 1]
            self._n_rud = a * self._n_rud + 0.5 * b * nb[i + 2]
            self._ni = i + 3
            roll += self._n_roll
            pitch += self._n_pitch
            rudder += self._n_rud
        return Controls(
            1.0 if roll > 1.0 else (-1.0 if roll < -1.0 else roll),
            1.0 if pitch > 1.0 else (-1.0 if pitch < -1.0 else pitch),
            1.0 if rudder > 1.0 else (-1.0 if rudder < -1.0 else rudder),
            self._thr,
        )

    # -- maneuver sequencing ----------------------------------------------------------------
    @property
    def targets(self) -> dict:
        """The pilot's current references: ``alt_m``, ``heading_rad``, ``airspeed_m_s``."""
        return {"alt_m": self.alt_ref, "heading_rad": self.hdg_ref, "airspeed_m_s": self.spd_ref}

    def _advance(self, s: AircraftState) -> None:
        """Finish the current maneuver and start the next (or the final hold)."""
        m = self.maneuver
        if m is not None and m.type == "wings_level":
            self.alt_ref = s.h_m
            self.hdg_ref = s.heading_rad
        self.index += 1
        n = len(self.maneuvers)
        if self.index >= n and self.repeat:
            self.index = 0
        if self.index >= n:
            self.index = n
            self.maneuver = None
            self._begin_final(s)
            return
        m = self.maneuvers[self.index]
        self.maneuver = m
        self._t0 = s.t_s
        self._bank_lim = min(self.gains.hold_bank, self.gains.bank_limit)
        self._vs_lim = self.gains.vs_max
        self._events.append((s.t_s, "maneuver", describe_maneuver(m, s.h_m)))
        getattr(self, "_begin_" + m.type)(m, s)

    def _begin_final(self, s):
        self._bank_lim = min(self.gains.hold_bank, self.gains.bank_limit)
        self._vs_lim = self.gains.vs_max
        if self.maneuvers:
            self._events.append((s.t_s, "pilot", f"maneuver list complete: holding {self.alt_ref:.0f} m, "
                                                 f"heading {math.degrees(self.hdg_ref) % 360:03.0f}, {self.spd_ref:.1f} m/s"))
        self._update = self._upd_hold_forever

    def _upd_hold_forever(self, s, t):
        return 0.0, True, 0.0, False

    def _limit_bank(self, bank: float) -> float:
        """A maneuver's bank, within the global limit (which then also clips the command)."""
        self._bank_lim = self.gains.bank_limit
        return min(abs(bank), self.gains.bank_limit)

    # hold ------------------------------------------------------------------------------
    def _begin_hold(self, m, s):
        if m.alt_m is not None:
            self.alt_ref = m.alt_m
        if m.heading_rad is not None:
            self.hdg_ref = m.heading_rad % _TWO_PI
        if m.airspeed_m_s is not None:
            self.spd_ref = m.airspeed_m_s
        self._t_end = s.t_s + m.duration_s
        self._update = self._upd_timed_hold

    def _upd_timed_hold(self, s, t):
        if t >= self._t_end:
            return None
        return 0.0, True, 0.0, False

    # wings level ---------------------------------------------------------------------------
    def _begin_wings_level(self, m, s):
        self._theta_hold = self._theta_c
        self._t_end = s.t_s + m.duration_s
        self._update = self._upd_wings_level

    def _upd_wings_level(self, s, t):
        if t >= self._t_end:
            return None
        return 0.0, False, 0.0, True

    # turn ----------------------------------------------------------------------------------
    def _begin_turn(self, m, s):
        target = m.heading_rad % _TWO_PI
        bank = self._limit_bank(_field(m, "bank_rad"))
        err = _wrap(target - s.heading_rad)
        if m.direction == "right":
            remaining = (target - s.heading_rad) % _TWO_PI
        elif m.direction == "left":
            remaining = -((s.heading_rad - target) % _TWO_PI)
        else:
            remaining = err
        if abs(err) < 0.5 * _DEG:  # already there, whatever the direction
            remaining = err
        self.hdg_ref = target
        self._turn_bank = bank
        self._turn_sign = 1.0 if remaining >= 0.0 else -1.0
        self._turn_remaining = remaining  # signed, unwrapped, rad
        self._turn_last_psi = s.heading_rad
        rate = _G * math.tan(bank) / max(s.airspeed_m_s, 5.0)
        self._t_end = s.t_s + 2.0 * abs(remaining) / rate + 60.0  # timeout
        self._update = self._upd_turn

    def _upd_turn(self, s, t):
        psi = s.heading_rad
        self._turn_remaining -= _wrap(psi - self._turn_last_psi)
        self._turn_last_psi = psi
        rem = self._turn_remaining
        if -1.0 * _DEG < rem < 1.0 * _DEG:
            return None
        if t >= self._t_end:
            self._events.append((t, "pilot", f"turn timed out {math.degrees(rem):.0f} deg short"))
            return None
        V = s.airspeed_m_s if s.airspeed_m_s > 5.0 else 5.0
        bank = math.atan(V * self.gains.k_psi * abs(rem) / _G)
        if bank > self._turn_bank:
            bank = self._turn_bank
        return (bank if rem > 0 else -bank), False, 0.0, False

    # climb ---------------------------------------------------------------------------------
    def _begin_climb(self, m, s):
        self.alt_ref = m.alt_m
        rate = _field(m, "rate_m_s")
        self._vs_lim = rate
        self._t_end = s.t_s + 3.0 * abs(m.alt_m - s.h_m) / rate + 120.0  # timeout
        self._update = self._upd_climb

    def _upd_climb(self, s, t):
        if abs(self.alt_ref - s.h_m) < 3.0:
            return None
        if t >= self._t_end:
            self._events.append((t, "pilot", f"climb timed out {self.alt_ref - s.h_m:.0f} m short"))
            return None
        return 0.0, True, 0.0, False

    # speed ---------------------------------------------------------------------------------
    def _begin_speed(self, m, s):
        self.spd_ref = m.airspeed_m_s
        self._t_end = s.t_s + _field(m, "timeout_s")
        self._t_in = None
        self._update = self._upd_speed

    def _upd_speed(self, s, t):
        if abs(s.airspeed_m_s - self.spd_ref) < 1.0:
            if self._t_in is None:
                self._t_in = t
            elif t - self._t_in >= 5.0:
                return None
        else:
            self._t_in = None
        if t >= self._t_end:
            self._events.append((t, "pilot", f"speed change timed out at {s.airspeed_m_s:.1f} m/s"))
            return None
        return 0.0, True, 0.0, False

    # doublets ------------------------------------------------------------------------------
    def _begin_roll_doublet(self, m, s):
        self._amp = self._limit_bank(_field(m, "amplitude_rad"))
        self._period = _field(m, "period_s")
        self._update = self._upd_roll_doublet

    def _upd_roll_doublet(self, s, t):
        x = (t - self._t0) / self._period
        if x < 0.5:
            return self._amp, False, 0.0, False
        if x < 1.0:
            return -self._amp, False, 0.0, False
        if x < 1.5:
            return 0.0, False, 0.0, False
        return None

    def _begin_pitch_doublet(self, m, s):
        self._amp = _field(m, "amplitude_rad")
        self._period = _field(m, "period_s")
        self._theta_hold = self._theta_c
        self._update = self._upd_pitch_doublet

    def _upd_pitch_doublet(self, s, t):
        x = (t - self._t0) / self._period
        if x < 0.5:
            return 0.0, True, self._amp, True
        if x < 1.0:
            return 0.0, True, -self._amp, True
        if x < 1.5:
            return 0.0, True, 0.0, True
        return None

    # s-turns -------------------------------------------------------------------------------
    def _begin_s_turns(self, m, s):
        self._amp = self._limit_bank(_field(m, "bank_rad"))
        self._half = _field(m, "half_period_s")
        self._count = int(_field(m, "count"))
        self._update = self._upd_s_turns

    def _upd_s_turns(self, s, t):
        k = int((t - self._t0) / self._half)
        if k >= self._count:
            return None
        return (self._amp if k % 2 == 0 else -self._amp), False, 0.0, False

    # wobble --------------------------------------------------------------------------------
    def _begin_wobble(self, m, s):
        self._roll_amp = self._limit_bank(_field(m, "roll_amplitude_rad"))
        self._pitch_amp = _field(m, "pitch_amplitude_rad")
        period = _field(m, "period_s")
        self._w_roll = _TWO_PI / period
        self._w_pitch = _TWO_PI / (period * WOBBLE_PITCH_RATIO)
        self._t_end = s.t_s + m.duration_s
        self._update = self._upd_wobble

    def _upd_wobble(self, s, t):
        if t >= self._t_end:
            return None
        x = t - self._t0
        return (self._roll_amp * math.sin(self._w_roll * x), True,
                self._pitch_amp * math.sin(self._w_pitch * x), False)
