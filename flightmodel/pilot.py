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
Cascaded loops, outer to inner, all in plain Python floats (one call costs ~3 µs when hot, ~5-8 µs
inside a flight loop, where the JSBSim steps in between leave the caches cold)::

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
import operator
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

# -- hot-path helpers of VirtualPilot.controls ----------------------------------------------
_PI = math.pi
_I_PSI_LIM = 0.2 * _DEG  # rad/s, limit of the heading integrator
_ONE_DEG = 1.0 * _DEG  # rad, a turn ends this close to its heading
_asin = math.asin
_atan = math.atan
_sin = math.sin
_cos = math.cos
_tan = math.tan
_sqrt = math.sqrt
#: What the pilot reads from an AircraftState, in one C call (by field name, so it does not
#: depend on the field order); :data:`_PILOT_VIEW_ATTRS` for states that are not tuples.
_PILOT_VIEW_FIELDS = ("t_s", "h_m", "v_n", "roll_rad", "pitch_rad", "heading_rad", "p", "q", "r", "nz",
                      "airspeed_m_s", "calibrated_airspeed_m_s", "beta_rad")
_PILOT_VIEW = operator.itemgetter(*(AircraftState._fields.index(n) for n in _PILOT_VIEW_FIELDS))
_PILOT_VIEW_ATTRS = operator.attrgetter(*_PILOT_VIEW_FIELDS)
#: Controls built without the NamedTuple's Python-level ``__new__`` (same object).
_tuple_new = tuple.__new__
_CONTROLS_4 = Controls._fields == ("roll", "pitch", "rudder", "throttle")
_TREMOR_CACHE_MAX = 64  # distinct pilot time steps whose tremor coefficients are kept
#: Maneuver updates ``(bank_add, hdg_hold, pitch_add, pitch_mode)`` of a hold and of wings level.
_HOLD_UPDATE = (0.0, True, 0.0, False)
_WINGS_LEVEL_UPDATE = (0.0, False, 0.0, True)


