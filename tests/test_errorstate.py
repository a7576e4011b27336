"""The 15-state error model (nav.errorstate) against the mechanization it linearizes.

``F`` is not compared with a printed equation (the paper's have typos, docs/paper.md) but with the
compiled SINS itself (``nav.kernels.sins_run``, the engine of every replay): the SINS is run
over one second of flight from a true state and from states perturbed in each of the 15
error directions (central differences), giving the mechanization's own transition matrix
``Phi_fd``. The model's transition over the same second is the product of ``expm(F T)`` over
the SINS updates, ``F`` evaluated along the trajectory. The two are compared block by block
in a basis where the position errors are metres (``R_M dlat``, ``R_N cos L dlon``), so each
block's entries share one unit. This is a check of ``F`` against the *mechanization*, not of
the code against a second hand-written copy of the same equations.

Then the discretization (series) against van Loan's method, and the sensor-state settings.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from flightnav.flightmodel.imu import invert_pairs
from flightnav.nav import attitude as att
from flightnav.nav import earth
from flightnav.nav import errorstate as E
from flightnav.nav import kernels as K
from flightnav.nav import sensors as S

TS = 0.005  # 200 Hz
DURATION = 1.0
# central-difference steps: phi rad, dv m/s, dlat/dlon rad, dh m, eps rad/s, nabla m/s^2
STEPS = np.array([1e-3] * 3 + [1.0] * 3 + [1e-4, 1e-4, 100.0] + [1e-5] * 3 + [1e-2] * 3)
NAV_BLOCKS = ("ATT", "VEL", "POS")


HEADING_321 = math.radians(321.0)


def trajectory(kind: str, lat0: float, duration=DURATION, ts=TS, speed=100.0, heading=HEADING_321):
    """Exact increments of an analytic flight state: straight, turning (3 deg/s coordinated)
    or climbing (10 m/s, accelerating), via flightmodel.imu.invert_pairs."""
    n = round(duration / ts)
    t = np.arange(n + 1) * ts
    zero = np.zeros_like(t)
    if kind == "straight":
        hd, vu, roll, pitch, sp = heading + zero, zero, zero, zero + 0.02, speed + zero
    elif kind == "turning":
        rate = math.radians(3.0)
        hd, vu, sp = heading + rate * t, zero, speed + zero
        roll, pitch = zero + math.atan(speed * rate / 9.8), zero + 0.03
    elif kind == "climbing":
        hd, vu, roll, sp = heading + zero, 10.0 + 2.0 * t, zero + 0.1, speed + 1.5 * t
        pitch = zero + math.atan(10.0 / speed) + 0.02
    else:
        raise ValueError(kind)
    v = np.stack([sp * np.sin(hd), sp * np.cos(hd), vu], axis=-1)

    def cumtrapz(y):
        return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * ts)])

    R_M, R_N = (float(r) for r in earth.radii(lat0))
    h = 1000.0 + cumtrapz(v[:, 2])
    lat = lat0 + cumtrapz(v[:, 1] / (R_M + h))
    lon = math.radians(-95.0) + cumtrapz(v[:, 0] / ((R_N + h) * np.cos(lat)))
    q = att.euler_to_q(np.stack([roll, pitch, hd], axis=-1))
    a_prev = (v[2] - v[0]) / (2 * ts)
    dth, dv, _ = invert_pairs(lat, lon, h, v, q, a_prev, ts)
    return {"lat": lat, "lon": lon, "h": h, "v": v, "q": q, "dth": dth, "dv": dv, "a_prev": a_prev}


def sins(tr, dx):
    """Run the compiled SINS (free vertical channel) from the true start plus error ``dx`` (15,)."""
    pos0 = np.array([tr["lat"][0], tr["lon"][0], tr["h"][0]])
    p, v, q = E.apply_nav_error(pos0, tr["v"][0], tr["q"][0], dx[:9])
    state = np.zeros(K.N_STATE)
    state[0:3], state[K.S_V], state[K.S_Q], state[K.S_A] = p, v, q, tr["a_prev"]
    dth = tr["dth"] + dx[E.GYRO] * TS  # measured - true = +eps
    dv = tr["dv"] + dx[E.ACC] * TS
    m = dth.shape[0] // 2
    pos, vel, quat, f_n = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 4)), np.empty((m, 3))
    K.sins_run(state, np.ascontiguousarray(dth), np.ascontiguousarray(dv), TS, K.TWO_SAMPLE, K.V_FREE, 0.0, 0.0, 0.0,
               np.empty(0), np.empty(0), pos, vel, quat, f_n)
    return pos, vel, quat, f_n


def phi_fd(tr):
    """The mechanization's transition matrix over the record by central differences."""
    pos, vel, quat, _ = sins(tr, np.zeros(15))
    Phi = np.eye(15)
    for j in range(15):
        cols = []
        for sgn in (1.0, -1.0):
            dx = np.zeros(15)
            dx[j] = sgn * STEPS[j]
            p2, v2, q2, _ = sins(tr, dx)
            cols.append(E.nav_error_state(p2[-1], v2[-1], q2[-1], pos[-1], vel[-1], quat[-1]))
        Phi[:9, j] = (cols[0] - cols[1]) / (2.0 * STEPS[j])  # sensor rows: constant in the run
    return Phi


