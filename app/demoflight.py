"""A made-up flight for the Rerun viewer's demo, tests and benches (rerun-free).

:func:`synthetic_flight` makes the arrays (a steady climbing turn at 29 deg N with a BDII
outage); :func:`feed` sends them to a :class:`app.viewer.Viewer` in blocks, as the live loop
would. ``python bench/viewer_demo.py`` records one and prints its cost.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from flightnav.nav import earth
from flightnav.nav.units import DEG_H, UG


def synthetic_flight(duration_s: float = 120.0, rate_hz: float = 200.0, *, lat0_deg: float = 29.0,
                     lon0_deg: float = -95.0, h0: float = 1000.0, radius_m: float = 1000.0, speed: float = 55.0,
                     seed: int = 0) -> dict[str, Any]:
    """A made-up flight for demos and tests: a steady right turn (coordinated, ~17 deg bank).

    Returns arrays at ``rate_hz`` (``t, lat, lon, h, q_nb, controls``, the SINS with a
    quadratic drift, the SINS/BDII with metre-level noise and its 3 sigma, the errors of
    both), and at 1 Hz (``fix_*``, an outage from 40 % to 55 % of the flight, the sensor
    errors and innovations).
    """
    from flightnav.nav.attitude import euler_to_q

    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate_hz))
    t = np.arange(n) / rate_hz
    lat0, lon0 = math.radians(lat0_deg), math.radians(lon0_deg)
    w = speed / radius_m
    psi = w * t
    east, north = radius_m * (1.0 - np.cos(psi)), radius_m * np.sin(psi)
    h = h0 + 2.0 * t  # climbing at 2 m/s
    R_M, R_N = earth.radii(lat0)
    lat = lat0 + north / (R_M + h)
    lon = lon0 + east / ((R_N + h) * np.cos(lat))
    roll = math.atan(speed * w / earth.G0) + 0.03 * np.sin(0.5 * t)
    q = euler_to_q(np.stack([roll, 0.04 + 0.01 * np.sin(0.3 * t), np.mod(psi, 2 * np.pi)], -1))
    # SINS: drifting errors; SINS/BDII: bounded errors, larger during the outage.
    out0, out1 = 0.40 * duration_s, 0.55 * duration_s
    outage = (t > out0) & (t < out1)
    sig = 2.0 + 10.0 * np.exp(-t / 20.0) + np.where(outage, 0.3 * (t - out0), 0.0)
    d_sins = np.stack([0.004 * t**2, -0.003 * t**2, 2.0 * np.sin(t / 30.0)], -1)
    d_kf = sig[:, None] * (0.4 * np.sin(t[:, None] / [7.0, 9.0, 11.0]) + 0.05 * rng.normal(size=(n, 3)))
    dv_sins = np.stack([0.008 * t, -0.006 * t, 0.05 * np.cos(t / 30.0)], -1)
    sig_v = 0.05 + 0.3 * np.exp(-t / 20.0) + np.where(outage, 0.01 * (t - out0), 0.0)
    dv_kf = sig_v[:, None] * (0.4 * np.sin(t[:, None] / [5.0, 6.0, 8.0]) + 0.1 * rng.normal(size=(n, 3)))
    phi_sins = np.stack([2e-6 * t, -1.5e-6 * t, 6e-6 * t], -1)
    sig_a = 1e-4 + 5e-4 * np.exp(-t / 60.0)
    phi_kf = sig_a[:, None] * 0.5 * np.sin(t[:, None] / [11.0, 13.0, 17.0])

    def offset(d, k=slice(None)):
        return (lat[k] + d[:, 1] / (R_M + h[k]), lon[k] + d[:, 0] / ((R_N + h[k]) * np.cos(lat[k])), h[k] + d[:, 2])

    tf = np.arange(0.0, duration_s, 1.0)
    kf = np.minimum(np.searchsorted(t, tf), n - 1)
    fix_lat, fix_lon, fix_h = offset(rng.normal(0.0, 3.0, (tf.size, 3)), kf)
    fix_valid = ~outage[kf]
    true_gyro = np.tile(np.radians([0.01, -0.008, 0.012]) / 3600.0, (tf.size, 1))
    true_acc = np.tile(np.array([1.0, -0.7, 0.5]) * 1e-5 * earth.G0, (tf.size, 1))
    conv = (1.0 - np.exp(-tf / 40.0))[:, None]
    est_gyro = true_gyro * conv + rng.normal(0, 0.001 * DEG_H, (tf.size, 3))
    est_acc = true_acc * conv + rng.normal(0, 1.0 * UG, (tf.size, 3))
    inn_sig = np.c_[np.tile(sig[kf, None], 3), np.tile(sig_v[kf, None] + 0.1, 3)]
    innov = rng.normal(size=(tf.size, 6)) * inn_sig
    innov[~fix_valid] = np.nan
    controls = np.stack([0.05 * np.sin(t / 3.0), -0.1 + 0.05 * np.sin(t / 5.0), 0.02 * np.sin(t), np.full(n, 0.65)], -1)
    return {
        "t": t, "lat": lat, "lon": lon, "h": h, "q_nb": q, "controls": controls,
        "sins": offset(d_sins), "sins_bdii": offset(d_kf),
        "errors": {
            "sins": {"d_enu_m": d_sins, "dv_enu_m_s": dv_sins, "phi_rad": phi_sins},
            "sins_bdii": {"d_enu_m": d_kf, "dv_enu_m_s": dv_kf, "phi_rad": phi_kf},
        },
        "sigma3": {"d_enu_m": 3.0 * np.c_[sig, sig, 1.5 * sig], "dv_enu_m_s": 3.0 * np.tile(sig_v[:, None], 3),
                   "phi_rad": 3.0 * np.tile(sig_a[:, None], 3)},
        "tf": tf, "kf": kf, "fix_lat": fix_lat, "fix_lon": fix_lon, "fix_h": fix_h, "fix_valid": fix_valid,
        "true_gyro": true_gyro, "est_gyro": est_gyro, "true_acc": true_acc, "est_acc": est_acc,
        "sigma3_gyro": 3.0 * 0.004 * DEG_H * np.exp(-tf / 60.0)[:, None] * np.ones(3),
        "sigma3_acc": 3.0 * 5.0 * UG * np.exp(-tf / 60.0)[:, None] * np.ones(3),
        "innov": innov, "innov_sigma": inn_sig,
        "outage": (out0, out1),
    }


def feed(viewer, f: Mapping[str, Any], block_s: float = 1.0, pair: int = 2) -> None:
    """Send a :func:`synthetic_flight` to ``viewer`` (an :class:`app.viewer.Viewer`) in blocks of ``block_s``,
    as a live loop would.

    The truth and controls go at the full rate, the solutions and errors at every
    ``pair``-th sample (the SINS update rate), the 1 Hz series as they fall in each block.
    """
    t = f["t"]
    edges = np.searchsorted(t, np.arange(0.0, t[-1] + block_s, block_s))
    edges = np.append(np.unique(edges), len(t))
    tf = f["tf"]
    out0, out1 = f["outage"]
    events = [(0.0, "start"), (out0, "BDII outage begins"), (out1, "BDII outage ends")]
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b <= a:
            continue
        sl = slice(a, b)
        tb = t[sl]
        for te, text in events:
            if tb[0] <= te <= tb[-1]:
                viewer.log_event(te, text)
        viewer.log_truth(tb, f["lat"][sl], f["lon"][sl], f["h"][sl], f["q_nb"][sl])
        viewer.log_controls(tb, f["controls"][sl])
        ps = slice(a + (pair - 1 - a % pair), b, pair)
        fs = slice(np.searchsorted(tf, tb[0]), np.searchsorted(tf, tb[-1], side="right"))
        for name in ("sins", "sins_bdii"):
            la, lo, hh = f[name]
            viewer.log_solution(name, t[ps], la[ps], lo[ps], hh[ps])
            err = {k: v[ps] for k, v in f["errors"][name].items()}
            if name == "sins_bdii":  # the filter's sigma comes at its epochs (1 Hz)
                sig = {k: v[f["kf"][fs]] for k, v in f["sigma3"].items()}
                viewer.log_errors(name, t[ps], err, sig, sigma_t_s=tf[fs])
            else:
                viewer.log_errors(name, t[ps], err)
        if fs.stop > fs.start:
            viewer.log_fixes(tf[fs], f["fix_lat"][fs], f["fix_lon"][fs], f["fix_h"][fs], f["fix_valid"][fs])
            viewer.log_sensor_errors(tf[fs], f["est_gyro"][fs], f["true_gyro"][fs], f["est_acc"][fs], f["true_acc"][fs],
                                     sigma3_gyro=f["sigma3_gyro"][fs], sigma3_acc=f["sigma3_acc"][fs])
            viewer.log_innovations(tf[fs], f["innov"][fs], f["innov_sigma"][fs])
