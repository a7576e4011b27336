"""SINS/BDII loosely coupled integration: the SINS of :mod:`nav.sins` and the 15-state filter.

:class:`SinsBdii` owns a :class:`nav.sins.Sins` and an :class:`nav.kalman.ErrorStateKF`. It
consumes blocks of IMU increments of any length (one sample or millions) together with the
BDII fixes that fall in them, exactly as a replay streams a flight file
(``app/replay.py``): results do not depend on how the record is split into blocks.

Per block (:meth:`SinsBdii.run`):

1. The SINS runs from event to event. Events are the SINS pair ends at which a fix falls
   (the first pair end at or after the fix time) and, without fixes, every
   ``propagation_s``; between them the compiled SINS runs in one call.
2. At each event the covariance is propagated over the elapsed interval with ``F`` built
   from the interval's mean position, velocity, specific force ``f_n`` and attitude DCM
   (:func:`nav.errorstate.F`), discretized by :func:`nav.errorstate.discretize`.
3. At a fix: ``Z = [p_SINS - p_BDII (ENU m); v_SINS - v_BDII (m/s)]``, the SINS values taken
   back from the pair end to the fix time with the SINS velocity and acceleration (the lag is
   under one pair, 2 IMU samples); ``H`` from :func:`nav.errorstate.measurement_matrix`;
   ``R = diag(sigma_pos_n^2, sigma_vel_n^2)`` from the fix; chi-square gate; Joseph update.
4. Closed loop (default, ``feedback=True``): the estimate is fed back to the SINS after each
   accepted update and zeroed: ``lat -= dlat``, ``lon -= dlon``, ``h -= dh``, ``v -= dv``,
   ``q_nb <- rv2q(phi) ⊗ q_nb`` (from ``C_n'b = exp(-[phi x]) C_nb``), and the sensor error
   estimates are added to the SINS compensation (``gyro_comp_b += eps``,
   ``acc_comp_b += nabla``). Open loop (``feedback=False``): the SINS runs free; the output
   is the SINS minus the estimated errors, ``x`` propagated by ``Phi``.

Outages are simply intervals without valid fixes: the covariance keeps growing at the
propagation rate and the filter reconverges with the next fixes.

Equations, signs and measured figures: docs/filter.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from . import errorstate as E
from .filterloop import (  # noqa: F401  (the record and fix-queue layouts, and the compiled loop)
    _C_AB,
    _C_ACC_OK,
    _C_FIX,
    _C_GB,
    _C_INN,
    _C_INS,
    _C_NIS,
    _C_PAIR,
    _C_POS,
    _C_Q,
    _C_SIG,
    _C_T,
    _C_V,
    _F_COLS,
    _F_H,
    _F_LAT,
    _F_LON,
    _F_SP,
    _F_SV,
    _F_T,
    _F_V,
    _N_COLS,
    _U_COV,
    _U_EPOCHS,
    _U_FI,
    _U_FIXES,
    _U_K,
    _U_MOUT,
    _U_PRED,
    _U_REJ,
    _U_STALE,
    _U_UPD,
    _accumulate,
    _correct_pairs,
    _feedback,
    _interval_means,
    _measurement,
    _record_epoch,
    _record_update,
    _run_block,
)
from .kalman import ENGINES, GATE_PROBABILITY, ErrorStateKF
from .sins import BARO_TAU_S, Sins

#: Default covariance propagation interval without fixes, s.
PROPAGATION_S = 1.0
#: Kalman engine of :class:`SinsBdii` when none is given (``"compiled"`` or ``"filterpy"``;
#: bench/replay_paper.py sets it to time the filterpy reference in the same run).
DEFAULT_ENGINE = "compiled"
#: The compiled loop's reference heights when the SINS reads none (vertical channel "free").
_NO_H = np.empty(0)
#: Vertical-channel modes :class:`SinsBdii` supports (see :class:`SinsBdii`).
VERTICAL_MODES = ("free", "baro")

_ATT, _VEL, _POS, _GYRO, _ACC = E.ATT, E.VEL, E.POS, E.GYRO, E.ACC


# --------------------------------------------------------------------------------------------
# Outputs
# --------------------------------------------------------------------------------------------


class _Concat:
    @classmethod
    def concatenate(cls, items):
        """Concatenate outputs of consecutive blocks (None fields stay None)."""
        items = list(items)
        if not items:
            raise ValueError("nothing to concatenate")
        out = {}
        for f in fields(cls):
            vals = [getattr(i, f.name) for i in items]
            out[f.name] = None if any(v is None for v in vals) else np.concatenate(vals)
        return cls(**out)

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass
class PairSolutions(_Concat):
    """The navigation solution at every SINS update (pair end) of a block.

    Closed loop: the SINS output, with the corrected state at the pairs where an update was
    made. Open loop: the SINS minus the latest posterior error estimate (exact at the filter
    epochs; between them the estimate of the previous epoch).

    Attributes
    ----------
    t : (m,)
        Time, s (``t0 + pair * 2 ts``).
    pair : (m,) int
        Pair count since the start (the pair ends at IMU increment ``2 pair - 1``, i.e. at
        truth row ``2 pair`` of a flight file whose IMU row 0 is the first increment given).
    pos : (m, 3)
        lat, lon (rad), h (m).
    v_n : (m, 3)
        ENU velocity, m/s.
    q_nb : (m, 4)
        Attitude, wxyz.
    """

    t: np.ndarray
    pair: np.ndarray
    pos: np.ndarray
    v_n: np.ndarray
    q_nb: np.ndarray


@dataclass
class FilterEpochs(_Concat):
    """The filter at its epochs: every fix and every propagation step of an outage.

    Attributes
    ----------
    t, pair : (k,)
        Time (s) and pair count (as :class:`PairSolutions`).
    pos, v_n, q_nb : (k, 3), (k, 3), (k, 4)
        Corrected (posterior) navigation solution.
    sigma : (k, 15)
        Posterior 1-sigma of the error states, ``sqrt(diag P)`` (state units:
        rad, m/s, rad, rad, m, rad/s, m/s^2; blocks :data:`nav.errorstate.ATT` ...).
    fix : (k,) bool
        A valid fix was processed at this epoch.
    accepted : (k,) bool
        It passed the gate and was used.
    innovation : (k, 6)
        ``Z - H x`` before the update (ENU m, ENU m/s); NaN without a fix.
    innovation_sigma : (k, 6)
        ``sqrt(diag(H P H' + R))``; NaN without a fix.
    nis : (k,)
        Normalized innovation squared (chi-square with 6 degrees of freedom); NaN without fix.
    gyro_b, acc_b : (k, 3)
        Estimated sensor errors, body: SINS compensation + error-state estimate, rad/s, m/s^2.
    P : (k, 15, 15) or None
        Posterior covariance (only with ``keep_covariance=True``).
    """

    t: np.ndarray
    pair: np.ndarray
    pos: np.ndarray
    v_n: np.ndarray
    q_nb: np.ndarray
    sigma: np.ndarray
    fix: np.ndarray
    accepted: np.ndarray
    innovation: np.ndarray
    innovation_sigma: np.ndarray
    nis: np.ndarray
    gyro_b: np.ndarray
    acc_b: np.ndarray
    P: np.ndarray | None = None


@dataclass
class SinsBdiiOutput:
    """What :meth:`SinsBdii.run` returns for one block: every pair, and the filter epochs."""

    pairs: PairSolutions
    epochs: FilterEpochs

    @staticmethod
    def concatenate(items) -> SinsBdiiOutput:
        items = list(items)
        return SinsBdiiOutput(PairSolutions.concatenate([i.pairs for i in items]),
                              FilterEpochs.concatenate([i.epochs for i in items]))


# --------------------------------------------------------------------------------------------
# The filter
# --------------------------------------------------------------------------------------------


class SinsBdii:
    """SINS/BDII loosely coupled integration (the paper's indirect Kalman filter).

    Parameters
    ----------
    lat, lon, h : float
        Initial SINS position (computed, i.e. with its initial errors), rad, rad, m.
    v_n : (3,)
        Initial ENU velocity, m/s.
    q_nb : (4,)
        Initial attitude, wxyz.
    ts : float
        IMU sample interval, s.
    imu_spec : nav.sensors.ImuSpec
        The IMU error model the filter assumes (process noise, sensor states, P0).
    init_spec : nav.sensors.InitialErrorSpec, optional
        Initial navigation errors the filter assumes (P0); required unless ``P0`` is given.
    P0 : (15, 15), optional
        Initial covariance (overrides ``init_spec``).
    t0 : float
        Time of the initial state, s (the fixes' time axis).
    sensor_model : {"markov", "random-constant"}
        Sensor error states (:mod:`nav.errorstate`; default ``"markov"``).
    propagation_s : float
        Covariance propagation interval when there is no fix, s (default 1). With fixes the
        covariance is propagated to each fix (so at most this interval apart).
    feedback : bool
        Closed loop (default) or open loop.
    gate_probability : float or None
        Chi-square innovation gate (default 0.9999); None disables it.
    vertical : {"free", "baro"}
        SINS vertical channel: ``"free"`` (default; the BDII height and vertical velocity
        damp it through the filter; the model of :func:`nav.errorstate.F` is exact for it) or
        ``"baro"`` (the SINS's third-order baro loop on ``h_ref``; ``F`` gets the loop's
        ``k1``/``k2`` terms, its integrator and the altimeter error are not modelled:
        approximate in the vertical channel, docs/filter.md).
    baro_tau_s : float
        Baro loop time constant, s.
    algorithm : str
        SINS attitude algorithm (:data:`nav.sins.ALGORITHMS`).
    order : int
        Series order of the discretization (:func:`nav.errorstate.discretize`).
    keep_covariance : bool
        Keep the full posterior covariance at each epoch in the outputs.
    engine : {"compiled", "filterpy"}, optional
        ``"compiled"`` (default, :data:`DEFAULT_ENGINE`): each block's event loop runs
        compiled (:func:`_run_block`, the Kalman steps of :func:`nav.kalman.predict_inplace`
        and :func:`nav.kalman.update_inplace`); ``"filterpy"``: the loop in Python with
        filterpy's ``KalmanFilter`` doing the predict and update (the reference; the two
        agree to 1e-9 relative on ``x`` and ``P`` over whole flights,
        ``tests/test_filter_fast.py``).
    """

    def __init__(self, lat, lon, h, v_n, q_nb, ts, imu_spec, init_spec=None, *, P0=None, t0: float = 0.0,
                 sensor_model: str = E.DEFAULT_SENSOR_MODEL, propagation_s: float = PROPAGATION_S,
                 feedback: bool = True, gate_probability: float | None = GATE_PROBABILITY,
                 vertical: str = "free", baro_tau_s: float = BARO_TAU_S, algorithm: str = "two-sample",
                 order: int = E.DISCRETIZATION_ORDER, keep_covariance: bool = False, engine: str | None = None):
        engine = DEFAULT_ENGINE if engine is None else engine
        if engine not in ENGINES:
            raise ValueError(f"engine {engine!r}: SinsBdii supports {', '.join(ENGINES)}")
        if vertical not in VERTICAL_MODES:
            raise ValueError(f"vertical {vertical!r}: SinsBdii supports {', '.join(VERTICAL_MODES)}")
        if not propagation_s > 0:
            raise ValueError(f"propagation_s must be > 0, got {propagation_s}")
        self.ts = float(ts)
        self.T = 2.0 * self.ts
        self.t0 = float(t0)
        self.sins = Sins(lat, lon, h, v_n, q_nb, ts, algorithm=algorithm, vertical=vertical, baro_tau_s=baro_tau_s)
        self.vertical = vertical
        self._baro = self.sins.gains if vertical == "baro" else None
        self.sensor = E.sensor_state_model(imu_spec, sensor_model)
        self.sensor_model = sensor_model
        if P0 is None:
            if init_spec is None:
                raise ValueError("SinsBdii needs init_spec or P0")
            P0 = E.P0(init_spec, imu_spec, lat, h, q_nb, sensor_model)
        self.engine = engine
        self.kf = ErrorStateKF(P0, E.N_MEAS, gate_probability, engine="filterpy" if engine == "filterpy" else "compiled")
        self._thr = self.kf.thresholds()
        self.feedback = bool(feedback)
        self.order = int(order)
        self.keep_covariance = bool(keep_covariance)
        self.propagation_s = float(propagation_s)
        self.prop_pairs = max(1, int(round(self.propagation_s / self.T)))
        self._n = 0  # increments given to the SINS
        self._cov_pair = 0  # pair count of the last covariance epoch
        self._acc = np.zeros(19)  # interval sums (compiled engine: _accumulate_sums' 19, Python: _accumulate's 18)
        self._H = E.measurement_matrix(lat, h)
        self._inv_tau_g = 1.0 / self.sensor.gyro_tau_s
        self._inv_tau_a = 1.0 / self.sensor.acc_tau_s
        self._k12 = (0.0, 0.0) if self._baro is None else (float(self._baro[0]), float(self._baro[1]))
        self._fixes = np.empty((0, _F_COLS))  # fix queue: rows _fi.. not used yet
        self._fix_t: list = []  # its times and pairs (_fix_pair), as Python numbers
        self._fix_p: list = []
        self._fi = 0
        # per-epoch work buffers (never kept by filterpy or the outputs)
        self._v = np.empty(3)
        self._f = np.empty(3)
        self._C = np.empty((3, 3))
        self._Fm = np.zeros((E.N_STATES, E.N_STATES))  # zeroed by _interval_means
        self._Qc = np.zeros((E.N_STATES, E.N_STATES))  # _gqg_into sets the same entries each time
        self._z = np.empty(E.N_MEAS)
        self._r = np.empty(E.N_MEAS)
        self._R = np.zeros((E.N_MEAS, E.N_MEAS))
        self._qc = np.ascontiguousarray(self.sensor.qc, dtype=float)
        self._no_P = np.empty((0, E.N_STATES, E.N_STATES))
        self.n_fixes = 0
        self.n_stale = 0
        self.n_epochs = 0

    # -- public ----------------------------------------------------------------------------------
    @property
    def n_rejected(self) -> int:
        """Fixes rejected by the innovation gate so far."""
        return self.kf.n_rejected

    @property
    def n_updates(self) -> int:
        """Fixes used so far."""
        return self.kf.n_updates

    @property
    def P(self) -> np.ndarray:
        """(15, 15) current covariance (copy)."""
        return self.kf.P.copy()

    @property
    def x(self) -> np.ndarray:
        """(15,) current error-state estimate (zero in closed loop between updates)."""
        return self.kf.x

    @property
    def pair_count(self) -> int:
        """SINS updates completed so far."""
        return self._n // 2

    @property
    def time(self) -> float:
        """Time of the SINS state, s."""
        return self.t0 + self.pair_count * self.T

    def describe(self) -> str:
        """One line for outputs and reports."""
        loop = "closed loop (feedback)" if self.feedback else "open loop"
        gate = ("no gate" if self.kf.gate_probability is None
                else f"chi-square gate p={self.kf.gate_probability:g}")
        return (f"SINS/BDII 15-state error-state Kalman filter, {loop}, sensor states {self.sensor_model}, "
                f"propagation every {self.prop_pairs * self.T:g} s or at each fix, {gate}; SINS: {self.sins.describe()}")

    def run(self, dtheta_b, dv_b, fixes=None, h_ref=None) -> SinsBdiiOutput:
        """Process a block of IMU increments and the BDII fixes that fall in it.

        Parameters
        ----------
        dtheta_b, dv_b : (n, 3)
            Measured increments (sensor errors included), rad and m/s. Increment ``k`` of the
            whole record ends at ``t0 + (k + 1) ts``.
        fixes : nav.sensors.GnssFixes, optional
            Fixes (any number; invalid ones, i.e. outage epochs, are ignored). A fix is used
            at the first SINS pair end at or after its time; fixes beyond the block's last pair
            wait for the next call.
        h_ref : (n,), optional
            Reference height at each increment's end, m (``vertical="baro"`` only).

        Returns
        -------
        SinsBdiiOutput
            ``pairs`` (the solution at every pair completed in the block) and ``epochs``
            (the filter epochs in the block).
        """
        dth = np.asarray(dtheta_b, dtype=float).reshape(-1, 3)
        dv = np.asarray(dv_b, dtype=float).reshape(-1, 3)
        n = dth.shape[0]
        if dv.shape[0] != n:
            raise ValueError(f"dtheta_b has {n} rows, dv_b {dv.shape[0]}")
        if self.vertical == "baro":
            if h_ref is None:
                raise ValueError("vertical='baro' needs h_ref")
            hr = np.asarray(h_ref, dtype=float).reshape(-1)
            if hr.shape[0] != n:
                raise ValueError(f"h_ref has {hr.shape[0]} rows, the increments {n}")
        else:
            hr = None
        if fixes is not None and len(fixes):
            self._queue(fixes)
        # the block's pair outputs: every pair completed in it
        m_blk = (self._n + n) // 2 - self._n // 2
        self._out = (np.empty((m_blk, 3)), np.empty((m_blk, 3)), np.empty((m_blk, 4)))
        self._p_first = self._n // 2 + 1
        self._m_out = 0
        n_max = (n // (2 * self.prop_pairs) + 2 + (fixes.t.shape[0] if fixes is not None else 0)
                 + self._fixes.shape[0] - self._fi)
        self._rec = np.full((n_max, _N_COLS), np.nan)
        self._rec[:, _C_FIX] = 0.0
        self._rec[:, _C_ACC_OK] = 0.0
        self._P_rec = np.empty((n_max, E.N_STATES, E.N_STATES)) if self.keep_covariance else None
        self._k = 0
        if self.engine == "compiled":
            self._run_compiled(dth, dv, hr)
            return self._collect()
        off = 0
        avail = (self._n + n) // 2  # pairs complete at the block's end
        while True:
            ev = self._next_event()
            if ev > avail:
                break
            k = 2 * ev - self._n
            if k > 0:
                self._advance(dth[off:off + k], dv[off:off + k], None if hr is None else hr[off:off + k])
                off += k
            self._epoch(ev)
        if off < n:
            self._advance(dth[off:], dv[off:], None if hr is None else hr[off:])
        return self._collect()

    # -- internals -------------------------------------------------------------------------------
    def _run_compiled(self, dth, dv, hr) -> None:
        """The block's event loop, compiled (:func:`_run_block`); the same steps as the Python loop
        of :meth:`run` (:meth:`_next_event`, :meth:`_advance`, :meth:`_epoch`)."""
        n = dth.shape[0]
        sins = self.sins
        if sins._pending is not None:  # (the SINS's own held-over increment, as Sins.run keeps it)
            p_th, p_dv, p_h, _ = sins._pending
            sins._pending = None
            dth, dv = np.vstack([p_th, dth]), np.vstack([p_dv, dv])
            hr = None if hr is None else np.concatenate([p_h, hr])
        if dth.shape[0] % 2:
            sins._pending = (dth[-1:].copy(), dv[-1:].copy(), np.zeros(1) if hr is None else hr[-1:].copy(), np.zeros(1))
            dth, dv, hr = dth[:-1], dv[:-1], None if hr is None else hr[:-1]
        hr = _NO_H if hr is None else hr  # (without a baro loop the SINS reads no reference height)
        kf = self.kf
        x = np.ascontiguousarray(kf.kf.x[:, 0], dtype=float).copy()
        P = np.array(kf.kf.P, dtype=float, order="C")  # fresh: no caller's array changes under it
        u = np.array([self._n // 2, self._cov_pair, self._fi, self._m_out, self._k, 0, 0, 0, 0, 0, 0], dtype=np.int64)
        fp = np.asarray(self._fix_p, dtype=np.int64)
        k1, k2, k3 = (float(g) for g in sins.gains)
        P_rec = self._no_P if self._P_rec is None else self._P_rec
        _run_block(sins.state, np.ascontiguousarray(dth), np.ascontiguousarray(dv), np.ascontiguousarray(hr, dtype=float),
                   sins.ts, sins._algo, sins._vmode, k1, k2, k3, u, self._fixes, fp, self.t0, self.T, self.prop_pairs,
                   self.propagation_s, x, P, self._acc, self._inv_tau_g, self._inv_tau_a, self._qc, self.order,
                   self.feedback, self._thr, self._rec, P_rec, *self._out, self._p_first, self._H)
        kf.kf.x, kf.kf.P = x.reshape(-1, 1), P
        self._n += n
        self._cov_pair, self._fi, self._m_out, self._k = int(u[_U_COV]), int(u[_U_FI]), int(u[_U_MOUT]), int(u[_U_K])
        self.n_stale += int(u[_U_STALE])
        self.n_fixes += int(u[_U_FIXES])
        kf.n_updates += int(u[_U_UPD])
        kf.n_rejected += int(u[_U_REJ])
        kf.n_predicts += int(u[_U_PRED])
        self.n_epochs += int(u[_U_EPOCHS])

    def _queue(self, fixes) -> None:
        ok = np.asarray(fixes.valid, dtype=bool) & np.isfinite(fixes.lat) & np.isfinite(fixes.lon) & np.isfinite(fixes.h)
        if not np.any(ok):
            return
        rows = np.empty((int(ok.sum()), _F_COLS))
        rows[:, _F_T] = fixes.t[ok]
        rows[:, _F_LAT] = fixes.lat[ok]
        rows[:, _F_LON] = fixes.lon[ok]
        rows[:, _F_H] = fixes.h[ok]
        rows[:, _F_V] = fixes.v_n[ok]
        rows[:, _F_SP] = fixes.sigma_pos_n[ok]
        rows[:, _F_SV] = fixes.sigma_vel_n[ok]
        t = rows[:, _F_T].tolist()
        # = [self._fix_pair(ti) for ti in t] (the same float operations, element by element)
        p = np.ceil((rows[:, _F_T] - self.t0) / self.T - 1e-6).astype(np.int64).tolist()
        i = self._fi
        if i < self._fixes.shape[0]:
            self._fixes = np.vstack([self._fixes[i:], rows])
            self._fix_t = self._fix_t[i:] + t
            self._fix_p = self._fix_p[i:] + p
        else:
            self._fixes, self._fix_t, self._fix_p = rows, t, p
        self._fi = 0

    def _fix_pair(self, t_fix: float) -> int:
        return int(math.ceil((t_fix - self.t0) / self.T - 1e-6))

    def _next_event(self) -> int:
        """Pair count of the next filter epoch: the next fix's pair or the propagation step."""
        ev = self._cov_pair + self.prop_pairs
        now = self._n // 2
        fp = self._fix_p
        i = self._fi
        while i < len(fp):
            p = fp[i]
            if p >= now:
                return min(ev, p)
            # a fix older than the SINS state (handed over after its time had passed): used at
            # the current state if the lag is short, else dropped
            if self.time - self._fix_t[i] <= self.propagation_s:
                return now
            i += 1
            self._fi = i
            self.n_stale += 1
        return ev

    def _advance(self, dth, dv, hr) -> None:
        pos, vel, quat, f_n = self.sins.run(dth, dv, hr, None, specific_force=True)
        self._n += dth.shape[0]
        m = pos.shape[0]
        if m == 0:
            return
        o = self._m_out
        out_pos, out_vel, out_quat = self._out
        _accumulate(self._acc, pos, vel, quat, f_n, out_pos, out_vel, out_quat, o)
        self._m_out = o + m
        if not self.feedback:
            _correct_pairs(out_pos[o:o + m], out_vel[o:o + m], out_quat[o:o + m], self.kf.kf.x[:, 0])

    def _propagate(self, pair: int) -> None:
        dt = (pair - self._cov_pair) * self.T
        if dt <= 0.0:
            return
        v, f, C = self._v, self._f, self._C
        Fm, Qc = self._Fm, self._Qc
        lat, h = _interval_means(self._acc, v, f, C, Fm)  # (and zeroes the sums and Fm)
        E._F_into(Fm, lat, h, v, f, C, self._inv_tau_g, self._inv_tau_a, *self._k12)  # = E.F(...)
        E._gqg_into(Qc, C, self._qc)  # = E.GQG(C, qc)
        Phi, Qd = E._series(Fm, Qc, dt, self.order)  # = E.discretize(...)
        self.kf.predict(Phi, Qd)
        self._cov_pair = pair

    def _epoch(self, pair: int) -> None:
        self._propagate(pair)
        self._cov_pair = pair
        rec = self._rec[self._k]
        fix = False
        fp = self._fix_p
        while self._fi < len(fp) and fp[self._fi] <= pair:
            i = self._fi
            self._fi = i + 1  # (taken off the queue first, as before)
            self._update(i, rec)
            fix = True
        P_rec = self._no_P if self._P_rec is None else self._P_rec
        # the pair at this epoch (the last one output, if it is this epoch's) shows the
        # posterior solution
        j_out = self._m_out - 1 if fix and self._p_first + self._m_out - 1 == pair else -1
        kf = self.kf.kf
        _record_epoch(rec, self.t0 + pair * self.T, pair, self.sins.state, kf.x, kf.P, self.feedback, P_rec,
                      self._k, *self._out, j_out)
        self._k += 1
        self.n_epochs += 1

    def _update(self, i: int, rec) -> None:
        st = self.sins.state
        z, r, H, R = self._z, self._r, self._H, self._R
        finite = _measurement(st, self._fixes, i, self.time, H, z, r, R)
        self.n_fixes += 1
        kf = self.kf
        if finite:  # (the record and, if accepted in closed loop, the feedback: compiled)
            accepted, y, S, nis = kf.update_arrays(z, H, R)
            _record_update(rec, accepted, y, S, nis, st, kf.kf.x, self.feedback)
        else:  # a fix without velocity (or position): the finite rows only
            rows = np.isfinite(z) & np.isfinite(r)
            accepted, y, S, nis = kf.update_arrays(z[rows], H[rows], np.diag(r[rows]))
            rec[_C_FIX] = 1.0
            rec[_C_ACC_OK] = float(accepted)
            rec[_C_INN][rows] = y
            rec[_C_INS][rows] = np.sqrt(np.diag(S))
            rec[_C_NIS] = nis
            if accepted and self.feedback:
                _feedback(st, kf.kf.x[:, 0])
        if accepted and self.feedback:
            kf.reset_state()

    def _collect(self) -> SinsBdiiOutput:
        m = self._m_out
        if m:
            idx = np.arange(self._p_first, self._p_first + m)
            pos, vel, quat = (a if a.shape[0] == m else a[:m] for a in self._out)
            t = idx * self.T
            t += self.t0  # (= t0 + idx T, without another temporary of the block's length)
            pairs = PairSolutions(t, idx, pos, vel, quat)
        else:
            z3 = np.zeros((0, 3))
            pairs = PairSolutions(np.zeros(0), np.zeros(0, np.int64), z3, z3, np.zeros((0, 4)))
        r = self._rec[:self._k]
        epochs = FilterEpochs(
            t=r[:, _C_T].copy(), pair=r[:, _C_PAIR].astype(np.int64), pos=r[:, _C_POS].copy(),
            v_n=r[:, _C_V].copy(), q_nb=r[:, _C_Q].copy(), sigma=r[:, _C_SIG].copy(),
            fix=r[:, _C_FIX] > 0.5, accepted=r[:, _C_ACC_OK] > 0.5, innovation=r[:, _C_INN].copy(),
            innovation_sigma=r[:, _C_INS].copy(), nis=r[:, _C_NIS].copy(), gyro_b=r[:, _C_GB].copy(),
            acc_b=r[:, _C_AB].copy(), P=None if self._P_rec is None else self._P_rec[:self._k])
        self._out = None
        return SinsBdiiOutput(pairs, epochs)


def estimation_error(epochs: FilterEpochs, pos_true, v_n_true, q_nb_true, gyro_true_b=None, acc_true_b=None) -> np.ndarray:
    """The filter's estimation error ``x - x_hat`` (k, 15) at its epochs, for NEES.

    With the error states defined as computed - true (navigation) and measured - true -
    compensation (sensors), the estimation error ``x - x_hat`` is

    * navigation part: ``corrected - true`` (:func:`nav.errorstate.nav_error_state` of the
      epoch solution against the truth: ``phi = q2rv(q_true ⊗ q*)``, ``dv``, ``dlat, dlon, dh``);
    * sensor part: ``true sensor error - (compensation + x_hat)``, i.e. **true - estimated**
      (the opposite order: ``x_sensor = true - compensation``).

    Parameters
    ----------
    epochs : FilterEpochs
    pos_true, v_n_true, q_nb_true : (k, 3), (k, 3), (k, 4)
        Truth at the epochs (truth row ``2 * epochs.pair`` of a flight file).
    gyro_true_b, acc_true_b : (k, 3), optional
        True sensor errors (``nav.sensors.ImuErrors.apply`` ``err.gyro``/``err.acc`` of the
        epoch's last increment, row ``2 * pair - 1``); NaN columns if not given.

    Returns
    -------
    (k, 15) ndarray
        Use with ``epochs.P`` in :func:`nav.metrics.nees`.
    """
    k = len(epochs)
    out = np.full((k, E.N_STATES), np.nan)
    out[:, :9] = E.nav_error_state(epochs.pos, epochs.v_n, epochs.q_nb, pos_true, v_n_true, q_nb_true)
    if gyro_true_b is not None:
        out[:, _GYRO] = np.asarray(gyro_true_b, dtype=float) - epochs.gyro_b
    if acc_true_b is not None:
        out[:, _ACC] = np.asarray(acc_true_b, dtype=float) - epochs.acc_b
    return out


__all__ = ["PROPAGATION_S", "DEFAULT_ENGINE", "VERTICAL_MODES", "PairSolutions", "FilterEpochs", "SinsBdiiOutput", "SinsBdii",
           "estimation_error"]
