"""Checks by code no one here wrote: pyins (PyPI ``python-ins``), an independent INS library.

flightnav's IMU increments are made by inverting its own SINS, so the round trips in
test_imu.py and test_sins.py cannot see a mistake the two share (a wrong coning or sculling
coefficient in both passes them). Here pyins's IMU generator and strapdown integrator, written
elsewhere from other references (Savage 1998; splines through the trajectory), judge the same
flight. What each check measures is in docs/peer-checks.md.

pyins works in NED and a Forward-Right-Down body, latitude and longitude in degrees, Euler angles
(roll, pitch, heading) in degrees; flightnav in ENU and Right-Forward-Up (nav/__init__.py). The
frames are converted once, here, by the helpers below.

Gravity: flightnav's IMU lives in its own world of WGS-84 normal gravity with the second-order
free-air term; pyins uses Somigliana with a linear height term. At 1000 m they differ by about
1.5e-5 m/s^2, vertically. That difference is computed from both models at the truth positions
and removed explicitly (:func:`_specific_force_gap_b`), never absorbed by a tolerance.
"""

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest
from pyins import earth as pyins_earth
from pyins import sim as pyins_sim
from pyins import strapdown as pyins_strapdown
from pyins.util import ACCEL_COLS, GYRO_COLS, TRAJECTORY_COLS
from scipy.spatial.transform import Rotation

from flightnav.nav import attitude as att
from flightnav.nav import earth

ROOT = Path(__file__).resolve().parents[1]
# pyins 1.0.1 calls DataFrame.transpose(copy=True), which pandas 3 deprecates; nothing of ours
pytestmark = pytest.mark.filterwarnings("ignore:The copy keyword is deprecated")

#: ENU <-> NED and RFU <-> FRD: the same swap of the first two axes and sign of the third
#: (``x_NED = M x_ENU``, ``x_FRD = M x_RFU``); M is its own inverse.
M = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def _read(path):
    """Truth and IMU increments of a flight file (plain h5py, docs/flight-file.md)."""
    with h5py.File(path, "r") as f:
        truth = {k: f["truth"][k][...] for k in ("time_s", "lat_rad", "lon_rad", "h_m", "v_n", "q_nb")}
        imu = {k: f["imu"][k][...] for k in ("time_s", "dtheta_b", "dv_b")}
    # IMU row j covers truth rows j, j+1; two-sample pairs start at row 0
    assert np.array_equal(imu["time_s"], truth["time_s"][1:]) and imu["time_s"].size % 2 == 0
    return truth, imu


def _to_pyins(truth):
    """flightnav truth -> pyins trajectory DataFrame (lat, lon deg; alt m; VN VE VD; roll, pitch, heading deg)."""
    lla = np.column_stack([np.degrees(truth["lat_rad"]), np.degrees(truth["lon_rad"]), truth["h_m"]])
    v_ned = truth["v_n"] @ M.T
    C_nb_ned_frd = M @ att.q_to_dcm(truth["q_nb"]) @ M
    rph_deg = Rotation.from_matrix(C_nb_ned_frd).as_euler("xyz", degrees=True)  # pyins.transform.mat_to_rph
    index = pd.Index(truth["time_s"], name="time")
    return pd.DataFrame(np.hstack([lla, v_ned, rph_deg]), index=index, columns=TRAJECTORY_COLS)


def _specific_force_gap_b(truth):
    """Mean over each IMU interval of ``f_flightnav - f_pyins`` in body RFU, m/s^2, (N-1, 3).

    The same motion in the two gravity worlds: ``f = a - g``, both gravities along the ellipsoid
    normal, so ``f_flightnav - f_pyins = C_bn [0, 0, g_flightnav - g_pyins]`` (ENU, magnitudes),
    averaged over the interval by the trapezoid rule.
    """
    g_gap = earth.gravity_magnitude(truth["lat_rad"], truth["h_m"]) - pyins_earth.gravity(np.degrees(truth["lat_rad"]), truth["h_m"])
    gap_n = np.zeros((g_gap.size, 3))
    gap_n[:, 2] = g_gap
    gap_b = np.einsum("nji,nj->ni", att.q_to_dcm(truth["q_nb"]), gap_n)  # C_bn gap_n
    return 0.5 * (gap_b[:-1] + gap_b[1:])


def _horizontal_error_m(lat_deg, lon_deg, truth):
    lat = truth["lat_rad"]
    R_M, R_N = earth.radii(lat)
    d_north = (np.radians(lat_deg) - lat) * (R_M + truth["h_m"])
    d_east = (np.radians(lon_deg) - truth["lon_rad"]) * (R_N + truth["h_m"]) * np.cos(lat)
    return np.hypot(d_north, d_east)


