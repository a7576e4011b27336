"""A minimal PX4 ULog writer for the tests, written from the ULog file-format specification.

The specification (docs.px4.io, "ULog File Format"): little-endian throughout; a 16-byte header
(the magic ``55 4c 6f 67 01 12 35``, a version byte 1, a ``uint64_t`` timestamp in us); then
messages, each ``uint16_t msg_size`` (bytes after this 3-byte header), ``uint8_t msg_type`` and
the payload. The definitions section: the flag-bits message ``'B'`` first (``uint8_t
compat_flags[8]``, ``uint8_t incompat_flags[8]``, ``uint64_t appended_offsets[3]``), then
information ``'I'`` (``uint8_t key_len``, ``char key[key_len]`` = "type name", the value's
bytes) and format ``'F'`` messages (``"message_name:type field;type field;..."``, the first field
``uint64_t timestamp``). The data section: add-logged ``'A'`` (``uint8_t multi_id``, ``uint16_t
msg_id``, ``char message_name[]``) and data ``'D'`` (``uint16_t msg_id``, the fields packed in
format order, no padding) messages.

The topics below are PX4's uORB messages (``msg/*.msg`` of PX4-Autopilot), field names and
types as PX4 defines them (``float32`` is ULog's ``float``, ``float64`` its ``double``).
:func:`write_ulog` lays the data of every topic out at once with numpy structured arrays and
writes the messages of all topics in timestamp order.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

__all__ = ["MAGIC", "Topic", "write_ulog", "SENSOR_COMBINED", "VEHICLE_IMU", "SENSOR_GPS", "VEHICLE_GPS_POSITION_V1_12",
           "VEHICLE_AIR_DATA", "VEHICLE_GLOBAL_POSITION", "VEHICLE_LOCAL_POSITION", "VEHICLE_ATTITUDE"]

#: File magic and format version.
MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
_DTYPES = {"int8_t": "i1", "uint8_t": "u1", "int16_t": "<i2", "uint16_t": "<u2", "int32_t": "<i4", "uint32_t": "<u4",
           "int64_t": "<i8", "uint64_t": "<u8", "float": "<f4", "double": "<f8", "bool": "u1", "char": "S1"}

# ---- PX4 message definitions (msg/*.msg), as (ULog type, field) in definition order ----------

SENSOR_COMBINED = [("uint64_t", "timestamp"), ("float[3]", "gyro_rad"), ("uint32_t", "gyro_integral_dt"),
                   ("int32_t", "accelerometer_timestamp_relative"), ("float[3]", "accelerometer_m_s2"),
                   ("uint32_t", "accelerometer_integral_dt"), ("uint8_t", "accelerometer_clipping"),
                   ("uint8_t", "gyro_clipping"), ("uint8_t", "accel_calibration_count"), ("uint8_t", "gyro_calibration_count")]
VEHICLE_IMU = [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("uint32_t", "accel_device_id"),
               ("uint32_t", "gyro_device_id"), ("float[3]", "delta_angle"), ("float[3]", "delta_velocity"),
               ("uint16_t", "delta_angle_dt"), ("uint16_t", "delta_velocity_dt"), ("uint8_t", "delta_angle_clipping"),
               ("uint8_t", "delta_velocity_clipping"), ("uint8_t", "accel_calibration_count"), ("uint8_t", "gyro_calibration_count")]
#: ``sensor_gps`` as PX4 defines it now (positions as float64 degrees and metres).
SENSOR_GPS = [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("uint32_t", "device_id"),
              ("double", "latitude_deg"), ("double", "longitude_deg"), ("double", "altitude_msl_m"),
              ("double", "altitude_ellipsoid_m"), ("float", "s_variance_m_s"), ("float", "c_variance_rad"),
              ("uint8_t", "fix_type"), ("float", "eph"), ("float", "epv"), ("float", "hdop"), ("float", "vdop"),
              ("int32_t", "noise_per_ms"), ("uint16_t", "automatic_gain_control"), ("uint8_t", "jamming_state"),
              ("int32_t", "jamming_indicator"), ("uint8_t", "spoofing_state"), ("uint8_t", "authentication_state"),
              ("float", "vel_m_s"), ("float", "vel_n_m_s"), ("float", "vel_e_m_s"), ("float", "vel_d_m_s"),
              ("float", "cog_rad"), ("bool", "vel_ned_valid"), ("int32_t", "timestamp_time_relative"),
              ("uint64_t", "time_utc_usec"), ("uint8_t", "satellites_used"), ("uint32_t", "system_error"),
              ("float", "heading"), ("float", "heading_offset"), ("float", "heading_accuracy"),
              ("float", "rtcm_injection_rate"), ("uint8_t", "selected_rtcm_instance"), ("bool", "rtcm_crc_failed"),
              ("uint8_t", "rtcm_msg_used"), ("float", "antenna_offset_x"), ("float", "antenna_offset_y"),
              ("float", "antenna_offset_z")]
#: ``vehicle_gps_position`` of PX4 v1.12 (positions as int32: 1e-7 deg and mm).
VEHICLE_GPS_POSITION_V1_12 = [("uint64_t", "timestamp"), ("int32_t", "lat"), ("int32_t", "lon"), ("int32_t", "alt"),
                              ("int32_t", "alt_ellipsoid"), ("float", "s_variance_m_s"), ("float", "c_variance_rad"),
                              ("uint8_t", "fix_type"), ("float", "eph"), ("float", "epv"), ("float", "hdop"), ("float", "vdop"),
                              ("int32_t", "noise_per_ms"), ("int32_t", "jamming_indicator"), ("uint8_t", "jamming_state"),
                              ("float", "vel_m_s"), ("float", "vel_n_m_s"), ("float", "vel_e_m_s"), ("float", "vel_d_m_s"),
                              ("float", "cog_rad"), ("bool", "vel_ned_valid"), ("int32_t", "timestamp_time_relative"),
                              ("uint64_t", "time_utc_usec"), ("uint8_t", "satellites_used"), ("float", "heading"),
                              ("float", "heading_offset"), ("uint8_t", "selected")]
VEHICLE_AIR_DATA = [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("uint32_t", "baro_device_id"),
                    ("float", "baro_alt_meter"), ("float", "baro_pressure_pa"), ("float", "ambient_temperature"),
                    ("uint8_t", "temperature_source"), ("float", "rho"), ("uint8_t", "calibration_count")]
VEHICLE_GLOBAL_POSITION = [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("double", "lat"), ("double", "lon"),
                           ("float", "alt"), ("float", "alt_ellipsoid"), ("bool", "lat_lon_valid"), ("bool", "alt_valid"),
                           ("float", "delta_alt"), ("float", "delta_terrain"), ("uint8_t", "lat_lon_reset_counter"),
                           ("uint8_t", "alt_reset_counter"), ("uint8_t", "terrain_reset_counter"), ("float", "eph"),
                           ("float", "epv"), ("float", "terrain_alt"), ("bool", "terrain_alt_valid"), ("bool", "dead_reckoning")]
VEHICLE_LOCAL_POSITION = [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("bool", "xy_valid"), ("bool", "z_valid"),
                          ("bool", "v_xy_valid"), ("bool", "v_z_valid"), ("float", "x"), ("float", "y"), ("float", "z"),
                          ("float[2]", "delta_xy"), ("uint8_t", "xy_reset_counter"), ("float", "delta_z"),
                          ("uint8_t", "z_reset_counter"), ("float", "vx"), ("float", "vy"), ("float", "vz"), ("float", "z_deriv"),
                          ("float[2]", "delta_vxy"), ("uint8_t", "vxy_reset_counter"), ("float", "delta_vz"),
                          ("uint8_t", "vz_reset_counter"), ("float", "ax"), ("float", "ay"), ("float", "az"),
                          ("float", "heading"), ("float", "heading_var"), ("float", "unaided_heading"),
                          ("float", "delta_heading"), ("uint8_t", "heading_reset_counter"), ("bool", "heading_good_for_control"),
                          ("float", "tilt_var"), ("bool", "xy_global"), ("bool", "z_global"), ("uint64_t", "ref_timestamp"),
                          ("double", "ref_lat"), ("double", "ref_lon"), ("float", "ref_alt"), ("bool", "dist_bottom_valid"),
                          ("float", "dist_bottom"), ("float", "dist_bottom_var"), ("float", "delta_dist_bottom"),
                          ("uint8_t", "dist_bottom_reset_counter"), ("uint8_t", "dist_bottom_sensor_bitfield"),
                          ("float", "eph"), ("float", "epv"), ("float", "evh"), ("float", "evv"), ("bool", "dead_reckoning"),
                          ("float", "vxy_max"), ("float", "vz_max"), ("float", "hagl_min"), ("float", "hagl_max_z"),
                          ("float", "hagl_max_xy")]
VEHICLE_ATTITUDE = [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float[4]", "q"),
                    ("float[4]", "delta_q_reset"), ("uint8_t", "quat_reset_counter")]


@dataclass
class Topic:
    """One logged instance of a uORB topic: its ``fields`` ``[(type, name)]`` and ``data`` ``{name: (n,) or (n, k)}``
    (fields without data are written as zeros; ``timestamp`` is required)."""

    name: str
    fields: list
    data: dict = field(default_factory=dict)
    multi_id: int = 0


def _message(msg_type: str, payload: bytes) -> bytes:
    if len(payload) > 0xFFFF:
        raise ValueError(f"ULog message {msg_type!r} of {len(payload)} bytes: at most 65535")
    return struct.pack("<HB", len(payload), ord(msg_type)) + payload


def _base(type_str: str) -> tuple[str, int]:
    if type_str.endswith("]"):
        base, n = type_str[:-1].split("[")
        return base, int(n)
    return type_str, 0


def _record_dtype(fields) -> np.dtype:
    """A 'D' message as a numpy structured dtype: the 3-byte header, msg_id, then the packed fields."""
    parts = [("msg_size", "<u2"), ("msg_type", "u1"), ("msg_id", "<u2")]
    for type_str, name in fields:
        base, n = _base(type_str)
        if base == "char":
            parts.append((name, f"S{max(n, 1)}"))
        else:
            parts.append((name, _DTYPES[base], (n,)) if n else (name, _DTYPES[base]))
    return np.dtype(parts)


def flag_bits() -> bytes:
    """The 'B' message: no compat or incompat flags, no appended data."""
    return _message("B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))


def info(type_str: str, key: str, value) -> bytes:
    """An 'I' message; ``value`` a str (for char[n]) or a number packed as ``type_str``."""
    if isinstance(value, str):
        raw = value.encode()
        type_str = f"char[{len(raw)}]"
    else:
        raw = np.asarray(value, dtype=_DTYPES[type_str]).tobytes()
    k = f"{type_str} {key}".encode()
    return _message("I", struct.pack("<B", len(k)) + k + raw)


def format_message(name: str, fields) -> bytes:
    return _message("F", (name + ":" + "".join(f"{t} {n};" for t, n in fields)).encode())


def add_logged(multi_id: int, msg_id: int, name: str) -> bytes:
    return _message("A", struct.pack("<BH", multi_id, msg_id) + name.encode())


def data_records(topic: Topic, msg_id: int) -> np.ndarray:
    """The topic's 'D' messages as a structured array (one record per sample)."""
    dt = _record_dtype(topic.fields)
    n = len(topic.data["timestamp"])
    rec = np.zeros(n, dtype=dt)
    rec["msg_size"] = dt.itemsize - 3
    rec["msg_type"] = ord("D")
    rec["msg_id"] = msg_id
    names = {name for _, name in topic.fields}
    for k, v in topic.data.items():
        if k not in names:
            raise KeyError(f"{topic.name} has no field {k!r}")
        rec[k] = v
    return rec


