"""Benchmark: replays of the paper flight through SINS and SINS/BDII, and a Monte Carlo campaign.

Reports, in one invocation:

* the wall time of a replay of the 5-hour, 200 Hz paper flight through the pure SINS and the
  SINS/BDII filter (median of ``--repeat``), excluding start-up (imports and numba cache
  loading, timed separately), with the paper's sensors (target: at most 5 s), and its parts;
* beside it, alternating with it, a *bare pass* (median of ``--repeat``): only reading the IMU
  and truth datasets the replay reads, in the replay's blocks, and running the compiled pure
  SINS (``nav.kernels.sins_run``) over the increments; and the ratios of issue 12 from these
  same runs: the filter's added time (its wall time less the pure SINS's, which it runs
  inside) against the pure SINS's own (goal <= 1), the whole replay against the bare pass
  (goal <= 3), and the peak RSS of ``flightnav replay FLIGHT --quiet --summary`` run as a
  command (goal < 250 MB); the same replay with the filterpy engine
  (``nav.integration.DEFAULT_ENGINE = "filterpy"``, the reference) as the before;
* its accuracy: SINS/BDII against the receiver's own horizontal error, first and last hour;
* error-free sensors on the same flight (issue 3: horizontal error under 1 m after 5 h);
* a Monte Carlo campaign of ``--runs`` runs (default 30) of a 30-minute maneuvering flight
  (the paper scenario's first 30 minutes) on ``--workers`` processes: runs per minute, peak
  memory, and the filter's consistency (average NEES in its 95% band after convergence,
  target at least 90% of the epochs).

    python bench/replay_paper.py                       # flies the flights it needs into a temp dir
    python bench/replay_paper.py --flight paper5h.h5 --mc-flight paper30min.h5
    python bench/replay_paper.py --flight paper5h.h5 --mc-flight paper30min.h5 --runs 0   # no Monte Carlo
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


def bare_pass(path, block_rows: int) -> float:
    """Wall time of reading ``imu/dtheta_b``, ``imu/dv_b`` and the truth datasets a replay reads
    (``app.pipeline.REFERENCE_KEYS``) in blocks of ``block_rows`` rows, and running the compiled
    pure SINS over the increments (error-free, unaided vertical channel), s."""
    import numpy as np

    from flightnav.app.flightfile import open_flight
    from flightnav.app.pipeline import REFERENCE_KEYS
    from flightnav.nav import kernels as K

    t = time.perf_counter()
    with open_flight(path) as fl:
        ts = 1.0 / float(fl.attrs["imu_rate_hz"])
        n = fl.shape("imu/dtheta_b")[0]
        n -= n % 2
        st = np.zeros(K.N_STATE)
        for i0 in range(0, n, block_rows):
            i1 = min(n, i0 + block_rows)
            dth, dv = fl.read("imu/dtheta_b", i0, i1), fl.read("imu/dv_b", i0, i1)
            tr = {k: fl.read(f"truth/{k}", i0, i1 + 1) for k in REFERENCE_KEYS}
            if i0 == 0:
                st[K.S_LAT], st[K.S_LON], st[K.S_H] = tr["lat_rad"][0], tr["lon_rad"][0], tr["h_m"][0]
                st[K.S_V], st[K.S_Q] = tr["v_n"][0], tr["q_nb"][0]
            m = (i1 - i0) // 2
            pos, vel, quat = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 4))
            K.sins_run(st, dth, dv, ts, K.TWO_SAMPLE, K.V_FREE, 0.0, 0.0, 0.0, np.empty(0), np.empty(0), pos, vel, quat,
                       np.empty((0, 3)))
    return time.perf_counter() - t


# The child's own peak: VmHWM of its address space (getrusage's ru_maxrss would carry over the
# parent's peak at fork and exec on Linux); ru_maxrss where there is no /proc.
_RSS_CODE = ("import resource, runpy, sys\n"
             "sys.argv = ['flightnav'] + sys.argv[1:]\n"
             "try:\n    runpy.run_module('flightnav.app.cli', run_name='__main__')\n"
             "except SystemExit:\n    pass\n"
             "kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss\n"
             "try:\n    kb = [int(ln.split()[1]) for ln in open('/proc/self/status') if ln.startswith('VmHWM')][0]\n"
             "except (OSError, IndexError):\n    pass\n"
             "print('peak_rss_kb', kb, file=sys.stderr)\n")


def cli_replay(flight: Path, out: Path) -> tuple[float, float]:
    """``flightnav replay FLIGHT --quiet --summary OUT`` as its own process: (wall s, peak RSS MB)."""
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", _RSS_CODE, "replay", str(flight), "--quiet", "--summary", str(out)],
                       cwd=ROOT, capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t
    kb = [ln.split()[1] for ln in p.stderr.splitlines() if ln.startswith("peak_rss_kb")]
    return wall, float(kb[-1]) / 1024


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flight", type=Path, help="the 5-hour paper flight (default: fly it)")
    ap.add_argument("--mc-flight", type=Path, help="a 30-minute flight for the Monte Carlo (default: fly it)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--runs", type=int, default=30, help="Monte Carlo runs (0: no Monte Carlo)")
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
        from flightnav.nav import integration as I

        walls, bares, added, sins_s, res = [], [], [], [], None
        for _ in range(args.repeat):  # the bare pass and the replay alternate (the same machine state)
            bares.append(bare_pass(flight, R.BLOCK_ROWS))
            t = time.perf_counter()
            res = R.replay(flight, R.ReplaySettings())
            walls.append(time.perf_counter() - t)
            sins_s.append(res.summary["timing_s"]["sins"])
            added.append(res.summary["timing_s"]["sins_bdii"] - res.summary["timing_s"]["sins"])
        before = {}
        if hasattr(I, "DEFAULT_ENGINE"):  # the filterpy reference engine: the filter as it was
            I.DEFAULT_ENGINE = "filterpy"
            try:
                fw, fa, fs = [], [], []
                for _ in range(args.repeat):
                    t = time.perf_counter()
                    r = R.replay(flight, R.ReplaySettings())
                    fw.append(time.perf_counter() - t)
                    fs.append(r.summary["timing_s"]["sins"])
                    fa.append(r.summary["timing_s"]["sins_bdii"] - r.summary["timing_s"]["sins"])
            finally:
                I.DEFAULT_ENGINE = "compiled"
            before = {"filterpy_replay_wall_s_median": statistics.median(fw),
                      "filterpy_filter_added_s_median": statistics.median(fa),
                      "filterpy_filter_added_over_sins": statistics.median(a / b for a, b in zip(fa, fs, strict=True)),
                      "filterpy_replay_over_bare_pass": statistics.median(fw) / statistics.median(bares)}
        cli = [cli_replay(flight, Path(tmp) / f"cli{i}.json") for i in range(args.repeat)]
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
        mc = (R.replay(mc_flight, R.ReplaySettings(runs=args.runs, workers=args.workers, initial_errors="default"))
              if args.runs > 0 else None)
        mc_wall = time.perf_counter() - t
        n = mc.summary["sins_bdii"]["nees"] if mc else None
        out = {
            "flight_s": s["duration_s"],
            "startup_s": startup,
            "replay_wall_s_median": statistics.median(walls),
            "replay_wall_s_runs": walls,
            "parts_s": s["timing_s"],
            "bare_pass_s_median": statistics.median(bares),
            "bare_pass_s_runs": bares,
            "filter_added_s_median": statistics.median(added),
            "sins_s_median": statistics.median(sins_s),
            "ratio_filter_added_over_sins": statistics.median(a / b for a, b in zip(added, sins_s, strict=True)),
            "ratio_replay_over_bare_pass": statistics.median(walls) / statistics.median(bares),
            "cli_replay_wall_s_median": statistics.median(c[0] for c in cli),
            "cli_replay_peak_rss_mb_median": statistics.median(c[1] for c in cli),
            "goals_met": {},
            **before,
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
            "mc_flight_s": mc.summary["duration_s"] if mc else None,
            "mc_wall_s": mc_wall if mc else None,
            "mc_runs_per_minute": args.runs / mc_wall * 60 if mc else None,
            "mc_nees": n,
            "peak_rss_main_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "peak_rss_worker_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024,
            "cpu": os.cpu_count(),
            "when": time.strftime("%Y-%m-%d %H:%M:%S"),
        }
    out["goals_met"] = {"filter_added_le_sins": out["ratio_filter_added_over_sins"] <= 1.0,
                        "replay_le_3x_bare_pass": out["ratio_replay_over_bare_pass"] <= 3.0,
                        "cli_peak_rss_lt_250mb": out["cli_replay_peak_rss_mb_median"] < 250.0}
    print(json.dumps(out, indent=2))
    print(f"one run, medians of {args.repeat}: replay {out['replay_wall_s_median']:.2f} s, bare pass "
          f"{out['bare_pass_s_median']:.2f} s (ratio {out['ratio_replay_over_bare_pass']:.2f}, goal <= 3); filter added "
          f"{out['filter_added_s_median']:.3f} s vs pure SINS {out['sins_s_median']:.3f} s (ratio "
          f"{out['ratio_filter_added_over_sins']:.2f}, goal <= 1); flightnav replay peak RSS "
          f"{out['cli_replay_peak_rss_mb_median']:.0f} MB (goal < 250)", file=sys.stderr)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
