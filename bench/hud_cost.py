"""Cost of drawing one HUD frame (``app.live.hud.Hud.draw``): median wall-clock ms per frame.

Draws ``--frames`` frames of a flight that keeps changing (rolling through +-60 deg, pitching
+-15 deg, turning, climbing and descending, the clock and errors running, so the text caches
see new strings every frame as in a live flight) on a surface of the window's format, after
``--warmup`` frames, and reports the median, 90th percentile and maximum of the per-frame
times (``time.perf_counter``), and the CPU time per frame (``time.process_time``). The
target is a median under 4 ms at 1024 x 640 (a frame at 60 fps leaves 16.7 ms).

    python bench/hud_cost.py
    python bench/hud_cost.py --frames 3000 --size 1280x800 --help-overlay --warning

Runs headless (SDL's dummy video driver unless ``SDL_VIDEODRIVER`` is set); with a display
it draws on the window surface of ``pygame.display.set_mode``.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
ROOT = Path(__file__).resolve().parents[1]

import pygame  # noqa: E402

from flightnav.app.live.hud import Hud  # noqa: E402
from flightnav.app.live.hudstate import HudState  # noqa: E402


def state_at(i: int, fps: float, warning: bool, help_overlay: bool) -> HudState:
    t = i / fps
    return HudState(
        sim_time_s=600.0 + t,
        rtf=1.0 + 0.02 * math.sin(t),
        time_accel="1x",
        paused=False,
        roll=math.radians(60.0 * math.sin(0.5 * t)),
        pitch=math.radians(15.0 * math.sin(0.3 * t)),
        heading=(0.2 * t) % (2 * math.pi),
        airspeed=55.0 + 8.0 * math.sin(0.2 * t),
        altitude=1000.0 + 150.0 * math.sin(0.05 * t),
        vertical_speed=7.5 * math.cos(0.05 * t),
        throttle=0.7 + 0.2 * math.sin(0.1 * t),
        stick_roll=0.5 * math.sin(0.5 * t),
        stick_pitch=0.3 * math.sin(0.3 * t),
        rudder=0.2 * math.sin(0.7 * t),
        bdii="tracking" if (i // 600) % 2 == 0 else "outage",
        sins_error_m=50.0 + 2.0 * t,
        sins_bdii_error_m=3.0 + math.sin(t),
        input_source="keyboard",
        warning="joystick unplugged: controls centred" if warning else None,
        lost_time_s=0.0,
        marks=i // 1000,
        help=(("Arrows", "stick"), ("Z / X", "rudder"), ("PgUp / PgDn", "throttle")),
        show_help=help_overlay,
        help_key="H",
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1200)
    ap.add_argument("--warmup", type=int, default=60)
    ap.add_argument("--size", default="1024x640", help="WxH, default 1024x640")
    ap.add_argument("--warning", action="store_true", help="show the warning banner")
    ap.add_argument("--help-overlay", action="store_true", help="show the key-help overlay")
    ap.add_argument("--target-ms", type=float, default=4.0)
    a = ap.parse_args(argv)
    w, h = (int(v) for v in a.size.lower().split("x"))

    pygame.display.init()
    pygame.font.init()
    screen = pygame.display.set_mode((w, h))
    hud = Hud((w, h))
    fps = 60.0
    for i in range(a.warmup):
        hud.draw(screen, state_at(i, fps, a.warning, a.help_overlay))
    wall, cpu = [], []
    for i in range(a.warmup, a.warmup + a.frames):
        st = state_at(i, fps, a.warning, a.help_overlay)
        t0, c0 = time.perf_counter(), time.process_time()
        hud.draw(screen, st)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    wall.sort()
    med = statistics.median(wall) * 1e3
    p90 = wall[int(0.9 * (len(wall) - 1))] * 1e3
    print(f"HUD {w}x{h} ({pygame.display.get_driver()} driver, {screen.get_bitsize()}-bit), {a.frames} frames")
    print(f"  wall ms/frame: median {med:.2f}  p90 {p90:.2f}  max {wall[-1] * 1e3:.2f}")
    print(f"  cpu  ms/frame: mean {sum(cpu) / len(cpu) * 1e3:.2f}")
    ok = med < a.target_ms
    share = med / (1e3 / fps) * 100
    print(f"  target median < {a.target_ms:g} ms: {'met' if ok else 'NOT met'} ({share:.0f}% of a 60 fps frame)")
    pygame.quit()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
