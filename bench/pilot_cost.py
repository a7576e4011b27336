"""Cost of ``VirtualPilot.controls``: per call (hot and inside a flight loop) and the flight loop's ratio to bare JSBSim.

Three measurements, each repeated (runs of the different pilots alternate, so a slow patch
of a noisy machine hits them all) and reported as the median of the repeats:

``hot``
    Per-call cost, s, of ``controls`` replaying states recorded in a real flight of the
    scenario's maneuver list, in a tight loop (the code stays in the caches), in CPU time
    of the process (``time.process_time``: what other processes take is not counted).
``in-loop``
    Per-call cost, s, of ``controls`` inside a real flight loop (``Aircraft.state``,
    ``end_reason``, ``controls``, ``set_controls`` every 8th step of 200 Hz, JSBSim steps in
    between: the caches are cold), each call timed with ``time.perf_counter``; calls longer
    than ``PREEMPTED_S`` (the process was preempted; no call takes that long) are left
    out. The same timing around :class:`~flightmodel.input_sources.HandsOff` (a call that does
    nothing) is shown as the floor of the timing itself.
``loop ratio``
    CPU time of :class:`app.loop.FlightLoop` (IMU synthesis, no sinks) with the pilot (and
    with ``HandsOff``) over the CPU time of the same number of bare ``fdm.run()`` calls.

``--baseline FILE[:CLASS]`` adds another pilot class to compare with (default class
``VirtualPilot``), for instance a saved copy of an older ``flightmodel/pilot.py`` (the
pure-Python law as first written is in the repository's history, ``_ReferencePilot`` of
``tests/test_pilot.py`` before the golden traces replaced it). It must take
``VirtualPilot``'s constructor arguments.

    python bench/pilot_cost.py
    python bench/pilot_cost.py --baseline /tmp/pilot_before.py --repeats 7
    python bench/pilot_cost.py --duration 300 --skip-loop
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("JSBSIM_DEBUG", "0")
ROOT = Path(__file__).resolve().parents[1]

import numpy as np  # noqa: E402

from flightnav.flightmodel.aircraft import Aircraft  # noqa: E402
from flightnav.flightmodel.input_sources import HandsOff  # noqa: E402
from flightnav.flightmodel.pilot import VirtualPilot  # noqa: E402

SCENARIO = "paper"
SIM_HZ = 200
DIV = 8  # the pilot every 8th step: 25 Hz
PREEMPTED_S = 200e-6  # a timed call longer than this was preempted


def load_class(spec: str):
    """``FILE[:CLASS]`` -> the class (``VirtualPilot`` by default), the file loaded as a module."""
    path, _, cls = spec.partition(":")
    path = Path(path).resolve()
    mod_spec = importlib.util.spec_from_file_location(f"_baseline_{abs(hash(str(path)))}", path)
    mod = importlib.util.module_from_spec(mod_spec)
    sys.modules[mod_spec.name] = mod
    mod_spec.loader.exec_module(mod)
    return getattr(mod, cls or "VirtualPilot")


def scenario(duration_s: float):
    from flightnav.app.scenario import load_scenario

    return load_scenario(SCENARIO).with_overrides(duration_s=duration_s)


def pilot_seed() -> int:
    from flightnav.app.run import derive_seeds

    return derive_seeds(scenario(1.0).seed)["pilot"]


def new_pilot(cls, sc):
    spec = sc.pilot
    return cls(spec.maneuvers, repeat=spec.repeat, tremor=spec.tremor,
               rng=np.random.default_rng(pilot_seed()), aircraft=sc.aircraft)


def new_aircraft(sc) -> Aircraft:
    ac = Aircraft(sc.aircraft, SIM_HZ)
    ac.initialize(sc.initial, trim=sc.trim, freeze_fuel=sc.freeze_fuel)
    return ac


def fly(source, sc, duration_s: float, timed: bool = False):
    """A small flight loop; returns (trim, states, controls, (seconds inside controls(),
    calls timed, calls left out as preempted)) (the last only if ``timed``)."""
    ac = new_aircraft(sc)
    trim = ac.trim_controls
    row = ac.sample()
    source.reset(trim, ac.state(row))
    states, controls = [], []
    spent = 0.0
    n_timed = n_out = 0
    clock = time.perf_counter
    sink = [].append
    call = source.controls
    for _ in range(int(round(duration_s * SIM_HZ)) // DIV):
        st = ac.state(row)
        if ac.end_reason(st) is not None:
            break
        if timed:
            t0 = clock()
            c = call(st)
            dt = clock() - t0
            if dt < PREEMPTED_S:
                spent += dt
                n_timed += 1
            else:
                n_out += 1
        else:
            c = call(st)
            states.append(st)
            controls.append(c)
        ac.set_controls(c)
        source.drain_events()
        row = ac.run_steps(DIV, sink)
    return trim, states, controls, (spent, n_timed, n_out)


def hot_cost(cls, sc, trim, states) -> float:
    """Seconds per call replaying ``states`` into a fresh pilot."""
    p = new_pilot(cls, sc)
    p.reset(trim, states[0])
    call = p.controls
    t0 = time.process_time()
    for s in states:
        call(s)
    return (time.process_time() - t0) / len(states)


def loop_ratios(sc, duration_s: float, sources: dict) -> dict:
    """FlightLoop CPU time over bare ``fdm.run()`` for each source factory (one run each)."""
    from flightnav.app.loop import FlightLoop

    clock = time.process_time
    ac = new_aircraft(sc)
    run = ac.fdm.run
    n = int(round(duration_s * SIM_HZ))
    t0 = clock()
    for _ in range(n):
        run()
    bare = clock() - t0
    out = {"bare_s_per_step": bare / n}
    for name, make in sources.items():
        ac = new_aircraft(sc)
        loop = FlightLoop(ac, make(), SIM_HZ, SIM_HZ // DIV, duration_s, sinks=[])
        t0 = clock()
        loop.run()
        out[name] = (clock() - t0) / bare
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0, help="s flown for the per-call costs (default 600)")
    ap.add_argument("--loop-duration", type=float, default=60.0, help="s flown per FlightLoop run (default 60)")
    ap.add_argument("--repeats", type=int, default=5, help="repeats of the per-call measurements (default 5)")
    ap.add_argument("--loop-repeats", type=int, default=15, help="repeats of the FlightLoop runs (default 15)")
    ap.add_argument("--baseline", default=None, help="FILE[:CLASS] of another pilot to compare with")
    ap.add_argument("--skip-loop", action="store_true", help="no FlightLoop ratio")
    args = ap.parse_args(argv)

    classes = {"new": VirtualPilot}
    if args.baseline:
        classes["baseline"] = load_class(args.baseline)
    sc = scenario(max(args.duration, args.loop_duration))

    # warm up (numba compile or cache load, JSBSim's first flight) and record the states
    trim, states, ref_controls, _ = fly(new_pilot(VirtualPilot, sc), sc, args.duration)
    for name, cls in classes.items():
        _t, _s, ctl, _ = fly(new_pilot(cls, sc), sc, min(args.duration, 20.0))
        same = ctl == ref_controls[:len(ctl)]
        print(f"{name}: {cls.__module__}.{cls.__qualname__}; first 20 s of controls identical to new: {same}")
    print(f"{len(states)} pilot ticks recorded ({args.duration:.0f} s of '{SCENARIO}')")

    hot = {k: [] for k in classes}
    inloop = {k: [] for k in classes}
    inloop["hands-off (timing floor)"] = []
    left_out = 0
    for rep in range(args.repeats):
        for name, cls in classes.items():
            hot[name].append(hot_cost(cls, sc, trim, states))
        for name, src in [(n, lambda c=c: new_pilot(c, sc)) for n, c in classes.items()] + [
                ("hands-off (timing floor)", HandsOff)]:
            _t, _s, _c, (spent, n_timed, n_out) = fly(src(), sc, args.duration, timed=True)
            inloop[name].append(spent / n_timed)
            left_out += n_out
        print(f"  repeat {rep + 1}/{args.repeats}: hot " +
              ", ".join(f"{k} {v[-1] * 1e6:.2f}" for k, v in hot.items()) + " µs; in loop " +
              ", ".join(f"{k} {v[-1] * 1e6:.2f}" for k, v in inloop.items()) + " µs", flush=True)

    med = statistics.median
    print("\nper call of controls(), median of", args.repeats, "repeats:")
    for name in classes:
        print(f"  {name:10s} hot {med(hot[name]) * 1e6:6.2f} µs   in loop {med(inloop[name]) * 1e6:6.2f} µs")
    print(f"  {'hands-off':10s}            in loop {med(inloop['hands-off (timing floor)']) * 1e6:6.2f} µs (timing floor)")
    print(f"  ({left_out} of {args.repeats * len(inloop) * len(states)} timed calls left out as preempted)")
    if "baseline" in classes:
        print(f"  baseline / new: hot {med(hot['baseline']) / med(hot['new']):.2f}x, "
              f"in loop {med(inloop['baseline']) / med(inloop['new']):.2f}x")

    if not args.skip_loop:
        lsc = scenario(args.loop_duration)
        sources = {"hands-off": HandsOff}
        for name, cls in classes.items():
            sources[f"pilot {name}"] = (lambda c=cls: new_pilot(c, lsc))
        loop_ratios(scenario(5.0), 5.0, sources)  # warm up (the IMU synthesis's numba kernels)
        ratios: dict[str, list] = {}
        for rep in range(args.loop_repeats):
            r = loop_ratios(lsc, args.loop_duration, sources)
            for k, v in r.items():
                ratios.setdefault(k, []).append(v)
            print(f"  loop repeat {rep + 1}/{args.loop_repeats}: bare {r['bare_s_per_step'] * 1e6:.2f} µs/step; " +
                  ", ".join(f"{k} {r[k]:.3f}" for k in sources), flush=True)
        print(f"\nFlightLoop / bare fdm.run(), CPU time over {args.loop_duration:.0f} s, median of {args.loop_repeats}:")
        print(f"  bare JSBSim {med(ratios['bare_s_per_step']) * 1e6:.2f} µs per step")
        for k in sources:
            print(f"  {k:16s} {med(ratios[k]):.3f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
