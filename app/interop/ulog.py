"""PX4 ULog import (through pyulog): the IMU, GPS, barometer and the vehicle's own EKF as reference.

Topics, fields and units are PX4's uORB message definitions (``msg/*.msg``; docs/interop.md has
the column table). Everything is converted once, here:

* IMU: ``vehicle_imu`` (``delta_angle`` rad, ``delta_velocity`` m/s over ``delta_*_dt`` us, at
  ``timestamp_sample``) if the log has it, else ``sensor_combined`` (``gyro_rad`` rad/s over
  ``gyro_integral_dt`` us, ``accelerometer_m_s2`` over ``accelerometer_integral_dt`` us, at
  ``timestamp``: increments = rate x integral dt); body Forward-Right-Down -> Right-Forward-Up
  (the permutation ``[y, x, -z]``, :func:`.common.rfu_to_frd`). Of several instances
  (``multi_id``) instance 0 is taken.
* GNSS: ``sensor_gps`` or ``vehicle_gps_position``: ``latitude_deg``/``longitude_deg`` (float64 deg)
  or ``lat``/``lon`` (int32 1e-7 deg); ``altitude_ellipsoid_m`` or ``alt_ellipsoid`` (int32 mm),
  else the AMSL altitude (noted); ``vel_n_m_s, vel_e_m_s, vel_d_m_s`` NED -> ENU; ``eph`` -> the
  east and north sigmas each and ``epv`` -> the up sigma (PX4's EKF2 uses ``eph`` as the standard
  deviation of each horizontal axis: ``obs_var(0) = obs_var(1) = sq(hacc)``); ``s_variance_m_s``
  -> each velocity sigma; ``fix_type`` -> quality, ``satellites_used`` -> n_sat; fixes with
  ``fix_type < 3`` are dropped.
* Baro: ``vehicle_air_data.baro_alt_meter`` (m above MSL by the ISA and QNH, as recorded).
* Reference "vehicle EKF": ``vehicle_global_position`` (lat, lon deg; ``alt_ellipsoid`` m, else
  ``alt`` AMSL) with ``vehicle_local_position`` (``vx, vy, vz`` NED m/s, linearly interpolated)
  and ``vehicle_attitude`` (``q``, FRD -> NED, Hamilton wxyz; normalized linear interpolation
  with sign continuity) at the global position's times.

Times are PX4's microseconds since boot -> s ("PX4 time since boot"); a GPS ``time_utc_usec``
gives the GPS week (UTC + :data:`.common.GPS_LEAP_S`), noted with the boot's second of week.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np

from flightnav.nav.attitude import dcm_to_q, q_to_dcm

from ..flightfile.measured import BaroRecord, GnssRecord, ImuRecord, MeasuredLog, ReferenceRecord
from ..text import one_line
from .common import GPS_LEAP_S, SECONDS_PER_WEEK, LogError, enu_to_ned, rfu_to_frd

__all__ = ["IMU_TOPICS", "GPS_TOPICS", "TOPICS", "REFERENCE_LABEL", "load", "imu_record", "gnss_record", "baro_record",
           "reference_record", "q_nb_from_px4", "nlerp", "gps_week_of", "read"]

#: IMU topics, in order of preference.
IMU_TOPICS = ("vehicle_imu", "sensor_combined")
#: GNSS topics, in order of preference.
GPS_TOPICS = ("sensor_gps", "vehicle_gps_position")
#: Every topic the importer reads.
TOPICS = IMU_TOPICS + GPS_TOPICS + ("vehicle_air_data", "vehicle_global_position", "vehicle_local_position",
                                    "vehicle_attitude")
REFERENCE_LABEL = "vehicle EKF"
#: ``sensor_combined.accelerometer_timestamp_relative`` of an invalid accelerometer sample.
RELATIVE_TIMESTAMP_INVALID = 2147483647
#: A 3D fix (PX4 ``fix_type``: 0-1 none, 2 2D, 3 3D, 4 DGPS, 5 RTK float, 6 RTK fixed, 8 extrapolated).
MIN_FIX_TYPE = 3
_US = 1e-6
_GPS_EPOCH_UNIX_S = 315964800  # 1980-01-06T00:00:00Z
_T = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


class _Watched(io.BufferedReader):
    """A file whose reads note a short one (the log ends inside a message: it was cut)."""

    cut = False

    def read(self, size=-1, /):
        b = super().read(size)
        if size is not None and size > 0 and 0 < len(b) < size:
            self.cut = True
        return b


def load(path) -> tuple[dict, dict]:
    """``({topic: {multi_id: {field: array}}}, facts)`` of a ULog file, for :data:`TOPICS` only.

    ``facts``: ``cut`` (the file ends inside a message), ``corrupt`` (pyulog skipped corrupt
    data), ``topics`` (the message formats the log defines: its topics and their nested types). pyulog's own prints are swallowed. Raises
    :class:`LogError` (one line) for a file pyulog cannot read.
    """
    from pyulog import ULog
    from pyulog.core import ULogException

    path = Path(path)
    try:
        raw = open(path, "rb", buffering=0)  # noqa: SIM115  (closed by pyulog, or below)
    except OSError as exc:
        raise LogError(f"{path}: cannot be opened ({one_line(exc.strerror or exc)}); check the path and its permissions") from None
    fh = _Watched(raw, 1 << 16)
    sink = io.StringIO()
    try:
        with contextlib.redirect_stdout(sink):
            ulog = ULog(fh, list(TOPICS), True)
    except ULogException as exc:
        raise LogError(f"{path}: is not a readable PX4 ULog file ({one_line(exc) or type(exc).__name__}); "
                       "give the .ulg the flight controller wrote (a file cut inside its header cannot be read)") from None
    except Exception as exc:  # noqa: BLE001  (struct.error, IndexError...: any parser failure on a damaged file is the file's)
        raise LogError(f"{path}: cannot be parsed as a PX4 ULog file ({type(exc).__name__}: {one_line(exc)}); "
                       "the file is damaged: copy it again from the flight controller") from None
    finally:
        if not fh.closed:
            fh.close()
    topics: dict[str, dict[int, dict]] = {}
    for d in ulog.data_list:
        topics.setdefault(d.name, {})[int(d.multi_id)] = d.data
    return topics, {"cut": fh.cut, "corrupt": bool(ulog.file_corruption), "topics": sorted(ulog.message_formats)}


def _instance0(topics, name, notes) -> dict | None:
    inst = topics.get(name)
    if not inst:
        return None
    if len(inst) > 1:
        notes.append(f"{name} has {len(inst)} instances (multi_id {', '.join(map(str, sorted(inst)))}): instance "
                     f"{min(inst)} used")
    return inst[min(inst)]


def _vec(d, field, n=3) -> np.ndarray:
    return np.column_stack([np.asarray(d[f"{field}[{i}]"], np.float64) for i in range(n)])


def _has(d, *fields) -> bool:
    return all(f in d or f"{f}[0]" in d for f in fields)


def _time_s(d, field="timestamp") -> np.ndarray:
    return np.asarray(d[field], np.float64) * _US


def _sample_time_s(d) -> np.ndarray:
    """``timestamp_sample`` (the time of the raw data the message is of) where the topic has it, else ``timestamp``."""
    if "timestamp_sample" in d and np.all(np.asarray(d["timestamp_sample"]) > 0):
        return _time_s(d, "timestamp_sample")
    return _time_s(d)


def _valid_rows(d, t, flags, what, notes):
    """Drop the rows where any of the topic's validity ``flags`` (those it has) is false."""
    have = [f for f in flags if f in d]
    if not have:
        return d, t
    ok = np.logical_and.reduce([np.asarray(d[f], bool) for f in have])
    if not ok.all():
        notes.append(f"{what}: {int((~ok).sum())} rows with {' or '.join(have)} false dropped")
        d, t = _keep(d, ok), t[ok]
    return d, t


