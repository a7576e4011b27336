"""Benchmark: replays of the paper flight through SINS and SINS/BDII, and a Monte Carlo campaign.

Reports, in one invocation:

* the wall time of a replay of the 5-hour, 200 Hz paper flight through the pure SINS and the
  SINS/BDII filter (median of ``--repeat``), excluding start-up (imports and numba cache
  loading, timed separately), with the paper's sensors (target: at most 5 s), and its parts;
* its accuracy: SINS/BDII against the receiver's own horizontal error, first and last hour;
* error-free sensors on the same flight (issue 3: horizontal error under 1 m after 5 h);
* a Monte Carlo campaign of ``--runs`` runs (default 30) of a 30-minute maneuvering flight
  (the paper scenario's first 30 minutes) on ``--workers`` processes: runs per minute, peak
  memory, and the filter's consistency (average NEES in its 95% band after convergence,
  target at least 90% of the epochs).

    python bench/replay_paper.py                       # flies the flights it needs into a temp dir
    python bench/replay_paper.py --flight paper5h.h5 --mc-flight paper30min.h5
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("JSBSIM_DEBUG", "0")


def _fly(out: Path, duration: float | None) -> Path:
    cmd = [sys.executable, "-m", "flightnav.app.cli", "run", "paper", "-o", str(out), "--quiet", "--force"]
    if duration:
        cmd += ["--duration", str(duration)]
    subprocess.run(cmd, cwd=ROOT, check=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flight", type=Path, help="the 5-hour paper flight (default: fly it)")
    ap.add_argument("--mc-flight", type=Path, help="a 30-minute flight for the Monte Carlo (default: fly it)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--runs", type=int, default=30)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        flight = args.flight or _fly(Path(tmp) / "paper5h.h5", None)
        mc_flight = args.mc_flight or _fly(Path(tmp) / "paper30.h5", 1800)
        t0 = time.perf_counter()
        import flightnav.app.replay as R  # noqa: E402  (start-up: imports, filterpy, numba caches)
        import flightnav.nav.integration  # noqa: F401,E402

        R.replay(mc_flight, R.ReplaySettings(imu="ideal"))  # loads every compiled kernel
        startup = time.perf_counter() - t0
        walls, res = [], None
        for _ in range(args.repeat):
            t = time.perf_counter()
            res = R.replay(flight, R.ReplaySettings())
            walls.append(time.perf_counter() - t)
        s = res.summary
        ep = res.runs[0].ep
        hour = 3600.0
        t_ep = ep["t"]
        import numpy as np

        from flightnav.nav import earth
        from flightnav.nav import errorstate as E

        R_M, R_N = earth.radii(res.lat_rad)
        e_h = np.hypot(ep["err"][:, E.DLON] * (R_N + res.h_m) * np.cos(res.lat_rad), ep["err"][:, E.DLAT] * (R_M + res.h_m))
        first = float(np.sqrt(np.mean(e_h[(t_ep > 300) & (t_ep < hour)] ** 2)))
        last = float(np.sqrt(np.mean(e_h[t_ep > t_ep[-1] - hour] ** 2)))
        ideal = R.replay(flight, R.ReplaySettings(imu="ideal", baro="ideal", initial_errors="none", filter="none",
                                                   vertical="height-aid"))
        t = time.perf_counter()
        # a consistency check draws every random input, the initial errors too: the paper
        # scenario's own initial errors are fixed, so the Monte Carlo takes the random default ones
        mc = R.replay(mc_flight, R.ReplaySettings(runs=args.runs, workers=args.workers, initial_errors="default"))
        mc_wall = time.perf_counter() - t
        n = mc.summary["sins_bdii"]["nees"]
        out = {
            "flight_s": s["duration_s"],
            "startup_s": startup,
            "replay_wall_s_median": statistics.median(walls),
            "replay_wall_s_runs": walls,
            "parts_s": s["timing_s"],
            "sins_horizontal_rms_m": s["sins"]["horizontal_position_error_m"]["rms"],
            "sins_bdii_horizontal_rms_m": s["sins_bdii"]["horizontal_position_error_m"]["rms"],
            "bdii_horizontal_rms_m": s["bdii"]["horizontal_position_error_m"]["rms"],
            "ratio_bdii_to_sins_bdii": s["bdii"]["horizontal_position_error_m"]["rms"] / s["sins_bdii"]["horizontal_position_error_m"]["rms"],
            "sins_bdii_horizontal_rms_first_hour_m": first,
            "sins_bdii_horizontal_rms_last_hour_m": last,
            "sins_bdii_nees_5h": s["sins_bdii"]["nees"],
            "rejected_updates_5h": s["sins_bdii"]["rejected_updates"],
            "error_free_5h_horizontal_max_m": ideal.summary["sins"]["horizontal_position_error_m"]["max"],
            "error_free_5h_attitude_max_arcsec": ideal.summary["sins"]["attitude_error_deg"]["max"] * 3600,
            "mc_runs": args.runs,
            "mc_workers": args.workers,
            "mc_flight_s": mc.summary["duration_s"],
            "mc_wall_s": mc_wall,
            "mc_runs_per_minute": args.runs / mc_wall * 60,
            "mc_nees": n,
            "peak_rss_main_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "peak_rss_worker_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
            "cpu": os.cpu_count(),
            "when": time.strftime("%Y-%m-%d %H:%M:%S"),
        }
    print(json.dumps(out, indent=2))
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
