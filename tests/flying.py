"""Small helpers for tests that fly JSBSim through the real flight loop."""

from __future__ import annotations

import math

import numpy as np

from flightnav.app.loop import FlightLoop
from flightnav.flightmodel.aircraft import Aircraft, Controls, InitialConditions

PAPER_IC = InitialConditions(math.radians(29.0), math.radians(-95.0), 1000.0, math.radians(321.0), 55.0)


class FunctionSource:
    """Input source from a function of time (and the trimmed controls)."""

    name = "test-function"

    def __init__(self, fn=None):
        self.fn = fn
        self.trim = Controls()

    def reset(self, trim, state):
        self.trim = trim

    def controls(self, state):
        if self.fn is None:
            return self.trim
        return self.fn(state.t_s, self.trim)

    def drain_events(self):
        return []


def wobble(t, trim):
    """A maneuvering stick: incommensurate sinusoids on every axis."""
    return Controls(0.15 * math.sin(0.7 * t), 0.05 * math.sin(0.31 * t) + 0.02, 0.05 * math.sin(0.2 * t), trim.throttle)


class Collect:
    """Sink keeping every block in memory."""

    def __init__(self):
        self.truth, self.imu, self.pilot, self.events = [], [], [], []
        self.end = None

    def on_block(self, b):
        if b.truth is not None:
            self.truth.append(b.truth)
        if b.imu is not None:
            self.imu.append(b.imu)
        if b.pilot is not None:
            self.pilot.append(b.pilot)

    def on_event(self, t, kind, detail):
        self.events.append((t, kind, detail))

    def on_end(self, reason, detail, duration):
        self.end = (reason, detail, duration)

    @staticmethod
    def _cat(blocks):
        return {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]} if blocks else {}

    def arrays(self):
        return self._cat(self.truth), self._cat(self.imu), self._cat(self.pilot)


def fly(seconds, fn=None, ic=PAPER_IC, aircraft="c172p", rate=200, imu_rate=None, pilot_rate=25, block_steps=None, source=None):
    ac = Aircraft(aircraft, rate)
    ac.initialize(ic)
    sink = Collect()
    loop = FlightLoop(ac, source or FunctionSource(fn), imu_rate_hz=imu_rate or rate, pilot_rate_hz=pilot_rate,
                      duration_s=seconds, sinks=[sink], block_steps=block_steps)
    loop.run()
    return sink, loop


def fly_file(tmp_path_factory, scenario: str, duration_s: float | None = None):
    """Fly a shipped scenario headless (to its end, or for ``duration_s``) into a temporary flight file."""
    from flightnav.app.run import fly_scenario
    from flightnav.app.scenario import load_scenario

    sc = load_scenario(scenario)
    if duration_s is not None:
        sc = sc.with_overrides(duration_s=duration_s)
    out = tmp_path_factory.mktemp(scenario) / f"{scenario}.h5"
    path, end, _ = fly_scenario(sc, out, progress=False, background_writer=False)
    assert end[0] == "duration"
    return path
