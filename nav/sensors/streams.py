"""Random streams of the sensor models: one independent, reproducible seed per sensor.

Every stateful model owns its streams, made from an ``rng`` argument (an ``int`` seed, a
:class:`numpy.random.SeedSequence` or a :class:`numpy.random.Generator`); :func:`sensor_seed`
derives one per sensor from a scenario's master seed.
"""

from __future__ import annotations

import numpy as np

#: Stream numbers of :func:`sensor_seed` (fixed: changing them changes every realization).
SENSOR_STREAMS = {"imu": 1, "gnss": 2, "baro": 3, "initial": 4}


def sensor_seed(seed: int, sensor: str) -> np.random.SeedSequence:
    """Independent, reproducible seed of one sensor from a scenario's master seed.

    Parameters
    ----------
    seed : int
        Master seed (>= 0), e.g. ``Scenario.seed``.
    sensor : {"imu", "gnss", "baro", "initial"}

    Returns
    -------
    numpy.random.SeedSequence
        ``SeedSequence([seed, stream])``: the sensors' noises are independent of each other and
        of anything else seeded with the plain master seed, and do not depend on the order in
        which the models are created.
    """
    if sensor not in SENSOR_STREAMS:
        raise ValueError(f"sensor_seed: unknown sensor {sensor!r}; allowed: {', '.join(SENSOR_STREAMS)}")
    return np.random.SeedSequence([int(seed), SENSOR_STREAMS[sensor]])


def seed_sequence(rng) -> np.random.SeedSequence:
    """The :class:`numpy.random.SeedSequence` of a model's ``rng`` argument (int seed, SeedSequence or Generator)."""
    if isinstance(rng, np.random.SeedSequence):
        return rng
    if isinstance(rng, np.random.Generator):
        # deterministic given the generator's state; consumes 4 draws of it
        return np.random.SeedSequence(rng.integers(0, 2**63, size=4, dtype=np.uint64).tolist())
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) and rng >= 0:
        return np.random.SeedSequence(int(rng))
    raise TypeError(f"rng must be a non-negative int seed, a numpy SeedSequence or Generator, not {rng!r}")


def generator(ss: np.random.SeedSequence) -> np.random.Generator:
    """The generator of one stream."""
    # SFC64: the fastest of numpy's bit generators here (normals ~20% faster than PCG64),
    # statistically sound (numpy.random docs)
    return np.random.Generator(np.random.SFC64(ss))