def _increasing(t) -> np.ndarray:
    """Mask of the rows whose time is after every earlier row's (drops repeats and steps back)."""
    keep = np.ones(t.size, bool)
    if t.size > 1:
        keep[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
    return keep


def _keep(d: dict, mask) -> dict:
    return {k: np.asarray(v)[mask] for k, v in d.items()}


def _drop_repeats(d: dict, t: np.ndarray, what: str, notes) -> tuple[dict, np.ndarray]:
    keep = _increasing(t)
    if not keep.all():
        notes.append(f"{what}: {int((~keep).sum())} rows whose time does not increase dropped")
        d, t = _keep(d, keep), t[keep]
    return d, t


def imu_record(topics, notes, rate_hz=None) -> ImuRecord:
    """The measured increments (RFU) from ``vehicle_imu`` or else ``sensor_combined`` (instance 0)."""
    d = _instance0(topics, "vehicle_imu", notes)
    dt_s = None  # each sample's integration interval, s, when the log has it
    if d is not None and _has(d, "timestamp_sample", "delta_angle", "delta_velocity"):
        t = _time_s(d, "timestamp_sample")
        d, t = _drop_repeats(d, t, "vehicle_imu", notes)
        dtheta_frd, dv_frd = _vec(d, "delta_angle"), _vec(d, "delta_velocity")
        if _has(d, "delta_angle_dt", "delta_velocity_dt"):
            gap = np.abs(np.asarray(d["delta_angle_dt"], float) - np.asarray(d["delta_velocity_dt"], float))
            if gap.size and gap.max() > 0:
                notes.append(f"vehicle_imu: delta_angle_dt and delta_velocity_dt differ by up to {gap.max():.0f} us; "
                             "one time per sample (timestamp_sample) kept")
            dt_s = np.asarray(d["delta_angle_dt"], np.float64) * _US
        notes.append("IMU from vehicle_imu: delta_angle, delta_velocity at timestamp_sample, FRD -> RFU")
    else:
        d = _instance0(topics, "sensor_combined", notes)
        if d is None or not _has(d, "gyro_rad", "gyro_integral_dt", "accelerometer_m_s2", "accelerometer_integral_dt"):
            return None
        t = _time_s(d)
        if "accelerometer_timestamp_relative" in d:
            rel = np.asarray(d["accelerometer_timestamp_relative"], np.int64)
            bad = rel == RELATIVE_TIMESTAMP_INVALID
            if bad.any():
                notes.append(f"sensor_combined: {int(bad.sum())} rows with an invalid accelerometer sample dropped")
                d, t, rel = _keep(d, ~bad), t[~bad], rel[~bad]
            if rel.size and np.abs(rel).max() > 0:
                notes.append(f"sensor_combined: accelerometer samples up to {np.abs(rel).max()} us from the gyro's "
                             "(accelerometer_timestamp_relative): one time per sample (the gyro's) kept")
        d, t = _drop_repeats(d, t, "sensor_combined", notes)
        dt_g = np.asarray(d["gyro_integral_dt"], np.float64) * _US
        dt_a = np.asarray(d["accelerometer_integral_dt"], np.float64) * _US
        dtheta_frd = _vec(d, "gyro_rad") * dt_g[:, None]
        dv_frd = _vec(d, "accelerometer_m_s2") * dt_a[:, None]
        dt_s = dt_g
        notes.append("IMU from sensor_combined given as rates: increments = gyro_rad x gyro_integral_dt and "
                     "accelerometer_m_s2 x accelerometer_integral_dt, at timestamp, FRD -> RFU")
    if dt_s is not None:
        dt_s = np.where(dt_s > 0, dt_s, np.nan)  # (an interval of 0: unknown)
    return ImuRecord(t, rfu_to_frd(dtheta_frd), rfu_to_frd(dv_frd), rate_hz=rate_hz, dt_s=dt_s)


def gps_week_of(time_utc_usec, px4_time_s) -> tuple[int, float] | None:
    """``(GPS week, GPS second of week at PX4 time 0)`` from a fix's UTC time (us) and its PX4 time (s), or None."""
    utc_s = float(time_utc_usec) * _US
    if not utc_s > 0:
        return None
    gps_s = utc_s - _GPS_EPOCH_UNIX_S + GPS_LEAP_S
    week = int(gps_s // SECONDS_PER_WEEK)
    return week, gps_s - week * SECONDS_PER_WEEK - float(px4_time_s)


def gnss_record(topics, notes) -> tuple[GnssRecord | None, tuple[int, float] | None]:
    """The 3D fixes (ENU) from ``sensor_gps`` or ``vehicle_gps_position`` (instance 0), and the GPS week."""
    name, d = None, None
    for name in GPS_TOPICS:
        d = _instance0(topics, name, notes)
        if d is not None:
            break
    if d is None:
        notes.append(f"no GPS topic ({', '.join(GPS_TOPICS)}): no GNSS fixes")
        return None, None
    if "latitude_deg" in d:
        lat, lon = (np.radians(np.asarray(d[k], np.float64)) for k in ("latitude_deg", "longitude_deg"))
    elif "lat" in d:
        lat, lon = (np.radians(np.asarray(d[k], np.float64) * 1e-7) for k in ("lat", "lon"))
    else:
        notes.append(f"{name} has no latitude field (latitude_deg or lat): no GNSS fixes")
        return None, None
    if "altitude_ellipsoid_m" in d:
        h = np.asarray(d["altitude_ellipsoid_m"], np.float64)
    elif "alt_ellipsoid" in d:
        h = np.asarray(d["alt_ellipsoid"], np.float64) * 1e-3
    else:
        h = np.asarray(d["altitude_msl_m"], np.float64) if "altitude_msl_m" in d else np.asarray(d["alt"], np.float64) * 1e-3
        notes.append(f"{name} has no ellipsoidal altitude: the AMSL altitude is used as h (datum: mean sea level, "
                     "off the ellipsoid by the geoid height)")
    t = _time_s(d)
    m = t.size
    fix = np.asarray(d["fix_type"], np.float64) if "fix_type" in d else np.full(m, np.nan)
    ok = ~(fix < MIN_FIX_TYPE) & np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h)
    if not ok.all():
        notes.append(f"{name}: {int((~ok).sum())} of {m} fixes dropped (fix_type < {MIN_FIX_TYPE}: no 3D fix, or no position)")
    v = None
    if all(k in d for k in ("vel_n_m_s", "vel_e_m_s", "vel_d_m_s")):
        v = enu_to_ned(np.column_stack([np.asarray(d[k], np.float64) for k in ("vel_n_m_s", "vel_e_m_s", "vel_d_m_s")]))
        if "vel_ned_valid" in d:
            v[~np.asarray(d["vel_ned_valid"], bool)] = np.nan
    sig_pos = sig_vel = None
    if "eph" in d and "epv" in d:
        eph, epv = np.asarray(d["eph"], np.float64), np.asarray(d["epv"], np.float64)
        sig_pos = np.column_stack([eph, eph, epv])
    if "s_variance_m_s" in d:
        sig_vel = np.repeat(np.asarray(d["s_variance_m_s"], np.float64)[:, None], 3, axis=1)
    for s in (sig_pos, sig_vel):
        if s is not None:
            s[~(s > 0)] = np.nan
    n_sat = np.asarray(d["satellites_used"], np.float64) if "satellites_used" in d else None
    rec = {"t": t, "lat": lat, "lon": lon, "h": h, "v": v, "sp": sig_pos, "sv": sig_vel, "q": fix, "n": n_sat}
    rec = {k: (None if a is None else a[ok]) for k, a in rec.items()}
    if rec["t"].size == 0:
        notes.append(f"{name}: no 3D fix in the log: no GNSS fixes")
        return None, None
    keep = _increasing(rec["t"])
    if not keep.all():
        notes.append(f"{name}: {int((~keep).sum())} fixes whose time does not increase dropped")
        rec = {k: (None if a is None else a[keep]) for k, a in rec.items()}
    week = None
    if "time_utc_usec" in d:
        utc = np.asarray(d["time_utc_usec"], np.float64)[ok][keep]
        rel = np.asarray(d.get("timestamp_time_relative", np.zeros(m)), np.float64)[ok][keep] * _US
        good = np.flatnonzero(utc > 0)
        if good.size:
            i = int(good[0])  # the UTC time is that of PX4 time timestamp + timestamp_time_relative
            week = gps_week_of(utc[i], rec["t"][i] + rel[i])
    notes.append(f"GNSS from {name}: lat lon deg -> rad, velocity NED -> ENU, eph -> east and north sigma each, epv -> up, "
                 "s_variance_m_s -> each velocity sigma")
    return GnssRecord(rec["t"], rec["lat"], rec["lon"], rec["h"], v_n=rec["v"], sigma_pos_n=rec["sp"], sigma_vel_n=rec["sv"],
                      quality=rec["q"], n_sat=rec["n"]), week


def baro_record(topics, notes) -> BaroRecord | None:
    """``vehicle_air_data.baro_alt_meter`` (instance 0) at ``timestamp_sample`` (else ``timestamp``)."""
    d = _instance0(topics, "vehicle_air_data", notes)
    if d is None or "baro_alt_meter" not in d:
        return None
    t = _sample_time_s(d)
    d, t = _drop_repeats(d, t, "vehicle_air_data", notes)
    h = np.asarray(d["baro_alt_meter"], np.float64)
    ok = np.isfinite(h)
    if not ok.any():
        return None
    notes.append("baro from vehicle_air_data.baro_alt_meter (m above MSL from the ISA and QNH, as recorded)")
    return BaroRecord(t[ok], h[ok])


def q_nb_from_px4(q_ned_frd) -> np.ndarray:
    """flightnav's ``q_nb`` (RFU -> ENU, wxyz) of PX4 attitude quaternions (FRD -> NED, wxyz): ``C_enu_rfu = T C_ned_frd T``."""
    return dcm_to_q(_T @ q_to_dcm(np.asarray(q_ned_frd, np.float64)) @ _T)


def nlerp(t_q, q, t) -> np.ndarray:
    """Quaternions ``q`` (n, 4) at times ``t_q`` resampled at ``t`` (inside ``[t_q[0], t_q[-1]]``): normalized
    linear interpolation after making the sequence sign-continuous (``q_k . q_(k-1) >= 0``)."""
    q = np.asarray(q, np.float64)
    flip = np.ones(len(q))
    if len(q) > 1:
        flip[1:] = np.cumprod(np.where(np.einsum("ij,ij->i", q[1:], q[:-1]) < 0.0, -1.0, 1.0))
    q = q * flip[:, None]
    i = np.clip(np.searchsorted(t_q, t, side="right") - 1, 0, max(len(t_q) - 2, 0))
    j = np.minimum(i + 1, len(t_q) - 1)
    span = t_q[j] - t_q[i]
    w = np.where(span > 0, (t - t_q[i]) / np.where(span > 0, span, 1.0), 0.0)[:, None]
    out = (1.0 - w) * q[i] + w * q[j]
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def reference_record(topics, notes) -> ReferenceRecord | None:
    """The vehicle's EKF (global position + local velocity + attitude) at the global position's times."""
    g = _instance0(topics, "vehicle_global_position", notes)
    lp = _instance0(topics, "vehicle_local_position", notes)
    att = _instance0(topics, "vehicle_attitude", notes)
    missing = [n for n, d in (("vehicle_global_position", g), ("vehicle_local_position", lp), ("vehicle_attitude", att))
               if d is None]
    if missing:
        notes.append(f"no reference: the log lacks {', '.join(missing)} (the vehicle EKF needs all three)")
        return None
    t = _sample_time_s(g)
    g, t = _drop_repeats(g, t, "vehicle_global_position", notes)
    g, t = _valid_rows(g, t, ("lat_lon_valid", "alt_valid"), "vehicle_global_position", notes)
    t_v = _sample_time_s(lp)
    lp, t_v = _drop_repeats(lp, t_v, "vehicle_local_position", notes)
    lp, t_v = _valid_rows(lp, t_v, ("v_xy_valid", "v_z_valid"), "vehicle_local_position", notes)
    t_a = _sample_time_s(att)
    att, t_a = _drop_repeats(att, t_a, "vehicle_attitude", notes)
    if min(t.size, t_v.size, t_a.size) < 2:
        notes.append("no reference: vehicle_global_position, vehicle_local_position or vehicle_attitude has fewer than 2 valid rows")
        return None
    if "alt_ellipsoid" in g:
        h = np.asarray(g["alt_ellipsoid"], np.float64)
    else:
        h = np.asarray(g["alt"], np.float64)
        notes.append("vehicle_global_position has no alt_ellipsoid: the reference height is its AMSL alt")
    lat, lon = (np.radians(np.asarray(g[k], np.float64)) for k in ("lat", "lon"))
    inside = (t >= max(t_v[0], t_a[0])) & (t <= min(t_v[-1], t_a[-1])) & np.isfinite(lat) & np.isfinite(lon) & np.isfinite(h)
    if inside.sum() < 2:
        notes.append("no reference: vehicle_global_position does not overlap vehicle_local_position and vehicle_attitude")
        return None
    if not inside.all():
        notes.append(f"reference: {int((~inside).sum())} vehicle_global_position rows outside the attitude's and local "
                     "velocity's time span (or without a position) left out")
    t, lat, lon, h = t[inside], lat[inside], lon[inside], h[inside]
    v_ned = np.column_stack([np.interp(t, t_v, np.asarray(lp[k], np.float64)) for k in ("vx", "vy", "vz")])
    q = nlerp(t_a, _vec(att, "q", 4), t)
    notes.append("reference 'vehicle EKF': vehicle_global_position (lat, lon, height) with vehicle_local_position vx vy vz "
                 "(NED -> ENU, linear interpolation) and vehicle_attitude q (FRD -> NED -> flightnav RFU -> ENU, normalized "
                 "linear interpolation with sign continuity) at the global position's times")
    return ReferenceRecord(t, lat, lon, h, enu_to_ned(v_ned), q_nb_from_px4(q), label=REFERENCE_LABEL)


def _ulog_file(sources) -> Path:
    files = []
    for p in map(Path, sources):
        if p.is_dir():
            files.extend(sorted(q for q in p.iterdir() if q.suffix.lower() == ".ulg" and q.is_file()))
        else:
            files.append(p)
    if len(files) != 1:
        what = "no .ulg file" if not files else f"{len(files)} files ({', '.join(f.name for f in files)})"
        raise LogError(f"{', '.join(map(str, sources))}: {what}; give one PX4 .ulg log")
    return files[0]


def read(sources, *, config=None, mapping=None, rate_hz=None) -> MeasuredLog:
    """Read one PX4 ULog (a ``.ulg``, or a directory holding one) as a :class:`MeasuredLog` (flightnav frames, SI)."""
    path = _ulog_file(sources)
    topics, facts = load(path)
    notes = []
    if facts["cut"]:
        notes.append(f"{path.name} ends inside a message (the log was cut short): the data up to there were imported")
    if facts["corrupt"]:
        notes.append(f"{path.name}: pyulog found corrupt data and skipped it")
    imu = imu_record(topics, notes, rate_hz)
    if imu is None or imu.t_s.size == 0:
        cut = " (the file is cut short: it ends inside a message)" if facts["cut"] else ""
        has = ", ".join(facts["topics"][:8]) + (" ..." if len(facts["topics"]) > 8 else "") if facts["topics"] else "no topics"
        raise LogError(f"{path}: no IMU data{cut}: looked for the topics {' and '.join(IMU_TOPICS)}, the log defines {has}; "
                       "log sensor_combined (PX4's default logging profile does)")
    log = MeasuredLog(imu=imu, source_format="ulog", source_files=[path.name], time_system="PX4 time since boot", notes=notes)
    log.gnss, week = gnss_record(topics, notes)
    if week is not None:
        log.gps_week = week[0]
        log.time_system = f"PX4 time since boot (GPS week {week[0]}: boot at GPS second of week {week[1]:.3f})"
        notes.append(f"GPS week {week[0]} from sensor time_utc_usec (UTC + {GPS_LEAP_S} leap seconds): PX4 time t is "
                     f"GPS second of week t + {week[1]:.6f}")
    log.baro = baro_record(topics, notes)
    if log.baro is None:
        notes.append("no vehicle_air_data.baro_alt_meter: no barometric heights")
    log.reference = reference_record(topics, notes)
    if config is not None:
        notes.append(f"--config {Path(config).name} ignored: a ULog has no IMU noise model flightnav reads")
    if mapping is not None:
        notes.append(f"--mapping {Path(mapping).name} ignored (it is for csv)")
    return log
