"""Navigation error metrics: errors against the truth, summary statistics, NEES consistency.

Pure, vectorized array functions (numpy; :func:`nees_band` imports ``scipy.special`` when it
is called). Conventions are those of :mod:`nav`: ENU navigation frame, ``q_nb`` wxyz
Hamilton quaternions, Euler ``(roll, pitch, heading)``, SI units, and

* error = computed - true, for position (``dlat, dlon, dh``), velocity and Euler angles;
* attitude error ``phi`` (rad, resolved in ENU): the computed frame ``n'`` is rotated from the
  true frame by ``phi``, ``C_n'b = (I - [phi x]) C_nb``. Exactly (any size),
  ``C_n'n = C_n'b C_bn = exp(-[phi x])``, i.e. ``phi = q2rv(q_nb_true ⊗ q_nb_est*)``.
  For level flight ``phi_U`` equals the heading error (computed heading - true heading):
  an estimate whose heading is larger by a small ``d`` has ``phi_U = +d``.

Shapes: ``n`` samples; positions ``(n, 3)`` as ``[lat rad, lon rad, h m]`` (the layout of
``nav.kernels.sins_pairs``' ``pos``), velocities ``(n, 3)`` ENU m/s, quaternions ``(n, 4)``.
Single samples ``(3,)``/``(4,)`` work too (leading axes are broadcast).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Sequence

import numpy as np

from . import attitude as att
from . import earth
from .units import ARCSEC

#: Keys of the summary dict of a run, in report order.
SUMMARY_KEYS = (
    "horizontal_position_error_m",
    "vertical_position_error_m",
    "velocity_error_m_s",
    "attitude_error_deg",
)


def wrap_pi(a):
    """Wrap angles to ``[-pi, pi)``, rad, any shape."""
    return np.mod(np.asarray(a, dtype=float) + np.pi, 2.0 * np.pi) - np.pi


# --------------------------------------------------------------------------------------------
# Sample-by-sample errors
# --------------------------------------------------------------------------------------------


def position_error(pos, pos_true):
    """Position error in metres East, North, Up and in arc-seconds.

    The angle differences are scaled with the radii of curvature at the *true* position:
    ``dE = dlon (R_N + h) cos L``, ``dN = dlat (R_M + h)``, ``dU = dh`` (first order in the
    error; at 1 km of error the neglected terms are below 1 mm).

    Parameters
    ----------
    pos : (..., 3) array
        Computed ``[lat, lon, h]``: geodetic latitude and longitude (rad), ellipsoidal height (m).
    pos_true : (..., 3) array
        True ``[lat, lon, h]``, same units.

    Returns
    -------
    d_enu_m : (..., 3) array
        ``[dE, dN, dU]``, m (computed - true). ``dlon`` is wrapped to ``[-pi, pi)`` first,
        so a track across the antimeridian is fine.
    dlat_arcsec, dlon_arcsec : (...) arrays
        Latitude and longitude error, arc-seconds.
    """
    pos = np.asarray(pos, dtype=float)
    pos_true = np.asarray(pos_true, dtype=float)
    lat, h = pos_true[..., 0], pos_true[..., 2]
    dlat = pos[..., 0] - lat
    dlon = wrap_pi(pos[..., 1] - pos_true[..., 1])
    dh = pos[..., 2] - h
    R_M, R_N = earth.radii(lat)
    d_enu = np.stack([dlon * (R_N + h) * np.cos(lat), dlat * (R_M + h), dh], axis=-1)
    return d_enu, dlat / ARCSEC, dlon / ARCSEC


def velocity_error(v_n, v_n_true):
    """Velocity error ``v_n - v_n_true`` (ENU, m/s, ``(..., 3)``) and its norm (m/s, ``(...)``)."""
    dv = np.asarray(v_n, dtype=float) - np.asarray(v_n_true, dtype=float)
    return dv, np.linalg.norm(dv, axis=-1)


def attitude_error_phi(q_nb, q_nb_true):
    """Attitude error vector ``phi`` of a computed attitude against the truth.

    Parameters
    ----------
    q_nb : (..., 4) array
        Computed attitude, unit wxyz quaternion (b to n).
    q_nb_true : (..., 4) array
        True attitude.

    Returns
    -------
    phi : (..., 3) array
        Rad, resolved in ENU, the rotation vector with ``C_n'n = exp(-[phi x])``
        (``C_n'b = (I - [phi x]) C_nb`` to first order, the sign of :mod:`nav`): the computed
        frame is rotated from the true one by ``phi``. Exact for any angle up to pi (the
        shorter rotation); its norm is :func:`nav.attitude.attitude_error_rad`.
    """
    return att.q_to_rv(att.q_mult(q_nb_true, att.q_conj(q_nb)))


def euler_error(q_nb, q_nb_true):
    """Roll, pitch and heading differences (computed - true), rad, ``(..., 3)``.

    Roll and heading differences are wrapped to ``[-pi, pi)`` (so 359.9 deg against 0.1 deg is
    -0.2 deg). Near pitch +-90 deg roll and heading are not separable and their differences are
    meaningless; use ``phi`` there.
    """
    d = att.q_to_euler(q_nb) - att.q_to_euler(q_nb_true)
    d[..., 0] = wrap_pi(d[..., 0])
    d[..., 2] = wrap_pi(d[..., 2])
    return d


@dataclass(frozen=True)
class NavError:
    """Errors of a navigation solution against the truth, sample by sample (computed - true).

    Attributes
    ----------
    d_enu_m : (n, 3)
        Position error East, North, Up, m.
    dlat_arcsec, dlon_arcsec : (n,)
        Latitude and longitude error, arc-seconds.
    horizontal_m : (n,)
        ``hypot(dE, dN)``, m.
    vertical_m : (n,)
        ``dh``, m (signed).
    dv_enu_m_s : (n, 3)
        Velocity error East, North, Up, m/s.
    velocity_m_s : (n,)
        Norm of the 3-D velocity error, m/s.
    phi_rad : (n, 3)
        Attitude error vector in ENU, rad (sign: :func:`attitude_error_phi`).
    d_euler_rad : (n, 3)
        Roll, pitch, heading differences, rad (:func:`euler_error`).
    attitude_rad : (n,)
        Total attitude error angle ``|phi|``, rad.
    """

    d_enu_m: np.ndarray
    dlat_arcsec: np.ndarray
    dlon_arcsec: np.ndarray
    horizontal_m: np.ndarray
    vertical_m: np.ndarray
    dv_enu_m_s: np.ndarray
    velocity_m_s: np.ndarray
    phi_rad: np.ndarray
    d_euler_rad: np.ndarray
    attitude_rad: np.ndarray

    def __len__(self) -> int:
        return int(np.shape(self.horizontal_m)[0]) if np.ndim(self.horizontal_m) else 1

    def slice(self, index) -> "NavError":
        """The same errors at a subset of samples (any numpy index along the first axis)."""
        return NavError(**{f.name: np.asarray(getattr(self, f.name))[index] for f in fields(self)})


def nav_error(pos, v_n, q_nb, pos_true, v_n_true, q_nb_true) -> NavError:
    """All errors of a navigation solution against the truth, sample by sample.

    Parameters
    ----------
    pos : (n, 3)
        Computed ``[lat rad, lon rad, h m]``.
    v_n : (n, 3)
        Computed ENU velocity, m/s.
    q_nb : (n, 4)
        Computed attitude quaternion, wxyz.
    pos_true, v_n_true, q_nb_true
        The truth at the same instants, same shapes and units. (From a flight file:
        ``np.c_[lat_rad, lon_rad, h_m][ends]`` etc.; aligning the samples is the caller's job.)

    Returns
    -------
    NavError
        See :class:`NavError` for the fields and units.
    """
    d_enu, dlat_as, dlon_as = position_error(pos, pos_true)
    dv, dv_norm = velocity_error(v_n, v_n_true)
    phi = attitude_error_phi(q_nb, q_nb_true)
    return NavError(
        d_enu_m=d_enu,
        dlat_arcsec=dlat_as,
        dlon_arcsec=dlon_as,
        horizontal_m=np.hypot(d_enu[..., 0], d_enu[..., 1]),
        vertical_m=d_enu[..., 2],
        dv_enu_m_s=dv,
        velocity_m_s=dv_norm,
        phi_rad=phi,
        d_euler_rad=euler_error(q_nb, q_nb_true),
        attitude_rad=np.linalg.norm(phi, axis=-1),
    )


# --------------------------------------------------------------------------------------------
# Summary statistics
# --------------------------------------------------------------------------------------------


def summary_stats(x) -> dict[str, float]:
    """RMS, maximum magnitude and final value of a 1-D error series.

    Parameters
    ----------
    x : (n,) array_like
        Error samples (any unit), ``n >= 1``. NaNs propagate (a diverged run shows as NaN).

    Returns
    -------
    dict
        ``{"rms": sqrt(mean(x^2)), "max": max(|x|), "final": x[-1]}`` as plain floats.
    """
    x = np.asarray(x, dtype=float).ravel()
    if x.size == 0:
        raise ValueError("summary_stats of an empty series")
    return {"rms": float(np.sqrt(np.mean(x * x))), "max": float(np.max(np.abs(x))), "final": float(x[-1])}


def summary_stats_runs(xs: Sequence) -> dict[str, float]:
    """Monte Carlo statistics of one error quantity over several runs.

    Parameters
    ----------
    xs : sequence of (n_i,) arrays
        One error series per run (lengths may differ).

    Returns
    -------
    dict
        ``rms``: RMS over all samples of all runs pooled (runs weighted by their sample count);
        ``max``: largest ``|x|`` over all samples of all runs;
        ``final``: RMS across runs of each run's final value, ``sqrt(mean_i x_i[-1]^2)`` (the
        ensemble RMS error at the end, the Monte Carlo estimate of the final 1-sigma when the
        mean error is zero). With one run these equal :func:`summary_stats`, except that
        ``final`` is ``|x[-1]|``.
    """
    xs = [np.asarray(x, dtype=float).ravel() for x in xs]
    if not xs or any(x.size == 0 for x in xs):
        raise ValueError("summary_stats_runs needs at least one run, none of them empty")
    allx = np.concatenate(xs)
    finals = np.array([x[-1] for x in xs])
    return {
        "rms": float(np.sqrt(np.mean(allx * allx))),
        "max": float(np.max(np.abs(allx))),
        "final": float(np.sqrt(np.mean(finals * finals))),
    }


def summary_series(err: NavError) -> dict[str, np.ndarray]:
    """The four series the summary is made of, keyed by :data:`SUMMARY_KEYS` (see :func:`run_summary`)."""
    return {
        "horizontal_position_error_m": err.horizontal_m,
        "vertical_position_error_m": np.abs(err.vertical_m),
        "velocity_error_m_s": err.velocity_m_s,
        "attitude_error_deg": np.degrees(err.attitude_rad),
    }


def run_summary(err: NavError) -> dict[str, dict[str, float]]:
    """The summary of one run: four quantities, each ``{"rms", "max", "final"}``.

    Returns
    -------
    dict
        ``horizontal_position_error_m``: stats of ``hypot(dE, dN)``, m;
        ``vertical_position_error_m``: stats of ``|dh|``, m;
        ``velocity_error_m_s``: stats of the 3-D velocity error norm, m/s;
        ``attitude_error_deg``: stats of the total attitude error angle ``|phi|``, deg.
        All values are non-negative plain floats (see :func:`summary_stats`).
    """
    return {k: summary_stats(v) for k, v in summary_series(err).items()}


def monte_carlo_summary(errs: Sequence[NavError]) -> dict[str, dict[str, float]]:
    """The summary of several runs, with the keys of :func:`run_summary`.

    Each quantity is combined by :func:`summary_stats_runs`: ``rms`` over all samples of all
    runs, ``max`` over all, ``final`` = RMS of the runs' final values.
    """
    errs = list(errs)
    if not errs:
        raise ValueError("monte_carlo_summary needs at least one run")
    per = [summary_series(e) for e in errs]
    return {k: summary_stats_runs([p[k] for p in per]) for k in SUMMARY_KEYS}


# --------------------------------------------------------------------------------------------
# Filter consistency: normalized estimation error squared (NEES)
# --------------------------------------------------------------------------------------------


def nees(err, P):
    """Normalized estimation error squared, epoch by epoch.

    Parameters
    ----------
    err : (..., n, k) array
        Estimation error (estimate - truth) of ``k`` states at ``n`` epochs (leading axes,
        e.g. runs, are broadcast).
    P : (..., n, k, k) array
        The filter's covariance of that error at the same epochs (symmetric positive
        definite; units consistent with ``err``).

    Returns
    -------
    (..., n) array
        ``e^T P^-1 e`` (dimensionless), by a linear solve, not an explicit inverse. For a
        consistent filter it is chi-square distributed with ``k`` degrees of freedom, mean ``k``.
    """
    err = np.asarray(err, dtype=float)
    P = np.asarray(P, dtype=float)
    x = np.linalg.solve(P, err[..., None])[..., 0]
    return np.einsum("...i,...i->...", err, x)


def average_nees(err, P):
    """NEES averaged over runs: ``err (N, n, k)``, ``P (N, n, k, k)`` or ``(n, k, k)`` -> ``(n,)``."""
    return np.mean(nees(err, P), axis=0)


def nees_band(n_runs: int, k: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided acceptance band of the run-averaged NEES of a consistent filter.

    ``N * mean NEES`` is chi-square with ``N k`` degrees of freedom, so the band is
    ``chi2.ppf([(1-c)/2, (1+c)/2], N k) / N`` (Bar-Shalom, Li and Kirubarajan, *Estimation
    with Applications to Tracking and Navigation*, 2001, §5.4.2).

    Parameters
    ----------
    n_runs : int
        Number of Monte Carlo runs ``N`` averaged (1 for a single run).
    k : int
        State dimension (degrees of freedom per run).
    confidence : float
        Probability content of the band, default 0.95.

    Returns
    -------
    (lo, hi) : floats
        Bounds on the average NEES (dimensionless); e.g. ``N = 50, k = 3``: about (2.36, 3.72).
    """
    from scipy.special import chdtri  # what chi2.ppf evaluates (ppf(q) = chdtri(dof, 1 - q)), without scipy.stats

    if n_runs < 1 or k < 1:
        raise ValueError("n_runs and k must be positive")
    dof = n_runs * k
    a = 0.5 * (1.0 - confidence)
    return float(chdtri(dof, 1.0 - a) / n_runs), float(chdtri(dof, a) / n_runs)


def fraction_in_band(values, band) -> float:
    """Fraction of epochs whose (average) NEES lies inside ``band = (lo, hi)``, inclusive.

    A consistent filter has about ``confidence`` of its epochs inside (0.95 for the default
    :func:`nees_band`).
    """
    v = np.asarray(values, dtype=float)
    lo, hi = band
    return float(np.mean((v >= lo) & (v <= hi)))
