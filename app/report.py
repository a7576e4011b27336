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
returns the list of written paths. Figures: 7 in wide at 180 dpi (1260 px), titled, one
labelled panel per component ("(a) Longitude error", as in the paper), units on every axis,
grid, a time axis in hours for flights over 2 h, minutes over 5 min, else seconds. Series
longer than ``max_points`` are drawn as their min/max envelope per time bucket (peaks kept,
files small, drawing fast).

:func:`write_report` writes ``report.md`` beside the figures: the summary table
(:func:`nav.metrics.run_summary`), the settings, the command that reproduces it, the images and,
on its last line, the manifest of the files the report made (:func:`report_files`).
:func:`staged_report` builds a report in a directory beside its target and moves it in whole,
replacing a previous report (:func:`check_report_dir` says which directories qualify).

Filter figures (issue 4): :func:`sins_bdii_figures` (paper Fig. 6 and 7 with the filter's
+-3 sigma, pure SINS against SINS/BDII on log-magnitude axes, attitude error),
:func:`plot_sensor_errors` (estimated against true gyro and accelerometer errors),
:func:`plot_innovations` and :func:`plot_monte_carlo` (RMS over runs against the mean filter
sigma, average NEES in its chi-square band). The filter's sigmas come in ENU metres through
:class:`FilterSigma` (:func:`filter_sigma` converts the state sigmas of
:class:`nav.integration.FilterEpochs`, whose latitude and longitude are in radians).
A sigma may be sampled at its own times (``Series.sigma_time_s``, e.g. the filter epochs).

:func:`capture_figures` collects the ``Figure`` objects written inside a ``with`` block, so tests
can inspect what was drawn (bands carry the artist gid ``"sigma_band"``).
"""

from __future__ import annotations

import contextlib
import contextvars
import json
import math
import os
from pathlib import Path
from typing import Iterable, Mapping, NamedTuple, Sequence

import numpy as np

import matplotlib
from matplotlib import ticker as mticker
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from flightnav.nav import earth
from flightnav.nav.metrics import ARCSEC, SUMMARY_KEYS, NavError

#: Output resolution, dots per inch (7 in wide figures -> 1260 px).
DPI = 180
#: Figure width, inches.
WIDTH_IN = 7.0
#: Series longer than this are drawn as a min/max envelope (2 points per bucket).
MAX_POINTS = 4000
#: Multiple of the 1-sigma drawn as the band.
N_SIGMA = 3.0
#: Innovations figure: accepted fixes drawn as dots up to this many, else per time bucket,
#: in at most this many buckets (:func:`plot_innovations`).
INNOVATION_DOTS = 1000
INNOVATION_BUCKETS = 150

_RC = {
    "font.size": 10,
    "axes.titlesize": 10.5,
    "axes.labelsize": 10,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "legend.fontsize": 9,
    "figure.titlesize": 12,
    "axes.grid": True,
    "grid.alpha": 0.35,
    "grid.linewidth": 0.6,
    "lines.linewidth": 1.0,
    "axes.formatter.useoffset": False,
    "axes.formatter.limits": (-4, 5),
    "savefig.bbox": "standard",
}

#: Display names and units of the summary keys of :func:`nav.metrics.run_summary`.
SUMMARY_NAMES = {
    "horizontal_position_error_m": "Horizontal position error (m)",
    "vertical_position_error_m": "Vertical position error, magnitude (m)",
    "velocity_error_m_s": "Velocity error, 3-D norm (m/s)",
    "attitude_error_deg": "Attitude error, total angle (deg)",
}


#: Default captions in report.md, by file stem (after any prefix).
FIGURE_CAPTIONS = {
    "fig4_position_error": "Fig. 4: longitude and latitude error",
    "fig5_velocity_error": "Fig. 5: east and north velocity error",
    "fig6_position_error": "Fig. 6: longitude and latitude error after filtering",
    "fig7_velocity_error": "Fig. 7: east and north velocity error after filtering",
    "height_error": "Height error",
    "attitude_error": "Attitude error (roll, pitch, heading)",
    "attitude_error_sins_bdii": "Attitude error (phi_E, phi_N, phi_U) after filtering, with the filter's 3-sigma",
    "sins_vs_sins_bdii_position": "Position error magnitude: pure SINS against SINS/BDII",
    "sins_vs_sins_bdii_velocity": "Velocity error magnitude: pure SINS against SINS/BDII",
    "gyro_errors": "Gyro errors: estimated against true",
    "accelerometer_errors": "Accelerometer errors: estimated against true",
    "innovations": "Filter innovations with their 3-sigma",
    "monte_carlo": "Monte Carlo: RMS error against filter sigma, average NEES",
}


class Series(NamedTuple):
    """One solution's curve(s) on a figure.

    Attributes
    ----------
    label : str
        Legend label, e.g. ``"SINS"`` or ``"SINS/BDII"``.
    time_s : (n,) array
        Time, s.
    values : (n,) or (n, m) array
        The plotted error, one column per panel, in the unit of the figure function.
    sigma : None or array like ``values``
        The filter's 1-sigma of that error (same unit); drawn as a shaded ``+-3 sigma`` band
        about zero in the series' colour.
    sigma_time_s : None or (k,) array
        Times (s) of ``sigma`` when it is sampled apart from ``values`` (e.g. at the filter
        epochs); ``sigma`` is then ``(k,)`` or ``(k, m)``. None: at ``time_s``.
    style : None or dict
        Extra keyword arguments of the curve (``color``, ``ls``, ``lw``, ...); the band takes
        the curve's colour unless ``band_color`` is given (then drawn above the curve's noise
        with dashed edges of that colour).
    """

    label: str
    time_s: np.ndarray
    values: np.ndarray
    sigma: np.ndarray | None = None
    sigma_time_s: np.ndarray | None = None
    style: Mapping | None = None


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


def time_axis(span_s: float) -> tuple[float, str]:
    """Unit of the time axis for a flight lasting ``span_s`` seconds.

    Returns
    -------
    (seconds_per_unit, label)
        ``(3600, "Time (h)")`` above 2 h, ``(60, "Time (min)")`` above 5 min, else
        ``(1, "Time (s)")``.
    """
    if span_s > 7200.0:
        return 3600.0, "Time (h)"
    if span_s > 300.0:
        return 60.0, "Time (min)"
    return 1.0, "Time (s)"


def angle_unit(max_abs_rad: float) -> tuple[float, str]:
    """Readable unit for angles up to ``max_abs_rad``: arc-seconds below 0.5 deg, else degrees.

    Returns ``(rad_per_unit, unit_label)``.
    """
    if not np.isfinite(max_abs_rad) or max_abs_rad < math.radians(0.5):
        return ARCSEC, "arcsec"
    return math.radians(1.0), "deg"


_ANGLE_UNITS = {"arcsec": (ARCSEC, "arcsec"), "arcmin": (60.0 * ARCSEC, "arcmin"), "deg": (math.radians(1.0), "deg"), "rad": (1.0, "rad")}


def _as_series(series) -> list[Series]:
    out = []
    for s in series:
        s = Series(*s) if not isinstance(s, Series) else s
        t = np.asarray(s.time_s, dtype=float).ravel()
        v = np.asarray(s.values, dtype=float)
        if v.shape[0] != t.shape[0]:
            raise ValueError(f"series {s.label!r}: {t.shape[0]} times but values of shape {v.shape}")
        ts = None
        if s.sigma is None:
            sig = None
        elif s.sigma_time_s is None:
            sig = np.broadcast_to(np.asarray(s.sigma, dtype=float), v.shape)
        else:
            ts = np.asarray(s.sigma_time_s, dtype=float).ravel()
            sig = np.asarray(s.sigma, dtype=float)
            if sig.ndim == 0:
                sig = np.full((ts.size,) + v.shape[1:], float(sig))
            if sig.shape[0] != ts.shape[0] or sig.shape[1:] != v.shape[1:]:
                raise ValueError(f"series {s.label!r}: sigma of shape {sig.shape} at {ts.shape[0]} times, values of shape {v.shape}")
        out.append(Series(str(s.label), t, v, sig, ts, dict(s.style or {})))
    if not out:
        raise ValueError("no series to plot")
    return out


def _column(a, j, m):
    if a is None:
        return None
    if a.ndim == 1:
        if m != 1:
            raise ValueError(f"expected values with {m} columns, got shape {a.shape}")
        return a
    if a.shape[1] != m:
        raise ValueError(f"expected values with {m} columns, got shape {a.shape}")
    return a[:, j]


def _envelope(t, y, max_points, reduce="minmax"):
    """Min/max envelope of a long series: 2 points per bucket, at the bucket's centre time."""
    n = t.shape[0]
    if n <= max_points:
        return t, y
    m = max(1, max_points // 2)
    starts = np.linspace(0, n, m + 1).astype(np.int64)[:-1]
    starts = np.unique(starts)
    ends = np.r_[starts[1:], n]
    tc = 0.5 * (t[starts] + t[ends - 1])
    if reduce == "max":
        return tc, np.fmax.reduceat(y, starts)
    if reduce == "min":
        return tc, np.fmin.reduceat(y, starts)
    lo = np.fmin.reduceat(y, starts)
    hi = np.fmax.reduceat(y, starts)
    return np.repeat(tc, 2), np.column_stack([lo, hi]).ravel()


_CAPTURE: contextvars.ContextVar = contextvars.ContextVar("flightnav_report_capture", default=None)


@contextlib.contextmanager
def capture_figures():
    """Collect every figure written inside the block as ``(path, Figure)`` pairs.

    For tests and notebooks: the figure functions still write their PNGs and return their paths;
    the list yielded here also holds the ``matplotlib.figure.Figure`` objects, so what was drawn
    can be inspected (``fig.axes``, ``ax.collections``; the sigma bands have gid
    ``"sigma_band"``, text boxes the gid ``"annotation"``)::

        with capture_figures() as figs:
            plot_innovations(out, t, nu, s, ok)
        (path, fig), = figs
    """
    sink: list = []
    token = _CAPTURE.set(sink)
    try:
        yield sink
    finally:
        _CAPTURE.reset(token)


def _save(fig: Figure, out_dir, name: str, dpi: int) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.png"
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=dpi, format="png", metadata={"Software": f"flightnav report, matplotlib {matplotlib.__version__}"})
    sink = _CAPTURE.get()
    if sink is not None:
        sink.append((path, fig))
    return path


