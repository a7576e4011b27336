"""Shared drawing of the report figures: units, the figure style, series, envelopes, stacked panels.

Headless by construction: figures are drawn on ``matplotlib.figure.Figure`` with the Agg canvas
(pyplot is never imported, no display is ever opened, the global backend is left alone). Figures
are 7 in wide at 180 dpi (1260 px), titled, one labelled panel per component ("(a) Longitude
error", as in the paper), units on every axis, grid, a time axis in hours for flights over 2 h,
minutes over 5 min, else seconds. Series longer than ``max_points`` are drawn as their min/max
envelope per time bucket (peaks kept, files small, drawing fast).
"""

from __future__ import annotations

import contextlib
import contextvars
from pathlib import Path
from typing import Mapping, NamedTuple, Sequence

import matplotlib
import numpy as np
from matplotlib import ticker as mticker
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from flightnav.nav.units import ARCMIN, ARCSEC, DEG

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

#: matplotlib rc parameters of every figure.
RC_PARAMS = {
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

#: Colours of the filter figures: pure SINS, SINS/BDII (and estimates), the sigma bands.
COLOR_SINS = "C0"
COLOR_SINS_BDII = "C1"
COLOR_BAND = "0.25"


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
    if not np.isfinite(max_abs_rad) or max_abs_rad < 0.5 * DEG:
        return ARCSEC, "arcsec"
    return DEG, "deg"


#: Display units of angles: name -> (rad per unit, label).
ANGLE_UNITS = {"arcsec": (ARCSEC, "arcsec"), "arcmin": (ARCMIN, "arcmin"), "deg": (DEG, "deg"), "rad": (1.0, "rad")}


def as_series(series) -> list[Series]:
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
                raise ValueError(f"series {s.label!r}: sigma of shape {sig.shape} at {ts.shape[0]} times, "
                                 f"values of shape {v.shape}")
        out.append(Series(str(s.label), t, v, sig, ts, dict(s.style or {})))
    if not out:
        raise ValueError("no series to plot")
    return out


def column(a, j, m):
    if a is None:
        return None
    if a.ndim == 1:
        if m != 1:
            raise ValueError(f"expected values with {m} columns, got shape {a.shape}")
        return a
    if a.shape[1] != m:
        raise ValueError(f"expected values with {m} columns, got shape {a.shape}")
    return a[:, j]


def envelope(t, y, max_points, reduce="minmax"):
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


def save_figure(fig: Figure, out_dir, name: str, dpi: int) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.png"
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=dpi, format="png", metadata={"Software": f"flightnav report, matplotlib {matplotlib.__version__}"})
    sink = _CAPTURE.get()
    if sink is not None:
        sink.append((path, fig))
    return path


def annotate(ax, text: str, loc: str = "upper left") -> None:
    """A small boxed note inside the axes (statistics, counts)."""
    x, ha = (0.012, "left") if "left" in loc else (0.988, "right")
    y, va = (0.965, "top") if "upper" in loc else (0.035, "bottom")
    ax.text(x, y, text, transform=ax.transAxes, ha=ha, va=va, fontsize=8.5, zorder=5, gid="annotation",
            bbox={"boxstyle": "round,pad=0.25", "facecolor": "white", "edgecolor": "0.7", "alpha": 0.9, "linewidth": 0.5})


def style_axis(ax) -> None:
    ax.minorticks_on()
    ax.grid(True, which="major")
    ax.grid(True, which="minor", alpha=0.12, linewidth=0.4)


def log_limits(ax, arrays) -> None:
    """Bottom of a log axis at half the 1st percentile of the positive values shown."""
    pos = np.concatenate([np.asarray(a, dtype=float).ravel() for a in arrays])
    pos = pos[np.isfinite(pos) & (pos > 0)]
    if pos.size:
        lo, hi = np.percentile(pos, 1.0), pos.max()
        ax.set_ylim(max(0.5 * lo, hi * 1e-7), 2.0 * hi)


