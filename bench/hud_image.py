"""Draw the HUD's sample frame (:func:`app.live.hudstate.sample_state`) headless and save it as a PNG:
how ``docs/images/hud.png`` is made.

    python bench/hud_image.py docs/images/hud.png [WxH]
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import pygame  # noqa: E402

from flightnav.app.live.hud import BASE_SIZE, Hud  # noqa: E402
from flightnav.app.live.hudstate import sample_state  # noqa: E402


def main(argv=None) -> int:
    """``python bench/hud_image.py OUT.png [WxH]``: save the HUD's sample frame drawn headless (the docs screenshot)."""
    args = sys.argv[1:] if argv is None else list(argv)
    if not args or args[0] in ("-h", "--help"):
        print(main.__doc__)
        return 0 if args else 2
    size = tuple(int(v) for v in args[1].lower().split("x")) if len(args) > 1 else BASE_SIZE
    pygame.image.save(Hud(size).render(sample_state()), args[0])
    print(args[0])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