def phi_model(tr, F_fn=E.F):
    """Product of expm(F T) over the SINS updates, F at each update's middle."""
    pos, vel, quat, f_n = sins(tr, np.zeros(15))
    p_all = np.vstack([[tr["lat"][0], tr["lon"][0], tr["h"][0]], pos])
    v_all = np.vstack([tr["v"][0], vel])
    C_all = att.q_to_dcm(np.vstack([tr["q"][0], quat]))
    Phi = np.eye(15)
    for i in range(pos.shape[0]):
        pm, vm, Cm = 0.5 * (p_all[i] + p_all[i + 1]), 0.5 * (v_all[i] + v_all[i + 1]), 0.5 * (C_all[i] + C_all[i + 1])
        Phi = expm(F_fn(pm[0], pm[2], vm, f_n[i], Cm) * 2 * TS) @ Phi
    return Phi


def metric(tr, Phi):
    """Similarity transform to metres of position error (every block in one unit)."""
    lat, h = tr["lat"][0], tr["h"][0]
    R_M, R_N = (float(r) for r in earth.radii(lat))
    d = np.ones(15)
    d[E.DLAT], d[E.DLON] = R_M + h, (R_N + h) * math.cos(lat)
    return d[:, None] * Phi / d[None, :]


STRUCTURE = E.F(0.5, 100.0, np.ones(3), np.ones(3), np.ones((3, 3)), 300.0, 300.0) != 0.0  # nonzero entries


def block_errors(Pfd, Pm):
    """{(row, col): relative error of Phi - I} for the ATT/VEL/POS rows; col blocks flagged by F."""
    out = {}
    eye = np.eye(15)
    for a in NAV_BLOCKS:
        for b, sb in E.BLOCKS.items():
            sa = E.BLOCKS[a]
            ref = (Pm - eye)[sa, sb]
            out[(a, b)] = (float(np.linalg.norm((Pfd - Pm)[sa, sb]) / np.linalg.norm(ref)), bool(STRUCTURE[sa, sb].any()))
    return out


CASES = [(lat, kind) for lat in (29.0, 60.0) for kind in ("straight", "turning", "climbing")]
_trajectories: dict = {}


def traj(lat, kind):
    if (lat, kind) not in _trajectories:
        tr = trajectory(kind, math.radians(lat))
        _trajectories[(lat, kind)] = (tr, metric(tr, phi_fd(tr)))
    return _trajectories[(lat, kind)]