def panel_figure(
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
    with matplotlib.rc_context(RC_PARAMS):
        fig = Figure(figsize=(WIDTH_IN, 1.0 + 2.45 * m), layout="constrained")
        axes = fig.subplots(m, 1, sharex=True, squeeze=False)[:, 0]
        fig.suptitle(title, fontweight="bold")
        colors = matplotlib.rcParams["axes.prop_cycle"].by_key()["color"]
        for j, (ax, spec) in enumerate(zip(axes, panels, strict=True)):
            scale = spec.get("scale", 1.0)
            yscale = spec.get("yscale", "linear")
            shown = []
            for i, s in enumerate(series):
                style = dict(s.style or {})
                c = style.pop("color", colors[i % len(colors)])
                cb = style.pop("band_color", c)
                style.setdefault("zorder", 2.0)
                t = s.time_s / t_unit
                y = column(s.values, j, m) / scale
                sig = column(s.sigma, j, m)
                tp, yp = envelope(t, y, max_points, reduce="max" if yscale == "log" else "minmax")
                ax.plot(tp, yp, color=c, label=s.label, **style)
                shown.append(yp)
                if sig is not None:
                    tsig = t if s.sigma_time_s is None else s.sigma_time_s / t_unit
                    if yscale == "log":
                        ts, ss = envelope(tsig, n_sigma * sig / scale, max_points, reduce="max")
                        ax.plot(ts, ss, color=cb, lw=1.0, ls="--", label=f"{s.label} {n_sigma:g}σ", zorder=2.6, gid="sigma_band")
                        shown.append(ss)
                        continue
                    if band_about_values and s.sigma_time_s is None:
                        ts, lo = envelope(tsig, y - n_sigma * sig / scale, max_points, reduce="min")
                        _, hi = envelope(tsig, y + n_sigma * sig / scale, max_points, reduce="max")
                    else:
                        ts, hi = envelope(tsig, n_sigma * sig / scale, max_points, reduce="max")
                        lo = -hi
                    own = cb is not c
                    ax.fill_between(ts, lo, hi, color=cb, alpha=0.12 if own else 0.18, linewidth=0,
                                    label=f"{s.label} ±{n_sigma:g}σ", zorder=1.0, gid="sigma_band")
                    edge = {"lw": 0.6, "alpha": 0.8, "zorder": 1.5}
                    if own:
                        edge = ({"lw": 0.5, "alpha": 0.55, "zorder": 1.5} if band_about_values
                                else {"lw": 0.9, "alpha": 0.9, "zorder": 2.6})
                    ax.plot(ts, hi, color=cb, ls="--", **edge)
                    ax.plot(ts, lo, color=cb, ls="--", **edge)
            if yscale == "log":
                ax.set_yscale("log")
                log_limits(ax, shown)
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
                annotate(ax, spec["text"], spec.get("text_loc", "upper left"))
            if j == 0 and (len(series) > 1 or any(s.sigma is not None for s in series) or series[0].label):
                if spec.get("legend_loc") == "figure":
                    handles, names = ax.get_legend_handles_labels()
                    fig.legend(handles, names, loc="outside lower center", ncols=len(names), framealpha=0.85)
                else:
                    ax.legend(loc=spec.get("legend_loc", "best"), framealpha=0.85)
        axes[-1].set_xlabel(t_label)
        axes[-1].set_xlim(t0 / t_unit, t1 / t_unit)
        return save_figure(fig, out_dir, name, dpi)


def rms(x) -> float:
    """Root mean square of the finite values of ``x``."""
    x = np.asarray(x, dtype=float)
    return float(np.sqrt(np.nanmean(x * x)))


def fmt_q(v: float, unit: str) -> str:
    """A quantity in a figure's note: 3 significant digits and its unit."""
    return f"{v:.3g} {unit}"
