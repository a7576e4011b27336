"""SINS/BDII integration (nav.integration.SinsBdii): accuracy, outages, consistency, mechanics.

Trajectories: a JSBSim flight (the 10-minute ``maneuvers-short`` scenario, every maneuver
type, flown once per module, ~2 s) and analytic maneuvering flights whose exact increments
come from ``flightmodel.imu.invert_pairs``. Sensor errors from ``nav.sensors`` (the paper IMU
and BDII receiver unless said otherwise); the filter never sees the truth.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from flightnav.flightmodel.imu import invert_pairs
from flightnav.nav import attitude as att
from flightnav.nav import earth, metrics
from flightnav.nav import errorstate as E
from flightnav.nav import sensors as S
from flightnav.nav.integration import SinsBdii, SinsBdiiOutput, estimation_error

PAPER_IMU = S.load_imu_spec("paper")
PAPER_GNSS = S.load_gnss_spec("paper")
DEFAULT_INIT = S.load_initial_spec("default")


def paper_imu_random():
    """The paper IMU with its constant parts drawn per run (N(0, 0.01 deg/h), N(0, 1e-5 g))
    instead of fixed: a Monte Carlo sample of the prior the filter assumes."""
    p = PAPER_IMU
    return dataclasses.replace(p, gyro_bias_rad_s=np.zeros(3), gyro_bias_sigma_rad_s=p.gyro_bias_rad_s,
                               acc_bias_m_s2=np.zeros(3), acc_bias_sigma_m_s2=p.acc_bias_m_s2, name="paper-random")


LAT_29N = math.radians(29.0)


def synthetic_flight(duration, ts, lat0=LAT_29N, speed=100.0):
    """Analytic flight: 90-degree turns at 3 deg/s every 2 minutes (alternating), climbs and
    descents of 5 m/s, speed changes of 10 m/s; exact increments by invert_pairs."""
    n = int(round(duration / ts))
    n -= n % 2
    t = np.arange(n + 1) * ts
    ph = np.mod(t, 240.0)
    rate = np.where((ph > 60) & (ph < 90), 1.0, 0.0) - np.where((ph > 180) & (ph < 210), 1.0, 0.0)
    w = int(round(2.0 / ts))
    rate = np.convolve(rate, np.ones(w) / w, mode="same") * math.radians(3.0)
    heading = math.radians(321.0) + np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * ts)])
    vu = 5.0 * np.sin(2 * np.pi * t / 300.0)
    sp = speed + 10.0 * np.sin(2 * np.pi * t / 500.0)
    v = np.stack([sp * np.sin(heading), sp * np.cos(heading), vu], axis=-1)

    def cumtrapz(y):
        return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * ts)])

    h = 1000.0 + cumtrapz(v[:, 2])
    lat = lat0 + cumtrapz(v[:, 1] / (earth.radii(lat0)[0] + h))
    lat = lat0 + cumtrapz(v[:, 1] / (earth.radii(lat)[0] + h))
    lon = math.radians(-95.0) + cumtrapz(v[:, 0] / ((earth.radii(lat)[1] + h) * np.cos(lat)))
    q = att.euler_to_q(np.stack([np.arctan(sp * rate / 9.8), np.arctan2(vu, sp) + 0.03, heading], axis=-1))
    dth, dv, _ = invert_pairs(lat, lon, h, v, q, np.zeros(3), ts)
    return {"t": t, "lat": lat, "lon": lon, "h": h, "v": v, "q": q, "dth": dth, "dv": dv, "ts": ts}


@pytest.fixture(scope="module")
def jsbsim_flight(tmp_path_factory):
    """The 10-minute JSBSim maneuvering flight (C172, every maneuver type), as arrays."""
    from flightnav.app.flightfile import open_flight
    from flightnav.app.run import fly_scenario
    from flightnav.app.scenario import load_scenario

    out = tmp_path_factory.mktemp("integration") / "maneuvers.h5"
    path, end, _ = fly_scenario(load_scenario("maneuvers-short"), out, progress=False, background_writer=False)
    assert end[0] == "duration"
    with open_flight(path) as f:
        d = {k: f.read(f"truth/{src}") for k, src in
             (("t", "time_s"), ("lat", "lat_rad"), ("lon", "lon_rad"), ("h", "h_m"), ("v", "v_n"), ("q", "q_nb"))}
        d["dth"], d["dv"] = f.read("imu/dtheta_b"), f.read("imu/dv_b")
        d["ts"] = 1.0 / float(f.attrs["imu_rate_hz"])
    m = d["dth"].shape[0] - d["dth"].shape[0] % 2
    d["dth"], d["dv"] = d["dth"][:m], d["dv"][:m]
    for k in ("t", "lat", "lon", "h", "v", "q"):
        d[k] = d[k][:m + 1]
    return d


@pytest.fixture(scope="module")
def flight_20min():
    return synthetic_flight(1200.0, 0.01)


def run_filter(fl, seed, imu_spec=PAPER_IMU, init_spec=DEFAULT_INIT, gnss_spec=PAPER_GNSS, block=1 << 16,
               outages=(), fix_hook=None, **kw):
    """Sensor errors, receiver and filter over a flight (streamed in blocks, as a replay)."""
    ts = fl["ts"]
    dth, dv, err = S.ImuErrors(imu_spec, ts, S.sensor_seed(seed, "imu")).apply(fl["dth"], fl["dv"])
    fixes = S.GnssReceiver(gnss_spec, S.sensor_seed(seed, "gnss"), outages=outages).process(
        fl["t"], fl["lat"], fl["lon"], fl["h"], fl["v"])
    if fix_hook is not None:
        fixes = fix_hook(fixes)
    ini = S.draw_initial_errors(init_spec, S.sensor_seed(seed, "initial")).apply(
        fl["lat"][0], fl["lon"][0], fl["h"][0], fl["v"][0], fl["q"][0])
    f = SinsBdii(ini.lat, ini.lon, ini.h, ini.v_n, ini.q_nb, ts, imu_spec, init_spec, t0=float(fl["t"][0]), **kw)
    outs = []
    n = dth.shape[0]
    for i0 in range(0, n, block):
        i1 = min(n, i0 + block)
        sel = (fixes.t <= fl["t"][i1] + 1e-9) & ((fixes.t > fl["t"][i0] + 1e-9) if i0 else True)
        outs.append(f.run(dth[i0:i1], dv[i0:i1], fixes.select(sel)))
    return f, SinsBdiiOutput.concatenate(outs), fixes, err


def truth_at(fl, pair):
    r = 2 * np.asarray(pair)
    return np.c_[fl["lat"][r], fl["lon"][r], fl["h"][r]], fl["v"][r], fl["q"][r]


def enu_errors(fl, ep):
    """Horizontal errors (E, N metres), their 1-sigmas, and the full error state."""
    pos, v, q = truth_at(fl, ep.pair)
    x = estimation_error(ep, pos, v, q)
    R_M, R_N = earth.radii(pos[:, 0])
    kE, kN = (R_N + pos[:, 2]) * np.cos(pos[:, 0]), R_M + pos[:, 2]
    e = np.c_[x[:, E.DLON] * kE, x[:, E.DLAT] * kN]
    s = np.c_[ep.sigma[:, E.DLON] * kE, ep.sigma[:, E.DLAT] * kN]
    return e, s, x


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


# -- accuracy ---------------------------------------------------------------------------------------


def test_filter_beats_the_receiver_on_a_jsbsim_flight(jsbsim_flight):
    """Paper IMU and BDII (30 m, 10 m/s): after 2 minutes the SINS/BDII horizontal position RMS
    is at least 3 times smaller than the receiver's own (measured: 5.3 m against 42.5 m)."""
    fl = jsbsim_flight
    f, out, fixes, _ = run_filter(fl, 11)
    ep = out.epochs
    e, _, _ = enu_errors(fl, ep)
    conv = ep.t >= fl["t"][0] + 120.0
    ok = fixes.valid & (fixes.t >= fl["t"][0] + 120.0)
    rx = rms(np.hypot(fixes.err_pos_n[ok, 0], fixes.err_pos_n[ok, 1]))
    filt = rms(np.hypot(e[conv, 0], e[conv, 1]))
    assert filt * 3.0 < rx, (filt, rx)
    assert f.n_rejected == 0 and f.n_updates == int(np.sum(fixes.valid))


