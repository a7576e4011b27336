"""Attitude math: quaternions (wxyz), DCMs, Euler angles, rotation vectors.

Conventions are those of :mod:`nav` (Hamilton, scalar first, ``q_nb`` represents ``C_nb``;
Euler ``C_nb = Rz(-heading) Rx(pitch) Ry(roll)``). Every function takes one item or a stack:
``(3,)``/``(n, 3)`` vectors, ``(4,)``/``(n, 4)`` quaternions, ``(3, 3)``/``(n, 3, 3)`` DCMs.

Sources: Savage, *Strapdown Analytics*, 2nd ed., §3.2.2 (rotation vector to quaternion);
Qin Yongyuan, *Inertial Navigation*, 2nd ed., §9.1 and appendix B (3-1-2 Euler angles).
"""

from __future__ import annotations

import numpy as np

#: Below this angle (rad) the rotation-vector functions use their Taylor series.
SMALL_ANGLE = 1e-8


def skew(v):
    """Cross-product matrix ``[v x]`` with ``skew(a) @ b == cross(a, b)``; (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape + (3,))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def q_mult(p, q):
    """Hamilton product ``p ⊗ q`` of wxyz quaternions, (..., 4)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def q_conj(q):
    """Conjugate (the inverse of a unit quaternion), (..., 4)."""
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def q_normalize(q):
    """Unit quaternion with a non-negative scalar part, (..., 4)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0.0, -q, q)


def q_rotate(q, v):
    """Rotate vectors by ``q``: ``C(q) @ v``; q (..., 4), v (..., 3)."""
    return np.einsum("...ij,...j->...i", q_to_dcm(q), v)


def q_to_dcm(q):
    """DCM of a unit quaternion, (..., 4) -> (..., 3, 3)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = w * w + x * x - y * y - z * z
    out[..., 0, 1] = 2.0 * (x * y - w * z)
    out[..., 0, 2] = 2.0 * (x * z + w * y)
    out[..., 1, 0] = 2.0 * (x * y + w * z)
    out[..., 1, 1] = w * w - x * x + y * y - z * z
    out[..., 1, 2] = 2.0 * (y * z - w * x)
    out[..., 2, 0] = 2.0 * (x * z - w * y)
    out[..., 2, 1] = 2.0 * (y * z + w * x)
    out[..., 2, 2] = w * w - x * x - y * y + z * z
    return out


