"""Signals and races around a flight being written, with real ``flightnav`` processes:
SIGTERM to the whole process group (``timeout``, systemd, Slurm, ``docker stop``), a second
run or ``recover`` on the output of a run still flying, a file appearing at ``-o`` meanwhile,
and output paths refused before flying."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from clitools import without_compile_note

ROOT = Path(__file__).resolve().parents[1]
FLIGHTNAV = [sys.executable, "-m", "flightnav.app.cli"]
ENV = dict(os.environ, JSBSIM_DEBUG="0", SDL_VIDEODRIVER="dummy")
SCRIPT = "script:" + str(ROOT / "assets" / "scenarios" / "maneuvers-short.toml")
TIMEOUT = shutil.which("timeout")


def flightnav(*args, timeout=120):
    return subprocess.run(FLIGHTNAV + [str(a) for a in args], capture_output=True, text=True, cwd=ROOT, env=ENV,
                          timeout=timeout)


def one_line_error(p) -> str:
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    err = without_compile_note(p.stderr)
    assert err and "\n" not in err and "Traceback" not in err, err
    return err


def info(path) -> dict:
    p = flightnav("info", path, "--json")
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


class Flying:
    """``timeout -s TERM 600 flightnav ARGS`` in the background, as a batch system runs it.

    ``timeout`` puts itself and the command in a process group of their own; a SIGTERM to
    ``timeout`` makes it send SIGTERM to that whole group, exactly as when its time is up.
    """

    def __init__(self, out: Path, *args):
        if TIMEOUT is None:
            pytest.skip("needs coreutils' timeout")
        self.out = out
        self.part = out.with_name(out.name + ".part")
        self.proc = subprocess.Popen([TIMEOUT, "-s", "TERM", "600", *FLIGHTNAV, *map(str, args), "-o", str(out)],
                                     cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def wait_flying(self, timeout_s: float = 120.0) -> None:
        """Return once the flight has appended its first block: its journal holds rows (a block
        is tens of kB; its head record and the start event are about 200 bytes)."""
        deadline = time.monotonic() + timeout_s
        while True:
            segments = list(self.out.parent.glob(self.part.name + ".journal.*"))
            try:
                if any(p.stat().st_size > 4096 or not p.name.endswith("000000") for p in segments):
                    return
            except FileNotFoundError:
                pass
            if self.proc.poll() is not None:
                raise AssertionError(f"the flight ended before flying: {self.proc.communicate()}")
            assert time.monotonic() < deadline, "the flight did not start"
            time.sleep(0.05)

    def terminate(self) -> tuple[str, str]:
        """SIGTERM to the process group, as ``timeout`` sends it; wait for the end."""
        self.proc.send_signal(signal.SIGTERM)  # to timeout, which signals its whole group
        return self.proc.communicate(timeout=120)

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.communicate()


@pytest.fixture
def flying(tmp_path):
    started = []

    def start(out, *args):
        f = Flying(out, *args)
        started.append(f)
        f.wait_flying()
        return f

    yield start
    for f in started:
        f.kill()


RUN = ("run", "level", "--duration", "86400", "--quiet")
FLY = ("fly", "--no-window", "--no-viewer", "--input", SCRIPT, "--realtime")

# --------------------------------------------------------------------------------------------
# SIGTERM to the process group
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("command", [RUN, FLY], ids=["run", "fly"])
def test_sigterm_to_the_process_group_saves_the_flight(tmp_path, flying, command):
    out = tmp_path / "term.h5"
    f = flying(out, *command)
    stdout, stderr = f.terminate()
    assert f.proc.returncode == 130, (stdout, stderr)
    assert f"saved {out}" in stdout and "interrupted" in stdout, (stdout, stderr)
    assert "died" not in stderr, stderr
    d = info(out)
    assert d["complete"] and d["end_reason"] == "interrupted" and "SIGTERM" in d["end_detail"]
    assert d["duration_s"] > 0
    assert not f.part.exists() and not list(tmp_path.glob("*.journal.*")) and not list(tmp_path.glob("*.lock"))


# --------------------------------------------------------------------------------------------
# Races with a flight being written
# --------------------------------------------------------------------------------------------


def test_a_file_appearing_at_the_output_while_flying_is_not_overwritten(tmp_path, flying):
    out = tmp_path / "race.h5"
    f = flying(out, *RUN)
    out.write_text("someone else's file")  # appears while the run flies
    stdout, stderr = f.terminate()
    saved = tmp_path / "race-2.h5"
    err = without_compile_note(stderr)
    assert f.proc.returncode == 2 and "\n" not in err and "Traceback" not in err, (stdout, stderr)
    assert str(out) in err and str(saved) in err and "not overwritten" in err, err
    assert out.read_text() == "someone else's file"
    d = info(saved)
    assert d["complete"] and d["end_reason"] == "interrupted"
    assert not f.part.exists()


@pytest.fixture(scope="module")
def busy(tmp_path_factory):
    """One run flying to ``busy.h5`` for the tests that must not disturb it."""
    f = Flying(tmp_path_factory.mktemp("busy") / "busy.h5", *RUN)
    try:
        f.wait_flying()
        yield f
    finally:
        f.kill()


def test_a_second_run_to_the_same_output_refuses(busy):
    err = one_line_error(flightnav("run", "level", "--duration", "1", "--quiet", "-o", busy.out))
    assert "a flight is still being written to it" in err and "earlier run" not in err, err
    assert busy.proc.poll() is None and busy.part.exists()  # the first run flies on, untouched


def test_recover_refuses_the_part_of_a_run_still_flying(busy):
    err = one_line_error(flightnav("recover", busy.part))
    assert "a flight is still being written to it" in err, err
    assert not busy.out.exists()
    err = one_line_error(flightnav("info", busy.part))
    assert "still being written" in err, err
    assert busy.proc.poll() is None and busy.part.exists()


# --------------------------------------------------------------------------------------------
# Output paths checked before flying
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("command", [
    ("run", "level", "--duration", "5", "--quiet"),
    ("run", "level", "--duration", "5", "--quiet", "--force"),  # --force does not make a directory a file
    ("fly", "--no-window", "--no-viewer", "--input", SCRIPT, "--duration", "5"),
], ids=["run", "run-force", "fly"])
def test_an_output_that_is_a_directory_is_refused_before_flying(tmp_path, command):
    d = tmp_path / "flight.h5"
    d.mkdir()
    p = flightnav(*command, "-o", d)
    err = one_line_error(p)
    assert "is a directory" in err and str(d) in err, err
    assert "saved" not in p.stdout
    assert sorted(x.name for x in tmp_path.iterdir()) == ["flight.h5"] and not list(d.iterdir())
