"""KF-GINS (i2Nav, Wuhan University; loosely coupled GNSS/INS EKF) dataset export and import.

Writes ``imu.txt``, ``gnss.txt``, ``truth.nav`` and a ready ``kf-gins.yaml`` (docs/interop.md has
the column tables and the sources: KF-GINS's ``src/kf_gins.cpp``, ``src/fileio/imufileloader.h``,
``src/fileio/gnssfileloader.h`` and ``dataset/kf-gins.yaml``). Frames: body Forward-Right-Down,
navigation North-East-Down, attitude as ZYX Euler angles (roll, pitch, yaw from north). Times are
GPS seconds of week (:func:`.common.gps_time`). The import side, :func:`read` (KF-GINS files or
their ``kf-gins.yaml`` as a measured flight), is :mod:`.kfgins_read`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flightnav.nav.errorstate import P0_FLOOR, sensor_state_model
from flightnav.nav.sensors import draw_initial_errors, load_initial_spec
from flightnav.nav.units import DEG, DEG_H, DEG_SQRT_H

from .common import SECONDS_PER_WEEK, GpsTime, SensorRun, enu_to_ned, gps_time, ned_euler_rad, rfu_to_frd, write_rows

__all__ = ["FILES", "MGAL", "write", "read", "imu_noise", "yaml_text"]

#: The files of a KF-GINS export.
FILES = ("imu.txt", "gnss.txt", "truth.nav", "kf-gins.yaml")
#: One milligal, m/s^2 (KF-GINS's unit of accelerometer bias).
MGAL = 1e-5
#: Correlation time written when no bias state of the IMU spec has a finite one, h (a random constant, in effect).
RANDOM_CONSTANT_CORRTIME_H = 1.0e4
_T_FMT = "%.9f"
_V_FMT = "%.12e"


def imu_noise(imu_spec) -> tuple[dict, str]:
    """KF-GINS's ``imunoise`` block (per FRD axis, its units) for an IMU spec, and why this corrtime.

    The bias states are modelled as flightnav's own filter models them (``nav.errorstate``,
    ``"markov"``): a Gauss-Markov process whose stationary sigma is the total bias
    ``sqrt(b^2 + sigma_b^2 + sigma_m^2)`` and whose driving noise is the Markov part's own. KF-GINS
    has one correlation time for all bias states: the gyro's (attitude and heading, the least
    observable states of a loosely coupled filter, depend on the gyro bias; the accelerometer
    bias is observed quickly through the GNSS velocity), the accelerometer's if the gyro has
    none, else :data:`RANDOM_CONSTANT_CORRTIME_H`.
    """
    m = sensor_state_model(imu_spec, "markov")
    frd = lambda a: np.abs(rfu_to_frd(np.asarray(a, float)))  # noqa: E731  (sigmas: no sign)
    g_tau, a_tau = m.gyro_tau_s, m.acc_tau_s
    if np.any(np.isfinite(g_tau)):
        tau_s, why = float(np.max(g_tau[np.isfinite(g_tau)])), "the gyro bias's correlation time"
    elif np.any(np.isfinite(a_tau)):
        tau_s, why = float(np.max(a_tau[np.isfinite(a_tau)])), "the accelerometer bias's correlation time (the gyro has none)"
    else:
        tau_s, why = RANDOM_CONSTANT_CORRTIME_H * 3600.0, "no bias has a finite correlation time: a random constant in effect"
    noise = {
        "arw": frd(imu_spec.gyro_arw_rad_sqrt_s) / DEG_SQRT_H,
        "vrw": frd(imu_spec.acc_vrw_m_s_sqrt_s) * 60.0,
        "gbstd": frd(np.sqrt(m.gyro_var0)) / DEG_H,
        "abstd": frd(np.sqrt(m.acc_var0)) / MGAL,
        "gsstd": frd(imu_spec.gyro_scale_ppm),
        "asstd": frd(imu_spec.acc_scale_ppm),
        "corrtime": tau_s / 3600.0,
    }
    return noise, (f"corrtime {tau_s / 3600.0:.6g} h = {why} ({tau_s:.6g} s, flightnav's filter's effective value: "
                   "the Markov time scaled by total / Markov variance)")


def _num(x) -> str:
    """A number as yaml text: the shortest text that reads back as the same double."""
    return repr(float(x))


def _vec(v) -> str:
    return "[ " + ", ".join(_num(x) for x in np.ravel(v)) + " ]"


def yaml_text(cfg: dict) -> str:
    """The ``kf-gins.yaml`` text of ``cfg`` (flat keys, lists, one nested ``imunoise``)."""
    lines = ["# KF-GINS configuration written by flightnav export (README.md beside it says what it holds)",
             "# run from this directory: KF-GINS kf-gins.yaml", ""]
    for k, v in cfg.items():
        if isinstance(v, dict):
            lines.append(f"{k}:")
            lines += [f"  {kk}: {_vec(vv) if np.ndim(vv) else _num(vv)}" for kk, vv in v.items()]
        elif isinstance(v, str):
            lines.append(f'{k}: "{v}"')
        elif isinstance(v, int):
            lines.append(f"{k}: {v}")
        elif np.ndim(v):
            lines.append(f"{k}: {_vec(v)}")
        else:
            lines.append(f"{k}: {_num(v)}")
    return "\n".join(lines) + "\n"


def write(run: SensorRun, out: Path, *, gnss_velocity: bool = False) -> list[str]:
    """Write the KF-GINS files of ``run`` into ``out``; returns the README lines that describe them."""
    gt = gps_time(run.attrs.get("created_utc"), run.source.duration_s)
    sow0 = float(gt.sow0_s)
    a = run.attrs
    if run.measured and int(a.get("gps_week", -1)) >= 0 and "GPS" in str(a.get("source_time_system", "")):
        # a measured flight in GPS time (an imported KF-GINS dataset): back to its own week and seconds
        origin = float(a["source_time_origin_s"])
        if 0.0 <= origin and origin + run.source.duration_s < SECONDS_PER_WEEK:
            gt = GpsTime(int(a["gps_week"]), origin, f"the measured flight's own GPS time ({a['source_time_system']})")
            sow0 = origin
    first = last = None  # first and last IMU rows' (time, truth row index)
    start = None
    with open(out / "imu.txt", "w") as f_imu, open(out / "gnss.txt", "w") as f_gnss, open(out / "truth.nav", "w") as f_nav:
        for block, aid in run.blocks():
            t_imu = sow0 + block.t_s
            write_rows(f_imu, [t_imu, rfu_to_frd(aid.dtheta_b), rfu_to_frd(aid.dv_b)], [_T_FMT] + [_V_FMT] * 6)
            if first is None:
                first = float(t_imu[0])
                ref = block.reference
                start = {k: ref[k][1] for k in ("lat_rad", "lon_rad", "h_m", "v_n", "q_nb")}  # the state at the first IMU row
            last = float(t_imu[-1])
            fx = aid.fixes
            if fx is not None and len(fx):
                fx = fx.valid_only()
                cols = [sow0 + fx.t, np.degrees(fx.lat), np.degrees(fx.lon), fx.h]
                if gnss_velocity:
                    cols += [enu_to_ned(fx.v_n), np.abs(enu_to_ned(fx.sigma_pos_n)), np.abs(enu_to_ned(fx.sigma_vel_n))]
                else:
                    cols += [np.abs(enu_to_ned(fx.sigma_pos_n))]
                write_rows(f_gnss, cols, _gnss_fmt(gnss_velocity))
            tr = block.reference_new()
            n = len(tr["time_s"])
            write_rows(f_nav, [np.full(n, gt.week), sow0 + tr["time_s"], np.degrees(tr["lat_rad"]), np.degrees(tr["lon_rad"]),
                               tr["h_m"], enu_to_ned(tr["v_n"]), np.degrees(ned_euler_rad(tr["q_nb"]))],
                       ["%d", _T_FMT, "%.12f", "%.12f", "%.6f"] + ["%.9f"] * 6)
    noise, why = imu_noise(run.specs.imu)
    init = run.specs.initial
    lat0, lon0, h0 = (float(start[k]) for k in ("lat_rad", "lon_rad", "h_m"))
    st = draw_initial_errors(load_initial_spec("none") if run.measured else init, run.seeds.get("initial_errors", 0)).apply(
        lat0, lon0, h0, np.asarray(start["v_n"]), np.asarray(start["q_nb"]))  # (a measured flight: the reference, as it is)
    # the initial sigmas flightnav's own filter starts from (nav.errorstate.P0): root mean square of the
    # fixed and random parts, never below P0_FLOOR (a fixed preset has no random part, and KF-GINS must
    # not start from a zero covariance)
    fl = P0_FLOOR
    att_std_deg = np.maximum(np.hypot(init.euler_rad, init.euler_sigma_rad), fl["att_rad"]) / DEG
    pos_std_m = np.maximum(np.hypot(init.pos_n_m, init.pos_sigma_m), fl["pos_m"])
    vel_std_m_s = np.maximum(np.hypot(init.vel_n_m_s, init.vel_sigma_m_s), fl["vel_m_s"])
    cfg = {
        "imupath": "imu.txt", "gnsspath": "gnss.txt", "outputpath": ".",
        "imudatalen": 7, "imudatarate": int(round(1.0 / run.ts)),
        "starttime": float(_T_FMT % first), "endtime": float(_T_FMT % last),  # the times as imu.txt has them
        "initpos": [st.lat / DEG, st.lon / DEG, st.h],
        "initvel": enu_to_ned(st.v_n),
        "initatt": ned_euler_rad(st.q_nb) / DEG,
        "initgyrbias": np.zeros(3), "initaccbias": np.zeros(3), "initgyrscale": np.zeros(3), "initaccscale": np.zeros(3),
        "initposstd": np.abs(enu_to_ned(pos_std_m)),
        "initvelstd": np.abs(enu_to_ned(vel_std_m_s)),
        "initattstd": att_std_deg,
        "imunoise": noise,
        "antlever": np.zeros(3),
    }
    (out / "kf-gins.yaml").write_text(yaml_text(cfg))
    gnss_cols = ("time (s of week), lat (deg), lon (deg), h (m), v N E D (m/s), sigma N E D (m), sigma v N E D (m/s)"
                 if gnss_velocity else "time (s of week), lat (deg), lon (deg), h (m), sigma N E D (m)")
    return [
        "## KF-GINS files",
        "",
        f"- GPS time: flight time 0 is GPS week {gt.week}, second of week {gt.sow0_s} ({gt.how}); every time below is "
        f"GPS seconds of week, below 604800 (first IMU row {first:.3f} s, last {last:.3f} s).",
        "- `imu.txt`: time (s of week, end of the interval), dtheta x y z (rad), dv x y z (m/s), body Forward-Right-Down "
        "(x_FRD = y_RFU, y_FRD = x_RFU, z_FRD = -z_RFU); the measured increments, sensor errors included.",
        f"- `gnss.txt`: {gnss_cols}; the receiver's valid fixes (outage epochs left out), antenna at the IMU.",
        "- `truth.nav`: the reference in KF-GINS's navigation-result format: GPS week, time (s of week), lat (deg), "
        "lon (deg), h (m), v N E D (m/s), roll, pitch, yaw (deg; NED/FRD ZYX Euler angles, yaw clockwise from north "
        "in [0, 360)), one row per truth sample.",
        "- `kf-gins.yaml`: run `KF-GINS kf-gins.yaml` from this directory (results are written here). The initial "
        "state is the truth at the first IMU row with the flight's initial errors drawn as a replay draws them "
        f"(preset {run.choice['initial_errors']}), its sigmas those flightnav's filter starts from "
        "(root mean square of the preset's fixed and random parts, at least 1e-7 rad, 1e-4 m/s, 1e-3 m); "
        "the antenna lever arm is zero; the "
        "IMU noise is the IMU spec's, per FRD axis: arw deg/sqrt(h), vrw m/s/sqrt(h), gbstd deg/h and abstd mGal "
        "(the total bias sigma, sqrt(bias^2 + bias_sigma^2 + markov_sigma^2), as flightnav's filter models it), "
        f"gsstd and asstd ppm; {why}. KF-GINS has one correlation time for every bias state; the gyro's is chosen "
        "because attitude and heading, the least observable states of a loosely coupled filter, depend on it.",
        "- KF-GINS replaces IMU intervals of 0.1 s or more with 1/rate; this export has none (one row per IMU sample).",
    ]


def _gnss_fmt(gnss_velocity: bool) -> list[str]:
    head = [_T_FMT, "%.12f", "%.12f", "%.6f"]
    return head + ["%.6f"] * (9 if gnss_velocity else 3)


def read(sources, *, config=None, mapping=None, rate_hz=None):
    """``flightnav import kf-gins``: KF-GINS files as a :class:`flightnav.app.flightfile.MeasuredLog`
    (:func:`.kfgins_read.read`)."""
    from .kfgins_read import read as _read

    return _read(sources, config=config, mapping=mapping, rate_hz=rate_hz)
