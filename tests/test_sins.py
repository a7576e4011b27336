"""The SINS against published closed-form results, not against numbers written here.

Every stationary run starts from error-free increments (``flightmodel.imu.invert_pairs`` of a
motionless truth, which the SINS reproduces to rounding) and adds one sensor error, so what
the SINS does with that error is compared with the textbook error propagation:

* Titterton & Weston, *Strapdown Inertial Navigation Technology*, 2nd ed. (T&W), ch. 12
  (§12.2-12.3): single-channel Schuler propagation and its summary table, the Foucault
  modulation of the Schuler oscillation at ``Omega sin L``, the 24-hour Earth loop, and the
  vertical channel instability with time constant ``sqrt(R / 2 g)``.
* Britting, *Inertial Navigation Systems Analysis* (1971), ch. 10, and Qin Yongyuan,
  *Inertial Navigation*, 2nd ed., §9.5: stationary-base solutions for constant gyro drifts
  (Schuler, Foucault and Earth periods, valid for ``omega_ie << omega_s``).
* Savage, *Strapdown Analytics*, ch. 7 (attitude updating, coning), Ignagni, "Optimal
  strapdown attitude integration algorithms", J. Guidance 13(2), 1990, Qin §9.3 and PSINS
  ``conedrift.m`` (Yan Gongmin): drift of the attitude algorithms under classical coning.
* Widnall & Sinha, "Optimizing the gains of the baro-inertial vertical channel" (1980):
  the third-order baro-inertial loop.

Equation numbers of the books could not be checked here; sections are cited. Where a
closed form is an approximation it is said so in the test, and each test also shows that the
tolerance separates the right physics from a plausible wrong model.

Conventions (``nav``): ENU n frame, RFU body, ``phi`` with ``C_n'b = (I - [phi x]) C_nb``,
errors are computed - true, sensor errors are measured - true.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightnav.flightmodel.imu import invert_pairs
from flightnav.nav import attitude as att
from flightnav.nav import earth
from flightnav.nav import kernels as K
from flightnav.nav.sins import ReferenceSINS, Sins

LAT, LON, H = math.radians(29.0), math.radians(-95.0), 1000.0  # the paper's start, 1000 m
HEADING = math.radians(321.0)  # the paper's initial heading (39 deg west of north)
Q_LEVEL = att.euler_to_q(np.array([0.0, 0.0, HEADING]))
TS = 0.01  # 100 Hz IMU
DEG_H = math.radians(1.0) / 3600.0  # 1 deg/h in rad/s
W_IE = earth.OMEGA_IE
R_M, R_N = (float(r) for r in earth.radii(LAT))
G = float(earth.gravity_magnitude(LAT, H))
R_MEAN = math.sqrt(R_M * R_N) + H  # Gaussian mean radius at the height
OMEGA_S = math.sqrt(G / R_MEAN)  # Schuler frequency from g and the radius at 29 N
W_U = W_IE * math.sin(LAT)  # Foucault frequency, Omega sin L


def stationary_imu(q_nb, n, ts=TS):
    """Exact increments (n samples) of a body at rest at (LAT, LON, H) with attitude ``q_nb``."""
    m = 3
    rows = 2 * m + 1
    dth, dv, _ = invert_pairs(np.full(rows, LAT), np.full(rows, LON), np.full(rows, H), np.zeros((rows, 3)),
                              np.tile(q_nb, (rows, 1)), np.zeros(3), ts)
    # at rest every pair sees the same truth (the carried acceleration is zero): one pattern
    assert np.array_equal(dth[0:2], dth[2:4]) and np.array_equal(dv[2:4], dv[4:6])
    return np.tile(dth[0:2], (n // 2, 1)), np.tile(dv[0:2], (n // 2, 1))


def pair_times(n, ts=TS):
    return np.arange(1, n // 2 + 1) * 2.0 * ts


def phi_error(q_comp, q_true):
    """Attitude error ``phi`` (n frame): ``C_comp C_true^T = I - [phi x]``."""
    return -att.q_to_rv(att.q_mult(q_comp, att.q_conj(q_true)))


def rel_dev(sim, ref):
    """Largest deviation relative to the peak of the reference."""
    return float(np.max(np.abs(sim - ref)) / np.max(np.abs(ref)))


def run_stationary(hours, eps_n=None, nabla_b=None, vertical="height-aid", q_nb=Q_LEVEL):
    """A stationary run with a constant gyro drift (n frame, rad/s) and/or accelerometer bias (body)."""
    n = round(hours * 3600.0 / TS)
    n -= n % 2
    dth, dv = stationary_imu(q_nb, n)
    if eps_n is not None:
        dth = dth + att.q_rotate(att.q_conj(q_nb), np.asarray(eps_n, float)) * TS  # measured - true
    if nabla_b is not None:
        dv = dv + np.asarray(nabla_b, float) * TS
    sins = Sins(LAT, LON, H, np.zeros(3), q_nb, TS, vertical=vertical)
    h_ref = np.full(n, H) if vertical != "free" else None
    vu_ref = np.zeros(n) if vertical == "height-aid" else None  # the whole vertical channel held
    pos, vel, quat = sins.run(dth, dv, h_ref, vu_ref)
    return pair_times(n), pos, vel, quat, sins


# -- 1. accelerometer bias: Schuler oscillation ----------------------------------------------------

B_ACC = 1e-4  # m/s^2
ACC_AXIS_B = np.array([0.0, 1.0, 0.0])  # along the body's forward axis (heading 321 deg)
_acc_runs: dict = {}


def acc_bias_run(vertical):
    if vertical not in _acc_runs:
        _acc_runs[vertical] = run_stationary(6.0, nabla_b=B_ACC * ACC_AXIS_B, vertical=vertical)
    return _acc_runs[vertical]


def horizontal_error_along(pos, vel, u_en):
    """Position (m) and velocity (m/s) errors along the horizontal unit vector ``u_en`` and to its left."""
    d_e = (pos[:, 1] - LON) * (R_N + H) * math.cos(LAT)
    d_n = (pos[:, 0] - LAT) * (R_M + H)
    along = d_e * u_en[0] + d_n * u_en[1]
    left = -d_e * u_en[1] + d_n * u_en[0]
    v_along = vel[:, 0] * u_en[0] + vel[:, 1] * u_en[1]
    return along, left, v_along


def test_accelerometer_bias_follows_the_schuler_closed_form():
    """T&W ch. 12 (single-channel Schuler table): a horizontal accelerometer bias b gives
    ``dx = b / omega_s^2 (1 - cos omega_s t)`` along its axis, omega_s = sqrt(g/R).

    Stationary at 29 N, 95 W, 1000 m, level, heading 321 deg, height aided with the true height,
    b = 1e-4 m/s^2 along the body's forward axis; one hour. The closed form neglects the
    Earth-rate coupling; the Foucault effect (T&W ch. 12, Britting ch. 10) rotates the
    oscillation at ``Omega sin L``: to first order the along-axis error becomes
    ``b/omega_s^2 (1 - cos omega_s t cos(Omega sin L t))`` and a cross-axis error
    ``+b/omega_s^2 cos omega_s t sin(Omega sin L t)`` appears to the left of the bias axis.
    Both within 3 % of the peak (2 b/omega_s^2 = 130 m); without the Foucault term the
    cross-axis error would be zero, which misses by more than 3 %.
    """
    t, pos, vel, _, _ = acc_bias_run("height-aid")
    u = att.q_rotate(Q_LEVEL, ACC_AXIS_B)[:2]
    along, left, _ = horizontal_error_along(pos, vel, u)
    hour = t <= 3600.0
    t, along, left = t[hour], along[hour], left[hour]
    peak = 2.0 * B_ACC / OMEGA_S**2
    simple = B_ACC / OMEGA_S**2 * (1.0 - np.cos(OMEGA_S * t))
    dev = float(np.max(np.abs(along - simple)) / peak)
    foucault_left = B_ACC / OMEGA_S**2 * np.cos(OMEGA_S * t) * np.sin(W_U * t)
    dev_left = float(np.max(np.abs(left - foucault_left)) / peak)
    dev_left_no_foucault = float(np.max(np.abs(left)) / peak)
    print(f"\naccelerometer bias: peak {peak:.2f} m, along-axis deviation {dev:.4f} of peak; "
          f"cross-axis vs Foucault form {dev_left:.4f}, vs zero {dev_left_no_foucault:.4f}")
    assert 129.0 < peak < 131.0
    assert dev < 0.03
    assert dev_left < 0.03
    assert dev_left_no_foucault > 0.03


@pytest.mark.parametrize("vertical", ["height-aid", "baro"])
def test_schuler_period_is_84_4_minutes(vertical):
    """The Schuler period ``2 pi sqrt(R/g)`` (T&W ch. 12; 84.4 min) measured from the zero
    crossings of the along-axis velocity error over six hours, within 0.2 %.

    R is the Gaussian mean radius sqrt(R_M R_N) + h at 29 N and g the WGS-84 normal gravity
    there: the two horizontal channels have sqrt(g/(R_M+h)) and sqrt(g/(R_N+h)), and the
    Foucault coupling splits them into two modes whose frequencies multiply to
    omega_N omega_E (the carrier of the zero crossings is within 0.05 % of that). The
    published figure assumes the vertical channel held (dh = dv_U = 0), as both aided modes
    should do with the true height as reference.

    A failure of the ``height-aid`` case with ~84.23 min (-0.27 %) means the mode replaces h
    but leaves v_U free: dv_U' = 2 Omega_N dv_E, and -2 Omega_N dv_U feeds back into the east
    channel, a spring of 4 Omega_N^2 (1.06 % of omega_s^2) that shortens the east Schuler
    period by 0.5 % (the published error model with dv_U left free has modes of 81.87 and
    86.67 min, geometric mean 84.24 min). ``height-aid`` therefore also imposes the reference
    vertical velocity (``vu_ref``), which gives 84.40 min, as the baro loop does.
    """
    t, pos, vel, _, _ = acc_bias_run(vertical)
    u = att.q_rotate(Q_LEVEL, ACC_AXIS_B)[:2]
    _, _, v_along = horizontal_error_along(pos, vel, u)
    s = np.sign(v_along)
    i = np.nonzero(s[1:] * s[:-1] < 0)[0]
    t_zero = t[i] - v_along[i] * (t[i + 1] - t[i]) / (v_along[i + 1] - v_along[i])
    assert len(t_zero) >= 7  # more than three and a half periods
    half = np.polyfit(np.arange(len(t_zero)), t_zero, 1)[0]
    period = 2.0 * half
    expected = 2.0 * math.pi / OMEGA_S
    print(f"\nSchuler period ({vertical}): measured {period / 60:.3f} min, 2 pi sqrt(R/g) = "
          f"{expected / 60:.3f} min, deviation {period / expected - 1:+.4%}; "
          f"v_U error after 6 h {vel[-1, 2]:+.2e} m/s")
    assert abs(expected / 60.0 / 84.4 - 1.0) < 0.002
    assert abs(period / expected - 1.0) < 0.002


# -- 2. gyro drift: Earth loop and Foucault ----------------------------------------------------------

EPS = 0.01 * DEG_H  # the paper's constant gyro drift, 0.01 deg/h


def test_east_gyro_drift_earth_loop_and_foucault():
    """East gyro drift eps (n-frame east), stationary, four hours (Omega t = 1.05 rad).

    Published solution (Britting ch. 10; Qin §9.5; T&W ch. 12), omega_ie = Omega << omega_s:
    the 24-hour Earth-loop part
        dL = -(eps/Omega) sin Omega t,
        dlambda = -(eps tan L / Omega)(1 - cos Omega t),
        phi_U = -(eps / (Omega cos L))(1 - cos Omega t),
    plus the Schuler part started by the drift, modulated at the Foucault frequency
    Omega_U = Omega sin L (omega_0 = sqrt(omega_s^2 + Omega_U^2)):
        dL += (eps/omega_0) sin omega_0 t cos Omega_U t,
        dlambda += (eps/(omega_0 cos L)) sin omega_0 t sin Omega_U t,
        phi_U += (eps tan L/omega_0) sin omega_0 t sin Omega_U t.
    (The same solution follows from the psi-angle form, psi' = -omega_ie x psi - eps, Benson
    1975.) Each within 3 % of its peak. The Foucault term is what moves the Schuler part into
    longitude: leaving it out misses dlambda by ~12 %; and the single-channel solution without
    the Earth loop, dL = -eps (t - sin omega_s t / omega_s), misses dL by ~17 %.
    """
    t, pos, _, quat, _ = run_stationary(4.0, eps_n=[EPS, 0.0, 0.0])
    phi = phi_error(quat, np.broadcast_to(Q_LEVEL, quat.shape))
    dL, dlam = pos[:, 0] - LAT, pos[:, 1] - LON
    cL, tL = math.cos(LAT), math.tan(LAT)
    w0 = math.sqrt(OMEGA_S**2 + W_U**2)
    S, C = np.sin(W_IE * t), np.cos(W_IE * t)
    schuler = EPS / w0 * np.sin(w0 * t)
    dL_c = -EPS / W_IE * S + schuler * np.cos(W_U * t)
    dlam_earth = -EPS * tL / W_IE * (1.0 - C)
    dlam_c = dlam_earth + schuler / cL * np.sin(W_U * t)
    phiU_c = -EPS / (W_IE * cL) * (1.0 - C) + tL * schuler * np.sin(W_U * t)
    devs = {"dL": rel_dev(dL, dL_c), "dlambda": rel_dev(dlam, dlam_c), "phi_U": rel_dev(phi[:, 2], phiU_c)}
    dev_no_foucault = rel_dev(dlam, dlam_earth)  # without Foucault the Schuler part stays in latitude
    dev_no_earth = rel_dev(dL, -EPS * (t - np.sin(OMEGA_S * t) / OMEGA_S))
    print(f"\neast gyro drift: deviations {', '.join(f'{k} {v:.4f}' for k, v in devs.items())}; "
          f"dlambda without Foucault {dev_no_foucault:.3f}; dL without Earth loop {dev_no_earth:.3f}; "
          f"peaks dL {np.abs(dL).max() * R_M:.0f} m, dlambda {np.abs(dlam).max() * R_N * cL:.0f} m")
    assert all(v < 0.03 for v in devs.values()), devs
    assert dev_no_foucault > 0.03
    assert dev_no_earth > 0.03


def test_vertical_gyro_drift_earth_loop():
    """Vertical (azimuth) gyro drift eps, stationary, four hours.

    Published Earth-loop solution (Britting ch. 10; Qin §9.5; the drift starts no Schuler
    oscillation to first order because it does not tilt the platform at t = 0):
        phi_U = -(eps/Omega) sin Omega t,
        dL = (eps cos L/Omega)(1 - cos Omega t),
        dlambda = eps sin L (t - sin Omega t / Omega)  (+ (eps sin L Omega/omega_s^2) sin Omega t),
    the last term in brackets being the first-order quasi-static correction (the tilt that
    sustains the east velocity error; 1.6 % of the peak, needed because dlambda is the small
    difference of two large terms). Within 3 % of each peak. The forms without the Earth
    loop (phi_U = -eps t, dL = eps cos L Omega t^2/2) miss by ~17 % and ~9 %.
    """
    t, pos, _, quat, _ = run_stationary(4.0, eps_n=[0.0, 0.0, EPS])
    phi = phi_error(quat, np.broadcast_to(Q_LEVEL, quat.shape))
    dL, dlam = pos[:, 0] - LAT, pos[:, 1] - LON
    sL, cL = math.sin(LAT), math.cos(LAT)
    S, C = np.sin(W_IE * t), np.cos(W_IE * t)
    phiU_c = -EPS / W_IE * S
    dL_c = EPS * cL / W_IE * (1.0 - C)
    dlam_c = EPS * sL * (t - S / W_IE) + EPS * sL * W_IE / OMEGA_S**2 * S
    devs = {"phi_U": rel_dev(phi[:, 2], phiU_c), "dL": rel_dev(dL, dL_c), "dlambda": rel_dev(dlam, dlam_c)}
    no_earth = {"phi_U": rel_dev(phi[:, 2], -EPS * t), "dL": rel_dev(dL, EPS * cL * W_IE * t**2 / 2.0)}
    print(f"\nvertical gyro drift: deviations {', '.join(f'{k} {v:.4f}' for k, v in devs.items())}; "
          f"without the Earth loop {', '.join(f'{k} {v:.3f}' for k, v in no_earth.items())}")
    assert all(v < 0.03 for v in devs.values()), devs
    assert all(v > 0.03 for v in no_earth.values()), no_earth


# -- 3. coning ---------------------------------------------------------------------------------------


def coning_run(algorithm, alpha, omega, ts, duration):
    """Classical coning about the local vertical; returns the drift rate about the cone axis (rad/s).

    Cone frame c: q_cb(t) = [cos(a/2), 0, sin(a/2) cos Wt, sin(a/2) sin Wt] (Savage ch. 7; Qin
    §9.3; PSINS conesimu), whose body rate is omega_b = [-2 W sin^2(a/2), -W sin a sin Wt,
    W sin a cos Wt] and whose exact angle increments are
    [-2 W sin^2(a/2) h, sin a (cos Wt2 - cos Wt1), sin a (sin Wt2 - sin Wt1)].
    The cone axis c_x is the local vertical at t = 0 and i = n(0); the n frame turns at
    omega_ie (the SINS removes it with rv2q(-zeta)), so the true attitude is
    q_nb(t) = rv2q(-omega_ie t) q_ic q_cb(t), and the gyros measure omega_ib_b = omega_b.
    The drift is the slope of the attitude error about the cone axis in the inertial frame.
    """
    n = round(duration / ts)
    n -= n % 2
    t = np.arange(n + 1) * ts
    c, s = math.cos(alpha / 2), math.sin(alpha / 2)
    q_cb = np.stack([np.full_like(t, c), np.zeros_like(t), s * np.cos(omega * t), s * np.sin(omega * t)], axis=-1)
    q_ic = np.array([math.cos(-math.pi / 4), 0.0, math.sin(-math.pi / 4), 0.0])  # c_x -> up
    q_ib = att.q_mult(q_ic, q_cb)
    w_ie = earth.omega_ie_n(LAT)
    q_nb = att.q_mult(att.rv_to_q(-np.outer(t, w_ie)), q_ib)
    t1, t2 = t[:-1], t[1:]
    dth = np.stack([np.full_like(t1, -2.0 * omega * s * s * ts), math.sin(alpha) * (np.cos(omega * t2) - np.cos(omega * t1)),
                    math.sin(alpha) * (np.sin(omega * t2) - np.sin(omega * t1))], axis=-1)
    # velocity increments that hold the body still (the attitude algorithm does not use them)
    _, dv, _ = invert_pairs(np.full(n + 1, LAT), np.full(n + 1, LON), np.full(n + 1, H), np.zeros((n + 1, 3)), q_nb,
                            np.zeros(3), ts)
    sins = Sins(LAT, LON, H, np.zeros(3), q_nb[0], ts, algorithm=algorithm, vertical="height-aid")
    _, vel, quat = sins.run(dth, dv, np.full(n, H))
    tp = t[2::2]
    q_ib_comp = att.q_mult(att.rv_to_q(np.outer(tp, w_ie)), quat)
    err_i = att.q_to_rv(att.q_mult(q_ib_comp, att.q_conj(q_ib[2::2])))  # true -> computed, in i
    axis_i = att.q_rotate(q_ic, np.array([1.0, 0.0, 0.0]))
    assert np.max(np.abs(vel)) < 0.01  # the body stays put (the SINS's Earth terms stay exact)
    return float(np.polyfit(tp, err_i @ axis_i, 1)[0])


def test_coning_drift_single_and_two_sample():
    """Classical coning, half-angle 1 deg, Omega h = 0.1 (h = 10 ms, Omega = 10 rad/s), 100 s.

    * Single-sample (one rv2q per sample): the coning within each sample is lost, a drift about
      the cone axis of -Omega (1 - cos a)(1 - sin(Omega h)/(Omega h)) (Savage ch. 7; the
      exact coning rotation per interval is 2 sin^2(a/2)(Omega h - sin Omega h), as in PSINS
      conedrift).
    * Two-sample, 2/3 coefficient, T = 2h: residual drift -a^2 Omega (Omega T)^4 / 960
      (Ignagni 1990 and Qin §9.3 tables; PSINS conedrift: a^2 (Omega h)^(2N+1) N N! /
      (2^(N+1) (2N+1)!!) / (N h) with N = 2 gives the same). Note a^2 = 2 (1 - cos a), so
      written with (1 - cos a) the coefficient is 1/480, not 1/960.
    Both within 10 %; their ratio is 5/(Omega h)^2 = 500 here, asserted > 100. Both are
    leading terms (in a: ~3e-4 relative at 1 deg; in Omega T: ~1e-3 for the two-sample).
    """
    alpha, h = math.radians(1.0), 0.01
    omega = 0.1 / h
    single = coning_run("single-sample", alpha, omega, h, 100.0)
    two = coning_run("two-sample", alpha, omega, h, 100.0)
    x = omega * h
    single_c = -omega * (1.0 - math.cos(alpha)) * (1.0 - math.sin(x) / x)
    two_c = -(alpha**2) * omega * (omega * 2.0 * h) ** 4 / 960.0
    print(f"\nconing drift: single-sample {single:.4e} rad/s (closed form {single_c:.4e}, ratio "
          f"{single / single_c:.5f}); two-sample {two:.4e} rad/s (closed form {two_c:.4e}, ratio "
          f"{two / two_c:.5f}); single/two = {single / two:.1f}")
    assert single / single_c == pytest.approx(1.0, abs=0.10)
    assert two / two_c == pytest.approx(1.0, abs=0.10)
    assert single / two > 100.0
    # the (1 - cos a)/960 form is off by a factor of two: the test tells them apart
    assert two / (-omega * (1.0 - math.cos(alpha)) * (2.0 * x) ** 4 / 960.0) > 1.5


# -- 4. compiled engine, block splitting, vertical channel ------------------------------------------


def maneuvering_record(duration=30.0, ts=TS, seed=1):
    """Increments of an analytic maneuvering flight (turning, climbing, rolling) plus sensor errors."""
    n = round(duration / ts)
    t = np.arange(n + 1) * ts
    v = np.stack([60.0 * math.sin(HEADING) + 5.0 * np.sin(0.3 * t), 60.0 * math.cos(HEADING) + 8.0 * np.sin(0.2 * t),
                  3.0 * np.sin(0.5 * t)], axis=-1)

    def cumtrapz(y):
        return np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * ts)])

    h = H + cumtrapz(v[:, 2])
    lat = LAT + cumtrapz(v[:, 1] / (R_M + h))
    lon = LON + cumtrapz(v[:, 0] / ((R_N + h) * np.cos(lat)))
    euler = np.stack([0.6 * np.sin(0.7 * t), 0.05 + 0.2 * np.sin(0.4 * t), HEADING + 0.4 * np.sin(0.15 * t)], axis=-1)
    q = att.euler_to_q(euler)
    dth, dv, _ = invert_pairs(lat, lon, h, v, q, np.zeros(3), ts)
    rng = np.random.default_rng(seed)
    dth = dth + np.array([1.0, -2.0, 0.5]) * 0.01 * DEG_H * ts + rng.normal(0.0, 1e-7, dth.shape)
    dv = dv + np.array([1e-4, -5e-5, 2e-4]) * ts + rng.normal(0.0, 1e-5, dv.shape)
    return {"lat": lat, "lon": lon, "h": h, "v": v, "q": q, "dth": dth, "dv": dv,
            "h_ref": h[1:] + rng.normal(0.0, 0.5, n)}


def test_compiled_sins_matches_the_reference():
    """``Sins`` (compiled, two-sample, free vertical) against ``ReferenceSINS`` (numpy, the
    algorithm as written in nav.sins) on 30 s of maneuvering flight with sensor errors: to
    rounding (1e-12 relative on position, velocity and attitude)."""
    r = maneuvering_record()
    sins = Sins(r["lat"][0], r["lon"][0], r["h"][0], r["v"][0], r["q"][0], TS, vertical="free")
    pos, vel, quat = sins.run(r["dth"], r["dv"])
    ref = ReferenceSINS(r["lat"][0], r["lon"][0], r["h"][0], r["v"][0], r["q"][0], TS)
    out = [ref.update(r["dth"][2 * i], r["dth"][2 * i + 1], r["dv"][2 * i], r["dv"][2 * i + 1]) for i in range(pos.shape[0])]
    p_ref = np.array([o[0] for o in out])
    v_ref = np.array([o[1] for o in out])
    q_ref = np.array([o[2] for o in out])
    d_pos = np.abs(pos[:, :2] - p_ref[:, :2]).max()
    d_h = np.abs(pos[:, 2] - p_ref[:, 2]).max()
    d_v = np.abs(vel - v_ref).max()
    d_q = np.abs(quat - q_ref).max()
    print(f"\ncompiled vs reference: lat/lon {d_pos:.1e} rad, h {d_h:.1e} m, v {d_v:.1e} m/s, q {d_q:.1e}")
    assert d_pos < 1e-12 * abs(LON) and d_h < 1e-12 * 1e3 and d_v < 1e-12 * 1e2 and d_q < 1e-13
    # and the comparison is not vacuous: the errors moved the solution away from the truth
    assert np.abs(vel - r["v"][2::2]).max() > 1e-3


@pytest.mark.parametrize("algorithm", ["two-sample", "single-sample"])
def test_run_is_independent_of_how_the_record_is_split(algorithm):
    """Blocks of 1, 3 and 200 increments and the whole record give bit-identical solutions and
    final states (baro loop on, sensor compensation set)."""
    r = maneuvering_record(duration=10.0)
    n = r["dth"].shape[0]

    def run(block):
        s = Sins(r["lat"][0], r["lon"][0], r["h"][0], r["v"][0], r["q"][0], TS, algorithm=algorithm, vertical="baro")
        s.gyro_comp_b = [1e-6, -2e-6, 3e-6]
        s.acc_comp_b = [1e-3, 2e-3, -1e-3]
        outs = [s.run(r["dth"][i:i + block], r["dv"][i:i + block], r["h_ref"][i:i + block]) for i in range(0, n, block)]
        return [np.concatenate([o[k] for o in outs]) for k in range(3)], s.state.copy()

    (whole, state_whole) = run(n)
    assert whole[0].shape[0] == n // 2
    for block in (1, 3, 200):
        got, state = run(block)
        for a, b in zip(got, whole, strict=True):
            assert np.array_equal(a, b), block
        assert np.array_equal(state, state_whole), block


B_VERT = 1e-4  # m/s^2, along the body's up axis (level: the n-frame up)


def test_baro_loop_bounds_the_height_and_estimates_the_bias():
    """Third-order baro loop (tau = 100 s) fed with the true height, vertical accelerometer bias
    nabla = 1e-4 m/s^2, two hours. With the poles at -1/tau the height error is the response
    of 1/(s + 1/tau)^3 to the bias: dh = nabla t^2 exp(-t/tau) / 2 (Widnall & Sinha 1980, the
    loop of nav.sins.baro_loop_gains), peak 2 nabla tau^2 / e^2 = 0.27 m at t = 2 tau, within 3 % of the peak; the height
    error stays below 1 m and vanishes at 2 h. The loop's integrator (state slot ``S_DA``)
    converges to +nabla: it is the estimate of the vertical accelerometer error in the
    n frame (measured - true, m/s^2), subtracted from the vertical acceleration."""
    t, pos, _, _, sins = run_stationary(2.0, nabla_b=[0.0, 0.0, B_VERT], vertical="baro")
    dh = pos[:, 2] - H
    tau = sins.baro_tau_s
    closed = B_VERT * t**2 * np.exp(-t / tau) / 2.0
    da = float(sins.state[K.S_DA])
    print(f"\nbaro loop: peak |dh| {np.abs(dh).max():.4f} m (closed form {closed.max():.4f}), deviation "
          f"{rel_dev(dh, closed):.4f}; dh(2 h) {dh[-1]:+.1e} m; S_DA = {da:.6e} m/s^2 (bias {B_VERT:.1e})")
    assert np.abs(dh).max() < 1.0 and abs(dh[-1]) < 1e-3
    assert rel_dev(dh, closed) < 0.03
    assert da == pytest.approx(B_VERT, rel=1e-3)


def test_free_vertical_channel_diverges_with_the_textbook_time_constant():
    """Unaided vertical channel, same bias, one hour: dh'' = (2 g/R) dh + nabla, so
    dh = nabla tau^2 (cosh(t/tau) - 1) with tau = sqrt(R/(2 g)) = 570 s (T&W ch. 12,
    vertical channel instability). Within 1 % of the peak; the time constant recovered from
    the growth between 30 and 60 min within 1 %; and the error reaches kilometres while the
    baro loop holds it under a metre."""
    t, pos, _, _, _ = run_stationary(1.0, nabla_b=[0.0, 0.0, B_VERT], vertical="free")
    dh = pos[:, 2] - H
    tau = math.sqrt(R_MEAN / (2.0 * G))
    closed = B_VERT * tau**2 * (np.cosh(t / tau) - 1.0)
    i1, i2 = np.searchsorted(t, 1800.0), len(t) - 1
    ratio = dh[i2] / dh[i1]
    lo, hi = 300.0, 1000.0  # solve (cosh(t2/x) - 1)/(cosh(t1/x) - 1) = ratio by bisection
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if (np.cosh(t[i2] / mid) - 1.0) / (np.cosh(t[i1] / mid) - 1.0) > ratio:
            lo = mid
        else:
            hi = mid
    tau_meas = 0.5 * (lo + hi)
    print(f"\nfree vertical channel: dh(1 h) = {dh[-1]:.0f} m (closed form {closed[-1]:.0f}), deviation "
          f"{rel_dev(dh, closed):.4f}; time constant {tau_meas:.1f} s vs sqrt(R/2g) = {tau:.1f} s")
    assert 560.0 < tau < 580.0
    assert rel_dev(dh, closed) < 0.01
    assert tau_meas == pytest.approx(tau, rel=0.01)
    assert dh[-1] > 1000.0