def _law_constants(g: PilotGains) -> tuple:
    """The gains as :meth:`VirtualPilot.controls` unpacks them, with the constant parts of
    its expressions precomputed (each exactly as the control law evaluates it)."""
    return (
        g.v_low, g.v_high, g.v_low + 5.0, g.v_high - 8.0,
        g.k_psi, g.ki_psi,
        g.v_ref, g.speed_exp, g.k_bank, g.p_max, -g.p_max, g.roll_stick_per_p, g.k_p, g.ki_bank,
        g.offset_tau_s, g.k_h, 1.6 * g.vs_accel, -1.6 * g.vs_accel, g.vs_accel, g.speed_margin, g.vs_track,
        g.k_vs, g.pitch_min, g.pitch_max, g.ki_vs, g.k_prot,
        g.k_theta, g.q_max, -g.q_max, g.pitch_stick_per_q, g.k_q, g.nz_max, g.nz_min, g.k_nz, g.ki_theta,
        g.k_beta, g.k_r, g.ki_beta,
        g.k_v, g.thr_per_vs, g.ki_v,
        g.roll_rate, g.pitch_rate, g.rudder_rate, g.throttle_rate,
    )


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

    # the state controls() reads and writes every tick, in slots (the fastest attributes);
    # everything else lives in the instance dict
    __slots__ = (
        "_gains", "_law", "_tremor", "_live", "_reset_done", "_trim", "_t", "_update", "_static", "_static_until",
        "_bank_lim", "_vs_lim", "alt_ref", "hdg_ref", "spd_ref", "_prot_low", "_prot_high",
        "_i_psi", "_i_roll", "_i_vs", "_i_pitch", "_i_rud", "_i_thr", "_off_lp", "_vs_cmd", "_pitch_mode_prev",
        "_theta_c", "_theta_hold", "_roll", "_pitch", "_rudder", "_thr",
        "_n_roll", "_n_pitch", "_n_rud", "_noise", "_ni", "_ni_max", "_tremor_dt", "_tremor_ab", "_tremor_cache",
    )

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
        self._live = False  # reset done and airborne: controls() flies

    # -- protocol ---------------------------------------------------------------------------
    def reset(self, trim: Controls, state: AircraftState) -> None:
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
        self._ni_max = -3  # the block is used up when self._ni > self._ni_max
        self._tremor_dt = -1.0
        self._tremor_ab = (0.0, 0.0, 0.0)  # a, b, b/2 (see _tremor_coefficients)
        # protection state (hysteresis)
        self._prot_low = False
        self._prot_high = False
        self.index = -1
        self.maneuver = None
        self._static_until = -math.inf
        self._static = _HOLD_UPDATE
        self._reset_done = True
        self._trim = trim
        self._grounded = state.airspeed_m_s < MIN_AIRSPEED_M_S
        self._live = not self._grounded
        if self._grounded:
            self._events.append((state.t_s, "pilot", f"virtual pilot needs an airborne start ({state.airspeed_m_s:.1f} m/s): "
                                                     "holding the trimmed controls"))
            return
        self._advance(state)

    def controls(self, s: AircraftState) -> Controls:
        # The hot path: 25 Hz inside a flight loop that runs ~150x faster than real time. Plain
        # locals, each attribute (slots) read once and written once, the gains unpacked from
        # one tuple, no per-call objects but the result. The arithmetic is exactly that of the
        # control law in the module docstring (same operations in the same order; comparisons
        # and clamps as statements), so the same inputs and seed give bit-identical controls.
        if not self._live:  # before reset(), or a ground start
            if not self._reset_done:
                raise RuntimeError("VirtualPilot.controls() called before reset()")
            return self._trim
        try:
            t, h, v_n, phi, theta, psi, p, q, r, nz, V, cas, beta = _PILOT_VIEW(s)
        except TypeError:  # not a tuple: any object with AircraftState's attributes
            t, h, v_n, phi, theta, psi, p, q, r, nz, V, cas, beta = _PILOT_VIEW_ATTRS(s)
        (v_low, v_high, spd_min_cas, spd_max_cas,
         k_psi, ki_psi,
         v_ref, speed_exp, k_bank, p_max, n_p_max, roll_stick_per_p, k_p, ki_bank,
         offset_tau_s, k_h, vs_acc16, n_vs_acc16, vs_accel, speed_margin, vs_track,
         k_vs, pitch_min, pitch_max, ki_vs, k_prot,
         k_theta, q_max, n_q_max, pitch_stick_per_q, k_q, nz_max, nz_min, k_nz, ki_theta,
         k_beta, k_r, ki_beta,
         k_v, thr_per_vs, ki_v,
         roll_rate, pitch_rate, rudder_rate, throttle_rate) = self._law
        dt = t - self._t
        if dt < 0.0:
            dt = 0.0
        elif dt > 0.5:
            dt = 0.5
        self._t = t
        if V < 5.0:
            V = 5.0

        # -- maneuver logic: bank/pitch additions and modes --------------------------------
        if t < self._static_until:  # a hold: the update would return self._static
            bank_add, hdg_hold, pitch_add, pitch_mode = self._static
        else:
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
        low = v_low - cas  # > 0: below the low-speed limit
        high = cas - v_high  # > 0: above the high-speed limit
        prot_low = self._prot_low
        prot_high = self._prot_high
        if prot_low:
            if low < -3.0:
                prot_low = self._prot_low = False
                self._events.append((t, "protection", f"speed recovered: {cas:.1f} m/s calibrated"))
        elif low > 0.0:
            prot_low = self._prot_low = True
            self._events.append((t, "protection", f"low speed: {cas:.1f} m/s calibrated, nose down and full power"))
        if prot_high:
            if high < -5.0:
                prot_high = self._prot_high = False
                self._events.append((t, "protection", f"speed back in range: {cas:.1f} m/s calibrated"))
        elif high > 0.0:
            prot_high = self._prot_high = True
            self._events.append((t, "protection", f"overspeed: {cas:.1f} m/s calibrated, nose up and idle"))
        if prot_low:
            bank_lim *= 0.5

        # -- lateral: heading -> bank command --------------------------------------------
        phi_c = bank_add
        if hdg_hold:
            e_psi = (self.hdg_ref - psi + _PI) % _TWO_PI - _PI  # wrapped to [-pi, pi)
            i_psi = self._i_psi
            rate_c = k_psi * e_psi + i_psi
            if -0.05 < e_psi and e_psi < 0.05:
                i_psi += ki_psi * e_psi * dt
                if i_psi > _I_PSI_LIM:
                    i_psi = _I_PSI_LIM
                elif i_psi < -_I_PSI_LIM:
                    i_psi = -_I_PSI_LIM
                self._i_psi = i_psi
            phi_c += _atan(V * rate_c / _G)
        if phi_c > bank_lim:
            phi_c = bank_lim
        elif phi_c < -bank_lim:
            phi_c = -bank_lim

        # -- bank -> roll stick -------------------------------------------------------------
        scale = (v_ref / V) ** speed_exp
        e_phi = phi_c - phi
        p_c = k_bank * e_phi
        if p_c > p_max:
            p_c = p_max
        elif p_c < n_p_max:
            p_c = n_p_max
        i_roll = self._i_roll
        roll_raw = roll_stick_per_p * scale * (p_c + k_p * (p_c - p)) + i_roll
        if -0.1 < e_phi and e_phi < 0.1 and -0.9 < roll_raw and roll_raw < 0.9:
            i_roll += ki_bank * e_phi * dt
            if i_roll > 0.3:
                i_roll = 0.3
            elif i_roll < -0.3:
                i_roll = -0.3
            self._i_roll = i_roll

        # -- speed target, kept inside the protection limits (5 and 8 m/s calibrated) --------
        spd = self.spd_ref
        if cas > 1.0:
            x = V / cas  # true / calibrated airspeed
            if spd < spd_min_cas * x:
                spd = spd_min_cas * x
            elif spd > spd_max_cas * x:
                spd = spd_max_cas * x

        # -- vertical: altitude -> vs -> pitch command ------------------------------------
        vs = v_n[2]
        # attitude offset of the flight path (angle of attack and sideslip seen in pitch),
        # low-passed: theta_c - theta is a flight-path error below ~0.1 Hz, a pitch
        # attitude error above
        x = vs / V
        if not (-0.99 < x and x < 0.99):
            x = 0.99 if x > 0 else -0.99
        off_lp = self._off_lp
        off_lp += (theta - _asin(x) - off_lp) * (dt / offset_tau_s if dt < offset_tau_s else 1.0)
        self._off_lp = off_lp
        if pitch_mode:
            theta_c = self._theta_hold + pitch_add
            vs_c = vs_base = 0.0
            self._vs_cmd = vs
            self._pitch_mode_prev = True
        else:
            vs_lim = self._vs_lim
            e_h = self.alt_ref - h
            vs_c = k_h * e_h
            if e_h > 0.0:  # no faster than a level-off at 0.8 vs_accel can stop
                x = _sqrt(vs_acc16 * e_h)
                if vs_c > x:
                    vs_c = x
            else:
                x = -_sqrt(n_vs_acc16 * e_h)
                if vs_c < x:
                    vs_c = x
            if vs_c > vs_lim:
                vs_c = vs_lim
            elif vs_c < -vs_lim:
                vs_c = -vs_lim
            # energy: give up climb (descent) rate when the speed falls (rises) too far
            dv = spd - V
            m = speed_margin * spd
            if vs_c > 0.0:
                if dv > m:
                    vs_c *= max(0.0, 1.0 - (dv - m) / m)
            elif vs_c < 0.0 and dv < -1.5 * m:
                vs_c *= max(0.0, 1.0 - (-dv - 1.5 * m) / (1.5 * m))
            vs_cmd = self._vs_cmd
            d = vs_accel * dt  # vertical acceleration limit: smooth pitch-overs
            x = vs_c - vs_cmd
            if x > d:
                vs_c = vs_cmd + d
            elif x < -d:
                vs_c = vs_cmd + -d
            else:
                vs_c = vs_cmd + x
            if pitch_add == 0.0:  # ... that does not run away from what the aircraft achieves
                if vs_c > vs + vs_track:
                    vs_c = vs + vs_track
                elif vs_c < vs - vs_track:
                    vs_c = vs - vs_track
                self._vs_cmd = vs_base = vs_c
            else:  # pitch excitation on top of the path: do not fight it
                self._vs_cmd = vs_base = vs_c
                vs_c += V * _sin(pitch_add)
            x = vs_c / V
            if not (-0.9 < x and x < 0.9):
                x = 0.9 if x > 0 else -0.9
            base = _asin(x) + off_lp + k_vs * (vs_c - vs) / V
            if self._pitch_mode_prev:  # bumpless transfer from pitch hold
                i_vs = self._theta_c - base
                if i_vs > 0.15:
                    i_vs = 0.15
                elif i_vs < -0.15:
                    i_vs = -0.15
                self._pitch_mode_prev = False
            else:
                i_vs = self._i_vs
            theta_c = base + i_vs
            if pitch_min < theta_c and theta_c < pitch_max and not (prot_low or prot_high):
                i_vs += ki_vs * (vs_c - vs) / V * dt
                if i_vs > 0.15:
                    i_vs = 0.15
                elif i_vs < -0.15:
                    i_vs = -0.15
            self._i_vs = i_vs
        # nose down from 3 m/s above the low limit, nose up from 5 m/s below the high one
        if low > -3.0:
            theta_c -= k_prot * (low + 3.0)
        elif high > -5.0:
            theta_c += k_prot * (high + 5.0)
        if theta_c > pitch_max:
            theta_c = pitch_max
        elif theta_c < pitch_min:
            theta_c = pitch_min
        self._theta_c = theta_c

        # -- pitch -> pitch stick -----------------------------------------------------------
        e_th = theta_c - theta
        q_c = k_theta * e_th
        if q_c > q_max:
            q_c = q_max
        elif q_c < n_q_max:
            q_c = n_q_max
        sin_phi = _sin(phi)
        if -1.2 < phi and phi < 1.2:
            q_c += _G / V * sin_phi * _tan(phi)
        i_pitch = self._i_pitch
        pitch_raw = pitch_stick_per_q * scale * (q_c + k_q * (q_c - q)) + i_pitch
        if nz > nz_max:
            pitch_raw -= k_nz * (nz - nz_max)
        elif nz < nz_min:
            pitch_raw += k_nz * (nz_min - nz)
        if -0.05 < e_th and e_th < 0.05 and -0.9 < pitch_raw and pitch_raw < 0.9:
            i_pitch += ki_theta * e_th * dt
            if i_pitch > 0.5:
                i_pitch = 0.5
            elif i_pitch < -0.5:
                i_pitch = -0.5
            self._i_pitch = i_pitch

        # -- rudder: coordination and yaw damping ---------------------------------------
        i_rud = self._i_rud
        rud_raw = i_rud + k_beta * beta - k_r * (r - _G * sin_phi * _cos(theta) / V)
        if -0.9 < rud_raw and rud_raw < 0.9:
            i_rud += ki_beta * beta * dt
            if i_rud > 0.3:
                i_rud = 0.3
            elif i_rud < -0.3:
                i_rud = -0.3
            self._i_rud = i_rud

        # -- throttle: airspeed ---------------------------------------------------------
        e_v = spd - V
        p_thr = k_v * e_v
        if p_thr > 0.3:
            p_thr = 0.3
        elif p_thr < -0.3:
            p_thr = -0.3
        i_thr = self._i_thr
        thr_raw = i_thr + p_thr + thr_per_vs * vs_base
        if -0.1 * spd < e_v and e_v < 0.1 * spd and not (
            (thr_raw >= 1.0 and e_v > 0.0) or (thr_raw <= 0.0 and e_v < 0.0) or prot_low or prot_high
        ):
            i_thr += ki_v * e_v * dt
            if i_thr > 1.0:
                i_thr = 1.0
            elif i_thr < 0.0:
                i_thr = 0.0
            self._i_thr = i_thr
        if prot_low:
            thr_raw = 1.0
        elif prot_high:
            thr_raw = 0.0

        # -- rate limits, then the held positions kept inside the travel --------------------
        # (x + -d is x - d: the same IEEE operation)
        roll = self._roll
        d = roll_rate * dt
        x = roll_raw - roll
        if x > d:
            roll += d
        elif x < -d:
            roll += -d
        else:
            roll += x
        if roll > 1.0:
            roll = 1.0
        elif roll < -1.0:
            roll = -1.0
        self._roll = roll
        pitch = self._pitch
        d = pitch_rate * dt
        x = pitch_raw - pitch
        if x > d:
            pitch += d
        elif x < -d:
            pitch += -d
        else:
            pitch += x
        if pitch > 1.0:
            pitch = 1.0
        elif pitch < -1.0:
            pitch = -1.0
        self._pitch = pitch
        rudder = self._rudder
        d = rudder_rate * dt
        x = rud_raw - rudder
        if x > d:
            rudder += d
        elif x < -d:
            rudder += -d
        else:
            rudder += x
        if rudder > 1.0:
            rudder = 1.0
        elif rudder < -1.0:
            rudder = -1.0
        self._rudder = rudder
        thr = self._thr
        d = throttle_rate * dt
        x = thr_raw - thr
        if x > d:
            thr += d
        elif x < -d:
            thr += -d
        else:
            thr += x
        if thr > 1.0:
            thr = 1.0
        elif thr < 0.0:
            thr = 0.0
        self._thr = thr

        # -- tremor -------------------------------------------------------------------------
        if self._tremor > 0.0 and dt > 0.0:
            i = self._ni
            if i > self._ni_max:  # block used up (or none yet): the next one
                self._noise = self.rng.standard_normal(_NOISE_BLOCK).tolist()
                self._ni_max = _NOISE_BLOCK - 3
                i = 0
            if dt != self._tremor_dt:
                self._tremor_dt = dt
                ab = self._tremor_cache.get(dt)
                self._tremor_ab = ab if ab is not None else self._tremor_coefficients(dt)
            a, b, half_b = self._tremor_ab
            nb = self._noise
            x = self._n_roll = a * self._n_roll + b * nb[i]
            roll += x
            x = self._n_pitch = a * self._n_pitch + b * nb[i + 1]
            pitch += x
            x = self._n_rud = a * self._n_rud + half_b * nb[i + 2]
            rudder += x
            self._ni = i + 3
            if roll > 1.0:
                roll = 1.0
            elif roll < -1.0:
                roll = -1.0
            if pitch > 1.0:
                pitch = 1.0
            elif pitch < -1.0:
                pitch = -1.0
            if rudder > 1.0:
                rudder = 1.0
            elif rudder < -1.0:
                rudder = -1.0
        if _CONTROLS_4:
            return _tuple_new(Controls, (roll, pitch, rudder, thr))
        return Controls(roll, pitch, rudder, thr)

    def _tremor_coefficients(self, dt: float) -> tuple[float, float, float]:
        """Tremor filter coefficients for time step ``dt``: ``a = exp(-dt/tau)``,
        ``b = tremor * sqrt(1 - a**2)`` and ``b/2``, cached by ``dt`` (the pilot's time step
        takes a few values that differ in the last bits; the cache is emptied when the tremor
        or the gains change)."""
        a = math.exp(-dt / self._gains.tremor_tau_s)
        b = self._tremor * math.sqrt(1.0 - a ** 2)
        cache = self._tremor_cache
        if len(cache) >= _TREMOR_CACHE_MAX:
            cache.clear()
        ab = cache[dt] = (a, b, 0.5 * b)
        return ab

    # gains and tremor: public attributes; setting one rebuilds what controls() precomputes
    @property
    def gains(self) -> PilotGains:
        return self._gains

    @gains.setter
    def gains(self, g: PilotGains) -> None:
        self._gains = g
        self._law = _law_constants(g)
        self._tremor_cache = {}

    @property
    def tremor(self) -> float:
        return self._tremor

    @tremor.setter
    def tremor(self, v: float) -> None:
        self._tremor = v
        self._tremor_cache = {}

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
        self._static_until = -math.inf
        getattr(self, "_begin_" + m.type)(m, s)

    def _begin_final(self, s):
        self._bank_lim = min(self.gains.hold_bank, self.gains.bank_limit)
        self._vs_lim = self.gains.vs_max
        if self.maneuvers:
            self._events.append((s.t_s, "pilot", f"maneuver list complete: holding {self.alt_ref:.0f} m, "
                                                 f"heading {math.degrees(self.hdg_ref) % 360:03.0f}, {self.spd_ref:.1f} m/s"))
        self._update = self._upd_hold_forever
        self._static = _HOLD_UPDATE
        self._static_until = math.inf

    def _upd_hold_forever(self, s, t):
        return _HOLD_UPDATE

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
        self._static = _HOLD_UPDATE
        self._static_until = self._t_end

    def _upd_timed_hold(self, s, t):
        if t >= self._t_end:
            return None
        return _HOLD_UPDATE

    # wings level ---------------------------------------------------------------------------
    def _begin_wings_level(self, m, s):
        self._theta_hold = self._theta_c
        self._t_end = s.t_s + m.duration_s
        self._update = self._upd_wings_level
        self._static = _WINGS_LEVEL_UPDATE
        self._static_until = self._t_end

    def _upd_wings_level(self, s, t):
        if t >= self._t_end:
            return None
        return _WINGS_LEVEL_UPDATE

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

    def _upd_turn(self, s, t):  # every tick of a turn: _wrap inlined, no property lookups
        psi = s.heading_rad
        rem = self._turn_remaining = self._turn_remaining - ((psi - self._turn_last_psi + _PI) % _TWO_PI - _PI)
        self._turn_last_psi = psi
        if -_ONE_DEG < rem and rem < _ONE_DEG:
            return None
        if t >= self._t_end:
            self._events.append((t, "pilot", f"turn timed out {math.degrees(rem):.0f} deg short"))
            return None
        V = s.airspeed_m_s
        if not V > 5.0:
            V = 5.0
        bank = _atan(V * self._gains.k_psi * abs(rem) / _G)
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
