"""Pilot input sources: what moves the stick, called by the flight loop at the pilot rate.

The flight loop (``app.loop.FlightLoop``, or any small loop) owns time. After the aircraft
is trimmed it calls :meth:`InputSource.reset` once with the trimmed controls and the state,
then, every pilot tick (``pilot_hz``, default 25 Hz: every 8th step at 200 Hz),
:meth:`InputSource.controls` with the latest :class:`~flightmodel.aircraft.AircraftState`,
and applies the returned :class:`~flightmodel.aircraft.Controls` (flightnav's sign
convention: positive roll = rolls right, positive pitch = nose up, positive rudder = nose
right, throttle 0..1; stick centred = trimmed) until the next tick. Events
(``(time_s, kind, detail)``) are collected with :meth:`InputSource.drain_events`.

Sources here:

:class:`HandsOff`
    Holds the trimmed controls.
:class:`ScriptedStick`
    Plays a table of stick positions against simulation time (linear or step
    interpolation; the end values are held before the first and after the last time).

Elsewhere: :class:`flightmodel.pilot.VirtualPilot` flies a list of maneuvers in closed loop;
the live app's joystick and keyboard sources are in :mod:`app.live.devices`.
"""

from __future__ import annotations

import bisect
import math
from itertools import pairwise

import numpy as np

from flightnav.flightmodel.aircraft import AircraftState, Controls

__all__ = ["InputSource", "HandsOff", "ScriptedStick"]


class InputSource:
    """Base class of pilot input sources (see the module docstring for the call protocol).

    Subclasses set ``name`` and implement :meth:`reset` and :meth:`controls`; events are
    appended to ``self._events`` as ``(time_s, kind, detail)`` and handed out by
    :meth:`drain_events`.
    """

    name: str = "input"

    def __init__(self) -> None:
        self._events: list[tuple[float, str, str]] = []

    def reset(self, trim: Controls, state: AircraftState) -> None:
        """Called once after the trim, before the first step."""
        raise NotImplementedError

    def controls(self, state: AircraftState) -> Controls:
        """Called every pilot tick with the latest state; returns the controls to apply."""
        raise NotImplementedError

    def drain_events(self) -> list[tuple[float, str, str]]:
        """Events ``(time_s, kind, detail)`` since the last call (oldest first)."""
        if not self._events:
            return []
        ev, self._events = self._events, []
        return ev


class HandsOff(InputSource):
    """Holds the trimmed controls (stick centred, trimmed throttle)."""

    name = "hands-off"

    def __init__(self) -> None:
        super().__init__()
        self._trim = Controls()

    def reset(self, trim: Controls, state: AircraftState) -> None:
        self._trim = trim

    def controls(self, state: AircraftState) -> Controls:
        return self._trim


class ScriptedStick(InputSource):
    """Stick positions from a table against simulation time (``state.t_s``).

    Parameters
    ----------
    time_s : array_like
        Strictly increasing times, s (at least one).
    roll, pitch, rudder, throttle : array_like or None
        Values at ``time_s`` (same length) in flightnav's convention; ``None`` holds the
        trimmed value of that channel.
    interpolation : "linear" or "step"
        ``step`` holds each value until the next time (zero-order hold). Before the first
        time and after the last the end values are held.
    """

    name = "scripted-stick"

    def __init__(self, time_s, roll=None, pitch=None, rudder=None, throttle=None, interpolation: str = "linear"):
        super().__init__()
        if interpolation not in ("linear", "step"):
            raise ValueError(f"interpolation {interpolation!r} not allowed; allowed: linear, step")
        t = [float(v) for v in np.asarray(time_s, dtype=float).ravel()]
        if not t:
            raise ValueError("time_s must hold at least one time")
        if not all(math.isfinite(v) for v in t):
            raise ValueError("time_s must be finite")
        if any(not (b > a) for a, b in pairwise(t)):
            raise ValueError("time_s must be strictly increasing")
        self._t = t
        self._step = interpolation == "step"
        self.interpolation = interpolation
        self._channels = []
        for name, arr in (("roll", roll), ("pitch", pitch), ("rudder", rudder), ("throttle", throttle)):
            if arr is None:
                self._channels.append(None)
                continue
            vals = [float(v) for v in np.asarray(arr, dtype=float).ravel()]
            if len(vals) != len(t):
                raise ValueError(f"{name} has {len(vals)} values but time_s has {len(t)}")
            if not all(math.isfinite(v) for v in vals):
                raise ValueError(f"{name} must be finite")
            self._channels.append(vals)
        self._trim = Controls()

    def reset(self, trim: Controls, state: AircraftState) -> None:
        self._trim = trim

    def value_at(self, t: float) -> tuple[float, float, float, float]:
        """(roll, pitch, rudder, throttle) at time ``t``, s."""
        ts = self._t
        n = len(ts)
        i = bisect.bisect_right(ts, t)  # ts[i-1] <= t < ts[i]
        trim = self._trim
        defaults = (trim.roll, trim.pitch, trim.rudder, trim.throttle)
        out = []
        for ch, d in zip(self._channels, defaults, strict=True):
            if ch is None:
                out.append(d)
            elif i == 0:
                out.append(ch[0])
            elif i >= n or self._step:
                out.append(ch[i - 1])
            else:
                t0 = ts[i - 1]
                w = (t - t0) / (ts[i] - t0)
                out.append(ch[i - 1] + w * (ch[i] - ch[i - 1]))
        return out[0], out[1], out[2], out[3]

    def controls(self, state: AircraftState) -> Controls:
        return Controls(*self.value_at(state.t_s))