def _annotate(ax, text: str, loc: str = "upper left") -> None:
    """A small boxed note inside the axes (statistics, counts)."""
    x, ha = (0.012, "left") if "left" in loc else (0.988, "right")
    y, va = (0.965, "top") if "upper" in loc else (0.035, "bottom")
    ax.text(x, y, text, transform=ax.transAxes, ha=ha, va=va, fontsize=8.5, zorder=5, gid="annotation",
            bbox={"boxstyle": "round,pad=0.25", "facecolor": "white", "edgecolor": "0.7", "alpha": 0.9, "linewidth": 0.5})


def _style_axis(ax) -> None:
    ax.minorticks_on()
    ax.grid(True, which="major")
    ax.grid(True, which="minor", alpha=0.12, linewidth=0.4)


def _log_limits(ax, arrays) -> None:
    """Bottom of a log axis at half the 1st percentile of the positive values shown."""
    pos = np.concatenate([np.asarray(a, dtype=float).ravel() for a in arrays])
    pos = pos[np.isfinite(pos) & (pos > 0)]
    if pos.size:
        lo, hi = np.percentile(pos, 1.0), pos.max()
        ax.set_ylim(max(0.5 * lo, hi * 1e-7), 2.0 * hi)


def _panel_figure(
    series: Sequence[Series],
    panels: Sequence[dict],
    *,
    title: str,
    out_dir,
    name: str,
    dpi: int,
    max_points: int,
    n_sigma: float,
    band_about_values: bool = False,
) -> Path:
    """Stacked panels sharing the time axis; ``panels[j]`` describes column ``j``.

    A panel dict has ``title``, ``ylabel``, ``scale`` (values are divided by it before
    plotting) and optionally ``secondary = (label, forward, inverse)`` for a right-hand axis,
    ``yscale = "log"`` (values are magnitudes: drawn as their per-bucket maximum, the band as a
    dashed ``n_sigma * sigma`` line) or ``"symlog"`` with ``linthresh`` (linear inside
    ``+-linthresh``, logarithmic beyond; a whole decade gives clean ticks), ``text`` (a boxed note, at
    ``text_loc``) and ``legend_loc`` (``"figure"``: one legend below the panels).
    ``band_about_values``: the band is ``values +- n_sigma sigma`` (an estimate's
    uncertainty) instead of ``+- n_sigma sigma`` about zero (an error's).
    """
    m = len(panels)
    t0 = min(float(s.time_s[0]) for s in series)
    t1 = max(float(s.time_s[-1]) for s in series)
    t_unit, t_label = time_axis(t1 - t0)
    with matplotlib.rc_context(_RC):
        fig = Figure(figsize=(WIDTH_IN, 1.0 + 2.45 * m), layout="constrained")
        axes = fig.subplots(m, 1, sharex=True, squeeze=False)[:, 0]
        fig.suptitle(title, fontweight="bold")
        colors = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
        for j, (ax, spec) in enumerate(zip(axes, panels)):
            scale = spec.get("scale", 1.0)
            yscale = spec.get("yscale", "linear")
            shown = []
            for i, s in enumerate(series):
                style = dict(s.style or {})
                c = style.pop("color", colors[i % len(colors)])
                cb = style.pop("band_color", c)
                style.setdefault("zorder", 2.0)
                t = s.time_s / t_unit
                y = _column(s.values, j, m) / scale
                sig = _column(s.sigma, j, m)
                tp, yp = _envelope(t, y, max_points, reduce="max" if yscale == "log" else "minmax")
                ax.plot(tp, yp, color=c, label=s.label, **style)
                shown.append(yp)
                if sig is not None:
                    tsig = t if s.sigma_time_s is None else s.sigma_time_s / t_unit
                    if yscale == "log":
                        ts, ss = _envelope(tsig, n_sigma * sig / scale, max_points, reduce="max")
                        ax.plot(ts, ss, color=cb, lw=1.0, ls="--", label=f"{s.label} {n_sigma:g}σ", zorder=2.6, gid="sigma_band")
                        shown.append(ss)
                        continue
                    if band_about_values and s.sigma_time_s is None:
                        ts, lo = _envelope(tsig, y - n_sigma * sig / scale, max_points, reduce="min")
                        _, hi = _envelope(tsig, y + n_sigma * sig / scale, max_points, reduce="max")
                    else:
                        ts, hi = _envelope(tsig, n_sigma * sig / scale, max_points, reduce="max")
                        lo = -hi
                    own = cb is not c
                    ax.fill_between(ts, lo, hi, color=cb, alpha=0.12 if own else 0.18, linewidth=0, label=f"{s.label} ±{n_sigma:g}σ", zorder=1.0, gid="sigma_band")
                    edge = {"lw": 0.6, "alpha": 0.8, "zorder": 1.5}
                    if own:
                        edge = {"lw": 0.5, "alpha": 0.55, "zorder": 1.5} if band_about_values else {"lw": 0.9, "alpha": 0.9, "zorder": 2.6}
                    ax.plot(ts, hi, color=cb, ls="--", **edge)
                    ax.plot(ts, lo, color=cb, ls="--", **edge)
            if yscale == "log":
                ax.set_yscale("log")
                _log_limits(ax, shown)
            else:
                ax.axhline(0.0, color="0.25", lw=0.6, zorder=0.5)
            if yscale == "symlog":
                lt = float(spec["linthresh"])
                ax.set_yscale("symlog", linthresh=lt, linscale=1.5)
                ax.yaxis.set_major_formatter(mticker.FuncFormatter(lambda v, _: f"{v:g}"))
                ax.yaxis.set_minor_locator(mticker.SymmetricalLogLocator(base=10, linthresh=lt, subs=np.arange(2, 10)))
            if m > 1:
                ax.set_title(f"({chr(ord('a') + j)}) {spec['title']}")
            elif spec["title"] != title:
                ax.set_title(spec["title"])
            ax.set_ylabel(spec["ylabel"])
            if "secondary" in spec:
                label, fwd, inv = spec["secondary"]
                sec = ax.secondary_yaxis("right", functions=(fwd, inv))
                sec.set_ylabel(label)
            if yscale == "linear":
                ax.minorticks_on()
            ax.grid(True, which="major")
            ax.grid(True, which="minor", alpha=0.12, linewidth=0.4)
            if spec.get("text"):
                _annotate(ax, spec["text"], spec.get("text_loc", "upper left"))
            if j == 0 and (len(series) > 1 or any(s.sigma is not None for s in series) or series[0].label):
                if spec.get("legend_loc") == "figure":
                    handles, names = ax.get_legend_handles_labels()
                    fig.legend(handles, names, loc="outside lower center", ncols=len(names), framealpha=0.85)
                else:
                    ax.legend(loc=spec.get("legend_loc", "best"), framealpha=0.85)
        axes[-1].set_xlabel(t_label)
        axes[-1].set_xlim(t0 / t_unit, t1 / t_unit)
        return _save(fig, out_dir, name, dpi)


# --------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------


