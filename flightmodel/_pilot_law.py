"""The virtual pilot's per-tick control law, compiled with numba (see :mod:`flightmodel.pilot`).

:class:`~flightmodel.pilot.VirtualPilot` keeps everything the law reads and writes in one
float64 buffer (``VirtualPilot._buf``) of named slots, laid out by the module-level integer
constants below:

``S_*``
    Controller state: time of the last tick, references (altitude, heading, airspeed), the
    limits the maneuver set (bank, vertical speed), integrators, filters, held stick
    positions, tremor filter states, protection flags, the noise index and the tremor
    standard deviation.
``M_*``
    The maneuver being flown: its kind (``KIND_*``) and the parameters its per-tick update
    needs (start and end time, turn progress, amplitudes, periods...), written by the
    Python ``_begin_*`` methods when a maneuver starts.
``G_*``
    The gains, and constant parts of the law's expressions (``1.6 * vs_accel``...), from
    :func:`gains_vector`, rewritten when ``VirtualPilot.gains`` is set.
``TR_*``, ``COEF_*``
    Tremor filter coefficients ``(dt, a, b, b/2)`` of the last time step and a table of up
    to ``COEF_MAX`` time steps (the pilot's step takes a few values that differ in the last
    bits), filled by Python on a miss.
``NOISE_*``
    A block of ``NOISE_BLOCK`` standard normal draws, refilled by Python from the pilot's
    ``numpy.random.Generator`` when used up (3 draws per tick with tremor).

:func:`tick` runs one pilot tick: the maneuver's per-tick update, protection, the cascaded
loops, rate limits and tremor; :func:`tick_state` is its entry point, reading the fields of
an :class:`~flightmodel.aircraft.AircraftState` tuple in place. Whatever needs Python (a
noise block, tremor coefficients for a new time step, the start of the next maneuver) makes
it return before the controller state changed (only a finished maneuver's own ``M_*``
slots may have), with a status bit saying what is needed; Python does it and calls again,
in the same tick. Protection engagements and releases are reported with status bits
alongside valid controls, for the events. The arithmetic is that of the pure-Python law it
replaced (the same IEEE operations in the same order, libm's ``sin``/``asin``/... as
Python's ``math`` calls them, no fastmath), so the controls are bit-identical to it: the
golden traces of ``tests/data/pilot_golden.npz``, recorded from it, hold them. The rate
limit (:func:`rate_limit`) and the clamp (:func:`clip`) are written once, here.
"""

from __future__ import annotations

import math

from numba import njit, types

from flightnav.nav.units import DEG, G0

G = G0  # m/s^2
_PI = math.pi
_TWO_PI = 2.0 * math.pi
I_PSI_LIM = 0.2 * DEG  # rad/s, limit of the heading integrator
ONE_DEG = 1.0 * DEG  # rad, a turn ends this close to its heading

