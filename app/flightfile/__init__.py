"""The flightnav flight file: a simulated flight (format version 1: truth, error-free IMU, pilot
and events) or a recorded one (format version 2: measured IMU, GNSS fixes, baro, reference) in
one HDF5 file.

One flight is one HDF5 file that any HDF5 reader opens without flightnav (h5py, MATLAB or
Octave ``h5read``, pandas through h5py). ``docs/flight-file.md`` is the reference for the
layout; :data:`SCHEMA` is its executable form.

Writing
    :class:`FlightWriter` writes to ``PATH.part`` in SWMR mode, whole chunks only, and first
    writes every appended row to the journal ``PATH.part.journal.NNNNNN`` beside it, so a run
    killed with SIGKILL leaves a ``.part`` and a journal that together hold every row appended.
    :meth:`close <FlightWriter.close>` writes the last rows and the final attributes, deletes
    the journal and renames the ``.part`` to ``PATH`` atomically: a file under the final name
    is always finished, and the rename never replaces a file unless asked (``overwrite``). A
    writer holds the lock ``PATH.lock`` for its lifetime, so a second writer and
    :func:`recover` refuse a flight still being written. :class:`BackgroundFlightWriter` has
    the same API but leaves the HDF5 and gzip work to a child process that follows the
    journal, so the simulation loop only pays for checking each block and one ``writev``.
Importing
    :func:`write_measured` writes a :class:`MeasuredLog` (what an importer read from a log)
    as a finished version-2 file, atomically.
Reading
    :func:`open_flight` validates the file and returns a lazy :class:`Flight`; :func:`info`
    summarizes a file in a dict.
Recovering
    :func:`recover` turns the ``.part`` of a killed run (and its journal) into a finished
    file (``complete = 0``, ``end_reason = "killed"``).

Every problem with a file raises :class:`FlightFileError` whose message is one line that names
the problem and the fix; a misuse of the API (a missing key, a wrong shape) raises
``ValueError``.

The modules, one concept each: :mod:`.schema` (datasets, attributes, the checks of the
caller's input), :mod:`.journal` (the crc-framed records), :mod:`.lock` (the writer's lock
and the final rename), :mod:`.store` (the HDF5 side of a ``.part``), :mod:`.recording`
(:class:`FlightWriter`), :mod:`.background` (:class:`BackgroundFlightWriter` and its child),
:mod:`.reader` and :mod:`.recovery`. This is the only package of flightnav that imports h5py.
"""

from .background import BackgroundFlightWriter, WriterProcess
from .measured import BaroRecord, GnssRecord, ImuRecord, MeasuredLog, ReferenceRecord, write_measured
from .reader import Flight, info, open_flight
from .recording import FlightWriter
from .recovery import recover
from .schema import FORMAT, FORMAT_VERSION, MEASURED_SCHEMA, SCHEMA, SIMULATED_VERSION, Column, FlightFileError

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "SIMULATED_VERSION",
    "SCHEMA",
    "MEASURED_SCHEMA",
    "MeasuredLog",
    "ImuRecord",
    "GnssRecord",
    "BaroRecord",
    "ReferenceRecord",
    "write_measured",
    "Column",
    "FlightFileError",
    "FlightWriter",
    "BackgroundFlightWriter",
    "WriterProcess",
    "Flight",
    "open_flight",
    "recover",
    "info",
]
