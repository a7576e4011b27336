"""flightnav navigation core: Earth model, attitude math, SINS, sensor models, filters.

``nav`` never imports jsbsim, pygame or rerun. Everything here is SI (metres, seconds,
radians, m/s, m/s^2, rad/s) unless a name carries a unit suffix.

Conventions (written once, used everywhere)
-------------------------------------------
Frames
    ``i``  inertial (Earth-centred, non-rotating).
    ``e``  Earth-centred Earth-fixed (WGS-84), rotating at ``OMEGA_IE`` about its z axis.
    ``n``  local-level navigation frame, **East-North-Up** (x east, y north, z up), tangent to
           the WGS-84 ellipsoid at the geodetic latitude, as in the paper (docs/paper.md).
    ``b``  body frame, **Right-Forward-Up** (x out of the right wing, y out of the nose,
           z up through the canopy), the usual companion of ENU in the strapdown literature
           (Qin Yongyuan, *Inertial Navigation*, 2nd ed., 2014, §9; Yan Gongmin's PSINS).
           An aircraft flying level, wings level, heading north has ``C_nb = I``.
           JSBSim's body frame is Forward-Right-Down; ``flightmodel`` converts at its edge:
           ``x_RFU = [y_FRD, x_FRD, -z_FRD]``.

Names carry their frames: ``v_n`` (velocity of the body relative to the Earth, resolved in n),
``f_ib_b`` or ``f_b`` (specific force, resolved in b), ``omega_ib_b`` (angular rate of b
relative to i, resolved in b), ``omega_ie_n`` (Earth rate in n), ``omega_en_n`` (transport
rate), ``omega_in_n = omega_ie_n + omega_en_n``, ``dtheta_b`` / ``dv_b`` (angle and velocity
increments over one IMU interval, integrals of ``omega_ib_b`` and ``f_b`` in the moving body
frame).

Direction cosine matrices
    ``C_nb`` takes a vector resolved in b to the same vector resolved in n:
    ``x_n = C_nb @ x_b``; ``C_bn = C_nb.T``.

Quaternions
    Hamilton convention, scalar first, **wxyz**, ``q_nb`` represents ``C_nb``
    (``x_n = q_nb ⊗ x_b ⊗ q_nb*``); products compose like the matrices
    (``q_na = q_nb ⊗ q_ba``). Kept normalized with a non-negative scalar part when a
    unique sign is needed.

Rotation vectors
    ``phi`` with ``exp([phi x]) = C``: ``rv2q(phi)`` / ``q2rv(q)``; small-angle series are
    used below 1e-8 rad so nothing divides by a vanishing angle.

Euler angles
    ``(roll, pitch, heading)`` in radians, sequence z-x-y from n to b (the "3-1-2" of the
    Chinese literature): rotate about up by ``-heading``, then about the new right axis by
    ``pitch``, then about the new forward axis by ``roll``::

        C_nb = Rz(-heading) @ Rx(pitch) @ Ry(roll)

    where ``Rx, Ry, Rz`` are active rotations (counter-clockwise by the angle, seen from the
    tip of the axis), e.g. ``Rz(a) = [[cos a, -sin a, 0], [sin a, cos a, 0], [0, 0, 1]]``.

    ``heading`` is the true heading, clockwise from north, in ``[0, 2 pi)``; ``pitch`` is nose
    up positive in ``[-pi/2, pi/2]``; ``roll`` is right wing down positive in ``(-pi, pi]``.
    They equal JSBSim's ``psi``, ``theta`` and ``phi``.

Position
    Geodetic latitude ``lat`` (rad, north positive), longitude ``lon`` (rad, east positive),
    height ``h`` above the WGS-84 ellipsoid (m).

Error states (the 15-state filter, nav/errorstate.py; signs fixed here)
    ``phi`` attitude error: the computed n frame ``n'`` is rotated from the true n frame by
    ``phi`` (``C_n'n = I - [phi x]``, so ``C_n'b = (I - [phi x]) C_nb``);
    ``dv_n = v_computed - v_true``; ``dlat, dlon, dh = computed - true``;
    gyro error ``eps_b`` and accelerometer error ``nabla_b`` = measured - true.
    Blocks are named ``ATT, VEL, POS, GYRO, ACC`` (slices, see ``nav.errorstate`` when it
    exists); never address them by number.
"""

__all__ = ["earth", "attitude"]