@pytest.mark.parametrize("lat,kind", CASES)
def test_F_matches_finite_differences_of_the_mechanization(lat, kind):
    """Every nonzero block of F: relative error under 1e-4 (measured at most 5e-6); the blocks
    where F is zero (their transition is second order: the chains through other blocks) agree
    to 1e-2 relative to that second-order content (measured 2e-4), so no first-order term is
    missing either."""
    tr, Pfd = traj(lat, kind)
    Pm = metric(tr, phi_model(tr))
    errs = block_errors(Pfd, Pm)
    worst_nonzero = max(e for e, nz in errs.values() if nz)
    worst_zero = max(e for e, nz in errs.values() if not nz)
    assert worst_nonzero < 1e-4, {k: f"{e:.1e}" for k, (e, nz) in errs.items() if nz}
    assert worst_zero < 1e-2, {k: f"{e:.1e}" for k, (e, nz) in errs.items() if not nz}


def _psins_F(lat, h, v, f_n, C, *a, **k):
    """F without the latitude derivatives of the radii (the PSINS ``etm`` simplification)."""
    F = E.F(lat, h, v, f_n, C, *a, **k)
    s, c = math.sin(lat), math.cos(lat)
    w = 1.0 - earth.E2 * s * s
    R_M, R_N = (float(r) for r in earth.radii(lat))
    dR_N, dR_M = R_N * earth.E2 * s * c / w, 3.0 * R_M * earth.E2 * s * c / w
    Rm, Rn = R_M + h, R_N + h
    vE, vN = v[0], v[1]
    d_en = np.array([vN * dR_M / Rm**2, -vE * dR_N / Rn**2, -vE * math.tan(lat) * dR_N / Rn**2])
    F[E.ATT, E.DLAT] -= d_en
    F[E.VEL, E.DLAT] -= np.cross(v, d_en)
    F[E.DLAT, E.DLAT] -= -vN * dR_M / Rm**2
    F[E.DLON, E.DLAT] -= -vE / (Rn * c) * dR_N / Rn
    return F


def _typo_F(lat, h, v, f_n, C, *a, **k):
    """F with the paper's printed typo: dv_E instead of dv_N in the phi_E row."""
    F = E.F(lat, h, v, f_n, C, *a, **k)
    F[E.ATT.start, E.VEL] = F[E.ATT.start, E.VEL][[1, 0, 2]]
    return F


@pytest.mark.parametrize("wrong", [_psins_F, _typo_F], ids=["no-radius-derivatives", "paper-typo"])
def test_the_finite_difference_check_rejects_plausible_wrong_models(wrong):
    """The same check fails for the PSINS-style simplification (no dR/dL terms) and for the
    paper's typo, at 29 N straight flight: the test can fail."""
    tr, Pfd = traj(29.0, "straight")
    errs = block_errors(Pfd, metric(tr, phi_model(tr, wrong)))
    assert max(e for e, nz in errs.values() if nz) > 1e-3


# -- discretization -----------------------------------------------------------------------------

PAPER_IMU = S.load_imu_spec("paper")


def flight_state(i):
    C = att.euler_to_dcm(np.array([[0.0, 0.02, 5.6], [0.5, 0.05, 2.0], [-0.3, 0.15, 1.0]][i]))
    v = np.array([[-63.0, 78.0, 0.0], [-60.0, 80.0, 5.0], [30.0, -90.0, 12.0]][i])
    f = C @ np.array([[0.0, 0.1, 9.79], [0.0, 0.3, 11.3], [0.0, 1.5, 10.1]][i])
    lat = math.radians([29.0, 45.0, 60.0][i])
    return lat, 1000.0, v, f, C


def normalized_errors(Phi, Qd, Phi_ref, Qd_ref, lat, h):
    """(worst relative error per block of Phi - I, in metres of position; worst |dQd_ij| / sqrt(Qd_ii Qd_jj))."""
    R_M, R_N = (float(r) for r in earth.radii(lat))
    d = np.ones(15)
    d[E.DLAT], d[E.DLON] = R_M + h, (R_N + h) * math.cos(lat)
    P, Pr = d[:, None] * Phi / d[None, :], d[:, None] * Phi_ref / d[None, :]
    worst = 0.0
    for sa in E.BLOCKS.values():
        for sb in E.BLOCKS.values():
            ref = (Pr - np.eye(15))[sa, sb]
            if np.any(ref):
                worst = max(worst, float(np.linalg.norm((P - Pr)[sa, sb]) / np.linalg.norm(ref)))
    s = np.sqrt(np.diag(Qd_ref))
    return worst, float(np.max(np.abs(Qd - Qd_ref) / np.outer(s, s)))


