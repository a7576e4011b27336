"""Figures of a parameter study (:mod:`app.study`), drawn from its table alone (headless, app.report's style).

- ``outage_drift.png``: the SINS/BDII horizontal error at the end of a BDII outage against the
  outage's length, one curve per IMU (and per receiver, coupling or filter vertical channel
  when the study varies them; median over the seeds and the other axes, the band the
  quartiles of the runs);
- ``outage_sigma.png``: the same error growth against the filter's predicted 3-sigma at the
  end of the outage (the median of the runs' sigmas), per IMU, and the ratio error / sigma;
- ``nees_cells.png``: the NEES mean of every run per cell, with the cell's median and the
  expected value (15 states).

Each figure is drawn only when the table has what it needs (outages for the first two).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from .report.style import DPI, RC_PARAMS, WIDTH_IN, annotate, save_figure, style_axis

#: States of the NEES (its expected value).
NEES_DOF = 15


#: Axes that split the outage curves when the table holds more than one value of them (the IMU
#: always does): ``(column, label of a value)``.
_SERIES_AXES = (("imu", lambda v: Path(v).stem), ("gnss", lambda v: Path(v).stem), ("coupling", lambda v: v),
                ("filter_vertical", lambda v: f"vertical {v}"))


def _by_imu(rows: list[dict]) -> dict[str, dict[float, list[dict]]]:
    """Outage runs per curve (the IMU, and the receiver, coupling and filter vertical channel
    where the table varies them), then per outage length."""
    varied = [(k, show) for k, show in _SERIES_AXES if k == "imu" or len({r.get(k) for r in rows}) > 1]
    out: dict[str, dict[float, list[dict]]] = {}
    for r in rows:
        if r["outage_length_s"] is None or r["outage_end_horizontal_error_m"] is None:
            continue
        label = " ".join(show(r[k]) for k, show in varied if r.get(k) is not None)
        out.setdefault(label, {}).setdefault(r["outage_length_s"], []).append(r)
    return out


def _curve(groups: dict[float, list[dict]], key: str, scale: float = 1.0):
    x = np.array(sorted(groups))
    vals = [np.array([r[key] for r in groups[k] if r[key] is not None], float) * scale for k in x]
    med = np.array([np.median(v) if v.size else np.nan for v in vals])
    lo = np.array([np.percentile(v, 25) if v.size else np.nan for v in vals])
    hi = np.array([np.percentile(v, 75) if v.size else np.nan for v in vals])
    return x, med, lo, hi


def plot_outage_drift(rows: list[dict], out_dir, title: str = "") -> Path | None:
    """Horizontal error at the end of the outage against its length per IMU (log-log)."""
    groups = _by_imu(rows)
    if not groups:
        return None
    with matplotlib.rc_context(RC_PARAMS):
        fig = Figure(figsize=(WIDTH_IN, 4.6))
        ax = fig.add_subplot()
        for i, (imu, g) in enumerate(sorted(groups.items())):
            x, med, lo, hi = _curve(g, "outage_end_horizontal_error_m")
            n = min(len(v) for v in g.values())
            ax.plot(x, med, "o-", color=f"C{i}", label=f"{imu} (median of {n} runs or more)")
            ax.fill_between(x, lo, hi, color=f"C{i}", alpha=0.18, lw=0)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("BDII outage length (s)")
        ax.set_ylabel("horizontal error at the end of the outage (m)")
        ax.set_title("SINS/BDII drift during BDII outages" + (f" ({title})" if title else ""))
        style_axis(ax)
        ax.legend(loc="upper left")
        annotate(ax, "band: quartiles of the runs", loc="lower right")
        fig.tight_layout()
        return save_figure(fig, out_dir, "outage_drift", DPI)


def plot_outage_sigma(rows: list[dict], out_dir, title: str = "") -> Path | None:
    """Error growth during the outage against the filter's predicted 3-sigma, per IMU."""
    groups = _by_imu(rows)
    if not groups:
        return None
    with matplotlib.rc_context(RC_PARAMS):
        fig = Figure(figsize=(WIDTH_IN, 6.4))
        ax, ax2 = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [2, 1]})
        for i, (imu, g) in enumerate(sorted(groups.items())):
            x, med, lo, hi = _curve(g, "outage_end_horizontal_error_m")
            _, sig3, _, _ = _curve(g, "outage_end_horizontal_sigma_m", 3.0)
            ax.plot(x, med, "o-", color=f"C{i}", label=f"{imu}: error (median)")
            ax.plot(x, sig3, "--", color=f"C{i}", label=f"{imu}: filter 3-sigma")
            ratio = {k: [dict(r, _q=r["outage_end_horizontal_error_m"] / r["outage_end_horizontal_sigma_m"])
                         for r in v if r["outage_end_horizontal_sigma_m"]] for k, v in g.items()}
            xr, rmed, rlo, rhi = _curve({k: v for k, v in ratio.items() if v}, "_q")
            ax2.plot(xr, rmed, "o-", color=f"C{i}")
            ax2.fill_between(xr, rlo, rhi, color=f"C{i}", alpha=0.18, lw=0)
        ax2.axhline(3.0, color="0.25", ls="--", lw=0.8)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylabel("horizontal error (m)")
        ax.set_title("(a) Error at the end of the outage and the filter's predicted 3-sigma"
                     + (f" ({title})" if title else ""))
        ax.legend(loc="upper left", ncol=2, fontsize=8)
        ax2.set_xlabel("BDII outage length (s)")
        ax2.set_ylabel("error / sigma")
        ax2.set_title("(b) Error in predicted sigmas (median, band: quartiles of the runs; dashed: 3)")
        style_axis(ax)
        style_axis(ax2)
        fig.tight_layout()
        return save_figure(fig, out_dir, "outage_sigma", DPI)


