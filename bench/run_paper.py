"""Benchmark: fly the paper scenario through the whole pipeline vs bare JSBSim stepping.

Both are measured in the same invocation, alternating, and the medians of ``--repeat`` runs
are reported: wall time of ``flightnav run`` (JSBSim, virtual pilot, truth conversion, IMU
synthesis and flight-file writing in its background process), wall time of bare
``FGFDMExec.run()`` for the same aircraft and simulated time, their ratio (issue 12's goal 1.3),
peak memory of the run (main process and writer process; target < 1 GB) and file size; also
the flight loop alone (pilot, truth conversion, IMU synthesis, no file) as a ratio to bare, to
show what the file writing adds.

    python bench/run_paper.py                 # the full 18,000 s paper flight, 3 repeats
    python bench/run_paper.py --duration 600 --repeat 1

Each pipeline run is a fresh ``flightnav run`` subprocess so its peak RSS is its own.

``--baseline DIR`` also runs ``flightnav run`` of another checkout (DIR holds it as
``DIR/flightnav``, e.g. ``git worktree add /tmp/base/flightnav REV``), in the same repeats,
alternating: the before and after of a change from one invocation, and checks that both wrote
the same rows. A short untimed run of each checkout comes first (its numba and bytecode caches
filled, as on a user's machine after the first run); each timed run starts without the last
one's output file (deleting it is not the run's cost).

    python bench/run_paper.py --duration 3600 --repeat 5 --baseline /tmp/base
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("JSBSIM_DEBUG", "0")

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, resource, sys, time
from flightnav.app.cli import main
t0 = time.perf_counter()
rc = main(["run", sys.argv[1], "-o", sys.argv[2], "--duration", sys.argv[3], "--quiet", "--force"])
wall = time.perf_counter() - t0
self_kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
child_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
print("BENCH " + json.dumps({"rc": rc, "wall_s": wall, "rss_main_mb": self_kb / 1024, "rss_writer_mb": child_kb / 1024}))
"""

LOOP_ONLY = r"""
import json, resource, sys, time
from flightnav.app.scenario import load_scenario
from flightnav.app.run import derive_seeds, make_source
from flightnav.app.loop import FlightLoop
from flightnav.flightmodel.aircraft import Aircraft
sc = load_scenario(sys.argv[1]).with_overrides(duration_s=float(sys.argv[2]))
ac = Aircraft(sc.aircraft, sc.rates.sim_hz)
ac.initialize(sc.initial, trim=sc.trim, freeze_fuel=sc.freeze_fuel)
loop = FlightLoop(ac, make_source(sc, derive_seeds(sc.seed)), sc.rates.imu_hz, sc.rates.pilot_hz, sc.duration_s, sinks=[])
t0 = time.perf_counter()
loop.run()
print("BENCH " + json.dumps({"wall_s": time.perf_counter() - t0}))
"""

BARE = r"""
import json, math, sys, time
from flightnav.app.scenario import load_scenario
from flightnav.flightmodel.aircraft import Aircraft
sc = load_scenario(sys.argv[1]).with_overrides(duration_s=float(sys.argv[2]))
ac = Aircraft(sc.aircraft, sc.rates.sim_hz)
ac.initialize(sc.initial, trim=sc.trim, freeze_fuel=sc.freeze_fuel)
run = ac.fdm.run
n = int(round(sc.duration_s * sc.rates.sim_hz))
t0 = time.perf_counter()
for _ in range(n):
    run()
print("BENCH " + json.dumps({"wall_s": time.perf_counter() - t0, "steps": n}))
"""


