"""The BDII (BeiDou) / GNSS receiver: position and velocity fixes from the truth trajectory."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .. import earth
from ..tomlcheck import Checker
from .epochs import EpochClock, check_truth, gm_coefficients, gm_steps, in_intervals
from .spec import GnssSpec, SensorSpecError, to_intervals
from .streams import generator, seed_sequence


@dataclass(frozen=True, eq=False)
class GnssFixes:
    """A block of receiver fixes (one row per epoch, outage epochs included and flagged).

    Attributes
    ----------
    t : (m,)
        Fix time (the truth sample's time), s.
    lat, lon, h : (m,)
        Measured geodetic latitude, longitude (rad) and ellipsoidal height (m); NaN at outage
        epochs.
    v_n : (m, 3)
        Measured ENU velocity, m/s; NaN at outage epochs.
    sigma_pos_n : (m, 3)
        Position error 1-sigma to use as the filter's R, ENU, m (total: white and Markov).
    sigma_vel_n : (m, 3)
        Velocity error 1-sigma, ENU, m/s.
    valid : (m,) bool
        False at epochs inside an outage.
    err_pos_n, err_vel_n : (m, 3)
        True errors (measured - true), ENU, m and m/s (defined at outage epochs too: the
        receiver's error processes keep running).
    index : (m,) int
        Row of each fix in the truth block that was passed to :meth:`GnssReceiver.process`.
    """

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    h: np.ndarray
    v_n: np.ndarray
    sigma_pos_n: np.ndarray
    sigma_vel_n: np.ndarray
    valid: np.ndarray
    err_pos_n: np.ndarray
    err_vel_n: np.ndarray
    index: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def select(self, mask) -> "GnssFixes":
        """The fixes where ``mask`` (bool (m,) or indices) selects."""
        return GnssFixes(**{f.name: getattr(self, f.name)[mask] for f in dataclasses.fields(self)})

    def valid_only(self) -> "GnssFixes":
        """The fixes outside outages."""
        return self.select(self.valid)

    @staticmethod
    def concatenate(blocks) -> "GnssFixes":
        """Concatenate blocks in time order (``index`` keeps each block's own rows)."""
        blocks = list(blocks)
        if not blocks:
            return _empty_fixes()
        return GnssFixes(**{f.name: np.concatenate([getattr(b, f.name) for b in blocks])
                            for f in dataclasses.fields(GnssFixes)})


def _empty_fixes() -> GnssFixes:
    z1, z3 = np.zeros(0), np.zeros((0, 3))
    return GnssFixes(z1, z1, z1, z1, z3, z3, z3, np.zeros(0, bool), z3, z3, np.zeros(0, np.int64))


class GnssReceiver:
    """Stateful BDII/GNSS receiver: position and velocity fixes from the truth trajectory.

    At each epoch the error (ENU) is ``white + markov``, the white parts independent from fix to
    fix, the Gauss-Markov parts propagated exactly over the actual time since the previous
    epoch (``x+ = exp(-dt/tau) x + sigma sqrt(1 - exp(-2 dt/tau)) w``; they start stationary).
    Position errors in metres become ``lat + dN/(R_M + h)``, ``lon + dE/((R_N + h) cos lat)``,
    ``h + dU`` (:func:`nav.earth.radii` at the true position). No lever arm, no latency.

    Parameters
    ----------
    spec : GnssSpec
    rng : int, numpy.random.SeedSequence or numpy.random.Generator
        Seed of the receiver's streams: constants (6 deviates, initial Markov states) and
        12 deviates per epoch (outage epochs included, so outages do not change the other
        fixes' errors).
    outages : sequence of (start_s, end_s), optional
        Overrides ``spec.outages_s``.
    """

    def __init__(self, spec: GnssSpec, rng, *, outages=None):
        if not isinstance(spec, GnssSpec):
            raise TypeError(f"GnssReceiver: spec must be a GnssSpec, not {type(spec).__name__}")
        self.spec = spec
        if outages is None:
            self.outages = spec.outages_s
        else:
            self.outages = to_intervals(outages, Checker("GnssReceiver", SensorSpecError), "outages")
        const_ss, fix_ss = seed_sequence(rng).spawn(2)
        z0 = generator(const_ss).standard_normal(6)
        self._rng = generator(fix_ss)
        self._msigma = np.concatenate([spec.pos_markov_sigma_m, spec.vel_markov_sigma_m_s])
        self._mtau = np.concatenate([spec.pos_markov_tau_s, spec.vel_markov_tau_s])
        self._x = self._msigma * z0
        self._wsigma = np.concatenate([spec.pos_sigma_m, spec.vel_sigma_m_s])
        self._clock = EpochClock(spec.rate_hz, spec.epoch_offset_s, "GnssReceiver")
        self._t_fix = None
        self.n_fixes = 0

    def process(self, t, lat, lon, h, v_n) -> GnssFixes:
        """Fixes for the epochs that fall in a block of truth samples.

        Parameters
        ----------
        t : (n,)
            Truth time, s, non-decreasing within and across calls.
        lat, lon, h : (n,)
            True geodetic latitude, longitude (rad) and ellipsoidal height (m).
        v_n : (n, 3)
            True ENU velocity, m/s.

        Returns
        -------
        GnssFixes
            One row per epoch in the block (possibly none). Blocks may be split anywhere: the
            concatenated fixes equal those of one call.
        """
        t, lat, lon, h, v_n = check_truth("GnssReceiver.process", t, ("lat", lat, ()), ("lon", lon, ()),
                                           ("h", h, ()), ("v_n", v_n, (3,)))
        idx = self._clock.select(t)
        m = idx.size
        if m == 0:
            return _empty_fixes()
        tf = t[idx]
        z = self._rng.standard_normal((m, 12))
        prev = tf[0] if self._t_fix is None else self._t_fix
        dt = np.diff(np.concatenate([[prev], tf]))
        a, c = gm_coefficients(self._msigma, self._mtau, dt)
        xs = np.empty((m, 6))
        gm_steps(self._x, a, c, np.ascontiguousarray(z[:, [3, 4, 5, 9, 10, 11]]), xs)
        self._t_fix = float(tf[-1])
        self.n_fixes += m
        err_pos = self._wsigma[:3] * z[:, 0:3] + xs[:, :3]
        err_vel = self._wsigma[3:] * z[:, 6:9] + xs[:, 3:]
        lat_t, h_t = lat[idx], h[idx]
        R_M, R_N = earth.radii(lat_t)
        valid = ~in_intervals(tf, self.outages)
        nan = np.where(valid, 1.0, np.nan)
        lat_m = (lat_t + err_pos[:, 1] / (R_M + h_t)) * nan
        lon_m = (lon[idx] + err_pos[:, 0] / ((R_N + h_t) * np.cos(lat_t))) * nan
        h_m = (h_t + err_pos[:, 2]) * nan
        v_m = (v_n[idx] + err_vel) * nan[:, None]
        return GnssFixes(
            t=tf, lat=lat_m, lon=lon_m, h=h_m, v_n=v_m,
            sigma_pos_n=np.broadcast_to(self.spec.pos_std_m, (m, 3)).copy(),
            sigma_vel_n=np.broadcast_to(self.spec.vel_std_m_s, (m, 3)).copy(),
            valid=valid, err_pos_n=err_pos, err_vel_n=err_vel, index=idx,
        )