@pytest.fixture(scope="module")
def five_hours():
    """A 5-hour maneuvering flight at a 20 Hz IMU (the filter does not care about the rate)."""
    fl = synthetic_flight(18000.0, 0.05)
    f, out, fixes, _ = run_filter(fl, 5, keep_covariance=True, block=1 << 15)
    return fl, f, out, fixes


def test_five_hours_bounded_and_covariance_symmetric_positive_definite(five_hours):
    """Over 5 hours: P exactly symmetric and positive definite at every epoch, the horizontal
    error bounded (last hour RMS within 1.5 times the first hour's after convergence) and 3
    times below the receiver's, and the filter's own 1-sigma honest (about 1)."""
    fl, f, out, fixes = five_hours
    ep = out.epochs
    assert len(ep) == 18001 and f.n_updates + f.n_rejected == int(fixes.valid.sum())
    P = ep.P
    assert np.array_equal(P, np.swapaxes(P, 1, 2))
    d = np.sqrt(np.einsum("kii->ki", P))
    lam = np.linalg.eigvalsh(P / (d[:, :, None] * d[:, None, :]))
    assert lam.min() > 0.0, lam.min()
    e, s, _ = enu_errors(fl, ep)
    horiz = np.hypot(e[:, 0], e[:, 1])
    first = horiz[(ep.t >= 300) & (ep.t < 3600)]
    last = horiz[ep.t >= 18000 - 3600]
    assert rms(last) < 1.5 * rms(first), (rms(first), rms(last))
    ok = fixes.valid
    assert 3.0 * rms(horiz[ep.t >= 300]) < rms(np.hypot(fixes.err_pos_n[ok, 0], fixes.err_pos_n[ok, 1]))
    ratio = rms(e[ep.t >= 300] / s[ep.t >= 300])
    assert 0.7 < ratio < 1.3, ratio


