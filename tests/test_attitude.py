"""Attitude math: one convention (nav/__init__.py), checked by round trips and sign cases."""

import numpy as np
import pytest
from scipy.linalg import expm

from flightnav.nav import attitude as att

RNG = np.random.default_rng(7)


def _random_euler(n):
    return np.c_[RNG.uniform(-np.pi, np.pi, n), RNG.uniform(-1.5, 1.5, n), RNG.uniform(0, 2 * np.pi, n)]


def test_sign_cases():
    nose, right, up = np.array([0, 1.0, 0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    # heading 90 deg: the nose points east
    assert np.allclose(att.euler_to_dcm([0, 0, np.pi / 2]) @ nose, [1, 0, 0])
    # pitch up 30 deg: the nose gains an up component
    assert (att.euler_to_dcm([0, np.radians(30), 0]) @ nose)[2] == pytest.approx(0.5)
    # roll right 30 deg: the right wing goes down
    assert (att.euler_to_dcm([np.radians(30), 0, 0]) @ right)[2] == pytest.approx(-0.5)
    # level, north: identity
    assert np.allclose(att.euler_to_dcm([0, 0, 0]), np.eye(3))
    assert np.allclose(att.euler_to_dcm([0.3, 0.2, 1.0]) @ up, att.q_rotate(att.euler_to_q([0.3, 0.2, 1.0]), up))


def test_round_trips():
    e = _random_euler(500)
    C = att.euler_to_dcm(e)
    assert np.allclose(np.einsum("nij,nkj->nik", C, C), np.eye(3), atol=1e-14)
    assert np.allclose(np.linalg.det(C), 1.0)
    assert np.allclose(att.dcm_to_euler(C), e, atol=1e-12)
    q = att.dcm_to_q(C)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0) and np.all(q[:, 0] >= 0)
    assert np.allclose(att.q_to_dcm(q), C, atol=1e-14)
    assert np.allclose(att.q_to_dcm(att.euler_to_q(e)), C, atol=1e-14)
    assert np.allclose(att.q_to_euler(q), e, atol=1e-12)


def test_quaternion_product_composes_like_dcms():
    q1 = att.euler_to_q(_random_euler(50))
    q2 = att.euler_to_q(_random_euler(50))
    C12 = np.einsum("nij,njk->nik", att.q_to_dcm(q1), att.q_to_dcm(q2))
    assert np.allclose(att.q_to_dcm(att.q_mult(q1, q2)), C12, atol=1e-14)
    assert np.allclose(att.q_mult(q1, att.q_conj(q1)), [1, 0, 0, 0], atol=1e-15)


def test_rotation_vectors():
    phi = RNG.normal(0, 1, (300, 3))
    phi = phi[np.linalg.norm(phi, axis=1) < 3.0]
    assert np.allclose(att.q_to_rv(att.rv_to_q(phi)), phi, atol=1e-13)
    for p in phi[:5]:
        assert np.allclose(att.rv_to_dcm(p), expm(att.skew(p)), atol=1e-14)
    tiny = RNG.normal(0, 1e-11, (20, 3))  # series branch: no division by a vanishing angle
    assert np.allclose(att.q_to_rv(att.rv_to_q(tiny)), tiny, rtol=1e-10, atol=0)
    assert np.all(np.isfinite(att.q_to_rv(np.array([1.0, 0, 0, 0]))))
    # a rotation about up by +a turns north towards west: heading decreases by a
    C = att.rv_to_dcm([0, 0, 0.1])
    assert att.dcm_to_euler(C)[2] == pytest.approx(2 * np.pi - 0.1)


def test_skew_is_cross():
    a, b = RNG.normal(size=3), RNG.normal(size=3)
    assert np.allclose(att.skew(a) @ b, np.cross(a, b))


def test_attitude_error_angle():
    q = att.euler_to_q([0.1, 0.2, 0.3])
    dq = att.rv_to_q([1e-6, -2e-6, 3e-6])
    assert att.attitude_error_rad(att.q_mult(q, dq), q) == pytest.approx(np.sqrt(14) * 1e-6, rel=1e-6)