def plot_position_error(
    series: Iterable,
    out_dir,
    *,
    lat_rad,
    h_m=0.0,
    name: str = "fig4_position_error",
    title: str = "Position error",
    dpi: int = DPI,
    max_points: int = MAX_POINTS,
    n_sigma: float = N_SIGMA,
    legend_loc: str = "best",
) -> list[Path]:
    """Paper Fig. 4: (a) longitude error and (b) latitude error vs time.

    Parameters
    ----------
    series : list of Series
        ``values`` (n, 2): ``[dE, dN]`` in metres (``NavError.d_enu_m[:, :2]``), i.e. the
        longitude and latitude errors as distances; ``sigma`` likewise, m.
    out_dir : path
        Output directory.
    lat_rad, h_m : float or array
        True latitude (rad) and height (m) of the flight; a scalar or the track (its mean is
        used). The right-hand axes give arc-seconds of longitude and latitude with the radii at
        that reference: ``1 arcsec of longitude = (R_N + h) cos L ARCSEC`` metres. The latitude
        scale is nearly exact (R_M changes 0.1 % over 10 deg); the longitude scale is exact at
        the reference and off by the ratio of ``cos L`` elsewhere, so the axis label says
        "approx." when ``cos L`` varies by more than 1 % along the track given.
    name, title : str
        File stem and figure title.
    legend_loc : str
        Where the legend goes in panel (a) (a matplotlib ``loc``), or ``"figure"``: below the
        panels, where it cannot cover dense data.

    Returns
    -------
    list of Path
        ``[out_dir / f"{name}.png"]``.
    """
    series = _as_series(series)
    lat = np.atleast_1d(np.asarray(lat_rad, dtype=float))
    h = float(np.mean(h_m))
    lat0 = float(np.mean(lat))
    R_M, R_N = earth.radii(lat0)
    m_per_as_lon = float((R_N + h) * math.cos(lat0) * ARCSEC)
    m_per_as_lat = float((R_M + h) * ARCSEC)
    c = np.cos(lat)
    approx = "approx., " if c.max() / c.min() > 1.01 else ""
    where = f"{abs(math.degrees(lat0)):.1f}° {'N' if lat0 >= 0 else 'S'}"
    panels = [
        {
            "title": "Longitude error",
            "ylabel": "East error (m)",
            "secondary": (f"Longitude error (arcsec)\n({approx}at {where})", lambda x: x / m_per_as_lon, lambda x: x * m_per_as_lon),
            "legend_loc": legend_loc,
        },
        {
            "title": "Latitude error",
            "ylabel": "North error (m)",
            "secondary": ("Latitude error (arcsec)", lambda x: x / m_per_as_lat, lambda x: x * m_per_as_lat),
        },
    ]
    return [_panel_figure(series, panels, title=title, out_dir=out_dir, name=name, dpi=dpi, max_points=max_points, n_sigma=n_sigma)]


def plot_velocity_error(
    series: Iterable,
    out_dir,
    *,
    name: str = "fig5_velocity_error",
    title: str = "Velocity error",
    components: Sequence[str] = ("East", "North"),
    dpi: int = DPI,
    max_points: int = MAX_POINTS,
    n_sigma: float = N_SIGMA,
    legend_loc: str = "best",
) -> list[Path]:
    """Paper Fig. 5: (a) east and (b) north velocity error vs time.

    ``values`` (n, len(components)) in m/s (``NavError.dv_enu_m_s[:, :2]``; pass
    ``components=("East", "North", "Up")`` and all three columns for a third panel).
    ``legend_loc`` as in :func:`plot_position_error`. Returns ``[out_dir / f"{name}.png"]``.
    """
    series = _as_series(series)
    panels = [{"title": f"{c} velocity error", "ylabel": f"$\\delta v_{{{c[0]}}}$ (m/s)", "legend_loc": legend_loc} for c in components]
    return [_panel_figure(series, panels, title=title, out_dir=out_dir, name=name, dpi=dpi, max_points=max_points, n_sigma=n_sigma)]


def plot_height_error(
    series: Iterable,
    out_dir,
    *,
    name: str = "height_error",
    title: str = "Height error",
    dpi: int = DPI,
    max_points: int = MAX_POINTS,
    n_sigma: float = N_SIGMA,
) -> list[Path]:
    """Height error ``dh`` vs time; ``values`` (n,) in metres (``NavError.vertical_m``).

    Returns ``[out_dir / f"{name}.png"]``.
    """
    series = _as_series(series)
    panels = [{"title": "Height error", "ylabel": "$\\delta h$ (m)"}]
    return [_panel_figure(series, panels, title=title, out_dir=out_dir, name=name, dpi=dpi, max_points=max_points, n_sigma=n_sigma)]


def plot_attitude_error(
    series: Iterable,
    out_dir,
    *,
    unit: str = "auto",
    components: Sequence[str] = ("Roll", "Pitch", "Heading"),
    name: str = "attitude_error",
    title: str = "Attitude error",
    dpi: int = DPI,
    max_points: int = MAX_POINTS,
    n_sigma: float = N_SIGMA,
) -> list[Path]:
    """Attitude error vs time, one panel per component.

    Parameters
    ----------
    series : list of Series
        ``values`` (n, 3) in **radians**: roll, pitch, heading differences
        (``NavError.d_euler_rad``), or ``phi_E, phi_N, phi_U`` (``NavError.phi_rad``) with
        ``components=("phi_E", "phi_N", "phi_U")`` (any labels, one per column).
    unit : {"auto", "arcsec", "arcmin", "deg", "rad"}
        Display unit. ``"auto"`` chooses per panel from the largest magnitude shown (values
        and ``n_sigma`` bands): arc-seconds below 0.5 deg, else degrees (:func:`angle_unit`).

    Returns
    -------
    list of Path
        ``[out_dir / f"{name}.png"]``.
    """
    series = _as_series(series)
    m = len(components)
    panels = []
    for j, comp in enumerate(components):
        if unit == "auto":
            big = 0.0
            for s in series:
                big = max(big, float(np.nanmax(np.abs(_column(s.values, j, m)))))
                if s.sigma is not None:
                    big = max(big, n_sigma * float(np.nanmax(np.abs(_column(s.sigma, j, m)))))
            scale, ulabel = angle_unit(big)
        else:
            scale, ulabel = _ANGLE_UNITS[unit]
        panels.append({"title": f"{comp} error", "ylabel": f"{comp} error ({ulabel})", "scale": scale})
    return [_panel_figure(series, panels, title=title, out_dir=out_dir, name=name, dpi=dpi, max_points=max_points, n_sigma=n_sigma)]


def nav_error_figures(out_dir, solutions: Iterable, *, lat_rad, h_m=0.0, prefix: str = "") -> list[Path]:
    """The four standard figures for one or more solutions, from :class:`nav.metrics.NavError`.

    Parameters
    ----------
    out_dir : path
        Output directory.
    solutions : iterable of ``(label, time_s, NavError)``
        Overlaid on every figure (no sigma bands; call the figure functions for those).
    lat_rad, h_m
        Reference latitude / height for the arc-second axes (see :func:`plot_position_error`).
    prefix : str
        Prepended to the file stems.

    Returns
    -------
    list of Path
        Fig. 4 (position), Fig. 5 (velocity), height, attitude (roll, pitch, heading).
    """
    sols = [(str(lbl), np.asarray(t, dtype=float), e) for lbl, t, e in solutions]
    for _, _, e in sols:
        if not isinstance(e, NavError):
            raise TypeError("solutions must be (label, time_s, NavError) triples")
    paths = []
    paths += plot_position_error([Series(l, t, e.d_enu_m[:, :2]) for l, t, e in sols], out_dir, lat_rad=lat_rad, h_m=h_m, name=f"{prefix}fig4_position_error")
    paths += plot_velocity_error([Series(l, t, e.dv_enu_m_s[:, :2]) for l, t, e in sols], out_dir, name=f"{prefix}fig5_velocity_error")
    paths += plot_height_error([Series(l, t, e.vertical_m) for l, t, e in sols], out_dir, name=f"{prefix}height_error")
    paths += plot_attitude_error([Series(l, t, e.d_euler_rad) for l, t, e in sols], out_dir, name=f"{prefix}attitude_error")
    return paths


# --------------------------------------------------------------------------------------------
# Filter figures (issue 4): SINS/BDII with the filter's sigma, sensor errors, innovations, MC
# --------------------------------------------------------------------------------------------

#: Body axes of the IMU (right, forward, up).
BODY_AXES = ("x (right)", "y (forward)", "z (up)")
#: deg/h in rad/s, and micro-g in m/s^2 (standard gravity).
DEG_PER_H = math.radians(1.0) / 3600.0
MICRO_G = 1e-6 * earth.G0
#: Colours of the filter figures: pure SINS, SINS/BDII (and estimates), the sigma bands.
COLOR_SINS = "C0"
COLOR_SINS_BDII = "C1"
COLOR_BAND = "0.25"