# -- outages ----------------------------------------------------------------------------------------

TACTICAL_NO_SF = dataclasses.replace(S.load_imu_spec("tactical"), gyro_scale_ppm=np.zeros(3), acc_scale_ppm=np.zeros(3))


@pytest.mark.parametrize("imu", [PAPER_IMU, TACTICAL_NO_SF], ids=["paper", "tactical"])
def test_outage_error_grows_within_3_sigma_and_returns(flight_20min, imu):
    """A 120 s outage from t = 600 s: the 1-sigma grows (paper IMU: 3.7 m -> 8 m; a tactical IMU
    without its unmodelled scale factors: 7 m -> 58 m), the error stays within 3 sigma per axis
    during the outage and after, and within a minute of the outage the 1-sigma is back to
    within 30 % of its level before; no fix is rejected on the return."""
    fl = flight_20min
    f, out, _, _ = run_filter(fl, 3, imu_spec=imu, outages=[(600.0, 720.0)])
    ep = out.epochs
    e, s, _ = enu_errors(fl, ep)
    t = ep.t
    before = (t >= 500) & (t < 600)
    during = (t >= 600) & (t < 720)
    after = (t >= 720) & (t < 900)
    assert not ep.fix[during].any() and ep.fix[after].all() and f.n_rejected == 0
    assert len(ep) == int(round(fl["t"][-1])) + 1  # one epoch per second, with or without fixes
    s_before, s_end = s[before].mean(0), s[(t >= 715) & (t < 720)].mean(0)
    assert np.all(s_end > 1.5 * s_before), (s_before, s_end)
    assert np.all(np.diff(s[during], axis=0) > 0)  # grows monotonically without fixes
    worst = np.max(np.abs(e[during | after]) / s[during | after])
    assert worst < 3.0, worst
    s_back = s[(t >= 780) & (t < 790)].mean(0)
    assert np.all(s_back < 1.3 * s_before), (s_before, s_back)


# -- loops, gating, blocks -----------------------------------------------------------------------------


def test_feedback_and_open_loop_agree(flight_20min):
    """Closed-loop feedback and open-loop (SINS free, output SINS - x) on the same 10 minutes:
    solutions within 0.1 sigma (measured 0.03) and the same covariance to 1e-3."""
    fl = {k: (v[:60001] if isinstance(v, np.ndarray) and v.shape[0] > 60000 else v) for k, v in flight_20min.items()}
    fl["dth"], fl["dv"] = flight_20min["dth"][:60000], flight_20min["dv"][:60000]
    res = {fb: run_filter(fl, 5, feedback=fb)[1].epochs for fb in (True, False)}
    a, b = res[True], res[False]
    d = E.nav_error_state(b.pos, b.v_n, b.q_nb, a.pos, a.v_n, a.q_nb)
    assert np.max(np.abs(d) / a.sigma[:, :9]) < 0.1
    assert np.max(np.abs(a.acc_b - b.acc_b) / a.sigma[:, E.ACC]) < 0.1
    assert np.max(np.abs(a.gyro_b - b.gyro_b) / a.sigma[:, E.GYRO]) < 0.2
    np.testing.assert_allclose(a.sigma, b.sigma, rtol=1e-3)
    # the pair solutions agree with the epochs where both exist
    out = run_filter(fl, 5, feedback=False)[1]
    k = out.epochs.pair >= 1  # the epoch at t0 (first fix) has no pair before it
    idx = np.searchsorted(out.pairs.pair, out.epochs.pair[k])
    np.testing.assert_array_equal(out.pairs.pos[idx], out.epochs.pos[k])


