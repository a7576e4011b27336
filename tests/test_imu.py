"""IMU truth synthesis against JSBSim and against the SINS algorithm it inverts."""

import math

import numpy as np
import pytest
from flying import PAPER_IC, fly, wobble

from flightnav.flightmodel.aircraft import FT, NX, Aircraft, InitialConditions
from flightnav.flightmodel.imu import (
    ImuSynthesizer,
    jsbsim_gravitation_e,
    jsbsim_gravity_n,
    truth_from_raw,
)
from flightnav.nav import attitude as att
from flightnav.nav import earth
from flightnav.nav.sins import ReferenceSINS

ARCSEC = math.pi / 180 / 3600


@pytest.fixture(scope="module")
def wobbly():
    """Two minutes of maneuvering c172p flight, 200 Hz."""
    sink, loop = fly(120.0, wobble)
    truth, imu, pilot = sink.arrays()
    return truth, imu, pilot, sink


def test_frame_conversion_matches_jsbsim_matrix():
    ac = Aircraft("c172p", 200)
    ac.initialize(InitialConditions(0.5, -1.6, 1500.0, math.radians(200.0), 60.0, roll_rad=math.radians(20)))
    for _ in range(400):
        ac.set_controls(ac.trim_controls.__class__(0.3, 0.2, 0.1, 0.7))
        row = ac.step()
    tr = truth_from_raw(np.array([row]), np.array([0.0]))
    Tl2b = np.array(ac.fdm.get_propagate().get_Tl2b().tolist())  # NED -> FRD
    M = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])  # NED<->ENU and FRD<->RFU swap
    assert np.allclose(att.q_to_dcm(tr["q_nb"][0]), M @ Tl2b.T @ M, atol=1e-14)
    # JSBSim's local frame is geodetic: Tl2b^T Tec2b is the ECEF->NED matrix at the geodetic latitude
    Tec2l = Tl2b.T @ np.array(ac.fdm.get_propagate().get_Tec2b().tolist())
    C_ne = earth.C_en(row[0], row[1]).T  # ECEF -> ENU
    assert np.allclose(M @ Tec2l, C_ne, atol=1e-14)


def test_jsbsim_gravitation_reproduced():
    ac = Aircraft("c172p", 200)
    for lat_deg, alt in ((0.0, 300.0), (29.0, 1000.0), (60.0, 5000.0)):
        ac.initialize(InitialConditions(math.radians(lat_deg), math.radians(-95.0), alt, 0.0, 60.0), trim=False)
        lat, lon, h = ac.fdm["position/lat-geod-rad"], ac.fdm["position/long-gc-rad"], ac.fdm["position/geod-alt-ft"] * FT
        g = np.linalg.norm(jsbsim_gravitation_e(lat, lon, h))
        assert g == pytest.approx(ac.fdm["accelerations/gravity-ft_sec2"] * FT, rel=1e-10)
    # and the difference to normal gravity is the one docs/paper.md gives (29 N, 1000 m: +3.0e-5 up)
    dg = jsbsim_gravity_n(math.radians(29.0), 0.0, 1000.0) - earth.gravity_n(math.radians(29.0), 1000.0)
    assert -dg[2] == pytest.approx(3.0e-5, abs=0.2e-5)  # |g_J2| larger: more negative 'up' component
    assert abs(dg[1]) == pytest.approx(2.7e-5, abs=0.3e-5)