@pytest.mark.parametrize("sensor_model", E.SENSOR_MODELS)
@pytest.mark.parametrize("i", range(3))
@pytest.mark.parametrize("dt", [0.1, 1.0])
def test_discretization_matches_van_loan(sensor_model, i, dt):
    """Default series (order 5) against expm/van Loan at propagation intervals of 0.1 and 1 s:
    Phi to 1e-8 relative per block, Qd to 2e-3 relative to sqrt(Qd_ii Qd_jj) (measured 1e-9 and
    5e-4 at 1 s). The textbook second-order Qd misses the dominant position noise of the paper
    IMU and fails the same check."""
    sm = E.sensor_state_model(PAPER_IMU, sensor_model)
    lat, h, v, f, C = flight_state(i)
    F = E.F(lat, h, v, f, C, sm.gyro_tau_s, sm.acc_tau_s)
    Q = E.GQG(C, sm.qc)
    GQG = E.G(C) @ sm.Qc @ E.G(C).T
    assert np.allclose(Q, GQG, rtol=1e-12, atol=1e-12 * np.abs(GQG).max())
    Phi_vl, Qd_vl = E.discretize_van_loan(F, Q, dt)
    phi_err, qd_err = normalized_errors(*E.discretize(F, Q, dt), Phi_vl, Qd_vl, lat, h)
    assert phi_err < 1e-8 and qd_err < 2e-3, (phi_err, qd_err)
    _, qd_err2 = normalized_errors(*E.discretize(F, Q, dt, order=2), Phi_vl, Qd_vl, lat, h)
    assert qd_err2 > 0.1


# -- sensor states, P0, measurement -------------------------------------------------------------


def test_state_layout_is_named_and_complete():
    idx = np.concatenate([np.arange(15)[sl] for sl in E.BLOCKS.values()])
    assert np.array_equal(idx, np.arange(E.N_STATES)) and E.N_STATES == 15
    assert (E.DLAT, E.DLON, E.DH) == tuple(range(15)[E.POS])
    assert len(E.STATE_NAMES) == len(E.STATE_UNITS) == 15


def test_sensor_state_settings():
    """markov: stationary variance = b^2 + sigma_b^2 + sigma_m^2, driving noise 2 sigma_m^2/tau,
    tau_eff = tau var0/sigma_m^2; random-constant: tau = inf, same noise; no Markov part:
    random constant without noise in both."""
    p = PAPER_IMU
    mk = E.sensor_state_model(p, "markov")
    rc = E.sensor_state_model(p, "random-constant")
    var_g = p.gyro_bias_rad_s**2 + p.gyro_markov_sigma_rad_s**2
    np.testing.assert_allclose(mk.gyro_var0, var_g)
    np.testing.assert_allclose(mk.gyro_tau_s, 300.0 * 2.0)  # paper: bias = Markov sigma
    np.testing.assert_allclose(mk.acc_tau_s, 1000.0 * 2.0)
    np.testing.assert_allclose(mk.qc[E.W_GYRO_DRIVE], 2 * p.gyro_markov_sigma_rad_s**2 / 300.0)
    np.testing.assert_allclose(rc.qc, mk.qc)
    assert np.all(np.isinf(rc.gyro_tau_s)) and np.all(np.isinf(rc.acc_tau_s))
    np.testing.assert_allclose(mk.qc[E.W_GYRO], p.gyro_arw_rad_sqrt_s**2)
    np.testing.assert_allclose(mk.qc[E.W_ACC], p.acc_vrw_m_s_sqrt_s**2)
    # the markov state's variance stays at var0 when unobserved (Phi P Phi' + Qd over 5 h)
    F = E.F(0.5, 0.0, np.zeros(3), np.array([0, 0, 9.8]), np.eye(3), mk.gyro_tau_s, mk.acc_tau_s)
    Phi, Qd = E.discretize(F, E.GQG(np.eye(3), mk.qc), 1.0)
    Phi_s, Qd_s = Phi[9:, 9:], Qd[9:, 9:]  # the sensor block is decoupled from the rest
    P = np.diag(np.r_[mk.gyro_var0, mk.acc_var0])
    for _ in range(18000):
        P = Phi_s @ P @ Phi_s.T + Qd_s
    np.testing.assert_allclose(np.diag(P), np.r_[mk.gyro_var0, mk.acc_var0], rtol=1e-6)
    const = S.ImuSpec(gyro_bias_sigma_rad_s=1e-6, acc_bias_m_s2=1e-3)
    for model in E.SENSOR_MODELS:
        sm = E.sensor_state_model(const, model)
        assert np.all(np.isinf(sm.gyro_tau_s)) and not np.any(sm.qc[6:])
        np.testing.assert_allclose(sm.acc_var0, 1e-6)
    with pytest.raises(ValueError):
        E.sensor_state_model(p, "gauss-markov")


