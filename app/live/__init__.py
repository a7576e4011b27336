"""Live pilot-in-the-loop flights: ``flightnav fly`` (docs/cli.md), as a package of small rooms.

* :mod:`.pacing`: the fixed-step :class:`Pacer` against the wall clock, the time accelerations;
* :mod:`.navigation`: :class:`LiveNav`, the pure SINS and the SINS/BDII filter on the loop's
  blocks, built as a replay builds them (:mod:`app.navsetup`), so a replay of the saved flight
  reproduces it bit for bit;
* :mod:`.feed`: the Rerun viewer feed (:class:`ViewerFeed`) and :func:`view_flight`;
* :mod:`.flight`: one :class:`LiveFlight` (aircraft, loop, flight file, navigation, feed);
* :mod:`.session`: :class:`FlySession`, flights one after the other, in a window or headless;
* :mod:`.devices`, :mod:`.controls`, :mod:`.keys`: joystick and keyboard input, the controls
  mapping (docs/controls.md), the keyboard stick;
* :mod:`.hud`, :mod:`.hudstate`: the HUD drawn on a pygame surface, and what it shows.

pygame is imported by the devices, keys and HUD modules only, when a session opens its window
or reads its input: importing this package (``flightnav replay --rrd`` uses
:func:`view_flight`) does not import it.
"""

from ..replay import outages_from_events
from .errors import LiveError
from .feed import ViewerFeed, view_flight
from .flight import FlightResult, LiveFlight
from .navigation import LiveNav
from .pacing import FRAME_HZ, MAX_CATCHUP_S, SPEED_LABELS, SPEEDS, Pacer, parse_speed
from .session import BLOCK_S, FlyOptions, FlySession, display_problem, replay_command

__all__ = [
    "SPEEDS",
    "SPEED_LABELS",
    "FRAME_HZ",
    "MAX_CATCHUP_S",
    "BLOCK_S",
    "LiveError",
    "FlyOptions",
    "Pacer",
    "LiveNav",
    "ViewerFeed",
    "LiveFlight",
    "FlightResult",
    "FlySession",
    "display_problem",
    "parse_speed",
    "replay_command",
    "view_flight",
    "outages_from_events",
]