def test_error_free_sins_reproduces_truth(wobbly):
    truth, imu, _, _ = wobbly
    n = imu["dtheta_b"].shape[0]
    assert truth["time_s"].shape[0] == n + 1 and n % 2 == 0
    assert np.allclose(imu["time_s"], truth["time_s"][1:])
    s = ReferenceSINS(truth["lat_rad"][0], truth["lon_rad"][0], truth["h_m"][0], truth["v_n"][0], truth["q_nb"][0], 1 / 200)
    worst_h = worst_att = worst_v = 0.0
    dth, dv = imu["dtheta_b"], imu["dv_b"]
    for m in range(n // 2):
        pos, v, q = s.update(dth[2 * m], dth[2 * m + 1], dv[2 * m], dv[2 * m + 1])
        j = 2 * m + 2
        if m % 50 == 0 or m == n // 2 - 1:
            R_M, R_N = earth.radii(pos[0])
            dn = (pos[0] - truth["lat_rad"][j]) * (R_M + pos[2])
            de = (pos[1] - truth["lon_rad"][j]) * (R_N + pos[2]) * math.cos(pos[0])
            worst_h = max(worst_h, math.hypot(dn, de))
            worst_v = max(worst_v, float(np.linalg.norm(v - truth["v_n"][j])))
            worst_att = max(worst_att, float(att.attitude_error_rad(q, truth["q_nb"][j])))
    assert worst_h < 1e-3  # metres, after 2 minutes of maneuvering (measured ~1e-4)
    assert worst_v < 1e-6
    assert worst_att < 1e-3 * ARCSEC


def test_increments_agree_with_jsbsim_rates_and_forces(wobbly):
    truth, imu, _, _ = wobbly
    n = imu["dtheta_b"].shape[0]
    w_mid = 0.5 * (truth["omega_ib_b"][:-1] + truth["omega_ib_b"][1:])[:n]
    f_mid = 0.5 * (truth["f_b"][:-1] + truth["f_b"][1:])[:n]
    w_err = np.sqrt(np.mean((imu["dtheta_b"] * 200 - w_mid) ** 2, axis=0))
    f_err = np.sqrt(np.mean((imu["dv_b"] * 200 - f_mid) ** 2, axis=0))
    assert np.all(w_err < 1e-4)  # rad/s, against rates of ~0.1 rad/s (measured <= 4e-5)
    assert np.all(f_err < 2e-3)  # m/s^2 (measured <= 8e-4)
    # the mean of the residual is free of the J2-vs-normal gravity offset (3e-5 m/s^2)
    bias = np.mean(imu["dv_b"] * 200 - f_mid, axis=0)
    assert np.all(np.abs(bias) < 6e-6)


def test_streaming_is_block_independent(wobbly):
    truth, imu, _, _ = wobbly
    n = 2001
    src = {k: v[:n] for k, v in truth.items()}
    whole_t, whole_i = ImuSynthesizer(200).feed(src)
    for size in (1, 2, 7, 200):
        syn = ImuSynthesizer(200)
        got_t, got_i = [], []
        for i in range(0, n, size):
            t, m = syn.feed({k: v[i : i + size] for k, v in src.items()})
            if t is not None:
                got_t.append(t["time_s"])
            if m is not None:
                got_i.append(m["dtheta_b"])
        assert np.array_equal(np.concatenate(got_t), whole_t["time_s"])
        assert np.allclose(np.concatenate(got_i), whole_i["dtheta_b"], rtol=0, atol=1e-18)


def test_parked_aircraft_senses_gravity_and_earth_rate():
    ic = InitialConditions(math.radians(29.0), math.radians(-95.0), 0.0, math.radians(321.0), 0.0, on_ground=True)
    sink, loop = fly(90.0, ic=ic)
    assert loop.end[0] == "duration"
    truth, imu, _ = sink.arrays()
    late = imu["time_s"] > 30.0  # after the gear has settled
    ts = 1 / 200
    f = imu["dv_b"][late].mean(axis=0) / ts
    g = earth.gravity_magnitude(truth["lat_rad"][-1], truth["h_m"][-1])
    assert np.linalg.norm(f) == pytest.approx(g, rel=1e-3)  # plumb bob
    w = imu["dtheta_b"][late].mean(axis=0) / ts
    assert np.linalg.norm(w) == pytest.approx(earth.OMEGA_IE, rel=1e-2)
    # and the direction: the Earth rate resolved in the body is C_bn omega_ie_n
    C_bn = att.q_to_dcm(truth["q_nb"][-1]).T
    assert np.allclose(w, C_bn @ earth.omega_ie_n(truth["lat_rad"][-1]), atol=1e-2 * earth.OMEGA_IE)
    # the truth rates say the same
    assert np.linalg.norm(truth["omega_ib_b"][-1]) == pytest.approx(earth.OMEGA_IE, rel=1e-2)


def test_compiled_kernels_match_the_numpy_reference(wobbly):
    from flightnav.flightmodel.imu import invert_pairs, truth_from_raw_fast
    from flightnav.nav import kernels as K

    truth, imu, _, _ = wobbly
    n = 4001
    a_prev = np.array([1e-3, -2e-3, 5e-4])
    args = [truth[k][:n] for k in ("lat_rad", "lon_rad", "h_m", "v_n", "q_nb")]
    d1, v1, last1 = invert_pairs(*args, a_prev, 1 / 200)
    d2, v2 = np.empty_like(d1), np.empty_like(v1)
    last2 = K.invert_pairs(args[0], args[2], np.ascontiguousarray(args[3]), np.ascontiguousarray(args[4]), a_prev, 1 / 200, d2, v2)
    assert np.allclose(d1, d2, rtol=1e-12, atol=1e-17) and np.allclose(v1, v2, rtol=1e-12, atol=1e-16)
    assert np.allclose(last1, last2, rtol=1e-12)
    # the truth conversion, on rows with large attitudes too
    rng = np.random.default_rng(3)
    ac = Aircraft("c172p", 200)
    ac.initialize(PAPER_IC)
    raw = np.array([ac.step() for _ in range(500)])
    raw[:, 6:9] += rng.uniform(-1, 1, (500, 3)) * [3.0, 1.4, 3.0]
    a, b = truth_from_raw(raw, np.arange(500) / 200), truth_from_raw_fast(raw, np.arange(500) / 200)
    for k in a:
        assert np.allclose(a[k], b[k], rtol=1e-13, atol=1e-14), k
    # the compiled SINS against the reference SINS
    m = 300
    pos, vel, quat = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 4))
    K.sins_pairs(imu["dtheta_b"][: 2 * m], imu["dv_b"][: 2 * m], truth["lat_rad"][0], truth["lon_rad"][0], truth["h_m"][0],
                 truth["v_n"][0], truth["q_nb"][0], 1 / 200, np.empty(0), pos, vel, quat)
    s = ReferenceSINS(truth["lat_rad"][0], truth["lon_rad"][0], truth["h_m"][0], truth["v_n"][0], truth["q_nb"][0], 1 / 200)
    for i in range(m):
        p, v, q = s.update(*(imu["dtheta_b"][2 * i : 2 * i + 2]), *(imu["dv_b"][2 * i : 2 * i + 2]))
    assert np.allclose(pos[-1, :2], p[:2], rtol=0, atol=1e-13) and abs(pos[-1, 2] - p[2]) < 1e-9
    assert np.allclose(vel[-1], v, atol=1e-12) and np.allclose(quat[-1], q, atol=1e-14)