class FilterSigma(NamedTuple):
    """The filter's 1-sigma at its epochs, in plotting (ENU, metric) units.

    Attributes
    ----------
    time_s : (k,)
        Filter epochs, s.
    pos_enu_m : (k, 3)
        Position sigma East, North, Up, m (from the ``dlon, dlat, dh`` states by
        :func:`filter_sigma`).
    vel_enu_m_s : (k, 3)
        Velocity sigma East, North, Up, m/s.
    att_rad : (k, 3)
        Attitude error sigma ``phi_E, phi_N, phi_U``, rad.
    gyro_rad_s, acc_m_s2 : (k, 3) or None
        Sigma of the gyro (rad/s) and accelerometer (m/s^2) error estimates, body axes.
    """

    time_s: np.ndarray
    pos_enu_m: np.ndarray
    vel_enu_m_s: np.ndarray
    att_rad: np.ndarray
    gyro_rad_s: np.ndarray | None = None
    acc_m_s2: np.ndarray | None = None


def filter_sigma(time_s, sigma, lat_rad, h_m=0.0) -> FilterSigma:
    """Convert the state 1-sigmas of the 15-state filter to :class:`FilterSigma`.

    Parameters
    ----------
    time_s : (k,) array
        Filter epochs, s (``FilterEpochs.t``).
    sigma : (k, 15) array
        ``sqrt(diag P)`` in state units (``FilterEpochs.sigma``): blocks
        :data:`nav.errorstate.ATT` (rad), ``VEL`` (m/s), ``POS`` = ``[dlat, dlon]`` (rad) and
        ``dh`` (m), ``GYRO`` (rad/s), ``ACC`` (m/s^2).
    lat_rad, h_m : float or (k,) array
        Latitude (rad) and height (m) of the solution at those epochs (``FilterEpochs.pos[:, 0]``
        and ``[:, 2]``), for the radii: ``sigma_E = sigma_dlon (R_N + h) cos L``,
        ``sigma_N = sigma_dlat (R_M + h)``, ``sigma_U = sigma_dh``.

    Returns
    -------
    FilterSigma
    """
    from flightnav.nav import errorstate as es

    t = np.asarray(time_s, dtype=float).ravel()
    sig = np.asarray(sigma, dtype=float)
    if sig.ndim != 2 or sig.shape != (t.size, es.N_STATES):
        raise ValueError(f"sigma must be ({t.size}, {es.N_STATES}), got {sig.shape}")
    lat = np.broadcast_to(np.asarray(lat_rad, dtype=float), t.shape)
    h = np.broadcast_to(np.asarray(h_m, dtype=float), t.shape)
    R_M, R_N = earth.radii(lat)
    pos = np.c_[sig[:, es.DLON] * (R_N + h) * np.cos(lat), sig[:, es.DLAT] * (R_M + h), sig[:, es.DH]]
    return FilterSigma(t, pos, sig[:, es.VEL].copy(), sig[:, es.ATT].copy(), sig[:, es.GYRO].copy(), sig[:, es.ACC].copy())


def _coerce_sigma(sigma, lat_rad, h_m) -> FilterSigma:
    """FilterSigma, a mapping of its fields, a mapping/object with ``t``/``time_s`` and a
    (k, 15) ``sigma`` (state units, converted with its ``pos`` or with ``lat_rad, h_m``)."""
    if isinstance(sigma, FilterSigma):
        return sigma
    get = (lambda k: sigma.get(k)) if isinstance(sigma, Mapping) else (lambda k: getattr(sigma, k, None))
    t = get("time_s")
    if t is None:
        t = get("t")
    if t is None:
        raise TypeError("sigma needs its epochs: 'time_s' (or 't')")
    t = np.asarray(t, dtype=float).ravel()
    state = get("sigma")
    if state is not None:
        pos = get("pos")
        if pos is not None:
            pos = np.asarray(pos, dtype=float)
            lat, h = pos[:, 0], pos[:, 2]
        else:
            lat = np.asarray(lat_rad, dtype=float)
            h = np.asarray(h_m, dtype=float)
            lat = lat if lat.size == t.size else np.mean(lat)
            h = h if h.size == t.size else np.mean(h)
        return filter_sigma(t, state, lat, h)
    fields = {k: get(k) for k in ("pos_enu_m", "vel_enu_m_s", "att_rad")}
    missing = [k for k, v in fields.items() if v is None]
    if missing:
        raise TypeError(f"sigma lacks {missing}: give FilterSigma fields or a (k, 15) 'sigma'")
    opt = {k: (None if get(k) is None else np.asarray(get(k), dtype=float)) for k in ("gyro_rad_s", "acc_m_s2")}
    return FilterSigma(t, *(np.asarray(fields[k], dtype=float) for k in fields), **opt)


def _solution(arg, what: str):
    t, e = arg
    if not isinstance(e, NavError):
        raise TypeError(f"{what} must be (time_s, NavError)")
    return np.asarray(t, dtype=float).ravel(), e


def _rms(x) -> float:
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.nanmean(x * x)))


def _fmt_q(v: float, unit: str) -> str:
    return f"{v:.3g} {unit}"


