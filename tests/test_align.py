"""Coarse alignment (nav.align) on flights with known truth: a parked C172, a maneuvering one, synthetic motions."""

import math

import numpy as np
import pytest

from flightnav.app.flightfile import open_flight
from flightnav.nav import earth
from flightnav.nav import sensors as S
from flightnav.nav.align import AlignmentError, coarse_align
from flightnav.nav.attitude import euler_to_dcm
from flightnav.nav.sensors.gnss import GnssFixes

DEG = math.pi / 180
TS = 1 / 200


def _read(path):
    with open_flight(path) as fl:
        d = {k: fl.dataset(f"truth/{k}") for k in ("time_s", "lat_rad", "lon_rad", "h_m", "v_n", "euler_rad")}
        d.update({f"imu_{k}": fl.dataset(f"imu/{k}") for k in ("time_s", "dtheta_b", "dv_b")})
    return d


@pytest.fixture(scope="module")
def parked(tmp_path_factory):
    """25 s of the parked C172 (29 N, heading 321, brakes on)."""
    from flightnav.app.run import fly_scenario
    from flightnav.app.scenario import load_scenario

    out = tmp_path_factory.mktemp("align") / "parked.h5"
    path, end, _ = fly_scenario(load_scenario("parked").with_overrides(duration_s=25), out, progress=False,
                                background_writer=False)
    assert end[0] == "duration"
    return _read(path)


@pytest.fixture(scope="module")
def maneuvers(maneuvers_short_flight):
    return _read(maneuvers_short_flight)


def measured(d, imu, gnss, seed, t0=0.0):
    """The flight's IMU with ``imu`` errors and ``gnss`` fixes, from ``t0`` on; and the true IMU errors."""
    th, dv, err = S.ImuErrors(S.load_imu_spec(imu), TS, seed).apply(d["imu_dtheta_b"], d["imu_dv_b"])
    fx = S.GnssReceiver(S.load_gnss_spec(gnss), seed + 1).process(d["time_s"], d["lat_rad"], d["lon_rad"], d["h_m"], d["v_n"])
    m = d["imu_time_s"] > t0 + 1e-9
    return d["imu_time_s"][m], th[m], dv[m], fx.select(fx.t >= t0 - 1e-9), err.acc[m]


def errors(al, d):
    """Roll, pitch, heading error (rad, heading wrapped), velocity and ENU position error (m) at the start."""
    i = int(round(al.t_s / TS))
    assert d["time_s"][i] == pytest.approx(al.t_s, abs=1e-9)
    de = al.euler_rad - d["euler_rad"][i]
    de[2] = (de[2] + math.pi) % (2 * math.pi) - math.pi
    R_M, R_N = earth.radii(d["lat_rad"][i])
    dp = np.array([(al.lon - d["lon_rad"][i]) * (R_N + al.h) * math.cos(al.lat), (al.lat - d["lat_rad"][i]) * (R_M + al.h),
                   al.h - d["h_m"][i]])
    return de, al.v_n - d["v_n"][i], dp


