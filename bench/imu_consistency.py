"""How exact is the synthesized IMU? Error-free SINS on a flight file, and rates vs increments.

    flightnav run paper -o paper.h5          # or any flight file
    python bench/imu_consistency.py paper.h5

Reports:

1. an error-free SINS (flightnav's two-sample algorithm, ``nav.kernels.sins_pairs``) started
   on the truth and run on the file's increments: horizontal position, velocity and attitude
   error against the truth at the end and the worst over the flight. The vertical channel is
   unstable over hours (time constant ~570 s), so over the whole flight the height is taken
   from the truth after each update (a perfect height aid); over the first 10 minutes it also
   runs free.
2. the increments against JSBSim's own instantaneous rates and specific force (trapezoid over
   each interval): rms and mean differences per axis, i.e. the synthesis's departure from
   JSBSim's integration of its own equations.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from flightnav.app.flightfile import open_flight  # noqa: E402
from flightnav.nav import attitude as att  # noqa: E402
from flightnav.nav import earth  # noqa: E402
from flightnav.nav import kernels as K  # noqa: E402

ARCSEC = math.pi / 180 / 3600


def errors(truth, pos, vel, quat, ends):
    lat, lon, h = truth["lat_rad"][ends], truth["lon_rad"][ends], truth["h_m"][ends]
    R_M, R_N = earth.radii(lat)
    dn = (pos[:, 0] - lat) * (R_M + h)
    de = (pos[:, 1] - lon) * (R_N + h) * np.cos(lat)
    horiz = np.hypot(dn, de)
    dvel = np.linalg.norm(vel - truth["v_n"][ends], axis=1)
    datt = att.attitude_error_rad(quat, truth["q_nb"][ends]) / ARCSEC
    dh = pos[:, 2] - h
    return horiz, dvel, datt, dh


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("flight", type=Path)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    with open_flight(args.flight) as fl:
        truth = {k: fl.read(f"truth/{k}") for k in ("time_s", "lat_rad", "lon_rad", "h_m", "v_n", "q_nb", "omega_ib_b", "f_b")}
        dth = fl.read("imu/dtheta_b")
        dv = fl.read("imu/dv_b")
        ts = 1.0 / float(fl.attrs["imu_rate_hz"])
    m = dth.shape[0] // 2
    ends = 2 * np.arange(1, m + 1)
    out = {"flight": str(args.flight), "duration_s": float(truth["time_s"][2 * m]), "imu_rate_hz": 1 / ts}
    for label, n_pairs, aid in (("whole flight, height aided", m, True), ("first 600 s, free vertical channel", min(m, int(300 / ts)), False)):
        pos, vel, quat = np.empty((n_pairs, 3)), np.empty((n_pairs, 3)), np.empty((n_pairs, 4))
        e = ends[:n_pairs]
        h_aid = truth["h_m"][e] if aid else np.empty(0)
        t0 = time.perf_counter()
        K.sins_pairs(dth[: 2 * n_pairs], dv[: 2 * n_pairs], truth["lat_rad"][0], truth["lon_rad"][0], truth["h_m"][0],
                     truth["v_n"][0], truth["q_nb"][0], ts, h_aid, pos, vel, quat)
        wall = time.perf_counter() - t0
        horiz, dvel, datt, dh = errors(truth, pos, vel, quat, e)
        res = {
            "seconds": float(truth["time_s"][e[-1]]),
            "horizontal_error_m": {"final": float(horiz[-1]), "max": float(horiz.max())},
            "velocity_error_m_s": {"final": float(dvel[-1]), "max": float(dvel.max())},
            "attitude_error_arcsec": {"final": float(datt[-1]), "max": float(datt.max())},
            "height_error_m": {"final": float(dh[-1]), "max": float(np.abs(dh).max())},
            "sins_wall_s": wall,
        }
        out[label] = res
        print(f"{label} ({res['seconds']:.0f} s, SINS {wall:.2f} s wall): horizontal {horiz[-1]:.3e} m final, {horiz.max():.3e} max; "
              f"velocity {dvel.max():.2e} m/s max; attitude {datt.max():.2e} arcsec max; height {np.abs(dh).max():.2e} m max")
    n = dth.shape[0]
    w_mid = 0.5 * (truth["omega_ib_b"][:-1] + truth["omega_ib_b"][1:])[:n]
    f_mid = 0.5 * (truth["f_b"][:-1] + truth["f_b"][1:])[:n]
    dw = dth / ts - w_mid
    df = dv / ts - f_mid
    out["increments_vs_jsbsim_rates"] = {
        "rate_rms_rad_s": np.sqrt(np.mean(dw**2, axis=0)).tolist(),
        "rate_mean_rad_s": dw.mean(axis=0).tolist(),
        "force_rms_m_s2": np.sqrt(np.mean(df**2, axis=0)).tolist(),
        "force_mean_m_s2": df.mean(axis=0).tolist(),
    }
    print("increments vs JSBSim rates (right, forward, up): rate rms", np.array2string(np.sqrt(np.mean(dw**2, axis=0)), precision=2),
          "rad/s, mean", np.array2string(dw.mean(axis=0), precision=2), "; force rms", np.array2string(np.sqrt(np.mean(df**2, axis=0)), precision=2),
          "m/s^2, mean", np.array2string(df.mean(axis=0), precision=2))
    if args.json:
        args.json.write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
