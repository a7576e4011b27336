"""Initial navigation errors: one realization of an :class:`InitialErrorSpec`, applied to the true initial state."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .. import attitude as att
from .. import earth
from .spec import InitialErrorSpec
from .streams import generator, seed_sequence


class PerturbedState(NamedTuple):
    """An initial navigation state with errors, and those errors in the filter's terms."""

    lat: float
    """Computed latitude, rad."""
    lon: float
    """Computed longitude, rad."""
    h: float
    """Computed height, m."""
    v_n: np.ndarray
    """(3,) computed ENU velocity, m/s."""
    q_nb: np.ndarray
    """(4,) computed attitude ``q_n'b``."""
    phi: np.ndarray
    """(3,) attitude error, ENU, rad: ``C_n'b = exp(-[phi x]) C_nb`` (first order ``(I - [phi x]) C_nb``)."""
    dv_n: np.ndarray
    """(3,) velocity error (computed - true), m/s."""
    dlat: float
    """Latitude error, rad."""
    dlon: float
    """Longitude error, rad."""
    dh: float
    """Height error, m."""


@dataclass(frozen=True, eq=False)
class InitialErrors:
    """One realization of initial navigation errors (computed - true).

    Attributes
    ----------
    d_euler : (3,)
        (roll, pitch, heading) errors, rad.
    dv_n : (3,)
        ENU velocity error, m/s.
    dpos_n : (3,)
        Position error, East, North, Up metres.
    """

    d_euler: np.ndarray
    dv_n: np.ndarray
    dpos_n: np.ndarray

    def apply(self, lat, lon, h, v_n, q_nb) -> PerturbedState:
        """The computed (erroneous) initial state from the true one.

        Parameters
        ----------
        lat, lon, h : float
            True position (rad, rad, m).
        v_n : (3,)
            True ENU velocity, m/s.
        q_nb : (4,)
            True attitude quaternion (wxyz).

        Returns
        -------
        PerturbedState
            Euler angles of ``q_nb`` plus ``d_euler`` give ``q_n'b``; ``v_n + dv_n``;
            ``lat + dN/(R_M + h)``, ``lon + dE/((R_N + h) cos lat)``, ``h + dU``; and the
            errors as the filter's states (``phi``, ``dv_n``, ``dlat, dlon, dh``).
        """
        lat, lon, h = float(lat), float(lon), float(h)
        q_nb = att.q_normalize(np.asarray(q_nb, dtype=float))
        euler = att.q_to_euler(q_nb)
        q2 = att.euler_to_q(euler + self.d_euler)
        phi = -att.q_to_rv(att.q_mult(q2, att.q_conj(q_nb)))
        R_M, R_N = earth.radii(lat)
        dlat = float(self.dpos_n[1] / (R_M + h))
        dlon = float(self.dpos_n[0] / ((R_N + h) * math.cos(lat)))
        dh = float(self.dpos_n[2])
        v = np.asarray(v_n, dtype=float) + self.dv_n
        return PerturbedState(lat + dlat, lon + dlon, h + dh, v, q2, phi, self.dv_n.copy(), dlat, dlon, dh)


def draw_initial_errors(spec: InitialErrorSpec, rng) -> InitialErrors:
    """Draw one realization of the initial errors of ``spec``.

    Parameters
    ----------
    spec : InitialErrorSpec
    rng : int, numpy.random.SeedSequence or numpy.random.Generator
        Seed (see :func:`sensor_seed` with ``"initial"``); 9 deviates are always drawn
        (Euler, velocity, position), so the realization of one part does not depend on whether
        the others are random.

    Returns
    -------
    InitialErrors
        Fixed values plus sigma times unit normals.
    """
    z = generator(seed_sequence(rng)).standard_normal(9)
    return InitialErrors(
        d_euler=spec.euler_rad + spec.euler_sigma_rad * z[0:3],
        dv_n=spec.vel_n_m_s + spec.vel_sigma_m_s * z[3:6],
        dpos_n=spec.pos_n_m + spec.pos_sigma_m * z[6:9],
    )