def write_ulog(path, topics, *, start_us: int = 0, infos=(("char", "sys_name", "PX4"), ("char", "ver_hw", "FLIGHTNAV_TEST"))) -> int:
    """Write ``topics`` (a list of :class:`Topic`) as a ULog file; returns its size in bytes.

    The messages of all topics are written in timestamp order (within a timestamp, in the order
    of ``topics``); one format message per topic name, one subscription ('A') per instance.
    """
    out = [MAGIC + bytes([VERSION]) + struct.pack("<Q", start_us), flag_bits()]
    out += [info(t, k, v) for t, k, v in infos]
    formats = {}
    for tp in topics:
        if tp.name in formats and formats[tp.name] != tp.fields:
            raise ValueError(f"{tp.name}: two instances with different fields")
        formats[tp.name] = tp.fields
    out += [format_message(name, f) for name, f in formats.items()]
    out += [add_logged(tp.multi_id, i, tp.name) for i, tp in enumerate(topics)]
    recs = [data_records(tp, i) for i, tp in enumerate(topics)]
    # every message's (timestamp, topic) -> its place in the data section
    ts = np.concatenate([r["timestamp"].astype(np.uint64) for r in recs])
    which = np.concatenate([np.full(len(r), i) for i, r in enumerate(recs)])
    size = np.array([r.dtype.itemsize for r in recs])[which]
    order = np.lexsort((which, ts))
    offset = np.empty(len(ts), np.int64)
    offset[order] = np.cumsum(size[order]) - size[order]
    body = np.empty(int(size.sum()), np.uint8)
    start = 0
    for r in recs:
        rows = r.view(np.uint8).reshape(len(r), r.dtype.itemsize)
        pos = offset[start:start + len(r)]
        body[pos[:, None] + np.arange(r.dtype.itemsize)] = rows
        start += len(r)
    raw = b"".join(out) + body.tobytes()
    with open(path, "wb") as fh:
        fh.write(raw)
    return len(raw)
