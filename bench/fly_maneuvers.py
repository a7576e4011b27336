"""Fly a scenario's maneuver list with the virtual pilot and print what each maneuver did.

A check of ``flightmodel.pilot.VirtualPilot`` on its own: no flight loop, no IMU, no file.
It loads the scenario TOML with ``tomllib``, parses ``[[pilot.maneuvers]]`` with
``parse_maneuver``, initializes ``Aircraft`` from ``[initial]`` and ``[rates]``, and steps it
at the simulation rate with the pilot called every ``sim_hz / pilot_hz`` steps. It prints
one line per maneuver (start time, duration, type, state at its end), the end reason (the
scenario duration, or an ``Aircraft.end_reason``), the min/max of altitude, airspeed, bank,
pitch and load factor, and the cost per step.

    python bench/fly_maneuvers.py assets/scenarios/paper.toml
    python bench/fly_maneuvers.py assets/scenarios/paper.toml --duration 1800

The pilot's noise stream is seeded like ``flightnav run`` does (stream "pilot" of the
scenario's master seed, ``numpy.random.SeedSequence([seed, 0])``), so the stick noise is
the same as in a full run of that scenario.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import tomllib
from pathlib import Path

os.environ.setdefault("JSBSIM_DEBUG", "0")

import numpy as np  # noqa: E402

from flightnav.flightmodel.aircraft import Aircraft, InitialConditions  # noqa: E402
from flightnav.flightmodel.maneuvers import parse_maneuver  # noqa: E402
from flightnav.flightmodel.pilot import VirtualPilot  # noqa: E402


def pilot_seed(master: int) -> int:
    """Seed of the "pilot" stream (index 0), as ``app.run.derive_seeds`` computes it."""
    return int(np.random.SeedSequence([int(master), 0]).generate_state(1, np.uint32)[0])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", type=Path, help="scenario TOML file with [pilot] kind = 'maneuvers'")
    ap.add_argument("--duration", type=float, default=None, help="seconds to fly (default: the scenario's duration_s)")
    ap.add_argument("--quiet", action="store_true", help="only the summary, not one line per maneuver")
    args = ap.parse_args(argv)

    data = tomllib.loads(args.scenario.read_text())
    pilot = data.get("pilot", {})
    if pilot.get("kind") != "maneuvers":
        print(f"{args.scenario}: [pilot] kind is {pilot.get('kind')!r}, not 'maneuvers'", file=sys.stderr)
        return 2
    maneuvers = [parse_maneuver(t, where=f"pilot.maneuvers[{i}]") for i, t in enumerate(pilot.get("maneuvers", []))]
    rates = data.get("rates", {})
    sim_hz = int(rates.get("sim_hz", 200))
    pilot_hz = int(rates.get("pilot_hz", 25))
    div = sim_hz // pilot_hz
    ini = data.get("initial", {})
    name = data.get("aircraft", "c172p")
    duration = float(args.duration if args.duration is not None else data["duration_s"])

    ac = Aircraft(name, sim_hz)
    ic = InitialConditions(
        lat_rad=math.radians(ini.get("lat_deg", 0.0)),
        lon_rad=math.radians(ini.get("lon_deg", 0.0)),
        alt_m=float(ini.get("alt_m", 1000.0)),
        heading_rad=math.radians(ini.get("heading_deg", 0.0)),
        airspeed_m_s=float(ini.get("airspeed_m_s", 50.0)),
        pitch_rad=math.radians(ini.get("pitch_deg", 0.0)),
        roll_rad=math.radians(ini.get("roll_deg", 0.0)),
        on_ground=bool(ini.get("on_ground", False)),
    )
    trim = ac.initialize(ic, trim=bool(ini.get("trim", True)), freeze_fuel=bool(data.get("freeze_fuel", True)))
    src = VirtualPilot(
        maneuvers,
        repeat=bool(pilot.get("repeat", False)),
        tremor=float(pilot.get("tremor", 0.0)),
        rng=np.random.default_rng(pilot_seed(data.get("seed", 0))),
        aircraft=name,
    )
    print(f"{args.scenario.name}: {name}, {len(maneuvers)} maneuvers, {duration:.0f} s at {sim_hz} Hz, pilot {pilot_hz} Hz, "
          f"tremor {src.tremor}")

    row = ac.sample()
    st = ac.state(row)
    src.reset(trim, st)
    total = int(round(duration * sim_hz))
    lo = {"h": math.inf, "V": math.inf, "roll": math.inf, "pitch": math.inf, "nz": math.inf}
    hi = {k: -math.inf for k in lo}
    t_lo, t_hi = dict.fromkeys(lo, 0.0), dict.fromkeys(lo, 0.0)
    current = None
    end = ("duration", f"flew {duration:.0f} s")
    t_pilot = 0.0
    t0 = time.perf_counter()

    def state_text(s):
        return (f"h {s.h_m:7.1f} m  hdg {math.degrees(s.heading_rad) % 360:5.1f}  V {s.airspeed_m_s:5.1f} m/s  "
                f"vs {s.climb_rate_m_s:5.2f}  bank {math.degrees(s.roll_rad):6.1f}")

    def close(s):
        if current is not None:
            i, start, desc = current
            print(f"{i:3d} {start:8.1f} {s.t_s - start:7.1f}  {desc:<58.58s} | end: {state_text(s)}")

    k = 0
    step = ac.step
    while k < total:
        if k % div == 0:
            st = ac.state(row)
            why = ac.end_reason(st)
            if why is not None:
                end = why
                break
            c0 = time.perf_counter()
            c = src.controls(st)
            t_pilot += time.perf_counter() - c0
            ac.set_controls(c)
            for v, key in ((st.h_m, "h"), (st.airspeed_m_s, "V"), (math.degrees(st.roll_rad), "roll"),
                           (math.degrees(st.pitch_rad), "pitch"), (st.nz, "nz")):
                if v < lo[key]:
                    lo[key], t_lo[key] = v, st.t_s
                if v > hi[key]:
                    hi[key], t_hi[key] = v, st.t_s
            for t, kind, detail in src.drain_events():
                if kind == "maneuver":
                    if not args.quiet:
                        close(st)
                    current = (src.index, t, detail)
                elif not args.quiet:
                    print(f"    {t:8.1f} {kind}: {detail}")
        row = step()
        k += 1
    wall = time.perf_counter() - t0
    st = ac.state(row)
    if not args.quiet:
        close(st)
    done = src.index >= len(maneuvers)
    where = "completed" if done else f"at #{src.index} of {len(maneuvers)}"
    print(f"end: {end[0]} ({end[1]}) at {st.t_s:.1f} s; maneuver list {where}")
    for key, what, unit, fmt in (("h", "altitude", "m", ".0f"), ("V", "airspeed", "m/s", ".1f"), ("roll", "bank", "deg", ".1f"),
                                 ("pitch", "pitch", "deg", ".1f"), ("nz", "load factor", "g", ".2f")):
        print(f"{what:>12s} {lo[key]:{fmt}} to {hi[key]:{fmt}} {unit}  (min at {t_lo[key]:.0f} s, max at {t_hi[key]:.0f} s)")
    ticks = max(1, (k + div - 1) // div)
    print(f"wall {wall:.1f} s for {k} steps: {wall / max(k, 1) * 1e6:.2f} us/step, pilot {t_pilot / ticks * 1e6:.1f} us/call")
    return 0 if end[0] == "duration" else 1


if __name__ == "__main__":
    sys.exit(main())
