"""Benchmark: CPU the flight-file writer costs per block (one second of flight), parent and child.

Replays the blocks of a flight (truth, imu and pilot rows of each second, as fresh arrays the
way the flight loop hands them over) into a writer, the way ``flightnav run`` does: ``append``
then a non-blocking ``flush`` per block, with the parent busy for ``--pace-ms`` between blocks
(as JSBSim keeps it busy), then ``close``. Reported per block, as medians over ``--repeat`` runs:

* parent: CPU spent inside ``append`` + ``flush`` (validation, journal write, IPC);
* child: CPU of the background writer process for the whole run, less that of a run with no
  block (its start-up, imports and close), divided by the blocks;
* total: parent + child, what the writer takes from the two vCPUs JSBSim shares;
* in-process: ``FlightWriter`` (no child), CPU inside ``append`` + ``flush`` + ``close``.

Each run is a fresh subprocess of the installed flightnav. To compare two versions, run the
script from each version's own environment on the same ``--source`` file, alternating::

    python bench/writer_cost.py                          # flies 1800 s of the paper flight first
    python bench/writer_cost.py --source flight.h5 --blocks 1800 --repeat 5
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("JSBSIM_DEBUG", "0")


WORKER = r"""
import json, os, resource, sys, time
import numpy as np
from flightnav.app import flightfile as ff

source, out_dir, mode, nblocks, pace_ms = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), float(sys.argv[5])

import h5py
with h5py.File(source, "r") as f:
    meta = {k: f.attrs[k] for k in ("jsbsim_version", "aircraft", "sim_rate_hz", "imu_rate_hz", "pilot_rate_hz",
                                    "scenario_name", "scenario_toml", "seed")}
    meta = {k: (v.decode() if isinstance(v, bytes) else v.item() if hasattr(v, "item") else v) for k, v in meta.items()}
    initial = {k: f["initial"].attrs[k].item() for k in f["initial"].attrs}
    seeds = {k: int(f["seeds"].attrs[k]) for k in f["seeds"].attrs} if "seeds" in f else {"pilot": 1}
    imu_attrs = {k: str(f["imu"].attrs[k]) for k in ("method", "pairing")}
    t_truth = f["truth/time_s"][:]
    t_pilot = f["pilot/time_s"][:]
    n_truth = int(np.searchsorted(t_truth, float(nblocks), side="left"))
    n_pilot = int(np.searchsorted(t_pilot, float(nblocks), side="left"))
    data = {g: {c.name: f[g][c.name][: (n_truth if g == "truth" else n_truth - 1 if g == "imu" else n_pilot)]
                for c in ff.SCHEMA[g]} for g in ("truth", "imu", "pilot")}
# block b: truth rows with time in [b, b+1), the imu rows ending at them, pilot rows in [b, b+1)
tb = np.searchsorted(t_truth[:n_truth], np.arange(nblocks + 1, dtype=float), side="left")
pb = np.searchsorted(t_pilot[:n_pilot], np.arange(nblocks + 1, dtype=float), side="left")
blocks = []
for b in range(nblocks):
    a, z = int(tb[b]), int(tb[b + 1])
    blocks.append({
        "truth": {k: np.ascontiguousarray(v[a:z]) for k, v in data["truth"].items()},
        "imu": {k: np.ascontiguousarray(v[max(0, a - 1):z - 1]) for k, v in data["imu"].items()},
        "pilot": {k: np.ascontiguousarray(v[int(pb[b]):int(pb[b + 1])]) for k, v in data["pilot"].items()},
    })
del data

def busy(ms):
    end = time.perf_counter() + ms / 1000.0
    while time.perf_counter() < end:
        pass

path = os.path.join(out_dir, "w.h5")
for p in [path, path + ".part"]:
    if os.path.exists(p):
        os.remove(p)
cls = ff.BackgroundFlightWriter if mode == "background" else ff.FlightWriter
cpu = time.process_time
wall0 = time.perf_counter()
c0 = cpu()
w = cls(path, meta, initial, seeds, imu_attrs, "autopilot")
c_open = cpu() - c0
parent = 0.0
for blk in blocks:
    busy(pace_ms)
    blk = {g: {k: v.copy() for k, v in d.items()} for g, d in blk.items()}  # fresh, in cache, as the loop's are
    c0 = cpu()
    w.append(truth=blk["truth"], imu=blk["imu"], pilot=blk["pilot"])
    w.flush()
    parent += cpu() - c0
