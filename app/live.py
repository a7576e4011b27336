"""Live pilot-in-the-loop flights: ``flightnav fly`` (docs/cli.md).

One :class:`FlySession` owns the window (optional), the pilot input, the Rerun viewer
(optional) and a sequence of flights (``R`` restarts: the current flight is finished and saved,
a new one starts). Each :class:`LiveFlight` is the headless flight of ``flightnav run`` with
more sinks: the same :class:`app.loop.FlightLoop` and aircraft, the same flight file
(:class:`app.run.FlightFileSink` over a :class:`app.flightfile.BackgroundFlightWriter`), plus

* :class:`LiveNav`: the pure SINS and the SINS/BDII filter run on every IMU block as the loop
  releases it (about every 20 ms of flight), built and seeded exactly as a replay builds them
  (``app/replay.py``, ``_run``: the flight's ``/seeds`` streams ``imu``, ``gnss``, ``baro``,
  ``initial_errors``, the scenario's ``[sensors]``, the same models called in the same order).
  Every model is block-independent, so ``flightnav replay FLIGHT --outage ...`` of the saved
  flight reproduces what was seen live, bit for bit (tests/test_live.py checks it). Its
  outputs (the solutions and errors at 1 Hz, every filter epoch) go to a sidecar
  ``FLIGHT.nav.npz`` written when the flight ends (:data:`SIDECAR_FORMAT`);
* :class:`ViewerFeed`: the same data, batched, to :class:`app.viewer.Viewer` (``.rrd`` file
  and/or a spawned Rerun viewer).

Time (:class:`Pacer`): a fixed-step accumulator runs the simulation at its rate against the
wall clock (``time.perf_counter``): each frame (60 per second) runs the steps the clock owes,
at most :data:`MAX_CATCHUP_S` of wall time's worth; what a longer stall owes beyond that is
given up and reported as *lost time* (HUD, a ``stall`` event in the flight file), so a stall
never turns into a spiral. Pause freezes the simulation time; time acceleration 1x, 2x, 4x,
8x multiplies the clock; ``max`` runs as fast as the machine allows (a frame runs steps for
:data:`MAX_FRAME_BUDGET_S` of wall time). Headless without ``--realtime`` is ``max``.

BDII outages toggled live (``G``): the receiver runs on (its random streams do not depend on
outages), the fixes inside the outage are marked invalid exactly as the receiver marks those
of a planned outage (``[start, end)`` in simulation time), the interval goes to the flight
file as two ``outage`` events and to the sidecar, and ``flightnav replay --outage START:END``
re-creates it (the exact command is printed at the end of the flight).

Load factor (:class:`flightmodel.aircraft.LoadFactorWatch`, docs/controls.md): beyond the
aircraft's limit load (ultimate / 1.5) a live flight goes on with a HUD warning and ``over-g``
events; it ends when that lasts more than 2 s or the ultimate load is passed (a headless
``flightnav run`` ends at the ultimate load at once, as before).

Everything that touches the clock, the commands or the window is injectable, so the tests
drive a session frame by frame with a fake clock and synthetic commands.
"""

from __future__ import annotations

import collections
import dataclasses
import io
import json
import math
import os
import signal
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from flightnav.flightmodel.aircraft import Aircraft, AircraftError, LoadFactorWatch
from flightnav.nav import metrics
from flightnav.nav import sensors as S
from flightnav.nav.sins import Sins

from .loop import Block, FlightLoop
from .replay import (  # noqa: F401  (outages_from_events: re-exported, part of this module's API)
    DEFAULT_SENSORS,
    FIGURE_STEP_S,
    FILTER_VERTICAL,
    ReplayError,
    ReplaySettings,
    _Hold,
    _load_specs,
    outages_from_events,
)
from .run import (
    FlightFileSink,
    default_output,
    derive_seeds,
    flight_header,
    make_source,
)

__all__ = [
    "SPEEDS",
    "SPEED_LABELS",
    "FRAME_HZ",
    "MAX_CATCHUP_S",
    "LiveError",
    "FlyOptions",
    "Pacer",
    "LiveNav",
    "ViewerFeed",
    "LiveFlight",
    "FlightResult",
    "FlySession",
    "sidecar_path",
    "display_problem",
    "read_sidecar",
    "parse_speed",
    "replay_command",
    "view_flight",
    "outages_from_events",
]

#: Time-acceleration settings (None: as fast as possible) and their labels (``app.hud.TIME_ACCELS``).
SPEEDS = (1.0, 2.0, 4.0, 8.0, None)
SPEED_LABELS = ("1x", "2x", "4x", "8x", "max")
#: Frames per second of the window (and of the headless paced loop).
FRAME_HZ = 60.0
#: Wall time a frame may catch up after a stall, s; what the clock owes beyond it is lost.
MAX_CATCHUP_S = 0.25
#: At ``max`` speed a frame runs steps for this long (wall), s, before it renders.
MAX_FRAME_BUDGET_S = 0.8 / FRAME_HZ
#: At ``max`` speed a frame runs at most this much simulated time (bounds a frame whatever the clock).
MAX_FRAME_SIM_S = 5.0
#: Simulated time per loop block (the loop releases truth and IMU data this often), s.
BLOCK_S = 0.02
#: Rate of the navigation errors sent to the viewer, Hz (the viewer decimates to 50 Hz anyway).
VIEW_ERROR_HZ = 50.0
#: Simulated time the viewer feed buffers before it calls the viewer, s.
VIEW_BATCH_S = 0.25
#: Python's thread switch interval while flying, s (default 5 ms): bounds how long the viewer's
#: worker thread can keep the flight loop waiting for the GIL.
SWITCH_INTERVAL_S = 0.001
#: Niceness added to the flight file's background writer process (it follows the journal; a
#: lag costs it nothing).
WRITER_NICE = 10
#: Sliding window of the real-time factor shown, wall s.
RTF_WINDOW_S = 1.0
#: A ``stall`` event is written at most this often (wall s); the lost time is summed meanwhile.
STALL_EVENT_INTERVAL_S = 1.0
#: Format of the navigation sidecar.
SIDECAR_FORMAT = "flightnav-live-nav"
SIDECAR_VERSION = 1
#: End reasons that are the user's (or the plan's) choice, not the aircraft's.
_USER_ENDS = ("duration", "quit", "restart", "interrupted", "stopped")


class LiveError(Exception):
    """A live flight cannot start; the message is one line naming the problem and the fix."""


#: Platforms whose SDL shows windows through X11 or Wayland (elsewhere a display is always there).
_X11_PLATFORMS = ("linux", "freebsd", "openbsd", "netbsd", "dragonfly", "sunos")


def display_problem(env=None, platform: str | None = None) -> str | None:
    """Why ``flightnav fly`` cannot show its window here, or None.

    On Linux (and the other X11/Wayland systems) with neither ``DISPLAY`` nor
    ``WAYLAND_DISPLAY`` set, SDL falls back to its offscreen driver: the flight would run
    unseen and get no input. An explicit ``SDL_VIDEODRIVER`` (``dummy``, ``offscreen``,
    ``kmsdrm``...) is the user's choice and is respected.
    """
    env = os.environ if env is None else env
    platform = sys.platform if platform is None else platform
    if not platform.startswith(_X11_PLATFORMS):
        return None
    if env.get("SDL_VIDEODRIVER") or env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"):
        return None
    return ("no display (neither DISPLAY nor WAYLAND_DISPLAY is set): the window would fly unseen with no input; "
            "fly headless with --no-window (e.g. --no-window --input script:FILE), or run it on a desktop session")


def parse_speed(text: str) -> int:
    """Index into :data:`SPEEDS` of ``"1"``, ``"2x"``, ``"max"``...; ValueError otherwise."""
    t = str(text).strip().lower()
    if t in ("max", "inf", "fast"):
        return len(SPEEDS) - 1
    t = t[:-1] if t.endswith("x") else t
    try:
        v = float(t)
    except ValueError:
        v = float("nan")
    for i, s in enumerate(SPEEDS):
        if s is not None and v == s:
            return i
    raise ValueError(f"speed {text!r} not allowed; allowed: {', '.join(SPEED_LABELS)}")


def sidecar_path(flight_path) -> Path:
    """The navigation sidecar of a flight file: ``NAME.nav.npz`` beside ``NAME.h5``."""
    p = Path(flight_path)
    return p.with_name(p.stem + ".nav.npz")


def read_sidecar(path) -> dict:
    """A sidecar's arrays (``settings`` decoded from JSON to a dict)."""
    with np.load(path, allow_pickle=False) as z:
        out = {k: z[k] for k in z.files}
    out["settings"] = json.loads(str(out["settings"]))
    return out


def replay_command(flight_path, outages) -> str:
    """The ``flightnav replay`` command that reproduces a live flight's navigation."""
    parts = ["flightnav", "replay", str(flight_path)]
    for a, b in outages:
        parts += ["--outage", f"{float(a)!r}:{float(b)!r}"]
    return " ".join(parts)


