"""Deterministic flight rows for the flight-file tests, and a writer to kill.

The rows are identical whatever the block partition (only exactly rounded + and *), so a test
can compare a file with them bit for bit however it was written; and :func:`die_after`, a kill
right after some writing. Imported by tests/test_flightfile.py; run as a script it is the process the SIGKILL tests kill::

    python tests/flightgen.py OUT.h5 plain|background

writes block after block (``append`` then ``flush``), printing ``pid N`` (the background
writer's child, 0 for the in-process writer), ``flushed ROWS`` after each block and ``ready``
after 30 blocks, until it is killed.
"""

from __future__ import annotations

import os
import signal
import sys

import numpy as np

from flightnav.app.flightfile import SCHEMA, BackgroundFlightWriter, FlightWriter

META = dict(jsbsim_version="1.3.3", aircraft="c172p", sim_rate_hz=120.0, imu_rate_hz=200.0,
            pilot_rate_hz=120.0, scenario_name="unit test", scenario_toml="[flight]\nduration_s = 60\n",
            seed=20260509, created_utc="2026-05-09T07:35:25Z", flightnav_version="0.1.0")
INITIAL = dict(lat_rad=0.5, lon_rad=2.0, alt_m=1000.0, heading_rad=1.5,
               airspeed_m_s=55.0, pitch_rad=0.02, roll_rad=-0.01, on_ground=False)
SEEDS = {"pilot": 123, "imu": 456}
IMU_ATTRS = {"method": "exact inversion", "pairing": "two-sample"}


def _rows(group, a, b, time_of):
    k = np.arange(a, b, dtype=np.float64)
    out, col = {}, 0
    for c in SCHEMA[group]:
        if c.name == "time_s":
            out["time_s"] = time_of(k)
            continue
        w = c.width or 1
        cols = [k * (0.001 * (col + j + 1)) + (k % 97.0) * 0.125 + (col + j) for j in range(w)]
        col += w
        out[c.name] = cols[0] if c.width is None else np.stack(cols, axis=1)
    return out


def truth_rows(a, b):
    """Truth rows ``a..b-1`` at 200 Hz."""
    return _rows("truth", a, b, lambda k: k / 200.0)


def imu_rows(a, b):
    """IMU rows ``a..b-1``: row j covers truth rows j..j+1, so it ends at truth time j+1."""
    return _rows("imu", a, b, lambda k: (k + 1.0) / 200.0)


def pilot_rows(a, b):
    """Pilot rows ``a..b-1`` at 120 Hz."""
    return _rows("pilot", a, b, lambda k: k / 120.0)


def block(i):
    """Block i: truth rows 200i..200i+199, the imu rows ending in it, pilot rows within it."""
    return dict(truth=truth_rows(200 * i, 200 * i + 200),
                imu=imu_rows(max(0, 200 * i - 1), 200 * i + 199),
                pilot=pilot_rows(120 * i, 120 * i + 120))


def die_after(fn) -> None:
    """Run ``fn`` in a forked process, then SIGKILL that process: a kill right after ``fn``.

    Whatever ``fn`` returns (its writer) stays alive until the kill: the writer is never
    closed, aborted or garbage-collected, as in a killed run."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover (child)
        try:
            alive = fn()
            os.kill(os.getpid(), signal.SIGKILL)
            del alive
        except BaseException:
            import traceback

            traceback.print_exc()
        os._exit(3)
    _, status = os.waitpid(pid, 0)
    assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL, f"forked writer failed ({status})"


def write_until_killed(path: str, mode: str) -> None:
    cls = BackgroundFlightWriter if mode == "background" else FlightWriter
    w = cls(path, META, INITIAL, SEEDS, IMU_ATTRS, "autopilot")
    say(f"pid {getattr(w, 'pid', 0)}")
    i = 0
    while True:
        w.append(**block(i))
        w.flush()
        i += 1
        say(f"flushed {200 * i}")
        if i == 30:
            say("ready")


def say(text: str) -> None:
    """One line to stdout in one write (a kill never cuts it: ``print`` with PYTHONUNBUFFERED
    writes its words one by one)."""
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


if __name__ == "__main__":
    write_until_killed(sys.argv[1], sys.argv[2])
