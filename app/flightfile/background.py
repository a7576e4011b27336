"""Writing a flight with the HDF5 and gzip work in a child process: :class:`BackgroundFlightWriter`.

The parent validates each call and writes it to the journal itself; the child
(``python -c "from flightnav.app.flightfile.background import _child_entry; ..."``) follows the
journal into the ``.part`` (:class:`~.journal.JournalReader` into :class:`~.store.Store`). The
pipe between them only carries the start, syncs, close and abort.
"""

from __future__ import annotations

import atexit
import os
import pathlib
import select
import signal
import socket
import subprocess
import sys
import threading
import time
import weakref

from ..text import one_line
from .journal import JournalReader, JournalWriter
from .lock import WriteLock
from .recording import WriterContext
from .schema import SCHEMA, FlightFileError, check_blocks, check_event, check_header, final_attrs, h5err, part_path
from .store import Store

__all__ = ["BackgroundFlightWriter", "WriterProcess"]


#: How often the child looks for new journal records while rows come in; idle, it backs
#: off to :data:`_POLL_MAX_S`.
_POLL_S = 0.1
_POLL_MAX_S = 1.0

_live_writers: "weakref.WeakSet[BackgroundFlightWriter]" = weakref.WeakSet()
_atexit_registered = False
_atexit_lock = threading.Lock()


def _close_live_writers() -> None:
    """atexit: hang up on the children of unclosed background writers and wait for them.

    Each child then closes its ``.part`` (readable by :func:`recover`) before this process
    ends; without the wait it would do so anyway, only later.
    """
    for w in list(_live_writers):
        w._hang_up(timeout=60.0)


