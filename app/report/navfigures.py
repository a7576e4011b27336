"""The navigation error figures: the paper's Fig. 4 to 7 and the SINS against SINS/BDII figures.

Every figure function takes a list of named *series* (:class:`Series`), so several solutions
(pure SINS, SINS/BDII, ...) overlay on one figure, each optionally with its filter's 1-sigma
drawn as a +-3 sigma band about zero. The filter's sigmas come in ENU metres through
:class:`FilterSigma` (:func:`filter_sigma` converts the state sigmas of
:class:`nav.integration.FilterEpochs`, whose latitude and longitude are in radians).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable, Mapping, NamedTuple, Sequence

import numpy as np

from flightnav.nav import earth
from flightnav.nav.metrics import NavError
from flightnav.nav.units import ARCSEC

from .style import (
    ANGLE_UNITS,
    COLOR_BAND,
    COLOR_SINS,
    COLOR_SINS_BDII,
    DPI,
    MAX_POINTS,
    N_SIGMA,
    Series,
    angle_unit,
    as_series,
    column,
    fmt_q,
    panel_figure,
    rms,
)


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
    series = as_series(series)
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
            "secondary": (f"Longitude error (arcsec)\n({approx}at {where})",
                          lambda x: x / m_per_as_lon, lambda x: x * m_per_as_lon),
            "legend_loc": legend_loc,
        },
        {
            "title": "Latitude error",
            "ylabel": "North error (m)",
            "secondary": ("Latitude error (arcsec)", lambda x: x / m_per_as_lat, lambda x: x * m_per_as_lat),
        },
    ]
    return [panel_figure(series, panels, title=title, out_dir=out_dir, name=name, dpi=dpi, max_points=max_points,
                         n_sigma=n_sigma)]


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
    series = as_series(series)
    panels = [{"title": f"{c} velocity error", "ylabel": f"$\\delta v_{{{c[0]}}}$ (m/s)", "legend_loc": legend_loc}
              for c in components]
    return [panel_figure(series, panels, title=title, out_dir=out_dir, name=name, dpi=dpi, max_points=max_points,
                         n_sigma=n_sigma)]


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
    series = as_series(series)
    panels = [{"title": "Height error", "ylabel": "$\\delta h$ (m)"}]
    return [panel_figure(series, panels, title=title, out_dir=out_dir, name=name, dpi=dpi, max_points=max_points,
                         n_sigma=n_sigma)]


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
    series = as_series(series)
    m = len(components)
    panels = []
    for j, comp in enumerate(components):
        if unit == "auto":
            big = 0.0
            for s in series:
                big = max(big, float(np.nanmax(np.abs(column(s.values, j, m)))))
                if s.sigma is not None:
                    big = max(big, n_sigma * float(np.nanmax(np.abs(column(s.sigma, j, m)))))
            scale, ulabel = angle_unit(big)
        else:
            scale, ulabel = ANGLE_UNITS[unit]
        panels.append({"title": f"{comp} error", "ylabel": f"{comp} error ({ulabel})", "scale": scale})
    return [panel_figure(series, panels, title=title, out_dir=out_dir, name=name, dpi=dpi, max_points=max_points,
                         n_sigma=n_sigma)]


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
    paths += plot_position_error([Series(lb, t, e.d_enu_m[:, :2]) for lb, t, e in sols], out_dir, lat_rad=lat_rad, h_m=h_m,
                                 name=f"{prefix}fig4_position_error")
    paths += plot_velocity_error([Series(lb, t, e.dv_enu_m_s[:, :2]) for lb, t, e in sols], out_dir,
                                 name=f"{prefix}fig5_velocity_error")
    paths += plot_height_error([Series(lb, t, e.vertical_m) for lb, t, e in sols], out_dir, name=f"{prefix}height_error")
    paths += plot_attitude_error([Series(lb, t, e.d_euler_rad) for lb, t, e in sols], out_dir, name=f"{prefix}attitude_error")
    return paths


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
    paths += plot_position_error([Series(lb, tb, eb.d_enu_m[:, :2], fs.pos_enu_m[:, :2], st, sb_style)], out_dir,
                                 lat_rad=lat_rad, h_m=h_m,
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
        scale, ulabel = angle_unit(core) if attitude_unit == "auto" else ANGLE_UNITS[attitude_unit]
        spec = {"title": f"{comp} error", "ylabel": f"{comp.split(' ')[-1]} ({ulabel})", "scale": scale}
        if ts_sins is not None:
            big = float(np.nanmax(np.abs(ts_sins[1].phi_rad[:, j])))
            if big > 10.0 * core:
                lt = 10.0 ** math.ceil(math.log10(core / scale))  # a whole decade: clean ticks
                spec.update(yscale="symlog", linthresh=lt)
                spec["ylabel"] += f"\nlinear within ±{lt:g}, log beyond"
            spec["legend_loc"] = "figure"
            spec["text"] = (f"RMS: {label_sins} {fmt_q(rms(ts_sins[1].phi_rad[:, j]) / scale, ulabel)}, "
                            f"{lb} {fmt_q(rms(eb.phi_rad[:, j]) / scale, ulabel)}")
            spec["text_loc"] = "lower left"
        panels.append(spec)
    paths.append(panel_figure(series, panels, title="Attitude error" + (f": {label_sins} and {lb}" if ts_sins else f", {lb}"),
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
                 "yscale": "log", "text": f"RMS: {label_sins} {fmt_q(rms(h0), unit)}, {lb} {fmt_q(rms(hb), unit)}",
                 "text_loc": "lower right", "legend_loc": "upper left"},
                {"title": f"Vertical {what} error", "ylabel": f"$|{sym[1]}|$ ({unit})", "yscale": "log",
                 "text": f"RMS: {label_sins} {fmt_q(rms(v0), unit)}, {lb} {fmt_q(rms(vb), unit)}", "text_loc": "lower right"},
            ]
            paths.append(panel_figure(series, panels, title=f"{what.capitalize()} error magnitude: {label_sins} and {lb}",
                                       out_dir=out_dir, name=f"{prefix}sins_vs_sins_bdii_{what}", **kw))
    return paths