def _in_intervals(t: np.ndarray, intervals) -> np.ndarray:
    """``start <= t < end`` for any interval (the receiver's own outage test)."""
    out = np.zeros(t.shape, dtype=bool)
    for a, b in intervals:
        out |= (t >= a) & (t < b)
    return out


def _mask_fixes(fx: S.GnssFixes, intervals) -> S.GnssFixes:
    """The fixes with those inside ``intervals`` made outage epochs, as the receiver makes them."""
    inside = _in_intervals(fx.t, intervals)
    if not inside.any():
        return fx
    valid = fx.valid & ~inside
    nan = np.where(valid, 1.0, np.nan)
    return dataclasses.replace(fx, valid=valid, lat=fx.lat * nan, lon=fx.lon * nan, h=fx.h * nan,
                               v_n=fx.v_n * nan[:, None])


# --------------------------------------------------------------------------------------------
# Time
# --------------------------------------------------------------------------------------------


class Pacer:
    """Fixed-step accumulator: how many simulation steps the wall clock owes, frame by frame.

    Parameters
    ----------
    dt : float
        Simulation step, s.
    speed : float
        Simulated seconds per wall second (1, 2, 4, 8).
    max_catchup_s : float
        Wall time one frame may make up; beyond it the owed time is lost (no spiral).
    """

    def __init__(self, dt: float, speed: float = 1.0, max_catchup_s: float = MAX_CATCHUP_S):
        self.dt = float(dt)
        self.speed = float(speed)
        self.max_catchup_s = float(max_catchup_s)
        self.owed_s = 0.0  # simulated time owed to the clock, s
        self.lost_s = 0.0  # simulated time given up after stalls, s
        self.last: float | None = None

    def reset(self, now: float) -> None:
        """Start counting from ``now`` with nothing owed (start, resume, back from ``max``)."""
        self.last = float(now)
        self.owed_s = 0.0

    def due(self, now: float) -> tuple[int, float]:
        """Steps to run now and the simulated time lost in this frame (s)."""
        if self.last is None:
            self.reset(now)
        elapsed = max(0.0, float(now) - self.last)
        self.last = float(now)
        self.owed_s += elapsed * self.speed
        n = int(math.floor(self.owed_s / self.dt + 1e-9))
        cap = max(1, int(math.ceil(self.max_catchup_s * self.speed / self.dt - 1e-9)))
        lost = 0.0
        if n > cap:
            lost = (n - cap) * self.dt
            n = cap
        self.owed_s = max(0.0, self.owed_s - n * self.dt - lost)
        self.lost_s += lost
        return n, lost

    def lag(self, now: float) -> float:
        """Simulated time behind the clock at ``now`` (s), after the steps of this frame ran."""
        if self.last is None:
            return 0.0
        return self.owed_s + max(0.0, float(now) - self.last) * self.speed


# --------------------------------------------------------------------------------------------
# Navigation
# --------------------------------------------------------------------------------------------


@dataclass
class NavBlock:
    """What :class:`LiveNav` hands its listener per loop block (arrays; None when absent).

    ``truth``: the block's new truth rows (``time_s, lat_rad, lon_rad, h_m, q_nb``...);
    ``pilot``: the block's controls; ``sins_t, sins_pos`` and ``kf_t, kf_pos``: every SINS
    update of the pure SINS and of the SINS/BDII; ``sins_sel``, ``kf_sel``: their solutions
    and the truth at :data:`VIEW_ERROR_HZ` (:class:`_Sel`, errors computed per batch); ``epochs``: the
    filter's epochs (``nav.integration.FilterEpochs``) with ``gyro_true, acc_true`` the true
    sensor errors there; ``fixes``: the BDII fixes (``nav.sensors.GnssFixes``).
    """

    truth: dict | None = None
    pilot: dict | None = None
    sins_t: np.ndarray | None = None
    sins_pos: np.ndarray | None = None
    kf_t: np.ndarray | None = None
    kf_pos: np.ndarray | None = None
    sins_sel: "_Sel | None" = None
    kf_sel: "_Sel | None" = None
    epochs: object | None = None
    gyro_true: np.ndarray | None = None
    acc_true: np.ndarray | None = None
    fixes: S.GnssFixes | None = None


class _Sel:
    """Solutions at some SINS updates and the truth there (errors are computed by the viewer feed)."""

    __slots__ = ("t", "pos", "vel", "quat", "pos_t", "vel_t", "quat_t")

    def __init__(self, tr: dict, rows: np.ndarray, pos, vel, quat):
        self.t = tr["time_s"][rows]
        self.pos, self.vel, self.quat = pos, vel, quat
        self.pos_t = np.column_stack([tr["lat_rad"][rows], tr["lon_rad"][rows], tr["h_m"][rows]])
        self.vel_t, self.quat_t = tr["v_n"][rows], tr["q_nb"][rows]

    @staticmethod
    def errors(items: list) -> tuple[np.ndarray, dict]:
        """Times and ``{d_enu_m, dv_enu_m_s, phi_rad}`` of the concatenated items."""
        c = (lambda k: np.concatenate([getattr(i, k) for i in items]) if len(items) > 1 else getattr(items[0], k))
        d, _, _ = metrics.position_error(c("pos"), c("pos_t"))
        dv, _ = metrics.velocity_error(c("vel"), c("vel_t"))
        return c("t"), {"d_enu_m": d, "dv_enu_m_s": dv, "phi_rad": metrics.attitude_error_phi(c("quat"), c("quat_t"))}


_TRUTH_KEYS = ("time_s", "lat_rad", "lon_rad", "h_m", "v_n", "q_nb")
_EPOCH_KEYS = ("t", "pair", "pos", "v_n", "q_nb", "sigma", "fix", "accepted", "innovation", "innovation_sigma", "nis",
               "gyro_b", "acc_b")


