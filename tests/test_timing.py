"""Recorded IMU timing (nav.timing): jittered, gappy increments onto the uniform grid."""

import numpy as np
import pytest

from flightnav.nav.timing import PASS_RUN, RATE_TOLERANCE, Regularizer, TimingError, nominal_rate_hz, regular

TS = 0.01  # 100 Hz
W = np.array([0.1, -0.2, 0.05])  # rad/s
A = np.array([1.0, 2.0, -9.8])  # m/s^2


def jittered(n, seed, jitter_s=2e-3, drop=0.01, ts=TS):
    """Times of a 1/ts IMU with uniform +-jitter_s timestamps and a fraction ``drop`` of rows lost."""
    rng = np.random.default_rng(seed)
    t = (np.arange(n) + 1) * ts + rng.uniform(-jitter_s, jitter_s, n)
    keep = rng.random(n) >= drop
    keep[:2] = keep[-1] = True
    return t[keep]


def intervals(t, ts=TS, gap_factor=1.5):
    """Each row's interval (start, end) under the documented model: a row after a gap covers only its nominal ts."""
    prev = np.concatenate([[t[0] - ts], t[:-1]])
    start = np.where(t - prev > gap_factor * ts, t - ts, prev)
    return start, t


def push_blocks(reg, t, dth, dv, sizes):
    out, i, k = [], 0, 0
    while i < len(t):
        n = int(sizes[k % len(sizes)])
        out.append(reg.push(t[i:i + n], dth[i:i + n], dv[i:i + n]))
        i, k = i + n, k + 1
    return [np.concatenate([o[q] for o in out]) for q in range(3)]


