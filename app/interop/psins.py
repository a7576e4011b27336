"""PSINS (Yan Gongmin's MATLAB strapdown toolbox) export: one ``flightnav.mat`` read by ``load``.

PSINS's frames are flightnav's: navigation East-North-Up, body Right-Forward-Up ("Right-Front-Up"),
so the increments and velocities go over unchanged. Its attitude is ``att = [pitch; roll; yaw]``
of ``Cnb = Rz(yaw) Rx(pitch) Ry(roll)`` (``base/base0/a2mat.m``, ``m2att.m``): flightnav's own
z-x-y sequence (:mod:`flightnav.nav`, ``C_nb = Rz(-heading) Rx(pitch) Ry(roll)``), with the yaw
counter-clockwise from north, ``yaw = -heading`` in ``(-pi, pi]``. Variables (docs/interop.md):

* ``imu`` (N, 7): ``[wm vm t]``, angle (rad) and velocity (m/s) increments with the interval's
  end time (s), as ``trjsimu`` makes them (``base/base1/trjsimu.m``), sensor errors included;
* ``avp0`` (9, 1): ``[att; vn; pos]`` the truth before the first increment (t = 0), pos
  ``[lat; lon; h]`` (rad, rad, m); ``avp0_ins`` (9, 1) the same with the initial errors a replay
  draws (the state flightnav's navigators start from);
* ``avp`` (N, 10): ``[att vn pos t]`` the truth at each increment's end;
* ``gps`` (M, 7): ``[vn pos t]`` the receiver's valid fixes, as ``gpssimu`` returns them
  (``base/base1/gpssimu.m``); ``gps_std`` (M, 6): their 1-sigma, velocity E N U (m/s) then
  position E N U (m);
* ``ts`` the IMU interval (s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import scipy.io

from flightnav.nav.attitude import q_to_dcm

from .common import SensorRun

__all__ = ["FILE", "VARIABLES", "psins_att_rad", "avp_rows", "write"]

#: The file of a PSINS export.
FILE = "flightnav.mat"
#: The variables of the .mat file.
VARIABLES = ("imu", "avp0", "avp0_ins", "avp", "gps", "gps_std", "ts")


def psins_att_rad(q_nb) -> np.ndarray:
    """PSINS's ``[pitch, roll, yaw]`` (rad) of flightnav's ``q_nb``, as PSINS's ``m2att`` computes them.

    ``pitch = asin(C32)``, ``roll = atan2(-C31, C33)``, ``yaw = atan2(-C12, C22)`` (yaw
    counter-clockwise from north, ``-heading``, in ``(-pi, pi]``). (N, 4) -> (N, 3).
    """
    C = q_to_dcm(q_nb)
    pitch = np.arcsin(np.clip(C[..., 2, 1], -1.0, 1.0))
    roll = np.arctan2(-C[..., 2, 0], C[..., 2, 2])
    yaw = np.arctan2(-C[..., 0, 1], C[..., 1, 1])
    return np.stack([pitch, roll, yaw], axis=-1)


def avp_rows(q_nb, v_n, lat_rad, lon_rad, h_m) -> np.ndarray:
    """PSINS ``[att vn pos]`` rows (N, 9) of flightnav states."""
    return np.column_stack([psins_att_rad(np.atleast_2d(q_nb)), np.atleast_2d(v_n), np.atleast_1d(lat_rad),
                            np.atleast_1d(lon_rad), np.atleast_1d(h_m)])


def write(run: SensorRun, out: Path, **_) -> list[str]:
    """Write ``flightnav.mat`` of ``run`` into ``out``; returns the README lines that describe it."""
    n = run.source.n_imu
    imu, avp = np.empty((n, 7)), np.empty((n, 10))  # filled in place: one copy of the record in memory
    gps, gps_std = [], []
    for block, aid in run.blocks():
        j = slice(block.row0, block.row0 + block.n)
        imu[j] = np.column_stack([aid.dtheta_b, aid.dv_b, block.t_s])
        r = {k: v[1:] for k, v in block.reference.items()}  # the rows at the increments' end times
        avp[j] = np.column_stack([avp_rows(r["q_nb"], r["v_n"], r["lat_rad"], r["lon_rad"], r["h_m"]), r["time_s"]])
        fx = aid.fixes
        if fx is not None and len(fx):
            fx = fx.valid_only()
            gps.append(np.column_stack([fx.v_n, fx.lat, fx.lon, fx.h, fx.t]))
            gps_std.append(np.column_stack([fx.sigma_vel_n, fx.sigma_pos_n]))
    s = run.source.start
    st = run.initial_state()
    data = {
        "imu": imu,
        "avp0": avp_rows(s["q_nb"], s["v_n"], s["lat_rad"], s["lon_rad"], s["h_m"]).reshape(9, 1),
        "avp0_ins": avp_rows(st.q_nb, st.v_n, st.lat, st.lon, st.h).reshape(9, 1),
        "avp": avp,
        "gps": np.concatenate(gps) if gps else np.zeros((0, 7)),
        "gps_std": np.concatenate(gps_std) if gps_std else np.zeros((0, 6)),
        "ts": float(run.ts),
    }
    scipy.io.savemat(out / FILE, data, format="5", oned_as="column")
    return [
        "## PSINS file",
        "",
        f"`{FILE}` for Yan Gongmin's PSINS toolbox (MATLAB; `load('{FILE}')`), in PSINS's frames, which are flightnav's: "
        "navigation East-North-Up, body Right-Front-Up; angles rad, velocities m/s, positions [lat; lon; h] rad rad m, "
        "times s (flight time). Attitude `att = [pitch; roll; yaw]` of `Cnb = Rz(yaw) Rx(pitch) Ry(roll)` (PSINS's "
        "`a2mat`/`m2att`), yaw counter-clockwise from north (= -heading) in (-pi, pi].",
        "",
        f"- `imu` ({len(data['imu'])} x 7): `[wm vm t]`, the measured angle and velocity increments, sensor errors "
        "included, with each interval's end time.",
        "- `avp0` (9 x 1): `[att; vn; pos]`, the truth at t = 0 (before the first increment); `avp0_ins` (9 x 1): the "
        f"same with the initial errors a replay draws (preset {run.choice['initial_errors']}), where flightnav's "
        "navigators start.",
        f"- `avp` ({len(data['avp'])} x 10): `[att vn pos t]`, the truth at each increment's end time.",
        f"- `gps` ({len(data['gps'])} x 7): `[vn pos t]` (vE vN vU, lat lon h), the receiver's valid fixes (outage "
        "epochs left out), antenna at the IMU; `gps_std` (same rows x 6): their 1-sigma, velocity E N U (m/s) then "
        "position E N U (m).",
        f"- `ts`: the IMU interval, {run.ts:g} s. E.g. `ins = insinit(avp0_ins, ts); ins = insupdate(ins, imu(k:k+1, "
        "1:6));` (two-sample updates, as flightnav's SINS).",
    ]