# -- controller state --------------------------------------------------------------------
S_T = 0  # s, time of the last tick
S_ALT_REF = 1  # m
S_HDG_REF = 2  # rad
S_SPD_REF = 3  # m/s, true airspeed
S_BANK_LIM = 4  # rad, bank limit of the current maneuver
S_VS_LIM = 5  # m/s, vertical-speed limit of the current maneuver
S_THETA_HOLD = 6  # rad, pitch held by wings level and pitch doublets
S_I_PSI = 7  # integrators ...
S_I_ROLL = 8
S_I_VS = 9
S_I_PITCH = 10
S_I_RUD = 11
S_I_THR = 12
S_OFF_LP = 13  # rad, low-passed pitch - flight-path offset
S_VS_CMD = 14  # m/s, rate-limited vertical-speed command
S_PITCH_MODE_PREV = 15  # 1: the last tick held a pitch (bumpless transfer)
S_THETA_C = 16  # rad, last pitch command
S_ROLL = 17  # held stick positions (after rate limiting, before tremor)
S_PITCH = 18
S_RUDDER = 19
S_THR = 20
S_N_ROLL = 21  # tremor filter states, stick units
S_N_PITCH = 22
S_N_RUD = 23
S_PROT_LOW = 24  # 1: low-speed protection engaged
S_PROT_HIGH = 25  # 1: overspeed protection engaged
S_TREMOR = 26  # stick units, standard deviation of the tremor
S_NI = 27  # index of the next unused noise draw (NOISE_BLOCK: used up)
S_DT = 28  # s, the time step of a NEED_COEF return
# -- the maneuver being flown ------------------------------------------------------------
M_KIND = 29  # KIND_*
M_T0 = 30  # s, start
M_T_END = 31  # s, end (timed maneuvers) or timeout
M_TURN_REM = 32  # rad, signed heading change still to turn
M_TURN_LAST_PSI = 33  # rad, heading at the last tick
M_TURN_BANK = 34  # rad
M_AMP = 35  # rad, doublet amplitude or s-turn bank
M_PERIOD = 36  # s, doublet period
M_HALF = 37  # s, s-turn half period
M_COUNT = 38  # s-turns
M_ROLL_AMP = 39  # rad, wobble
M_PITCH_AMP = 40  # rad, wobble
M_W_ROLL = 41  # rad/s, wobble
M_W_PITCH = 42  # rad/s, wobble
M_T_IN = 43  # s, speed change: since when within 1 m/s of the target ...
M_T_IN_SET = 44  # ... if 1
# -- gains (gains_vector order) ----------------------------------------------------------
G_V_LOW = 45
G_V_HIGH = 46
G_SPD_MIN_CAS = 47  # v_low + 5
G_SPD_MAX_CAS = 48  # v_high - 8
G_K_PSI = 49
G_KI_PSI = 50
G_V_REF = 51
G_SPEED_EXP = 52
G_K_BANK = 53
G_P_MAX = 54
G_N_P_MAX = 55  # -p_max
G_ROLL_STICK_PER_P = 56
G_K_P = 57
G_KI_BANK = 58
G_OFFSET_TAU_S = 59
G_K_H = 60
G_VS_ACC16 = 61  # 1.6 vs_accel
G_N_VS_ACC16 = 62  # -1.6 vs_accel
G_VS_ACCEL = 63
G_SPEED_MARGIN = 64
G_VS_TRACK = 65
G_K_VS = 66
G_PITCH_MIN = 67
G_PITCH_MAX = 68
G_KI_VS = 69
G_K_PROT = 70
G_K_THETA = 71
G_Q_MAX = 72
G_N_Q_MAX = 73  # -q_max
G_PITCH_STICK_PER_Q = 74
G_K_Q = 75
G_NZ_MAX = 76
G_NZ_MIN = 77
G_K_NZ = 78
G_KI_THETA = 79
G_K_BETA = 80
G_K_R = 81
G_KI_BETA = 82
G_K_V = 83
G_THR_PER_VS = 84
G_KI_V = 85
G_ROLL_RATE = 86
G_PITCH_RATE = 87
G_RUDDER_RATE = 88
G_THROTTLE_RATE = 89
G_FIRST, G_END = G_V_LOW, G_THROTTLE_RATE + 1
# -- tremor coefficients -----------------------------------------------------------------
TR_DT = 90  # s, time step of the coefficients in use (-1: none)
TR_A = 91  # exp(-dt / tau)
TR_B = 92  # tremor * sqrt(1 - a**2)
TR_HALF_B = 93  # b / 2 (the rudder's)
COEF_N = 94  # entries in the table
COEF_MAX = 64  # entries the table holds (then it is emptied)
COEF_0 = 95  # the table: COEF_MAX rows of (dt, a, b, b/2)
# -- noise -------------------------------------------------------------------------------
NOISE_BLOCK = 3 * 1024  # draws per block
NOISE_0 = COEF_0 + 4 * COEF_MAX
BUF_SIZE = NOISE_0 + NOISE_BLOCK

# maneuver kinds (M_KIND)
KIND_HOLD_FOREVER = 0  # after the list: hold the references
KIND_HOLD = 1
KIND_WINGS_LEVEL = 2
KIND_TURN = 3
KIND_CLIMB = 4
KIND_SPEED = 5
KIND_ROLL_DOUBLET = 6
KIND_PITCH_DOUBLET = 7
KIND_S_TURNS = 8
KIND_WOBBLE = 9

# status bits returned by tick(); the first three come before any state changed
NEED_NOISE = 1  # refill the noise block, set S_NI = 0, call again
NEED_COEF = 2  # add the tremor coefficients of dt = buf[S_DT], call again
MANEUVER_DONE = 4  # start the next maneuver, call again
TIMED_OUT = 8  # (with MANEUVER_DONE) ... it ended by its timeout: an event
RETRY = NEED_NOISE | NEED_COEF | MANEUVER_DONE
PROT_LOW_ON = 16  # protection events, with valid controls
PROT_LOW_OFF = 32
PROT_HIGH_ON = 64
PROT_HIGH_OFF = 128