def sins_bdii_figures(
    out_dir,
    sins,
    sins_bdii,
    sigma,
    *,
    lat_rad,
    h_m=0.0,
    prefix: str = "",
    label_sins: str = "SINS",
    label_sins_bdii: str = "SINS/BDII",
    attitude_unit: str = "auto",
    dpi: int = DPI,
    max_points: int = MAX_POINTS,
    n_sigma: float = N_SIGMA,
) -> list[Path]:
    """The filter's figures: paper Fig. 6 and 7 with +-3 sigma, SINS against SINS/BDII, attitude.

    Parameters
    ----------
    out_dir : path
        Output directory.
    sins : (time_s, NavError) or None
        Pure SINS errors (the overlays are drawn only with it).
    sins_bdii : (time_s, NavError)
        SINS/BDII errors.
    sigma : FilterSigma, FilterEpochs or mapping
        The filter's **1-sigma** at its own epochs (the bands are ``n_sigma`` times it):

        * a :class:`FilterSigma` (ENU metres, m/s, rad), or a mapping with its fields
          (``time_s``, ``pos_enu_m``, ``vel_enu_m_s``, ``att_rad``), the caller's sigmas
          already in ENU metres;
        * a :class:`nav.integration.FilterEpochs` (or a mapping with ``t`` and ``sigma``
          (k, 15) in state units): converted by :func:`filter_sigma`, latitude/longitude sigma
          from rad to metres with the radii at its ``pos`` (else at ``lat_rad, h_m``).
    lat_rad, h_m : float or array
        Reference latitude (rad) and height (m) of the arc-second axes of Fig. 6
        (:func:`plot_position_error`).
    prefix : str
        Prepended to the file stems.
    attitude_unit : str
        As ``unit`` of :func:`plot_attitude_error`; "auto" chooses per panel from the
        SINS/BDII curve and its band.

    Returns
    -------
    list of Path
        ``fig6_position_error`` (SINS/BDII east and north position error, m, arc-second
        right axis, +-3 sigma), ``fig7_velocity_error`` (east, north velocity error, m/s,
        +-3 sigma), ``attitude_error_sins_bdii`` (``phi_E, phi_N, phi_U`` of both solutions
        with the SINS/BDII +-3 sigma of the ATT block; symmetric-log axis when the pure SINS
        error exceeds 10 times the SINS/BDII range), and with ``sins``:
        ``sins_vs_sins_bdii_position`` and ``sins_vs_sins_bdii_velocity`` (horizontal and
        vertical error magnitudes of both on log axes, the SINS/BDII 3-sigma as a dashed
        line: ``3 sqrt(sigma_E^2 + sigma_N^2)`` horizontally, RMS of both in each panel).
    """
    tb, eb = _solution(sins_bdii, "sins_bdii")
    ts_sins = None if sins is None else _solution(sins, "sins")
    fs = _coerce_sigma(sigma, lat_rad, h_m)
    st = fs.time_s
    lb = label_sins_bdii
    kw = {"dpi": dpi, "max_points": max_points, "n_sigma": n_sigma}
    sb_style = {"color": COLOR_SINS_BDII, "band_color": COLOR_BAND}
    paths = []
    paths += plot_position_error([Series(lb, tb, eb.d_enu_m[:, :2], fs.pos_enu_m[:, :2], st, sb_style)], out_dir, lat_rad=lat_rad, h_m=h_m,
                                 name=f"{prefix}fig6_position_error", title=f"{lb} position error", legend_loc="figure", **kw)
    paths += plot_velocity_error([Series(lb, tb, eb.dv_enu_m_s[:, :2], fs.vel_enu_m_s[:, :2], st, sb_style)], out_dir,
                                 name=f"{prefix}fig7_velocity_error", title=f"{lb} velocity error", legend_loc="figure", **kw)

    # attitude: phi (the filter's ATT states), both solutions
    comps = ("East tilt $\\phi_E$", "North tilt $\\phi_N$", "Azimuth $\\phi_U$")
    series = [Series(lb, tb, eb.phi_rad, fs.att_rad, st, {**sb_style, "zorder": 2.5})]
    if ts_sins is not None:
        series.insert(0, Series(label_sins, ts_sins[0], ts_sins[1].phi_rad, None, None, {"color": COLOR_SINS}))
    panels = []
    for j, comp in enumerate(comps):
        core = max(float(np.nanmax(np.abs(eb.phi_rad[:, j]))), n_sigma * float(np.nanmax(fs.att_rad[:, j])))
        scale, ulabel = angle_unit(core) if attitude_unit == "auto" else _ANGLE_UNITS[attitude_unit]
        spec = {"title": f"{comp} error", "ylabel": f"{comp.split(' ')[-1]} ({ulabel})", "scale": scale}
        if ts_sins is not None:
            big = float(np.nanmax(np.abs(ts_sins[1].phi_rad[:, j])))
            if big > 10.0 * core:
                lt = 10.0 ** math.ceil(math.log10(core / scale))  # a whole decade: clean ticks
                spec.update(yscale="symlog", linthresh=lt)
                spec["ylabel"] += f"\nlinear within ±{lt:g}, log beyond"
            spec["legend_loc"] = "figure"
            spec["text"] = f"RMS: {label_sins} {_fmt_q(_rms(ts_sins[1].phi_rad[:, j]) / scale, ulabel)}, {lb} {_fmt_q(_rms(eb.phi_rad[:, j]) / scale, ulabel)}"
            spec["text_loc"] = "lower left"
        panels.append(spec)
    paths.append(_panel_figure(series, panels, title="Attitude error" + (f": {label_sins} and {lb}" if ts_sins else f", {lb}"),
                               out_dir=out_dir, name=f"{prefix}attitude_error_sins_bdii", **kw))

    if ts_sins is not None:
        t0, e0 = ts_sins
        hs = np.hypot(fs.pos_enu_m[:, 0], fs.pos_enu_m[:, 1])
        hv = np.hypot(fs.vel_enu_m_s[:, 0], fs.vel_enu_m_s[:, 1])
        for what, a0, ab, sig_h, sig_v, unit, sym in (
            ("position", e0.d_enu_m, eb.d_enu_m, hs, fs.pos_enu_m[:, 2], "m", ("\\delta p_H", "\\delta h")),
            ("velocity", e0.dv_enu_m_s, eb.dv_enu_m_s, hv, fs.vel_enu_m_s[:, 2], "m/s", ("\\delta v_H", "\\delta v_U")),
        ):
            h0, hb = np.hypot(a0[:, 0], a0[:, 1]), np.hypot(ab[:, 0], ab[:, 1])
            v0, vb = np.abs(a0[:, 2]), np.abs(ab[:, 2])
            series = [
                Series(label_sins, t0, np.c_[h0, v0], None, None, {"color": COLOR_SINS}),
                Series(lb, tb, np.c_[hb, vb], np.c_[sig_h, sig_v], st, sb_style),
            ]
            panels = [
                {"title": f"Horizontal {what} error", "ylabel": f"$|{sym[0]}|$ ({unit})",
                 "yscale": "log", "text": f"RMS: {label_sins} {_fmt_q(_rms(h0), unit)}, {lb} {_fmt_q(_rms(hb), unit)}",
                 "text_loc": "lower right", "legend_loc": "upper left"},
                {"title": f"Vertical {what} error", "ylabel": f"$|{sym[1]}|$ ({unit})", "yscale": "log",
                 "text": f"RMS: {label_sins} {_fmt_q(_rms(v0), unit)}, {lb} {_fmt_q(_rms(vb), unit)}", "text_loc": "lower right"},
            ]
            paths.append(_panel_figure(series, panels, title=f"{what.capitalize()} error magnitude: {label_sins} and {lb}",
                                       out_dir=out_dir, name=f"{prefix}sins_vs_sins_bdii_{what}", **kw))
    return paths


def plot_sensor_errors(
    out_dir,
    t,
    est_gyro_b,
    true_gyro_b,
    est_acc_b,
    true_acc_b,
    sigma_gyro=None,
    sigma_acc=None,
    *,
    true_time_s=None,
    prefix: str = "",
    dpi: int = DPI,
    max_points: int = MAX_POINTS,
    n_sigma: float = N_SIGMA,
) -> list[Path]:
    """Estimated against true sensor errors, per body axis (x right, y forward, z up).

    Parameters
    ----------
    out_dir : path
        Output directory.
    t : (k,) array
        Filter epochs, s.
    est_gyro_b, est_acc_b : (k, 3) arrays
        Estimated gyro (rad/s) and accelerometer (m/s^2) errors (``FilterEpochs.gyro_b``,
        ``acc_b``: SINS compensation + error-state estimate).
    true_gyro_b, true_acc_b : (k, 3) arrays or None
        The sensors' true errors (bias + Gauss-Markov) at ``t`` (or at ``true_time_s``),
        same units; None draws the estimate alone.
    sigma_gyro, sigma_acc : (k, 3) arrays or None
        1-sigma of the estimates (``FilterEpochs.sigma[:, GYRO]``, ``[:, ACC]``), same units:
        drawn as ``estimate +- n_sigma sigma`` (the truth should stay inside).
    true_time_s : (n,) array, optional
        Times of the truth when sampled apart from ``t``.

    Returns
    -------
    list of Path
        ``gyro_errors.png`` (deg/h) and ``accelerometer_errors.png`` (micro-g), 3 panels each,
        the RMS of ``estimate - truth`` per axis written in each panel (when sampled together).
    """
    t = np.asarray(t, dtype=float).ravel()
    tt = t if true_time_s is None else np.asarray(true_time_s, dtype=float).ravel()
    paths = []
    for sensor, est, true, sig, scale, unit, name in (
        ("Gyro", est_gyro_b, true_gyro_b, sigma_gyro, DEG_PER_H, "deg/h", "gyro_errors"),
        ("Accelerometer", est_acc_b, true_acc_b, sigma_acc, MICRO_G, "µg", "accelerometer_errors"),
    ):
        est = np.asarray(est, dtype=float)
        series = [Series("Estimated", t, est, sig, None, {"color": COLOR_SINS_BDII, "band_color": COLOR_BAND, "zorder": 2.5})]
        if true is not None:
            true = np.asarray(true, dtype=float)
            series.append(Series("True", tt, true, None, None, {"color": "k", "ls": "--", "lw": 1.1, "zorder": 3.0}))
        series = _as_series(series)
        panels = []
        for j, ax_name in enumerate(BODY_AXES):
            spec = {"title": f"{sensor} {ax_name} error", "ylabel": f"{sensor} error ({unit})", "scale": scale,
                    "legend_loc": "figure"}  # below the panels: inside one it would cover the data
            if true is not None and true_time_s is None and true.shape == est.shape:
                spec["text"] = f"RMS(estimated − true) = {_fmt_q(_rms(est[:, j] - true[:, j]) / scale, unit)}"
                spec["text_loc"] = "lower right"
            panels.append(spec)
        paths.append(_panel_figure(series, panels, title=f"{sensor} errors: estimated and true", out_dir=out_dir,
                                   name=f"{prefix}{name}", dpi=dpi, max_points=max_points, n_sigma=n_sigma, band_about_values=True))
    return paths