class LiveNav:
    """The pure SINS and the SINS/BDII filter on the loop's blocks, as a replay runs them.

    A loop sink (:class:`app.loop.Sink`). Built like ``app.replay._run`` with
    :class:`app.replay.ReplaySettings` defaults (two-sample attitude, baro-damped pure SINS
    with a 100 s loop, the filter's SINS vertical channel free, Markov sensor states, closed
    loop) from the sensors ``choice`` and the flight's stream ``seeds``; every call is the
    replay's, in the replay's order, on the same rows.

    Parameters
    ----------
    sensors : dict
        ``imu``, ``gnss``, ``baro``, ``initial_errors``: preset names or files (the scenario's
        ``[sensors]``); ``gnss``/``baro`` may be ``"off"``.
    seeds : dict
        The flight's stream seeds (:func:`app.run.derive_seeds`).
    imu_rate_hz : float
    listener : callable, optional
        Called with a :class:`NavBlock` per block (the viewer feed).
    sidecar : path, optional
        Where :meth:`on_end` writes the outputs (:func:`sidecar_path`).
    """

    def __init__(self, sensors: dict, seeds: dict, imu_rate_hz: float, *, listener: Callable | None = None,
                 sidecar=None):
        self.choice = dict(DEFAULT_SENSORS)
        self.choice.update({k: v for k, v in sensors.items() if k in DEFAULT_SENSORS})
        if self.choice["imu"] == "off":
            raise LiveError("[sensors] imu = 'off': the live navigation needs an IMU; name a preset or a file")
        try:
            self.imu_spec, self.gnss_spec, self.baro_spec, self.init_spec = _load_specs(self.choice)
        except ReplayError as exc:
            raise LiveError(str(exc)) from None
        self.settings = ReplaySettings()
        if self.baro_spec is None:  # no altimeter: the replay needs --vertical free for this
            self.settings.vertical = "free"
        self.seeds = {k: int(v) for k, v in seeds.items()}
        self.imu_hz = float(imu_rate_hz)
        self.ts = 1.0 / self.imu_hz
        self.dec = max(1, int(round(FIGURE_STEP_S / (2 * self.ts))))  # pairs between 1 Hz records (the replay's)
        self.vdec = max(1, int(round(1.0 / (VIEW_ERROR_HZ * 2 * self.ts))))
        self.listener = listener
        self.sidecar = None if sidecar is None else Path(sidecar)
        self.started = False
        self.outages: list[tuple[float, float]] = []  # live outages, closed
        self.outage_start: float | None = None
        self._pending: list[dict] = []
        self._last_row: dict | None = None
        self._row0 = 0  # global truth row of the block's first row
        self._pairs = 0
        self._prev_err = None
        self.cpu_s = 0.0
        self.blocks = 0
        self._rec: dict[str, list] = collections.defaultdict(list)
        self.sins = self.kf = self.imu_err = self.baro = self.gnss = self.hold = None
        self._hud_sins = self._hud_kf = None  # (pos (3,), true pos (3,)) of the last update
        self.written: Path | None = None

    # -- state for the HUD ---------------------------------------------------------------------
    @property
    def filter_on(self) -> bool:
        return self.gnss_spec is not None

    @property
    def outage_on(self) -> bool:
        return self.outage_start is not None

    def bdii_state(self, t_s: float) -> str:
        """``"off"`` (no receiver), ``"outage"`` (live or planned) or ``"tracking"``."""
        if self.gnss_spec is None:
            return "off"
        planned = any(a <= t_s < b for a, b in self.gnss_spec.outages_s)
        return "outage" if (self.outage_on or planned) else "tracking"

    @staticmethod
    def _horizontal(pair) -> float | None:
        if pair is None:
            return None
        pos, true = pair
        d, _, _ = metrics.position_error(pos[None, :], true[None, :])
        return float(math.hypot(d[0, 0], d[0, 1]))

    @property
    def sins_error_m(self) -> float | None:
        """Horizontal error of the pure SINS at its last update, m (None before the first)."""
        return self._horizontal(self._hud_sins)

    @property
    def sins_bdii_error_m(self) -> float | None:
        """Horizontal error of SINS/BDII at its last update, m."""
        return self._horizontal(self._hud_kf)

    @property
    def n_updates(self) -> int:
        return self.kf.n_updates if self.kf is not None else 0

    # -- outages ---------------------------------------------------------------------------------
    def set_outage(self, on: bool, t_s: float) -> bool:
        """Start or end a live BDII outage at simulation time ``t_s``; False if nothing changed."""
        if self.gnss_spec is None or bool(on) == self.outage_on:
            return False
        if on:
            self.outage_start = float(t_s)
        else:
            a = self.outage_start
            self.outage_start = None
            if t_s > a:
                self.outages.append((a, float(t_s)))
        return True

    def replay_outages(self) -> list[tuple[float, float]]:
        """``--outage`` intervals that make a replay see the fixes this flight saw."""
        planned = [tuple(map(float, o)) for o in (self.gnss_spec.outages_s if self.gnss_spec is not None else ())]
        if not self.outages:
            return []  # the replay's receiver applies the planned ones itself
        return sorted(planned + list(self.outages))

    def _live_intervals(self) -> list:
        iv = list(self.outages)
        if self.outage_start is not None:
            iv.append((self.outage_start, math.inf))
        return iv

    # -- the replay's construction and block step -----------------------------------------------
    def _start(self, tr: dict) -> None:
        from flightnav.nav.integration import SinsBdii

        st = self.settings
        seeds = self.seeds
        lat0, lon0, h0 = (float(tr[k][0]) for k in ("lat_rad", "lon_rad", "h_m"))
        v0, q0 = tr["v_n"][0], tr["q_nb"][0]
        init = S.draw_initial_errors(self.init_spec, seeds["initial_errors"]).apply(lat0, lon0, h0, v0, q0)
        self.sins = Sins(init.lat, init.lon, init.h, init.v_n, init.q_nb, self.ts, algorithm=st.attitude,
                         vertical=st.vertical, baro_tau_s=st.baro_tau_s)
        if self.gnss_spec is not None:
            self.kf = SinsBdii(init.lat, init.lon, init.h, init.v_n, init.q_nb, self.ts, self.imu_spec, self.init_spec,
                               t0=0.0, sensor_model=st.sensor_model, feedback=st.feedback, vertical=FILTER_VERTICAL,
                               baro_tau_s=st.baro_tau_s, algorithm=st.attitude, keep_covariance=False)
        self.imu_err = S.ImuErrors(self.imu_spec, self.ts, seeds["imu"])
        self.baro = S.BaroAltimeter(self.baro_spec, seeds["baro"]) if self.baro_spec is not None else None
        self.gnss = S.GnssReceiver(self.gnss_spec, seeds["gnss"]) if self.gnss_spec is not None else None
        self.hold = _Hold(init.h)
        self.start_state = init
        self.started = True

    def warm_up(self) -> None:
        """Load the filter's compiled covariance propagation now, on a copy (no effect on the
        flight): its first call otherwise costs ~30 ms at the first propagation epoch (1 s)."""
        if self.kf is None or self.kf._acc[0] < 1:
            return
        import copy

        try:
            k2 = copy.copy(self.kf)  # shares the SINS (not touched by _propagate), copies what it changes
            k2._acc = self.kf._acc.copy()
            k2.kf = copy.deepcopy(self.kf.kf)
            with np.errstate(all="ignore"):
                k2._propagate(k2._cov_pair + 1)
        except Exception:  # a warm-up only
            pass

    def on_block(self, block: Block) -> None:
        c0 = time.thread_time()  # this thread's: the viewer's worker thread runs beside it
        try:
            self._block(block)
        finally:
            self.cpu_s += time.thread_time() - c0

    def _block(self, block: Block) -> None:
        if block.truth is not None:
            self._pending.append(block.truth)
        nb = NavBlock(truth=block.truth, pilot=block.pilot) if self.listener is not None else None
        if block.imu is not None:
            self._step(block.imu, nb)
        if nb is not None:
            c0 = time.thread_time()
            self.listener(nb)
            self.cpu_s -= time.thread_time() - c0  # the listener's own time is not the navigation's

    def _step(self, imu: dict, nb: NavBlock | None) -> None:
        pend = self._pending
        self._pending = []
        if len(pend) == 1:
            new = {k: pend[0][k] for k in _TRUTH_KEYS}
        else:
            new = {k: np.concatenate([p[k] for p in pend]) for k in _TRUTH_KEYS}
        if self._last_row is None:
            tr, first = new, 0
            self._start(tr)
        else:
            tr = {k: np.concatenate([self._last_row[k], new[k]]) for k in _TRUTH_KEYS}
            first = 1
        dth, dv = imu["dtheta_b"], imu["dv_b"]
        n = dth.shape[0]
        if tr["time_s"].shape[0] != n + 1:
            raise RuntimeError(f"live navigation: {n} increments for {tr['time_s'].shape[0]} truth rows (expected n + 1)")
        i0 = self._row0
        st = self.settings
        # -- exactly app.replay._run, per block --------------------------------------------------
        dth_m, dv_m, terr = self.imu_err.apply(dth, dv)
        if self._prev_err is None:
            self._prev_err = (terr.gyro[:1], terr.acc[:1])
        t_end = tr["time_s"][1:]
        if st.vertical == "baro":
            b = self.baro.process(tr["time_s"][first:], tr["h_m"][first:])
            h_ref = self.hold.at(b.t, b.h, t_end)
        else:
            h_ref = None
        fx = None
        if self.gnss is not None:
            fx = self.gnss.process(tr["time_s"][first:], tr["lat_rad"][first:], tr["lon_rad"][first:], tr["h_m"][first:],
                                   tr["v_n"][first:])
            live = self._live_intervals()
            if live and len(fx):
                fx = _mask_fixes(fx, live)
        pos, vel, quat = self.sins.run(dth_m, dv_m, h_ref, None)
        p0 = self._pairs
        m = pos.shape[0]
        ends = np.arange(2, n + 1, 2)  # block rows at the pair ends
        out = self.kf.run(dth_m, dv_m, fx) if self.kf is not None else None
        # -- records ---------------------------------------------------------------------------------
        rec = self._rec
        pairs = p0 + 1 + np.arange(m)
        if m:
            last = ends[-1]
            self._hud_sins = (pos[-1].copy(), np.array([tr["lat_rad"][last], tr["lon_rad"][last], tr["h_m"][last]]))
        pick = np.nonzero(pairs % self.dec == 0)[0]
        if pick.size:
            e = ends[pick]
            err = metrics.nav_error(pos[pick], vel[pick], quat[pick], np.column_stack([tr["lat_rad"][e], tr["lon_rad"][e], tr["h_m"][e]]),
                                    tr["v_n"][e], tr["q_nb"][e])
            for k, v in (("t", tr["time_s"][e]), ("pair", pairs[pick]), ("pos", pos[pick]), ("v_n", vel[pick]),
                         ("q_nb", quat[pick]), ("d_enu_m", err.d_enu_m), ("dv_enu_m_s", err.dv_enu_m_s),
                         ("phi_rad", err.phi_rad)):
                rec["sins_" + k].append(v)
        if nb is not None and m:
            nb.sins_t, nb.sins_pos = tr["time_s"][ends], pos
            vp = np.nonzero(pairs % self.vdec == 0)[0]
            if vp.size:
                nb.sins_sel = _Sel(tr, ends[vp], pos[vp], vel[vp], quat[vp])
        if out is not None:
            pr = out.pairs
            if len(pr):
                rows = 2 * pr.pair - i0
                r = rows[-1]
                self._hud_kf = (pr.pos[-1].copy(), np.array([tr["lat_rad"][r], tr["lon_rad"][r], tr["h_m"][r]]))
                pk = np.nonzero(pr.pair % self.dec == 0)[0]
                if pk.size:
                    rk = rows[pk]
                    err = metrics.nav_error(pr.pos[pk], pr.v_n[pk], pr.q_nb[pk],
                                            np.column_stack([tr["lat_rad"][rk], tr["lon_rad"][rk], tr["h_m"][rk]]),
                                            tr["v_n"][rk], tr["q_nb"][rk])
                    for k, v in (("t", pr.t[pk]), ("pair", pr.pair[pk]), ("pos", pr.pos[pk]), ("v_n", pr.v_n[pk]),
                                 ("q_nb", pr.q_nb[pk]), ("d_enu_m", err.d_enu_m), ("dv_enu_m_s", err.dv_enu_m_s),
                                 ("phi_rad", err.phi_rad)):
                        rec["kf_" + k].append(v)
                if nb is not None:
                    nb.kf_t, nb.kf_pos = tr["time_s"][rows], pr.pos
                    vp = np.nonzero(pr.pair % self.vdec == 0)[0]
                    if vp.size:
                        nb.kf_sel = _Sel(tr, rows[vp], pr.pos[vp], pr.v_n[vp], pr.q_nb[vp])
            ep = out.epochs
            if len(ep):
                r = 2 * ep.pair - i0
                if np.any(r < 0) or np.any(r > n):
                    raise RuntimeError(f"filter epoch outside its block: rows {r[(r < 0) | (r > n)][:5]}, i0 {i0}")
                g_all = np.vstack([self._prev_err[0], terr.gyro])
                a_all = np.vstack([self._prev_err[1], terr.acc])
                gt, at_ = g_all[r], a_all[r]
                for k in _EPOCH_KEYS:
                    rec["ep_" + k].append(getattr(ep, k))
                rec["ep_gyro_true"].append(gt)
                rec["ep_acc_true"].append(at_)
                if nb is not None:
                    nb.epochs, nb.gyro_true, nb.acc_true = ep, gt, at_
        if fx is not None and len(fx):
            for k, v in (("t", fx.t), ("lat", fx.lat), ("lon", fx.lon), ("h", fx.h), ("valid", fx.valid)):
                rec["fix_" + k].append(v)
            if nb is not None:
                nb.fixes = fx
        self._prev_err = (terr.gyro[-1:], terr.acc[-1:])
        self._pairs = p0 + m
        self._last_row = {k: tr[k][-1:] for k in _TRUTH_KEYS}
        self._row0 = i0 + n
        self.blocks += 1

    def on_event(self, time_s: float, kind: str, detail: str) -> None:
        pass

    def on_end(self, reason: str, detail: str, duration_s: float) -> None:
        if self.outage_start is not None:  # normally closed by LiveFlight.finish before the last flush
            self.set_outage(False, max(duration_s, self.outage_start) + self.ts)
        if self.sidecar is not None:
            self.written = self.save(self.sidecar)

    # -- outputs ----------------------------------------------------------------------------------
    def records(self) -> dict:
        """The outputs so far: arrays ``sins_*`` and ``kf_*`` (1 Hz: ``t, pair, pos, v_n, q_nb,
        d_enu_m, dv_enu_m_s, phi_rad``), ``ep_*`` (every filter epoch), ``fix_*`` (every fix)."""
        shapes = {"pos": (0, 3), "v_n": (0, 3), "q_nb": (0, 4), "d_enu_m": (0, 3), "dv_enu_m_s": (0, 3),
                  "phi_rad": (0, 3), "sigma": (0, 15), "innovation": (0, 6), "innovation_sigma": (0, 6),
                  "gyro_b": (0, 3), "acc_b": (0, 3), "gyro_true": (0, 3), "acc_true": (0, 3)}
        out = {}
        names = ([f"sins_{k}" for k in ("t", "pair", "pos", "v_n", "q_nb", "d_enu_m", "dv_enu_m_s", "phi_rad")]
                 + [f"kf_{k}" for k in ("t", "pair", "pos", "v_n", "q_nb", "d_enu_m", "dv_enu_m_s", "phi_rad")]
                 + [f"ep_{k}" for k in _EPOCH_KEYS + ("gyro_true", "acc_true")]
                 + [f"fix_{k}" for k in ("t", "lat", "lon", "h", "valid")])
        for name in names:
            parts = self._rec.get(name)
            if parts:
                out[name] = np.concatenate(parts)
            else:
                tail = name.split("_", 1)[1]
                dtype = bool if tail in ("fix", "accepted", "valid") else (np.int64 if tail == "pair" else float)
                out[name] = np.zeros(shapes.get(tail, (0,)), dtype=dtype)
        return out

    def describe(self) -> dict:
        """Settings of the live navigation (stored in the sidecar as JSON)."""
        st = self.settings
        return {
            "sensors": self.choice, "seeds": self.seeds, "imu_rate_hz": self.imu_hz,
            "attitude": st.attitude, "vertical": st.vertical, "baro_tau_s": st.baro_tau_s,
            "filter": "sins-bdii" if self.gnss_spec is not None else "none", "filter_vertical": FILTER_VERTICAL,
            "sensor_model": st.sensor_model, "feedback": st.feedback,
            "outages_s": [list(o) for o in self.outages],
            "replay_outages_s": [list(o) for o in self.replay_outages()],
            "updates": self.n_updates, "rejected": self.kf.n_rejected if self.kf is not None else 0,
            "record_step_s": self.dec * 2 * self.ts,
        }

    def save(self, path) -> Path:
        """Write the sidecar (``.npz``, atomically)."""
        path = Path(path)
        rec = self.records()
        rec["outages_s"] = np.array(self.outages, dtype=float).reshape(-1, 2)
        rec["format"] = np.array(SIDECAR_FORMAT)
        rec["version"] = np.array(SIDECAR_VERSION)
        rec["settings"] = np.array(json.dumps(self.describe()))
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        buf = io.BytesIO()
        np.savez(buf, **rec)
        tmp.write_bytes(buf.getvalue())
        os.replace(tmp, path)
        return path