#: The :class:`~flightmodel.aircraft.AircraftState` field order :func:`tick_state` reads
#: (``flightmodel.pilot`` passes states in this layout, and converts those of another).
STATE_FIELDS = ("t_s", "lat_rad", "lon_rad", "h_m", "v_n", "roll_rad", "pitch_rad", "heading_rad", "p", "q", "r",
                "nz", "airspeed_m_s", "calibrated_airspeed_m_s", "alpha_rad", "beta_rad", "h_agl_m")
I_T_S = 0
I_H_M = 3
I_V_N = 4
I_ROLL_RAD = 5
I_PITCH_RAD = 6
I_HEADING_RAD = 7
I_P = 8
I_Q = 9
I_R = 10
I_NZ = 11
I_AIRSPEED = 12
I_CAS = 13
I_BETA_RAD = 15
_F8 = types.float64
#: numba type of a state in :data:`STATE_FIELDS` layout: floats, ``v_n`` a 3-tuple of floats.
STATE_TYPE = types.Tuple((_F8, _F8, _F8, _F8, types.UniTuple(_F8, 3)) + (_F8,) * 12)
#: Signature of :func:`tick_state`: (status, (roll, pitch, rudder, throttle)) of (buffer, state).
SIGNATURE = types.Tuple((types.int64, types.UniTuple(_F8, 4)))(types.float64[::1], STATE_TYPE)


def gains_vector(g) -> tuple:
    """The ``G_*`` slots (``G_FIRST`` to ``G_END``) of a :class:`~flightmodel.pilot.PilotGains`,
    with the constant parts of the law's expressions precomputed (each exactly as the law
    evaluates it)."""
    return (
        g.v_low, g.v_high, g.v_low + 5.0, g.v_high - 8.0,
        g.k_psi, g.ki_psi,
        g.v_ref, g.speed_exp, g.k_bank, g.p_max, -g.p_max, g.roll_stick_per_p, g.k_p, g.ki_bank,
        g.offset_tau_s, g.k_h, 1.6 * g.vs_accel, -1.6 * g.vs_accel, g.vs_accel, g.speed_margin, g.vs_track,
        g.k_vs, g.pitch_min, g.pitch_max, g.ki_vs, g.k_prot,
        g.k_theta, g.q_max, -g.q_max, g.pitch_stick_per_q, g.k_q, g.nz_max, g.nz_min, g.k_nz, g.ki_theta,
        g.k_beta, g.k_r, g.ki_beta,
        g.k_v, g.thr_per_vs, g.ki_v,
        g.roll_rate, g.pitch_rate, g.rudder_rate, g.throttle_rate,
    )


_NO_CONTROLS = (0.0, 0.0, 0.0, 0.0)


@njit(cache=True)
def rate_limit(held, target, max_step):
    """``held`` moved toward ``target`` by at most ``max_step`` (>= 0): the rate limit of
    every stick and of the vertical-speed command (``held + -max_step`` is
    ``held - max_step``: the same IEEE operation)."""
    y = target - held
    if y > max_step:
        return held + max_step
    if y < -max_step:
        return held + -max_step
    return held + y


@njit(cache=True)
def clip(v, lo, hi):
    """``v`` kept in ``[lo, hi]`` (``hi`` tested first; NaN stays NaN)."""
    if v > hi:
        return hi
    if v < lo:
        return lo
    return v


