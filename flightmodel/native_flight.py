"""A headless flight's steps and virtual-pilot ticks in one compiled call.

With :mod:`flightmodel.native_step`'s compiled stepping, what is left of a headless flight's
Python work is the pilot tick, 25 times a second: the state tuple, the end checks, the call
of the compiled law (:func:`flightmodel._pilot_law.tick`), the control writes. Each is well
under a microsecond alone, but they run between JSBSim steps, with JSBSim's working set
in the caches, and together cost about a tenth of JSBSim's own time. :class:`FusedFlight`
runs them in the compiled loop too, with the same arithmetic in the same order (the same
rows, controls and events, bit for bit: ``tests/test_native_step.py``), and returns to
Python only where Python has something to decide:

:data:`TICK`
    before a tick at which an end check *could* fire (non-finite state, below
    :data:`~flightmodel.aircraft.CONTACT_CHECK_AGL_M`, beyond the envelope): the flight loop
    runs that tick in Python, :meth:`~flightmodel.aircraft.Aircraft.end_reason` and all;
:data:`LAW`
    after the law asked for Python (a noise block, tremor coefficients, the next maneuver,
    a protection event) or returned controls out of range: the flight loop finishes the
    tick (:meth:`~flightmodel.pilot.VirtualPilot.finish_tick`, then the control writes).

It flies only a :class:`~flightmodel.pilot.VirtualPilot` with an airborne start and no
live-flight load-factor watch (:func:`fused_flight` says); the flight loop flies anything
else tick by tick in Python.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from flightnav.nav.units import FT, KT

from ._pilot_law import tick
from .aircraft import ALT_FT, CONTACT_CHECK_AGL_M, LAT, NZ, PHI, PSI, THETA, VD_FPS, Aircraft, P, Q, R
from .native_step import _call_get, _call_run, _call_set

DONE, TICK, LAW = 0, 1, 2

_TWO_PI = 2.0 * math.pi

# info slots: the law's controls at LAW; the last tick the compiled loop completed
INFO_C = 0  # 4 controls
INFO_DONE = 4  # 1.0 when a tick completed in the call
INFO_T = 5  # its time, s
INFO_ROW = 6  # its raw row (15)
INFO_EXTRA = 21  # its air data: vt (ft/s), vc (kt), alpha, beta (rad), h_agl (ft)
INFO_SIZE = 26

# limits slots
LIM_AGL = 0  # m above ground: below it the tick goes to Python (ground contact checks)
LIM_CAS = 1
LIM_NZ_MIN = 2
LIM_NZ_MAX = 3
LIM_H = 4


@njit(cache=True, nogil=True)  # the GIL released: the loop's sink thread runs meanwhile
def _fly(fns, fdm, nodes, air_nodes, ctl_nodes, x, rows, r0, ctls, c0, n, step0, dt, pilot_div, tick_done, prev, cur,
         limits, info):
    """Up to ``n`` steps from step ``step0``, each preceded by its pilot tick where one falls.

    Rows go to ``rows[r0 + i]``, the controls applied during each step to ``ctls[c0 + i]``;
    ``prev`` holds the law's last controls and ``cur`` the ones applied (the flight loop's
    ``controls`` and ``_ctl``); ``tick_done``: the tick at ``step0`` was already flown.
    Returns ``(code, steps run, law status)``.
    """
    run_fn, get_fn, set_fn = fns[0], fns[1], fns[2]
    ncol = nodes.size
    n_ctl = ctl_nodes.size
    info[INFO_DONE] = 0.0
    i = 0
    k = step0
    while i < n:
        if k % pilot_div == 0 and not tick_done:
            row = rows[r0 + i - 1]
            vt = _call_get(get_fn, air_nodes[0])
            vc = _call_get(get_fn, air_nodes[1])
            alpha = _call_get(get_fn, air_nodes[2])
            beta = _call_get(get_fn, air_nodes[3])
            agl = _call_get(get_fn, air_nodes[4])
            # Aircraft.state's fields, the same operations
            t = k * dt
            h = row[ALT_FT] * FT
            vz = -row[VD_FPS] * FT
            psi = row[PSI] % _TWO_PI
            V = vt * FT
            cas = vc * KT
            nz = row[NZ]
            if (not math.isfinite(row[LAT] + h + V + row[PHI] + nz) or agl * FT < limits[LIM_AGL] or cas > limits[LIM_CAS]
                    or not (limits[LIM_NZ_MIN] <= nz <= limits[LIM_NZ_MAX]) or h > limits[LIM_H]):
                return TICK, i, 0
            status, c = tick(x, vz, t, h, row[PHI], row[THETA], psi, row[P], row[Q], row[R], nz, V, cas, beta)
            c0_, c1, c2, c3 = c
            if status != 0 or not (-1.0 <= c0_ <= 1.0 and -1.0 <= c1 <= 1.0 and -1.0 <= c2 <= 1.0 and 0.0 <= c3 <= 1.0):
                info[INFO_C] = c0_
                info[INFO_C + 1] = c1
                info[INFO_C + 2] = c2
                info[INFO_C + 3] = c3
                return LAW, i, status
            if c0_ != prev[0] or c1 != prev[1] or c2 != prev[2] or c3 != prev[3]:
                prev[0] = cur[0] = c0_
                prev[1] = cur[1] = c1
                prev[2] = cur[2] = c2
                prev[3] = cur[3] = c3
                # Aircraft.set_controls: aileron, elevator and rudder (JSBSim's signs), throttles
                _call_set(set_fn, ctl_nodes[0], c0_)
                _call_set(set_fn, ctl_nodes[1], -c1)
                _call_set(set_fn, ctl_nodes[2], -c2)
                for e in range(3, n_ctl):
                    _call_set(set_fn, ctl_nodes[e], c3)
            info[INFO_DONE] = 1.0
            info[INFO_T] = t
            for j in range(ncol):
                info[INFO_ROW + j] = row[j]
            info[INFO_EXTRA] = vt
            info[INFO_EXTRA + 1] = vc
            info[INFO_EXTRA + 2] = alpha
            info[INFO_EXTRA + 3] = beta
            info[INFO_EXTRA + 4] = agl
        tick_done = False
        _call_run(run_fn, fdm)
        for j in range(ncol):
            rows[r0 + i, j] = _call_get(get_fn, nodes[j])
        for j in range(4):
            ctls[c0 + i, j] = cur[j]
        i += 1
        k += 1
    return DONE, i, 0


def _flush_if_stale() -> None:
    """Drop :func:`_fly`'s numba cache when a module it compiles in changed.

    numba keys a cached function on its own file only, and :func:`_fly` compiles in the
    pilot's law (``_pilot_law.py``), the intrinsics (``native_step.py``) and the row layout
    (``aircraft.py``): an edit of those alone would leave it running the old code.
    """
    import hashlib
    import pathlib

    from . import _pilot_law, aircraft, native_step

    cache = getattr(_fly, "_cache", None)
    where = getattr(cache, "_cache_path", None)
    if not where or not hasattr(cache, "flush"):
        return
    try:
        files = [pathlib.Path(m.__file__) for m in (_pilot_law, native_step, aircraft)]
        digest = hashlib.sha256(b"".join(f.read_bytes() for f in files)).hexdigest()
        stamp = pathlib.Path(where) / "native_flight._fly.sources"
        if stamp.is_file() and stamp.read_text() == digest:
            return
        cache.flush()
        stamp.write_text(digest)
    except OSError:  # a read-only install: numba does not cache there either
        pass


_flush_if_stale()


class FusedFlight:
    """The compiled flight of one aircraft and virtual pilot (see the module's docstring)."""

    def __init__(self, aircraft: Aircraft, pilot, block_steps: int):
        st = aircraft.native
        self._fns = np.array([st.run_fn, st.get_fn, st.set_fn], dtype=np.uint64)
        self._fdm = st.fdm_ptr
        self._nodes = st.node_ptrs
        self._air = st.pointers(aircraft.air_data_nodes())
        self._ctl = st.pointers(aircraft.control_nodes())
        self._x = pilot._buf
        self.ctls = np.empty((block_steps, 4))
        self.prev = np.zeros(4)
        self.cur = np.zeros(4)
        self.info = np.zeros(INFO_SIZE)
        env = aircraft.envelope
        self._limits = np.array([CONTACT_CHECK_AGL_M, env.max_cas_m_s, env.min_nz, env.max_nz, env.max_h_m])
        self._dt = aircraft.dt

    def run(self, rows: np.ndarray, r0: int, c0: int, n: int, step0: int, pilot_div: int, tick_done: bool):
        """:func:`_fly` on this flight's arrays: ``(code, steps run, law status)``."""
        return _fly(self._fns, self._fdm, self._nodes, self._air, self._ctl, self._x, rows, r0, self.ctls, c0, n, step0,
                    self._dt, pilot_div, tick_done, self.prev, self.cur, self._limits, self.info)

    def law_controls(self) -> tuple:
        """The controls the law returned at a :data:`LAW` exit."""
        return tuple(self.info[INFO_C : INFO_C + 4].tolist())

    def last_tick(self):
        """``(t_s, row, air data)`` of the last tick the compiled loop completed in its last
        call, or None."""
        info = self.info
        if info[INFO_DONE] == 0.0:
            return None
        return float(info[INFO_T]), info[INFO_ROW : INFO_ROW + 15].tolist(), info[INFO_EXTRA : INFO_EXTRA + 5].tolist()


def fused_flight(aircraft: Aircraft, source, block_steps: int, load_watch=None) -> FusedFlight | None:
    """A :class:`FusedFlight` when this flight can fly compiled, else None (fly tick by tick)."""
    from .pilot import VirtualPilot

    if aircraft.native is None or load_watch is not None or aircraft.on_ground_start:
        return None
    if type(source) is not VirtualPilot or not source.flies_compiled():
        return None
    return FusedFlight(aircraft, source, block_steps)