# --------------------------------------------------------------------------------------------
# Viewer
# --------------------------------------------------------------------------------------------


class ViewerFeed:
    """Sends a flight's :class:`NavBlock` s and events to an :class:`app.viewer.Viewer`, batched.

    The viewer is made at the first block (its origin is the first truth row) by
    ``make_viewer(lat0, lon0, h0)``. With ``threaded`` (the live flight) the viewer lives in a
    worker thread: the flight loop only queues a batch every :data:`VIEW_BATCH_S` of flight,
    and the viewer's work (building Arrow columns, its once-a-second flush of ~10-70 ms,
    starting a spawned viewer) runs while the loop sleeps between frames, instead of delaying
    a frame. A failure of the viewer disables it with one line on ``log``; the flight goes on.
    """

    def __init__(self, make_viewer: Callable, log: Callable[[str], None] = print, batch_s: float = VIEW_BATCH_S,
                 threaded: bool = False):
        self.make_viewer = make_viewer
        self.log = log
        self.batch_s = float(batch_s)
        self.viewer = None
        self.failed = False
        self._buf: list = []  # NavBlocks and ("event", t, text) in order
        self._t_sent: float | None = None
        self.cpu_s = 0.0  # in the viewer (worker thread's CPU when threaded)
        self._queue = None
        self._thread = None
        self._closed = False
        self._early_events: list = []  # events before the viewer exists
        import threading

        self.ready = threading.Event()  # set once the viewer exists (or failed)
        if threaded:
            import queue

            self._queue = queue.Queue(maxsize=64)  # ~16 s of flight: at max speed the loop waits for the viewer
            self._thread = threading.Thread(target=self._worker, name="flightnav-viewer", daemon=True)
            self._thread.start()

    # -- producer side (the flight loop) -------------------------------------------------------------
    def __call__(self, nb: NavBlock) -> None:
        if self.failed or self._closed:
            return
        self._buf.append(nb)
        if nb.truth is not None and len(nb.truth["time_s"]):
            t_last = float(nb.truth["time_s"][-1])
            if self._t_sent is None:
                self._t_sent = float(nb.truth["time_s"][0])
                self._hand_over()  # the first block at once: the viewer starts
            elif t_last - self._t_sent >= self.batch_s:
                self._t_sent = t_last
                self._hand_over()

    def event(self, t_s: float, kind: str, detail: str) -> None:
        if not (self.failed or self._closed):
            self._buf.append(("event", float(t_s), f"{kind}: {detail}" if detail else kind))

    def _hand_over(self) -> None:
        buf, self._buf = self._buf, []
        if self._queue is not None:
            self._queue.put(buf)
        else:
            self._process(buf)

    def close(self) -> None:
        """Send what is left and close the viewer (waits for the worker)."""
        if self._closed:
            return
        if self._buf and not self.failed:
            self._hand_over()
        self._closed = True
        if self._queue is not None:
            self._queue.put(None)
            self._thread.join(timeout=60.0)
        else:
            self._close_viewer()

    # -- consumer side ---------------------------------------------------------------------------
    def _worker(self) -> None:
        while True:
            buf = self._queue.get()
            if buf is None:
                self._close_viewer()
                return
            self._process(buf)

    def _process(self, buf: list) -> None:
        if self.failed:
            return
        c0 = time.thread_time()
        try:
            self._send(buf)
        except Exception as exc:  # the viewer is optional: never let it end the flight
            self._fail(exc)
        finally:
            self.cpu_s += time.thread_time() - c0

    def _close_viewer(self) -> None:
        if self.failed or self.viewer is None:
            return
        c0 = time.thread_time()
        try:
            self.viewer.close()
        except Exception as exc:
            self._fail(exc)
        finally:
            self.cpu_s += time.thread_time() - c0

    def _fail(self, exc: BaseException) -> None:
        self.failed = True
        self.ready.set()
        text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        self.log(f"flightnav: viewer stopped ({text}); the flight goes on and is saved")
        try:
            if self.viewer is not None:
                self.viewer.close()
        except Exception:
            pass

    def _send(self, items: list) -> None:
        # events go at their place between the blocks' data
        run: list[NavBlock] = []
        for it in items:
            if isinstance(it, tuple):
                self._send_blocks(run)
                run = []
                if self.viewer is not None:
                    self.viewer.log_event(it[1], it[2])
                else:
                    self._early_events.append(it)
            else:
                run.append(it)
        self._send_blocks(run)

    def _send_blocks(self, buf: list) -> None:
        if not buf:
            return
        truths = [b.truth for b in buf if b.truth is not None and len(b.truth["time_s"])]
        if self.viewer is None:
            if not truths:
                return
            t0 = truths[0]
            try:
                self.viewer = self.make_viewer(float(t0["lat_rad"][0]), float(t0["lon_rad"][0]), float(t0["h_m"][0]))
            finally:
                self.ready.set()
            early, self._early_events = self._early_events, []
            for _, t, text in early:
                self.viewer.log_event(t, text)
        v = self.viewer

        def cat(items):
            return np.concatenate(items) if len(items) > 1 else items[0]

        if truths:
            v.log_truth(cat([t["time_s"] for t in truths]), cat([t["lat_rad"] for t in truths]),
                        cat([t["lon_rad"] for t in truths]), cat([t["h_m"] for t in truths]), cat([t["q_nb"] for t in truths]))
        pil = [b.pilot for b in buf if b.pilot is not None]
        if pil:
            v.log_controls(cat([p["time_s"] for p in pil]), cat([p["controls"] for p in pil]))
        for name, tk, pk in (("sins", "sins_t", "sins_pos"), ("sins_bdii", "kf_t", "kf_pos")):
            bs = [b for b in buf if getattr(b, tk) is not None]
            if bs:
                p = cat([getattr(b, pk) for b in bs])
                v.log_solution(name, cat([getattr(b, tk) for b in bs]), p[:, 0], p[:, 1], p[:, 2])
        es = [b.sins_sel for b in buf if b.sins_sel is not None]
        if es:
            v.log_errors("sins", *_Sel.errors(es))
        ks = [b.kf_sel for b in buf if b.kf_sel is not None]
        eps = [b for b in buf if b.epochs is not None]
        s3 = t = None
        if eps:
            from .viewer import sigma3_from_filter

            t = cat([b.epochs.t for b in eps])
            pos = cat([b.epochs.pos for b in eps])
            s3 = sigma3_from_filter(cat([b.epochs.sigma for b in eps]), pos[:, 0], pos[:, 2])
        if ks:
            v.log_errors("sins_bdii", *_Sel.errors(ks), s3, sigma_t_s=t)
        if eps:
            v.log_sensor_errors(t, cat([b.epochs.gyro_b for b in eps]), cat([b.gyro_true for b in eps]),
                                cat([b.epochs.acc_b for b in eps]), cat([b.acc_true for b in eps]),
                                sigma3_gyro=s3["gyro_b"], sigma3_acc=s3["acc_b"])
            v.log_innovations(t, cat([b.epochs.innovation for b in eps]), cat([b.epochs.innovation_sigma for b in eps]))
        fxs = [b.fixes for b in buf if b.fixes is not None and len(b.fixes)]
        if fxs:
            f = S.GnssFixes.concatenate(fxs)
            v.log_fixes(f.t, f.lat, f.lon, f.h, f.valid)


