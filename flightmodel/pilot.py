"""The virtual pilot: a closed-loop pilot flying a list of maneuvers, at the pilot rate.

:class:`VirtualPilot` is an :class:`~flightmodel.input_sources.InputSource` (the call
protocol of the flight loop, and the simpler sources, are in
:mod:`flightmodel.input_sources`). It flies a list of
:class:`~flightmodel.maneuvers.Maneuver` records in closed loop, like a human pilot would:
smooth, rate-limited stick movements through cascaded loops, tuned per aircraft by
:class:`PilotGains` (:data:`GAINS`, :func:`gains_for`).

The virtual pilot
-----------------
Cascaded loops, outer to inner (the code structure and its cost are described below)::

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

Structure and cost
------------------
The per-tick work is compiled with numba: :func:`flightmodel._pilot_law.tick` holds the
per-tick part of the maneuvers (turn progress, doublet phases, end conditions...),
protection, the loops above, the rate limits and the tremor filter. Its state (integrators,
filters, held sticks, references, the current maneuver's parameters), the gains (a float64
copy of :class:`PilotGains`, with constant sub-expressions precomputed), a table of tremor
filter coefficients and a block of noise draws live in one float64 buffer per pilot, in
named slots (the ``S_*``, ``M_*``, ``G_*`` ... constants of :mod:`flightmodel._pilot_law`).
Python keeps what runs rarely: starting maneuvers (``_begin_*``, which write the ``M_*``
slots), events and their texts, drawing noise blocks of ``3 * 1024`` normals from ``rng``
and computing the tremor coefficients of a new time step. When the law needs one of these
it returns before changing anything, with a status bit; :meth:`VirtualPilot.controls` does
it and calls again, in the same tick. Per tick, Python only passes the
:class:`~flightmodel.aircraft.AircraftState` as it is (the compiled function reads the
tuple's fields; a state of another layout, or any object with the same attributes, is
converted first) and builds the :class:`~flightmodel.aircraft.Controls` from the result.

The compiled law does the same IEEE operations in the same order as the pure-Python law it
replaced (calling the same libm functions, no fastmath): the controls and events are
bit-identical to it, and the same maneuvers and seed give the same controls. That law's
controls and events on a set of flights are kept as golden traces,
``tests/data/pilot_golden.npz``, which the compiled law must reproduce exactly (see
``tests/data/make_pilot_golden.py`` for when re-recording them is legitimate). (One
deliberate difference: setting ``tremor`` or ``gains`` takes effect at the next tick; the
pure-Python law kept the tremor filter coefficients of the old values while the time step
stayed the same.) One call of :meth:`VirtualPilot.controls` costs
about 1.1 µs when hot and 1.3 µs inside a flight loop (the previous pure-Python hot path:
3.5 µs and 5 µs; measured by ``bench/pilot_cost.py``): ~0.1 µs of arithmetic, the rest the
call itself (converting the state's 17 fields, returning the controls). The first pilot of
a process compiles the law (~2 s) or loads it from numba's cache (~0.3 s).
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from flightnav.flightmodel import _pilot_law as L
from flightnav.flightmodel.aircraft import AircraftState, Controls
from flightnav.flightmodel.input_sources import InputSource
from flightnav.flightmodel.maneuvers import KEYS, SCHEMA, Maneuver
from flightnav.nav.units import DEG, G0

__all__ = [
    "VirtualPilot",
    "PilotGains",
    "GAINS",
    "gains_for",
    "describe_maneuver",
    "MIN_AIRSPEED_M_S",
    "WOBBLE_PITCH_RATIO",
]

_TWO_PI = 2.0 * math.pi


def _wrap(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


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
    v_ref=55.0, speed_exp=1.0, bank_limit=35 * DEG, hold_bank=25 * DEG, pitch_min=-10 * DEG, pitch_max=15 * DEG,
    k_psi=0.5, ki_psi=0.003,
    k_bank=1.5, p_max=15 * DEG, roll_stick_per_p=1.0, k_p=1.0, ki_bank=0.1, roll_rate=1.0,
    k_h=0.12, vs_max=3.0, vs_accel=0.5, vs_track=2.0, speed_margin=0.07, k_vs=0.5, offset_tau_s=2.0, ki_vs=0.1,
    k_theta=1.5, q_max=5 * DEG, pitch_stick_per_q=1.8, k_q=1.0, ki_theta=0.3, pitch_rate=0.5,
    k_beta=2.0, ki_beta=0.5, k_r=0.5, rudder_rate=1.0,
    k_v=0.04, ki_v=0.004, thr_per_vs=0.05, throttle_rate=0.2,
    v_low=33.0, v_high=72.0, k_prot=1.0 * DEG, nz_max=2.0, nz_min=0.3, k_nz=0.2,
    tremor_tau_s=0.3,
)

_F16 = PilotGains(
    v_ref=200.0, speed_exp=0.0, bank_limit=60 * DEG, hold_bank=45 * DEG, pitch_min=-20 * DEG, pitch_max=25 * DEG,
    k_psi=0.5, ki_psi=0.003,
    k_bank=1.5, p_max=20 * DEG, roll_stick_per_p=0.38, k_p=0.5, ki_bank=0.05, roll_rate=0.3,
    k_h=0.2, vs_max=15.0, vs_accel=2.0, vs_track=8.0, speed_margin=0.07, k_vs=0.5, offset_tau_s=2.0, ki_vs=0.1,
    k_theta=1.5, q_max=5 * DEG, pitch_stick_per_q=2.9, k_q=0.5, ki_theta=0.3, pitch_rate=0.5,
    k_beta=0.0, ki_beta=0.0, k_r=0.0, rudder_rate=1.0,
    k_v=0.01, ki_v=0.001, thr_per_vs=0.005, throttle_rate=0.2,
    v_low=100.0, v_high=400.0, k_prot=0.3 * DEG, nz_max=4.0, nz_min=-0.5, k_nz=0.05,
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
        _name, _scale, _kind = KEYS[_key]
        _FIELD_DEFAULTS[(_type, _name)] = _val if _scale is None else float(_val) * _scale
_REQUIRED: dict[str, tuple[str, ...]] = {t: tuple(KEYS[k][0] for k in req) for t, (req, _o) in SCHEMA.items()}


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

# -- hot-path helpers of VirtualPilot.controls ----------------------------------------------
#: AircraftState, if it has the layout the compiled law reads (then its instances go to it
#: as they are), else None. Only tuples of at least 5 items may be passed to the compiled
#: function (another object would crash it): anything else goes through _state_tuple.
_STATE_AS_IS = AircraftState if AircraftState._fields == L.STATE_FIELDS else None
_STATE_LEN = len(L.STATE_FIELDS)
_STATE_ATTRS = operator.attrgetter(*L.STATE_FIELDS[:4])
_STATE_ATTRS_REST = operator.attrgetter(*L.STATE_FIELDS[5:])


def _state_tuple(s) -> tuple:
    """A state as the compiled law reads it (:data:`flightmodel._pilot_law.STATE_FIELDS`),
    from any object with AircraftState's attributes; fields the law does not read may be
    missing (0.0)."""
    try:
        head, rest = _STATE_ATTRS(s), _STATE_ATTRS_REST(s)
    except AttributeError:
        head = tuple(getattr(s, n, 0.0) for n in L.STATE_FIELDS[:4])
        rest = tuple(getattr(s, n, 0.0) for n in L.STATE_FIELDS[5:])
    v = s.v_n
    return (*head, (v[0], v[1], v[2]), *rest)


#: Controls built without the NamedTuple's Python-level ``__new__`` (same object).
_tuple_new = tuple.__new__
_CONTROLS_4 = Controls._fields == ("roll", "pitch", "rudder", "throttle")
#: Maneuver kinds of the compiled law, by Maneuver.type.
_KIND = {
    "hold": L.KIND_HOLD, "wings_level": L.KIND_WINGS_LEVEL, "turn": L.KIND_TURN, "climb": L.KIND_CLIMB,
    "speed": L.KIND_SPEED, "roll_doublet": L.KIND_ROLL_DOUBLET, "pitch_doublet": L.KIND_PITCH_DOUBLET,
    "s_turns": L.KIND_S_TURNS, "wobble": L.KIND_WOBBLE,
}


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

    Attributes
    ----------
    index : int
        Index of the maneuver being flown (``len(maneuvers)`` when the list is done).
    maneuver : Maneuver or None
        The maneuver being flown (None after the list).
    alt_ref, hdg_ref, spd_ref : float
        The references: altitude (m), heading (rad), true airspeed (m/s); see :attr:`targets`.
    """

    name = "virtual-pilot"

    # what controls() touches every tick, in slots (the fastest attributes); the controller
    # and maneuver state live in the float64 buffer _buf (slots of flightmodel._pilot_law)
    __slots__ = ("_buf", "_gains", "_live", "_noise", "_reset_done", "_tick", "_tremor", "_trim")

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
        self._buf = np.zeros(L.BUF_SIZE)
        self._noise = self._buf[L.NOISE_0:L.NOISE_0 + L.NOISE_BLOCK]  # a view
        self._buf[L.S_NI] = L.NOISE_BLOCK  # used up: the first tick with tremor draws a block
        self._tick = None
        self.repeat = bool(repeat) and bool(self.maneuvers)
        self.tremor = float(tremor)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.aircraft = aircraft
        self.gains = gains if gains is not None else gains_for(aircraft)
        self.index = -1
        self.maneuver: Maneuver | None = None
        self._reset_done = False
        self._live = False  # reset done and airborne: controls() flies

    # -- protocol ---------------------------------------------------------------------------
    def reset(self, trim: Controls, state: AircraftState) -> None:
        x = self._buf
        x[L.S_T] = state.t_s
        x[L.S_ALT_REF] = state.h_m
        x[L.S_HDG_REF] = state.heading_rad
        x[L.S_SPD_REF] = state.airspeed_m_s
        # stick positions (after rate limiting, before tremor)
        x[L.S_ROLL] = trim.roll
        x[L.S_PITCH] = trim.pitch
        x[L.S_RUDDER] = trim.rudder
        x[L.S_THR] = trim.throttle
        # integrators
        x[L.S_I_ROLL] = x[L.S_I_PITCH] = x[L.S_I_RUD] = x[L.S_I_VS] = x[L.S_I_PSI] = 0.0
        x[L.S_I_THR] = trim.throttle
        v = state.v_n[2] / max(state.airspeed_m_s, 5.0)
        x[L.S_OFF_LP] = state.pitch_rad - math.asin(max(-0.99, min(0.99, v)))
        x[L.S_THETA_C] = state.pitch_rad
        x[L.S_PITCH_MODE_PREV] = 0.0
        x[L.S_VS_CMD] = state.v_n[2]
        # tremor: filter states, no noise block, no coefficients yet
        x[L.S_N_ROLL] = x[L.S_N_PITCH] = x[L.S_N_RUD] = 0.0
        x[L.S_NI] = L.NOISE_BLOCK
        self._clear_tremor_coefficients()
        # protection state (hysteresis)
        x[L.S_PROT_LOW] = x[L.S_PROT_HIGH] = 0.0
        self.index = -1
        self.maneuver = None
        self._reset_done = True
        self._trim = trim
        self._grounded = state.airspeed_m_s < MIN_AIRSPEED_M_S
        self._live = not self._grounded
        if self._grounded:
            self._events.append((state.t_s, "pilot", f"virtual pilot needs an airborne start ({state.airspeed_m_s:.1f} m/s): "
                                                     "holding the trimmed controls"))
            return
        if self._tick is None:
            self._tick = L.compiled_tick()
        self._advance(state)

    def controls(self, s: AircraftState) -> Controls:
        # The hot path, 25 Hz inside a flight loop that runs ~150x faster than real time: one
        # call of the compiled law with the state's fields, the Controls built from its
        # result. Python does the rest (_resolve) only when the law asks for it.
        if not self._live:  # before reset(), or a ground start
            if not self._reset_done:
                raise RuntimeError("VirtualPilot.controls() called before reset()")
            return self._trim
        arg = s
        if type(s) is _STATE_AS_IS and len(s) == _STATE_LEN:  # (the compiled call needs a tuple)
            try:
                status, c = self._tick(self._buf, s)
            except TypeError:  # fields that are not numbers: see _state_tuple (nothing changed)
                arg = _state_tuple(s)
                status, c = self._tick(self._buf, arg)
        else:
            arg = _state_tuple(s)
            status, c = self._tick(self._buf, arg)
        if status:
            return self._resolve(status, c, s, arg)
        if _CONTROLS_4:
            return _tuple_new(Controls, c)
        return Controls(*c)

    def flies_compiled(self) -> bool:
        """Whether a compiled flight loop may run this pilot's law itself
        (:mod:`flightmodel.native_flight`): reset, airborne, the law compiled."""
        return self._live and self._tick is not None and _STATE_AS_IS is not None

    def finish_tick(self, status: int, c: tuple, s: AircraftState) -> Controls:
        """What :meth:`controls` does after the compiled law returned ``(status, c)`` for the
        state ``s``: a compiled flight loop's tick that needs Python."""
        if status:
            return self._resolve(status, c, s, s)
        if _CONTROLS_4:
            return _tuple_new(Controls, c)
        return Controls(*c)

    def _resolve(self, status: int, c: tuple, s: AircraftState, arg: tuple) -> Controls:
        """What the compiled law asked for: a noise block, tremor coefficients, the next
        maneuver (then the law runs again on ``arg``, the state ``s`` as it read it), events."""
        x = self._buf
        t = s.t_s
        n_adv = 0
        while status & L.RETRY:
            if status & L.NEED_NOISE:
                self.rng.standard_normal(out=self._noise)
                x[L.S_NI] = 0.0
            elif status & L.NEED_COEF:
                self._add_tremor_coefficients(float(x[L.S_DT]))
            else:  # the maneuver finished: the next one, same tick
                if status & L.TIMED_OUT:
                    self._events.append((t, "pilot", self._timeout_text(s)))
                n_adv += 1
                if n_adv > len(self.maneuvers):  # a repeated list of zero-length maneuvers
                    self.repeat = False
                    self._events.append((t, "pilot", "repeated maneuver list takes no time: repeat stopped"))
                self._advance(s)
            status, c = self._tick(x, arg)
        if status:
            cas = s.calibrated_airspeed_m_s
            if status & L.PROT_LOW_OFF:
                self._events.append((t, "protection", f"speed recovered: {cas:.1f} m/s calibrated"))
            elif status & L.PROT_LOW_ON:
                self._events.append((t, "protection", f"low speed: {cas:.1f} m/s calibrated, nose down and full power"))
            if status & L.PROT_HIGH_OFF:
                self._events.append((t, "protection", f"speed back in range: {cas:.1f} m/s calibrated"))
            elif status & L.PROT_HIGH_ON:
                self._events.append((t, "protection", f"overspeed: {cas:.1f} m/s calibrated, nose up and idle"))
        if _CONTROLS_4:
            return _tuple_new(Controls, c)
        return Controls(*c)

    # -- tremor coefficients ----------------------------------------------------------------
    def _add_tremor_coefficients(self, dt: float) -> None:
        """Add the tremor filter coefficients of time step ``dt``, s, to the law's table:
        ``a = exp(-dt/tau)``, ``b = tremor * sqrt(1 - a**2)`` and ``b/2`` (the table is
        emptied when full, and when the tremor or the gains change)."""
        x = self._buf
        a = math.exp(-dt / self._gains.tremor_tau_s)
        b = self._tremor * math.sqrt(1.0 - a ** 2)
        n = int(x[L.COEF_N])
        if n >= L.COEF_MAX:
            n = 0
        row = L.COEF_0 + 4 * n
        x[row:row + 4] = (dt, a, b, 0.5 * b)
        x[L.COEF_N] = n + 1

    def _clear_tremor_coefficients(self) -> None:
        x = self._buf
        x[L.COEF_N] = 0.0
        x[L.TR_DT] = -1.0  # none in use: the next tick with tremor looks its time step up

    # gains and tremor: public attributes; setting one rebuilds what the law precomputes
    @property
    def gains(self) -> PilotGains:
        """The :class:`PilotGains` in use (setting them takes effect at the next tick)."""
        return self._gains

    @gains.setter
    def gains(self, g: PilotGains) -> None:
        self._gains = g
        self._buf[L.G_FIRST:L.G_END] = L.gains_vector(g)
        self._clear_tremor_coefficients()

    @property
    def tremor(self) -> float:
        """Standard deviation of the stick noise, stick units (setting it takes effect at the
        next tick)."""
        return self._tremor

    @tremor.setter
    def tremor(self, v: float) -> None:
        self._tremor = v
        self._buf[L.S_TREMOR] = v
        self._clear_tremor_coefficients()

    # references, kept in the law's buffer
    @property
    def alt_ref(self) -> float:
        return float(self._buf[L.S_ALT_REF])

    @alt_ref.setter
    def alt_ref(self, v: float) -> None:
        self._buf[L.S_ALT_REF] = v

    @property
    def hdg_ref(self) -> float:
        return float(self._buf[L.S_HDG_REF])

    @hdg_ref.setter
    def hdg_ref(self, v: float) -> None:
        self._buf[L.S_HDG_REF] = v

    @property
    def spd_ref(self) -> float:
        return float(self._buf[L.S_SPD_REF])

    @spd_ref.setter
    def spd_ref(self, v: float) -> None:
        self._buf[L.S_SPD_REF] = v

    # -- maneuver sequencing (Python: runs once per maneuver) --------------------------------
    @property
    def targets(self) -> dict:
        """The pilot's current references: ``alt_m``, ``heading_rad``, ``airspeed_m_s``."""
        return {"alt_m": self.alt_ref, "heading_rad": self.hdg_ref, "airspeed_m_s": self.spd_ref}

    def _timeout_text(self, s: AircraftState) -> str:
        """Detail of the ``"pilot"`` event of a turn, climb or speed change that timed out."""
        kind = int(self._buf[L.M_KIND])
        if kind == L.KIND_TURN:
            return f"turn timed out {math.degrees(self._buf[L.M_TURN_REM]):.0f} deg short"
        if kind == L.KIND_CLIMB:
            return f"climb timed out {self.alt_ref - s.h_m:.0f} m short"
        return f"speed change timed out at {s.airspeed_m_s:.1f} m/s"

    def _advance(self, s: AircraftState) -> None:
        """Finish the current maneuver and start the next (or the final hold)."""
        x = self._buf
        m = self.maneuver
        if m is not None and m.type == "wings_level":
            x[L.S_ALT_REF] = s.h_m
            x[L.S_HDG_REF] = s.heading_rad
        self.index += 1
        n = len(self.maneuvers)
        if self.index >= n and self.repeat:
            self.index = 0
        x[L.S_BANK_LIM] = min(self.gains.hold_bank, self.gains.bank_limit)
        x[L.S_VS_LIM] = self.gains.vs_max
        if self.index >= n:
            self.index = n
            self.maneuver = None
            self._begin_final(s)
            return
        m = self.maneuvers[self.index]
        self.maneuver = m
        x[L.M_T0] = s.t_s
        self._events.append((s.t_s, "maneuver", describe_maneuver(m, s.h_m)))
        getattr(self, "_begin_" + m.type)(m, s)
        x[L.M_KIND] = _KIND[m.type]

    def _begin_final(self, s):
        if self.maneuvers:
            self._events.append((s.t_s, "pilot", f"maneuver list complete: holding {self.alt_ref:.0f} m, "
                                                 f"heading {math.degrees(self.hdg_ref) % 360:03.0f}, {self.spd_ref:.1f} m/s"))
        self._buf[L.M_KIND] = L.KIND_HOLD_FOREVER

    def _limit_bank(self, bank: float) -> float:
        """A maneuver's bank, within the global limit (which then also clips the command)."""
        self._buf[L.S_BANK_LIM] = self.gains.bank_limit
        return min(abs(bank), self.gains.bank_limit)

    def _begin_hold(self, m, s):
        x = self._buf
        if m.alt_m is not None:
            x[L.S_ALT_REF] = m.alt_m
        if m.heading_rad is not None:
            x[L.S_HDG_REF] = m.heading_rad % _TWO_PI
        if m.airspeed_m_s is not None:
            x[L.S_SPD_REF] = m.airspeed_m_s
        x[L.M_T_END] = s.t_s + m.duration_s

    def _begin_wings_level(self, m, s):
        x = self._buf
        x[L.S_THETA_HOLD] = x[L.S_THETA_C]
        x[L.M_T_END] = s.t_s + m.duration_s

    def _begin_turn(self, m, s):
        x = self._buf
        target = m.heading_rad % _TWO_PI
        bank = self._limit_bank(_field(m, "bank_rad"))
        err = _wrap(target - s.heading_rad)
        if m.direction == "right":
            remaining = (target - s.heading_rad) % _TWO_PI
        elif m.direction == "left":
            remaining = -((s.heading_rad - target) % _TWO_PI)
        else:
            remaining = err
        if abs(err) < 0.5 * DEG:  # already there, whatever the direction
            remaining = err
        x[L.S_HDG_REF] = target
        x[L.M_TURN_BANK] = bank
        x[L.M_TURN_REM] = remaining  # signed, unwrapped, rad
        x[L.M_TURN_LAST_PSI] = s.heading_rad
        rate = G0 * math.tan(bank) / max(s.airspeed_m_s, 5.0)
        x[L.M_T_END] = s.t_s + 2.0 * abs(remaining) / rate + 60.0  # timeout

    def _begin_climb(self, m, s):
        x = self._buf
        x[L.S_ALT_REF] = m.alt_m
        rate = _field(m, "rate_m_s")
        x[L.S_VS_LIM] = rate
        x[L.M_T_END] = s.t_s + 3.0 * abs(m.alt_m - s.h_m) / rate + 120.0  # timeout

    def _begin_speed(self, m, s):
        x = self._buf
        x[L.S_SPD_REF] = m.airspeed_m_s
        x[L.M_T_END] = s.t_s + _field(m, "timeout_s")
        x[L.M_T_IN_SET] = 0.0

    def _begin_roll_doublet(self, m, s):
        x = self._buf
        x[L.M_AMP] = self._limit_bank(_field(m, "amplitude_rad"))
        x[L.M_PERIOD] = _field(m, "period_s")

    def _begin_pitch_doublet(self, m, s):
        x = self._buf
        x[L.M_AMP] = _field(m, "amplitude_rad")
        x[L.M_PERIOD] = _field(m, "period_s")
        x[L.S_THETA_HOLD] = x[L.S_THETA_C]

    def _begin_s_turns(self, m, s):
        x = self._buf
        x[L.M_AMP] = self._limit_bank(_field(m, "bank_rad"))
        x[L.M_HALF] = _field(m, "half_period_s")
        x[L.M_COUNT] = int(_field(m, "count"))

    def _begin_wobble(self, m, s):
        x = self._buf
        x[L.M_ROLL_AMP] = self._limit_bank(_field(m, "roll_amplitude_rad"))
        x[L.M_PITCH_AMP] = _field(m, "pitch_amplitude_rad")
        period = _field(m, "period_s")
        x[L.M_W_ROLL] = _TWO_PI / period
        x[L.M_W_PITCH] = _TWO_PI / (period * WOBBLE_PITCH_RATIO)
        x[L.M_T_END] = s.t_s + m.duration_s
