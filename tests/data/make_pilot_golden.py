"""Record the virtual pilot's golden traces, ``tests/data/pilot_golden.npz``.

``tests/test_pilot.py`` asserts that :class:`flightnav.flightmodel.pilot.VirtualPilot`
reproduces these traces exactly (``np.array_equal`` on the float64 controls, events equal):
the controls (roll, pitch, rudder, throttle) at every pilot tick (every tick of the short
flights, every 4th or 10th of the long ones and a SHA-256 of all ticks) and the events of the
flights in ``test_pilot.GOLDEN_FLIGHTS`` (every maneuver type, both protections, timeouts,
tremor and gain changes; synthetic states, a point-mass response, and 150 s of the C172 and
60 s of the F16 in JSBSim). They replace a second, pure-Python copy of the control law that
the compiled one was held bit-identical against: a copy shares the code's mistakes, a
recording of what the law did cannot be edited along with it.

When regenerating is legitimate
    A deliberate change of the pilot's behaviour: its gains, loops, limits, a maneuver's
    rules, the tremor model, the noise draws. Say so in the commit, with the behaviour
    tests of ``tests/test_pilot.py`` (turns, climbs, protections...) still passing. Or a new
    JSBSim version (the two JSBSim flights are skipped on any other version than the one
    recorded here, ``jsbsim_version`` in the file).

When it is not
    Refactoring, moving code, optimizing, recompiling, upgrading numba or numpy: anything
    meant to keep the outputs the same. A golden test that fails then has found a change of
    behaviour; find it, do not re-record it away.

Run from the repository (the flights are those of the test file, loaded by path)::

    python tests/data/make_pilot_golden.py          # (re)write the file
    python tests/data/make_pilot_golden.py --check  # compare only, exit 1 on a difference
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("JSBSIM_DEBUG", "0")

import jsbsim  # noqa: E402
import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
TEST_FILE = HERE.parent / "test_pilot.py"


def load_tests():
    """``tests/test_pilot.py`` as a module (by its path: it is not on any import path)."""
    spec = importlib.util.spec_from_file_location("_test_pilot_golden", TEST_FILE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def record(T) -> dict:
    """Every golden flight's arrays, and the versions they were recorded with."""
    out = {}
    for name, (make, _in_jsbsim, stride) in T.GOLDEN_FLIGHTS.items():
        controls, events = make()
        out.update(T.golden_arrays(name, controls, events, stride))
        print(f"{name}: {len(controls)} ticks, {len(events)} events")
    try:
        commit = subprocess.run(["git", "-C", str(HERE), "rev-parse", "HEAD"], capture_output=True, text=True,
                                check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    out["jsbsim_version"] = np.array(jsbsim.__version__)
    out["numpy_version"] = np.array(np.__version__)
    out["recorded_at_commit"] = np.array(commit)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="compare with the stored traces, write nothing")
    ap.add_argument("-o", "--output", type=Path, default=HERE / "pilot_golden.npz")
    args = ap.parse_args(argv)
    T = load_tests()
    new = record(T)
    if args.check:
        with np.load(args.output) as z:
            old = {k: z[k] for k in z.files}
        meta = ("recorded_at_commit", "numpy_version")
        diff = [k for k in new if k not in meta and (k not in old or not np.array_equal(new[k], old[k]))]
        print("identical" if not diff else "differ: " + ", ".join(diff))
        return 1 if diff else 0
    np.savez_compressed(args.output, **new)
    print(f"{args.output}: {args.output.stat().st_size / 1024:.0f} KiB (JSBSim {jsbsim.__version__})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
