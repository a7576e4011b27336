"""The first run on a machine: numba compiles the kernels a command calls, and says so once.

Each test runs its processes with an empty ``NUMBA_CACHE_DIR`` of its own (a cold cache, as
after install), then again with the same cache (warm). ``bench/first_run.py`` measures how
long the first run takes.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from flightnav.app.compilenote import (
    COMPILE_ESTIMATE_S,
    COMPILE_NOTE_ENV,
    compile_note_text,
)

ROOT = Path(__file__).resolve().parents[1]
NOTE = "flightnav: compiling"

# Two small kernels under the command line's note (what run/replay/fly do around their work)
SMALL = """
import numpy as np
from flightnav.app.compilenote import first_compile_note
from flightnav.nav.errorstate import _mm3, _skew
with first_compile_note("replay"):
    _skew(np.zeros(3))
    _mm3(np.eye(3), np.eye(3))
print("done")
"""

# A worker process of a command: armed by the environment alone (flightnav.app at import)
WORKER = """
import numpy as np
import flightnav.app.compilenote
from flightnav.nav.errorstate import _skew
_skew(np.zeros(3))
print("done")
"""


def _python(code, cache, env_extra=None, args=()):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    env.pop(COMPILE_NOTE_ENV, None)
    env.update(env_extra or {})
    p = subprocess.run([sys.executable, "-c", code, *map(str, args)], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=300)
    assert p.returncode == 0, p.stderr
    return p


def test_a_cold_cache_says_it_is_compiling_once_and_a_warm_one_says_nothing(tmp_path):
    cache = tmp_path / "numba"
    cold = _python(SMALL, cache)
    assert cold.stdout == "done\n"
    assert cold.stderr.count(NOTE) == 1, cold.stderr
    seconds = COMPILE_ESTIMATE_S["replay"]
    assert compile_note_text(seconds) in cold.stderr and f"about {seconds} s" in cold.stderr, cold.stderr
    warm = _python(SMALL, cache)
    assert warm.stdout == "done\n" and NOTE not in warm.stderr, warm.stderr


def test_the_workers_of_a_command_print_one_note_between_them(tmp_path):
    token = tmp_path / "token"
    env = {COMPILE_NOTE_ENV: f"8:{token}"}
    first = _python(WORKER, tmp_path / "numba-1", env)
    second = _python(WORKER, tmp_path / "numba-2", env)  # compiles too, but the note is out
    assert first.stderr.count(NOTE) == 1 and NOTE not in second.stderr, (first.stderr, second.stderr)
    assert token.exists()


def test_commands_that_compile_nothing_say_nothing(tmp_path):
    p = subprocess.run([sys.executable, "-m", "flightnav.app.cli", "scenarios"], cwd=ROOT, capture_output=True, text=True,
                       env=dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba")), timeout=120)
    assert p.returncode == 0 and NOTE not in p.stderr and "level" in p.stdout, p.stderr


# run and replay as a user runs them, and what their kernels compile: a minute on a loaded machine
CLI = """
import json, sys
from numba.core import event
from flightnav.app.cli import main
compiled = []
class Names(event.Listener):
    def on_start(self, ev):
        compiled.append(getattr(ev.data["dispatcher"].py_func, "__qualname__", "?"))
    def on_end(self, ev):
        pass
event.register("numba:compile", Names())
flight, names = sys.argv[1], sys.argv[2]
rc = main(["run", "level", "--duration", "1", "-o", flight, "--quiet", "--force"])
rc |= main(["replay", flight, "--quiet"])
json.dump(compiled, open(names, "w"))
raise SystemExit(rc)
"""


@pytest.mark.slow
def test_first_run_and_replay_say_they_compile_and_a_second_run_does_not(tmp_path):
    cache, flight, names = tmp_path / "numba", tmp_path / "f.h5", tmp_path / "compiled.json"
    cold = _python(CLI, cache, args=(flight, names))
    assert cold.stderr.count(NOTE) == 2, cold.stderr  # the run's kernels, then the replay's
    compiled = json.loads(names.read_text())
    assert "invert_pairs" in compiled and "sins_run" in compiled and "_F_into" in compiled, compiled
    # numba's message for an array assigned to a slice of another shape takes seconds to
    # compile: no kernel of flightnav's needs it
    assert not [n for n in compiled if "raise_with_shape_context" in n], compiled
    warm = _python(CLI, cache, args=(flight, names))
    assert NOTE not in warm.stderr and json.loads(names.read_text()) == [], warm.stderr
    info = subprocess.run([sys.executable, "-m", "flightnav.app.cli", "info", str(flight), "--json"], cwd=ROOT,
                          capture_output=True, text=True, env=dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "empty")),
                          timeout=120)
    assert info.returncode == 0 and json.loads(info.stdout)["duration_s"] > 0 and NOTE not in info.stderr, info.stderr