def dcm_to_q(C):
    """Unit quaternion (w >= 0) of a DCM, (..., 3, 3) -> (..., 4).

    Shepperd's method: the largest of the four diagonal combinations is the pivot, so the
    result is accurate for every rotation (Shepperd, J. Guidance Control 1 (3), 1978).
    """
    C = np.asarray(C, dtype=float)
    shape = C.shape[:-2]
    C = C.reshape(-1, 3, 3)
    tr = C[:, 0, 0] + C[:, 1, 1] + C[:, 2, 2]
    cand = np.stack([tr, C[:, 0, 0], C[:, 1, 1], C[:, 2, 2]], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.empty((C.shape[0], 4))
    # pivot w
    m = k == 0
    if m.any():
        s = np.sqrt(1.0 + tr[m]) * 2.0
        c = C[m]
        q[m] = np.stack([0.25 * s, (c[:, 2, 1] - c[:, 1, 2]) / s, (c[:, 0, 2] - c[:, 2, 0]) / s, (c[:, 1, 0] - c[:, 0, 1]) / s], -1)
    m = k == 1
    if m.any():
        c = C[m]
        s = np.sqrt(1.0 + c[:, 0, 0] - c[:, 1, 1] - c[:, 2, 2]) * 2.0
        q[m] = np.stack([(c[:, 2, 1] - c[:, 1, 2]) / s, 0.25 * s, (c[:, 0, 1] + c[:, 1, 0]) / s, (c[:, 0, 2] + c[:, 2, 0]) / s], -1)
    m = k == 2
    if m.any():
        c = C[m]
        s = np.sqrt(1.0 + c[:, 1, 1] - c[:, 0, 0] - c[:, 2, 2]) * 2.0
        q[m] = np.stack([(c[:, 0, 2] - c[:, 2, 0]) / s, (c[:, 0, 1] + c[:, 1, 0]) / s, 0.25 * s, (c[:, 1, 2] + c[:, 2, 1]) / s], -1)
    m = k == 3
    if m.any():
        c = C[m]
        s = np.sqrt(1.0 + c[:, 2, 2] - c[:, 0, 0] - c[:, 1, 1]) * 2.0
        q[m] = np.stack([(c[:, 1, 0] - c[:, 0, 1]) / s, (c[:, 0, 2] + c[:, 2, 0]) / s, (c[:, 1, 2] + c[:, 2, 1]) / s, 0.25 * s], -1)
    return q_normalize(q).reshape(shape + (4,))


def rv_to_q(phi):
    """Quaternion of a rotation vector: ``[cos(|phi|/2), sin(|phi|/2) phi/|phi|]``, (..., 3) -> (..., 4).

    Below ``SMALL_ANGLE`` the series ``[1 - a^2/8, (1/2 - a^2/48) phi]`` is used (Savage eq. 3.2.2.1-8).
    """
    phi = np.asarray(phi, dtype=float)
    a2 = np.einsum("...i,...i->...", phi, phi)
    a = np.sqrt(a2)
    small = a < SMALL_ANGLE
    a_safe = np.where(small, 1.0, a)
    half = 0.5 * a_safe
    c = np.where(small, 1.0 - a2 / 8.0, np.cos(half))
    s = np.where(small, 0.5 - a2 / 48.0, np.sin(half) / a_safe)
    return np.concatenate([c[..., None], s[..., None] * phi], axis=-1)


def q_to_rv(q):
    """Rotation vector of a unit quaternion (the shorter rotation, angle in [0, pi]), (..., 4) -> (..., 3)."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., :1] < 0.0, -q, q)
    w = q[..., 0]
    v = q[..., 1:]
    n = np.linalg.norm(v, axis=-1)
    small = n < 0.5 * SMALL_ANGLE
    ang = 2.0 * np.arctan2(n, w)
    scale = np.where(small, 2.0 / np.where(w == 0.0, 1.0, w), ang / np.where(small, 1.0, n))
    return scale[..., None] * v


def rv_to_dcm(phi):
    """DCM of a rotation vector (Rodrigues), (..., 3) -> (..., 3, 3)."""
    return q_to_dcm(rv_to_q(phi))


def euler_to_dcm(euler):
    """``C_nb`` from ``(roll, pitch, heading)``, rad, (..., 3) -> (..., 3, 3).

    ``C_nb = Rz(-heading) Rx(pitch) Ry(roll)`` (Qin, *Inertial Navigation*, eq. 9.1.6, with
    yaw = -heading).
    """
    euler = np.asarray(euler, dtype=float)
    r, p, h = euler[..., 0], euler[..., 1], euler[..., 2]
    sr, cr, sp, cp, sh, ch = np.sin(r), np.cos(r), np.sin(p), np.cos(p), np.sin(h), np.cos(h)
    out = np.empty(euler.shape[:-1] + (3, 3))
    out[..., 0, 0] = ch * cr + sh * sp * sr
    out[..., 0, 1] = sh * cp
    out[..., 0, 2] = ch * sr - sh * sp * cr
    out[..., 1, 0] = -sh * cr + ch * sp * sr
    out[..., 1, 1] = ch * cp
    out[..., 1, 2] = -sh * sr - ch * sp * cr
    out[..., 2, 0] = -cp * sr
    out[..., 2, 1] = sp
    out[..., 2, 2] = cp * cr
    return out


def dcm_to_euler(C):
    """``(roll, pitch, heading)`` of ``C_nb``, rad, (..., 3, 3) -> (..., 3).

    ``pitch = asin(C[2,1])``, ``roll = atan2(-C[2,0], C[2,2])``,
    ``heading = atan2(C[0,1], C[1,1])`` wrapped to ``[0, 2 pi)``. At pitch = +-90 deg roll
    and heading are not separable and lose precision, as in any Euler extraction; keep
    quaternions or DCMs for computation and Euler angles for display.
    """
    C = np.asarray(C, dtype=float)
    pitch = np.arcsin(np.clip(C[..., 2, 1], -1.0, 1.0))
    roll = np.arctan2(-C[..., 2, 0], C[..., 2, 2])
    heading = np.mod(np.arctan2(C[..., 0, 1], C[..., 1, 1]), 2.0 * np.pi)
    return np.stack([roll, pitch, heading], axis=-1)


def euler_to_q(euler):
    """``q_nb`` from ``(roll, pitch, heading)``, (..., 3) -> (..., 4)."""
    euler = np.asarray(euler, dtype=float)
    r, p, h = 0.5 * euler[..., 0], 0.5 * euler[..., 1], -0.5 * euler[..., 2]
    qz = np.stack([np.cos(h), 0 * h, 0 * h, np.sin(h)], axis=-1)
    qx = np.stack([np.cos(p), np.sin(p), 0 * p, 0 * p], axis=-1)
    qy = np.stack([np.cos(r), 0 * r, np.sin(r), 0 * r], axis=-1)
    return q_normalize(q_mult(q_mult(qz, qx), qy))


def q_to_euler(q):
    """``(roll, pitch, heading)`` of ``q_nb``, (..., 4) -> (..., 3)."""
    return dcm_to_euler(q_to_dcm(q))


def attitude_error_rad(q_est, q_true):
    """Angle of the rotation between two attitudes, rad, (..., 4) -> (...)."""
    return np.linalg.norm(q_to_rv(q_mult(q_conj(q_true), q_est)), axis=-1)