def _pyins_strapdown(truth, imu, hold_s=10.0):
    """pyins's Integrator on flightnav's increments; returns the horizontal error to the truth, m, (N,).

    The increments are moved into pyins's gravity world first (``dv - gap dt``). The unaided
    vertical channel is unstable, so height and vertical velocity are reset to the truth every
    ``hold_s`` (a fresh Integrator per stretch continuing from the last computed state).
    """
    t = truth["time_s"]
    dt = np.diff(t)[:, None]
    dv_b = imu["dv_b"] - _specific_force_gap_b(truth) * dt
    dtheta = imu["dtheta_b"] @ M.T
    dv = dv_b @ M.T
    # pyins wants a leading "before" sample for increment sensors: duplicate the first row
    readings = np.hstack([np.vstack([dtheta[:1], dtheta]), np.vstack([dv[:1], dv])])
    imu_df = pd.DataFrame(readings, index=pd.Index(t, name="time"), columns=GYRO_COLS + ACCEL_COLS)
    increments = pyins_strapdown.compute_increments_from_imu(imu_df, "increment")
    ref = _to_pyins(truth)
    out = np.empty((t.size, len(TRAJECTORY_COLS)))
    out[0] = ref.iloc[0].to_numpy()
    pva = ref.iloc[0].copy()
    step = max(1, round(hold_s / np.median(dt)))
    for s in range(0, len(increments), step):
        e = min(s + step, len(increments))
        part = pyins_strapdown.Integrator(pva).integrate(increments.iloc[s:e])
        out[s + 1 : e + 1] = part.to_numpy()[1:]
        pva = part.iloc[-1].copy()
        pva["alt"], pva["VD"] = ref["alt"].iat[e], ref["VD"].iat[e]
    return _horizontal_error_m(out[:, 0], out[:, 1], truth)


def _pair_sums(x):
    """Sums over the two-sample pairs (IMU rows 0+1, 2+3, ...), (M/2, 3)."""
    return x[0::2] + x[1::2]


def _rms(x, axis=None):
    return np.sqrt(np.mean(np.square(x), axis=axis))


def test_pyins_imu_generator_reproduces_the_increments(maneuvers_short_flight):
    truth, imu = _read(maneuvers_short_flight)
    ref = _to_pyins(truth)
    _, peer = pyins_sim.generate_imu(ref.index.to_numpy(), ref[["lat", "lon", "alt"]].to_numpy(), ref[["roll", "pitch", "heading"]].to_numpy(),
                                     ref[["VN", "VE", "VD"]].to_numpy(), sensor_type="increment")
    # pyins duplicates its first increment row; its row j+1 covers flightnav's IMU row j
    dtheta_peer = peer[GYRO_COLS].to_numpy()[1:] @ M
    dv_peer = peer[ACCEL_COLS].to_numpy()[1:] @ M
    dtheta, dv = imu["dtheta_b"], imu["dv_b"]
    assert _rms(dtheta) > 1e-4  # maneuvering: 1.6e-4 rad rms per increment

    # Angles. flightnav's first increment of a pair is the exact rotation vector of the first
    # half, not the integral of the rate; the two differ by ~1/12 dth1 x dth2 and the second
    # increment takes the opposite share, so single increments agree to 3e-11 rad rms and pair
    # sums to 3e-12. A wrong coning coefficient k moves the sums by (2/3 - k) dth1 x dth2
    # (2/3 -> 0.55: 4e-11 rad rms).
    d_angle = dtheta - dtheta_peer
    assert _rms(d_angle) < 1e-10, _rms(d_angle)
    assert _rms(_pair_sums(d_angle)) < 1e-11, _rms(_pair_sums(d_angle))

    # Velocities, as mean specific force over each pair, m/s^2, body RFU.
    dt = np.diff(truth["time_s"])[:, None]
    T = _pair_sums(dt)
    raw = _pair_sums(dv - dv_peer) / T
    # the two gravity models differ (1.4e-5 to 1.8e-5 m/s^2 here, vertically): that is the raw residual
    assert np.abs(raw.mean(axis=0)).max() > 1e-5, raw.mean(axis=0)
    res = raw - _pair_sums(_specific_force_gap_b(truth) * dt) / T
    assert np.abs(res.mean(axis=0)).max() < 1e-6, res.mean(axis=0)  # measured (-2e-8, 2e-8, -3.7e-7)
    # What is left is the term flightnav's SINS leaves out of its rotation compensation (it
    # stops at 1/2 dth x dv; the exact one goes on with + 1/6 dth x (dth x dv)), so its inverted
    # increments carry it: about 1.8e-6 m/s^2 rms on the up axis in the maneuvers.
    s_th, s_dv = _pair_sums(dtheta), _pair_sums(dv)
    res -= np.cross(s_th, np.cross(s_th, s_dv)) / (6.0 * T)
    assert np.abs(res.mean(axis=0)).max() < 1e-8, res.mean(axis=0)  # measured 1.6e-9
    per_s = round(1.0 / np.median(T))  # pairs per second
    seconds = res[: res.shape[0] // per_s * per_s].reshape(-1, per_s, 3).mean(axis=1)
    assert _rms(seconds) < 1e-7, _rms(seconds)  # measured 3.0e-8 m/s^2 (2/3 -> 0.55: 4.2e-7)


def test_pyins_strapdown_follows_the_truth_over_ten_minutes_of_maneuvers(maneuvers_short_flight):
    truth, imu = _read(maneuvers_short_flight)
    assert truth["time_s"][-1] == pytest.approx(600.0)
    horizontal = _pyins_strapdown(truth, imu)
    assert horizontal.max() < 0.2, horizontal.max()  # measured 0.017 m


@pytest.mark.slow
def test_pyins_strapdown_follows_the_truth_over_an_hour_of_the_paper_flight(tmp_path):
    out = tmp_path / "paper-1h.h5"
    p = subprocess.run([sys.executable, "-m", "flightnav.app.cli", "run", "paper", "--duration", "3600", "-o", str(out), "--quiet"],
                       check=False, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    truth, imu = _read(out)
    assert truth["time_s"][-1] == pytest.approx(3600.0)
    horizontal = _pyins_strapdown(truth, imu)
    assert horizontal.max() < 0.2, horizontal.max()  # measured 0.10 m
