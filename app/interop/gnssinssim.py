"""gnss-ins-sim (Aceinna, Python GNSS/INS simulator) export: a directory of logged-data CSV files.

gnss-ins-sim runs its algorithms on logged data with ``ins_sim.Sim([fs_imu, fs_gps, None], DIR,
ref_frame=0, imu=None, ...)``: for every ``NAME.csv`` or ``NAME-KEY.csv`` in ``DIR`` whose NAME
is one of its data names it reads the numbers with ``numpy.genfromtxt(delimiter=",",
skip_header=1)`` and the units from the header (the text between the first ``(`` and the last
``)`` of each comma-separated column name, used only if every column has one) and converts them
to its own units (deg -> rad, deg/s -> rad/s; ``gnss_ins_sim/sim/ins_sim.py``
``__gen_data_from_files``, ``__get_data_units``; ``sim_data.py`` ``convert_unit``). The headers
here are those its own ``Sim_data.save_to_file`` writes (legend and output unit per column,
``ins_data_manager.py``), so the directory reads like one of its saved simulations.

Frames: navigation North-East-Down, body Forward-Right-Down (``ref_frame=0``); attitude as ZYX
Euler angles ``[yaw, pitch, roll]`` (``C_nb = Rz(yaw) Ry(pitch) Rx(roll)``, yaw in (-180, 180]
as its ``quat2euler`` gives it). Rows: one per IMU interval ``k``, at its start time ``t_k``; the
reference is the truth at ``t_k`` and the sensor rows hold the mean rate over ``(t_k, t_k + ts]``,
``rate = increment / ts`` (gnss-ins-sim's integrators, e.g. ``demo_algorithms/free_integration.py``,
propagate from row ``i - 1`` to row ``i`` with sample ``i - 1``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flightnav.nav.units import DEG

from .common import SensorRun, enu_to_ned, ned_euler_rad, rfu_to_frd, write_rows

__all__ = ["HEADERS", "FILES", "yaw_pitch_roll_deg", "write"]


def _cols(names: str, units: str) -> str:
    return ",".join(f"{n} ({u})" for n, u in zip(names.split(), units.split(), strict=True))


_POS, _POS_U = "lat lon alt", "deg deg m"
_GPS_U = _POS_U + " m/s m/s m/s"
#: Header line per file, as gnss-ins-sim's ``Sim_data.save_to_file`` writes it (legend (output unit), ...).
HEADERS = {
    "time.csv": "time (sec)",
    "ref_pos.csv": _cols("ref_pos_lat ref_pos_lon ref_pos_alt", _POS_U),
    "ref_vel.csv": _cols("ref_vel_x ref_vel_y ref_vel_z", "m/s m/s m/s"),
    "ref_att_euler.csv": _cols("ref_Yaw ref_Pitch ref_Roll", "deg deg deg"),
    "ref_gyro.csv": _cols("ref_gyro_x ref_gyro_y ref_gyro_z", "deg/s deg/s deg/s"),
    "ref_accel.csv": _cols("ref_accel_x ref_accel_y ref_accel_z", "m/s^2 m/s^2 m/s^2"),
    "gyro-0.csv": _cols("gyro_x gyro_y gyro_z", "deg/s deg/s deg/s"),
    "accel-0.csv": _cols("accel_x accel_y accel_z", "m/s^2 m/s^2 m/s^2"),
    "gps_time.csv": "gps_time (sec)",
    "ref_gps.csv": _cols("ref_gps_lat ref_gps_lon ref_gps_alt ref_gps_vN ref_gps_vE ref_gps_vD", _GPS_U),
    "gps-0.csv": _cols("gps_lat gps_lon gps_alt gps_vN gps_vE gps_vD", _GPS_U),
    "gps_visibility.csv": "gps_visibility ()",
}
#: The files of a gnss-ins-sim export.
FILES = tuple(HEADERS)
_T, _LL, _H, _V, _A, _R = "%.9f", "%.12f", "%.6f", "%.9f", "%.9f", "%.12e"
_POS_FMT = [_LL, _LL, _H]


def yaw_pitch_roll_deg(q_nb) -> np.ndarray:
    """gnss-ins-sim's ``[yaw, pitch, roll]`` (deg; NED/FRD ZYX, yaw clockwise from north in (-180, 180])
    of flightnav's ENU/RFU ``q_nb`` (N, 4) -> (N, 3)."""
    roll, pitch, yaw = np.moveaxis(ned_euler_rad(q_nb), -1, 0)
    yaw = np.where(yaw > np.pi, yaw - 2.0 * np.pi, yaw)
    return np.stack([yaw, pitch, roll], axis=-1) / DEG


def _pos_vel(lat_rad, lon_rad, h_m, v_enu) -> list:
    return [np.degrees(lat_rad), np.degrees(lon_rad), h_m, enu_to_ned(v_enu)]