@njit(cache=True)
def tick(x, vz, t, h, phi, theta, psi, p, q, r, nz, V, cas, beta):
    """One pilot tick of the control law (see :mod:`flightmodel.pilot` for the loops).

    Parameters
    ----------
    x : numpy.ndarray
        The pilot's float64 buffer (``BUF_SIZE`` slots), read and updated in place.
    vz : float
        Vertical speed (``v_n[2]``, up), m/s.
    t, h, phi, theta, psi, p, q, r, nz, V, cas, beta : float
        The :class:`~flightmodel.aircraft.AircraftState` fields ``t_s`` (s), ``h_m`` (m),
        ``roll_rad``, ``pitch_rad``, ``heading_rad`` (rad), ``p``, ``q``, ``r`` (rad/s),
        ``nz`` (g), ``airspeed_m_s``, ``calibrated_airspeed_m_s`` (m/s), ``beta_rad`` (rad).

    Returns
    -------
    status : int
        0, or status bits (``NEED_*``, ``MANEUVER_DONE`` with ``TIMED_OUT``: nothing changed,
        call again once Python did its part; ``PROT_*``: protection events).
    controls : tuple of float
        (roll, pitch, rudder, throttle) in flightnav's convention (zeros with a retry bit).
    """
    dt = t - x[S_T]
    if dt < 0.0:
        dt = 0.0
    elif dt > 0.5:
        dt = 0.5

    # -- what the tremor needs, before anything changes ----------------------------------
    tremor_on = x[S_TREMOR] > 0.0 and dt > 0.0
    ni = 0
    a = b = half_b = 0.0
    if tremor_on:
        ni = int(x[S_NI])
        if ni + 3 > NOISE_BLOCK:
            return NEED_NOISE, _NO_CONTROLS
        if dt != x[TR_DT]:
            found = False
            for j in range(int(x[COEF_N])):
                row = COEF_0 + 4 * j
                if x[row] == dt:
                    x[TR_DT] = dt
                    x[TR_A] = x[row + 1]
                    x[TR_B] = x[row + 2]
                    x[TR_HALF_B] = x[row + 3]
                    found = True
                    break
            if not found:
                x[S_DT] = dt
                return NEED_COEF, _NO_CONTROLS
        a = x[TR_A]
        b = x[TR_B]
        half_b = x[TR_HALF_B]

    # -- maneuver: bank/pitch additions and modes ------------------------------------------
    bank_add = 0.0
    hdg_hold = True
    pitch_add = 0.0
    pitch_mode = False
    kind = int(x[M_KIND])
    if kind == KIND_HOLD_FOREVER:
        pass
    elif kind == KIND_HOLD:
        if t >= x[M_T_END]:
            return MANEUVER_DONE, _NO_CONTROLS
    elif kind == KIND_WINGS_LEVEL:
        if t >= x[M_T_END]:
            return MANEUVER_DONE, _NO_CONTROLS
        hdg_hold = False
        pitch_mode = True
    elif kind == KIND_TURN:
        rem = x[M_TURN_REM] - ((psi - x[M_TURN_LAST_PSI] + _PI) % _TWO_PI - _PI)
        x[M_TURN_REM] = rem
        x[M_TURN_LAST_PSI] = psi
        if -ONE_DEG < rem < ONE_DEG:
            return MANEUVER_DONE, _NO_CONTROLS
        if t >= x[M_T_END]:
            return MANEUVER_DONE | TIMED_OUT, _NO_CONTROLS
        v = V
        if not v > 5.0:
            v = 5.0
        bank = math.atan(v * x[G_K_PSI] * abs(rem) / G)
        if bank > x[M_TURN_BANK]:
            bank = x[M_TURN_BANK]
        bank_add = bank if rem > 0 else -bank
        hdg_hold = False
    elif kind == KIND_CLIMB:
        if abs(x[S_ALT_REF] - h) < 3.0:
            return MANEUVER_DONE, _NO_CONTROLS
        if t >= x[M_T_END]:
            return MANEUVER_DONE | TIMED_OUT, _NO_CONTROLS
    elif kind == KIND_SPEED:
        if abs(V - x[S_SPD_REF]) < 1.0:
            if x[M_T_IN_SET] == 0.0:
                x[M_T_IN_SET] = 1.0
                x[M_T_IN] = t
            elif t - x[M_T_IN] >= 5.0:
                return MANEUVER_DONE, _NO_CONTROLS
        else:
            x[M_T_IN_SET] = 0.0
        if t >= x[M_T_END]:
            return MANEUVER_DONE | TIMED_OUT, _NO_CONTROLS
    elif kind == KIND_ROLL_DOUBLET:
        y = (t - x[M_T0]) / x[M_PERIOD]
        if y < 0.5:
            bank_add = x[M_AMP]
        elif y < 1.0:
            bank_add = -x[M_AMP]
        elif not y < 1.5:
            return MANEUVER_DONE, _NO_CONTROLS
        hdg_hold = False
    elif kind == KIND_PITCH_DOUBLET:
        y = (t - x[M_T0]) / x[M_PERIOD]
        if y < 0.5:
            pitch_add = x[M_AMP]
        elif y < 1.0:
            pitch_add = -x[M_AMP]
        elif not y < 1.5:
            return MANEUVER_DONE, _NO_CONTROLS
        pitch_mode = True
    elif kind == KIND_S_TURNS:
        k = int((t - x[M_T0]) / x[M_HALF])
        if k >= x[M_COUNT]:
            return MANEUVER_DONE, _NO_CONTROLS
        bank_add = x[M_AMP] if k % 2 == 0 else -x[M_AMP]
        hdg_hold = False
    elif kind == KIND_WOBBLE:
        if t >= x[M_T_END]:
            return MANEUVER_DONE, _NO_CONTROLS
        y = t - x[M_T0]
        bank_add = x[M_ROLL_AMP] * math.sin(x[M_W_ROLL] * y)
        pitch_add = x[M_PITCH_AMP] * math.sin(x[M_W_PITCH] * y)

    # from here on the tick goes through
    status = 0
    x[S_T] = t
    if V < 5.0:
        V = 5.0
    bank_lim = x[S_BANK_LIM]

    # -- protection (calibrated airspeed) -------------------------------------------------
    low = x[G_V_LOW] - cas  # > 0: below the low-speed limit
    high = cas - x[G_V_HIGH]  # > 0: above the high-speed limit
    prot_low = x[S_PROT_LOW] != 0.0
    prot_high = x[S_PROT_HIGH] != 0.0
    if prot_low:
        if low < -3.0:
            prot_low = False
            status |= PROT_LOW_OFF
    elif low > 0.0:
        prot_low = True
        status |= PROT_LOW_ON
    if prot_high:
        if high < -5.0:
            prot_high = False
            status |= PROT_HIGH_OFF
    elif high > 0.0:
        prot_high = True
        status |= PROT_HIGH_ON
    x[S_PROT_LOW] = 1.0 if prot_low else 0.0
    x[S_PROT_HIGH] = 1.0 if prot_high else 0.0
    if prot_low:
        bank_lim *= 0.5

    # -- lateral: heading -> bank command -------------------------------------------------
    phi_c = bank_add
    if hdg_hold:
        e_psi = (x[S_HDG_REF] - psi + _PI) % _TWO_PI - _PI  # wrapped to [-pi, pi)
        i_psi = x[S_I_PSI]
        rate_c = x[G_K_PSI] * e_psi + i_psi
        if -0.05 < e_psi < 0.05:
            i_psi += x[G_KI_PSI] * e_psi * dt
            i_psi = clip(i_psi, -I_PSI_LIM, I_PSI_LIM)
            x[S_I_PSI] = i_psi
        phi_c += math.atan(V * rate_c / G)
    phi_c = clip(phi_c, -bank_lim, bank_lim)

    # -- bank -> roll stick -----------------------------------------------------------------
    scale = (x[G_V_REF] / V) ** x[G_SPEED_EXP]
    e_phi = phi_c - phi
    p_c = x[G_K_BANK] * e_phi
    p_c = clip(p_c, x[G_N_P_MAX], x[G_P_MAX])
    i_roll = x[S_I_ROLL]
    roll_raw = x[G_ROLL_STICK_PER_P] * scale * (p_c + x[G_K_P] * (p_c - p)) + i_roll
    if -0.1 < e_phi < 0.1 and -0.9 < roll_raw < 0.9:
        i_roll += x[G_KI_BANK] * e_phi * dt
        i_roll = clip(i_roll, -0.3, 0.3)
        x[S_I_ROLL] = i_roll

    # -- speed target, kept inside the protection limits (5 and 8 m/s calibrated) ----------
    spd = x[S_SPD_REF]
    if cas > 1.0:
        y = V / cas  # true / calibrated airspeed
        if spd < x[G_SPD_MIN_CAS] * y:
            spd = x[G_SPD_MIN_CAS] * y
        elif spd > x[G_SPD_MAX_CAS] * y:
            spd = x[G_SPD_MAX_CAS] * y

    # -- vertical: altitude -> vs -> pitch command ------------------------------------------
    vs = vz
    # attitude offset of the flight path, low-passed (see the module docstring of pilot.py)
    y = vs / V
    if not (-0.99 < y < 0.99):
        y = 0.99 if y > 0 else -0.99
    off_lp = x[S_OFF_LP]
    offset_tau_s = x[G_OFFSET_TAU_S]
    off_lp += (theta - math.asin(y) - off_lp) * (dt / offset_tau_s if dt < offset_tau_s else 1.0)
    x[S_OFF_LP] = off_lp
    if pitch_mode:
        theta_c = x[S_THETA_HOLD] + pitch_add
        vs_base = 0.0
        x[S_VS_CMD] = vs
        x[S_PITCH_MODE_PREV] = 1.0
    else:
        vs_lim = x[S_VS_LIM]
        e_h = x[S_ALT_REF] - h
        vs_c = x[G_K_H] * e_h
        if e_h > 0.0:  # no faster than a level-off at 0.8 vs_accel can stop
            y = math.sqrt(x[G_VS_ACC16] * e_h)
            if vs_c > y:
                vs_c = y
        else:
            y = -math.sqrt(x[G_N_VS_ACC16] * e_h)
            if vs_c < y:
                vs_c = y
        vs_c = clip(vs_c, -vs_lim, vs_lim)
        # energy: give up climb (descent) rate when the speed falls (rises) too far
        dv = spd - V
        m = x[G_SPEED_MARGIN] * spd
        if vs_c > 0.0:
            if dv > m:
                f = 1.0 - (dv - m) / m
                vs_c *= f if f > 0.0 else 0.0  # max(0.0, f)
        elif vs_c < 0.0 and dv < -1.5 * m:
            f = 1.0 - (-dv - 1.5 * m) / (1.5 * m)
            vs_c *= f if f > 0.0 else 0.0
        # vertical acceleration limit: smooth pitch-overs
        vs_c = rate_limit(x[S_VS_CMD], vs_c, x[G_VS_ACCEL] * dt)
        if pitch_add == 0.0:  # ... that does not run away from what the aircraft achieves
            vs_track = x[G_VS_TRACK]
            vs_c = clip(vs_c, vs - vs_track, vs + vs_track)
            vs_base = vs_c
            x[S_VS_CMD] = vs_c
        else:  # pitch excitation on top of the path: do not fight it
            vs_base = vs_c
            x[S_VS_CMD] = vs_c
            vs_c += V * math.sin(pitch_add)
        y = vs_c / V
        if not (-0.9 < y < 0.9):
            y = 0.9 if y > 0 else -0.9
        base = math.asin(y) + off_lp + x[G_K_VS] * (vs_c - vs) / V
        if x[S_PITCH_MODE_PREV] != 0.0:  # bumpless transfer from pitch hold
            i_vs = x[S_THETA_C] - base
            i_vs = clip(i_vs, -0.15, 0.15)
            x[S_PITCH_MODE_PREV] = 0.0
        else:
            i_vs = x[S_I_VS]
        theta_c = base + i_vs
        if x[G_PITCH_MIN] < theta_c < x[G_PITCH_MAX] and not (prot_low or prot_high):
            i_vs += x[G_KI_VS] * (vs_c - vs) / V * dt
            i_vs = clip(i_vs, -0.15, 0.15)
        x[S_I_VS] = i_vs
    # nose down from 3 m/s above the low limit, nose up from 5 m/s below the high one
    if low > -3.0:
        theta_c -= x[G_K_PROT] * (low + 3.0)
    elif high > -5.0:
        theta_c += x[G_K_PROT] * (high + 5.0)
    theta_c = clip(theta_c, x[G_PITCH_MIN], x[G_PITCH_MAX])
    x[S_THETA_C] = theta_c

    # -- pitch -> pitch stick ---------------------------------------------------------------
    e_th = theta_c - theta
    q_c = x[G_K_THETA] * e_th
    q_c = clip(q_c, x[G_N_Q_MAX], x[G_Q_MAX])
    sin_phi = math.sin(phi)
    if -1.2 < phi < 1.2:
        q_c += G / V * sin_phi * math.tan(phi)
    i_pitch = x[S_I_PITCH]
    pitch_raw = x[G_PITCH_STICK_PER_Q] * scale * (q_c + x[G_K_Q] * (q_c - q)) + i_pitch
    if nz > x[G_NZ_MAX]:
        pitch_raw -= x[G_K_NZ] * (nz - x[G_NZ_MAX])
    elif nz < x[G_NZ_MIN]:
        pitch_raw += x[G_K_NZ] * (x[G_NZ_MIN] - nz)
    if -0.05 < e_th < 0.05 and -0.9 < pitch_raw < 0.9:
        i_pitch += x[G_KI_THETA] * e_th * dt
        i_pitch = clip(i_pitch, -0.5, 0.5)
        x[S_I_PITCH] = i_pitch

    # -- rudder: coordination and yaw damping -----------------------------------------------
    i_rud = x[S_I_RUD]
    rud_raw = i_rud + x[G_K_BETA] * beta - x[G_K_R] * (r - G * sin_phi * math.cos(theta) / V)
    if -0.9 < rud_raw < 0.9:
        i_rud += x[G_KI_BETA] * beta * dt
        i_rud = clip(i_rud, -0.3, 0.3)
        x[S_I_RUD] = i_rud

    # -- throttle: airspeed -----------------------------------------------------------------
    e_v = spd - V
    p_thr = x[G_K_V] * e_v
    p_thr = clip(p_thr, -0.3, 0.3)
    i_thr = x[S_I_THR]
    thr_raw = i_thr + p_thr + x[G_THR_PER_VS] * vs_base
    if -0.1 * spd < e_v < 0.1 * spd and not (
        (thr_raw >= 1.0 and e_v > 0.0) or (thr_raw <= 0.0 and e_v < 0.0) or prot_low or prot_high
    ):
        i_thr += x[G_KI_V] * e_v * dt
        i_thr = clip(i_thr, 0.0, 1.0)
        x[S_I_THR] = i_thr
    if prot_low:
        thr_raw = 1.0
    elif prot_high:
        thr_raw = 0.0

    # -- rate limits, then the held positions kept inside the travel ------------------------
    roll = clip(rate_limit(x[S_ROLL], roll_raw, x[G_ROLL_RATE] * dt), -1.0, 1.0)
    x[S_ROLL] = roll
    pitch = clip(rate_limit(x[S_PITCH], pitch_raw, x[G_PITCH_RATE] * dt), -1.0, 1.0)
    x[S_PITCH] = pitch
    rudder = clip(rate_limit(x[S_RUDDER], rud_raw, x[G_RUDDER_RATE] * dt), -1.0, 1.0)
    x[S_RUDDER] = rudder
    thr = clip(rate_limit(x[S_THR], thr_raw, x[G_THROTTLE_RATE] * dt), 0.0, 1.0)
    x[S_THR] = thr

    # -- tremor -----------------------------------------------------------------------------
    if tremor_on:
        y = a * x[S_N_ROLL] + b * x[NOISE_0 + ni]
        x[S_N_ROLL] = y
        roll += y
        y = a * x[S_N_PITCH] + b * x[NOISE_0 + ni + 1]
        x[S_N_PITCH] = y
        pitch += y
        y = a * x[S_N_RUD] + half_b * x[NOISE_0 + ni + 2]
        x[S_N_RUD] = y
        rudder += y
        x[S_NI] = ni + 3
        roll = clip(roll, -1.0, 1.0)
        pitch = clip(pitch, -1.0, 1.0)
        rudder = clip(rudder, -1.0, 1.0)
    return status, (roll, pitch, rudder, thr)