class _ViewerEvents:
    """Loop sink forwarding the flight's events to a :class:`ViewerFeed`."""

    def __init__(self, feed: ViewerFeed):
        self.feed = feed

    def on_block(self, block) -> None:
        pass

    def on_event(self, time_s, kind, detail) -> None:
        self.feed.event(time_s, kind, detail)

    def on_end(self, reason, detail, duration_s) -> None:
        self.feed.close()


# --------------------------------------------------------------------------------------------
# One flight
# --------------------------------------------------------------------------------------------


@dataclass
class FlightResult:
    """A finished live flight."""

    path: Path | None
    sidecar: Path | None
    rrd: Path | None
    reason: str
    detail: str
    sim_s: float
    outages: list = field(default_factory=list)
    replay_outages: list = field(default_factory=list)
    lost_s: float = 0.0
    updates: int = 0

    @property
    def crashed(self) -> bool:
        return self.reason not in _USER_ENDS

    def line(self) -> str:
        side = f" (navigation: {self.sidecar})" if self.sidecar else ""
        rrd = f"; Rerun recording {self.rrd}" if self.rrd else ""
        lost = f"; {self.lost_s:.2f} s lost to stalls" if self.lost_s > 0 else ""
        return (f"flightnav: saved {self.path}{side}: {self.sim_s:.1f} s flown "
                f"({self.reason}{': ' + self.detail if self.detail else ''}){lost}{rrd}")


class LiveFlight:
    """One live flight: aircraft, loop, flight file, live navigation and viewer feed.

    Parameters
    ----------
    scenario : app.scenario.Scenario
        Start point, aircraft, rates, sensors, master seed.
    source : InputSource
        The pilot (live input or a script).
    output : Path
        The flight file; the sidecar goes beside it (:func:`sidecar_path`).
    duration_s : float or None
        None flies until stopped.
    block_steps : int
    make_viewer : callable or None
        ``(lat0, lon0, h0) -> Viewer``; None: no viewer.
    pilot_source : str
        Stored in ``/pilot`` (``source``).
    background_writer : bool
        Write through :class:`app.flightfile.BackgroundFlightWriter` (default) or in process.
    log : callable
    """

    def __init__(self, scenario, source, output: Path, duration_s: float | None, block_steps: int, *,
                 make_viewer: Callable | None = None, pilot_source: str = "live", background_writer: bool = True,
                 log: Callable[[str], None] = print, rrd_path: Path | None = None):
        from .flightfile import BackgroundFlightWriter, FlightWriter

        self.scenario = scenario
        self.output = Path(output)
        self.seeds = derive_seeds(scenario.seed)
        self.rrd_path = rrd_path
        self.log = log
        try:
            aircraft = Aircraft(scenario.aircraft, scenario.rates.sim_hz)
            aircraft.initialize(scenario.initial, trim=scenario.trim, freeze_fuel=scenario.freeze_fuel)
        except AircraftError as exc:
            raise LiveError(str(exc)) from None
        self.feed = ViewerFeed(make_viewer, log=log, threaded=True) if make_viewer is not None else None
        self.nav = LiveNav(scenario.sensors, self.seeds, scenario.rates.imu_hz, listener=self.feed,
                           sidecar=sidecar_path(self.output))
        Writer = BackgroundFlightWriter if background_writer else FlightWriter
        self.output.parent.mkdir(parents=True, exist_ok=True)
        self.writer = Writer(self.output, **flight_header(scenario, self.seeds), pilot_source=pilot_source)
        pid = getattr(self.writer, "pid", None)
        if pid is not None:  # its HDF5 and gzip work can wait; the frames cannot
            try:
                os.setpriority(os.PRIO_PROCESS, pid, min(19, os.getpriority(os.PRIO_PROCESS, 0) + WRITER_NICE))
            except (AttributeError, OSError):
                pass
        self.file_sink = FlightFileSink(self.writer)
        sinks = [self.file_sink, self.nav]
        if self.feed is not None:
            sinks.append(_ViewerEvents(self.feed))
        #: the live load-factor rule: warn beyond the limit load, end when sustained or at the ultimate load
        self.load_watch = LoadFactorWatch(aircraft.envelope)
        try:
            self.loop = FlightLoop(aircraft, source, imu_rate_hz=scenario.rates.imu_hz, pilot_rate_hz=scenario.rates.pilot_hz,
                                   duration_s=duration_s, sinks=sinks, block_steps=block_steps, load_watch=self.load_watch)
        except BaseException:
            self.writer.abort()
            raise
        length = "unlimited" if duration_s is None else f"{duration_s:.0f} s"
        if duration_s is not None:  # fly's duration is always --duration's, never the scenario's
            self.loop.duration_from = f"--duration {duration_s:g}"
        self.loop.mark("start", f"{scenario.name}: {scenario.aircraft}, {length}, live ({pilot_source})")
        self.result: FlightResult | None = None
        self.lost_s = 0.0

    @property
    def running(self) -> bool:
        return self.result is None and self.loop.running

    def toggle_outage(self, detail: str = "") -> bool | None:
        """Toggle a BDII outage now; returns the new state (None: no receiver)."""
        loop = self.loop
        if not self.nav.filter_on:
            return None
        on = not self.nav.outage_on
        self.nav.set_outage(on, loop.time_s)
        loop.mark("outage", ("BDII outage begins" if on else "BDII outage ends") + (f" ({detail})" if detail else ""))
        return on

    def finish(self, reason: str | None = None, detail: str = "") -> FlightResult:
        """End the flight (if it has not ended by itself) and save everything."""
        if self.result is not None:
            return self.result
        loop = self.loop
        if reason is not None:
            loop.stop(reason, detail)
        if self.nav.outage_on:  # close it where the flight stops, before the last rows are released
            self.nav.set_outage(False, loop.time_s)
            loop.mark("outage", "BDII outage ends (end of the flight)")
        try:
            reason, detail = loop.finish()
        except BaseException:
            self.writer.abort()
            raise
        rrd = self.rrd_path if (self.feed is not None and self.feed.viewer is not None and not self.feed.failed) else None
        self.result = FlightResult(path=self.file_sink.path, sidecar=self.nav.written, rrd=rrd, reason=reason, detail=detail,
                                   sim_s=loop.released_duration_s, outages=list(self.nav.outages),
                                   replay_outages=self.nav.replay_outages(), lost_s=self.lost_s, updates=self.nav.n_updates)
        return self.result

    def abort(self) -> None:
        """Give up after an error: the ``.part`` stays for ``flightnav recover``."""
        if self.result is None:
            try:
                self.writer.abort()
            except Exception:
                pass
            if self.feed is not None:
                try:
                    self.feed.close()
                except Exception:
                    pass