def test_results_do_not_depend_on_the_block_split(jsbsim_flight):
    """One block, blocks of 997 (odd: pairs and fixes straddle blocks), blocks of 2^15 and one
    sample per call give identical epochs and pair solutions."""
    fl = {k: (v[:20001] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] > 20001 else v) for k, v in jsbsim_flight.items()}
    fl["dth"], fl["dv"] = jsbsim_flight["dth"][:20000], jsbsim_flight["dv"][:20000]
    ref = run_filter(fl, 2, block=1 << 20)[1]
    for block in (997, 1 << 15):
        out = run_filter(fl, 2, block=block)[1]
        for name in ("t", "pos", "v_n", "q_nb", "sigma", "innovation", "acc_b"):
            np.testing.assert_array_equal(getattr(out.epochs, name), getattr(ref.epochs, name))
        np.testing.assert_array_equal(out.pairs.pos, ref.pairs.pos)
        np.testing.assert_array_equal(out.pairs.pair, np.arange(1, 10001))
    # one sample per call (the live loop) over the first 10 s
    short = {k: (v[:2001] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] > 2001 else v) for k, v in fl.items()}
    short["dth"], short["dv"] = fl["dth"][:2000], fl["dv"][:2000]
    a, b = run_filter(short, 2, block=1)[1], run_filter(short, 2, block=2000)[1]
    np.testing.assert_array_equal(a.epochs.pos, b.epochs.pos)
    np.testing.assert_array_equal(a.epochs.sigma, b.epochs.sigma)
    np.testing.assert_array_equal(a.pairs.q_nb, b.pairs.q_nb)


def test_gate_rejects_outliers_and_counts_them(flight_20min):
    """Fixes moved 1 km north fail the 0.9999 chi-square gate, are counted, and leave the filter
    exactly as if they had not been there; with the gate off they pull the solution away."""
    fl = flight_20min
    bad_t = np.array([400.0, 401.0, 650.0, 900.0])

    def corrupt(fixes):
        k = np.isin(fixes.t, bad_t)
        R_M, _ = earth.radii(fixes.lat[k])
        lat = fixes.lat.copy()
        lat[k] += 1000.0 / (R_M + fixes.h[k])
        return dataclasses.replace(fixes, lat=lat)

    def drop(fixes):
        return dataclasses.replace(fixes, valid=fixes.valid & ~np.isin(fixes.t, bad_t))

    f, out, _, _ = run_filter(fl, 8, fix_hook=corrupt)
    g, ref, _, _ = run_filter(fl, 8, fix_hook=drop)
    # this seed's receiver also makes two genuine 4-sigma fixes (t = 347, 747 s: NIS 31, 34; over
    # 24,000 fixes of 20 seeds the NIS has mean 6.00 and 8e-5 of it above the 0.9999 gate)
    assert f.n_rejected == g.n_rejected + len(bad_t)
    ep = out.epochs
    rejected = ep.t[ep.fix & ~ep.accepted]
    assert set(bad_t) <= set(rejected) and len(rejected) == f.n_rejected
    assert np.all(ep.nis[ep.fix & ~ep.accepted] > 27.8)  # chi2(6) 0.9999 quantile: 27.86
    np.testing.assert_array_equal(ep.pos, ref.epochs.pos)
    np.testing.assert_array_equal(ep.sigma, ref.epochs.sigma)
    _, open_gate, _, _ = run_filter(fl, 8, fix_hook=corrupt, gate_probability=None)
    e_gated = enu_errors(fl, ep)[0][:, 1]
    e_open = enu_errors(fl, open_gate.epochs)[0][:, 1]
    k = np.isin(ep.t, bad_t + 1.0)
    assert np.all(np.abs(e_open[k]) > np.abs(e_gated[k]) + 5.0)


