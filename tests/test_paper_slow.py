"""The five-hour paper flight end to end (slow: about a minute; `pytest -q -m slow`)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightnav.app.flightfile import open_flight
from flightnav.nav import earth
from flightnav.nav import kernels as K

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_paper_flight_five_hours_error_free_sins_under_a_metre(tmp_path):
    out = tmp_path / "paper.h5"
    p = subprocess.run([sys.executable, "-m", "flightnav.app.cli", "run", "paper", "-o", str(out), "--quiet"], cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    with open_flight(out) as fl:
        assert fl.attrs["end_reason"] == "duration"
        t = fl.read("truth/time_s")
        lat, lon, h = fl.read("truth/lat_rad"), fl.read("truth/lon_rad"), fl.read("truth/h_m")
        v, q = fl.read("truth/v_n"), fl.read("truth/q_nb")
        dth, dv = fl.read("imu/dtheta_b"), fl.read("imu/dv_b")
    assert t[-1] == pytest.approx(18000.0)
    m = dth.shape[0] // 2
    ends = 2 * np.arange(1, m + 1)
    pos, vel, quat = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 4))
    K.sins_pairs(dth, dv, lat[0], lon[0], h[0], v[0], q[0], 1 / 200, h[ends], pos, vel, quat)
    R_M, R_N = earth.radii(lat[ends])
    horiz = np.hypot((pos[:, 0] - lat[ends]) * (R_M + h[ends]), (pos[:, 1] - lon[ends]) * (R_N + h[ends]) * np.cos(lat[ends]))
    assert horiz.max() < 1.0  # measured 3.6e-4 m
