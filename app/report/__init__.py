"""Paper figures and a markdown report of navigation errors.

Headless by construction: figures are drawn on ``matplotlib.figure.Figure`` with the Agg canvas
(pyplot is never imported, no display is ever opened, the global backend is left alone).

Every figure function takes a list of named *series*, so several solutions (pure SINS, SINS/BDII,
...) overlay on one figure, each optionally with its filter's 1-sigma drawn as a +-3 sigma band
about zero::

    Series(label, time_s, values, sigma=None)       # or a plain 3- or 4-tuple

``time_s`` is ``(n,)`` seconds; ``values`` and ``sigma`` are ``(n,)`` for one-panel figures or
``(n, m)`` with one column per panel, in the units each function states (the arrays of
:mod:`nav.metrics`). Each function writes one PNG into ``out_dir`` (created if needed) and
returns the list of written paths.

The rooms:

* :mod:`.style`: units, the figure style, :class:`Series`, envelopes, stacked panels,
  :func:`capture_figures` (collects the ``Figure`` objects written inside a ``with`` block, so
  tests can inspect what was drawn; bands carry the artist gid ``"sigma_band"``);
* :mod:`.navfigures`: the paper's Fig. 4 to 7 (:func:`plot_position_error`,
  :func:`plot_velocity_error`, :func:`plot_height_error`, :func:`plot_attitude_error`,
  :func:`nav_error_figures`) and the filter's navigation figures (:func:`sins_bdii_figures`:
  Fig. 6 and 7 with the filter's +-3 sigma, pure SINS against SINS/BDII on log-magnitude axes,
  attitude error; the sigmas in ENU metres through :class:`FilterSigma` and :func:`filter_sigma`);
* :mod:`.filterfigures`: :func:`plot_sensor_errors` (estimated against true gyro and
  accelerometer errors), :func:`plot_innovations` and :func:`plot_monte_carlo` (RMS over runs
  against the mean filter sigma, average NEES in its chi-square band);
* :mod:`.markdown`: :func:`write_report` (``report.md``: summary table, settings, the command
  that reproduces it, the images and the manifest of the files it made, :func:`report_files`)
  and :func:`staged_report` (a report built beside its target and moved in whole, replacing a
  previous report; :func:`check_report_dir` says which directories qualify).
"""

from .filterfigures import BODY_AXES, plot_innovations, plot_monte_carlo, plot_sensor_errors
from .markdown import (
    FIGURE_CAPTIONS,
    REPORT_NAME,
    SUMMARY_NAMES,
    ReportDirError,
    check_report_dir,
    format_number,
    report_files,
    staged_report,
    write_report,
)
from .navfigures import (
    FilterSigma,
    filter_sigma,
    nav_error_figures,
    plot_attitude_error,
    plot_height_error,
    plot_position_error,
    plot_velocity_error,
    sins_bdii_figures,
)
from .style import DPI, MAX_POINTS, N_SIGMA, WIDTH_IN, Series, angle_unit, capture_figures, time_axis

__all__ = [
    "BODY_AXES",
    "DPI",
    "FIGURE_CAPTIONS",
    "MAX_POINTS",
    "N_SIGMA",
    "REPORT_NAME",
    "SUMMARY_NAMES",
    "WIDTH_IN",
    "FilterSigma",
    "ReportDirError",
    "Series",
    "angle_unit",
    "capture_figures",
    "check_report_dir",
    "filter_sigma",
    "format_number",
    "nav_error_figures",
    "plot_attitude_error",
    "plot_height_error",
    "plot_innovations",
    "plot_monte_carlo",
    "plot_position_error",
    "plot_sensor_errors",
    "plot_velocity_error",
    "report_files",
    "sins_bdii_figures",
    "staged_report",
    "time_axis",
    "write_report",
]
