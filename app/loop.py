"""The one flight loop: JSBSim stepping, pilot input, IMU synthesis, sinks.

Headless runs (``flightnav run``) and, later, the live window call the same
:class:`FlightLoop`: the caller owns time and asks for ``advance(n)`` steps (as fast as
possible in a headless run, paced by the wall clock in a live one); input sources plug in
through :class:`flightmodel.input_sources.InputSource`; outputs go to *sinks* (the flight file, the
progress bar, later the navigation and the viewer).

Per simulation step the loop only steps JSBSim and stores the raw sample row; the pilot runs
every ``sim_rate / pilot_rate`` steps; conversion to truth and the IMU synthesis run
vectorized once per block (one second of flight by default). Where jsbsim's build allows it
(:mod:`flightmodel.native_step`), the steps and reads run compiled, into an array, and a
virtual pilot's headless flight runs its ticks compiled too (:mod:`flightmodel.native_flight`,
:meth:`FlightLoop._advance_fused`); elsewhere they run through the Python binding (cached
property nodes, ~0.6 µs a step over JSBSim's own ~6 µs), into a list. Both give the same rows.
"""

from __future__ import annotations

import collections
import functools
import struct
import threading
import time
from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np

from flightnav.flightmodel.aircraft import NX, SAMPLE_PROPERTIES, Aircraft, AircraftState, Controls
from flightnav.flightmodel.imu import ImuSynthesizer
from flightnav.flightmodel.native_flight import DONE, TICK, fused_flight

_new_tuple = tuple.__new__

#: Columns of a raw sample row (``flightmodel.aircraft.SAMPLE_PROPERTIES``).
NCOL = len(SAMPLE_PROPERTIES)


@functools.lru_cache(maxsize=8)
def _packer(count: int) -> struct.Struct:
    """Native float64 packing of ``count`` values (a block's raw rows, flattened)."""
    return struct.Struct(f"={count}d")


class _ListRows:
    """Raw rows of the Python path (:meth:`Aircraft.run_steps`): a flat list of floats
    (extending it and packing it at the block end is ~100 ns/step cheaper than a list of
    tuples, and 2-3x cheaper than ``np.array`` of it)."""

    def __init__(self, aircraft: Aircraft, first: tuple):
        self._run = aircraft.run_steps
        self._rows: list[float] = list(first)
        self._extend = self._rows.extend

    def run(self, n: int):
        """Step ``n`` times; return the last row."""
        return self._run(n, self._extend)

    def __len__(self) -> int:
        return len(self._rows) // NCOL

    def array(self) -> np.ndarray:
        """The rows held, as a fresh writable (n, NCOL) array."""
        rows = self._rows
        buf = bytearray(8 * len(rows))
        _packer(len(rows)).pack_into(buf, 0, *rows)
        return np.frombuffer(buf, dtype=float).reshape(-1, NCOL)

    def drop(self, n: int) -> None:
        """Forget the first ``n`` rows."""
        del self._rows[: n * NCOL]  # in place: self._extend is bound to this list


class _ArrayRows:
    """Raw rows of the compiled path (:meth:`Aircraft.run_steps_into`), in a float64 array."""

    def __init__(self, aircraft: Aircraft, first: tuple, capacity: int):
        self._run = aircraft.run_steps_into
        self._buf = np.empty((max(2, capacity), NCOL))
        self._buf[0] = first
        self._n = 1

    def run(self, n: int):
        k = self._n
        if k + n > self._buf.shape[0]:
            self._buf = np.concatenate([self._buf[:k], np.empty((k + n, NCOL))])
        self._run(self._buf, k, n)
        self._n = k + n
        return self._buf[k + n - 1].tolist()

    def __len__(self) -> int:
        return self._n

    @property
    def buf(self) -> np.ndarray:
        """The array the compiled loop writes rows ``len(self)`` on into (then :meth:`advanced`)."""
        return self._buf

    def advanced(self, n: int) -> None:
        self._n += n

    def last(self) -> list:
        return self._buf[self._n - 1].tolist()

    def array(self) -> np.ndarray:
        return self._buf[: self._n].copy()  # a copy: the synthesizer keeps views of its rows

    def drop(self, n: int) -> None:
        k = self._n - n
        self._buf[:k] = self._buf[n : self._n]
        self._n = k


