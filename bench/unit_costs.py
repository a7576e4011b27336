"""Costs that unit tests used to assert: the Rerun viewer's feed, the virtual pilot's call, the SINS/BDII filter.

The tests assert what these compute; this measures what they cost, as medians of repeats and
ratios, each against the target the tests once asserted:

``viewer``
    CPU time (``time.process_time``: what other processes take is not counted) of feeding
    the synthetic 2-minute, 200 Hz flight of ``tests/test_viewer.py`` to a ``Viewer``
    recording to a ``.rrd`` (``app.demoflight.feed``, then ``close``), per simulated second.
    Target: under 50 ms per simulated second (5 % of a core at real time, a tenth of the live
    budget; docs/viewer.md gives the measured ~5 ms).
``pilot``
    Per-call cost of ``VirtualPilot.controls`` (a wobble with tremor, 500 recorded-like
    states replayed in a tight loop, as in ``tests/test_pilot.py``), CPU time. Target: under
    10 us per call (about 1 us: the compiled law). ``bench/pilot_cost.py`` measures it inside
    a flight loop too.
``filter``
    Wall and CPU time of ``SinsBdii.run`` (pure SINS + SINS/BDII filter, paper IMU, BDII and
    initial errors, the flight read in blocks of 2^18 increments as ``tests/test_integration.py``
    does) on the paper flight, excluding the reads, the sensor models and a warm-up run that
    loads the compiled kernels. Target: under 10 s for the 5-hour flight (scaled to the
    flight's length). The flight is ``--flight FILE``, or flown first (``flightnav run paper``,
    about 45 s for 5 hours; ``--filter-duration S`` flies a shorter one).

    python bench/unit_costs.py
    python bench/unit_costs.py --only viewer --only pilot --repeat 7
    python bench/unit_costs.py --only filter --flight paper.h5
    python bench/unit_costs.py --only filter --filter-duration 1800 --json costs.json

Exit status 0 when every measured figure meets its target, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("JSBSIM_DEBUG", "0")
ROOT = Path(__file__).resolve().parents[1]

VIEWER_TARGET_S_PER_SIM_S = 0.05
PILOT_TARGET_S_PER_CALL = 10e-6
FILTER_TARGET_S_PER_5H = 10.0
FIVE_HOURS_S = 5 * 3600.0

def viewer_cost(repeat: int, duration_s: float = 120.0, rate_hz: float = 200.0) -> dict:
    from flightnav.app import viewer as V
    from flightnav.app.demoflight import feed, synthetic_flight

    f = synthetic_flight(duration_s, rate_hz)
    cpu = []
    flushes = 0
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(repeat):
            path = Path(tmp) / f"flight{k}.rrd"
            v = V.Viewer(f["lat"][0], f["lon"][0], f["h"][0], rrd_path=path, recording_name="bench")
            c0 = time.process_time()
            feed(v, f)
            v.close()
            cpu.append((time.process_time() - c0) / duration_s)
            flushes = v.stats.flushes
            path.unlink()
    med = statistics.median(cpu)
    return {"per_sim_s": med, "min_per_sim_s": min(cpu), "flushes": flushes, "target": VIEWER_TARGET_S_PER_SIM_S,
            "met": med < VIEWER_TARGET_S_PER_SIM_S,
            "line": (f"viewer: CPU {med * 1e3:.2f} ms per simulated second (median of {repeat}; min {min(cpu) * 1e3:.2f}) "
                     f"= {100 * med:.2f} % of a core at real time; {flushes} flushes in {duration_s:g} s; "
                     f"target < {VIEWER_TARGET_S_PER_SIM_S * 1e3:g} ms: {'met' if med < VIEWER_TARGET_S_PER_SIM_S else 'NOT met'}")}

def _fake_state(t: float, **kw):
    """A level C172-like state at 55 m/s (tests/test_pilot.py's ``fake_state``)."""
    from flightnav.flightmodel.aircraft import AircraftState

    base = dict(
        t_s=t, lat_rad=0.5, lon_rad=-1.6, h_m=1000.0, v_n=(0.0, 55.0, 0.0), roll_rad=0.0, pitch_rad=0.004,
        heading_rad=0.0, p=0.0, q=0.0, r=0.0, nz=1.0, airspeed_m_s=55.0, calibrated_airspeed_m_s=52.4,
        alpha_rad=0.004, beta_rad=0.0, h_agl_m=1000.0,
    )
    base.update(kw)
    return AircraftState(**base)

def pilot_cost(repeat: int, calls: int = 500) -> dict:
    from flightnav.flightmodel.aircraft import Controls
    from flightnav.flightmodel.maneuvers import parse_maneuver
    from flightnav.flightmodel.pilot import VirtualPilot

    trim = Controls(0.0, 0.0, 0.0, 0.7)
    src = VirtualPilot([parse_maneuver({"type": "wobble", "duration_s": 1e6})], tremor=0.01)
    src.reset(trim, _fake_state(0.0))
    per_call = []
    t = 0.0
    for k in range(repeat + 1):  # the first pass warms up (compiled kernels, caches)
        states = []
        for i in range(calls):
            t += 0.04
            states.append(_fake_state(t, roll_rad=0.01 * math.sin(i), q=0.001 * i % 0.01))
        c0 = time.process_time()
        for s in states:
            src.controls(s)
        if k:
            per_call.append((time.process_time() - c0) / calls)
    med = statistics.median(per_call)
    ok = med < PILOT_TARGET_S_PER_CALL
    return {"per_call_s": med, "min_per_call_s": min(per_call), "target": PILOT_TARGET_S_PER_CALL, "met": ok,
            "line": (f"pilot: VirtualPilot.controls {med * 1e6:.2f} us per call (median of {repeat} x {calls}; "
                     f"min {min(per_call) * 1e6:.2f}) = {100 * med / 0.04:.3f} % of its 25 Hz period; "
                     f"target < {PILOT_TARGET_S_PER_CALL * 1e6:g} us: {'met' if ok else 'NOT met'}")}

def _fly_paper(out: Path, duration_s: float) -> Path:
    cmd = [sys.executable, "-m", "flightnav.app.cli", "run", "paper", "-o", str(out), "--quiet", "--force"]
    if duration_s < FIVE_HOURS_S:
        cmd += ["--duration", f"{duration_s:g}"]
    print(f"flying the paper scenario ({duration_s:g} s) for the filter ...", flush=True)
    subprocess.run(cmd, cwd=ROOT, check=True)
    return out

def _filter_once(flight: Path, warm_rows: int | None = None) -> tuple[float, float, float, int]:
    """(wall s, CPU s, flight s, updates) of SinsBdii.run over the flight (or its first ``warm_rows``)."""
    from flightnav.app.flightfile import open_flight
    from flightnav.nav import sensors as S
    from flightnav.nav.integration import SinsBdii

    imu_spec, gnss_spec = S.load_imu_spec("paper"), S.load_gnss_spec("paper")
    init_spec = S.load_initial_spec("paper")
    keys = ("time_s", "lat_rad", "lon_rad", "h_m", "v_n", "q_nb")
    block = 1 << 18
    wall = cpu = 0.0
    with open_flight(flight) as fl:
        ts = 1.0 / float(fl.attrs["imu_rate_hz"])
        n = fl.shape("imu/dtheta_b")[0]
        if warm_rows is not None:
            n = min(n, warm_rows)
        n -= n % 2
        t0 = {k: fl.read(f"truth/{k}", 0, 1) for k in keys}
        imu = S.ImuErrors(imu_spec, ts, S.sensor_seed(1, "imu"))
        rx = S.GnssReceiver(gnss_spec, S.sensor_seed(1, "gnss"))
        ini = S.draw_initial_errors(init_spec, S.sensor_seed(1, "initial")).apply(
            t0["lat_rad"][0], t0["lon_rad"][0], t0["h_m"][0], t0["v_n"][0], t0["q_nb"][0])
        f = SinsBdii(ini.lat, ini.lon, ini.h, ini.v_n, ini.q_nb, ts, imu_spec, init_spec, t0=float(t0["time_s"][0]))
        for i0 in range(0, n, block):
            i1 = min(n, i0 + block)
            tr = {k: fl.read(f"truth/{k}", i0, i1 + 1) for k in keys[:5]}
            dth, dv, _ = imu.apply(fl.read("imu/dtheta_b", i0, i1), fl.read("imu/dv_b", i0, i1))
            first = 0 if i0 == 0 else 1
            fx = rx.process(*(tr[k][first:] for k in keys[:5]))
            a, c = time.perf_counter(), time.process_time()
            f.run(dth, dv, fx)
            wall += time.perf_counter() - a
            cpu += time.process_time() - c
    return wall, cpu, n * ts, f.n_updates

def filter_cost(repeat: int, flight: Path | None, duration_s: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        if flight is None:
            flight = _fly_paper(Path(tmp) / "paper.h5", duration_s)
        _filter_once(flight, warm_rows=4 * 200 * 60)  # loads the compiled kernels
        runs = [_filter_once(flight) for _ in range(repeat)]
    wall = statistics.median(r[0] for r in runs)
    cpu = statistics.median(r[1] for r in runs)
    flown, updates = runs[0][2], runs[0][3]
    target = FILTER_TARGET_S_PER_5H * flown / FIVE_HOURS_S
    ok = wall < target
    return {"wall_s": wall, "cpu_s": cpu, "flight_s": flown, "updates": updates, "target_s": target, "met": ok,
            "line": (f"filter: SINS + SINS/BDII {wall:.2f} s wall, {cpu:.2f} s CPU (median of {repeat}) for "
                     f"{flown / 3600:.2f} h of flight ({updates} filter updates) = {flown / wall:.0f}x real time; "
                     f"target < {target:.2f} s ({FILTER_TARGET_S_PER_5H:g} s per 5 h): {'met' if ok else 'NOT met'}")}

def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", choices=("viewer", "pilot", "filter"),
                    help="measure only this (repeatable; default: all three)")
    ap.add_argument("--repeat", type=int, default=5, help="repeats of the viewer and pilot measurements (default 5)")
    ap.add_argument("--filter-repeat", type=int, default=3, help="repeats of the filter run (default 3)")
    ap.add_argument("--flight", type=Path, help="the paper flight for the filter (default: fly it)")
    ap.add_argument("--filter-duration", type=float, default=FIVE_HOURS_S,
                    help="seconds of the paper scenario to fly when --flight is not given (default 18000)")
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    a = ap.parse_args(argv)
    if a.repeat < 1 or a.filter_repeat < 1:
        ap.error("--repeat and --filter-repeat must be at least 1")
    if a.flight is not None and not a.flight.is_file():
        ap.error(f"--flight {a.flight}: no such file; give a flight file (flightnav run paper -o FILE)")
    which = a.only or ["viewer", "pilot", "filter"]
    res = {}
    if "viewer" in which:
        res["viewer"] = viewer_cost(a.repeat)
        print(res["viewer"]["line"], flush=True)
    if "pilot" in which:
        res["pilot"] = pilot_cost(a.repeat)
        print(res["pilot"]["line"], flush=True)
    if "filter" in which:
        res["filter"] = filter_cost(a.filter_repeat, a.flight, a.filter_duration)
        print(res["filter"]["line"], flush=True)
    if a.json:
        a.json.write_text(json.dumps({k: {n: v for n, v in r.items() if n != "line"} for k, r in res.items()}, indent=2))
    return 0 if all(r["met"] for r in res.values()) else 1

if __name__ == "__main__":
    sys.exit(main())