def test_P0_from_the_specs():
    init = S.load_initial_spec("default")
    lat, h = math.radians(29.0), 1000.0
    q = att.euler_to_q(np.array([0.1, 0.05, math.radians(321.0)]))
    P = E.P0(init, PAPER_IMU, lat, h, q)
    R_M, R_N = (float(r) for r in earth.radii(lat))
    assert P[E.DLAT, E.DLAT] * (R_M + h) ** 2 == pytest.approx(3.0**2)
    assert P[E.DLON, E.DLON] * ((R_N + h) * math.cos(lat)) ** 2 == pytest.approx(3.0**2)
    assert P[E.DH, E.DH] == pytest.approx(25.0)
    np.testing.assert_allclose(np.diag(P)[E.VEL], 0.01)
    np.testing.assert_allclose(P[E.ATT, E.ATT], init.covariances(q)[0])
    np.testing.assert_allclose(np.diag(P)[E.ACC], PAPER_IMU.acc_bias_m_s2**2 + PAPER_IMU.acc_markov_sigma_m_s2**2)
    assert np.all(np.linalg.eigvalsh(P / np.sqrt(np.outer(np.diag(P), np.diag(P)))) > 0)
    # a spec without errors still gives a positive-definite P0 (floors), unless asked not to
    P = E.P0(S.load_initial_spec("none"), S.ImuSpec(), lat, h, q)
    assert np.all(np.diag(P) > 0)
    assert not np.any(E.P0(S.load_initial_spec("none"), S.ImuSpec(), lat, h, q, floor={})[E.VEL, E.VEL])


def test_measurement_matrix_maps_errors_to_metres():
    lat, h = math.radians(60.0), 500.0
    dx = np.zeros(15)
    dx[E.POS] = [2e-6, -3e-6, 4.0]
    dx[E.VEL] = [0.1, -0.2, 0.3]
    z = E.measurement_matrix(lat, h) @ dx
    R_M, R_N = (float(r) for r in earth.radii(lat))
    np.testing.assert_allclose(z, [-3e-6 * (R_N + h) * math.cos(lat), 2e-6 * (R_M + h), 4.0, 0.1, -0.2, 0.3])


def test_nav_error_state_round_trip():
    pos, v, q = np.array([0.5, -1.6, 800.0]), np.array([10.0, -50.0, 2.0]), att.euler_to_q(np.array([0.2, 0.1, 3.0]))
    dx = np.array([1e-4, -2e-4, 3e-4, 0.1, 0.2, -0.3, 1e-6, -2e-6, 5.0])
    p2, v2, q2 = E.apply_nav_error(pos, v, q, dx)
    np.testing.assert_allclose(E.nav_error_state(p2, v2, q2, pos, v, q), dx, rtol=1e-9, atol=1e-15)
    # sign: C_n'b = (I - [phi x]) C_nb
    Cc, Ct = att.q_to_dcm(q2), att.q_to_dcm(q)
    phi = dx[:3]
    skew = np.array([[0, -phi[2], phi[1]], [phi[2], 0, -phi[0]], [-phi[1], phi[0], 0]])
    np.testing.assert_allclose(Cc, (np.eye(3) - skew) @ Ct, atol=1e-7)