# --------------------------------------------------------------------------------------------
# The session
# --------------------------------------------------------------------------------------------


@dataclass
class FlyOptions:
    """What ``flightnav fly`` was asked (docs/cli.md).

    scenario : name or file (start point, aircraft, rates, sensors, seed; default ``paper``).
    aircraft : override of the scenario's aircraft.
    input : ``auto``, ``joystick``, ``keyboard`` or ``script:FILE`` (a scenario file's maneuvers or stick table).
    rrd : Rerun recording file; viewer : spawn the Rerun viewer; window : open the HUD window.
    duration_s : None flies until Esc (or a crash).
    speed : initial time acceleration (``1x`` ... ``max``); realtime : pace headless runs to the clock.
    output : the flight file (default :func:`app.run.default_output`); seed : master seed override.
    controls : a user controls file (docs/controls.md).
    block_steps : simulation steps per loop block (default :data:`BLOCK_S` of flight).
    background_writer : write the flight file from a child process (default).
    """

    scenario: str = "paper"
    aircraft: str | None = None
    input: str = "auto"
    rrd: Path | None = None
    viewer: bool = True
    window: bool = True
    duration_s: float | None = None
    speed: str | None = None
    realtime: bool = False
    output: Path | None = None
    seed: int | None = None
    controls: Path | None = None
    block_steps: int | None = None
    background_writer: bool = True


def _numbered(path: Path, k: int) -> Path:
    return path if k <= 1 else path.with_name(f"{path.stem}-{k}{path.suffix}")


