"""The Rerun viewer on a made-up flight: writes an .rrd and prints the viewer's cost.

    python bench/viewer_demo.py [demo|bench] [FILE.rrd] [--spawn] [--duration S] [--rate HZ]

``demo`` and ``bench`` do the same (a 2-minute climbing turn at 29 deg N with a BDII outage,
fed in 1 s blocks as the live loop would; :mod:`flightnav.app.demoflight`), ``--spawn`` also
opens the viewer. Prints the CPU per simulated second, the rows and flushes sent, and the file size.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from flightnav.app.demoflight import feed, synthetic_flight
from flightnav.app.viewer import Viewer, ViewerSpawnError


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python bench/viewer_demo.py", description="Rerun viewer demo and cost measurement")
    p.add_argument("command", nargs="?", choices=("demo", "bench"), default="demo")
    p.add_argument("rrd", nargs="?", default="viewer-demo.rrd", help="output .rrd (default viewer-demo.rrd)")
    p.add_argument("--duration", type=float, default=120.0, help="simulated seconds (default 120)")
    p.add_argument("--rate", type=float, default=200.0, help="truth rate, Hz (default 200)")
    p.add_argument("--spawn", action="store_true", help="also spawn the viewer")
    a = p.parse_args(argv)
    f = synthetic_flight(a.duration, a.rate)
    lat0, lon0, h0 = f["lat"][0], f["lon"][0], f["h"][0]
    try:
        v = Viewer(lat0, lon0, h0, spawn=a.spawn, rrd_path=a.rrd, recording_name=f"demo {a.duration:g} s")
    except ViewerSpawnError as exc:
        print(f"viewer_demo: {exc}; recording to {a.rrd} only", file=sys.stderr)
        v = Viewer(lat0, lon0, h0, rrd_path=a.rrd)
    c0, w0 = time.process_time(), time.perf_counter()
    feed(v, f)
    v.close()
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    size = Path(a.rrd).stat().st_size
    print(f"{a.rrd}: {a.duration:g} s simulated at {a.rate:g} Hz, {v.stats.rows_sent} series rows in "
          f"{v.stats.flushes} flushes; CPU {cpu:.3f} s ({1e3 * cpu / a.duration:.2f} ms per simulated s, "
          f"{100 * cpu / a.duration:.2f} % of a core in real time), wall {wall:.3f} s, file {size / 1e6:.2f} MB "
          f"({size / a.duration * 3600 / 1e6:.0f} MB per simulated hour)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