def plot_nees_cells(rows: list[dict], out_dir, labels: dict[int, str] | None = None, title: str = "") -> Path | None:
    """NEES mean of every run per cell (dots), the cell's median (bar) and the expected value."""
    cells: dict[int, list[float]] = {}
    for r in rows:
        if r["nees_mean"] is not None:
            cells.setdefault(r["cell"], []).append(r["nees_mean"])
    if not cells:
        return None
    keys = sorted(cells)
    with matplotlib.rc_context(RC_PARAMS):
        fig = Figure(figsize=(WIDTH_IN, 4.2 + 0.04 * len(keys)))
        ax = fig.add_subplot()
        for j, c in enumerate(keys):
            v = np.array(cells[c])
            ax.plot(np.full(v.size, j), v, "o", ms=3.5, color="C0", alpha=0.7)
            ax.plot([j - 0.3, j + 0.3], [np.median(v)] * 2, color="C1", lw=2)
        ax.axhline(NEES_DOF, color="0.25", ls="--", lw=0.8, label=f"expected ({NEES_DOF} states)")
        ax.set_yscale("log")
        ax.set_xticks(range(len(keys)))
        ax.set_xticklabels([(labels or {}).get(c, str(c)) for c in keys], rotation=90 if len(keys) > 8 else 0,
                           fontsize=7 if len(keys) > 8 else 9)
        ax.set_xlabel("cell")
        ax.set_ylabel("NEES mean of a run")
        ax.set_title("Filter consistency per cell (dots: runs, bar: median)" + (f" ({title})" if title else ""))
        style_axis(ax)
        ax.legend(loc="best")
        fig.tight_layout()
        return save_figure(fig, out_dir, "nees_cells", DPI)


def study_figures(rows: list[dict], out_dir, title: str = "") -> list[Path]:
    """Every figure the table allows (see the module docstring)."""
    labels = {}
    for r in rows:
        bits = [Path(r["imu"]).stem]
        if r["outage_length_s"] is not None:
            bits.append(f"{r['outage_length_s']:g}s@{r['outage_start_s']:g}")
        if r["sensor_states"] != "markov":
            bits.append(r["sensor_states"])
        if r["feedback"] != "closed":
            bits.append("open")
        if r.get("coupling", "loose") != "loose":
            bits.append(r["coupling"])
        if r.get("filter_vertical", "free") != "free":
            bits.append(f"vertical {r['filter_vertical']}")
        labels[r["cell"]] = " ".join(bits)
    figs = [plot_outage_drift(rows, out_dir, title), plot_outage_sigma(rows, out_dir, title),
            plot_nees_cells(rows, out_dir, labels, title)]
    return [f for f in figs if f is not None]