c0 = cpu()
w.close("duration", "writer_cost benchmark")
c_close = cpu() - c0
wall = time.perf_counter() - wall0
ch = resource.getrusage(resource.RUSAGE_CHILDREN)
size = os.path.getsize(path)
os.remove(path)
print("BENCH " + json.dumps({"parent_s": parent, "open_s": c_open, "close_s": c_close, "child_s": ch.ru_utime + ch.ru_stime,
                             "wall_s": wall, "blocks": nblocks, "size": size}))
"""


def _fly(seconds: int, out: Path) -> None:
    """Fly the paper scenario for ``seconds`` s into ``out`` (in-process writer)."""
    from flightnav.app.run import fly_scenario
    from flightnav.app.scenario import load_scenario

    sc = load_scenario("paper").with_overrides(duration_s=float(seconds))
    fly_scenario(sc, out, progress=False, background_writer=False)


def _run(source: Path, out_dir: Path, mode: str, blocks: int, pace_ms: float) -> dict:
    env = dict(os.environ, PYTHONPATH="")
    p = subprocess.run([sys.executable, "-c", WORKER, str(source), str(out_dir), mode, str(blocks), str(pace_ms)],
                       capture_output=True, text=True, env=env, cwd=out_dir)
    for line in p.stdout.splitlines():
        if line.startswith("BENCH "):
            return json.loads(line[6:])
    raise RuntimeError(f"worker failed ({p.returncode}): {p.stderr.strip()[-2000:]}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--source", type=Path, help="finished flight file to replay (default: fly the paper scenario)")
    ap.add_argument("--blocks", type=int, default=1800, help="seconds of flight to replay (default 1800)")
    ap.add_argument("--repeat", type=int, default=5, help="runs per variant; medians are reported (default 5)")
    ap.add_argument("--pace-ms", type=float, default=2.5, help="busy parent time between blocks (default 2.5 ms)")
    ap.add_argument("--no-inprocess", action="store_true", help="skip the FlightWriter (in-process) runs")
    ap.add_argument("--json", action="store_true", help="print the medians as JSON too")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="writer_cost-") as td:
        tmp = Path(td)
        source = args.source
        if source is None:
            source = tmp / "source.h5"
            print(f"flying {args.blocks} s of the paper scenario for the blocks...", file=sys.stderr)
            _fly(args.blocks, source)
        variants = ("new",)
        modes = ["background"] + ([] if args.no_inprocess else ["inprocess"])
        raw: dict = {(v, m, k): [] for v in variants for m in modes for k in ("full", "empty")}
        for r in range(args.repeat):
            for m in modes:
                for v in variants:
                    raw[(v, m, "full")].append(_run(source, tmp, m, args.blocks, args.pace_ms))
                    if m == "background":
                        raw[(v, m, "empty")].append(_run(source, tmp, m, 0, 0.0))
            print(f"repeat {r + 1}/{args.repeat} done", file=sys.stderr)

        med = statistics.median
        results: dict = {}
        print(f"\nwriter CPU per block ({args.blocks} blocks, pace {args.pace_ms} ms, medians of {args.repeat} runs)")
        for v in variants:
            full = raw[(v, "background", "full")]
            empty = raw[(v, "background", "empty")]
            n = args.blocks
            parent_us = med(x["parent_s"] for x in full) / n * 1e6
            child_us = (med(x["child_s"] for x in full) - med(x["child_s"] for x in empty)) / n * 1e6
            res = {
                "parent_us": parent_us,
                "child_us": child_us,
                "total_us": parent_us + child_us,
                "child_fixed_s": med(x["child_s"] for x in empty),
                "close_ms": med(x["close_s"] for x in full) * 1e3,
                "wall_s": med(x["wall_s"] for x in full),
                "size_mb": med(x["size"] for x in full) / 1e6,
            }
            if "inprocess" in modes:
                ip = raw[(v, "inprocess", "full")]
                res["inprocess_us"] = med(x["parent_s"] + x["close_s"] for x in ip) / n * 1e6
            results[v] = res
            line = (f"  {v:>3}: background parent {parent_us:6.1f} us + child {child_us:6.1f} us = {parent_us + child_us:6.1f} us"
                    f"  (child start+close {res['child_fixed_s']:.2f} s, close wait {res['close_ms']:.0f} ms, file {res['size_mb']:.1f} MB)")
            if "inprocess_us" in res:
                line += f";  in-process {res['inprocess_us']:6.1f} us"
            print(line)
        if args.json:
            print(json.dumps(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