def test_parked_levelling_is_the_accelerometer_error_over_g(parked):
    # MEMS: 1 mg accelerometer bias, a tilt of 1e-3 rad the closed form predicts from the true mean error
    t, th, dv, fx, _ = measured(parked, "mems", "bds2", 11)
    al = coarse_align(t, th, dv, fx, acc_bias_sigma_m_s2=1e-3 * 9.80665)
    assert al.method.startswith("still: levelled from 10.0 s of accelerometer mean; heading unknown")
    assert al.t_s == pytest.approx(10.0) and np.array_equal(al.v_n, np.zeros(3))
    de, dv_n, dp = errors(al, parked)
    win = (t > 1e-9) & (t <= al.t_s + 1e-9)
    # the mean accelerometer error over the still window (RFU): bias, Markov, white noise, scale factor
    b = (dv[win] - parked["imu_dv_b"][win]).sum(axis=0) / (win.sum() * TS)
    i = int(round(al.t_s / TS))
    roll, pitch, _ = parked["euler_rad"][i]
    g = earth.gravity_magnitude(al.lat, al.h)
    # first order of roll = atan2(-f_R, f_U), pitch = atan2(f_F, hypot(f_R, f_U)) about f = g [-cp sr, sp, cp cr]
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    expected = np.array([-(b[0] * cr + b[2] * sr) / (g * cp), (b[1] * cp - sp * (b[2] * cr - b[0] * sr)) / g])
    assert np.all(np.abs(expected) > 2e-4)  # a measurable tilt
    np.testing.assert_allclose(de[:2], expected, rtol=0.01, atol=3e-7)  # the truth's own tilt moves 1e-7 rad
    assert np.all(np.abs(de[:2]) <= 3 * al.sigma_euler_rad[:2])
    assert al.euler_rad[2] == 0.0 and al.sigma_euler_rad[2] == pytest.approx(math.pi)
    assert np.all(np.abs(dp) <= 3 * al.sigma_pos_n) and np.all(np.abs(dv_n) <= 3 * al.sigma_v_n)


@pytest.mark.parametrize("gnss", ["bds2", "paper"])
def test_parked_paper_imu_levels_and_gyrocompasses(parked, gnss):
    t, th, dv, fx, _ = measured(parked, "paper", gnss, 12)
    spec = S.load_imu_spec("paper")
    acc_sigma = float(np.hypot(spec.acc_bias_m_s2[0], spec.acc_markov_sigma_m_s2[0]))
    gyro_sigma = float(np.hypot(spec.gyro_bias_rad_s[0], spec.gyro_markov_sigma_rad_s[0]))
    level = coarse_align(t, th, dv, fx, acc_bias_sigma_m_s2=acc_sigma)
    de, _, _ = errors(level, parked)
    assert level.method.startswith("still:")
    assert np.all(np.abs(de[:2]) < 0.003 * DEG)  # 1.4e-5 g of accelerometer error: 1.4e-5 rad of tilt
    assert np.all(np.abs(de[:2]) <= 3 * level.sigma_euler_rad[:2])
    gc = coarse_align(t, th, dv, fx, acc_bias_sigma_m_s2=acc_sigma, gyro_bias_sigma_rad_s=gyro_sigma)
    de, _, _ = errors(gc, parked)
    assert "heading from gyrocompassing" in gc.method
    # 0.014 deg/h of gyro error against 13.2 deg/h of horizontal Earth rate: about 0.06 deg
    assert abs(de[2]) < 0.2 * DEG and abs(de[2]) <= 3 * gc.sigma_euler_rad[2]
    assert gc.sigma_euler_rad[2] < 0.2 * DEG


def test_a_mems_gyro_does_not_gyrocompass_better_than_it_can(parked):
    t, th, dv, fx, _ = measured(parked, "mems", "bds2", 13)
    al = coarse_align(t, th, dv, fx, gyro_bias_sigma_rad_s=10 * S.DEG_H)
    de, _, _ = errors(al, parked)
    assert al.sigma_euler_rad[2] > 20 * DEG or "no gyrocompassing" in al.method
    assert abs(de[2]) <= 3 * al.sigma_euler_rad[2]


