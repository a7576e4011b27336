"""List the connected joysticks and the mapping each gets; ``--watch S`` prints their raw axes and
the controls they give for S seconds (docs/controls.md).

    python bench/joysticks.py [--controls FILE] [--watch S]
"""

from __future__ import annotations

import os
from typing import NamedTuple

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import pygame  # noqa: E402

from flightnav.app.live.controls import CHANNELS, ControlsError, load_controls, user_controls_file  # noqa: E402
from flightnav.app.live.devices import AutoInput  # noqa: E402
from flightnav.flightmodel.aircraft import Controls  # noqa: E402


class _Clock(NamedTuple):
    t_s: float


def main(argv=None) -> int:
    import argparse
    import sys
    import time

    ap = argparse.ArgumentParser(prog="python bench/joysticks.py",
                                 description="List the joysticks and the mapping each gets; --watch shows their axes.")
    ap.add_argument("--controls", metavar="FILE", help="user controls file (default: ~/.config/flightnav/controls.toml if any)")
    ap.add_argument("--watch", type=float, metavar="S", default=0.0, help="print raw axes and controls for S seconds")
    args = ap.parse_args(argv)
    try:
        cfg = load_controls(args.controls or user_controls_file())
    except ControlsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    pygame.display.init()
    pygame.joystick.init()
    src = AutoInput(cfg)
    src.scan_devices(0.0)
    if not src.devices:
        print("no joystick connected")
    for iid, name, mapping in src.devices:
        d = src._devices[iid]
        chans = ", ".join(f"{CHANNELS[i]}=axis {d.mapping.channel(i).axis}" for i in range(4) if d.maps(i)) or "nothing"
        print(f"[{iid}] {name!r}: {len(d.axes)} axes, mapping '{mapping}': {chans}")
    if args.watch > 0:
        src.reset(Controls(0.0, 0.0, 0.0, 0.0), _Clock(0.0))
        t0 = time.monotonic()
        while (t := time.monotonic() - t0) < args.watch:
            for ev in pygame.event.get():
                src.handle_pygame(ev, t)
            c = src.controls(_Clock(t))
            raw = "  ".join(" ".join(f"{v:+.2f}" for v in d.axes) for d in src._devices.values())
            print(f"\r{t:6.1f} s  raw {raw}  ->  roll {c.roll:+.2f} pitch {c.pitch:+.2f} "
                  f"rudder {c.rudder:+.2f} throttle {c.throttle:.2f}   ", end="", flush=True)
            time.sleep(0.1)
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