@njit(cache=True)
def tick_state(x, s):
    """:func:`tick` of a state tuple in :data:`STATE_FIELDS` layout (an ``AircraftState``
    as it is: no Python-level unpacking)."""
    return tick(x, s[I_V_N][2], s[I_T_S], s[I_H_M], s[I_ROLL_RAD], s[I_PITCH_RAD], s[I_HEADING_RAD], s[I_P], s[I_Q],
                s[I_R], s[I_NZ], s[I_AIRSPEED], s[I_CAS], s[I_BETA_RAD])


_entry = None


def compiled_tick():
    """The compiled :func:`tick_state` for :data:`SIGNATURE`, compiled (or loaded from
    numba's cache) on the first call.

    Returns the overload's entry point (what ``Dispatcher.compile`` returns), which skips
    the dispatcher's argument typing (about 0.2 µs per call). Its arguments must be of the
    signature's types: a C-contiguous float64 buffer and a tuple of 17 real numbers with a
    tuple of 3 at ``v_n``'s place. A tuple of other contents raises ``TypeError`` before the
    law runs, but anything that is not a tuple of at least 5 items crashes the process
    (numba's unboxing then reads the nested tuple of a NULL): callers check.
    """
    global _entry
    if _entry is None:
        entry = tick_state.compile(SIGNATURE)
        _entry = entry if callable(entry) else tick_state
    return _entry