def synthetic_still_then_moving(heading=123 * DEG, pitch=2 * DEG, roll=-1 * DEG, t_move=20.0, accel=1.5, dur=40.0):
    """Truth of a vehicle at rest that accelerates straight ahead at ``accel`` (m/s^2) from ``t_move`` on."""
    n = int(round(dur / TS))
    t = np.arange(n + 1) * TS
    lat0, lon0, h0 = 29 * DEG, -95 * DEG, 12.0
    tau = np.clip(t - t_move, 0.0, None)
    s, sp = 0.5 * accel * tau**2, accel * tau
    fwd = np.array([math.sin(heading), math.cos(heading), 0.0])
    R_M, R_N = earth.radii(lat0)
    lat = lat0 + s * fwd[1] / (R_M + h0)
    lon = lon0 + s * fwd[0] / ((R_N + h0) * math.cos(lat0))
    v_n = sp[:, None] * fwd
    C_bn = euler_to_dcm(np.array([roll, pitch, heading])).T
    a_n = np.where((t[1:] > t_move + 1e-9)[:, None], accel * fwd, 0.0)  # acceleration over each IMU interval
    g = earth.gravity_magnitude(lat0, h0)
    dv_b = (a_n + [0.0, 0.0, g]) @ C_bn.T * TS
    dth_b = np.broadcast_to(C_bn @ earth.omega_ie_n(lat0) * TS, dv_b.shape).copy()
    return dict(time_s=t, lat=lat, lon=lon, h=np.full_like(t, h0), v_n=v_n, imu_t=t[1:], dth=dth_b, dv=dv_b,
                euler=np.array([roll, pitch, heading]))


def test_still_start_takes_its_heading_from_the_later_track():
    d = synthetic_still_then_moving()
    th, dv, _ = S.ImuErrors(S.load_imu_spec("paper"), TS, 21).apply(d["dth"], d["dv"])
    fx = S.GnssReceiver(S.load_gnss_spec("bds2"), 22).process(d["time_s"], d["lat"], d["lon"], d["h"], d["v_n"])
    al = coarse_align(d["imu_t"], th, dv, fx)
    assert al.method.startswith("still: levelled from 10.0 s of accelerometer mean; heading from GNSS track ")
    later = float(al.method.split("GNSS track ")[1].split(" s later")[0])
    assert 10.0 < later < 20.0  # the vehicle passes 5 m/s (plus 3 sigma) 3.5 s after it starts at 20 s
    de = al.euler_rad - d["euler"]
    de[2] = (de[2] + math.pi) % (2 * math.pi) - math.pi
    assert abs(de[2]) < 0.5 * DEG and np.all(np.abs(de[:2]) < 0.003 * DEG)  # 0.1 m/s of velocity noise at ~6 m/s
    assert np.all(np.abs(de) <= 3 * al.sigma_euler_rad)


@pytest.mark.parametrize("t0", [0.0, 40.0, 60.0, 70.0])
def test_moving_start_on_the_maneuvering_flight(maneuvers, t0):
    """Cruise (0 s), a 25-degree bank turn (40 s), its roll-out (60 s), the climb (70 s)."""
    t, th, dv, fx, _ = measured(maneuvers, "paper", "bds2", 31, t0)
    al = coarse_align(t, th, dv, fx)
    assert al.method.startswith("moving: pitch from flight-path angle, roll from the turn rate, heading from GNSS track")
    assert al.t_s == pytest.approx(t0 + 1.0)  # the middle fix of the first 2-s track window
    de, dv_n, dp = errors(al, maneuvers)
    # the C172's angle of attack (1-1.5 deg) is the pitch error; no wind, little sideslip
    assert abs(de[0]) < 5 * DEG and abs(de[1]) < 2.5 * DEG and abs(de[2]) < 3 * DEG, np.degrees(de)
    assert np.all(np.abs(de) <= 3 * al.sigma_euler_rad)
    assert np.all(np.abs(dv_n) <= 3 * al.sigma_v_n + 0.2) and np.all(np.abs(dp) <= 3 * al.sigma_pos_n)
    assert np.all(al.sigma_euler_rad < 6 * DEG)


