"""The first-run note: one line on stderr while numba compiles flightnav's kernels (cold cache).

Every kernel is compiled lazily on its first call and kept in numba's on-disk cache
(:mod:`flightnav.nav.kernels`), so only the first command on a machine compiles; this module
has the command line say so while it happens, and nothing on later runs.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import uuid

#: Rough time the first run of a command spends compiling the kernels it calls, s, on 2 cores
#: (``bench/first_run.py``; a loaded machine takes longer).
COMPILE_ESTIMATE_S = {"run": 4, "replay": 14, "fly": 15, "export": 6, "import": 4, "study": 14}
#: Environment variable that arms the note in the worker processes a command spawns
#: (``replay --runs N``): ``SECONDS:TOKEN``; whichever process compiles first creates the
#: file TOKEN and prints the note, the others stay silent.
COMPILE_NOTE_ENV = "FLIGHTNAV_COMPILE_NOTE"
#: Modules whose compiles the note is about (numba's own helpers compile inside them).
_OWN_MODULES = ("flightnav.",)


def compile_note_text(estimate_s) -> str:
    """The one line printed when a command starts compiling kernels (:func:`first_compile_note`)."""
    about = f", about {estimate_s:g} s" if estimate_s else ""
    return f"flightnav: compiling the simulation and navigation kernels for this machine (first run only{about})..."


try:
    from numba.core.event import Listener as _Listener
except ImportError:  # pragma: no cover - numba without its event API: no note
    _Listener = object


class _CompileNote(_Listener):
    """numba event listener: prints :func:`compile_note_text` at the first compile of one of
    flightnav's kernels in this process. numba raises ``numba:compile`` only on a cache miss
    (a kernel loaded from the cache raises nothing), so nothing is printed on a warm cache."""

    def __init__(self, estimate_s, token: str | None):
        self.estimate_s = estimate_s
        self.token = token
        self.done = False

    def on_start(self, event) -> None:
        if self.done:
            return
        data = event.data if isinstance(event.data, dict) else {}
        module = getattr(getattr(data.get("dispatcher"), "py_func", None), "__module__", "") or ""
        if not module.startswith(_OWN_MODULES):
            return
        self.done = True
        if self.token:  # one note for the command and all its workers
            try:
                os.close(os.open(self.token, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
            except FileExistsError:
                return
            except OSError:
                pass
        stream = sys.stderr
        try:  # on a terminal, over a progress line that may be showing
            tty = hasattr(stream, "isatty") and stream.isatty()
            stream.write(("\r\x1b[K" if tty else "") + compile_note_text(self.estimate_s) + "\n")
            stream.flush()
        except (OSError, ValueError):  # stderr closed: a note only
            pass

    def on_end(self, event) -> None:
        pass


def _register(listener) -> bool:
    try:
        from numba.core import event

        event.register("numba:compile", listener)
        return True
    except Exception:  # pragma: no cover - a note only
        return False


@contextlib.contextmanager
def first_compile_note(command: str):
    """While a command runs: print one line on stderr when it starts compiling kernels that
    are not in numba's cache (the first run on a machine, or after the sources changed), and
    nothing on later runs. Worker processes it spawns inherit the note through
    :data:`COMPILE_NOTE_ENV` and print it only if nobody has yet."""
    estimate = COMPILE_ESTIMATE_S.get(command)
    token = os.path.join(tempfile.gettempdir(), f"flightnav-compiling-{os.getpid()}-{uuid.uuid4().hex[:12]}")
    listener = _CompileNote(estimate, token)
    registered = _register(listener)
    previous = os.environ.get(COMPILE_NOTE_ENV)
    os.environ[COMPILE_NOTE_ENV] = f"{estimate or 0}:{token}"
    try:
        yield listener
    finally:
        if previous is None:
            os.environ.pop(COMPILE_NOTE_ENV, None)
        else:
            os.environ[COMPILE_NOTE_ENV] = previous
        if registered:
            from numba.core import event

            with contextlib.suppress(Exception):
                event.unregister("numba:compile", listener)
        with contextlib.suppress(OSError):
            os.unlink(token)


def arm_from_environment() -> None:
    """In a worker process of a command (:data:`COMPILE_NOTE_ENV` set): arm the note."""
    value = os.environ.get(COMPILE_NOTE_ENV)
    if not value or ":" not in value:
        return
    seconds, token = value.split(":", 1)
    try:
        estimate = float(seconds) or None
    except ValueError:
        estimate = None
    if token and os.path.isabs(token):
        _register(_CompileNote(estimate, token))


