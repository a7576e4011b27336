"""Cost of the live loop (``flightnav fly``): CPU per simulated second, and the lag behind the clock.

1. **CPU per simulated second** of the live loop at the scenario's 200 Hz, headless and as fast
   as possible (the same :class:`app.live.FlySession` frames as the window, without drawing):
   JSBSim, IMU synthesis, the flight file, the pure SINS and the SINS/BDII filter on every
   20 ms block, and (unless ``--no-rrd``) the Rerun logging to an ``.rrd`` file. Reported:
   the process CPU (``time.process_time``: every thread, rerun's and numba's included), the
   flight-file writer child's CPU (``RUSAGE_CHILDREN``), and the navigation and viewer parts.
   Target: at most 25 % of one core, i.e. 0.25 s of CPU per simulated second. A baseline
   without navigation or viewer (``app.run.fly_scenario``, same 20 ms blocks) is shown too.
   The HUD's own cost per frame is ``bench/hud_cost.py`` (a few ms at 60 frames per second).
2. **Lag** in a ``--realtime`` headless run (default 60 s, paced at 1x by the wall clock,
   Rerun logging on): after each frame's steps, the simulated time behind the clock
   (:meth:`app.live.Pacer.lag`: what the clock owes plus the time the steps took). Target:
   largest lag under 20 ms. Also the lost time (stalls beyond 250 ms), and the frame rate.

    python bench/live_cost.py                      # 300 s of flight for the CPU, 60 s realtime
    python bench/live_cost.py --duration 120 --realtime-s 20 --no-rrd

The machine's load matters for the lag (other processes take the CPU away for tens of ms); the
load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("JSBSIM_DEBUG", "0")
ROOT = Path(__file__).resolve().parents[1]

SCRIPT = "script:" + str(ROOT / "assets" / "scenarios" / "maneuvers-short.toml")


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def cpu_run(duration: float, rrd: bool, tmp: Path) -> dict:
    from flightnav.app.live import FlyOptions, FlySession

    out = tmp / f"cost-{'rrd' if rrd else 'norrd'}.h5"
    opts = FlyOptions(input=SCRIPT, window=False, viewer=False, rrd=(tmp / "cost.rrd") if rrd else None,
                      duration_s=duration, output=out)
    s = FlySession(opts, log=lambda m: None, say=lambda m: None)
    s.start()  # aircraft trim, writer start, first blocks (kernels loaded): not part of the per-second cost
    t_first = s.flight.loop.time_s
    ch0 = _child_cpu()
    c0, w0 = time.process_time(), time.perf_counter()
    while s.frame():
        pass
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    f = s.flight
    sim = duration - t_first
    return {"sim_s": sim, "cpu": cpu / sim, "wall": wall, "writer": (_child_cpu() - ch0) / sim,
            "nav": f.nav.cpu_s / duration, "viewer": (f.feed.cpu_s / duration) if f.feed is not None else 0.0,
            "rtf": sim / wall}


def baseline_run(duration: float, tmp: Path) -> dict:
    from flightnav.app.live import BLOCK_S
    from flightnav.app.run import fly_scenario
    from flightnav.app.scenario import load_scenario

    sc = load_scenario(SCRIPT[len("script:"):]).with_overrides(duration_s=duration)
    ch0 = _child_cpu()
    c0 = time.process_time()
    _, _, stats = fly_scenario(sc, tmp / "baseline.h5", progress=False, block_steps=int(round(BLOCK_S * sc.rates.sim_hz)))
    cpu = time.process_time() - c0
    return {"cpu": cpu / duration, "writer": (_child_cpu() - ch0) / duration, "wall": stats["wall_s"]}


def realtime_run(seconds: float, rrd: bool, tmp: Path) -> dict:
    from flightnav.app.live import FlyOptions, FlySession

    opts = FlyOptions(input=SCRIPT, window=False, viewer=False, rrd=(tmp / "rt.rrd") if rrd else None,
                      duration_s=seconds, realtime=True, output=tmp / "rt.h5")
    s = FlySession(opts, log=lambda m: None, say=lambda m: None)
    c0, w0 = time.process_time(), time.perf_counter()
    s.run()
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    lags = sorted(s.lags)
    def p(q):
        return lags[min(len(lags) - 1, int(q * len(lags)))]
    return {"max": lags[-1], "p99": p(0.99), "p50": p(0.5), "mean": statistics.fmean(lags), "frames": s.frames,
            "fps": s.frames / wall, "lost": s.results[0].lost_s, "wall": wall, "cpu_frac": cpu / wall,
            "over_20ms": sum(1 for x in lags if x >= 0.020)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=300.0, help="simulated seconds of the CPU measurement (default 300)")
    ap.add_argument("--realtime-s", type=float, default=60.0, help="length of the paced run, s (default 60; 0 skips it)")
    ap.add_argument("--no-rrd", action="store_true", help="no Rerun logging")
    a = ap.parse_args(argv)
    rrd = not a.no_rrd
    try:
        import flightnav.app.viewer  # noqa: F401
    except Exception as exc:  # rerun missing: measure without it
        print(f"no viewer ({exc}); measuring without Rerun logging")
        rrd = False
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        base = baseline_run(min(a.duration, 300.0), tmp)
        print(f"baseline (JSBSim 200 Hz + IMU synthesis + flight file, no navigation): "
              f"{base['cpu'] * 1e3:6.1f} ms CPU per simulated s (+ writer child {base['writer'] * 1e3:.1f} ms)")
        for with_rrd in ([False, True] if rrd else [False]):
            r = cpu_run(a.duration, with_rrd, tmp)
            total = r["cpu"] + r["writer"]
            print(f"live loop, navigation{' + Rerun .rrd' if with_rrd else ''}: {r['cpu'] * 1e3:6.1f} ms CPU per simulated s "
                  f"(navigation {r['nav'] * 1e3:.1f}, viewer {r['viewer'] * 1e3:.1f}) + writer child {r['writer'] * 1e3:.1f} ms "
                  f"= {100 * total:.1f} % of one core at 1x (target <= 25 %); {r['rtf']:.0f}x real time as fast as possible")
        if a.realtime_s > 0:
            r = realtime_run(a.realtime_s, rrd, tmp)
            print(f"--realtime {a.realtime_s:.0f} s{' with Rerun .rrd' if rrd else ''}: lag behind the clock after each frame "
                  f"max {r['max'] * 1e3:.2f} ms (target < 20 ms), p99 {r['p99'] * 1e3:.2f} ms, median {r['p50'] * 1e3:.2f} ms, "
                  f"mean {r['mean'] * 1e3:.2f} ms; {r['over_20ms']} of {r['frames']} frames >= 20 ms; "
                  f"{r['fps']:.1f} frames/s; lost {r['lost']:.3f} s; CPU {100 * r['cpu_frac']:.1f} % of one core")
    print(f"load average {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
