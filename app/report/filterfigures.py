"""The filter's figures: estimated against true sensor errors, innovations, Monte Carlo consistency."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from flightnav.nav.units import DEG_H, UG

from .style import (
    COLOR_BAND,
    COLOR_SINS_BDII,
    DPI,
    INNOVATION_BUCKETS,
    INNOVATION_DOTS,
    MAX_POINTS,
    N_SIGMA,
    RC_PARAMS,
    WIDTH_IN,
    Series,
    annotate,
    as_series,
    envelope,
    fmt_q,
    log_limits,
    panel_figure,
    rms,
    save_figure,
    style_axis,
    time_axis,
)

#: Body axes of the IMU (right, forward, up).
BODY_AXES = ("x (right)", "y (forward)", "z (up)")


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
        ("Gyro", est_gyro_b, true_gyro_b, sigma_gyro, DEG_H, "deg/h", "gyro_errors"),
        ("Accelerometer", est_acc_b, true_acc_b, sigma_acc, UG, "µg", "accelerometer_errors"),
    ):
        est = np.asarray(est, dtype=float)
        series = [Series("Estimated", t, est, sig, None, {"color": COLOR_SINS_BDII, "band_color": COLOR_BAND, "zorder": 2.5})]
        if true is not None:
            true = np.asarray(true, dtype=float)
            series.append(Series("True", tt, true, None, None, {"color": "k", "ls": "--", "lw": 1.1, "zorder": 3.0}))
        series = as_series(series)
        panels = []
        for j, ax_name in enumerate(BODY_AXES):
            spec = {"title": f"{sensor} {ax_name} error", "ylabel": f"{sensor} error ({unit})", "scale": scale,
                    "legend_loc": "figure"}  # below the panels: inside one it would cover the data
            if true is not None and true_time_s is None and true.shape == est.shape:
                spec["text"] = f"RMS(estimated − true) = {fmt_q(rms(est[:, j] - true[:, j]) / scale, unit)}"
                spec["text_loc"] = "lower right"
            panels.append(spec)
        paths.append(panel_figure(series, panels, title=f"{sensor} errors: estimated and true", out_dir=out_dir,
                                   name=f"{prefix}{name}", dpi=dpi, max_points=max_points, n_sigma=n_sigma,
                                  band_about_values=True))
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
    with matplotlib.rc_context(RC_PARAMS):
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
                    tb, sb = envelope(tu, s, max_points, reduce="max")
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
                    annotate(ax, f"inside ±{n_sigma:g}σ: {100 * frac:.1f}%", "lower right")
                ax.set_title(f"({chr(ord('a') + 2 * row + col)}) {comp} {kind}")
                ax.set_ylabel(f"$\\nu_{{{sym},{comp[0]}}}$ ({unit})")
                style_axis(ax)
        handles, names = [], []
        for ax in axes.ravel():
            for hd, nm in zip(*ax.get_legend_handles_labels(), strict=True):
                if nm not in names:
                    handles.append(hd)
                    names.append(nm)
        fig.legend(handles, names, loc="outside lower center", ncols=min(len(names), 3), framealpha=0.85)
        for ax in axes[-1]:
            ax.set_xlabel(t_label)
        axes[-1, 0].set_xlim(tu[0], tu[-1])
        return [save_figure(fig, out_dir, name, dpi)]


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
            for a, st in zip(out, stats, strict=True):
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
        heads_units = list(zip(labels, [str(u) for u in units], strict=True))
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
    with matplotlib.rc_context(RC_PARAMS):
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
            tp, yp = envelope(t / t_unit, rms[:, j], max_points, reduce="max")
            ax.plot(tp, yp, color="C0", lw=1.1, label="RMS error over runs", zorder=2.0)
            shown = [yp]
            if sig is not None:
                ts, ss = envelope(t / t_unit, sig[:, j], max_points, reduce="max")
                ax.plot(ts, ss, color="C1", lw=1.1, ls="--", label="mean filter σ", zorder=2.5, gid="sigma_band")
                shown.append(ss)
            vals = np.concatenate(shown)
            vals = vals[np.isfinite(vals) & (vals > 0)]
            if vals.size and vals.max() > 20.0 * np.median(vals):
                ax.set_yscale("log")
                log_limits(ax, shown)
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
        tp, yp = envelope(tn / t_unit, nv, max_points)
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
        t_unit_name = t_label.split('(')[-1].rstrip(')')
        after = f" after t = {converged_after_s / t_unit:g} {t_unit_name}" if converged_after_s > t0 else ""
        annotate(axn, f"{100 * frac:.1f}% of epochs inside the {100 * confidence:g}% band{after}", "lower right")
        axn.set_title(f"({chr(ord('a') + m)}) Average NEES over {n_runs} runs, {dof} degrees of freedom")
        axn.set_ylabel("Average NEES")
        axn.set_xlabel(t_label)
        axn.legend(loc="lower left", framealpha=0.85, fontsize=8, ncols=2)
        for j, ax in enumerate(axes):
            if j + ncols >= m:  # lowest panel of its column: the NEES panel carries the label
                ax.tick_params(labelbottom=True)
        axn.set_xlim(t0 / t_unit, t1 / t_unit)
        return [save_figure(fig, out_dir, name, dpi)]
