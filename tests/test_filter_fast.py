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