def _child(code: str, *args: str, tree: Path | None = None) -> dict:
    for a in args:  # the last repeat's file goes first, untimed: on a mount with online
        if a.endswith(".h5"):  # discard, freeing a 139 MB file takes 0.03-0.06 s
            Path(a).unlink(missing_ok=True)
    # as installed software runs: with its bytecode cached (a PYTHONDONTWRITEBYTECODE=1 shell
    # would have every run compile the modules' source again, 0.06 s)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    if tree is not None:
        env["PYTHONPATH"] = str(tree)
    out = subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT if tree is None else tree, capture_output=True,
                         text=True, env=env)
    for line in out.stdout.splitlines():
        if line.startswith("BENCH "):
            return json.loads(line[6:])
    raise SystemExit(f"benchmark child failed:\n{out.stdout}\n{out.stderr}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--duration", type=float, default=None, help="seconds (default: the scenario's)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    ap.add_argument("--baseline", type=Path, help="a folder holding another checkout as DIR/flightnav: its run beside this one's")
    args = ap.parse_args()
    if args.baseline is not None and not (args.baseline / "flightnav" / "__init__.py").is_file():
        raise SystemExit(f"--baseline {args.baseline}: no flightnav checkout at {args.baseline / 'flightnav'}; "
                         "make one with git worktree add DIR/flightnav REV")
    from flightnav.app.scenario import load_scenario

    sc = load_scenario(args.scenario)
    duration = args.duration or sc.duration_s
    runs, bares, base = [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.h5"
        # a short run of each checkout first: its numba and bytecode caches filled, as after
        # a first run on a user's machine
        _child(CHILD, args.scenario, str(Path(tmp) / "warm.h5"), "5")
        if args.baseline is not None:
            _child(CHILD, args.scenario, str(Path(tmp) / "warm.h5"), "5", tree=args.baseline)
        for i in range(args.repeat):
            bares.append(_child(BARE, args.scenario, str(duration)))
            lo = _child(LOOP_ONLY, args.scenario, str(duration))
            r = _child(CHILD, args.scenario, str(out), str(duration))
            r["loop_only_wall_s"] = lo["wall_s"]
            r["file_mb"] = out.stat().st_size / 1e6
            runs.append(r)
            line = ""
            if args.baseline is not None:
                b = _child(CHILD, args.scenario, str(Path(tmp) / "baseline.h5"), str(duration), tree=args.baseline)
                base.append(b)
                line = f"; baseline {b['wall_s']:.1f} s, ratio {b['wall_s'] / bares[-1]['wall_s']:.2f}"
            print(f"run {i + 1}: pipeline {r['wall_s']:.1f} s, bare JSBSim {bares[-1]['wall_s']:.1f} s, "
                  f"ratio {r['wall_s'] / bares[-1]['wall_s']:.2f} (loop alone, no file: {r['loop_only_wall_s'] / bares[-1]['wall_s']:.2f}), "
                  f"rss main {r['rss_main_mb']:.0f} MB writer {r['rss_writer_mb']:.0f} MB, "
                  f"file {r['file_mb']:.0f} MB, exit {r['rc']}{line}", flush=True)
        same = None
        if args.baseline is not None:
            import h5py
            import numpy as np

            with h5py.File(out, "r") as a, h5py.File(Path(tmp) / "baseline.h5", "r") as b:
                same = all(np.array_equal(a[g][k][...], b[g][k][...]) for g in ("truth", "imu", "pilot") for k in a[g])
    med = statistics.median
    res = {
        "scenario": args.scenario,
        "duration_s": duration,
        "repeats": args.repeat,
        "pipeline_wall_s": med(r["wall_s"] for r in runs),
        "bare_jsbsim_wall_s": med(b["wall_s"] for b in bares),
        "ratio": med(r["wall_s"] / b["wall_s"] for r, b in zip(runs, bares, strict=True)),
        "loop_only_ratio": med(r["loop_only_wall_s"] / b["wall_s"] for r, b in zip(runs, bares, strict=True)),
        "peak_rss_main_mb": max(r["rss_main_mb"] for r in runs),
        "peak_rss_writer_mb": max(r["rss_writer_mb"] for r in runs),
        "file_mb": runs[-1]["file_mb"],
        **({} if args.baseline is None else {
            "baseline": str(args.baseline),
            "baseline_wall_s": med(b["wall_s"] for b in base),
            "baseline_ratio": med(b["wall_s"] / c["wall_s"] for b, c in zip(base, bares, strict=True)),
            "pipeline_over_baseline": med(r["wall_s"] / b["wall_s"] for r, b in zip(runs, base, strict=True)),
            "same_rows_as_baseline": same}),
        "cpu": os.cpu_count(),
        "when": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    print(json.dumps(res, indent=2))
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
