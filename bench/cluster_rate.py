"""Benchmark: Monte Carlo runs on a Dask LocalCluster of 1 and of 2 workers, and the flight file's cost.

Reports, in one invocation:

* the run rate (runs per minute) of a ``--runs`` study (default 20) of a flight (default the
  30-minute paper flight) on a ``distributed.LocalCluster`` of 1 worker process and of 2
  (``--executor dask://...``, ``app.executors``), after a warm-up study that loads flightnav and
  its compiled kernels in every worker; their ratio; and that both studies give the same
  numbers (the per-run results are pure functions of the seeds);
* the cost of the two ways a worker can get the flight (docs/cluster.md): reading it from a
  shared path (what flightnav does: each run reads the file where it lies; timed here as one
  worker reading every dataset a replay reads), and sending it to every worker (the client
  reads the file's bytes and ``client.run`` writes them to each worker's local disk, once per
  study).

    python bench/cluster_rate.py                                  # flies the 30-minute flight into a temp dir
    python bench/cluster_rate.py --flight /tmp/bench/paper30min.h5 --runs 20 --json rate.json
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("JSBSIM_DEBUG", "0")


def _fly(out: Path, duration: float) -> Path:
    cmd = [sys.executable, "-m", "flightnav.app.cli", "run", "paper", "-o", str(out), "--quiet", "--force", "--duration", str(duration)]
    subprocess.run(cmd, cwd=ROOT, check=True)
    return out


def _read_datasets(path: str) -> float:
    """Wall seconds to read every IMU and truth dataset of a flight (runs on a worker)."""
    import h5py

    t = time.perf_counter()
    with h5py.File(path, "r") as f:
        for group in ("imu", "truth"):
            for name in f[group]:
                f[group][name][...]
    return time.perf_counter() - t


def _write_local(data: bytes, name: str) -> float:
    """Wall seconds to write the sent bytes to this worker's local temp folder (runs on a worker)."""
    t = time.perf_counter()
    p = Path(tempfile.gettempdir()) / f"flightnav-sent-{os.getpid()}-{name}"
    p.write_bytes(data)
    os.unlink(p)
    return time.perf_counter() - t


def _study(R, flight: Path, workers: int, runs: int, seed: int) -> dict:
    import distributed

    with distributed.LocalCluster(n_workers=workers, processes=True, threads_per_worker=1, dashboard_address=None,
                                  silence_logs=logging.ERROR) as cluster, distributed.Client(cluster) as client:
        ex = client.get_executor(pure=False)
        t = time.perf_counter()
        R.replay(flight, R.ReplaySettings(runs=workers, seed=seed + 10_000), executor=ex, warn=None)  # warm-up
        warm_s = time.perf_counter() - t
        t = time.perf_counter()
        res = R.replay(flight, R.ReplaySettings(runs=runs, seed=seed), executor=ex, warn=None)
        wall = time.perf_counter() - t
        out = {"workers": workers, "runs": runs, "wall_s": wall, "runs_per_min": 60.0 * runs / wall, "warm_up_s": warm_s,
               "run_s_median": res.summary["timing_s"]["sins_bdii"] + res.summary["timing_s"]["sins"],
               "summary": {k: v for k, v in res.summary.items() if k != "timing_s"}}
        if workers >= 2:  # the flight file: read from its path, or sent to every worker
            read = client.run(_read_datasets, str(flight.resolve()))
            t = time.perf_counter()
            data = flight.read_bytes()
            writes = client.run(_write_local, data, flight.name)
            out["file"] = {"bytes": len(data), "read_from_path_s": max(read.values()),
                           "send_to_all_workers_s": time.perf_counter() - t, "write_on_worker_s": max(writes.values()),
                           "workers": len(writes)}
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flight", type=Path, help="the flight to replay (default: fly the paper scenario's first 30 minutes)")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        flight = args.flight or _fly(Path(tmp) / "paper30.h5", 1800)
        import flightnav.app.replay as R

        one = _study(R, flight, 1, args.runs, args.seed)
        two = _study(R, flight, 2, args.runs, args.seed)
    same = one.pop("summary") == two.pop("summary")
    f = two["file"]
    lines = [
        f"flight {flight} ({f['bytes'] / 1e6:.1f} MB), {args.runs} runs, machine with {os.cpu_count()} CPUs",
        f"a run: {one['run_s_median']:.2f} s of SINS and SINS/BDII (median), plus reading and the sensor models",
        f"1 worker : {one['runs_per_min']:.1f} runs/min ({one['wall_s']:.1f} s; warm-up {one['warm_up_s']:.1f} s)",
        f"2 workers: {two['runs_per_min']:.1f} runs/min ({two['wall_s']:.1f} s; warm-up {two['warm_up_s']:.1f} s)",
        f"ratio 2/1: {two['runs_per_min'] / one['runs_per_min']:.2f}; same numbers: {same}",
        f"flight file from a shared path: {f['read_from_path_s']:.2f} s per run (every dataset read, page cache)",
        f"flight file sent to every worker: {f['send_to_all_workers_s']:.2f} s per study for {f['workers']} workers "
        f"(of which writing it on a worker {f['write_on_worker_s']:.2f} s)",
    ]
    print("\n".join(lines))
    if args.json:
        args.json.write_text(json.dumps({"one": one, "two": two, "same_numbers": same}, indent=2))
    if not same:
        raise SystemExit("the 1- and 2-worker studies differ: the runs are not pure functions of their seeds")


if __name__ == "__main__":
    main()