def write(run: SensorRun, out: Path, **_) -> list[str]:
    """Write the gnss-ins-sim files of ``run`` into ``out``; returns the README lines that describe them."""
    ts = run.ts
    files = {}
    try:
        for name, head in HEADERS.items():
            files[name] = fh = open(out / name, "w", newline="")
            fh.write(head + "\n")
        n_imu = n_fix = 0
        for block, aid in run.blocks():
            ref = {k: v[:-1] for k, v in block.reference.items()}  # rows t_k: the start of each interval
            w = lambda name, cols, fmt: write_rows(files[name], cols, fmt, ",")  # noqa: E731
            w("time.csv", [ref["time_s"]], _T)
            w("ref_pos.csv", [np.degrees(ref["lat_rad"]), np.degrees(ref["lon_rad"]), ref["h_m"]], _POS_FMT)
            w("ref_vel.csv", [enu_to_ned(ref["v_n"])], _V)
            w("ref_att_euler.csv", [yaw_pitch_roll_deg(ref["q_nb"])], _A)
            w("ref_gyro.csv", [rfu_to_frd(block.dtheta_b) / (ts * DEG)], _R)
            w("ref_accel.csv", [rfu_to_frd(block.dv_b) / ts], _R)
            w("gyro-0.csv", [rfu_to_frd(aid.dtheta_b) / (ts * DEG)], _R)
            w("accel-0.csv", [rfu_to_frd(aid.dv_b) / ts], _R)
            n_imu += block.n
            fx = aid.fixes
            if fx is not None and len(fx):
                fx = fx.valid_only()
                if run.measured:  # recorded fixes: the reference at their own times
                    tr = run.source.reference_at(fx.t)
                    i = slice(None)
                else:
                    tr = block.reference_new()  # the rows the receiver sampled (fx.index)
                    i = fx.index
                w("gps_time.csv", [fx.t], _T)
                w("ref_gps.csv", _pos_vel(tr["lat_rad"][i], tr["lon_rad"][i], tr["h_m"][i], tr["v_n"][i]), _POS_FMT + [_V] * 3)
                w("gps-0.csv", _pos_vel(fx.lat, fx.lon, fx.h, fx.v_n), _POS_FMT + [_V] * 3)
                w("gps_visibility.csv", [np.ones(len(fx))], "%d")
                n_fix += len(fx)
    finally:
        for fh in files.values():
            fh.close()
    imu_hz, gnss_hz = 1.0 / ts, run.gnss_rate_hz
    return [
        "## gnss-ins-sim files",
        "",
        "Load with gnss-ins-sim's logged-data mode (it reads every supported `NAME.csv` / `NAME-0.csv` here, takes the "
        "units from the headers and converts deg to rad; this README is ignored):",
        "",
        "```python",
        "from gnss_ins_sim.sim import ins_sim",
        f"sim = ins_sim.Sim([{imu_hz:g}, {gnss_hz:g}, None], 'THIS_DIRECTORY', ref_frame=0, imu=None, mode=None, "
        "env=None, algorithm=your_algorithm)",
        "sim.run(1)",
        "sim.results()",
        "```",
        "",
        "- Frames: navigation North-East-Down (`ref_frame=0`), body Forward-Right-Down (x_FRD = y_RFU, y_FRD = x_RFU, "
        "z_FRD = -z_RFU); attitude `[yaw, pitch, roll]` (deg), ZYX: C_nb = Rz(yaw) Ry(pitch) Rx(roll), yaw clockwise "
        "from north in (-180, 180]; positions geodetic lat, lon (deg) and height above the WGS-84 ellipsoid (m).",
        f"- IMU rows ({n_imu}, {imu_hz:g} Hz): row k is IMU interval k, at its start time t_k (`time.csv`, s of flight "
        "from 0); the last truth sample (the end of the last interval) has no row. The reference (`ref_pos`, `ref_vel` "
        "N E D m/s, `ref_att_euler`) is the truth at t_k; `gyro-0.csv` (deg/s) and `accel-0.csv` (specific force, "
        "m/s^2) are the measured increments of the interval (t_k, t_k + ts] divided by ts = "
        f"{ts:g} s (rate = increment / ts: the mean rate over the interval), sensor errors included; `ref_gyro.csv` "
        "and `ref_accel.csv` are the same of the flight's error-free increments, so gyro - ref_gyro is exactly the "
        "sensor error. The rates are inertial (omega_ib_b, with the Earth's and the transport rate), as gnss-ins-sim "
        "makes them with ref_frame=0. gnss-ins-sim's integrators propagate row i - 1 to row i with sample i - 1.",
        f"- GNSS rows ({n_fix}, {gnss_hz:g} Hz): `gps_time.csv` (s of flight), `gps-0.csv` the receiver's valid fixes "
        "(lat, lon deg, alt m, velocity N E D m/s; outage epochs left out), `ref_gps.csv` the truth at the same times, "
        "`gps_visibility.csv` 1 for every row. The fixes' sigmas have no gnss-ins-sim file (see the CSV export).",
    ]
