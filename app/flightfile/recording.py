"""Writing a flight in process: :class:`FlightWriter` (and the ``with`` support both writers share).

Each ``append`` goes first to the journal (:class:`~.journal.JournalWriter`), then to the
chunk buffers of the ``.part`` (:class:`~.store.Store`); the lock (:class:`~.lock.WriteLock`)
is held from the start to ``close`` or ``abort``. :class:`~.background.BackgroundFlightWriter`
has the same API with the HDF5 work in a child process.
"""

from __future__ import annotations

import os
import pathlib

from .journal import JournalWriter
from .lock import WriteLock
from .schema import ROW_GROUPS, FlightFileError, check_blocks, check_event, check_header, final_attrs, part_path
from .store import Store

__all__ = ["FlightWriter"]


class WriterContext:
    """``with`` support shared by both writers: an exception aborts (keeps the ``.part``),
    a normal exit closes a writer that was not closed yet."""

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._closed:
            return
        if exc_type is not None:
            self.abort()
        else:
            self.close("unspecified", "the writer left its with-block without close()")


class FlightWriter(WriterContext):
    """Write one flight to ``path`` through a temporary ``path.part`` and its journal.

    Parameters
    ----------
    path : str or os.PathLike
        Final file name (conventionally ``*.h5``). Its parent directories are created. A file
        of that name is replaced at :meth:`close` only with ``overwrite``; otherwise the
        flight is saved as ``FILE-2.h5`` (the first free number) and :meth:`close` returns
        that name.
    meta : dict
        Root attributes: ``jsbsim_version``, ``aircraft``, ``sim_rate_hz``, ``imu_rate_hz``,
        ``pilot_rate_hz``, ``scenario_name``, ``scenario_toml`` (full text), ``seed`` (int), and
        optionally ``flightnav_version`` (default: the installed version) and
        ``created_utc`` (ISO 8601; default: now).
    initial : dict
        ``lat_rad, lon_rad, alt_m, heading_rad, airspeed_m_s, pitch_rad, roll_rad, on_ground``.
    seeds : dict
        Name of each random stream -> its int seed, e.g. ``{"pilot": 123, "imu": 456}``.
    imu_attrs : dict
        ``method`` and ``pairing`` (str) of the IMU synthesis, stored on ``/imu``.
    pilot_source : str
        Where the controls came from (e.g. "autopilot", "joystick"), stored on ``/pilot``.
    overwrite : bool
        Replace a file named ``path`` at :meth:`close` (default False: never replace one).

    Raises
    ------
    ValueError
        A key of the dicts is missing, unknown or of the wrong type.
    FlightFileError
        Another writer is writing to ``path`` (it holds ``path.lock``), the ``.part`` already
        exists (an unrecovered killed run), ``path`` is a directory, or the file cannot be
        created.

    Notes
    -----
    :meth:`append` first writes the rows, as they are, to the journal
    ``path.part.journal.NNNNNN`` (one ``writev`` and a crc32 per record: about 60 µs of CPU
    per second of flight, checks included), which makes them survive a SIGKILL of the
    process at once. They then wait in memory until a
    whole chunk (:data:`~.schema.CHUNK_ROWS` rows) can be written to the datasets: every compressed
    chunk is written once (HDF5 allocates a rewritten compressed chunk anew and does not
    reuse the old space, which made a file flushed every 200 rows 11 times larger).
    :meth:`flush` makes the written chunks durable with one HDF5 flush and deletes the
    journal segments then redundant; :meth:`close` writes the last partial chunks, deletes
    the journal and renames the ``.part``. Nothing is fsync'ed before :meth:`close`, so a
    power loss is not covered. :func:`recover` makes a finished file of a killed run's
    ``.part`` and journal. The writer holds the lock ``path.lock`` (:class:`WriteLock`)
    from its start to :meth:`close` or :meth:`abort`. Not thread-safe.
    """

    def __init__(self, path, meta: dict, initial: dict, seeds: dict, imu_attrs: dict, pilot_source: str,
                 *, overwrite: bool = False):
        self.path = pathlib.Path(path)
        self.part_path = part_path(self.path)
        self._closed = True
        self._store: Store | None = None
        self._journal: JournalWriter | None = None
        self._lock: WriteLock | None = None
        header = check_header(meta, initial, seeds, imu_attrs, pilot_source)
        run_id = os.urandom(16)
        self._lock = WriteLock(self.path)
        try:
            self._store = Store(self.path, header, run_id, overwrite)
        except FlightFileError:
            self._lock.release()
            raise
        try:
            self._journal = JournalWriter(self.part_path, run_id)
        except FlightFileError:
            self._store.discard()
            self._lock.release()
            raise
        self._closed = False

    # -- properties ---------------------------------------------------------------------------
    @property
    def rows(self) -> dict[str, int]:
        """Rows appended so far per group (``truth``, ``imu``, ``pilot``, ``events``)."""
        out = {g: self._store.count(g) for g in ROW_GROUPS}
        out["events"] = self._store.events
        return out

    @property
    def closed(self) -> bool:
        """True after :meth:`close` or :meth:`abort`."""
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"flight writer for {self.path} is closed")

    # -- writing ------------------------------------------------------------------------------
    def append(self, truth: dict | None = None, imu: dict | None = None, pilot: dict | None = None) -> None:
        """Append one block of rows to any of the ``truth``, ``imu`` and ``pilot`` groups.

        The rows survive a SIGKILL of the process as soon as this returns.

        Parameters
        ----------
        truth, imu, pilot : dict of array_like, optional
            Arrays keyed by dataset name within the group (every name of :data:`SCHEMA`
            ``[group]``), all with the same number of rows, e.g. ``truth={"time_s": (n,),
            "lat_rad": (n,), ..., "v_n": (n, 3), "q_nb": (n, 4), ...}``.

        Raises
        ------
        ValueError
            A key is missing or unknown, a shape is wrong, or row counts differ (nothing is
            written then).
        FlightFileError
            The file could not be written.
        """
        self._check_open()
        blocks = check_blocks(truth, imu, pilot)
        if not blocks:
            return
        store = self._store
        starts = {g: store.count(g) for g in blocks}
        closed = self._journal.rows(blocks, starts)
        if closed is not None:
            store.segment_closed(closed)
        for group, (arrays, n) in blocks.items():
            store.add_rows(group, starts[group], arrays, n)
        if store.dirty and store.reclaimable():
            store.flush()  # keeps the journal short even if the caller never flushes

    def add_event(self, time_s: float, kind: str, detail: str = "") -> None:
        """Record an event (e.g. ``kind="ground impact"``) at simulation time ``time_s`` [s]."""
        self._check_open()
        t, kind, detail = check_event(time_s, kind, detail)
        closed = self._journal.event(self._store.events, t, kind, detail)
        if closed is not None:
            self._store.segment_closed(closed)
        self._store.add_event(self._store.events, t, kind, detail)

    def flush(self, wait: bool = True) -> None:
        """Make the whole chunks written so far durable in the datasets.

        Rows and events survive a SIGKILL as soon as they are appended (through the
        journal); a flush only moves that duty from the journal to the datasets, with one
        HDF5 flush when chunks or events were written since the last one, and deletes the
        journal segments then redundant.

        Parameters
        ----------
        wait : bool
            Accepted for API compatibility with :class:`BackgroundFlightWriter`; this writer
            always flushes before returning.
        """
        self._check_open()
        self._store.flush()

    def close(self, end_reason: str, end_detail: str = "", duration_s: float | None = None) -> pathlib.Path:
        """Finish the file: write the final attributes and rename ``.part`` to the final name.

        Parameters
        ----------
        end_reason : str
            Short reason the flight ended, e.g. "duration", "ground impact", "quit".
        end_detail : str
            One line of detail (newlines are collapsed to spaces).
        duration_s : float, optional
            Flight duration [s]; default the time of the last truth sample (0 without any).

        Returns
        -------
        pathlib.Path
            The final path: ``path``, or ``FILE-N.h5`` if a file appeared at ``path`` while
            flying and ``overwrite`` was not given. The rename is atomic: the final name never
            names a half file.
        """
        self._check_open()
        store = self._store
        final = final_attrs(end_reason, end_detail, duration_s, store.count("truth"), store.last_truth_time)
        self._closed = True
        self._journal.close()
        try:
            return store.close(final)
        finally:
            self._lock.release()

    def discard(self) -> None:
        """End a writer that wrote nothing (a flight that could not start): the ``.part`` and
        its journal are deleted and the lock goes. With rows or events written, this is
        :meth:`abort` (they are kept)."""
        if self._closed:
            return
        store = self._store
        if store.events or any(store.count(g) for g in ROW_GROUPS):
            return self.abort()
        self._closed = True
        self._journal.close()
        try:
            store.discard()
        finally:
            self._lock.release()

    def abort(self) -> None:
        """Close the file without finishing it: the ``.part`` stays, readable by :func:`recover`."""
        if self._closed:
            return
        self._closed = True
        if self._journal is not None:
            self._journal.close()
        try:
            if self._store is not None:
                self._store.abort(keep_journal=self._journal is None)
        finally:
            if self._lock is not None:
                self._lock.release()

    def __del__(self):
        try:
            self.abort()
        except Exception:
            pass
