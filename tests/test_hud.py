"""The HUD (app/live/hud.py) drawn headless: horizon geometry and senses, status colours and texts, PNG output."""

import math
import os
import subprocess
import sys
from pathlib import Path

import pygame
import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from flightnav.app.live.hud import BDII_COLOURS, Hud  # noqa: E402
from flightnav.app.live.hudstate import DASH, HudState, format_error_m, format_sim_time, sample_state  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def hud():
    return Hud()


def is_sky(c):  # blue
    return c.b > c.r + 40 and c.b < 240


def is_ground(c):  # brown (not the yellow of the aircraft symbol)
    return c.r > c.b + 40 and c.r < 200


def horizon_y(surf, x, y0, y1):
    """Scan column x from y0 down to y1; the y of the first ground pixel below a sky pixel."""
    last_sky = None
    for y in range(y0, y1):
        c = surf.get_at((x, y))
        if is_sky(c):
            last_sky = y
        elif is_ground(c) and last_sky is not None:
            return y
    raise AssertionError(f"no sky-to-ground transition in column {x}, y {y0}..{y1}")


def test_renders_without_a_display(hud):
    # In a fresh process that never opens a window (nor initializes pygame's display).
    code = (
        "import pygame; from flightnav.app.live.hud import Hud; from flightnav.app.live.hudstate import sample_state; "
        "s = Hud().render(sample_state()); "
        "assert not pygame.display.get_init(); print(s.get_size())"
    )
    env = dict(os.environ, SDL_VIDEODRIVER="dummy", PYGAME_HIDE_SUPPORT_PROMPT="1")
    p = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, cwd=ROOT, env=env, timeout=60)
    assert p.returncode == 0 and p.stdout.strip() == "(1024, 640)", p.stderr

    surf = hud.render(HudState())
    assert surf.get_size() == (1024, 640)
    # Something was drawn everywhere it should: the horizon area is not the background.
    adi = hud.rects["adi"]
    assert is_sky(surf.get_at((adi.centerx + 90, adi.centery - 30)))
    # The same frame on other surface formats (a window's 32-bit, 24-bit, per-pixel alpha).
    for flags, depth in ((0, 24), (pygame.SRCALPHA, 32)):
        other = pygame.Surface((1024, 640), flags, depth)
        hud.draw(other, HudState())
        assert is_ground(other.get_at((adi.centerx + 90, adi.centery + 30)))


def test_level_attitude_puts_the_horizon_through_the_centre(hud):
    surf = hud.render(HudState(roll=0.0, pitch=0.0))
    cx, cy = hud.adi_center
    for x in (cx - 135, cx - 30, cx + 30, cx + 135):  # beside the symbol's wings
        assert is_sky(surf.get_at((x, cy - 30)))
        assert is_ground(surf.get_at((x, cy + 30)))
        assert abs(horizon_y(surf, x, cy - 40, cy + 40) - cy) <= 2


@pytest.mark.parametrize("sign", [1, -1])
def test_right_bank_raises_the_right_side_of_the_horizon(hud, sign):
    """Roll > 0 (right wing down): the horizon turns counter-clockwise on the screen."""
    bank = math.radians(30.0) * sign
    surf = hud.render(HudState(roll=bank))
    cx, cy = hud.adi_center
    dx = 100
    # Right of the symbol, above the centre: ground in a right bank, sky in a left bank.
    right, left = surf.get_at((cx + dx, cy - 30)), surf.get_at((cx - dx, cy + 30))
    if sign > 0:
        assert is_ground(right) and is_sky(left)
    else:
        assert is_sky(right) and is_ground(left)
    # The horizon crosses the columns at cy -+ dx tan(bank).
    rise = dx * math.tan(bank)
    assert abs(horizon_y(surf, cx + dx, cy - 100, cy + 100) - (cy - rise)) <= 3
    assert abs(horizon_y(surf, cx - dx, cy - 100, cy + 100) - (cy + rise)) <= 3


def test_bank_pointer_moves_opposite_to_the_bank(hud):
    """The sky pointer turns with the horizon: left of the top index in a right bank."""
    cx, cy = hud.adi_center

    def pointer_x(roll_deg):
        surf = hud.render(HudState(roll=math.radians(roll_deg)))
        adi = hud.rects["adi"]
        xs = [x for x in range(adi.x, adi.right) for y in range(adi.y, cy - 100) if surf.get_at((x, y))[:3] == (255, 204, 0)]
        return sum(xs) / len(xs)

    assert pointer_x(30) < cx - 40
    assert pointer_x(-30) > cx + 40
    assert abs(pointer_x(0) - cx) < 3


@pytest.mark.parametrize("pitch_deg", [10.0, -10.0])
def test_pitch_up_moves_the_horizon_down(hud, pitch_deg):
    surf = hud.render(HudState(pitch=math.radians(pitch_deg)))
    cx, cy = hud.adi_center
    expect = cy + pitch_deg * hud.px_per_deg  # nose up: horizon below the symbol
    x = cx + 90
    assert abs(horizon_y(surf, x, round(expect) - 30, round(expect) + 30) - expect) <= 2
    probe = surf.get_at((x, round(cy + math.copysign(45, pitch_deg))))
    assert is_sky(probe) if pitch_deg > 0 else is_ground(probe)


