"""Benchmark: the first run of the commands a new user runs, with numba's cache empty.

Each command runs as a fresh subprocess, first with an empty ``NUMBA_CACHE_DIR`` of its own
(the first run after install: numba compiles every kernel the command calls) and then again
with that same cache (the warm baseline, measured in the same invocation, right after); the
difference is what compiling costs. Reported per command: wall times cold and warm (medians
of ``--repeat``), the compile share of the cold run, whether the command said it was
compiling (one line on stderr, :func:`flightnav.app.compilenote.first_compile_note`) on the cold run and
kept quiet on the warm one, and which kernels it compiled (the cache's index files).

    python bench/first_run.py                        # run, replay, fly: 1 repeat, 5 s flights
    python bench/first_run.py --repeat 3 --commands run,replay
    python bench/first_run.py --tree /path/to/other/checkout   # the same for another tree

The commands: ``flightnav run level --duration S -o X.h5 --quiet``, ``flightnav replay X.h5
--quiet`` (on a flight made beforehand, with a cache of its own) and ``flightnav fly
--no-window --no-viewer --duration S`` (``SDL_VIDEODRIVER=dummy``; the default scenario and
input, as a new user's first ``flightnav fly``). Goal: the first run of each under 15 s on
2 cores. Wall times on a machine shared with other work are inflated: compare cold with warm
of the same invocation.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = "import sys; from flightnav.app.cli import main; raise SystemExit(main(sys.argv[1:]))"
NOTE = "flightnav: compiling"


def _env(tree: Path, cache: Path) -> dict:
    env = dict(os.environ)
    env.update(NUMBA_CACHE_DIR=str(cache), SDL_VIDEODRIVER="dummy", MPLBACKEND="Agg", JSBSIM_DEBUG="0",
               PYTHONPATH=str(tree) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else ""))
    env.pop("NUMBA_DEBUG_CACHE", None)
    return env


def _cpu_children() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _flightnav(tree: Path, cache: Path, args: list[str], timeout: float) -> tuple[float, float, subprocess.CompletedProcess]:
    """Wall time and CPU time (the command and the processes it waited for) of one command."""
    c0, t0 = _cpu_children(), time.perf_counter()
    p = subprocess.run([sys.executable, "-c", CHILD, *args], cwd=tree, env=_env(tree, cache), capture_output=True,
                       text=True, timeout=timeout)
    wall, cpu = time.perf_counter() - t0, _cpu_children() - c0
    if p.returncode != 0:
        raise SystemExit(f"first_run: 'flightnav {' '.join(args)}' failed (exit {p.returncode}):\n{p.stderr[-2000:]}")
    return wall, cpu, p


def _kernels(cache: Path) -> list[str]:
    """Kernels in a numba cache directory: ``module.function`` of each index file."""
    names = set()
    for f in cache.rglob("*.nbi"):
        pkg = f.parent.name.rsplit("_", 1)[0]  # <package>_<hash of its directory>
        stem = f.name.split("-")[0]  # <module>.<function>-<line>.pyXY.nbi
        names.add(f"{pkg}.{stem}")
    return sorted(names)


def _command(name: str, work: Path, flight: Path, duration: str, k: int) -> list[str]:
    if name == "run":
        return ["run", "level", "--duration", duration, "-o", str(work / f"run-{k}.h5"), "--quiet", "--force"]
    if name == "replay":
        return ["replay", str(flight), "--quiet"]
    if name == "fly":
        return ["fly", "--no-window", "--no-viewer", "--duration", duration, "-o", str(work / f"fly-{k}.h5")]
    raise SystemExit(f"first_run: unknown command {name!r}; choose among run, replay, fly")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1, help="cold/warm pairs per command (medians reported)")
    ap.add_argument("--duration", default="5", metavar="S", help="flight length of run and fly, s (default 5)")
    ap.add_argument("--commands", default="run,replay,fly", help="comma-separated, of run, replay, fly")
    ap.add_argument("--tree", type=Path, default=ROOT, help="source tree to run (default: this checkout)")
    ap.add_argument("--timeout", type=float, default=600.0, help="per command, s")
    a = ap.parse_args()
    tree = a.tree.resolve()
    commands = [c.strip() for c in a.commands.split(",") if c.strip()]
    print(f"first_run: {tree}, {os.cpu_count()} CPUs, load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}, "
          f"{a.repeat} repeat(s)")
    keys = ("cold", "warm", "cold_cpu", "warm_cpu", "note_cold", "note_warm")
    rows = {c: {**{key: [] for key in keys}, "kernels": []} for c in commands}
    with tempfile.TemporaryDirectory(prefix="flightnav-first-run-") as tmp:
        work = Path(tmp)
        flight = work / "flight.h5"
        if "replay" in commands:  # the replay's input, with a cache of its own (not timed)
            _flightnav(tree, work / "cache-setup", ["run", "level", "--duration", a.duration, "-o", str(flight),
                                                    "--quiet", "--force"], a.timeout)
        k = 0
        for r in range(a.repeat):
            for c in commands:
                cache = work / f"cache-{c}-{r}"
                cache.mkdir()
                k += 1
                cold, cold_cpu, p_cold = _flightnav(tree, cache, _command(c, work, flight, a.duration, k), a.timeout)
                kernels = _kernels(cache)
                k += 1
                warm, warm_cpu, p_warm = _flightnav(tree, cache, _command(c, work, flight, a.duration, k), a.timeout)
                row = rows[c]
                for key, v in zip(keys, (cold, warm, cold_cpu, warm_cpu, p_cold.stderr.count(NOTE),
                                         p_warm.stderr.count(NOTE)), strict=True):
                    row[key].append(v)
                row["kernels"] = kernels
                print(f"  {c:7s} repeat {r + 1}: cold {cold:6.1f} s ({cold_cpu:5.1f} s CPU), warm {warm:5.1f} s "
                      f"({warm_cpu:5.1f} s CPU), {len(kernels)} kernels compiled", flush=True)
    print(f"\nmedians      {'wall s':>23s}    {'CPU s':>23s}")
    print(f"{'command':8s} {'cold':>7s} {'warm':>7s} {'compile':>8s}    {'cold':>7s} {'warm':>7s} {'compile':>8s} "
          f"{'share':>6s}  note cold/warm")
    for c in commands:
        m = {key: statistics.median(rows[c][key]) for key in keys[:4]}
        share = (m["cold_cpu"] - m["warm_cpu"]) / m["cold_cpu"] if m["cold_cpu"] > 0 else 0.0
        note = f"{max(rows[c]['note_cold'])}/{max(rows[c]['note_warm'])}"
        print(f"{c:8s} {m['cold']:7.1f} {m['warm']:7.1f} {m['cold'] - m['warm']:8.1f}    {m['cold_cpu']:7.1f} "
              f"{m['warm_cpu']:7.1f} {m['cold_cpu'] - m['warm_cpu']:8.1f} {share:6.0%}  {note}")
    for c in commands:
        print(f"\n{c} compiles ({len(rows[c]['kernels'])}): {', '.join(rows[c]['kernels'])}")
    print(f"\nload average after: {' '.join(f'{x:.1f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