#: Names of the pilot control columns, in the order stored.
CONTROL_COLUMNS = ("roll", "pitch", "rudder", "throttle")


@dataclass
class Block:
    """Data released by the loop for one block.

    truth : dict of arrays at the IMU rate (see ``flightmodel.imu.truth_from_raw``), or None.
    imu : ``{"time_s", "dtheta_b", "dv_b"}`` ending at the released truth rows, or None.
    pilot : ``{"time_s", "controls"}`` at the simulation rate: the controls applied during
        the step that starts at ``time_s``.
    """

    truth: dict | None
    imu: dict | None
    pilot: dict | None


class _SinkThread:
    """The sinks' calls of a compiled flight, made in order by one thread beside it.

    :func:`flightmodel.native_flight._fly` steps JSBSim with the GIL released, so while it
    flies a block, this thread converts the previous block to truth and IMU and hands it to
    the sinks (the journal's ``writev``) on the other core. A block is put only once every
    call before it is done (:meth:`put` with ``after_all``), so at most one block waits
    beside the one being flown. The first error of a call is raised in the flight's thread,
    at its next :meth:`put` or :meth:`wait`; the calls after it are dropped.

    The thread looks for work every :data:`POLL_S` instead of being woken: waking a thread
    on an idle core cost the flight's thread 17 µs a block here (median, a 2-vCPU VM; a
    condition variable's ``notify``), a put onto the deque 1.6 µs; paired one-hour runs were
    4 % faster so (medians of 6, a spread of 3 %). Only :meth:`wait` sleeps in the flight's thread, when
    the block before is not written yet.
    """

    #: How often the idle thread looks for work, s (0.5 s of flight takes ~0.6 ms here).
    POLL_S = 0.00025

    def __init__(self):
        self._jobs: collections.deque = collections.deque()
        self._sent = 0
        self._done = 0
        self._closing = False
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._work, name="flightnav-sinks", daemon=True)
        self._thread.start()

    def put(self, fn, *args, after_all: bool = False) -> None:
        """Have the thread call ``fn(*args)`` after the calls put before it."""
        if after_all:
            self.wait()
        elif self._error is not None:
            raise self._error
        self._sent += 1
        self._jobs.append((fn, args))

    def wait(self) -> None:
        """Return once every call put so far is made; raise the first error of one."""
        while self._done < self._sent:
            time.sleep(self.POLL_S / 4)
        if self._error is not None:
            raise self._error

    def close(self, *, drop: bool = False) -> None:
        """End the thread: after the calls put so far (raising their error), or with ``drop``
        after the one being made (for a flight that failed: nothing more reaches the sinks)."""
        try:
            if drop:
                self._error = self._error or RuntimeError("the flight ended by an error")
            else:
                self.wait()
        finally:
            self._closing = True
            self._thread.join()

    def _work(self) -> None:
        jobs, sleep, poll = self._jobs, time.sleep, self.POLL_S
        while True:
            if jobs:
                fn, args = jobs.popleft()
                if self._error is None:
                    try:
                        fn(*args)
                    except BaseException as exc:  # raised in the flight's thread
                        self._error = exc
                self._done += 1
            elif self._closing:
                return
            else:
                sleep(poll)


class Sink(Protocol):
    def on_block(self, block: Block) -> None: ...

    def on_event(self, time_s: float, kind: str, detail: str) -> None: ...

    def on_end(self, reason: str, detail: str, duration_s: float) -> None: ...


