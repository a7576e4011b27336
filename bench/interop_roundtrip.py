"""Benchmark: peer formats in and out of flightnav, side by side with the direct replay and the flight itself.

Reports, in one invocation:

* **accuracy through a peer format**: for ``--seeds`` seeds (default 10), a simulated flight (the
  paper scenario's first ``--minutes``, default 60) is exported with paper-grade errors
  (``flightnav export FORMAT --seed i``), imported back (``flightnav import``) and replayed as a
  measured flight with the same initial errors (``--initial-errors default --seed i``); its
  SINS/BDII horizontal RMS is compared with the direct replay's (``flightnav replay --seed i``):
  the mean over the seeds of both, their ratio (target within 10%), and the imported flights'
  NEES (9 navigation states) mean and fraction in band;
* **speed** (``--speed``): flying the 5-hour paper flight, then exporting it and importing it
  back in every format that does both (and exporting it as PSINS and gnss-ins-sim), wall-clock
  seconds side by side in the same run (target: each import and export faster than flying it).

    python bench/interop_roundtrip.py                      # flies what it needs into a temp dir
    python bench/interop_roundtrip.py --format kf-gins --seeds 10 --speed --flight paper5h.h5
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

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("JSBSIM_DEBUG", "0")
CLI = [sys.executable, "-m", "flightnav.app.cli"]
#: The formats flightnav both exports and imports.
ROUND_TRIPS = ("kf-gins", "csv")
#: The formats only exported (timed by --speed too).
EXPORT_ONLY = ("psins", "gnss-ins-sim")


def _run(args, cwd=ROOT) -> float:
    t0 = time.perf_counter()
    subprocess.run(CLI + [str(a) for a in args], cwd=cwd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _fly(out: Path, minutes: float | None) -> float:
    return _run(["run", "paper", "-o", out, "--quiet", "--force"] + (["--duration", minutes * 60] if minutes else []))


def _import_args(fmt: str, export_dir: Path, out: Path) -> list:
    if fmt == "kf-gins":
        return ["import", "kf-gins", export_dir / "kf-gins.yaml", "--config", export_dir / "kf-gins.yaml", "-o", out, "--force"]
    if fmt == "csv":  # the export directory carries its own mapping.toml
        return ["import", "csv", export_dir, "-o", out, "--force"]
    raise ValueError(fmt)


def accuracy(fmt: str, flight: Path, seeds: int, tmp: Path) -> dict:
    from flightnav.app.replay import ReplaySettings, replay

    direct, imported, nees, band = [], [], [], []
    for i in range(1, seeds + 1):
        d = replay(flight, ReplaySettings(initial_errors="default", seed=i, vertical="height-aid"), warn=None)
        direct.append(d.summary["sins_bdii"]["horizontal_position_error_m"]["rms"])
        ex = tmp / f"export-{i}"
        _run(["export", fmt, flight, "-o", ex, "--seed", i, "--force", "--gnss-velocity"] if fmt == "kf-gins"
             else ["export", fmt, flight, "-o", ex, "--seed", i, "--force"])
        m = tmp / f"imported-{i}.h5"
        _run(_import_args(fmt, ex, m))
        r = replay(m, ReplaySettings(imu=None if fmt == "kf-gins" else "paper", initial_errors="default", seed=i,
                                     vertical="height-aid"), warn=None)
        sb = r.summary["sins_bdii"]
        imported.append(sb["horizontal_position_error_m"]["rms"])
        nees.append(sb["nees"]["mean"])
        band.append(sb["nees"]["fraction_in_95_band"])
        print(f"  seed {i}: direct {direct[-1]:.3f} m, imported {imported[-1]:.3f} m, NEES {nees[-1]:.2f} "
              f"(9 states, {100 * band[-1]:.0f}% in band)", flush=True)
    md, mi = statistics.mean(direct), statistics.mean(imported)
    return {"format": fmt, "seeds": seeds, "direct_rms_m": md, "imported_rms_m": mi, "ratio": mi / md,
            "nees_mean": statistics.mean(nees), "nees_dof": 9, "nees_fraction_in_band_mean": statistics.mean(band)}


def speed(flight: Path | None, tmp: Path, formats) -> dict:
    fly_s = None
    if flight is None:
        flight = tmp / "paper5h.h5"
        fly_s = _fly(flight, None)
    out = {"fly_s": fly_s}
    for fmt in formats:
        ex = tmp / f"speed-{fmt}"
        out[f"export_{fmt}_s"] = _run(["export", fmt, flight, "-o", ex, "--force"])
        out[f"import_{fmt}_s"] = _run(_import_args(fmt, ex, tmp / f"speed-{fmt}.h5"))
        print(f"  {fmt}: export {out[f'export_{fmt}_s']:.1f} s, import {out[f'import_{fmt}_s']:.1f} s", flush=True)
    for fmt in EXPORT_ONLY:
        out[f"export_{fmt}_s"] = _run(["export", fmt, flight, "-o", tmp / f"speed-{fmt}", "--force"])
        print(f"  {fmt}: export {out[f'export_{fmt}_s']:.1f} s", flush=True)
    if fly_s is None:  # fly it now, in the same run, for the side-by-side figure
        out["fly_s"] = _fly(tmp / "fly-again.h5", None)
    print(f"  flying the 5-hour paper flight: {out['fly_s']:.1f} s", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--format", action="append", choices=sorted(ROUND_TRIPS), help="formats (default: all that round-trip)")
    ap.add_argument("--seeds", type=int, default=10, help="seeds of the accuracy runs (0: speed only)")
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--accuracy-flight", type=Path, help="the flight for the accuracy runs (default: fly --minutes of paper)")
    ap.add_argument("--speed", action="store_true", help="also time export and import of the 5-hour paper flight")
    ap.add_argument("--flight", type=Path, help="the 5-hour paper flight for --speed (default: fly it)")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    formats = args.format or sorted(ROUND_TRIPS)
    results = {}
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = Path(tmp_s)
        flight = args.accuracy_flight
        if flight is None and args.seeds > 0:
            flight = tmp / "paper-part.h5"
            _fly(flight, args.minutes)
        for fmt in formats if args.seeds > 0 else ():
            print(f"{fmt}: {args.seeds} seeds on {flight.name}", flush=True)
            results[fmt] = accuracy(fmt, flight, args.seeds, tmp)
            r = results[fmt]
            print(f"{fmt}: direct {r['direct_rms_m']:.3f} m, imported {r['imported_rms_m']:.3f} m (ratio {r['ratio']:.4f}); "
                  f"NEES mean {r['nees_mean']:.2f} (9 states), {100 * r['nees_fraction_in_band_mean']:.0f}% in band", flush=True)
        if args.speed:
            results["speed"] = speed(args.flight, tmp, formats)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))


if __name__ == "__main__":
    main()