def test_outputs_are_complete_and_in_their_units(jsbsim_flight):
    fl = {k: (v[:40001] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] > 40001 else v) for k, v in jsbsim_flight.items()}
    fl["dth"], fl["dv"] = jsbsim_flight["dth"][:40000], jsbsim_flight["dv"][:40000]
    f, out, _, _ = run_filter(fl, 4, keep_covariance=True)
    ep = out.epochs
    assert len(out.pairs) == 20000 and len(ep) == 201  # 200 s: an epoch at each 1 Hz fix, plus t0
    np.testing.assert_allclose(ep.t, fl["t"][2 * ep.pair], atol=1e-9)
    np.testing.assert_allclose(ep.sigma, np.sqrt(np.einsum("kii->ki", ep.P)))
    assert np.all(np.isfinite(ep.innovation[ep.fix])) and np.all(np.isnan(ep.innovation[~ep.fix]))
    # innovations are consistent with their sigmas, NIS with 6 degrees of freedom
    assert 0.8 < rms(ep.innovation[ep.fix] / ep.innovation_sigma[ep.fix]) < 1.2
    assert 5.0 < np.nanmean(ep.nis) < 7.0
    # the estimated sensor errors are compensation + state and move toward the truth
    assert f.sins.acc_comp_b.shape == (3,) and np.allclose(ep.acc_b[-1], f.sins.acc_comp_b)
    assert "closed loop" in f.describe() and "markov" in f.describe()


def test_baro_damped_vertical_channel_option(flight_20min):
    """vertical='baro': the SINS's baro loop (on an altimeter's heights) with the loop terms in
    F; the filter still beats the receiver 3 times and keeps the height within 10 m."""
    fl = flight_20min
    baro = S.BaroAltimeter(S.load_baro_spec("default"), 9).process(fl["t"], fl["h"])
    k = np.searchsorted(baro.t, fl["t"][1:], side="right") - 1
    h_ref = baro.h[np.maximum(k, 0)]
    ts = fl["ts"]
    dth, dv, _ = S.ImuErrors(PAPER_IMU, ts, 1).apply(fl["dth"], fl["dv"])
    fixes = S.GnssReceiver(PAPER_GNSS, 2).process(fl["t"], fl["lat"], fl["lon"], fl["h"], fl["v"])
    f = SinsBdii(fl["lat"][0], fl["lon"][0], fl["h"][0], fl["v"][0], fl["q"][0], ts, PAPER_IMU, DEFAULT_INIT,
                 vertical="baro")
    with pytest.raises(ValueError):
        f.run(dth[:10], dv[:10], None)
    ep = f.run(dth, dv, fixes, h_ref=h_ref).epochs
    e, _, x = enu_errors(fl, ep)
    conv = ep.t >= 120
    assert 3.0 * rms(np.hypot(e[conv, 0], e[conv, 1])) < 42.0
    assert np.max(np.abs(x[:, E.DH])) < 10.0
    assert "baro" in f.describe()


# -- consistency ------------------------------------------------------------------------------------

N_RUNS = 30


@pytest.fixture(scope="module")
def monte_carlo(jsbsim_flight):
    """30 runs of the JSBSim maneuvering flight (10 min), new sensor and initial errors each
    (seeds 0-29): the paper IMU with random constant parts, the paper receiver, the default
    initial errors (10 arcsec, 1 arcmin, 0.1 m/s, 3 m / 5 m)."""
    fl = jsbsim_flight
    imu = paper_imu_random()
    xs, Ps = [], []
    for seed in range(N_RUNS):
        _, out, _, err = run_filter(fl, seed, imu_spec=imu, keep_covariance=True)
        ep = out.epochs
        pos, v, q = truth_at(fl, ep.pair)
        last = np.maximum(2 * ep.pair - 1, 0)  # the epoch's last increment
        xs.append(estimation_error(ep, pos, v, q, err.gyro[last], err.acc[last]))
        Ps.append(ep.P)
    return ep.t - fl["t"][0], np.array(xs), np.array(Ps)