class FlightLoop:
    """Step an initialized :class:`Aircraft` with an input source and feed sinks.

    Parameters
    ----------
    aircraft : Aircraft
        Already :meth:`~Aircraft.initialize`-d.
    source : InputSource
        Pilot input (virtual pilot, scripted stick, joystick...).
    imu_rate_hz, pilot_rate_hz : int
        Must divide the aircraft's simulation rate.
    duration_s : float or None
        Flight length; None flies until :meth:`stop`.
    sinks : sequence of Sink
    block_steps : int, optional
        Simulation steps per block (default: one second).
    load_watch : flightmodel.aircraft.LoadFactorWatch, optional
        A live flight's load-factor rule (warn, then end when sustained) in place of the
        aircraft's immediate end at the ultimate load; its events go to the sinks. None
        (headless runs): :meth:`Aircraft.end_reason` alone.
    """

    def __init__(
        self,
        aircraft: Aircraft,
        source,
        imu_rate_hz: int,
        pilot_rate_hz: int,
        duration_s: float | None,
        sinks: Sequence[Sink] = (),
        block_steps: int | None = None,
        load_watch=None,
        background: bool = False,
    ):
        sim = aircraft.sim_rate_hz
        if sim % imu_rate_hz or sim % pilot_rate_hz:
            raise ValueError(f"IMU rate {imu_rate_hz} Hz and pilot rate {pilot_rate_hz} Hz must divide the sim rate {sim} Hz")
        self.aircraft = aircraft
        self.source = source
        self.sinks = list(sinks)
        self.imu_div = sim // imu_rate_hz
        self.pilot_div = sim // pilot_rate_hz
        self.dt = aircraft.dt
        self.total_steps = None if duration_s is None else int(round(duration_s * sim))
        self.block_steps = block_steps or sim
        self.load_watch = load_watch
        self.synth = ImuSynthesizer(imu_rate_hz)
        self.step = 0
        self.end: tuple[str, str] | None = None
        self._finished = False
        first = aircraft.sample()
        # raw rows of steps self._row0 ...: the compiled stepper's array, or the Python path's list
        if getattr(aircraft, "native", None) is not None:
            self._rows = _ArrayRows(aircraft, first, self.block_steps + 1)
        else:
            self._rows = _ListRows(aircraft, first)
        self._row0 = 0
        self._ctl_runs: list[tuple[int, tuple]] = []  # run-length controls: (steps, controls)
        self._ctl_count = 0
        self._last_row = first
        self._state = aircraft.state(first)
        self.controls = aircraft.trim_controls
        source.reset(aircraft.trim_controls, self._state)
        self._ctl = self._apply(self.controls)
        # a virtual pilot's headless flight runs its ticks compiled too (flightmodel.native_flight)
        self._fused = None
        if isinstance(self._rows, _ArrayRows):
            self._fused = fused_flight(aircraft, source, self.block_steps, load_watch)
            if self._fused is not None:
                self._fused.prev[:] = self.controls
                self._fused.cur[:] = self._ctl
        self._tick_done = False  # the compiled loop's next call starts after the tick at this step
        self._fused_checked = False
        self._thread = _SinkThread() if background and self._fused is not None else None

    # -- public ---------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        return self.step * self.dt

    @property
    def state(self) -> AircraftState:
        """The pilot's view at the last pilot tick."""
        return self._state

    @property
    def running(self) -> bool:
        return self.end is None

    def stop(self, reason: str = "stopped", detail: str = "") -> None:
        """End the flight at the current step (a user quit, a signal...)."""
        if self.end is None:
            self.end = (reason, detail)

    def mark(self, kind: str, detail: str = "") -> None:
        """Record an event at the current time."""
        self._to_sinks("on_event", self.time_s, kind, detail)

    def advance(self, n_steps: int) -> int:
        """Run up to ``n_steps`` simulation steps; return how many ran (fewer if it ended)."""
        if self._fused is not None:
            return self._advance_fused(n_steps)
        run_rows = self._rows.run
        pilot_div = self.pilot_div
        total = self.total_steps
        done = 0
        while done < n_steps and self.end is None:
            k = self.step
            if total is not None and k >= total:
                self._end_of_duration()
                break
            if k % pilot_div == 0 and not self._pilot_tick():
                break
            # run to the next pilot tick, block end, flight end or the caller's limit
            n = min(pilot_div - k % pilot_div, n_steps - done, self.block_steps - self._ctl_count)
            if total is not None:
                n = min(n, total - k)
            self._last_row = run_rows(n)
            self._ctl_runs.append((n, self._ctl))
            self._ctl_count += n
            self.step = k + n
            done += n
            if self._ctl_count >= self.block_steps:
                self._flush(final=False)
        return done

    def _end_of_duration(self) -> None:
        flown = f"{self.total_steps * self.dt:g} s"
        self.end = ("duration", f"flew the scenario's {flown}" if self.duration_from == "scenario"
                    else f"flew {flown} ({self.duration_from})")

    def _pilot_tick(self) -> bool:
        """The pilot tick at the current step, in Python: the end checks, then the source's
        controls. False if the flight ended."""
        ac = self.aircraft
        st = ac.state(self._last_row)
        watch = self.load_watch
        if watch is None:
            why = ac.end_reason(st, self._state)
        else:
            why = ac.end_reason(st, self._state, check_load=False)
            if why is None:
                events, why = watch.check(st)
                for t, kind, detail in events:
                    self._to_sinks("on_event", t, kind, detail)
        self._state = st
        if why is not None:
            self.end = why
            return False
        c = self.source.controls(st)
        if c != self.controls:
            self.controls = c
            self._ctl = self._apply(c)
        self._emit_events()
        return True

    def _advance_fused(self, n_steps: int) -> int:
        """:meth:`advance` of a compiled flight: whole blocks in one call, back in Python only
        for the ticks it hands over (:mod:`flightmodel.native_flight`); the same rows."""
        f, rows, ac = self._fused, self._rows, self.aircraft
        total = self.total_steps
        done = 0
        while done < n_steps and self.end is None:
            k = self.step
            if total is not None and k >= total:
                self._end_of_duration()
                break
            n = min(n_steps - done, self.block_steps - self._ctl_count)
            if total is not None:
                n = min(n, total - k)
            t0 = None if self._fused_checked else ac.fdm.get_sim_time()
            code, ran, status = f.run(rows.buf, len(rows), self._ctl_count, n, k, self.pilot_div, self._tick_done)
            if ran:
                rows.advanced(ran)
                ac.steps += ran
                self._ctl_count += ran
                self.step = k + ran
                done += ran
                self._tick_done = False
                if t0 is not None:
                    self._check_fused(t0, ran)
            last = f.last_tick()
            if last is not None:
                self._state = ac.state_at(*last)
            if code != DONE:
                self._last_row = rows.last()
                self.controls = _new_tuple(Controls, f.prev.tolist())
                self._ctl = tuple(f.cur.tolist())
                if code == TICK:
                    ended = not self._pilot_tick()
                else:  # LAW: the law ran and asked for Python, or gave controls out of range
                    st = ac.state(self._last_row)
                    self._state = st
                    c = self.source.finish_tick(status, f.law_controls(), st)
                    if c != self.controls:
                        self.controls = c
                        self._ctl = self._apply(c)
                    self._emit_events()
                    ended = False
                if ended:
                    break
                f.prev[:] = self.controls
                f.cur[:] = self._ctl
                self._tick_done = True
            if self._ctl_count >= self.block_steps:
                self._flush(final=False)
        self._last_row = rows.last()
        self.controls = _new_tuple(Controls, f.prev.tolist())
        self._ctl = tuple(f.cur.tolist())
        return done

    def _check_fused(self, t0: float, ran: int) -> None:
        """The first compiled call's rows, clock and control writes against the binding's reads."""
        self._fused_checked = True
        self.aircraft.check_native(self._rows.last(), t0, ran, tuple(self._fused.cur.tolist()))

    def finish(self) -> tuple[str, str]:
        """Release what is buffered, tell the sinks the flight ended; returns (reason, detail)."""
        if self._finished:
            return self.end
        if self.end is None:
            self.end = ("stopped", "")
        self._emit_events()
        self._flush(final=True)
        self._finished = True
        if self._thread is not None:
            thread, self._thread = self._thread, None
            thread.close()
        for s in self.sinks:
            s.on_event(self.time_s, "end", f"{self.end[0]}: {self.end[1]}".rstrip(": "))
        for s in self.sinks:
            s.on_end(self.end[0], self.end[1], self.released_duration_s)
        return self.end

    def run(self, progress=None) -> tuple[str, str]:
        """Fly to the end (headless); ``progress(loop)`` is called once per block."""
        try:
            while self.end is None:
                self.advance(self.block_steps)
                if progress is not None:
                    progress(self)
            return self.finish()
        except BaseException:
            if self._thread is not None:  # nothing reaches the sinks after the error
                thread, self._thread = self._thread, None
                thread.close(drop=True)
            raise

    # -- internals ---------------------------------------------------------------------------
    def _apply(self, c: Controls) -> tuple:
        c = tuple(c.clipped())
        self.aircraft.set_controls(c)  # already within range: set_controls' clip is a no-op
        return c

    def _emit_events(self) -> None:
        for t, kind, detail in self.source.drain_events():
            self._to_sinks("on_event", t, kind, detail)

    def _to_sinks(self, method: str, *args) -> None:
        """``method(*args)`` of every sink, now or, with a sink thread, in its order."""
        if self._thread is not None:
            self._thread.put(self._call_sinks, method, args)
        else:
            self._call_sinks(method, args)

    def _call_sinks(self, method: str, args: tuple) -> None:
        for s in self.sinks:
            getattr(s, method)(*args)

    #: Time of the last truth row handed to the sinks, s.
    released_duration_s = 0.0
    #: where the duration came from, for the end detail: "scenario", or e.g. "--duration 30"
    duration_from = "scenario"

    def _flush(self, final: bool) -> None:
        """Take the buffered raw rows and controls, and have them released to the sinks
        (:meth:`_release`: now, or by the sink thread while the next block flies)."""
        rows = self._rows
        n = len(rows)
        usable = n if final else n - 1
        raw = rows.array() if usable else None
        controls = None
        if self._ctl_count:
            if self._fused is not None:
                controls = self._fused.ctls[: self._ctl_count].copy()
            else:
                runs = self._ctl_runs
                counts = np.fromiter([r[0] for r in runs], dtype=np.int64, count=len(runs))
                controls = np.repeat(np.array([r[1] for r in runs], dtype=float), counts, axis=0)
        job = (raw, usable, final, self._row0, controls, self.step - self._ctl_count, self.step)
        self._ctl_runs = []
        self._ctl_count = 0
        # keep the rows not yet used (the last one, for its successor's load factors)
        rows.drop(usable)
        self._row0 = self._row0 + usable
        if self._thread is not None:
            self._thread.put(self._release, *job, after_all=True)
        else:
            self._release(*job)

    def _release(self, raw, usable: int, final: bool, row0: int, controls, first_step: int, step: int) -> None:
        """Convert raw rows ``row0 ...`` to truth/IMU and hand a block to the sinks.

        JSBSim's load factors lag its state by one step, so the truth row of step ``s`` takes
        ``Nx, Ny, Nz`` from step ``s + 1``; the last buffered row waits for the next block
        (at the end of the flight it uses its own).
        """
        truth = imu = None
        if usable:
            # load factors of each row: the next row's (the last row of a flight: its own)
            n_next = raw[1:, NX : NX + 3]
            if final:
                n_next = np.concatenate([n_next, raw[-1:, NX : NX + 3]])
            div = self.imu_div
            if div == 1:
                t_raw, t_next, t_steps = raw[:usable], n_next, row0 + np.arange(usable)
            else:
                sel = np.arange((-row0) % div, usable, div)
                t_raw, t_next, t_steps = raw[sel], n_next[sel], row0 + sel
            if t_steps.size:
                truth, imu = self.synth.feed_raw(t_raw, t_steps * self.dt, t_next)
        pilot = None
        if controls is not None:
            pilot = {"time_s": np.arange(first_step, step) * self.dt, "controls": controls}
        if truth is not None:
            self.released_duration_s = float(truth["time_s"][-1])
        block = Block(truth=truth, imu=imu, pilot=pilot)
        if truth is not None or pilot is not None:
            for s in self.sinks:
                s.on_block(block)
