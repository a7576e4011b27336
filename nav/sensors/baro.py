"""The barometric altimeter: heights with bias, Gauss-Markov drift and noise, the aid of the SINS vertical channel."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .epochs import EpochClock, check_truth, gm_coefficients, gm_steps
from .spec import BaroSpec
from .streams import generator, seed_sequence


@dataclass(frozen=True, eq=False)
class BaroSamples:
    """A block of barometric heights.

    Attributes
    ----------
    t : (m,)
        Sample time (the truth sample's time), s.
    h : (m,)
        Measured height, m (the ellipsoidal height plus the error; the altimeter is taken as
        calibrated to it).
    sigma : (m,)
        1-sigma for the filter's R, m (:attr:`BaroSpec.std_m`).
    err : (m,)
        True error (measured - true), m.
    index : (m,) int
        Row in the truth block.
    """

    t: np.ndarray
    h: np.ndarray
    sigma: np.ndarray
    err: np.ndarray
    index: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @staticmethod
    def concatenate(blocks) -> "BaroSamples":
        blocks = list(blocks)
        if not blocks:
            z = np.zeros(0)
            return BaroSamples(z, z, z, z, np.zeros(0, np.int64))
        return BaroSamples(**{f.name: np.concatenate([getattr(b, f.name) for b in blocks])
                              for f in dataclasses.fields(BaroSamples)})


class BaroAltimeter:
    """Stateful barometric altimeter: ``h_meas = h + bias + markov + noise`` at its rate.

    This is the height aid that damps the SINS vertical channel (an unaided one diverges with
    the time constant ``sqrt(R / (2 g))``, about 570 s).

    Parameters
    ----------
    spec : BaroSpec
    rng : int, numpy.random.SeedSequence or numpy.random.Generator
        Seed: constants (2 deviates: turn-on bias, initial Markov state) and 2 per sample.
    """

    def __init__(self, spec: BaroSpec, rng):
        if not isinstance(spec, BaroSpec):
            raise TypeError(f"BaroAltimeter: spec must be a BaroSpec, not {type(spec).__name__}")
        self.spec = spec
        const_ss, s_ss = seed_sequence(rng).spawn(2)
        z0 = generator(const_ss).standard_normal(2)
        self._rng = generator(s_ss)
        self.bias = spec.bias_m + spec.bias_sigma_m * z0[0]
        self._x = np.array([spec.markov_sigma_m * z0[1]])
        self._clock = EpochClock(spec.rate_hz, spec.epoch_offset_s, "BaroAltimeter")
        self._t_prev = None
        self.n_samples = 0

    def process(self, t, h) -> BaroSamples:
        """Heights for the output epochs in a block of truth samples.

        Parameters
        ----------
        t : (n,)
            Truth time, s, non-decreasing within and across calls.
        h : (n,)
            True ellipsoidal height, m.

        Returns
        -------
        BaroSamples
            One row per output epoch in the block; chunk-independent like :class:`GnssReceiver`.
        """
        t, h = check_truth("BaroAltimeter.process", t, ("h", h, ()))
        idx = self._clock.select(t)
        m = idx.size
        if m == 0:
            return BaroSamples.concatenate([])
        tf = t[idx]
        z = self._rng.standard_normal((m, 2))
        prev = tf[0] if self._t_prev is None else self._t_prev
        dt = np.diff(np.concatenate([[prev], tf]))
        a, c = gm_coefficients([self.spec.markov_sigma_m], [self.spec.markov_tau_s], dt)
        xs = np.empty((m, 1))
        gm_steps(self._x, a, c, np.ascontiguousarray(z[:, 1:2]), xs)
        self._t_prev = float(tf[-1])
        self.n_samples += m
        err = self.bias + xs[:, 0] + self.spec.noise_m * z[:, 0]
        return BaroSamples(t=tf, h=h[idx] + err, sigma=np.full(m, self.spec.std_m), err=err, index=idx)