def test_constant_rate_regrids_to_the_exact_uniform_increments():
    t = jittered(6000, 1)
    s, e = intervals(t)
    assert np.count_nonzero(np.diff(t) > 1.5 * TS) > 30  # the drops are there
    reg = Regularizer(100.0, t[0] - TS)
    tg, dth, dv = reg.push(t, W * (e - s)[:, None], A * (e - s)[:, None])
    assert len(tg) == int((t[-1] - (t[0] - TS)) // TS)  # every grid interval the record covers
    np.testing.assert_allclose(tg, t[0] - TS + (np.arange(len(tg)) + 1) * TS, rtol=0, atol=1e-12)
    # closed form: rate * ts, to the rounding of the timestamps (t ~ 60 s: 7e-15 s of 0.01 s)
    np.testing.assert_allclose(dth, np.broadcast_to(W * TS, dth.shape), rtol=1e-12, atol=0)
    np.testing.assert_allclose(dv, np.broadcast_to(A * TS, dv.shape), rtol=1e-12, atol=0)
    assert reg.report().resampled


def _sine(t, amp, om, ph):
    """Rate amp sin(om t + ph) per axis and its closed-form integral."""
    return amp * np.sin(om * t[:, None] + ph), -amp / om * np.cos(om * t[:, None] + ph)


@pytest.mark.parametrize("drop", [0.0, 0.01])
def test_sinusoidal_rate_error_is_bounded_by_the_second_order_term(drop):
    amp, om, ph = np.array([1.0, 0.5, 2.0]), 2 * np.pi * 2.0, np.array([0.0, 1.0, 2.0])
    t = jittered(3000, 2, drop=drop)
    s, e = intervals(t)
    _, F = _sine(np.concatenate([s, e]), amp, om, ph)
    inc = F[len(s):] - F[:len(s)]  # the recorded increments: exact integrals over each row's interval
    reg = Regularizer(100.0, t[0] - TS)
    tg, dth, _ = reg.push(t, inc, inc)
    _, Fg = _sine(np.concatenate([[t[0] - TS], tg]), amp, om, ph)
    err = np.abs(dth - np.diff(Fg, axis=0))
    # Constant rate within a piece of length L and centre c, cut at g: for w = w(c) + w'(c)(t - c) + R,
    # |R| <= M2 (t - c)^2 / 2, the part before g is off by E = w'(c)/2 ((L/2)^2 - (g - c)^2) + r, |r| <= M2 L^3/4.
    # A grid increment is E(g1) - E(g0); the two leading terms have the sign of w' and lie in [0, w' L^2/8], so
    # |E(g1) - E(g0)| <= M1 L^2/8 + |w'(c1) - w'(c0)| L^2/8 + 2 |r|, with |c1 - c0| <= ts + L.
    M1, M2 = amp * om, amp * om**2
    L = np.max(e - s)
    bound = base = M1 * L**2 / 8 + M2 * (TS + L) * L**2 / 8 + M2 * L**3 / 2
    gaps = np.flatnonzero(np.diff(t) > 1.5 * TS) + 1
    if drop:
        # a bridge B = (t_{k-1}, t_k - ts] at the mean of the neighbours' mean rates r_j: with
        # r_j = w(c_B) + w'(c_B)(c_j - c_B) + w''(.)(c_j - c_B)^2/2 + w'' L_j^2/24, for linear w it is off by
        # w' (ts - L_{k-1})/4, and the curvature adds M2 [((c_{k-1} - c_B)^2 + (c_k - c_B)^2)/4 + (L_{k-1}^2 + ts^2 + 2 L_B^2)/48]
        LB = (t[gaps] - TS) - t[gaps - 1]
        Lp = (e - s)[gaps - 1]
        curv = ((Lp + LB) ** 2 + (LB + TS) ** 2) / 16 + (Lp**2 + TS**2 + 2 * LB**2) / 48
        bound = bound + np.max(LB[:, None] * (M1 * np.abs(TS - Lp)[:, None] / 4 + M2 * curv[:, None]), axis=0)
        assert gaps.size > 10
    assert np.all(err <= bound)
    # the bound is the size of the error, not a vacuous one; a dropped sample costs a second-order error
    # (a lost integral would be amp ts, 60 times more)
    assert np.all(err.max(axis=0) > 0.25 * base) and np.all(err.max(axis=0) < 1.5 * base)
    assert np.all(err.max(axis=0) < 0.03 * amp * TS)


def test_regular_input_passes_through_bit_for_bit():
    rng = np.random.default_rng(3)
    for t0, rate in ((0.0, 200.0), (12345.0, 100.0)):
        n = 20000
        t = t0 + (np.arange(n) + 1) / rate
        dth, dv = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
        reg = Regularizer(rate, t0)
        tg, a, b = reg.push(t, dth, dv)
        assert np.array_equal(a, dth) and np.array_equal(b, dv)
        np.testing.assert_allclose(tg, t, rtol=0, atol=1e-9)
        rep = reg.report()
        assert not rep.resampled and rep.gaps == 0 and rep.grid_samples == n and rep.median_interval_s == pytest.approx(1 / rate)
        assert "passed through" in rep.line()
        assert regular(t, 1 / rate) and nominal_rate_hz(t) == pytest.approx(rate, rel=1e-9)
        # in blocks too, and a start inside the record drops the earlier rows and passes the rest
        got = push_blocks(Regularizer(rate, t0), t, dth, dv, [1, 7, 500, 3])
        assert np.array_equal(got[1], dth) and np.array_equal(got[2], dv)
        reg = Regularizer(rate, t[99])
        tg, a, _ = reg.push(t, dth, dv)
        assert np.array_equal(a, dth[100:]) and reg.report().dropped == 100


def test_a_nearly_regular_record_passes_but_jitter_does_not():
    rng = np.random.default_rng(4)
    n = 5000
    t = (np.arange(n) + 1) * TS
    dth = rng.standard_normal((n, 3))
    quiet = t + rng.uniform(-0.5, 0.5, n) * RATE_TOLERANCE * TS  # within the tolerance: untouched
    assert regular(quiet, TS)
    assert np.array_equal(Regularizer(100.0, 0.0).push(quiet, dth, dth)[1], dth)
    noisy = t + rng.uniform(-2e-3, 2e-3, n)
    assert not regular(noisy, TS)
    out = Regularizer(100.0, 0.0).push(noisy, dth, dth)[1]
    m = min(len(out), n)
    assert np.count_nonzero(np.all(out[:m] == dth[:m], axis=1)) < PASS_RUN  # no row passes by chance past the first


@pytest.mark.parametrize("seed", [5, 6])
def test_block_split_does_not_change_the_output(seed):
    rng = np.random.default_rng(seed)
    t = jittered(4000, seed)
    t[2500:] = (np.arange(2500, 2500 + t[2500:].size) + 1) * TS + 0.5  # a regular stretch after a 0.5 s step
    dth, dv = rng.standard_normal((t.size, 3)), rng.standard_normal((t.size, 3))
    one = Regularizer(100.0, 0.003)
    whole = one.push(t, dth, dv)
    for sizes in (rng.integers(1, 40, 200), [1], [2, 1, 333]):
        many = Regularizer(100.0, 0.003)
        got = push_blocks(many, t, dth, dv, sizes)
        for a, b in zip(whole, got, strict=True):
            assert np.array_equal(a, b)
        r1, r2 = one.report(), many.report()
        assert (r1.samples, r1.grid_samples, r1.gaps, r1.longest_gap_s, r1.median_interval_s) == \
               (r2.samples, r2.grid_samples, r2.gaps, r2.longest_gap_s, r2.median_interval_s)
        assert r1.jitter_rms_s == pytest.approx(r2.jitter_rms_s, rel=1e-12)


def test_gap_report_numbers_are_exact():
    n = 400
    t = (np.arange(n) + 1) * TS
    lost = [10, 20, 21, 50, 51, 52]  # one, two and three samples in a row
    t = np.delete(t, lost)
    inc = np.ones((t.size, 3)) * TS
    reg = Regularizer(100.0, 0.0)
    tg, dth, _ = reg.push(t, inc, inc)
    rep = reg.report()
    assert rep.samples == n - 6 and rep.grid_samples == n and rep.gaps == 3 and rep.dropped == 0
    assert rep.longest_gap_s == pytest.approx(4 * TS, rel=1e-12)
    assert rep.bridged_s == pytest.approx(6 * TS, rel=1e-12)
    assert rep.jitter_rms_s < 1e-15 and rep.median_interval_s == pytest.approx(TS, rel=1e-12)
    assert rep.resampled and "3 gaps (longest 0.04 s, 0.06 s bridged)" in rep.line()
    # the bridged rows are the neighbours' rate: the constant 1 rad/s record stays exact
    np.testing.assert_allclose(dth, TS, rtol=1e-12)


def test_non_monotonic_times_name_the_row():
    t = (np.arange(20) + 1) * TS
    t[7] = t[6]
    z = np.zeros((20, 3))
    with pytest.raises(TimingError, match=r"IMU row 7: time 0\.07 s is not after the previous row's 0\.07 s; sort the log"):
        Regularizer(100.0, 0.0).push(t, z, z)
    reg = Regularizer(100.0, 0.0)
    reg.push(t[:5], z[:5], z[:5])
    with pytest.raises(TimingError, match="IMU row 5: "):
        reg.push(t[3:10], z[3:10], z[3:10])
    t[7] = np.nan
    with pytest.raises(TimingError, match="IMU row 7: time is nan"):
        Regularizer(100.0, 0.0).push(t, z, z)


def test_bad_setup_is_one_line():
    z = np.zeros((3, 3))
    with pytest.raises(TimingError, match="after the grid start"):
        Regularizer(100.0, 0.0).push(np.array([1.0, 1.01, 1.02]), z, z)
    with pytest.raises(TimingError, match="shapes"):
        Regularizer(100.0, 0.0).push(np.array([0.01, 0.02]), z, z)
    with pytest.raises(TimingError, match="rate"):
        Regularizer(0.0, 0.0)
    with pytest.raises(TimingError, match="at least two"):
        nominal_rate_hz([1.0])
