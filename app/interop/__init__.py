"""Peer tools' formats: ``flightnav export`` and ``flightnav import``.

Everything is converted at this edge: inside flightnav stays ENU / Right-Forward-Up and SI
(:mod:`flightnav.nav`). One module per format, each with a ``write(run, out_dir, **options)``
that returns the lines of the export's README and, for the formats that come in, a
``read(sources, *, config, mapping, rate_hz) -> MeasuredLog`` (:mod:`.importers` is the
registry and :func:`.importers.import_log` writes the measured flight file); docs/interop.md
has every column table:

* :mod:`.common`: :class:`SensorRun` (a flight through the pipeline's sensor stage with the
  replay's sensors and seeds), the frame changes (ENU -> NED, RFU -> FRD, NED Euler angles), GPS
  time, :class:`ExportError`;
* :mod:`.kfgins`: KF-GINS (i2Nav) text files and ``kf-gins.yaml``;
* :mod:`.csvfmt`: one CSV per group;
* :mod:`.psins`: PSINS's ``flightnav.mat`` (``imu``, ``avp0``, ``avp``, ``gps``);
* :mod:`.tracks`: the true, pure-SINS and SINS/BDII tracks as KML and GPX;
* :mod:`.gnssinssim`: gnss-ins-sim's reference and sensor CSV files (export);
* :mod:`.navego` and :mod:`.ulog`: NaveGo ``.mat`` structures and PX4 ULogs (import);
* :mod:`.export`: :func:`export` (the staged output directory and its README) and
  :data:`EXPORTERS`, the registry a new format is added to.
"""

from .common import ExportError, SensorRun
from .export import EXPORTERS, export

__all__ = ["ExportError", "SensorRun", "EXPORTERS", "export"]