def _child_entry(fd: int) -> None:
    """Entry point of the background writer process (``python -c``): serve the pipe ``fd``."""
    from multiprocessing.connection import Connection

    conn = Connection(fd)
    try:
        args = conn.recv()
    except (EOFError, OSError):
        return
    _child_main(conn, *args)
    # Everything is closed and the lock let go: end now. The interpreter's own teardown (h5py,
    # numpy) would keep the caller waiting in close() for about 0.05 s more.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def _child_main(conn, path, meta, initial, seeds, imu_attrs, pilot_source, run_id_hex, overwrite=False,
                lock_fd=-1) -> None:
    """Body of the background writer process: own the ``.part``, follow the parent's journal.

    The rows and events come through the journal, which the parent writes; the pipe only
    carries the start, ``("sync", position)``, ``("close", reason, detail, duration,
    position)`` and ``("abort", position)``. Replies ``("ok", payload)`` to them and sends
    ``("error", message)`` once when something fails. On EOF (the parent died or hung up
    without close), takes the journal's remaining whole records, writes them to the
    ``.part``, closes it so that it stays readable, and exits.

    SIGINT and SIGTERM are ignored: Ctrl-C, ``timeout``, systemd, Slurm and ``docker stop``
    signal the whole process group, and the parent decides when the flight ends (it closes
    the file, or dies and so hangs up). ``lock_fd`` is the parent's :class:`WriteLock`,
    shared: the lock lasts while this process lives, and is released when it exits.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    lock = WriteLock(pathlib.Path(path), fd=lock_fd) if lock_fd >= 0 else None
    try:
        store = Store(path, check_header(meta, initial, seeds, imu_attrs, pilot_source), bytes.fromhex(run_id_hex),
                       overwrite)
    except Exception as exc:
        conn.send(("error", one_line(exc)))
        conn.close()
        if lock is not None:
            lock.release()
        return
    conn.send(("ok", None))
    reader = JournalReader(store.part_path, bytes.fromhex(run_id_hex), store)
    error: str | None = None
    poller = select.poll()  # reused: Connection.poll(0) builds a selector per call
    poller.register(conn.fileno(), select.POLLIN)
    wait_s = _POLL_S

    def fail(exc: BaseException) -> str:
        msg = str(exc) if isinstance(exc, FlightFileError) else (
            f"{store.part_path}: background writer failed ({type(exc).__name__}: {h5err(exc)}); "
            f"run `flightnav recover {store.part_path}`")
        store.abort(keep_journal=True)  # the parent goes on journaling until it learns of it
        return one_line(msg)

    try:
        while True:
            if not poller.poll(int(wait_s * 1000)):
                if error is None:
                    try:
                        got = reader.pump()
                        store.flush()
                    except Exception as exc:
                        error = fail(exc)
                        conn.send(("error", error))
                        continue
                    wait_s = _POLL_S if got else min(_POLL_MAX_S, 2 * wait_s)
                continue
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                if error is None:
                    try:
                        reader.pump()  # the parent is gone: a record it did not finish is left out
                        store.abort()
                    except Exception:
                        store.abort(keep_journal=True)
                return
            op = msg[0]
            if error is not None:
                if op in ("close", "abort", "sync"):
                    conn.send(("error", error))
                    if op != "sync":
                        return
                continue
            try:
                if op == "sync":
                    reader.pump(msg[1])
                    store.flush()
                    conn.send(("ok", None))
                elif op == "close":
                    reason, detail, duration_s, upto = msg[1:]
                    reader.pump(upto)
                    final = final_attrs(reason, detail, duration_s, store.count("truth"), store.last_truth_time)
                    conn.send(("ok", str(store.close(final))))
                    return
                elif op == "abort":
                    reader.pump(msg[1])
                    store.abort()
                    conn.send(("ok", None))
                    return
                elif op == "discard":  # a flight that never started: no file at all
                    store.discard()
                    conn.send(("ok", None))
                    return
                else:
                    raise ValueError(f"unknown request {op!r}")
            except Exception as exc:
                error = fail(exc)
                conn.send(("error", error))
                if op in ("close", "abort"):
                    return
    except (BrokenPipeError, EOFError, OSError):
        store.abort(keep_journal=True)
    finally:
        reader.close()
        try:
            conn.close()
        except Exception:
            pass
        if lock is not None:
            lock.release()


class WriterProcess:
    """A background writer's child process, started before its flight is ready to write.

    The child's start (a Python interpreter importing numpy and h5py, about 0.2 s) then runs
    on another core while the caller loads its aircraft; :class:`BackgroundFlightWriter`
    takes it (``process=``) and sends it the header. It holds the output's
    :class:`~.lock.WriteLock` from now on. If the flight is not written after all,
    :meth:`cancel` ends the child (it never creates a file) and releases the lock.

    Raises
    ------
    FlightFileError
        The output is being written by another process, or no child could be started.
    """

    def __init__(self, path):
        from multiprocessing.connection import Connection

        self.path = pathlib.Path(path)
        self.taken = False
        self.lock = WriteLock(self.path)
        ours, theirs = socket.socketpair()
        fd = theirs.fileno()
        # the signals are ignored first thing, before the imports: a group's SIGTERM may come at once
        code = (f"import signal; signal.signal(signal.SIGINT, signal.SIG_IGN); "
                f"signal.signal(signal.SIGTERM, signal.SIG_IGN); "
                f"from {__name__} import _child_entry; _child_entry({fd})")
        fds = (fd,) if self.lock.fd < 0 else (fd, self.lock.fd)
        try:
            self.proc = subprocess.Popen([sys.executable, "-c", code], pass_fds=fds, stdin=subprocess.DEVNULL)
        except OSError as exc:
            ours.close()
            theirs.close()
            self.lock.release()
            raise FlightFileError(f"{part_path(self.path)}: cannot start the background writer ({h5err(exc)}); "
                                  f"use FlightWriter instead") from None
        theirs.close()
        self.conn = Connection(ours.detach())

    def cancel(self) -> None:
        """End a child no writer took (it exits without creating a file); release the lock."""
        if self.taken:
            return
        self.taken = True
        try:
            self.conn.close()
        except Exception:
            pass
        try:
            self.proc.wait(timeout=30.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.lock.release()


class BackgroundFlightWriter(WriterContext):
    """:class:`FlightWriter` with the HDF5 and gzip work in a child process.

    Same parameters, methods and file content as :class:`FlightWriter`. Each call is
    validated in the calling process (``ValueError`` at the call site); :meth:`append` and
    :meth:`add_event` then write their rows to the journal themselves (one ``writev``: about
    60 µs of CPU per second of flight, checks and crc32s included), which makes them survive
    a SIGKILL of either process or of both at once. The child reads the journal as it grows,
    writes whole chunks to the
    ``.part`` and deletes the journal segments its flushes make redundant; nothing goes
    through the pipe per block.

    Parameters
    ----------
    path, meta, initial, seeds, imu_attrs, pilot_source
        As for :class:`FlightWriter`.
    start_timeout_s : float
        How long to wait for the child to start and create the file.
    process : WriterProcess, optional
        The child, started earlier for this path (see :class:`WriterProcess`); by default
        one is started here.
    wait : bool
        Wait here for the child to have created the ``.part`` (default). With False the
        child creates it (about 0.1 s of HDF5 work) while the caller goes on; the first
        call waits for it, and raises what it would have raised here. A writer that ends up
        not writing at all is ended with :meth:`discard`.

    Notes
    -----
    The child is ``sys.executable -c ...`` started with :mod:`subprocess`, importing only
    this module: unlike multiprocessing's "spawn" and "forkserver" it never re-imports the
    caller's ``__main__`` (which re-runs a script without an ``if __name__ == "__main__"``
    guard), and unlike "fork" it is safe with the threads of jsbsim, pygame and rerun.
    It ignores SIGINT and SIGTERM (Ctrl-C, ``timeout``, systemd and ``docker stop`` signal the
    whole process group; the caller decides when the flight ends). It shares the caller's
    lock ``path.lock``, which so lasts until both have finished with the file. If the calling
    process dies without :meth:`close` (even by SIGKILL), the
    child takes what the journal holds, writes it to the ``.part``, closes it (readable by
    :func:`recover`) and exits. An error in the child is raised as :class:`FlightFileError`
    at the next call, or at :meth:`close`. The child lags the journal by up to
    :data:`_POLL_S` (more when it is busy): that costs disk (journal segments), never memory.
    """

    def __init__(self, path, meta: dict, initial: dict, seeds: dict, imu_attrs: dict, pilot_source: str,
                 *, start_timeout_s: float = 60.0, overwrite: bool = False, process: WriterProcess | None = None,
                 wait: bool = True):
        global _atexit_registered

        self.path = pathlib.Path(path)
        self.part_path = part_path(self.path)
        check_header(meta, initial, seeds, imu_attrs, pilot_source)  # ValueError here, not in the child
        self._rows = {g: 0 for g in SCHEMA}
        self._closed = False
        self._error: str | None = None
        self._journal: JournalWriter | None = None
        self._lock: WriteLock | None = None
        run_id = os.urandom(16)
        if process is None:
            process = WriterProcess(self.path)
        elif process.path != self.path or process.taken:
            raise ValueError(f"WriterProcess for {process.path} cannot write {self.path} (one writer per process)")
        process.taken = True
        self._lock, self._proc, self._conn = process.lock, process.proc, process.conn
        # one poll object, reused: Connection.poll(0) builds a selector per call (~30 us)
        self._poller = select.poll()
        self._poller.register(self._conn.fileno(), select.POLLIN)
        with _atexit_lock:
            if not _atexit_registered:
                atexit.register(_close_live_writers)
                _atexit_registered = True
        _live_writers.add(self)
        self._run_id, self._start_timeout_s = run_id, start_timeout_s
        try:
            self._send((str(self.path), dict(meta), dict(initial), dict(seeds), dict(imu_attrs), pilot_source,
                        run_id.hex(), bool(overwrite), self._lock.fd))
        except FlightFileError:
            self._start_failed()
            raise
        if wait:
            self._started()

    def _started(self) -> None:
        """Wait (once) for the child to have created the ``.part``; then open the journal."""
        if self._journal is not None:
            return
        try:
            self._await("starting", timeout=self._start_timeout_s)
            self._journal = JournalWriter(self.part_path, self._run_id)
        except FlightFileError:
            self._start_failed()
            raise

    def _start_failed(self) -> None:
        self._closed = True
        try:
            self._conn.send(("abort", (0, 0)))
        except Exception:
            pass
        self._hang_up(timeout=5.0)

    @property
    def pid(self) -> int:
        """Process id of the child that owns the file."""
        return self._proc.pid

    @property
    def rows(self) -> dict[str, int]:
        """Rows sent so far per group (``truth``, ``imu``, ``pilot``, ``events``)."""
        return dict(self._rows)

    @property
    def closed(self) -> bool:
        """True after :meth:`close` or :meth:`abort`."""
        return self._closed

    # -- plumbing -----------------------------------------------------------------------------
    def _died(self) -> FlightFileError:
        try:
            code = self._proc.wait(timeout=1.0)
        except subprocess.TimeoutExpired:
            code = None
        return FlightFileError(
            f"{self.part_path}: the background writer process died (exit code {code}); "
            f"run `flightnav recover {self.part_path}` to keep what it wrote"
        )

    def _check_child(self) -> None:
        if self._closed:
            raise ValueError(f"flight writer for {self.path} is closed")
        if self._journal is None:
            self._started()
        if self._error is None:
            try:
                while self._poller.poll(0):
                    kind, payload = self._conn.recv()
                    if kind == "error":
                        self._error = payload
            except (EOFError, OSError):
                raise self._died() from None
        if self._error is not None:
            raise FlightFileError(self._error)

    def _send(self, msg) -> None:
        try:
            self._conn.send(msg)
        except (BrokenPipeError, EOFError, OSError):
            raise self._died() from None

    def _await(self, what: str, timeout: float | None = None):
        """Wait for the child's reply to a synchronous request; return its payload."""
        deadline = None if timeout is None else time.monotonic() + timeout
        try:
            while True:
                if self._conn.poll(0.5):
                    kind, payload = self._conn.recv()
                    if kind == "ok":
                        return payload
                    self._error = payload
                    raise FlightFileError(payload)
                if self._proc.poll() is not None and not self._conn.poll(0):
                    raise self._died()
                if deadline is not None and time.monotonic() > deadline:
                    raise FlightFileError(
                        f"{self.part_path}: the background writer did not answer while {what} "
                        f"within {timeout:.0f} s; check the machine's load and retry")
        except (EOFError, OSError):
            raise self._died() from None

    def _hang_up(self, timeout: float) -> None:
        """Close our end of the pipe (the child then closes the ``.part``), reap the child, then
        release the lock (the child has let go of it by then)."""
        _live_writers.discard(self)
        if self._journal is not None:
            self._journal.close()
        try:
            self._conn.close()
        except Exception:
            pass
        try:
            self._proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self._proc.kill()  # it ignores SIGTERM; the journal keeps what it had not written
            self._proc.wait()
        if self._lock is not None:
            self._lock.release()

    # -- API ----------------------------------------------------------------------------------
    def append(self, truth: dict | None = None, imu: dict | None = None, pilot: dict | None = None) -> None:
        """Write one block of rows to the journal; see :meth:`FlightWriter.append`."""
        self._check_child()
        blocks = check_blocks(truth, imu, pilot)
        if not blocks:
            return
        rows = self._rows
        self._journal.rows(blocks, rows)
        for g, (_, n) in blocks.items():
            rows[g] += n

    def add_event(self, time_s: float, kind: str, detail: str = "") -> None:
        """Write an event to the journal; see :meth:`FlightWriter.add_event`."""
        self._check_child()
        t, kind, detail = check_event(time_s, kind, detail)
        self._journal.event(self._rows["events"], t, kind, detail)
        self._rows["events"] += 1

    def flush(self, wait: bool = False) -> None:
        """Check on the child; with ``wait``, also have it bring the datasets up to date.

        Parameters
        ----------
        wait : bool
            If True, return only once the child has written everything appended so far to
            the ``.part`` and flushed it (then the datasets hold every whole chunk and every
            event). If False (default), only raise the child's error, if any: rows are
            durable as soon as :meth:`append` returns, through the journal, and the child
            writes them to the ``.part`` within about :data:`_POLL_S`.
        """
        self._check_child()
        if wait:
            self._send(("sync", self._journal.position))
            self._await("flushing", timeout=None)

    def close(self, end_reason: str, end_detail: str = "", duration_s: float | None = None) -> pathlib.Path:
        """Finish the file once the child has written everything; see :meth:`FlightWriter.close`.

        Raises
        ------
        FlightFileError
            The child failed at some point (the ``.part`` is left for :func:`recover`).
        """
        if self._closed:
            raise ValueError(f"flight writer for {self.path} is closed")
        checked = final_attrs(end_reason, end_detail, duration_s, 0, 0.0)  # ValueError here, not in the child
        if duration_s is not None:
            duration_s = float(checked["duration_s"])
        self._started()
        self._closed = True
        try:
            if self._error is not None:
                raise FlightFileError(self._error)
            if self._journal.broken:
                raise FlightFileError(self._journal.broken)
            self._journal.close()
            self._send(("close", end_reason, end_detail, duration_s, self._journal.position))
            return pathlib.Path(self._await("closing", timeout=None))
        finally:
            self._hang_up(timeout=30.0)

    def discard(self) -> None:
        """End a writer that wrote nothing (a flight that could not start): the child deletes
        the ``.part`` and exits, and the lock goes. With rows or events written, this is
        :meth:`abort` (they are kept)."""
        if self._closed:
            return
        if any(self._rows.values()):
            return self.abort()
        self._end(("discard",), "discarding")

    def abort(self) -> None:
        """Stop without finishing: the child closes the ``.part`` (for :func:`recover`) and exits."""
        if self._closed:
            return
        self._end(None, "aborting")

    def _end(self, msg: tuple | None, what: str) -> None:
        """Send the child its last request (``msg``; None: ``abort`` up to the journal's end)
        and hang up, whatever happens."""
        try:
            self._started()
        except FlightFileError:
            return  # it never created a file
        self._closed = True
        try:
            self._journal.close()
            self._conn.send(msg if msg is not None else ("abort", self._journal.position))
            self._await(what, timeout=60.0)
        except Exception:
            pass
        finally:
            self._hang_up(timeout=30.0)