def test_nees_inside_its_95_percent_band(monte_carlo):
    """Average NEES (15 states, 30 runs) inside its two-sided 95 % chi-square band at >= 90 % of
    the epochs after the first minute (measured 100 % for these seeds, mean 14.5). The truth of
    the sensor states is the true sensor error minus the compensation (estimation_error).

    Not every set of 30 seeds passes: the sensor biases and the heading error are unobservable
    over 10 minutes, so each run's share of the NEES is frozen at its own random draw and the
    30-run average moves as a whole. Over 10 sets of 30 runs: 6 at >= 90 %, mean 14.55 over the
    300 runs; the shortfall follows the drawn biases' own mean square (docs/filter.md)."""
    t, X, P = monte_carlo
    avg = metrics.average_nees(X, P)
    band = metrics.nees_band(N_RUNS, 15)
    conv = t >= 60.0
    frac = metrics.fraction_in_band(avg[conv], band)
    assert frac >= 0.9, (frac, float(avg[conv].mean()), band)


# -- the paper flight (slow) ---------------------------------------------------------------------------


@pytest.mark.slow
def test_paper_flight_five_hours(tmp_path):
    """Issue 4 on the 5-hour paper flight (JSBSim, 200 Hz, 3.6 M increments, 18,000 fixes), paper
    IMU, BDII and initial errors: horizontal RMS at least 3 times below the receiver's, last
    hour not worse than 1.5 times the first. (The time the SINS + filter take, target under
    10 s, is measured by bench/unit_costs.py.)"""
    import subprocess
    import sys
    from pathlib import Path

    from flightnav.app.flightfile import open_flight

    root = Path(__file__).resolve().parents[1]
    path = tmp_path / "paper.h5"
    p = subprocess.run([sys.executable, "-m", "flightnav.app.cli", "run", "paper", "-o", str(path), "--quiet"], cwd=root,
                       capture_output=True, text=True, check=False)
    assert p.returncode == 0, p.stderr
    block = 1 << 18
    init_spec = S.load_initial_spec("paper")
    with open_flight(path) as fl:
        ts = 1.0 / float(fl.attrs["imu_rate_hz"])
        n = fl.shape("imu/dtheta_b")[0]
        n -= n % 2
        t0 = {k: fl.read(f"truth/{k}", 0, 1) for k in ("time_s", "lat_rad", "lon_rad", "h_m", "v_n", "q_nb")}
        imu = S.ImuErrors(PAPER_IMU, ts, S.sensor_seed(1, "imu"))
        rx = S.GnssReceiver(PAPER_GNSS, S.sensor_seed(1, "gnss"))
        ini = S.draw_initial_errors(init_spec, S.sensor_seed(1, "initial")).apply(
            t0["lat_rad"][0], t0["lon_rad"][0], t0["h_m"][0], t0["v_n"][0], t0["q_nb"][0])
        f = SinsBdii(ini.lat, ini.lon, ini.h, ini.v_n, ini.q_nb, ts, PAPER_IMU, init_spec, t0=float(t0["time_s"][0]))
        horiz, t_pairs, rx_err = [], [], []
        for i0 in range(0, n, block):
            i1 = min(n, i0 + block)
            tr = {k: fl.read(f"truth/{k}", i0, i1 + 1) for k in ("time_s", "lat_rad", "lon_rad", "h_m", "v_n", "q_nb")}
            dth, dv, _ = imu.apply(fl.read("imu/dtheta_b", i0, i1), fl.read("imu/dv_b", i0, i1))
            first = 0 if i0 == 0 else 1
            fx = rx.process(*(tr[k][first:] for k in ("time_s", "lat_rad", "lon_rad", "h_m", "v_n")))
            out = f.run(dth, dv, fx)
            r = 2 * out.pairs.pair - i0
            e = metrics.nav_error(out.pairs.pos, out.pairs.v_n, out.pairs.q_nb,
                                  np.c_[tr["lat_rad"][r], tr["lon_rad"][r], tr["h_m"][r]], tr["v_n"][r], tr["q_nb"][r])
            horiz.append(e.horizontal_m)
            t_pairs.append(out.pairs.t)
            rx_err.append(np.hypot(fx.err_pos_n[fx.valid, 0], fx.err_pos_n[fx.valid, 1]))
    h, t, r = np.concatenate(horiz), np.concatenate(t_pairs), np.concatenate(rx_err)
    print(f"paper flight: horizontal RMS {rms(h[t >= 300]):.2f} m, receiver {rms(r):.1f} m")
    assert 3.0 * rms(h[t >= 300]) < rms(r)
    assert rms(h[t >= 18000 - 3600]) < 1.5 * rms(h[(t >= 300) & (t < 3600)])
    assert f.n_updates >= 17990
