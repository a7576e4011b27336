"""The compiled Kalman filter against filterpy, its reference (issue 12, part 3).

``nav.kalman.predict_inplace`` / ``update_inplace`` and the compiled block loop of
``nav.integration.SinsBdii`` (``engine="compiled"``, the default) compute filterpy's equations
(``KalmanFilter.predict``, and ``update`` in Joseph form) with the products in another order;
``engine="filterpy"`` runs filterpy itself. These tests hold the two to 1e-9 relative on the
state ``x`` and the covariance ``P`` over whole flights: ``P`` entry by entry relative to
``sqrt(P_ii P_jj)`` (its scale: the diagonal relative, the off-diagonal relative to the
correlation's unit) and ``x`` relative to the largest magnitude of that state over the flight.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter
from test_integration import DEFAULT_INIT, PAPER_GNSS, PAPER_IMU, synthetic_flight

from flightnav.nav import errorstate as E
from flightnav.nav import kalman as KL
from flightnav.nav import sensors as S
from flightnav.nav.integration import SinsBdii, SinsBdiiOutput

TOL = 1e-9


def p_rel(Pa, Pb) -> float:
    """max |Pa - Pb| / sqrt(Pb_ii Pb_jj) over every entry (and every epoch of a stack)."""
    d = np.sqrt(np.einsum("...ii->...i", Pb))
    return float(np.max(np.abs(Pa - Pb) / (d[..., :, None] * d[..., None, :])))


def x_rel(xa, xb) -> float:
    """max over states of max_t |xa - xb| / max_t |xb| (a state that stays zero: absolute)."""
    scale = np.max(np.abs(xb), axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    return float(np.max(np.abs(xa - xb) / scale))


# -- the two Kalman steps, against filterpy's own -----------------------------------------------


def _random_case(rng, n=15):
    A = rng.normal(size=(n, n))
    P0 = A @ A.T + n * np.eye(n)
    return 0.5 * (P0 + P0.T)


@pytest.mark.parametrize("dense_h", [False, True])
def test_compiled_steps_match_filterpy_step_by_step(dense_h):
    """300 predicts and updates from one start: x and P after each step within 1e-9 of filterpy's
    KalmanFilter (with the adapter's symmetrization), for the filter's own sparse H (one
    non-zero per row, metre-per-radian scale factors) and a dense H (the general path)."""
    rng = np.random.default_rng(12)
    n, m = 15, 6
    P0 = _random_case(rng)
    fast = KL.ErrorStateKF(P0, m, None, engine="compiled")
    ref = KalmanFilter(dim_x=n, dim_z=m)
    ref.x, ref.P = np.zeros((n, 1)), fast.P.copy()
    H = E.measurement_matrix(0.5, 1000.0) if not dense_h else rng.normal(size=(m, n))
    worst_x = worst_p = 0.0
    for _ in range(300):
        F = np.eye(n) + 0.01 * rng.normal(size=(n, n)) * (rng.random((n, n)) < 0.3)
        B = rng.normal(size=(n, n)) * 1e-3
        Qd = B @ B.T
        fast.predict(F, Qd)
        ref.predict(F=F, Q=Qd)
        KL._symmetrize(ref.P)
        z = rng.normal(size=m) * np.r_[10.0, 10.0, 10.0, 0.1, 0.1, 0.1]
        R = np.diag(rng.uniform(0.5, 2.0, m) * np.r_[100.0, 100.0, 200.0, 0.01, 0.01, 0.02])
        res = fast.update(z, H, R)
        ref.update(z.reshape(m, 1), R=R, H=H)
        KL._symmetrize(ref.P)
        assert res.accepted
        np.testing.assert_allclose(res.innovation, ref.y[:, 0], rtol=1e-9, atol=1e-12 * np.max(np.abs(ref.y)))
        assert p_rel(res.innovation_cov, ref.S) < TOL
        worst_x = max(worst_x, float(np.max(np.abs(fast.x - ref.x[:, 0])) / np.max(np.abs(ref.x))))
        worst_p = max(worst_p, p_rel(fast.P, ref.P))
        assert np.array_equal(fast.P, fast.P.T)
    assert worst_x < TOL and worst_p < TOL, (worst_x, worst_p)


def test_compiled_update_gate_rejects_and_keeps_the_prior():
    """An outlier (NIS above the chi-square gate) and a NaN measurement are refused: x and P stay
    bit for bit, the counters say so, and the NIS is filterpy's."""
    rng = np.random.default_rng(3)
    P0 = _random_case(rng)
    for engine in ("compiled", "filterpy"):
        kf = KL.ErrorStateKF(P0, 6, KL.GATE_PROBABILITY, engine=engine)
        H = E.measurement_matrix(0.5, 1000.0)
        R = np.diag([100.0, 100.0, 200.0, 0.01, 0.01, 0.02])
        x0, P_before = kf.x, kf.P.copy()
        out = kf.update(np.full(6, 1e4), H, R)
        assert not out.accepted and out.nis > out.threshold
        bad = kf.update(np.r_[np.nan, np.zeros(5)], H, R)
        assert not bad.accepted
        assert np.array_equal(kf.x, x0) and np.array_equal(kf.P, P_before)
        assert (kf.n_rejected, kf.n_updates) == (2, 0)
    S_ = H @ P0 @ H.T + R
    y = np.full(6, 1e4)
    assert out.nis == pytest.approx(float(y @ np.linalg.solve(S_, y)), rel=1e-12)


def test_chi2_quantile_is_scipy_stats():
    from scipy.stats import chi2

    for m in range(1, 7):
        assert KL.chi2_quantile(0.9999, m) == chi2.ppf(0.9999, m)


# -- whole flights -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def flight():
    """20 minutes of the analytic maneuvering flight at 100 Hz (turns, climbs, speed changes)."""
    return synthetic_flight(1200.0, 0.01)


def _inputs(fl, seed=7):
    ts = fl["ts"]
    dth, dv, _ = S.ImuErrors(PAPER_IMU, ts, S.sensor_seed(seed, "imu")).apply(fl["dth"], fl["dv"])
    fixes = S.GnssReceiver(PAPER_GNSS, S.sensor_seed(seed, "gnss"), outages=[(400.0, 520.0)]).process(
        fl["t"], fl["lat"], fl["lon"], fl["h"], fl["v"])
    ok = np.flatnonzero(fixes.valid)
    fixes.lat[ok[700]] += 0.01  # an outlier (~60 km): the gate refuses it
    fixes.v_n[ok[800:810]] = np.nan  # fixes without velocity: the position rows only
    ini = S.draw_initial_errors(DEFAULT_INIT, S.sensor_seed(seed, "initial")).apply(
        fl["lat"][0], fl["lon"][0], fl["h"][0], fl["v"][0], fl["q"][0])
    return dth, dv, fixes, ini


def take(f):
    """(x, P) of a filter now (copies)."""
    return f.x.copy(), f.P


def _run(fl, engine, block, per_block=None, **kw):
    dth, dv, fixes, ini = _inputs(fl)
    f = SinsBdii(ini.lat, ini.lon, ini.h, ini.v_n, ini.q_nb, fl["ts"], PAPER_IMU, DEFAULT_INIT, t0=float(fl["t"][0]),
                 engine=engine, **kw)
    outs, seen = [], []
    n = dth.shape[0]
    for i0 in range(0, n, block):
        i1 = min(n, i0 + block)
        sel = (fixes.t <= fl["t"][i1] + 1e-9) & ((fixes.t > fl["t"][i0] + 1e-9) if i0 else True)
        outs.append(f.run(dth[i0:i1], dv[i0:i1], fixes.select(sel)))
        if per_block is not None:
            seen.append(per_block(f))
    return f, SinsBdiiOutput.concatenate(outs), seen


def test_open_loop_x_and_P_agree_with_filterpy_at_every_epoch(flight):
    """Open loop (the SINS runs free, so both engines see the same trajectory): x and P after
    every 1-s block, i.e. at every epoch, within 1e-9 of filterpy's over the 20 minutes (fixes,
    a 2-minute outage, an outlier refused by the gate, fixes without velocity)."""
    fa, oa, sa = _run(flight, "compiled", 100, take, feedback=False)
    fb, ob, sb = _run(flight, "filterpy", 100, take, feedback=False)
    xa, xb = np.array([s[0] for s in sa]), np.array([s[0] for s in sb])
    Pa, Pb = np.array([s[1] for s in sa]), np.array([s[1] for s in sb])
    assert len(sa) == 1200 and np.max(np.abs(xb[:, E.POS])) > 0  # the state is not trivially zero
    assert x_rel(xa, xb) < TOL
    assert p_rel(Pa, Pb) < TOL
    assert (fa.n_updates, fa.n_rejected, fa.n_fixes, fa.n_epochs) == (fb.n_updates, fb.n_rejected, fb.n_fixes, fb.n_epochs)
    assert fa.n_rejected >= 1 and fa.n_epochs >= 1200
    np.testing.assert_array_equal(oa.epochs.accepted, ob.epochs.accepted)
    np.testing.assert_array_equal(oa.epochs.pair, ob.epochs.pair)


def test_closed_loop_agrees_with_filterpy_over_a_flight(flight):
    """Closed loop (the default), odd blocks (an increment held over between blocks), covariance
    kept: P at every epoch within 1e-9, the fed-back estimates (sensor errors: compensation +
    x) within 1e-9 of their scale, the same fixes used and refused, and the corrected solution
    within 1e-9 of the filter's own sigma."""
    fa, oa, _ = _run(flight, "compiled", 4097, keep_covariance=True)
    fb, ob, _ = _run(flight, "filterpy", 4097, keep_covariance=True)
    ea, eb = oa.epochs, ob.epochs
    np.testing.assert_array_equal(ea.pair, eb.pair)
    np.testing.assert_array_equal(ea.accepted, eb.accepted)
    np.testing.assert_array_equal(ea.fix, eb.fix)
    assert p_rel(ea.P, eb.P) < TOL
    assert x_rel(np.c_[ea.gyro_b, ea.acc_b], np.c_[eb.gyro_b, eb.acc_b]) < TOL
    d = E.nav_error_state(ea.pos, ea.v_n, ea.q_nb, eb.pos, eb.v_n, eb.q_nb)
    assert np.max(np.abs(d) / eb.sigma[:, :9]) < TOL
    assert (fa.n_updates, fa.n_rejected, fa.n_stale) == (fb.n_updates, fb.n_rejected, fb.n_stale)
    assert fa.n_rejected >= 1
    np.testing.assert_array_equal(oa.pairs.pair, ob.pairs.pair)


def test_compiled_path_is_block_independent(flight):
    """The compiled loop gives the same numbers bit for bit whether the flight comes in one block
    or in odd pieces (the replay streams 2^18-row blocks, the live flight a few rows at a time)."""
    _, one, _ = _run(flight, "compiled", 1 << 30)
    _, many, _ = _run(flight, "compiled", 333)
    for name in ("pair", "pos", "v_n", "q_nb", "sigma", "nis", "gyro_b", "acc_b"):
        np.testing.assert_array_equal(getattr(one.epochs, name), getattr(many.epochs, name), err_msg=name)
    np.testing.assert_array_equal(one.pairs.pos, many.pairs.pos)


@pytest.mark.slow
def test_paper_flight_five_hours_agrees_with_filterpy(tmp_path):
    """The 5-hour paper flight (JSBSim, 200 Hz, 18,000 fixes), the replay's sensors: open loop x
    and P at every epoch and closed loop P at every epoch within 1e-9 of filterpy's."""
    import subprocess
    import sys
    from pathlib import Path

    from flightnav.app.flightfile import open_flight

    root = Path(__file__).resolve().parents[1]
    path = tmp_path / "paper.h5"
    p = subprocess.run([sys.executable, "-m", "flightnav.app.cli", "run", "paper", "-o", str(path), "--quiet"], cwd=root,
                       capture_output=True, text=True, check=False)
    assert p.returncode == 0, p.stderr
    with open_flight(path) as f:
        keys = (("t", "time_s"), ("lat", "lat_rad"), ("lon", "lon_rad"), ("h", "h_m"), ("v", "v_n"), ("q", "q_nb"))
        fl = {k: f.read(f"truth/{src}") for k, src in keys}
        fl["dth"], fl["dv"] = f.read("imu/dtheta_b"), f.read("imu/dv_b")
        fl["ts"] = 1.0 / float(f.attrs["imu_rate_hz"])
    _, _, sa = _run(fl, "compiled", 200, take, feedback=False)
    _, _, sb = _run(fl, "filterpy", 200, take, feedback=False)
    xa, xb = np.array([s[0] for s in sa]), np.array([s[0] for s in sb])
    open_x, open_p = x_rel(xa, xb), p_rel(np.array([s[1] for s in sa]), np.array([s[1] for s in sb]))
    fa, oa, _ = _run(fl, "compiled", 1 << 18, keep_covariance=True)
    fb, ob, _ = _run(fl, "filterpy", 1 << 18, keep_covariance=True)
    closed_p = p_rel(oa.epochs.P, ob.epochs.P)
    print(f"5 h: open loop x {open_x:.1e}, P {open_p:.1e}; closed loop P {closed_p:.1e} (relative)")
    assert len(sa) == 18000 and open_x < TOL and open_p < TOL and closed_p < TOL
    np.testing.assert_array_equal(oa.epochs.accepted, ob.epochs.accepted)
    assert (fa.n_updates, fa.n_rejected) == (fb.n_updates, fb.n_rejected)
    assert fa.n_updates >= 17800  # 18,000 fixes less the 2-minute outage and the refused ones


def test_baro_vertical_channel_agrees_with_filterpy(flight):
    """vertical='baro' (the SINS's baro loop reads a reference height at every pair, the loop
    terms in F), odd blocks (an increment and its height held over between blocks): the compiled
    loop's P at every epoch and its fed-back estimates within 1e-9 of filterpy's."""
    dth, dv, fixes, ini = _inputs(flight)
    baro = S.BaroAltimeter(S.load_baro_spec("default"), 9).process(flight["t"], flight["h"])
    k = np.searchsorted(baro.t, flight["t"][1:], side="right") - 1
    h_ref = baro.h[np.maximum(k, 0)]
    out = {}
    for engine in ("compiled", "filterpy"):
        f = SinsBdii(ini.lat, ini.lon, ini.h, ini.v_n, ini.q_nb, flight["ts"], PAPER_IMU, DEFAULT_INIT,
                     t0=float(flight["t"][0]), engine=engine, vertical="baro", keep_covariance=True)
        outs, n, block = [], dth.shape[0], 4097
        for i0 in range(0, n, block):
            i1 = min(n, i0 + block)
            sel = (fixes.t <= flight["t"][i1] + 1e-9) & ((fixes.t > flight["t"][i0] + 1e-9) if i0 else True)
            outs.append(f.run(dth[i0:i1], dv[i0:i1], fixes.select(sel), h_ref=h_ref[i0:i1]))
        out[engine] = SinsBdiiOutput.concatenate(outs).epochs
    ea, eb = out["compiled"], out["filterpy"]
    np.testing.assert_array_equal(ea.accepted, eb.accepted)
    assert len(ea) >= 1200 and p_rel(ea.P, eb.P) < TOL
    assert x_rel(np.c_[ea.gyro_b, ea.acc_b], np.c_[eb.gyro_b, eb.acc_b]) < TOL
    d = E.nav_error_state(ea.pos, ea.v_n, ea.q_nb, eb.pos, eb.v_n, eb.q_nb)
    assert np.max(np.abs(d) / eb.sigma[:, :9]) < TOL


# -- the compiled loop's cheaper forms of the same products --------------------------------------


def _filter_F_Q(rng):
    """A random navigation state's F and G Qc G' (nav.errorstate), with sensor states of finite
    and infinite correlation times (zeros on F's diagonal)."""
    from scipy.spatial.transform import Rotation

    C = np.ascontiguousarray(Rotation.from_euler("zyx", rng.normal(size=3)).as_matrix())
    tau_g = np.where(rng.random(3) < 0.7, rng.uniform(100, 3000, 3), np.inf)
    tau_a = np.where(rng.random(3) < 0.7, rng.uniform(100, 3000, 3), np.inf)
    F = E.F(rng.uniform(-1.3, 1.3), rng.uniform(0, 1e4), rng.normal(size=3) * 150, rng.normal(size=3) + [0, 0, 9.8], C,
            tau_g, tau_a, baro_gains=None if rng.random() < 0.5 else (0.03, 3e-4, 1e-6))
    return F, E.GQG(C, rng.uniform(size=12) * 1e-8)


def test_sparse_products_are_the_matrix_products():
    """nav.kernels.sparse_rows / sparse_mat_mul_into (F's non-zeros found once, for the series'
    products): numpy's matmul to rounding, and nav.kernels.mat_mul (the previous form) bit for
    bit; the form that skips the zeros of a B with diagonal rows past F's diagonal tail too."""
    from flightnav.nav import kernels as K

    rng = np.random.default_rng(14)
    n = E.N_STATES
    ptr, idx, val = np.empty(n + 1, np.int64), np.empty(n * n, np.int64), np.empty(n * n)
    for _ in range(20):
        F, _ = _filter_F_Q(rng)
        K.sparse_rows(F, ptr, idx, val)
        assert ptr[-1] == np.count_nonzero(F)
        s = K.diagonal_tail(ptr, idx)
        assert s == E.GYRO.start  # the sensor rows x' = -x / tau
        B = rng.normal(size=(n, n))
        C = np.empty((n, n))
        K.sparse_mat_mul_into(ptr, idx, val, 0.25, B, C)
        np.testing.assert_allclose(C, (0.25 * F) @ B, rtol=1e-13, atol=1e-15 * np.abs(F).max() * np.abs(B).max())
        np.testing.assert_array_equal(C, K.mat_mul(F * 0.25, B))
        Bd = B.copy()
        Bd[s:, :] = np.diag(np.diag(B))[s:, :]  # rows s.. zero off the diagonal, as the series' terms
        Cd, acc = np.empty((n, n)), np.ones((n, n))
        K.sparse_mat_mul_diag_into(ptr, idx, val, 0.25, Bd, Cd, s, acc)
        np.testing.assert_array_equal(Cd, K.mat_mul(F * 0.25, Bd))
        np.testing.assert_array_equal(acc, 1.0 + Cd)


def test_discretization_and_predict_of_the_block_loop_match_their_references():
    """The block loop's discretization (nav.errorstate._series_into, with its work arrays) and
    prediction (nav.kalman.predict_sparse): the series of nav.errorstate.discretize in numpy to
    rounding; filterpy's predict to 1e-12 of P's scale; predict_inplace bit for bit."""
    rng = np.random.default_rng(15)
    n = E.N_STATES
    w = E._series_work(n)
    pw = KL.predict_work(n)
    for _ in range(20):
        F, Q = _filter_F_Q(rng)
        Phi, Qd = np.empty((n, n)), np.empty((n, n))
        E._series_into(F, Q, 1.0, E.DISCRETIZATION_ORDER, Phi, Qd, *w)
        Phi_x, Qd_x, term, L = np.eye(n), np.zeros((n, n)), np.eye(n), 0.5 * (Q + Q.T)  # the series in numpy
        for k in range(1, E.DISCRETIZATION_ORDER + 1):
            term = term @ F / k
            Phi_x = Phi_x + term
            Qd_x = Qd_x + L / math.factorial(k)
            L = F @ L + L @ F.T
        d = np.sqrt(np.diag(Qd_x))
        assert np.max(np.abs(Phi - Phi_x)) < 1e-14 and np.max(np.abs(Qd - Qd_x) / np.outer(d, d)) < 1e-13
        assert np.array_equal(Qd, Qd.T)
        A = rng.normal(size=(n, n))
        P = A @ A.T + np.eye(n)
        P = 0.5 * (P + P.T)
        x = rng.normal(size=n)
        ref = KalmanFilter(dim_x=n, dim_z=6)
        ref.x, ref.P = x.reshape(n, 1).copy(), P.copy()
        ref.predict(F=Phi, Q=Qd)
        x1, P1 = x.copy(), P.copy()
        KL.predict_sparse(x1, P1, Phi, Qd, *pw)
        assert np.array_equal(P1, P1.T)
        assert p_rel(P1, 0.5 * (ref.P + ref.P.T)) < 1e-12 and np.max(np.abs(x1 - ref.x[:, 0])) < 1e-12 * np.abs(x).max()
        x2, P2 = x.copy(), P.copy()
        KL.predict_inplace(x2, P2, Phi, Qd)
        assert np.array_equal(x1, x2) and np.array_equal(P1, P2)


def test_interval_mean_attitude_from_quaternion_products():
    """The block loop's mean DCM over an interval from the mean of the quaternion's ten products
    (nav.filterloop._accumulate_sums, _interval_means_q): the mean of nav.attitude's DCMs (numpy)
    to rounding, the other means exactly as nav.filterloop._accumulate's."""
    from flightnav.nav import attitude as att
    from flightnav.nav import filterloop as FLP

    rng = np.random.default_rng(16)
    m = 100
    q = att.q_normalize(np.array([1.0, 0.1, -0.2, 0.3]) + 0.05 * rng.normal(size=(m, 4)))
    pos, vel, f_n = rng.normal(size=(m, 3)), rng.normal(size=(m, 3)) * 100, rng.normal(size=(m, 3))
    acc_q, acc_c = np.zeros(19), np.zeros(19)
    FLP._accumulate_sums(acc_q, pos, vel, q, f_n)
    FLP._accumulate(acc_c, pos, vel, q, f_n, np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 4)), 0)
    out_q = [np.empty(3), np.empty(3), np.empty((3, 3)), np.ones((15, 15))]
    out_c = [np.empty(3), np.empty(3), np.empty((3, 3)), np.ones((15, 15))]
    lat_h_q = FLP._interval_means_q(acc_q, *out_q)
    lat_h_c = FLP._interval_means(acc_c, *out_c)
    assert lat_h_q == lat_h_c
    np.testing.assert_array_equal(out_q[0], out_c[0])
    np.testing.assert_array_equal(out_q[1], out_c[1])
    np.testing.assert_allclose(out_q[2], att.q_to_dcm(q).mean(axis=0), rtol=0, atol=1e-15)
    assert not np.any(acc_q) and not np.any(out_q[3])