class FlySession:
    """``flightnav fly``: flights one after the other, in a window or headless.

    Parameters
    ----------
    options : FlyOptions
    clock : callable
        Wall clock, s (default ``time.perf_counter``; tests pass a fake one).
    sleep : callable
        ``sleep(seconds)`` between paced frames.
    log : callable
        One-line warnings (default: stderr).
    say : callable
        The saved-flight lines (default: stdout).
    viewer_factory : callable, optional
        ``(lat0, lon0, h0, rrd_path, spawn, name) -> Viewer`` (default: :class:`app.viewer.Viewer`).

    Use :meth:`run` for the whole thing, or :meth:`start` then :meth:`frame` (each frame: the
    commands, the steps the clock owes, the end of a flight) and :meth:`close`.
    """

    def __init__(self, options: FlyOptions, *, clock: Callable[[], float] = time.perf_counter,
                 sleep: Callable[[float], None] = time.sleep, log: Callable[[str], None] | None = None,
                 say: Callable[[str], None] | None = None, viewer_factory: Callable | None = None):
        if options.window:  # before anything starts: no window would open, nothing would fly it
            problem = display_problem()
            if problem is not None:
                raise LiveError(problem)
        import flightnav.nav.integration  # noqa: F401  (imports scipy: ~1 s, before any clock runs)

        from .scenario import ScenarioError, load_scenario

        self.options = options
        self.clock = clock
        self.sleep = sleep
        self.log = log or (lambda s: print(s, file=sys.stderr, flush=True))
        self.say = say or (lambda s: print(s, flush=True))
        try:
            sc = load_scenario(options.scenario)
            sc = sc.with_overrides(seed=options.seed, aircraft=options.aircraft)
        except ScenarioError as e:
            raise LiveError(str(e)) from None
        self.scenario = sc
        if options.duration_s is not None and not (options.duration_s > 0 and math.isfinite(options.duration_s)):
            raise LiveError(f"--duration {options.duration_s}: must be a positive number of seconds")
        if options.duration_s is not None and options.duration_s < 2.0 / sc.rates.imu_hz:
            shortest = 2.0 / sc.rates.imu_hz
            raise LiveError(f"--duration {options.duration_s:g}: shorter than one SINS update (two IMU samples, "
                            f"{shortest:g} s at {sc.rates.imu_hz} Hz); give --duration {shortest:g} or more")
        # input
        self.script = None
        self.input = None  # the live input (joystick/keyboard), also the command source
        kind = options.input
        if kind.startswith("script:"):
            file = kind[len("script:"):]
            if not file:
                raise LiveError("--input script:FILE: name a scenario file whose maneuvers or stick table fly the aircraft")
            try:
                self.script = load_scenario(file)
            except ScenarioError as e:
                raise LiveError(str(e)) from None
            self.pilot_name = f"script: {file}"
            if options.controls is not None:
                self.log(f"flightnav: warning: --controls {options.controls} has no effect with --input script:FILE "
                         "(the script flies the controls): drop it, or fly with --input auto, joystick or keyboard; flying on")
        elif kind in ("auto", "joystick", "keyboard"):
            from flightnav.flightmodel.inputs import (
                ControlsError,
                make_live_input,
                user_controls_file,
            )

            try:
                self.input = make_live_input(kind, user_file=options.controls if options.controls is not None
                                             else user_controls_file())
            except (ControlsError, ValueError) as e:
                raise LiveError(str(e)) from None
            self.pilot_name = kind
        else:
            raise LiveError(f"--input {kind}: allowed: auto, joystick, keyboard, script:FILE")
        self.commands_input = self.input  # keys P, G, M... (a keyboard-only one is made for a script with a window)
        # time
        sim_hz = sc.rates.sim_hz
        self.dt = 1.0 / sim_hz
        self.block_steps = options.block_steps or max(1, int(round(BLOCK_S * sim_hz)))
        if options.speed is not None:
            try:
                self.speed_index = parse_speed(options.speed)
            except ValueError as e:
                raise LiveError(str(e)) from None
        else:
            self.speed_index = 0 if (options.window or options.realtime) else len(SPEEDS) - 1
        self.pacer = Pacer(self.dt, SPEEDS[self.speed_index] or 1.0)
        # state
        self.queue: list = []  # commands given directly (tests, signals)
        self.paused = False
        self.show_help = False
        self.marks = 0
        self.flight: LiveFlight | None = None
        self.flights = 0
        self.results: list[FlightResult] = []
        self.done = False
        self.exit_reason = ""
        self.waiting = False  # a flight ended by the aircraft, window open: R restarts, Esc quits
        self.interrupted: str | None = None
        self.max_lag_s = 0.0
        self.lags = collections.deque(maxlen=1 << 17)  # lag after each paced frame, s (the last ~36 min; the bench)
        self.frames = 0
        self._rtf = collections.deque()
        self._stall_pending = 0.0
        self._stall_last = -math.inf
        self._messages: list[tuple[str, float]] = []
        self.viewer_factory = viewer_factory
        self._viewer_warned = False
        self.window = None
        self.hud = None
        self._hud_state = None

    # -- setup --------------------------------------------------------------------------------
    @property
    def speed(self) -> float | None:
        return SPEEDS[self.speed_index]

    @property
    def speed_label(self) -> str:
        return SPEED_LABELS[self.speed_index]

    def _make_viewer_factory(self):
        o = self.options
        if not o.viewer and o.rrd is None:
            return None
        factory = self.viewer_factory
        if factory is None:
            try:
                from . import viewer as V
            except Exception as exc:  # rerun missing or broken: fly without
                if not self._viewer_warned:
                    self.log(f"flightnav: no Rerun viewer ({type(exc).__name__}: {exc}); flying without it")
                    self._viewer_warned = True
                return None

            def factory(lat0, lon0, h0, rrd, spawn, name):
                try:
                    return V.Viewer(lat0, lon0, h0, spawn=spawn, rrd_path=rrd, recording_name=name)
                except V.ViewerSpawnError as exc:
                    fallback = rrd if rrd is not None else self._default_rrd
                    self.log(f"flightnav: {exc}; recording to {fallback} instead")
                    self._rrd_fallback = fallback
                    return V.Viewer(lat0, lon0, h0, rrd_path=fallback, recording_name=name)
        return factory

    def _new_flight(self) -> None:
        o = self.options
        k = self.flights + 1
        sc = self.scenario if k == 1 else self.scenario.with_overrides(seed=self.scenario.seed + k - 1)
        seeds = derive_seeds(sc.seed)
        if self.script is not None:
            source = make_source(self.script, seeds)
        else:
            source = self.input
        base = o.output if o.output is not None else default_output(sc.name)
        out = _numbered(base, k) if o.output is not None else base
        n = 2
        while out.exists() or out.with_name(out.name + ".part").exists():
            out = base.with_name(f"{base.stem}-{n}{base.suffix}")
            n += 1
        rrd = None
        if o.rrd is not None:
            rrd = _numbered(Path(o.rrd), k)
        self._default_rrd = out.with_suffix(".rrd")
        self._rrd_fallback = None
        factory = self._make_viewer_factory()
        make_viewer = None
        if factory is not None:
            name = f"{sc.name} {out.stem}"
            spawn = bool(o.viewer)

            def make_viewer(lat0, lon0, h0, _f=factory, _r=rrd, _s=spawn, _n=name):
                return _f(lat0, lon0, h0, _r, _s, _n)

        self.flight = LiveFlight(sc, source, out, o.duration_s, self.block_steps, make_viewer=make_viewer,
                                 pilot_source=self.pilot_name, background_writer=o.background_writer, log=self.log,
                                 rrd_path=rrd)
        self.flights = k
        self.waiting = False
        self.paused = False
        self._prime()
        self.pacer.lost_s = 0.0  # lost time is counted per flight
        self._stall_pending = 0.0
        self._rtf.clear()

    def start(self) -> None:
        """Start the first flight."""
        if self.flight is None:
            self._new_flight()

    def _prime(self) -> None:
        """Fly the first blocks before the clock starts: the navigation's first call loads its
        compiled kernels, the filter's first epoch its own, the viewer starts; none of it then
        shows as a stall. The simulation starts these few steps ahead of the clock."""
        loop = self.flight.loop
        nav = self.flight.nav
        while loop.running and (nav.blocks < 2 or (nav.kf is not None and nav.kf.n_epochs < 1)) and loop.time_s < 2.0:
            loop.advance(self.block_steps)
        nav.warm_up()
        feed = self.flight.feed
        if feed is not None:  # a spawned viewer takes up to ~2 s to listen; its start holds the GIL at times
            feed.ready.wait(timeout=10.0)
        self.pacer.reset(self.clock())

    # -- commands -----------------------------------------------------------------------------
    def command(self, name: str, detail: str = "") -> None:
        """Queue a command (:data:`flightmodel.inputs.COMMANDS`) for the next frame."""
        self.queue.append((name, detail))

    def _commands(self) -> list:
        out = list(self.queue)
        self.queue = []
        src = self.commands_input
        if src is not None:
            out += [(c.name, c.detail) for c in src.drain_commands()]
        return out

    def _apply(self, name: str, detail: str) -> None:
        f = self.flight
        live = f is not None and f.running
        if name == "quit":
            self._end_session("quit", detail or "quit")
        elif name == "restart":
            if f is not None and f.result is None:
                self._finish_flight("restart", detail or "restart")
            if not self.done:
                self._new_flight()
        elif not live:
            if name == "help":
                self.show_help = not self.show_help
            return
        elif name == "pause":
            self.paused = not self.paused
            f.loop.mark("pause" if self.paused else "resume", detail)
            if not self.paused:
                self.pacer.reset(self.clock())
        elif name == "outage":
            on = f.toggle_outage(detail)
            if on is None:
                self._message("no BDII receiver in this scenario's [sensors]: no outage to toggle")
        elif name == "mark":
            self.marks += 1
            f.loop.mark("mark", f"mark {self.marks}" + (f" ({detail})" if detail else ""))
            self._message(f"mark {self.marks} at {f.loop.time_s:.1f} s")
        elif name in ("faster", "slower"):
            i = min(len(SPEEDS) - 1, self.speed_index + 1) if name == "faster" else max(0, self.speed_index - 1)
            if i != self.speed_index:
                was_max = self.speed is None
                self.speed_index = i
                if self.speed is not None:
                    self.pacer.speed = self.speed
                    if was_max:
                        self.pacer.reset(self.clock())
                f.loop.mark("speed", f"time acceleration {self.speed_label}")
        elif name == "help":
            self.show_help = not self.show_help

    def _message(self, text: str, seconds: float = 3.0) -> None:
        self._messages.append((text, self.clock() + seconds))

    def _finish_flight(self, reason: str | None = None, detail: str = "") -> FlightResult:
        f = self.flight
        if f.result is None:
            f.lost_s = self.pacer.lost_s
            self._flush_stall(force=True)
            res = f.finish(reason, detail)
            if self._rrd_fallback is not None and res.rrd is None and f.feed is not None and f.feed.viewer is not None:
                res.rrd = self._rrd_fallback
            self.results.append(res)
            self.say(res.line())
            if res.replay_outages:
                self.say(f"flightnav: replay its navigation with: {replay_command(res.path, res.replay_outages)}")
        return f.result

    def _end_session(self, reason: str, detail: str) -> None:
        if self.flight is not None and self.flight.result is None:
            self._finish_flight(reason, detail)
        self.done = True
        self.exit_reason = reason

    # -- frames -------------------------------------------------------------------------------
    def frame(self) -> bool:
        """One frame: commands, steps, end of flight. Returns False once the session is over."""
        if self.done:
            return False
        if self.flight is None:
            self.start()
        if self.interrupted is not None:
            self._end_session("interrupted", f"signal {self.interrupted}")
            return False
        for name, detail in self._commands():
            self._apply(name, detail)
            if self.done:
                return False
        f = self.flight
        now = self.clock()
        if f.running and not self.paused:
            loop = f.loop
            if self.speed is None:
                t0 = now
                budget = MAX_FRAME_BUDGET_S
                cap = int(round(MAX_FRAME_SIM_S / self.dt))
                chunk = max(self.block_steps, int(round(0.1 / self.dt)))
                ran = 0
                while loop.running and ran < cap:
                    ran += loop.advance(min(chunk, cap - ran))
                    if self.clock() - t0 >= budget:
                        break
                self.pacer.reset(self.clock())
            else:
                n, lost = self.pacer.due(now)
                if lost > 0:
                    self._stall_pending += lost
                if n:
                    loop.advance(n)
                lag = self.pacer.lag(self.clock())
                self.lags.append(lag)
                if lag > self.max_lag_s:
                    self.max_lag_s = lag
            self._flush_stall()
        else:
            self.pacer.reset(now)
        self.frames += 1
        self._rtf.append((now, f.loop.time_s))
        while len(self._rtf) > 2 and now - self._rtf[0][0] > RTF_WINDOW_S:
            self._rtf.popleft()
        if f.result is None and not f.loop.running:  # ended by itself: duration, crash
            res = self._finish_flight()
            if res.crashed and self.window is not None:
                self.waiting = True  # show why; R restarts, Esc quits
            else:
                self._end_session(res.reason, res.detail)
                return False
        return not self.done

    def _flush_stall(self, force: bool = False) -> None:
        if self._stall_pending <= 0.0 or self.flight is None or self.flight.result is not None:
            return
        now = self.clock()
        if force or now - self._stall_last >= STALL_EVENT_INTERVAL_S:
            self.flight.loop.mark("stall", f"{self._stall_pending:.3f} s of simulated time lost catching up with the clock")
            self._stall_pending = 0.0
            self._stall_last = now

    @property
    def rtf(self) -> float:
        """Simulated seconds per wall second over the last :data:`RTF_WINDOW_S`."""
        if len(self._rtf) < 2:
            return 0.0
        (w0, s0), (w1, s1) = self._rtf[0], self._rtf[-1]
        return (s1 - s0) / (w1 - w0) if w1 > w0 else 0.0

    # -- HUD ------------------------------------------------------------------------------------
    def hud_state(self):
        """The :class:`app.hud.HudState` of this moment."""
        from .hud import HudState

        f = self.flight
        loop = f.loop
        st = loop.state
        c = loop.controls
        nav = f.nav
        now = self.clock()
        self._messages = [(m, until) for m, until in self._messages if until > now]
        warning = None
        lw = f.load_watch
        lo, hi = lw.limits
        if self.waiting and f.result is not None:
            warning = f"flight ended: {f.result.reason} ({f.result.detail}); saved. R: new flight, Esc: quit"
        elif lw.over and f.result is None:
            left = max(0.0, lw.sustain_s - lw.over_for_s)
            side = hi if lw.nz > hi else lo
            warning = f"OVER-G {lw.nz:+.2f} g, limit load {side:+.2f} g: ease off, the flight ends in {left:.1f} s"
        elif self.input is not None and self.input.warning:
            warning = self.input.warning
        elif self._messages:
            warning = self._messages[-1][0]
        src = self.input.active_input if self.input is not None else self.pilot_name
        return HudState(
            sim_time_s=loop.time_s, rtf=self.rtf, time_accel=self.speed_label, paused=self.paused,
            roll=st.roll_rad, pitch=st.pitch_rad, heading=st.heading_rad, airspeed=st.airspeed_m_s, altitude=st.h_m,
            vertical_speed=st.climb_rate_m_s, throttle=c.throttle, stick_roll=c.roll, stick_pitch=c.pitch, rudder=c.rudder,
            bdii=nav.bdii_state(loop.time_s), sins_error_m=nav.sins_error_m, sins_bdii_error_m=nav.sins_bdii_error_m,
            input_source=src, warning=warning, lost_time_s=self.pacer.lost_s, marks=self.marks,
            help=tuple(self.input.key_help) if self.input is not None else (), show_help=self.show_help, help_key="H",
            load_factor=st.nz, load_limits=(lo, hi),
        )

    # -- the whole session ----------------------------------------------------------------------
    def _open_window(self) -> None:
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame

        from .hud import BASE_SIZE, Hud

        pygame.display.init()  # not pygame.init(): no audio
        pygame.font.init()
        pygame.joystick.init()
        try:
            self.window = pygame.display.set_mode(BASE_SIZE)
        except pygame.error as exc:
            raise LiveError(f"cannot open the window ({exc}); fly headless with --no-window") from None
        pygame.display.set_caption("flightnav fly")
        self.hud = Hud(BASE_SIZE)
        if self.input is None:  # a script flies: the keyboard still gives the commands
            from flightnav.flightmodel.inputs import make_live_input

            self.commands_input = make_live_input("keyboard")
        else:
            self.input.scan_devices(0.0)

    def _events(self) -> None:
        import pygame

        t = self.flight.loop.time_s if self.flight is not None else 0.0
        src = self.commands_input
        for ev in pygame.event.get():
            if src is not None:
                src.handle_pygame(ev, t)
            elif ev.type == pygame.QUIT:
                self.command("quit", "window closed")

    def _render(self) -> None:
        import pygame

        self.hud.draw(self.window, self.hud_state())
        pygame.display.flip()

    def run(self) -> int:
        """Fly until Esc, the window is closed, Ctrl-C, the duration or a crash; returns the exit status."""
        o = self.options
        if o.window:
            self._open_window()
        elif self.input is not None:
            self.log(f"flightnav: no window: the {self.options.input} input gets no events, the stick stays centred")

        def on_signal(signum, frame):
            self.interrupted = signal.Signals(signum).name

        old = {}
        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                old[s] = signal.signal(s, on_signal)
            except ValueError:  # not the main thread
                pass
        period = 1.0 / FRAME_HZ
        switch = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)  # the viewer's thread gives the GIL back within 1 ms
        try:
            self.start()
            if self.window is not None:
                self._render()  # the HUD's first frame builds its fonts and background
            # what the imports and the start made goes to the permanent generation: the collector's
            # full passes (tens of ms over rerun, scipy, numba objects) then stay short
            import gc

            gc.collect()
            gc.freeze()
            self.pacer.reset(self.clock())
            next_frame = self.clock()
            while True:
                if self.window is not None:
                    self._events()
                if not self.frame():
                    break
                if self.window is not None:
                    self._render()
                if self.speed is not None or self.paused or self.waiting:  # paced to the clock
                    next_frame += period
                    wait = next_frame - self.clock()
                    if wait > 0:
                        self.sleep(wait)
                    elif wait < -period:
                        next_frame = self.clock()
                else:
                    next_frame = self.clock()
        except BaseException:
            if self.flight is not None:
                self.flight.abort()
            raise
        finally:
            sys.setswitchinterval(switch)
            for s, h in old.items():
                signal.signal(s, h)
            if self.window is not None:
                import pygame

                pygame.quit()
        return self.exit_status()

    def close(self) -> None:
        """End the session (tests driving :meth:`frame` themselves)."""
        if not self.done:
            self._end_session("quit", "session closed")

    def exit_status(self) -> int:
        """0: quit or duration flown; 3: the last flight ended by the aircraft; 130: interrupted."""
        if self.exit_reason == "interrupted":
            return 130
        if self.results and self.results[-1].crashed:
            return 3
        return 0