def plot_innovations(
    out_dir,
    t,
    innovation,
    innovation_sigma,
    accepted,
    *,
    name: str = "innovations",
    title: str = "Filter innovations",
    dpi: int = DPI,
    max_points: int = MAX_POINTS,
    n_sigma: float = N_SIGMA,
    max_dots: int = INNOVATION_DOTS,
    buckets: int = INNOVATION_BUCKETS,
) -> list[Path]:
    """Position and velocity innovations with +-n_sigma of the innovation covariance.

    Up to ``max_dots`` accepted fixes are drawn as dots. More (a long flight: 18,000 in five
    hours at 1 Hz) are drawn per time bucket (at most ``buckets``, each of 40 fixes or more):
    a light band from the smallest to the largest innovation, a dark band holding the central
    95% (2.5th to 97.5th percentile) and the median, against the filter's predicted band (the
    per-bucket maximum of ``n_sigma`` sigma). A consistent filter keeps the dark band inside
    about two thirds of the ``n_sigma = 3`` band (1.96 sigma).

    Parameters
    ----------
    out_dir : path
        Output directory.
    t : (k,) array
        Filter epochs, s.
    innovation : (k, 6) array
        ``Z - H x`` before the update: position East, North, Up (m), velocity East, North, Up
        (m/s) (``FilterEpochs.innovation``); rows of NaN (no fix) are skipped.
    innovation_sigma : (k, 6) array
        ``sqrt(diag(H P H' + R))``, same units: the shaded band is ``+- n_sigma`` times it.
    accepted : (k,) bool
        The update passed the gate; rejected fixes are marked one by one with red crosses
        (the axis extends to show them up to 3 times the accepted range; beyond, triangles at
        its edge), counted in the title and in the legend.

    Returns
    -------
    list of Path
        ``[out_dir / f"{name}.png"]``: 3 x 2 panels (rows E, N, U; position left, velocity
        right), each with the fraction of accepted innovations inside the band.
    """
    t = np.asarray(t, dtype=float).ravel()
    nu = np.asarray(innovation, dtype=float)
    sg = np.asarray(innovation_sigma, dtype=float)
    ok = np.asarray(accepted, dtype=bool).ravel()
    if nu.shape != (t.size, 6) or sg.shape != nu.shape or ok.shape != t.shape:
        raise ValueError(f"innovation and innovation_sigma must be ({t.size}, 6), accepted ({t.size},); "
                         f"got {nu.shape}, {sg.shape}, {ok.shape}")
    fix = np.isfinite(nu).any(axis=1)
    t, nu, sg, ok = t[fix], nu[fix], sg[fix], ok[fix]
    if t.size == 0:
        raise ValueError("no innovations (no fix at any epoch)")
    rej = ~ok
    t_unit, t_label = time_axis(float(t[-1] - t[0]))
    tu = t / t_unit
    comps = ("East", "North", "Up")
    dense = int(ok.sum()) > max_dots
    if dense:  # equal time buckets of about 40 fixes or more, at most ``buckets``
        nb = max(1, min(int(buckets), int(ok.sum()) // 40))
        edges = np.linspace(tu[0], tu[-1], nb + 1)
        width_s = (t[-1] - t[0]) / nb
        bucket_text = f"{width_s:.0f} s" if width_s < 120 else f"{width_s / 60:.0f} min"
    with matplotlib.rc_context(_RC):
        fig = Figure(figsize=(WIDTH_IN, 7.6), layout="constrained")
        axes = fig.subplots(3, 2, sharex=True)
        n_rej = int(rej.sum())
        fig.suptitle(f"{title}: {int(ok.sum())} accepted, {n_rej} rejected", fontweight="bold")
        for col, (kind, unit, sym) in enumerate((("position", "m", "p"), ("velocity", "m/s", "v"))):
            for row, comp in enumerate(comps):
                j = 3 * col + row
                ax = axes[row, col]
                y, s = nu[:, j], n_sigma * sg[:, j]
                ya, ta = y[ok], tu[ok]
                if dense:  # per-bucket statistics: a band a reader can read, not k dots
                    tb, (sb,) = _bucket_stats(tu, s, edges, ("max",))
                else:
                    tb, sb = _envelope(tu, s, max_points, reduce="max")
                ax.fill_between(tb, -sb, sb, color="C0", alpha=0.16, linewidth=0, zorder=1.0, gid="sigma_band",
                                label=f"filter ±{n_sigma:g}σ (predicted)")
                ax.plot(tb, sb, color="C0", lw=0.7, ls="--", zorder=2.6)
                ax.plot(tb, -sb, color="C0", lw=0.7, ls="--", zorder=2.6)
                if dense and ya.size:
                    tc, (lo, p_lo, med, p_hi, hi) = _bucket_stats(ta, ya, edges, ("min", 2.5, 50.0, 97.5, "max"))
                    ax.fill_between(tc, lo, hi, color="0.6", alpha=0.3, linewidth=0, zorder=2.0, gid="innovation_envelope",
                                    label=f"accepted: min to max per {bucket_text}")
                    ax.fill_between(tc, p_lo, p_hi, color="0.3", alpha=0.5, linewidth=0, zorder=2.1, gid="innovation_envelope",
                                    label="accepted: central 95%")
                    ax.plot(tc, med, color="k", lw=0.6, zorder=2.2, label="accepted: median")
                elif ya.size:
                    ax.plot(ta, ya, ls="none", marker=".", ms=2.0, color="0.15", zorder=2.0, label="accepted")
                lim = 1.15 * max(float(np.nanmax(s)) if np.isfinite(s).any() else 0.0,
                                 float(np.nanmax(np.abs(ya))) if np.isfinite(ya).any() else 0.0)
                if not lim > 0:
                    lim = 1.0
                yr, tr = y[rej], tu[rej]
                big = np.abs(yr[np.isfinite(yr)])
                if big.size:  # show rejected fixes up to 3 times the accepted range; beyond: at the edge
                    lim = max(lim, min(1.1 * float(big.max()), 3.0 * lim))
                inside = np.abs(yr) <= lim
                ax.plot(tr[inside], yr[inside], ls="none", marker="x", ms=5.0, mew=1.4, color="C3", zorder=3.0,
                        gid="rejected", label=f"rejected ({n_rej})")
                for sign, mk in ((1.0, "^"), (-1.0, "v")):
                    out = ~inside & (np.sign(yr) == sign)
                    if out.any():
                        ax.plot(tr[out], np.full(out.sum(), sign * 0.97 * lim), ls="none", marker=mk, ms=4.5, color="C3",
                                zorder=3.0, clip_on=False, gid="rejected", label="rejected, off scale")
                ax.set_ylim(-lim, lim)
                ax.axhline(0.0, color="0.25", lw=0.6, zorder=0.5)
                good = ok & np.isfinite(y) & np.isfinite(s)
                if good.any():
                    frac = float(np.mean(np.abs(y[good]) <= s[good]))
                    _annotate(ax, f"inside ±{n_sigma:g}σ: {100 * frac:.1f}%", "lower right")
                ax.set_title(f"({chr(ord('a') + 2 * row + col)}) {comp} {kind}")
                ax.set_ylabel(f"$\\nu_{{{sym},{comp[0]}}}$ ({unit})")
                _style_axis(ax)
        handles, names = [], []
        for ax in axes.ravel():
            for hd, nm in zip(*ax.get_legend_handles_labels()):
                if nm not in names:
                    handles.append(hd)
                    names.append(nm)
        fig.legend(handles, names, loc="outside lower center", ncols=min(len(names), 3), framealpha=0.85)
        for ax in axes[-1]:
            ax.set_xlabel(t_label)
        axes[-1, 0].set_xlim(tu[0], tu[-1])
        return [_save(fig, out_dir, name, dpi)]


def _bucket_stats(t, y, edges, stats):
    """Statistics of ``y`` per time bucket ``[edges[i], edges[i+1])`` (the last one closed).

    ``stats``: ``"min"``, ``"max"`` or a percentile (float). Returns the x of a step drawing
    (each bucket's left and right edge) and one array per statistic, each value twice (NaN for
    a bucket without finite values: a gap in the drawing).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    nb = len(edges) - 1
    idx = np.searchsorted(t, edges, side="left")
    idx[-1] = t.size
    out = [np.full(nb, np.nan) for _ in stats]
    for i in range(nb):
        seg = y[idx[i]:idx[i + 1]]
        seg = seg[np.isfinite(seg)]
        if seg.size:
            for a, st in zip(out, stats):
                a[i] = seg.min() if st == "min" else seg.max() if st == "max" else np.percentile(seg, st)
    # each bucket drawn flat across its width: 2 points per bucket
    return np.column_stack([edges[:-1], edges[1:]]).ravel(), [np.repeat(a, 2) for a in out]


def _split_unit(label: str):
    """``"East position (m)"`` -> ``("East position", "m")``."""
    label = str(label)
    if label.endswith(")") and " (" in label:
        head, _, unit = label.rpartition(" (")
        return head, unit[:-1]
    return label, ""


def plot_monte_carlo(
    out_dir,
    t,
    rms_error,
    mean_sigma,
    labels,
    nees_avg,
    band,
    n_runs: int,
    dof: int,
    *,
    units: Sequence[str] | None = None,
    t_nees=None,
    converged_after_s: float = 0.0,
    confidence: float = 0.95,
    name: str = "monte_carlo",
    title: str = "Monte Carlo consistency",
    dpi: int = DPI,
    max_points: int = MAX_POINTS,
) -> list[Path]:
    """Per-epoch RMS over runs against the mean filter sigma, and the average NEES in its band.

    Parameters
    ----------
    out_dir : path
        Output directory.
    t : (k,) array
        Epochs, s.
    rms_error : (k, m) array
        RMS over the runs of each quantity's error at each epoch, e.g. ``sqrt(mean_runs dE^2)``.
    mean_sigma : (k, m) array or None
        The filter's 1-sigma of the same quantity, averaged over runs (same unit). A consistent
        filter has the two curves on top of each other.
    labels : sequence of m str
        Panel titles, e.g. ``"East position"``; a trailing ``" (unit)"`` is taken as the unit
        when ``units`` is not given.
    nees_avg : (k,) array (or at ``t_nees``)
        NEES averaged over the runs (:func:`nav.metrics.average_nees`), dimensionless.
    band : (lo, hi)
        Its acceptance band (:func:`nav.metrics.nees_band` of ``n_runs``, ``dof``, ``confidence``).
    n_runs, dof : int
        Number of runs and the NEES degrees of freedom per run (for the labels; the expected
        average NEES is ``dof``).
    units : sequence of m str, optional
        Unit of each quantity.
    t_nees : (k2,) array, optional
        Epochs of ``nees_avg`` when they differ from ``t``.
    converged_after_s : float
        The fraction inside the band counts epochs with ``t >= converged_after_s`` only (the
        excluded start is shaded grey).
    confidence : float
        Probability content of ``band`` (label only).

    Returns
    -------
    list of Path
        ``[out_dir / f"{name}.png"]``: one panel per quantity (two columns when m > 3), then the
        NEES panel over the full width with "x% of epochs inside the 95% band" written on it
        (x = :func:`nav.metrics.fraction_in_band` to one decimal).
    """
    from flightnav.nav.metrics import fraction_in_band

    t = np.asarray(t, dtype=float).ravel()
    rms = np.asarray(rms_error, dtype=float)
    rms = rms[:, None] if rms.ndim == 1 else rms
    m = rms.shape[1]
    labels = [str(x) for x in labels]
    if rms.shape[0] != t.size or len(labels) != m:
        raise ValueError(f"rms_error must be ({t.size}, {len(labels)}), got {np.shape(rms_error)}")
    sig = None
    if mean_sigma is not None:
        sig = np.asarray(mean_sigma, dtype=float)
        sig = sig[:, None] if sig.ndim == 1 else sig
        if sig.shape != rms.shape:
            raise ValueError(f"mean_sigma must be {rms.shape}, got {sig.shape}")
    if units is None:
        heads_units = [_split_unit(x) for x in labels]
    else:
        if len(units) != m:
            raise ValueError(f"{m} labels but {len(units)} units")
        heads_units = list(zip(labels, [str(u) for u in units]))
    tn = t if t_nees is None else np.asarray(t_nees, dtype=float).ravel()
    nv = np.asarray(nees_avg, dtype=float).ravel()
    if nv.shape != tn.shape:
        raise ValueError(f"nees_avg must have {tn.size} epochs, got {nv.shape}")
    lo, hi = float(band[0]), float(band[1])
    sel = (tn >= converged_after_s) & np.isfinite(nv)
    frac = fraction_in_band(nv[sel], (lo, hi)) if sel.any() else float("nan")

    t0 = min(float(t[0]), float(tn[0]))
    t1 = max(float(t[-1]), float(tn[-1]))
    t_unit, t_label = time_axis(t1 - t0)
    ncols = 2 if m > 3 else 1
    nrows = -(-m // ncols)
    row_in = 2.0 if ncols == 2 else 2.3
    with matplotlib.rc_context(_RC):
        fig = Figure(figsize=(WIDTH_IN, min(10.8, 1.0 + row_in * (nrows + 1.15))), layout="constrained")
        gs = fig.add_gridspec(nrows + 1, ncols, height_ratios=[1.0] * nrows + [1.15])
        fig.suptitle(f"{title}: N = {n_runs} runs", fontweight="bold")
        first = None
        axes = []
        for j in range(m):
            ax = fig.add_subplot(gs[j // ncols, j % ncols], sharex=first)
            first = first or ax
            axes.append(ax)
            head, unit = heads_units[j]
            tp, yp = _envelope(t / t_unit, rms[:, j], max_points, reduce="max")
            ax.plot(tp, yp, color="C0", lw=1.1, label="RMS error over runs", zorder=2.0)
            shown = [yp]
            if sig is not None:
                ts, ss = _envelope(t / t_unit, sig[:, j], max_points, reduce="max")
                ax.plot(ts, ss, color="C1", lw=1.1, ls="--", label="mean filter σ", zorder=2.5, gid="sigma_band")
                shown.append(ss)
            vals = np.concatenate(shown)
            vals = vals[np.isfinite(vals) & (vals > 0)]
            if vals.size and vals.max() > 20.0 * np.median(vals):
                ax.set_yscale("log")
                _log_limits(ax, shown)
            else:
                ax.set_ylim(bottom=0.0)
                ax.minorticks_on()
            ax.grid(True, which="major")
            ax.grid(True, which="minor", alpha=0.12, linewidth=0.4)
            ax.set_title(f"({chr(ord('a') + j)}) {head}")
            ax.set_ylabel(f"RMS, σ ({unit})" if unit else "RMS, σ")
            if j == 0:
                ax.legend(loc="upper right", framealpha=0.85, fontsize=8)
            if (j // ncols) < nrows - 1 and j + ncols < m:
                ax.tick_params(labelbottom=False)
        axn = fig.add_subplot(gs[nrows, :], sharex=first)
        axn.axhspan(lo, hi, color="C2", alpha=0.15, linewidth=0, zorder=0.8, gid="sigma_band",
                    label=f"{100 * confidence:g}% band [{lo:.3g}, {hi:.3g}]")
        axn.axhline(lo, color="C2", lw=0.8, ls="--", zorder=1.0)
        axn.axhline(hi, color="C2", lw=0.8, ls="--", zorder=1.0)
        axn.axhline(float(dof), color="0.3", lw=0.8, ls=":", zorder=1.0, label=f"expected ({dof})")
        tp, yp = _envelope(tn / t_unit, nv, max_points)
        axn.plot(tp, yp, color="C0", lw=0.9, zorder=2.0, label="average NEES")
        if converged_after_s > t0:
            axn.axvspan(t0 / t_unit, converged_after_s / t_unit, color="0.5", alpha=0.12, linewidth=0, zorder=0.5,
                        label="convergence (not counted)")
        # scale to the counted epochs: the start-up transient may leave the axes
        finite = nv[sel] if sel.any() else nv[np.isfinite(nv)]
        if finite.size and finite.max() > 5.0 * hi:
            axn.set_yscale("log")
        else:
            axn.set_ylim(0.0, max(1.6 * hi, 1.05 * (finite.max() if finite.size else hi)))
            axn.minorticks_on()
        axn.grid(True, which="major")
        axn.grid(True, which="minor", alpha=0.12, linewidth=0.4)
        after = f" after t = {converged_after_s / t_unit:g} {t_label.split('(')[-1].rstrip(')')}" if converged_after_s > t0 else ""
        _annotate(axn, f"{100 * frac:.1f}% of epochs inside the {100 * confidence:g}% band{after}", "lower right")
        axn.set_title(f"({chr(ord('a') + m)}) Average NEES over {n_runs} runs, {dof} degrees of freedom")
        axn.set_ylabel("Average NEES")
        axn.set_xlabel(t_label)
        axn.legend(loc="lower left", framealpha=0.85, fontsize=8, ncols=2)
        for j, ax in enumerate(axes):
            if j + ncols >= m:  # lowest panel of its column: the NEES panel carries the label
                ax.tick_params(labelbottom=True)
        axn.set_xlim(t0 / t_unit, t1 / t_unit)
        return [_save(fig, out_dir, name, dpi)]


# --------------------------------------------------------------------------------------------
# Markdown report
# --------------------------------------------------------------------------------------------


def format_number(v) -> str:
    """How numbers appear in report.md: 4 significant digits (``f"{v:.4g}"``) for floats; None: n/a."""
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.4g}"
    return str(v)


def _cell(v) -> str:
    if isinstance(v, (list, tuple, np.ndarray)):
        s = "[" + ", ".join(format_number(x) for x in np.asarray(v).ravel().tolist()) + "]"
    else:
        s = format_number(v)
    return s.replace("|", "\\|").replace("\n", " ")


def _flatten(d: Mapping, prefix: str = "") -> list[tuple[str, object]]:
    out = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out += _flatten(v, key + ".")
        else:
            out.append((key, v))
    return out


def _is_stats(d) -> bool:
    return isinstance(d, Mapping) and {"rms", "max", "final"} <= set(d)


def _summary_table(summary: Mapping) -> list[str]:
    """Rows for {quantity: stats} or {solution: {quantity: stats}}."""
    nested = summary and all(isinstance(v, Mapping) and not _is_stats(v) for v in summary.values())
    lines = []
    if nested:
        lines += ["| solution | quantity | RMS | max | final |", "| --- | --- | ---: | ---: | ---: |"]
        for sol, q in summary.items():
            for key, st in _ordered(q):
                lines.append(f"| {_cell(sol)} | {_cell(SUMMARY_NAMES.get(key, key))} | {_cell(st['rms'])} | {_cell(st['max'])} | {_cell(st['final'])} |")
    else:
        lines += ["| quantity | RMS | max | final |", "| --- | ---: | ---: | ---: |"]
        for key, st in _ordered(summary):
            lines.append(f"| {_cell(SUMMARY_NAMES.get(key, key))} | {_cell(st['rms'])} | {_cell(st['max'])} | {_cell(st['final'])} |")
    return lines


def _ordered(q: Mapping):
    keys = [k for k in SUMMARY_KEYS if k in q] + [k for k in q if k not in SUMMARY_KEYS]
    for k in keys:
        if not _is_stats(q[k]):
            raise ValueError(f"summary entry {k!r} is not a {{'rms', 'max', 'final'}} dict")
        yield k, q[k]


def _default_caption(stem: str) -> str:
    for key, cap in FIGURE_CAPTIONS.items():
        if stem.endswith(key):
            return cap
    return stem.replace("_", " ")


def write_report(
    out_dir,
    figures: Iterable,
    summary: Mapping,
    settings: Mapping,
    command: str,
    *,
    title: str = "flightnav navigation report",
    notes: str | None = None,
) -> Path:
    """Write ``out_dir/report.md``: summary table, settings, reproducing command, figures.

    Parameters
    ----------
    out_dir : path
        Directory of the report (created if needed); normally where the figures are.
    figures : iterable of path or (caption, path)
        PNGs to link (paths returned by the figure functions); linked relative to ``out_dir``.
        Without a caption, :data:`FIGURE_CAPTIONS` of the stem, else the stem itself.
    summary : dict
        ``{quantity: {"rms", "max", "final"}}`` (:func:`nav.metrics.run_summary` or
        :func:`nav.metrics.monte_carlo_summary`), or ``{solution_label: that}`` for several
        solutions. Numbers are printed by :func:`format_number`.
    settings : dict
        What produced the results (scenario, seeds, sensor models, vertical-channel aid, ...);
        nested dicts are flattened to dotted keys.
    command : str
        The command line that reproduces the report, shown verbatim.
    title : str
        Top heading.
    notes : str, optional
        A paragraph placed under the title.

    Returns
    -------
    Path
        The written ``report.md``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lines = [f"# {title}", ""]
    if notes:
        lines += [notes.strip(), ""]
    lines += ["## Summary", ""]
    lines += _summary_table(summary)
    lines += ["", "RMS over all samples; max of the magnitude; final = last sample "
              "(over several runs: RMS of the runs' final values).", ""]
    lines += ["## Reproduce", "", "```", command.strip(), "```", ""]
    lines += ["## Settings", "", "| setting | value |", "| --- | --- |"]
    for k, v in _flatten(settings):
        lines.append(f"| {_cell(k)} | {_cell(v)} |")
    lines += ["", "## Figures", ""]
    made = []
    for f in figures:
        caption, path = (f if isinstance(f, (tuple, list)) else (None, f))
        path = Path(path)
        caption = caption or _default_caption(path.stem)
        rel = Path(os.path.relpath(path.resolve(), out.resolve())).as_posix()
        lines += [f"![{caption}]({rel})", "", f"*{caption}*", ""]
        made.append(rel)
    # the manifest: what this report made (a later report into the directory replaces these)
    lines += [f"{_MANIFEST_HEAD} {json.dumps({'files': [REPORT_NAME, *made]})} -->", ""]
    path = out / REPORT_NAME
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


# --------------------------------------------------------------------------------------------
# Report directories: built aside, moved in whole
# --------------------------------------------------------------------------------------------

#: The markdown file of a report, and the start of its last line, the manifest (a comment
#: ``<!-- flightnav-report {"files": [...]} -->`` naming every file the report made).
REPORT_NAME = "report.md"
_MANIFEST_HEAD = "<!-- flightnav-report"


class ReportDirError(ValueError):
    """A report cannot go into that directory; the message says why and what to do."""


def report_files(out_dir) -> list[str] | None:
    """The files a flightnav report made in ``out_dir`` (paths relative to it), or None.

    ``[]`` for an empty or missing directory. A report is recognized by its ``report.md``:
    the manifest line :func:`write_report` writes last, or (reports of older flightnav
    versions) a title starting with "# flightnav" and the figures it links. None: the
    directory holds something else.
    """
    out = Path(out_dir)
    if not out.exists() or not any(out.iterdir()):
        return []
    md = out / REPORT_NAME
    if not md.is_file():
        return None
    try:
        text = md.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    for line in reversed(text.splitlines()):
        if line.startswith(_MANIFEST_HEAD) and line.endswith("-->"):
            try:
                files = json.loads(line[len(_MANIFEST_HEAD):-3])["files"]
            except (ValueError, KeyError, TypeError):
                return None
            return [f for f in map(str, files) if _inside(out, f)]
    if not text.startswith("# flightnav"):
        return None
    import re

    links = re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", text)
    return [REPORT_NAME] + [f for f in links if _inside(out, f)]


def _inside(out: Path, rel: str) -> bool:
    """``rel`` names a path strictly inside ``out`` (no absolute path, no ``..``)."""
    q = Path(rel)
    return bool(rel) and not q.is_absolute() and ".." not in q.parts


def _all_files(out: Path) -> list[str]:
    return sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if not p.is_dir())


def check_report_dir(out_dir) -> None:
    """Raise :class:`ReportDirError` unless a report may replace what ``out_dir`` holds.

    Allowed: a missing or empty directory, or one holding a previous flightnav report and
    nothing else. Refused: a file, a directory with files no flightnav report made (they
    would be left beside a report they do not belong to, or lost).
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ReportDirError(f"{out}: exists and is not a directory; name a directory")
    made = report_files(out)
    if made is None:
        some = _all_files(out)
        raise ReportDirError(f"{out}: is not empty and holds no flightnav report (e.g. {some[0] if some else 'a subdirectory'}); "
                             "name a new or empty directory")
    others = [f for f in _all_files(out) if f not in set(made)]
    if others:
        raise ReportDirError(f"{out}: holds {len(others)} file(s) the previous report did not make (e.g. {others[0]}); "
                             "move them away or name another directory")


@contextlib.contextmanager
def staged_report(out_dir):
    """Build a report aside and move it into ``out_dir`` whole.

    Yields a new, empty directory beside ``out_dir`` (``.NAME.tmp-...``, same filesystem):
    write every figure and ``report.md`` there. When the block ends normally the directory
    takes ``out_dir``'s place in one rename (Linux: an atomic exchange with the previous report
    directory, which is then deleted; elsewhere two renames a moment apart). When the block
    raises, the staging directory is deleted and ``out_dir`` is left as it was. A reader of
    ``out_dir`` sees the old report or the new one, never a mix or a half-written PNG.

    ``out_dir`` must pass :func:`check_report_dir` (checked before and again at the move).
    """
    import secrets
    import shutil

    out = Path(out_dir)
    if out.is_symlink():
        out = out.resolve()
    check_report_dir(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tag = f"{os.getpid()}-{secrets.token_hex(4)}"
    tmp = out.parent / f".{out.name}.tmp-{tag}"
    os.mkdir(tmp)  # the umask's permissions, as a plain mkdir of out_dir would have
    try:
        yield tmp
        check_report_dir(out)  # again: something may have been written there meanwhile
        if out.exists():
            try:
                os.chmod(tmp, os.stat(out).st_mode & 0o7777)
            except OSError:
                pass
        old = out.parent / f".{out.name}.old-{tag}"
        if not out.exists():
            os.rename(tmp, out)
        elif _exchange(tmp, out):
            old = tmp  # the previous report is now at the staging name
        else:
            os.rename(out, old)
            try:
                os.rename(tmp, out)
            except BaseException:
                os.rename(old, out)
                raise
    except BaseException:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        raise
    if old.exists():  # delete the previous report: the files it made, then its emptied folders
        for f in report_files(old) or []:
            with contextlib.suppress(OSError):
                (old / f).unlink()
        for d in sorted((q for q in old.rglob("*") if q.is_dir()), key=lambda q: len(q.parts), reverse=True):
            with contextlib.suppress(OSError):
                d.rmdir()
        with contextlib.suppress(OSError):
            old.rmdir()  # anything else (written there during the move) stays, at this name


def _exchange(a: Path, b: Path) -> bool:
    """Swap two directories atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False if unsupported."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    AT_FDCWD, RENAME_EXCHANGE = -100, 2
    return fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), RENAME_EXCHANGE) == 0