def test_fused_raw_path_equals_convert_then_feed():
    """The flight loop's ``feed_raw`` gives bit-identical truth and increments to ``feed``."""
    from flightnav.flightmodel.imu import truth_from_raw_fast

    ac = Aircraft("c172p", 200)
    ac.initialize(PAPER_IC)
    raw = []
    for k in range(603):
        ac.set_controls(ac.trim_controls._replace(roll=0.3 * math.sin(k / 40), pitch=0.1 * math.cos(k / 25)))
        raw.append(ac.step())
    raw = np.array(raw)
    t = np.arange(raw.shape[0]) / 200
    n_next = np.vstack([raw[1:, NX : NX + 3], raw[-1:, NX : NX + 3]])
    whole_t, whole_i = ImuSynthesizer(200).feed(truth_from_raw_fast(raw, t, n_next))
    for size in (1, 2, 3, 200, 603):
        syn = ImuSynthesizer(200)
        got_t, got_i = [], []
        for i in range(0, raw.shape[0], size):
            tr, m = syn.feed_raw(raw[i : i + size], t[i : i + size], n_next[i : i + size])
            if tr is not None:
                got_t.append(tr)
            if m is not None:
                got_i.append(m)
        for k in whole_t:
            assert np.array_equal(np.concatenate([g[k] for g in got_t]), whole_t[k]), (size, k)
        for k in whole_i:
            assert np.array_equal(np.concatenate([g[k] for g in got_i]), whole_i[k]), (size, k)
