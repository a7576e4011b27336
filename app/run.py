"""Headless scripted flights: scenario -> aircraft + input source -> flight loop -> flight file."""

from __future__ import annotations

import dataclasses
import datetime as _dt
import gc
import os
import signal
import time
from pathlib import Path

import numpy as np

from flightnav.flightmodel.aircraft import Aircraft, jsbsim_version
from flightnav.flightmodel.imu import ImuSynthesizer

from .loop import Block, FlightLoop
from .progress import ProgressBar
from .seeds import SEED_STREAMS, derive_seeds, flightnav_version  # noqa: F401  (re-exported)


def default_output(scenario_name: str) -> Path:
    """``$FLIGHTNAV_FLIGHTS_DIR`` or ``./flights``, with a timestamped name."""
    base = Path(os.environ.get("FLIGHTNAV_FLIGHTS_DIR", "flights"))
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return base / f"{scenario_name}-{stamp}.h5"


def make_source(scenario, seeds: dict[str, int]):
    """The input source a scenario's ``[pilot]`` section asks for."""
    from flightnav.flightmodel import input_sources as S
    from flightnav.flightmodel import pilot as P

    spec = scenario.pilot
    if spec.kind == "maneuvers":
        return P.VirtualPilot(
            spec.maneuvers,
            repeat=spec.repeat,
            tremor=spec.tremor,
            rng=np.random.default_rng(seeds["pilot"]),
            aircraft=scenario.aircraft,
        )
    if spec.kind == "stick":
        st = spec.stick
        return S.ScriptedStick(st.time_s, roll=st.roll, pitch=st.pitch, rudder=st.rudder, throttle=st.throttle,
                               interpolation=st.interpolation)
    return S.HandsOff()


class FlightFileSink:
    """Loop sink writing the flight file as it flies (a journal record every block: half a second
    of flight in a headless run)."""

    def __init__(self, writer):
        self.writer = writer
        self.path: Path | None = None

    def on_block(self, block: Block) -> None:
        self.writer.append(truth=block.truth, imu=block.imu, pilot=block.pilot)
        self.writer.flush()

    def on_event(self, time_s: float, kind: str, detail: str) -> None:
        self.writer.add_event(time_s, kind, detail)

    def on_end(self, reason: str, detail: str, duration_s: float) -> None:
        self.path = self.writer.close(reason, detail, duration_s)


def flight_header(scenario, seeds: dict[str, int]) -> dict:
    """The flight file's header for a scenario: ``meta``, ``initial``, ``seeds``, ``imu_attrs``
    keyword arguments of :class:`app.flightfile.FlightWriter` (all but ``pilot_source``)."""
    meta = {
        "flightnav_version": flightnav_version(),
        "jsbsim_version": jsbsim_version(),
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "aircraft": scenario.aircraft,
        "sim_rate_hz": scenario.rates.sim_hz,
        "imu_rate_hz": scenario.rates.imu_hz,
        "pilot_rate_hz": scenario.rates.pilot_hz,
        "scenario_name": scenario.name,
        "scenario_toml": scenario.text,
        "seed": int(scenario.seed),
    }
    initial = {k: (int(v) if isinstance(v, bool) else float(v)) for k, v in dataclasses.asdict(scenario.initial).items()}
    return {"meta": meta, "initial": initial, "seeds": dict(seeds),
            "imu_attrs": {"method": ImuSynthesizer.method, "pairing": ImuSynthesizer.pairing}}


def fly_scenario(scenario, output: Path, *, progress: bool = True, background_writer: bool = True, block_steps: int | None = None,
                 overwrite: bool = False, writer_process=None):
    """Fly a scenario headless and save its flight file.

    ``overwrite``: replace a file at ``output`` when the flight ends; without it a file found
    there then (one that appeared while flying) is kept and the flight saved as ``NAME-2.h5``.
    ``writer_process``: the background writer's child, started earlier for ``output``
    (:class:`~flightnav.app.flightfile.WriterProcess`; ``flightnav run`` starts it first thing).

    Returns
    -------
    path : Path
        The finished flight file (``output``, or the other name above).
    end : (reason, detail)
    stats : dict
        ``wall_s``, ``sim_s``, ``steps``.
    """
    # a signal while setting up (before the loop can end cleanly) leaves no file behind
    pending: list[int] = []
    old = {s: signal.signal(s, lambda signum, frame: pending.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _fly(scenario, output, pending, progress=progress, background_writer=background_writer,
                    block_steps=block_steps, overwrite=overwrite, writer_process=writer_process)
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _fly(scenario, output: Path, pending: list[int], *, progress, background_writer, block_steps, overwrite, writer_process):
    from .flightfile import BackgroundFlightWriter, FlightWriter

    if pending:
        raise KeyboardInterrupt
    seeds = derive_seeds(scenario.seed)
    source = make_source(scenario, seeds)
    header = dict(**flight_header(scenario, seeds), pilot_source=getattr(source, "name", "pilot"), overwrite=overwrite)
    # the writer first: its child's start and the .part's creation run on another core while
    # JSBSim loads and trims the aircraft; if that fails, the writer is discarded (no file)
    if background_writer:
        writer = BackgroundFlightWriter(output, **header, wait=False, process=writer_process)
    else:
        writer = FlightWriter(output, **header)
    try:
        aircraft = Aircraft(scenario.aircraft, scenario.rates.sim_hz)
        aircraft.initialize(scenario.initial, trim=scenario.trim, freeze_fuel=scenario.freeze_fuel)
    except BaseException:
        writer.discard()
        raise
    sink = FlightFileSink(writer)
    loop = FlightLoop(
        aircraft,
        source,
        imu_rate_hz=scenario.rates.imu_hz,
        pilot_rate_hz=scenario.rates.pilot_hz,
        duration_s=scenario.duration_s,
        sinks=[sink],
        # a compiled flight hands its blocks to the writer from a thread beside it, in blocks
        # of half a second: a kill still loses at most one second of flight (FlightLoop)
        block_steps=block_steps or (scenario.rates.sim_hz // 2 if background_writer else None),
        background=background_writer,
    )
    if "duration_s" in scenario.overrides:
        loop.duration_from = f"--duration {scenario.duration_s:g}"
    loop.mark("start", f"{scenario.name}: {scenario.aircraft}, {scenario.duration_s:.0f} s")
    bar = ProgressBar(scenario.duration_s, enabled=progress)
    if pending:  # signalled while the writer started: end at once, the file saved as for any signal
        loop.stop("interrupted", f"signal {signal.Signals(pending[0]).name}")

    def on_signal(signum, frame):  # Ctrl-C / kill: end the flight cleanly, keep the file
        loop.stop("interrupted", f"signal {signal.Signals(signum).name}")

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    # everything allocated so far (modules, JSBSim wrapper, numba dispatchers) lives for the
    # whole run: keep it out of the collector's full passes over a 5-hour flight. No full
    # collection first: it would take 0.03 s to find some 50 objects of garbage among 120,000
    gc.freeze()
    t0 = time.perf_counter()
    try:
        try:
            end = loop.run(progress=bar)
        finally:
            bar.done()
    except BaseException:
        writer.abort()
        raise
    finally:
        gc.unfreeze()
    wall = time.perf_counter() - t0
    return sink.path, end, {"wall_s": wall, "sim_s": loop.released_duration_s, "steps": loop.step}