# --------------------------------------------------------------------------------------------
# A saved flight in the viewer (the layout of the live flight)
# --------------------------------------------------------------------------------------------


def view_flight(flight_path, *, rrd=None, spawn: bool = False, outages=None, block_rows: int = 1 << 14,
                log: Callable[[str], None] = print) -> dict:
    """Send a saved flight to the Rerun viewer with the live layout (truth, navigation, filter).

    The navigation is :class:`LiveNav` again, with the flight's own seeds and its scenario's
    sensors, on the file's rows (block-independent: what was seen live); ``outages`` default
    to the intervals of the flight's ``outage`` events. Meant for ``flightnav replay FLIGHT
    --rrd FILE [--spawn]``.

    Returns
    -------
    dict
        ``rrd``, ``spawned``, ``updates`` (filter updates), ``truth_rows``.
    """
    from . import viewer as V
    from .flightfile import open_flight
    from .replay import _scenario_sensors

    with open_flight(flight_path) as fl:
        choice = _scenario_sensors(fl)
        seeds = {k: int(v) for k, v in fl.seeds.items()}
        imu_hz = float(fl.attrs["imu_rate_hz"])
        sim_hz = float(fl.attrs["sim_rate_hz"])
        events = sorted(fl.events, key=lambda e: e[0])
        if outages is None:
            outages = outages_from_events(events)
        name = f"{fl.attrs.get('scenario_name', '')} {Path(flight_path).stem}".strip()
        feed = ViewerFeed(lambda a, b, c: V.Viewer(a, b, c, spawn=spawn, rrd_path=rrd, recording_name=name), log=log)
        nav = LiveNav(choice, seeds, imu_hz, listener=feed)
        nav.outages = [tuple(map(float, o)) for o in outages]
        n_truth = fl.shape("truth/time_s")[0]
        n_imu = min(fl.shape("imu/dtheta_b")[0], n_truth - 1)
        n_imu -= n_imu % 2
        n_pil = fl.shape("pilot/time_s")[0]
        p_lo = j = 0
        for i0 in range(0, n_imu, block_rows):
            i1 = min(n_imu, i0 + block_rows)
            lo = 0 if i0 == 0 else i0 + 1  # truth rows not given yet
            truth = {k: fl.read(f"truth/{k}", lo, i1 + 1) for k in _TRUTH_KEYS}
            imu = {"time_s": fl.read("imu/time_s", i0, i1), "dtheta_b": fl.read("imu/dtheta_b", i0, i1),
                   "dv_b": fl.read("imu/dv_b", i0, i1)}
            t_hi = float(truth["time_s"][-1])
            p_hi = n_pil if i1 == n_imu else min(n_pil, int(math.floor(t_hi * sim_hz + 1e-6)) + 1)
            pilot = {"time_s": fl.read("pilot/time_s", p_lo, p_hi), "controls": fl.read("pilot/controls", p_lo, p_hi)}
            p_lo = p_hi
            while j < len(events) and events[j][0] <= t_hi:
                feed.event(*events[j])
                j += 1
            nav.on_block(Block(truth=truth, imu=imu, pilot=pilot))
        for e in events[j:]:
            feed.event(*e)
        feed.close()
    return {"rrd": rrd, "spawned": spawn, "updates": nav.n_updates, "truth_rows": n_truth}
