"""The one adapter between flightnav and filterpy's ``KalmanFilter`` (and its column vectors).

Everything outside this module passes and receives 1-D state vectors ``(n,)``, ``(m,)``
measurements and plain 2-D matrices; filterpy keeps ``x`` as an ``(n, 1)`` column and wants
``z`` as an ``(m, 1)`` column, which is dealt with here and nowhere else.

What filterpy does (``filterpy.kalman.KalmanFilter``, filterpy 1.4.5 / 2.0, read from its
source): ``predict(F=Phi, Q=Qd)`` sets ``x = Phi x``, ``P = alpha^2 Phi P Phi' + Qd``
(``alpha = 1``); ``update(z, R, H)`` computes ``y = z - H x``, ``S = H P H' + R``,
``K = P H' S^-1``, ``x = x + K y`` and the **Joseph form**
``P = (I - K H) P (I - K H)' + K R K'`` (its comment: "more numerically stable and works for
non-optimal K"). This adapter adds:

* innovation gating: the normalized innovation squared ``NIS = y' S^-1 y`` is compared with
  the chi-square quantile of ``gate_probability`` for ``m`` degrees of freedom; above it the
  update is skipped (the prediction stands) and counted in :attr:`ErrorStateKF.n_rejected`;
* symmetrization ``P = (P + P') / 2`` after every predict and update, so the covariance stays
  exactly symmetric over millions of steps (the Joseph form keeps it positive definite).

:func:`predict_inplace` and :func:`update_inplace` are the same equations (Joseph form, gate,
symmetric ``P``) compiled (numba) on a 1-D ``x`` and ``P`` changed in place, the products
formed in another order (skipping the zeros of ``Phi``, ``H`` and ``I - K H``, symmetric
results on their upper triangle): what the SINS/BDII filter's compiled block loop
(:mod:`nav.integration`) calls at every epoch without going back to Python (the prediction as
:func:`predict_sparse`, the same numbers with work arrays the loop allocates once), and the default
``engine="compiled"`` of :class:`ErrorStateKF`. filterpy stays the reference
(``engine="filterpy"``): ``tests/test_filter_fast.py`` holds the two to 1e-9 relative on ``x``
and ``P`` over whole flights (measured: 1e-12 over the 5-hour paper flight).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from . import kernels as K

#: Default probability of the chi-square innovation gate.
GATE_PROBABILITY = 0.9999


@dataclass(frozen=True)
class UpdateResult:
    """Outcome of one measurement update.

    Attributes
    ----------
    accepted : bool
        False if the innovation failed the gate (no update made).
    innovation : (m,)
        ``y = z - H x`` before the update.
    innovation_cov : (m, m)
        ``S = H P H' + R`` before the update.
    nis : float
        Normalized innovation squared ``y' S^-1 y``.
    threshold : float
        The gate's chi-square threshold (``inf`` without gating).
    """

    accepted: bool
    innovation: np.ndarray
    innovation_cov: np.ndarray
    nis: float
    threshold: float

    @property
    def innovation_sigma(self) -> np.ndarray:
        """(m,) ``sqrt(diag S)``."""
        return np.sqrt(np.diag(self.innovation_cov))


@njit(cache=True)
def _symmetrize(P):
    """``P = (P + P') / 2`` in place (element for element the same as the expression)."""
    n = P.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            s = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = s
            P[j, i] = s


@njit(cache=True)
def _inv(S):
    """``S^-1`` of a small matrix by Gauss-Jordan elimination with partial pivoting (what
    ``np.linalg.inv``'s LU does, without a LAPACK call); a singular ``S`` gives inf or NaN
    (which then fails the gate) instead of raising."""
    m = S.shape[0]
    A = S.copy()
    inv = np.zeros((m, m))
    for i in range(m):
        inv[i, i] = 1.0
    for c in range(m):
        p = c
        for r in range(c + 1, m):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        if p != c:
            for j in range(m):
                A[c, j], A[p, j] = A[p, j], A[c, j]
                inv[c, j], inv[p, j] = inv[p, j], inv[c, j]
        d = 1.0 / A[c, c]
        for j in range(m):
            A[c, j] *= d
            inv[c, j] *= d
        for r in range(m):
            if r != c:
                f = A[r, c]
                if f != 0.0:
                    for j in range(m):
                        A[r, j] -= f * A[c, j]
                        inv[r, j] -= f * inv[c, j]
    return inv


@njit(cache=True)
def _transpose(A):
    n, m = A.shape
    T = np.empty((m, n))
    for i in range(n):
        for j in range(m):
            T[j, i] = A[i, j]
    return T


@njit(cache=True)
def predict_inplace(x, P, Phi, Qd):
    """filterpy's ``predict(F=Phi, Q=Qd)`` then :func:`_symmetrize`, compiled, in place.

    ``x = Phi x``, ``P = Phi P Phi' + Qd``, exactly symmetric; ``x`` (n,), ``P`` (n, n)
    (symmetric, as this class keeps it) C-contiguous, overwritten. The product is formed as
    ``Phi (Phi P)'`` (equal for a symmetric ``P``), skipping the zeros of ``Phi``
    (:func:`nav.kernels.mat_mul`), its upper triangle only, mirrored, with ``(Qd + Qd') / 2``:
    the same equations as filterpy's rounded in another order (agreement:
    ``tests/test_filter_fast.py``).
    """
    n = x.shape[0]
    xn = np.zeros(n)
    for i in range(n):
        s = 0.0
        for k in range(n):
            s += Phi[i, k] * x[k]
        xn[i] = s
    M = K.mat_mul(Phi, P)  # Phi P
    for i in range(n):
        x[i] = xn[i]
    for i in range(n):  # Phi P Phi' = Phi M': its upper triangle, mirrored (exactly symmetric)
        for j in range(i, n):
            s = 0.0
            for k in range(n):
                a = Phi[i, k]
                if a != 0.0:
                    s += a * M[j, k]
            s += 0.5 * (Qd[i, j] + Qd[j, i])
            P[i, j] = s
            P[j, i] = s


@njit(cache=True)
def predict_work(n):
    """Work arrays of :func:`predict_sparse` for ``n`` states (allocated once by a loop that
    predicts at every epoch)."""
    return (np.empty(n), np.empty((n, n)), np.empty((n, n)), np.empty(n + 1, dtype=np.int64),
            np.empty(n * n, dtype=np.int64), np.empty(n * n))


@njit(cache=True)
def predict_sparse(x, P, Phi, Qd, xn, M, MT, ptr, idx, val):
    """:func:`predict_inplace` with the work arrays of :func:`predict_work`: the same numbers
    (the same operations in the same order), ``Phi``'s non-zeros found once
    (:func:`nav.kernels.sparse_rows`) for its three products, and ``Phi (Phi P)'`` formed row
    by row from ``(Phi P)'`` (its upper triangle, mirrored), without allocating."""
    n = x.shape[0]
    K.sparse_rows(Phi, ptr, idx, val)
    for i in range(n):  # x = Phi x (Phi's zeros add nothing)
        s = 0.0
        for c in range(ptr[i], ptr[i + 1]):
            s += val[c] * x[idx[c]]
        xn[i] = s
    K.sparse_mat_mul_into(ptr, idx, val, 1.0, P, M)  # M = Phi P
    for i in range(n):
        x[i] = xn[i]
        for j in range(n):
            MT[j, i] = M[i, j]
    K.sparse_mat_mul_into(ptr, idx, val, 1.0, MT, M)  # M = Phi (Phi P)': sum_k Phi[i, k] M[j, k], k increasing
    for i in range(n):  # its upper triangle (+ (Qd + Qd')/2), mirrored
        for j in range(i, n):
            s = M[i, j] + 0.5 * (Qd[i, j] + Qd[j, i])
            P[i, j] = s
            P[j, i] = s


@njit(cache=True)
def h_columns(H):
    """``(single, cols, hv)``: whether every row ``r`` of ``H`` has at most one non-zero, and
    its column ``cols[r]`` and value ``hv[r]`` (``0, 0.0`` for a zero row), for
    :func:`_update_single` (the SINS/BDII filter's ``H`` is such,
    :func:`nav.errorstate.measurement_matrix`)."""
    m, n = H.shape
    cols = np.zeros(m, dtype=np.int64)
    hv = np.zeros(m)
    single = True
    for i in range(m):
        c = 0
        for k in range(n):
            if H[i, k] != 0.0:
                c += 1
                cols[i] = k
                hv[i] = H[i, k]
        single = single and c <= 1
    return single, cols, hv


@njit(cache=True)
def _update_single(x, P, z, cols, hv, R, threshold, y, S):
    """:func:`update_inplace` for an ``H`` whose row ``r`` is ``hv[r]`` at column ``cols[r]`` and
    zero elsewhere: the products with ``H`` are single products, ``(I - K H) P = P - K (H P)``,
    ``M (I - K H)' = M - (M H') K'``, and the Joseph form's two last terms are formed together,
    ``M - (M H') K' + (K R) K' = M + (K R - M H') K'`` (``K R`` a column scaling for a diagonal
    ``R``), on its upper triangle and mirrored."""
    n = x.shape[0]
    m = z.shape[0]
    for r in range(m):
        y[r] = z[r] - hv[r] * x[cols[r]]
    PHT = np.empty((n, m))
    for i in range(n):
        for r in range(m):
            PHT[i, r] = P[i, cols[r]] * hv[r]
    for r in range(m):
        for q in range(m):
            S[r, q] = hv[r] * PHT[cols[r], q] + R[r, q]
    SI = _inv(S)
    nis = 0.0
    for i in range(m):
        s = 0.0
        for j in range(m):
            s += y[j] * SI[j, i]
        nis += s * y[i]
    if not nis <= threshold:
        return False, nis
    Kg = np.zeros((n, m))
    for i in range(n):
        for q in range(m):
            s = Kg[i, q]
            for r in range(m):
                s += PHT[i, r] * SI[r, q]
            Kg[i, q] = s
    # M = (I - K H) P = P - K (H P), (H P)[r, :] = hv[r] P[cols[r], :]
    M = P.copy()
    for i in range(n):
        for r in range(m):
            a = Kg[i, r] * hv[r]
            if a != 0.0:
                c = cols[r]
                for j in range(n):
                    M[i, j] -= a * P[c, j]
    # D = K R - M H' (n, m): P = M - (M H') K' + (K R) K' = M + D K'
    diag_r = True
    for r in range(m):
        for q in range(m):
            if q != r and R[q, r] != 0.0:
                diag_r = False
    D = np.empty((n, m))
    for i in range(n):
        for r in range(m):
            if diag_r:  # (the filters' R: K R is a column scaling)
                s = Kg[i, r] * R[r, r]
            else:
                s = 0.0
                for q in range(m):
                    s += Kg[i, q] * R[q, r]
            D[i, r] = s - M[i, cols[r]] * hv[r]
    for i in range(n):
        s = 0.0
        for r in range(m):
            s += Kg[i, r] * y[r]
        x[i] = x[i] + s
    for i in range(n):  # P = M + D K', upper triangle mirrored
        for j in range(i, n):
            a = 0.0
            for r in range(m):
                a += D[i, r] * Kg[j, r]
            v = M[i, j] + a
            P[i, j] = v
            P[j, i] = v
    return True, nis


@njit(cache=True)
def update_inplace(x, P, z, H, R, threshold, y, S):
    """filterpy's Joseph-form ``update(z, R, H)``, gated and symmetrized, compiled, in place.

    ``y = z - H x``, ``PHT = P H'``, ``S = H PHT + R``, ``SI = S^-1`` (:func:`_inv`; filterpy:
    ``np.linalg.inv``), ``K = PHT SI``, ``NIS = y' SI y``; if ``NIS <= threshold`` (NaN fails):
    ``x = x + K y``, ``P = (I - K H) P (I - K H)' + K R K'``, symmetrized; else ``x``, ``P``
    unchanged. With a symmetric ``P``, ``PHT = (H P)'`` and the Joseph product is
    ``A (A P)'`` with ``A = I - K H``; the products skip the zeros of their left factor
    (:func:`nav.kernels.mat_mul`: ``H`` and ``I - K H`` are sparse).

    Parameters
    ----------
    x : (n,)
        State, overwritten if accepted.
    P : (n, n)
        Covariance (exactly symmetric), overwritten if accepted.
    z : (m,)
        Measurement.
    H : (m, n), R : (m, m)
        Measurement matrix and noise covariance.
    threshold : float
        Chi-square gate (``inf``: no gate).
    y : (m,), S : (m, m)
        Outputs: the innovation and its covariance ``H P H' + R`` before the update.

    Returns
    -------
    (accepted, nis) : (bool, float)
    """
    n = x.shape[0]
    m = z.shape[0]
    single, cols, hv = h_columns(H)
    if single:
        return _update_single(x, P, z, cols, hv, R, threshold, y, S)
    for i in range(m):
        s = 0.0
        for k in range(n):
            s += H[i, k] * x[k]
        y[i] = z[i] - s
    PHT = _transpose(K.mat_mul(H, P))
    HPHT = K.mat_mul(H, PHT)
    for i in range(m):
        for j in range(m):
            S[i, j] = HPHT[i, j] + R[i, j]
    SI = _inv(S)
    nis = 0.0
    for i in range(m):
        s = 0.0
        for j in range(m):
            s += y[j] * SI[j, i]
        nis += s * y[i]
    if not nis <= threshold:
        return False, nis
    Kg = K.mat_mul(PHT, SI)
    A = K.mat_mul(Kg, H)
    for i in range(n):
        for j in range(n):
            A[i, j] = (1.0 if i == j else 0.0) - A[i, j]
    Pn = K.mat_mul(A, _transpose(K.mat_mul(A, P)))
    KRK = K.mat_mul(K.mat_mul(Kg, R), _transpose(Kg))
    for i in range(n):
        s = 0.0
        for j in range(m):
            s += Kg[i, j] * y[j]
        x[i] = x[i] + s
        for j in range(n):
            P[i, j] = Pn[i, j] + KRK[i, j]
    _symmetrize(P)
    return True, nis


#: Kalman engines of :class:`ErrorStateKF` (and :class:`nav.integration.SinsBdii`).
ENGINES = ("compiled", "filterpy")


class _State:
    """The compiled engine's state, with the attributes of filterpy's ``KalmanFilter`` that
    flightnav reads (``x`` (n, 1), ``P``, ``dim_x``, ``dim_z``): no filterpy (nor the
    ``scipy.stats`` it imports, ~60 MB) is loaded unless its engine is chosen."""

    def __init__(self, dim_x: int, dim_z: int):
        self.dim_x, self.dim_z = dim_x, dim_z
        self.x = np.zeros((dim_x, 1))
        self.P = np.eye(dim_x)


def chi2_quantile(probability: float, dof: int) -> float:
    """The chi-square quantile ``scipy.stats.chi2.ppf(probability, dof)``, from
    ``scipy.special.chdtri`` (what ``chi2.ppf`` evaluates: the same number, without importing
    ``scipy.stats``); NaN for ``dof = 0``."""
    from scipy.special import chdtri

    return float(chdtri(dof, 1.0 - probability)) if dof > 0 else float("nan")


class ErrorStateKF:
    """A linear Kalman filter for an error state: filterpy's ``KalmanFilter`` equations, compiled
    (default) or filterpy itself.

    Parameters
    ----------
    P0 : (n, n)
        Initial covariance (the initial state is zero).
    dim_z : int
        Largest measurement dimension (filterpy's ``dim_z``; updates may use fewer rows).
    gate_probability : float or None
        Chi-square gate probability (e.g. 0.9999); None disables gating.
    engine : {"compiled", "filterpy"}
        ``"compiled"`` (default): :func:`predict_inplace` and :func:`update_inplace`, the same
        equations as filterpy's, compiled; ``"filterpy"``: filterpy's ``predict`` and
        ``update`` themselves (the reference). The state is :attr:`kf` (``kf.x`` (n, 1),
        ``kf.P``): filterpy's ``KalmanFilter``, or for the compiled engine a plain holder
        with those attributes.
    """

    def __init__(self, P0, dim_z: int, gate_probability: float | None = GATE_PROBABILITY, engine: str = "compiled"):
        P0 = np.asarray(P0, dtype=float)
        n = P0.shape[0]
        if P0.shape != (n, n):
            raise ValueError(f"P0 must be square, got {P0.shape}")
        if gate_probability is not None and not 0.0 < gate_probability < 1.0:
            raise ValueError(f"gate_probability must be in (0, 1) or None, got {gate_probability}")
        if engine not in ENGINES:
            raise ValueError(f"engine {engine!r}: use one of {', '.join(ENGINES)}")
        self.engine = engine
        if engine == "filterpy":
            from filterpy.kalman import KalmanFilter

            self.kf = KalmanFilter(dim_x=n, dim_z=dim_z)
        else:
            self.kf = _State(n, dim_z)
        self.kf.x = np.zeros((n, 1))
        self.kf.P = 0.5 * (P0 + P0.T)
        self.dim_x = n
        self.gate_probability = gate_probability
        self._thresholds: dict[int, float] = {}
        self.n_predicts = 0
        self.n_updates = 0
        self.n_rejected = 0

    # -- state --------------------------------------------------------------------------------
    @property
    def x(self) -> np.ndarray:
        """(n,) state estimate (a copy)."""
        return self.kf.x[:, 0].copy()

    @x.setter
    def x(self, value) -> None:
        self.kf.x = np.asarray(value, dtype=float).reshape(self.dim_x, 1).copy()

    @property
    def P(self) -> np.ndarray:
        """(n, n) covariance (filterpy's array itself: do not modify in place)."""
        return self.kf.P

    @P.setter
    def P(self, value) -> None:
        value = np.asarray(value, dtype=float)
        self.kf.P = 0.5 * (value + value.T)

    def reset_state(self) -> None:
        """Zero the state (after closed-loop feedback); the covariance is unchanged."""
        self.kf.x = np.zeros((self.dim_x, 1))

    def thresholds(self) -> np.ndarray:
        """(dim_z + 1,) gate thresholds for 0 .. dim_z measurement rows (:meth:`threshold`)."""
        return np.array([self.threshold(m) for m in range(self.kf.dim_z + 1)])

    def threshold(self, m: int) -> float:
        """Gate threshold for ``m`` measurement rows (``inf`` without gating)."""
        if self.gate_probability is None:
            return float("inf")
        t = self._thresholds.get(m)
        if t is None:
            t = self._thresholds[m] = chi2_quantile(self.gate_probability, m)
        return t

    # -- steps ----------------------------------------------------------------------------------
    def predict(self, Phi, Qd) -> None:
        """``x = Phi x``, ``P = Phi P Phi' + Qd`` (filterpy), then symmetrize."""
        kf = self.kf
        if self.engine == "compiled":  # (fresh arrays, as filterpy's: nobody's P changes under them)
            x, P = kf.x.copy(), kf.P.copy()
            predict_inplace(x[:, 0], P, np.ascontiguousarray(Phi, dtype=float), np.ascontiguousarray(Qd, dtype=float))
            kf.x, kf.P = x, P
        else:
            kf.predict(F=Phi, Q=Qd)
            _symmetrize(kf.P)  # filterpy's fresh array (P_prior is its own copy)
        self.n_predicts += 1

    def update(self, z, H, R) -> UpdateResult:
        """Joseph-form update with measurement ``z`` (m,), ``H`` (m, n), ``R`` (m, m), gated.

        filterpy's ``update`` computes ``y``, ``S = H P H' + R`` and ``S^-1``; the NIS is formed
        from them and, if it fails the gate, the prior ``x``, ``P`` are restored (filterpy
        rebinds them, so the prior objects are intact).

        Returns
        -------
        UpdateResult
            Innovation and its covariance before the update, NIS, whether it was accepted.
        """
        z = np.asarray(z, dtype=float).reshape(-1)
        accepted, y, S, nis = self.update_arrays(z, np.asarray(H, dtype=float), np.asarray(R, dtype=float))
        return UpdateResult(accepted, y, S, nis, self.threshold(z.shape[0]))

    def update_arrays(self, z, H, R) -> tuple[bool, np.ndarray, np.ndarray, float]:
        """:meth:`update` for callers that already hold float arrays (the per-epoch path).

        ``z`` (m,), ``H`` (m, n), ``R`` (m, m) float ndarrays (not converted nor kept: the
        caller may reuse them). Returns ``(accepted, y, S, nis)``: ``y`` (m,) and ``S``
        (m, m) are filterpy's own arrays of this update (created by it, never changed
        afterwards), not copies.
        """
        m = z.shape[0]
        kf = self.kf
        if self.engine == "compiled":
            x, P = kf.x.copy(), kf.P.copy()
            y, S = np.empty(m), np.empty((m, m))
            accepted, nis = update_inplace(x[:, 0], P, np.ascontiguousarray(z, dtype=float),
                                           np.ascontiguousarray(H, dtype=float), np.ascontiguousarray(R, dtype=float),
                                           self.threshold(m), y, S)
            if accepted:
                kf.x, kf.P = x, P
                self.n_updates += 1
            else:
                self.n_rejected += 1
            return bool(accepted), y, S, float(nis)
        x_prior, P_prior = kf.x, kf.P  # filterpy rebinds both (no in-place change)
        kf.update(z.reshape(m, 1), R=R, H=H)
        y = kf.y[:, 0]
        nis = float(y.dot(kf.SI).dot(y))  # = y @ SI @ y, with less dispatch
        t = self._thresholds.get(m)
        if t is None:
            t = self.threshold(m)
        if not nis <= t:  # NaN fails too: undo the update
            kf.x, kf.P = x_prior, P_prior
            kf.x_post, kf.P_post = x_prior.copy(), P_prior.copy()
            self.n_rejected += 1
            return False, y, kf.S, nis
        _symmetrize(kf.P)  # filterpy's fresh array (P_post is its own copy)
        self.n_updates += 1
        return True, y, kf.S, nis


__all__ = ["GATE_PROBABILITY", "ENGINES", "UpdateResult", "ErrorStateKF", "predict_inplace", "update_inplace",
           "h_columns", "chi2_quantile"]