def constant_turn(V=50.0, rate=3 * DEG, vu=2.0, psi0=200 * DEG, n_fix=12, velocity=True, sigma_v=1e-3):
    """Error-free 1-Hz fixes and IMU increments of a constant-rate coordinated turn at constant speed and climb rate."""
    t = np.arange(n_fix, dtype=float)
    psi = psi0 + rate * t
    v_n = np.stack([V * np.sin(psi), V * np.cos(psi), np.full_like(t, vu)], axis=1)
    lat0, lon0, h0 = 0.5, 2.0, 1000.0
    R_M, R_N = earth.radii(lat0)
    r = V / rate  # the circle's radius; its centre is to the right of the track
    east, north = -r * np.cos(psi), r * np.sin(psi)
    lat, lon, h = lat0 + north / (R_M + h0), lon0 + east / ((R_N + h0) * math.cos(lat0)), h0 + vu * t
    z3 = np.zeros((n_fix, 3))
    fixes = GnssFixes(t, lat, lon, h, v_n if velocity else np.full_like(v_n, np.nan), np.full((n_fix, 3), 0.01),
                      np.full((n_fix, 3), sigma_v), np.ones(n_fix, bool), z3, z3, np.arange(n_fix))
    ti = np.arange(1, n_fix * 200) * TS
    dth = np.tile([0.0, 0.0, rate * TS], (ti.size, 1))  # turning: not still
    dv = np.tile([0.0, 0.0, 9.8 * TS], (ti.size, 1))
    return ti, dth, dv, fixes, psi, h


def test_roll_from_the_turn_rate_is_the_coordinated_turn_closed_form():
    V, rate, vu = 50.0, 3 * DEG, 2.0
    ti, dth, dv, fixes, psi, h = constant_turn(V, rate, vu)
    al = coarse_align(ti, dth, dv, fixes)
    assert al.method.startswith("moving:") and al.t_s == 1.0
    g = float(earth.gravity_magnitude(al.lat, h[1]))
    roll, pitch, heading = al.euler_rad
    assert roll == pytest.approx(math.atan(V * rate / g), abs=1e-9)  # 15.0 deg, right wing down for a right turn
    assert pitch == pytest.approx(math.atan2(vu, V), abs=1e-9)
    assert heading == pytest.approx(psi[1] % (2 * math.pi), abs=1e-9)
    np.testing.assert_allclose(al.v_n, [V * math.sin(psi[1]), V * math.cos(psi[1]), vu], atol=1e-6)
    # a left turn banks the other way
    al = coarse_align(*constant_turn(V, -rate, vu)[:4])
    g = float(earth.gravity_magnitude(al.lat, h[1]))
    assert al.euler_rad[0] == pytest.approx(-math.atan(V * rate / g), abs=1e-9)
    # without receiver velocity the positions are differenced: chords of the circle, 0.04 % short
    al = coarse_align(*constant_turn(V, rate, vu, velocity=False)[:4])
    assert al.euler_rad[0] == pytest.approx(math.atan(V * rate / g), abs=0.05 * DEG)
    assert al.euler_rad[2] == pytest.approx(psi[1] % (2 * math.pi), abs=0.05 * DEG)


def test_without_fixes_the_alignment_says_what_is_missing():
    ti, dth, dv, fixes, _, _ = constant_turn()
    with pytest.raises(AlignmentError, match=r"^the record has no GNSS fixes: give a reference, or import the log's GNSS$"):
        coarse_align(ti, dth, dv, fixes.select(np.zeros(len(fixes), bool)))
    dead = fixes.select(np.arange(len(fixes)))
    object.__setattr__(dead, "valid", np.zeros(len(fixes), bool))
    with pytest.raises(AlignmentError, match="no valid GNSS fixes during its IMU data"):
        coarse_align(ti, dth, dv, dead)


def test_a_still_specific_force_that_is_not_gravity_is_a_units_error():
    d = synthetic_still_then_moving()
    fx = S.GnssReceiver(S.load_gnss_spec("bds2"), 5).process(d["time_s"], d["lat"], d["lon"], d["h"], d["v_n"])
    with pytest.raises(AlignmentError, match=r"mean specific force is 32\.\d+ m/s\^2, not gravity's 9\.79\d*: check the IMU's units"):
        coarse_align(d["imu_t"], d["dth"], d["dv"] / 0.3048, fx)
