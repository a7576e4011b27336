"""The JSBSim wrapper: the only module of flightnav that imports ``jsbsim``.

SI units and radians on the interface; feet, knots, degrees and JSBSim's NED/FRD frames stay
inside. One :class:`Aircraft` owns one ``FGFDMExec``.

Pilot controls (our convention, :class:`Controls`)
--------------------------------------------------
``roll``     -1..1, positive = stick right = rolls right (right wing down).
``pitch``    -1..1, positive = stick back (pulled) = nose up.
``rudder``   -1..1, positive = right pedal = nose right (yaw right).
``throttle``  0..1, 1 = full power, applied to every engine.

Stick centred (0, 0, 0) means the trimmed control position: after a trim the trimmed
aileron, elevator and rudder deflections are moved into JSBSim's trim channels
(``fcs/roll-trim-cmd-norm``, ``fcs/pitch-trim-cmd-norm``, ``fcs/yaw-trim-cmd-norm``).
JSBSim's own command signs (``fcs/elevator-cmd-norm`` positive = nose down,
``fcs/rudder-cmd-norm`` positive = nose left) are converted here only; the tests observe the
response of the aircraft to each sign.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from flightnav.nav.units import FT, G0, KT  # noqa: F401  (JSBSim feet and knots; G0, load-factor gravity: aircraft.G0)


def _jsbsim():
    """The ``jsbsim`` module, imported at first use (scenario files and replays need this
    module's plain types, not JSBSim: they do not pay its import and memory)."""
    os.environ.setdefault("JSBSIM_DEBUG", "0")  # before jsbsim is imported: keeps its banner quiet
    import jsbsim

    return jsbsim

_TWO_PI = 2.0 * math.pi
_new_tuple = tuple.__new__

#: Properties read at every simulation step, in this order (see :meth:`Aircraft.sample`).
SAMPLE_PROPERTIES = (
    "position/lat-geod-rad",
    "position/long-gc-rad",
    "position/geod-alt-ft",
    "velocities/v-north-fps",
    "velocities/v-east-fps",
    "velocities/v-down-fps",
    "attitude/phi-rad",
    "attitude/theta-rad",
    "attitude/psi-rad",
    "velocities/pi-rad_sec",
    "velocities/qi-rad_sec",
    "velocities/ri-rad_sec",
    "accelerations/Nx",
    "accelerations/Ny",
    "accelerations/Nz",
)
#: Column indices into a raw sample row.
LAT, LON, ALT_FT, VN_FPS, VE_FPS, VD_FPS, PHI, THETA, PSI, P, Q, R, NX, NY, NZ = range(15)

#: Extra properties read at the pilot rate.
STATE_PROPERTIES = (
    "velocities/vt-fps",
    "velocities/vc-kts",
    "aero/alpha-rad",
    "aero/beta-rad",
    "position/h-agl-ft",
)

#: Properties this wrapper writes (checked for existence when the model loads).
CONTROL_PROPERTIES = (
    "fcs/aileron-cmd-norm",
    "fcs/elevator-cmd-norm",
    "fcs/rudder-cmd-norm",
    "fcs/roll-trim-cmd-norm",
    "fcs/pitch-trim-cmd-norm",
    "fcs/yaw-trim-cmd-norm",
    "fcs/left-brake-cmd-norm",
    "fcs/right-brake-cmd-norm",
    "propulsion/set-running",
    "propulsion/fuel_freeze",
    "simulation/integrator/position/rotational",
    "simulation/do_simple_trim",
)
IC_PROPERTIES = (
    "ic/lat-geod-rad",
    "ic/long-gc-rad",
    "ic/h-sl-ft",
    "ic/h-agl-ft",
    "ic/terrain-elevation-ft",
    "ic/psi-true-rad",
    "ic/theta-rad",
    "ic/phi-rad",
    "ic/vt-fps",
)


@dataclass(frozen=True)
class InitialConditions:
    """Initial state of a flight, SI units.

    lat_rad, lon_rad : geodetic latitude / longitude, rad.
    alt_m : height above the WGS-84 ellipsoid, m (ignored when ``on_ground``).
    heading_rad : true heading, clockwise from north, rad.
    airspeed_m_s : true airspeed, m/s (0 when ``on_ground``).
    pitch_rad, roll_rad : initial attitude, rad (a trim overrides pitch).
    on_ground : start parked on the ground (engines idle, brakes on).
    """

    lat_rad: float
    lon_rad: float
    alt_m: float
    heading_rad: float
    airspeed_m_s: float
    pitch_rad: float = 0.0
    roll_rad: float = 0.0
    on_ground: bool = False


class Controls(NamedTuple):
    """Pilot controls in flightnav's sign convention (see the module docstring).

    A NamedTuple, not a dataclass: one is made every pilot tick, and a frozen dataclass costs
    several microseconds to build.
    """

    roll: float = 0.0
    pitch: float = 0.0
    rudder: float = 0.0
    throttle: float = 0.0

    def clipped(self) -> "Controls":
        r, p, y, t = self
        if -1.0 <= r <= 1.0 and -1.0 <= p <= 1.0 and -1.0 <= y <= 1.0 and 0.0 <= t <= 1.0:
            return self
        return Controls(min(1.0, max(-1.0, r)), min(1.0, max(-1.0, p)), min(1.0, max(-1.0, y)), min(1.0, max(0.0, t)))


class AircraftState(NamedTuple):
    """What a pilot sees, SI units: the latest sample plus air data.

    ``v_n`` is ENU velocity over the ground (m/s); ``p, q, r`` body rates (FRD: roll rate
    positive right wing down, pitch rate nose up, yaw rate nose right), rad/s;
    ``nz`` load factor (1 in level flight).
    """

    t_s: float
    lat_rad: float
    lon_rad: float
    h_m: float
    v_n: tuple
    roll_rad: float
    pitch_rad: float
    heading_rad: float
    p: float
    q: float
    r: float
    nz: float
    airspeed_m_s: float
    calibrated_airspeed_m_s: float
    alpha_rad: float
    beta_rad: float
    h_agl_m: float

    @property
    def climb_rate_m_s(self) -> float:
        return self.v_n[2]


#: Factor of safety between the limit load and the ultimate load (FAR/CS 23.303: ultimate =
#: 1.5 x limit). :data:`ENVELOPES` holds ultimate load factors; the limit loads are derived.
ULTIMATE_FACTOR = 1.5

#: ``flightnav fly`` only: a load factor beyond the limit load (but within the ultimate load)
#: ends the flight once it has lasted longer than this continuously, s.
OVER_G_SUSTAIN_S = 2.0


@dataclass(frozen=True)
class Envelope:
    """Limits beyond which a flight ends: calibrated airspeed (m/s), load factor, height (m).

    ``max_nz`` and ``min_nz`` are the ultimate load factors (g); the limit loads are
    ``limit_max_nz = max_nz / ULTIMATE_FACTOR`` and ``limit_min_nz = min_nz / ULTIMATE_FACTOR``.
    """

    max_cas_m_s: float
    max_nz: float
    min_nz: float
    max_h_m: float = 25000.0

    @property
    def limit_max_nz(self) -> float:
        """Positive limit load factor, g (ultimate / :data:`ULTIMATE_FACTOR`)."""
        return self.max_nz / ULTIMATE_FACTOR

    @property
    def limit_min_nz(self) -> float:
        """Negative limit load factor, g (ultimate / :data:`ULTIMATE_FACTOR`)."""
        return self.min_nz / ULTIMATE_FACTOR


#: Out-of-envelope limits by aircraft (about 1.1 x Vne and the ultimate load factors; the
#: C172's +5.7 g is 1.5 x its +3.8 g limit load).
ENVELOPES = {
    "c172p": Envelope(max_cas_m_s=1.1 * 163 * KT, max_nz=5.7, min_nz=-2.8, max_h_m=8000.0),
    "c172x": Envelope(max_cas_m_s=1.1 * 163 * KT, max_nz=5.7, min_nz=-2.8, max_h_m=8000.0),
    "f16": Envelope(max_cas_m_s=1.1 * 800 * KT, max_nz=13.5, min_nz=-4.5, max_h_m=18000.0),
}
DEFAULT_ENVELOPE = Envelope(max_cas_m_s=400.0, max_nz=12.0, min_nz=-6.0)


class LoadFactorWatch:
    """The load-factor rule of a live flight (``flightnav fly``), tick by tick.

    A headless run ends the moment the load factor leaves the ultimate load
    (:meth:`Aircraft.end_reason`). A pilot in the loop gets a warning first: beyond the limit
    load (ultimate / :data:`ULTIMATE_FACTOR`) the flight goes on, an ``over-g`` event
    (``begins``) is recorded and the HUD shows it; back within the limit load, a second
    ``over-g`` event (``ends``, with its duration and peak). The flight ends (``out of
    envelope``) when the load factor leaves the ultimate load, or stays beyond the limit load
    for longer than ``sustain_s`` continuously.

    :meth:`check` is called with every pilot tick's state in place of the load-factor check
    of :meth:`Aircraft.end_reason` (``check_load=False``).
    """

    def __init__(self, envelope: Envelope, sustain_s: float = OVER_G_SUSTAIN_S):
        self.envelope = envelope
        self.sustain_s = float(sustain_s)
        self.nz = 1.0  #: the last load factor checked, g
        self.since_s: float | None = None  #: start of the exceedance going on, s (None: within the limit load)
        self.peak_nz = 0.0  #: the largest |load factor| of the exceedance going on (signed), g
        self.count = 0  #: exceedances so far
        self.t_s = 0.0  #: time of the last tick checked, s

    @property
    def limits(self) -> tuple[float, float]:
        """The limit loads ``(min, max)``, g."""
        return self.envelope.limit_min_nz, self.envelope.limit_max_nz

    @property
    def over(self) -> bool:
        """The load factor is beyond the limit load now."""
        return self.since_s is not None

    @property
    def over_for_s(self) -> float:
        """How long the exceedance going on has lasted, s (0 within the limit load)."""
        return 0.0 if self.since_s is None else self.t_s - self.since_s

    def check(self, s: AircraftState) -> tuple[list[tuple[float, str, str]], tuple[str, str] | None]:
        """The events of this tick (``(time_s, "over-g", detail)``) and why the flight ends, or None."""
        e = self.envelope
        nz, t = s.nz, s.t_s
        self.nz, self.t_s = nz, t
        lo, hi = self.limits
        limit = f"the limit load ({lo:+.2f} to {hi:+.2f} g)"
        ultimate = f"the ultimate load ({e.min_nz:+.2f} to {e.max_nz:+.2f} g)"
        events = []
        if not (e.min_nz <= nz <= e.max_nz):
            return events, ("out of envelope", f"load factor {nz:+.2f} g beyond {ultimate}")
        if lo <= nz <= hi:
            if self.since_s is not None:
                detail = f"ends: back within the limit load after {t - self.since_s:.2f} s, peak {self.peak_nz:+.2f} g"
                events.append((t, "over-g", detail))
                self.since_s = None
            return events, None
        if self.since_s is None:
            self.since_s, self.peak_nz = t, nz
            self.count += 1
            detail = (f"begins: load factor {nz:+.2f} g beyond {limit}; the flight ends after {self.sustain_s:g} s "
                      f"beyond it or at {ultimate}")
            events.append((t, "over-g", detail))
        elif abs(nz) > abs(self.peak_nz):
            self.peak_nz = nz
        if t - self.since_s > self.sustain_s + 1e-9:
            detail = f"load factor beyond {limit} for {t - self.since_s:.2f} s, peak {self.peak_nz:+.2f} g"
            return events, ("out of envelope", detail)
        return events, None


#: Below this height above ground the gear and structure contacts are polled, m.
CONTACT_CHECK_AGL_M = 50.0


class AircraftError(Exception):
    """A problem with the aircraft model or its initial conditions (one-line message)."""


def jsbsim_version() -> str:
    return _jsbsim().__version__


def _root_dir() -> Path:
    return Path(_jsbsim().get_default_root_dir())


def available_aircraft() -> list[str]:
    """Names of JSBSim's stock aircraft (folders ``aircraft/NAME/NAME.xml`` of the wheel)."""
    base = _root_dir() / "aircraft"
    return sorted(p.name for p in base.iterdir() if (p / f"{p.name}.xml").is_file())


@contextlib.contextmanager
def _quiet_fds():
    """Send the C++ library's stdout/stderr to a temporary file for the duration.

    Yields a function returning what was captured (JSBSim prints its banner and its load
    errors there).
    """
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        saved = []
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
            except OSError:
                continue
        for fd, _ in saved:
            os.dup2(tmp.fileno(), fd)

        def captured() -> str:
            tmp.seek(0)
            return tmp.read().decode(errors="replace")

        try:
            yield captured
        finally:
            for fd, old in saved:
                os.dup2(old, fd)
                os.close(old)


class Aircraft:
    """One JSBSim aircraft at a fixed simulation rate.

    Parameters
    ----------
    name : str
        JSBSim stock aircraft (``available_aircraft()``), default ``c172p``.
    sim_rate_hz : int
        Simulation rate, 100 to 1000 Hz.
    """

    def __init__(self, name: str = "c172p", sim_rate_hz: int = 200):
        if not (100 <= sim_rate_hz <= 1000):
            raise AircraftError(f"sim rate {sim_rate_hz} Hz not allowed; use 100 to 1000 Hz")
        if name not in available_aircraft():
            some = ", ".join(a for a in ("c172p", "f16", "c310", "737", "A320") if a in available_aircraft())
            raise AircraftError(f"aircraft {name!r} is not a JSBSim stock aircraft; e.g. {some}")
        self.name = name
        self.sim_rate_hz = int(sim_rate_hz)
        self.dt = 1.0 / self.sim_rate_hz
        self.envelope = ENVELOPES.get(name, DEFAULT_ENVELOPE)
        with _quiet_fds() as captured:
            fdm = _jsbsim().FGFDMExec(str(_root_dir()), None)
            fdm.set_debug_level(0)
            fdm.disable_output()
            ok = fdm.load_model(name)
        if not ok:
            last = [ln for ln in captured().splitlines() if ln.strip()][-1:] or ["unknown error"]
            raise AircraftError(f"JSBSim could not load {name!r}: {last[0].strip()}")
        fdm.set_dt(self.dt)
        self.fdm = fdm
        pm = fdm.get_property_manager()
        self._pm = pm
        missing = [p for p in SAMPLE_PROPERTIES + STATE_PROPERTIES + CONTROL_PROPERTIES + IC_PROPERTIES if not pm.hasNode(p)]
        if missing:
            raise AircraftError(f"aircraft {name!r} lacks JSBSim properties {', '.join(missing)}; choose another aircraft")
        # Attitude integrated by 2nd-order Adams-Bashforth instead of JSBSim's default
        # rectangular Euler: the attitude trajectory then agrees with JSBSim's own inertial
        # rates to 2e-5 rad/s rms instead of 2e-4 in maneuvering flight (bench/imu_consistency.py).
        self._write_checked("simulation/integrator/position/rotational", 3.0)
        self.n_engines = fdm.get_propulsion().get_num_engines()
        self._throttle_props = [f"fcs/throttle-cmd-norm[{i}]" for i in range(self.n_engines)]
        self._mixture_props = [f"fcs/mixture-cmd-norm[{i}]" for i in range(self.n_engines)]
        missing = [p for p in self._throttle_props if not pm.hasNode(p)]
        if missing:
            raise AircraftError(f"aircraft {name!r} lacks {', '.join(missing)}; choose another aircraft")
        self._mixture_props = [p for p in self._mixture_props if pm.hasNode(p)]
        sample_nodes = [pm.get_node(p) for p in SAMPLE_PROPERTIES]
        self._getters = tuple(n.get_double_value for n in sample_nodes)
        from .native_step import native_stepper

        #: The compiled step loop (:mod:`flightmodel.native_step`), or None: then
        #: :meth:`run_steps_into` is not available and :meth:`run_steps` flies.
        self.native = native_stepper(fdm, sample_nodes, _jsbsim())
        self._native_checked = False
        self._state_getters = tuple(pm.get_node(p).get_double_value for p in STATE_PROPERTIES)
        n_gear = fdm.get_ground_reactions().get_num_gear_units()
        self._wow = [pm.get_node(f"gear/unit[{i}]/WOW").get_double_value for i in range(n_gear)
                     if pm.hasNode(f"gear/unit[{i}]/WOW")]
        self._node = {p: pm.get_node(p) for p in CONTROL_PROPERTIES + tuple(self._throttle_props)}
        # bound setters of the pilot's controls (written every pilot tick)
        self._set_ail = self._node["fcs/aileron-cmd-norm"].set_double_value
        self._set_elev = self._node["fcs/elevator-cmd-norm"].set_double_value
        self._set_rud = self._node["fcs/rudder-cmd-norm"].set_double_value
        self._set_thr = tuple(self._node[p].set_double_value for p in self._throttle_props)
        self.steps = 0
        self.on_ground_start = False
        self.trim_controls = Controls()

    # -- property access -------------------------------------------------------------------
    def _write(self, prop: str, value: float) -> None:
        """Write a property that was checked to exist at load time."""
        if not self._pm.hasNode(prop):
            raise AircraftError(f"refusing to write unknown JSBSim property {prop!r}")
        self.fdm[prop] = value

    def _write_checked(self, prop: str, value: float, tol: float = 1e-9) -> None:
        """Write and read back: JSBSim silently ignores writes to some properties."""
        self._write(prop, value)
        got = self.fdm[prop]
        if not math.isclose(got, value, rel_tol=tol, abs_tol=tol):
            raise AircraftError(f"JSBSim ignored the write {prop} = {value} (reads {got})")

    # -- set-up ----------------------------------------------------------------------------
    def initialize(self, ic: InitialConditions, trim: bool = True, freeze_fuel: bool = True) -> Controls:
        """Apply initial conditions, start the engines and trim.

        Latitude and longitude are written before altitude and speed (JSBSim derives the
        ellipsoid height from them). The requested ellipsoidal height is reached in two
        passes, since JSBSim's ``ic/h-sl-ft`` is over its own sea-level radius.

        Returns
        -------
        Controls
            The trimmed controls in our convention (stick centred, trimmed throttle).
        """
        f = self.fdm
        self._write_checked("ic/lat-geod-rad", ic.lat_rad)
        self._write_checked("ic/long-gc-rad", ic.lon_rad)
        self._write_checked("ic/terrain-elevation-ft", 0.0)
        self._write_checked("ic/psi-true-rad", ic.heading_rad % (2 * math.pi))
        if ic.on_ground:
            self._write_checked("ic/vt-fps", 0.0)
            self._write_checked("ic/theta-rad", 0.0)
            self._write_checked("ic/phi-rad", 0.0)
            self._write_checked("ic/h-agl-ft", 0.0)
            with _quiet_fds():
                f.run_ic()
        else:
            target_ft = ic.alt_m / FT
            self._write_checked("ic/h-sl-ft", target_ft)
            self._write_checked("ic/vt-fps", ic.airspeed_m_s / FT, tol=1e-6)
            self._write_checked("ic/theta-rad", ic.pitch_rad)
            self._write_checked("ic/phi-rad", ic.roll_rad)
            with _quiet_fds():
                f.run_ic()
            err_ft = f["position/geod-alt-ft"] - target_ft
            self._write("ic/h-sl-ft", target_ft - err_ft)
            self._write_checked("ic/vt-fps", ic.airspeed_m_s / FT, tol=1e-6)
            with _quiet_fds():
                f.run_ic()
        self.on_ground_start = ic.on_ground
        self._write("propulsion/fuel_freeze", 1.0 if freeze_fuel else 0.0)
        for p in self._mixture_props:
            self._write(p, 1.0)
        if ic.on_ground:
            for p in self._throttle_props:
                self._write(p, 0.0)
            self._write("fcs/left-brake-cmd-norm", 1.0)
            self._write("fcs/right-brake-cmd-norm", 1.0)
        else:
            self._write("propulsion/set-running", -1.0)
        if trim:
            mode = 2 if ic.on_ground else 1
            try:
                with _quiet_fds():
                    self._write("simulation/do_simple_trim", mode)
            except Exception as exc:  # jsbsim.TrimFailureError and friends
                where = "on the ground" if ic.on_ground else f"at {ic.alt_m:.0f} m and {ic.airspeed_m_s:.1f} m/s"
                raise AircraftError(
                    f"JSBSim could not trim {self.name} {where} ({exc}); change the initial speed or altitude, "
                    "or set initial.trim = false"
                ) from None
        # stick centred = trimmed deflections: move them into the trim channels
        ail = f["fcs/aileron-cmd-norm"]
        ele = f["fcs/elevator-cmd-norm"]
        rud = f["fcs/rudder-cmd-norm"]
        self._write("fcs/roll-trim-cmd-norm", f["fcs/roll-trim-cmd-norm"] + ail)
        self._write("fcs/pitch-trim-cmd-norm", f["fcs/pitch-trim-cmd-norm"] + ele)
        self._write("fcs/yaw-trim-cmd-norm", f["fcs/yaw-trim-cmd-norm"] + rud)
        throttle = 0.0 if ic.on_ground else f[self._throttle_props[0]]
        self.trim_controls = Controls(0.0, 0.0, 0.0, throttle)
        self.set_controls(self.trim_controls)
        self.steps = 0
        return self.trim_controls

    # -- the hot path ------------------------------------------------------------------------
    def set_controls(self, c: Controls) -> None:
        """Write pilot controls (our convention, clipped to their ranges)."""
        roll, pitch, rudder, throttle = Controls.clipped(c)
        self._set_ail(roll)
        self._set_elev(-pitch)
        self._set_rud(-rudder)
        for set_thr in self._set_thr:
            set_thr(throttle)

    def step(self) -> tuple:
        """Advance one simulation step; return the raw sample row (``SAMPLE_PROPERTIES``)."""
        self.fdm.run()
        self.steps += 1
        g = self._getters
        return (g[0](), g[1](), g[2](), g[3](), g[4](), g[5](), g[6](), g[7](), g[8](), g[9](), g[10](), g[11](),
                g[12](), g[13](), g[14]())

    def run_steps(self, n: int, append) -> tuple:
        """Advance ``n`` steps with the current controls, passing each raw row to ``append``.

        The hot loop of a flight (about 1 µs per step over JSBSim's own ``run``); returns the
        last row.
        """
        run = self.fdm.run
        g0, g1, g2, g3, g4, g5, g6, g7, g8, g9, g10, g11, g12, g13, g14 = self._getters
        row = None
        for _ in range(n):
            run()
            row = (g0(), g1(), g2(), g3(), g4(), g5(), g6(), g7(), g8(), g9(), g10(), g11(), g12(), g13(), g14())
            append(row)
        self.steps += n
        return row

    def run_steps_into(self, out, i0: int, n: int) -> None:
        """:meth:`run_steps` through the compiled loop of :attr:`native`: the raw rows of
        ``n`` steps into ``out[i0 : i0 + n]`` (a C-contiguous float64 array of
        :data:`SAMPLE_PROPERTIES` rows). The first call checks its last row against the
        binding's reads, and the steps against JSBSim's clock."""
        if self._native_checked:
            self.native.run_into(out, i0, n)
            self.steps += n
            return
        t0 = self.fdm.get_sim_time()
        self.native.run_into(out, i0, n)
        self.steps += n
        if n:
            self._native_checked = True
            self.check_native(out[i0 + n - 1].tolist(), t0, n)

    def check_native(self, last_row, t0_s: float, n: int, controls: tuple | None = None) -> None:
        """After ``n`` compiled steps from JSBSim's time ``t0_s``: their last row against the
        binding's reads, the clock against ``n`` steps, and the control properties against
        ``controls`` (flightnav's convention) if given. Raises :class:`AircraftError`."""
        ok = tuple(last_row) == self.sample() and abs(self.fdm.get_sim_time() - t0_s - n * self.dt) <= 1e-9
        if ok and controls is not None:
            roll, pitch, rudder, throttle = controls
            written = [node.get_double_value() for node in self.control_nodes()]
            ok = written == [roll, -pitch, -rudder] + [throttle] * (len(written) - 3)
        if not ok:
            from .native_step import ENV

            raise AircraftError(f"JSBSim's compiled stepping disagrees with its Python binding; fly with {ENV}=0")

    def air_data_nodes(self) -> list:
        """The property nodes of :data:`STATE_PROPERTIES`, in order (what :meth:`state` reads)."""
        return [self._pm.get_node(p) for p in STATE_PROPERTIES]

    def control_nodes(self) -> list:
        """The property nodes :meth:`set_controls` writes, in its order: aileron, elevator,
        rudder, then each engine's throttle."""
        return [self._node[p] for p in ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/rudder-cmd-norm",
                                        *self._throttle_props)]

    def state_at(self, t_s: float, row, air) -> AircraftState:
        """The pilot's view from a raw row, its time (s) and its air data (``vt`` ft/s, ``vc``
        kt, ``alpha``, ``beta`` rad, ``h_agl`` ft): :meth:`state`'s arithmetic, which the
        compiled flight loop (:mod:`flightmodel.native_flight`) repeats operation for operation."""
        vt, vc, alpha, beta, agl = air
        # tuple.__new__ skips the NamedTuple's Python-level constructor (a pilot tick's cost)
        return _new_tuple(AircraftState, (
            t_s, row[LAT], row[LON], row[ALT_FT] * FT, (row[VE_FPS] * FT, row[VN_FPS] * FT, -row[VD_FPS] * FT),
            row[PHI], row[THETA], row[PSI] % _TWO_PI, row[P], row[Q], row[R], row[NZ],
            vt * FT, vc * KT, alpha, beta, agl * FT,
        ))

    def sample(self) -> tuple:
        """The raw sample row of the current state without stepping."""
        return tuple(g() for g in self._getters)

    @property
    def time_s(self) -> float:
        """Simulation time since :meth:`initialize`, s (exact multiple of the step)."""
        return self.steps * self.dt

    def state(self, row: tuple | None = None) -> AircraftState:
        """Pilot's view of the current state (SI), from ``row`` (the last sample) and air data."""
        if row is None:
            row = self.sample()
        g_vt, g_vc, g_alpha, g_beta, g_agl = self._state_getters
        return self.state_at(self.steps * self.dt, row, (g_vt(), g_vc(), g_alpha(), g_beta(), g_agl()))

    def contacts(self) -> int:
        """Number of contact points (gear or structure) touching the ground."""
        return sum(1 for w in self._wow if w() > 0.5)

    def end_reason(self, s: AircraftState, before: AircraftState | None = None,
                   check_load: bool = True) -> tuple[str, str] | None:
        """Why the flight cannot go on, or None: ``(reason, one-line detail)``.

        ``before`` is the state one pilot tick earlier: a ground impact is described by it
        (speed, sink rate and bank before JSBSim's contact forces changed them).

        Checks, in order: non-finite state (numerical divergence); ground contact of an
        aircraft that started airborne, or below-terrain height (ground impact; JSBSim would
        keep integrating a crashed aircraft at ground level); calibrated airspeed, load
        factor or height beyond :data:`ENVELOPES` (out of envelope). The load factor is
        checked against the ultimate load, at once; ``check_load=False`` leaves it to the
        caller (a live flight's :class:`LoadFactorWatch`).
        """
        if not math.isfinite(s.lat_rad + s.h_m + s.airspeed_m_s + s.roll_rad + s.nz):  # NaN or inf in any
            return "divergence", "JSBSim state is not finite"
        b = before if before is not None else s
        if s.h_agl_m < -1.0:
            return "ground impact", f"below the terrain at {s.h_agl_m:.1f} m AGL, sinking {-b.climb_rate_m_s:.1f} m/s"
        # contact points sit within metres of the CG: poll them only near the ground
        if not self.on_ground_start and s.h_agl_m < CONTACT_CHECK_AGL_M and self.contacts() > 0:
            return (
                "ground impact",
                f"hit the ground at {b.airspeed_m_s:.1f} m/s airspeed, sinking {-b.climb_rate_m_s:.1f} m/s, "
                f"pitch {math.degrees(b.pitch_rad):.0f} deg, bank {math.degrees(b.roll_rad):.0f} deg",
            )
        e = self.envelope
        if s.calibrated_airspeed_m_s > e.max_cas_m_s:
            return "out of envelope", f"overspeed: {s.calibrated_airspeed_m_s:.0f} m/s calibrated, limit {e.max_cas_m_s:.0f} m/s"
        if check_load and not (e.min_nz <= s.nz <= e.max_nz):
            return "out of envelope", f"load factor {s.nz:.1f} g outside {e.min_nz} to {e.max_nz} g"
        if s.h_m > e.max_h_m:
            return "out of envelope", f"height {s.h_m:.0f} m above the {e.max_h_m:.0f} m limit"
        return None
