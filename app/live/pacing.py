"""Time of a live flight: the fixed-step :class:`Pacer` against the wall clock, and the speeds.

A fixed-step accumulator runs the simulation at its rate against the wall clock
(``time.perf_counter``): each frame (60 per second) runs the steps the clock owes, at most
:data:`MAX_CATCHUP_S` of wall time's worth; what a longer stall owes beyond that is given up
and reported as *lost time* (HUD, a ``stall`` event in the flight file), so a stall never
turns into a spiral. Pause freezes the simulation time; time acceleration 1x, 2x, 4x, 8x
multiplies the clock; ``max`` runs as fast as the machine allows (a frame runs steps for
:data:`MAX_FRAME_BUDGET_S` of wall time). Headless without ``--realtime`` is ``max``.
"""

from __future__ import annotations

import math

__all__ = ["SPEEDS", "SPEED_LABELS", "FRAME_HZ", "MAX_CATCHUP_S", "MAX_FRAME_BUDGET_S", "MAX_FRAME_SIM_S", "Pacer",
           "parse_speed"]

#: Time-acceleration settings (None: as fast as possible) and their labels (``app.live.hudstate.TIME_ACCELS``).
SPEEDS = (1.0, 2.0, 4.0, 8.0, None)
SPEED_LABELS = ("1x", "2x", "4x", "8x", "max")
#: Frames per second of the window (and of the headless paced loop).
FRAME_HZ = 60.0
#: Wall time a frame may catch up after a stall, s; what the clock owes beyond it is lost.
MAX_CATCHUP_S = 0.25
#: At ``max`` speed a frame runs steps for this long (wall), s, before it renders.
MAX_FRAME_BUDGET_S = 0.8 / FRAME_HZ
#: At ``max`` speed a frame runs at most this much simulated time (bounds a frame whatever the clock).
MAX_FRAME_SIM_S = 5.0


def parse_speed(text: str) -> int:
    """Index into :data:`SPEEDS` of ``"1"``, ``"2x"``, ``"max"``...; ValueError otherwise."""
    t = str(text).strip().lower()
    if t in ("max", "inf", "fast"):
        return len(SPEEDS) - 1
    t = t[:-1] if t.endswith("x") else t
    try:
        v = float(t)
    except ValueError:
        v = float("nan")
    for i, s in enumerate(SPEEDS):
        if s is not None and v == s:
            return i
    raise ValueError(f"speed {text!r} not allowed; allowed: {', '.join(SPEED_LABELS)}")


class Pacer:
    """Fixed-step accumulator: how many simulation steps the wall clock owes, frame by frame.

    Parameters
    ----------
    dt : float
        Simulation step, s.
    speed : float
        Simulated seconds per wall second (1, 2, 4, 8).
    max_catchup_s : float
        Wall time one frame may make up; beyond it the owed time is lost (no spiral).
    """

    def __init__(self, dt: float, speed: float = 1.0, max_catchup_s: float = MAX_CATCHUP_S):
        self.dt = float(dt)
        self.speed = float(speed)
        self.max_catchup_s = float(max_catchup_s)
        self.owed_s = 0.0  # simulated time owed to the clock, s
        self.lost_s = 0.0  # simulated time given up after stalls, s
        self.last: float | None = None

    def reset(self, now: float) -> None:
        """Start counting from ``now`` with nothing owed (start, resume, back from ``max``)."""
        self.last = float(now)
        self.owed_s = 0.0

    def due(self, now: float) -> tuple[int, float]:
        """Steps to run now and the simulated time lost in this frame (s)."""
        if self.last is None:
            self.reset(now)
        elapsed = max(0.0, float(now) - self.last)
        self.last = float(now)
        self.owed_s += elapsed * self.speed
        n = int(math.floor(self.owed_s / self.dt + 1e-9))
        cap = max(1, int(math.ceil(self.max_catchup_s * self.speed / self.dt - 1e-9)))
        lost = 0.0
        if n > cap:
            lost = (n - cap) * self.dt
            n = cap
        self.owed_s = max(0.0, self.owed_s - n * self.dt - lost)
        self.lost_s += lost
        return n, lost

    def lag(self, now: float) -> float:
        """Simulated time behind the clock at ``now`` (s), after the steps of this frame ran."""
        if self.last is None:
            return 0.0
        return self.owed_s + max(0.0, float(now) - self.last) * self.speed