@pytest.mark.parametrize("state", ["tracking", "outage", "off"])
def test_bdii_state_shows_in_its_colour(hud, state):
    surf = hud.render(HudState(bdii=state))
    badge = hud.rects["bdii"]
    assert tuple(surf.get_at((badge.x + 10, badge.centery)))[:3] == BDII_COLOURS[state]
    assert hud.texts["bdii"] == state.upper()
    assert len(set(BDII_COLOURS.values())) == 3


def ink_box(surf, rect, threshold=200):
    """Bounding box (w, h) of the bright pixels inside rect, or None."""
    xs, ys = [], []
    for y in range(rect.y, rect.bottom):
        for x in range(rect.x, rect.right):
            c = surf.get_at((x, y))
            if min(c.r, c.g, c.b) > threshold:
                xs.append(x)
                ys.append(y)
    return (max(xs) - min(xs) + 1, max(ys) - min(ys) + 1) if xs else None


def test_missing_errors_render_as_a_dash(hud):
    assert format_error_m(None) == DASH == "\u2014"
    assert format_error_m(float("nan")) == DASH
    assert format_error_m(3.44) == "3.4 m"
    assert format_error_m(12345.6) == "12,346 m"

    surf = hud.render(HudState(sins_error_m=None, sins_bdii_error_m=None))
    assert hud.texts["sins_error"] == DASH and hud.texts["sins_bdii_error"] == DASH
    for key in ("sins_error", "sins_bdii_error"):
        w, h = ink_box(surf, hud.rects[key])
        assert w >= 10 and h <= 5, (key, w, h)  # a dash: wide and flat

    surf = hud.render(HudState(sins_error_m=412.7, sins_bdii_error_m=3.4))
    assert hud.texts["sins_error"] == "412.7 m" and hud.texts["sins_bdii_error"] == "3.4 m"
    for key in ("sins_error", "sins_bdii_error"):
        w, h = ink_box(surf, hud.rects[key])
        assert h > 12, (key, w, h)  # digits


def test_status_texts(hud):
    hud.render(HudState(sim_time_s=3723.46, rtf=0.98, time_accel="4x", paused=True, lost_time_s=1.5, marks=3))
    t = hud.texts
    assert t["sim_time"] == "1:02:03.4" == format_sim_time(3723.46)
    assert t["rtf"] == "0.98\u00d7" and t["speed"] == "4x" and t["state"] == "PAUSED"
    assert t["lost_time"] == "1.50 s" and t["marks"] == "3"


def test_warning_banner_and_stick_cross(hud):
    warn = hud.rects["warning"]
    quiet = hud.render(HudState())
    assert tuple(quiet.get_at((warn.x + 6, warn.centery)))[:3] != (255, 176, 0)
    loud = hud.render(HudState(warning="joystick unplugged: controls centred"))
    assert tuple(loud.get_at((warn.x + 6, warn.centery)))[:3] == (255, 176, 0)

    stick = hud.rects["stick"]

    def cross_centre(roll, pitch):
        surf = hud.render(HudState(stick_roll=roll, stick_pitch=pitch))
        pts = [(x, y) for x in range(stick.x - 10, stick.right + 10) for y in range(stick.y - 10, stick.bottom + 10)
               if surf.get_at((x, y))[:3] == (255, 204, 0)]
        return sum(p[0] for p in pts) / len(pts), sum(p[1] for p in pts) / len(pts)

    x0, y0 = cross_centre(0, 0)
    assert abs(x0 - stick.centerx) < 2 and abs(y0 - stick.centery) < 2
    x, y = cross_centre(0.5, 0.5)  # stick right and back: right and down
    assert x > x0 + 20 and y > y0 + 20


def test_help_overlay_lists_standard_and_extra_keys(hud):
    st = HudState(show_help=True, help=(("Arrows", "stick"), ("P", "pause again")), help_key="H")
    lines = hud._help_lines(st)
    assert [k for k, _ in lines] == ["P", "G", "M", "R", "Esc", "Arrows"]
    plain = hud.render(HudState())
    shown = hud.render(st)
    c = hud.rects["adi"].center
    assert plain.get_at(c) != shown.get_at(c)


def test_save_png(tmp_path, hud):
    path = tmp_path / "hud.png"
    pygame.image.save(hud.render(sample_state()), str(path))
    back = pygame.image.load(str(path))
    assert back.get_size() == (1024, 640)
    assert path.stat().st_size > 10_000
    # Another size scales the layout.
    small = Hud((800, 500))
    surf = small.render(HudState())
    assert surf.get_size() == (800, 500)
    cx, cy = small.adi_center
    assert abs(horizon_y(surf, cx + 110, cy - 30, cy + 30) - cy) <= 2
