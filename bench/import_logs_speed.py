"""Benchmark: `flightnav import navego` and `flightnav import ulog` of the 5-hour paper flight, side by side with flying it.

Issue 11 asks that importing the 5-hour paper flight take less time than flying it. In one run,
this bench:

1. flies ``flightnav run paper --quiet`` and times it (the baseline; skipped with
   ``--fly-seconds S``). Without ``--flight`` the flight it flies is the one used below;
2. streams the flight through :class:`flightnav.app.interop.common.SensorRun` (the replay's
   sensor stage: the measured increments with the paper's IMU errors, the receiver's fixes;
   the truth as the reference) and writes the source files (setup, timed apart):

   * NaveGo: ``imu.mat``, ``gnss.mat``, ``ref.mat`` (MATLAB v5 through ``scipy.io.savemat``),
     the structures as ``tests/test_import_logs.py`` builds them: ``imu`` (t, wb rad/s, fb m/s^2,
     body X-forward Y-right Z-down, freq; no error profile), ``gnss`` (t, lat, lon rad, h m, vel
     NED, stdm, stdv) and ``ref`` at the IMU rate (t, lat, lon, h, vel NED, roll, pitch, yaw of
     NED/FRD ZYX);
   * PX4 ULog: one ``.ulg`` with ``vehicle_imu`` (200 Hz float32 deltas), ``sensor_gps`` (1 Hz),
     ``vehicle_air_data`` (10 Hz), and the "vehicle EKF": ``vehicle_global_position`` (10 Hz),
     ``vehicle_local_position`` (50 Hz) and ``vehicle_attitude`` (100 Hz), written with the
     spec-following writer ``tests/ulogwriter.py``'s message functions, a few minutes of log at
     a time (the writer's own ``write_ulog`` holds the whole file and a byte index of it);
3. times ``flightnav import navego imu.mat gnss.mat ref.mat -o X.h5`` and ``flightnav import
   ulog f.ulg -o Y.h5`` as child processes (median of ``--repeat``, wall-clock seconds) with
   each child's peak RSS (GNU time's ``%M``), then replays the flight and both imported flights
   once (``flightnav replay ... --quiet --summary S.json``; the imported ones with ``--imu
   paper``, the filter noise model of the direct replay, since neither source carries one) and
   reports each SINS/BDII horizontal RMS and NEES from its summary (15 states for the
   simulated flight, 9 navigation states for a measured one).

    python bench/import_logs_speed.py                                # flies what it needs into a temp dir
    python bench/import_logs_speed.py --flight paper5h.h5 --repeat 3 --json import_speed.json
"""

from __future__ import annotations

import argparse
import datetime as dt
import importlib.util
import json
import os
import resource
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
os.environ.setdefault("JSBSIM_DEBUG", "0")
CLI = [sys.executable, "-m", "flightnav.app.cli"]
#: NaveGo times with their own origin (as the tests use).
T0_NAVEGO_S = 1000.0
#: PX4 time (us since boot) of the flight's t = 0, and the UTC of t = 0.
BOOT_US = 12_345_678
UTC0 = dt.datetime(2024, 6, 1, 12, 0, 0, tzinfo=dt.timezone.utc)
#: AMSL = ellipsoidal height - this (a made-up geoid undulation for the PX4 AMSL fields).
UNDULATION_M = 20.0
#: Rows per chunk of the frame conversions; microseconds of log per chunk of the ULog.
CHUNK_ROWS = 1 << 18
ULOG_CHUNK_US = 300_000_000
MB = 1024.0 * 1024.0


# --------------------------------------------------------------------------------------------
# Child processes: wall time and peak RSS
# --------------------------------------------------------------------------------------------


#: GNU time, for the child's own peak RSS (``%M``, KB): ``os.wait4``'s ``ru_maxrss`` of a child forked
#: from this process also counts this process's pages mapped between the fork and the exec.
GNU_TIME = "/usr/bin/time"


def _child(args, log: Path) -> dict:
    """Run ``flightnav ARGS`` as a child; wall-clock seconds and the child's peak RSS (MB).

    The RSS is GNU time's ``%M`` of the command when ``/usr/bin/time`` is there (a small process
    forks it), else ``os.wait4``'s ``ru_maxrss``, an upper bound (``rss_how`` says which).
    """
    cmd = CLI + [str(a) for a in args]
    rss_file = log.with_suffix(".rss")
    gnu = os.access(GNU_TIME, os.X_OK)
    if gnu:
        cmd = [GNU_TIME, "-f", "%M", "-o", str(rss_file)] + cmd
    with open(log, "w") as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode != 0:
        sys.exit(f"import_logs_speed: flightnav {' '.join(map(str, args))} failed (exit {p.returncode}):\n{log.read_text()}")
    if gnu:
        return {"wall_s": wall, "peak_rss_mb": int(rss_file.read_text().split()[-1]) / 1024.0, "rss_how": "GNU time %M"}
    return {"wall_s": wall, "peak_rss_mb": usage.ru_maxrss / 1024.0, "rss_how": "wait4 ru_maxrss (upper bound)"}


def _timed(args, log: Path, repeat: int) -> dict:
    runs = [_child(args, log) for _ in range(repeat)]
    return {"wall_s": statistics.median(r["wall_s"] for r in runs), "wall_s_runs": [r["wall_s"] for r in runs],
            "peak_rss_mb": max(r["peak_rss_mb"] for r in runs), "rss_how": runs[0]["rss_how"]}


# --------------------------------------------------------------------------------------------
# The flight's measurements (the replay's sensor stage) and its truth
# --------------------------------------------------------------------------------------------


def frd(x):
    """RFU -> FRD (and ENU -> NED): ``[y, x, -z]`` (..., 3)."""
    from flightnav.app.interop.common import rfu_to_frd

    return rfu_to_frd(x)


def sensor_record(flight: Path) -> dict:
    """The replay's measured increments (RFU) and valid fixes (ENU) of the flight.

    Returns ``t`` (N,) s, ``dtheta_b`` rad and ``dv_b`` m/s (N, 3), ``ts`` (s), ``fix`` {``t``,
    ``lat``, ``lon`` rad, ``h`` m, ``v_n`` m/s, ``sigma_pos_n`` m, ``sigma_vel_n`` m/s}.
    """
    from flightnav.app.interop.common import SensorRun

    with SensorRun(flight) as run:
        n = run.flight.shape("imu/dtheta_b")[0]
        t, dth, dv = np.empty(n), np.empty((n, 3)), np.empty((n, 3))
        fixes, k = [], 0
        for block, aid in run.blocks():
            m = len(block.t_s)
            t[k:k + m], dth[k:k + m], dv[k:k + m] = block.t_s, aid.dtheta_b, aid.dv_b
            k += m
            if aid.fixes is not None and len(aid.fixes.t):
                fixes.append(aid.fixes.valid_only())
        ts = float(run.ts)
    keys = ("t", "lat", "lon", "h", "v_n", "sigma_pos_n", "sigma_vel_n")
    return {"t": t[:k], "dtheta_b": dth[:k], "dv_b": dv[:k], "ts": ts,
            "fix": {key: np.concatenate([getattr(f, key) for f in fixes]) for key in keys}}


def read_truth(flight: Path) -> dict:
    """The truth of the flight: ``time_s``, ``lat_rad``, ``lon_rad``, ``h_m`` (N,), ``v_n`` (N, 3), ``q_nb`` (N, 4)."""
    from flightnav.app.flightfile import open_flight

    with open_flight(flight) as fl:
        return {k: fl.dataset(f"truth/{k}") for k in ("time_s", "lat_rad", "lon_rad", "h_m", "v_n", "q_nb")}


def ned_euler_chunked(q_nb) -> np.ndarray:
    """NED/FRD ZYX ``(roll, pitch, yaw)`` rad (N, 3) of ENU/RFU ``q_nb``, a chunk of rows at a time."""
    from flightnav.app.interop.common import ned_euler_rad

    out = np.empty((len(q_nb), 3))
    for a in range(0, len(q_nb), CHUNK_ROWS):
        out[a:a + CHUNK_ROWS] = ned_euler_rad(q_nb[a:a + CHUNK_ROWS])
    return out


def px4_q(q_nb) -> np.ndarray:
    """PX4's ``vehicle_attitude.q`` (FRD -> NED, wxyz) of flightnav's ``q_nb`` (RFU -> ENU, wxyz).

    ``C_ned_frd = T C_enu_rfu T`` with ``T`` (swap x and y, negate z) the rotation by pi about
    ``(1, 1, 0)/sqrt(2)``; conjugating by a rotation rotates the vector part: ``[w, y, x, -z]``.
    """
    q = np.asarray(q_nb)
    return np.stack([q[:, 0], q[:, 2], q[:, 1], -q[:, 3]], axis=-1)


# --------------------------------------------------------------------------------------------
# NaveGo .mat structures
# --------------------------------------------------------------------------------------------


def write_navego(rec: dict, truth: dict, out: Path) -> list[Path]:
    """``imu.mat``, ``gnss.mat``, ``ref.mat`` in ``out`` (NaveGo's structures, MATLAB shapes: columns N x 1, rows 1 x 3)."""
    import scipy.io

    def save(name, **variables):
        path = out / name
        scipy.io.savemat(path, variables, format="5")
        return path

    t = rec["t"] + T0_NAVEGO_S
    dt_k = np.diff(t, prepend=t[0] - rec["ts"])
    dt_k[0] = rec["ts"]
    paths = [save("imu.mat", imu={"t": t[:, None], "wb": frd(rec["dtheta_b"]) / dt_k[:, None],
                                  "fb": frd(rec["dv_b"]) / dt_k[:, None], "freq": 1.0 / rec["ts"],
                                  "ini_align": np.zeros((1, 3))})]
    del t, dt_k
    f = rec["fix"]
    sig = f["sigma_pos_n"][0]
    paths.append(save("gnss.mat", gnss={
        "t": (f["t"] + T0_NAVEGO_S)[:, None], "lat": f["lat"][:, None], "lon": f["lon"][:, None], "h": f["h"][:, None],
        "vel": frd(f["v_n"]), "stdm": np.array([[sig[1], sig[0], sig[2]]]), "stdv": np.abs(frd(f["sigma_vel_n"][0]))[None, :],
        "larm": np.zeros((3, 1)), "freq": 1.0, "eps": 1e-3}))
    rpy = ned_euler_chunked(truth["q_nb"])
    paths.append(save("ref.mat", ref={
        "t": (truth["time_s"] + T0_NAVEGO_S)[:, None], "lat": truth["lat_rad"][:, None], "lon": truth["lon_rad"][:, None],
        "h": truth["h_m"][:, None], "vel": frd(truth["v_n"]), "roll": rpy[:, :1], "pitch": rpy[:, 1:2], "yaw": rpy[:, 2:],
        "freq": 1.0 / rec["ts"]}))
    return paths


# --------------------------------------------------------------------------------------------
# PX4 ULog
# --------------------------------------------------------------------------------------------


def _ulogwriter():
    """``tests/ulogwriter.py`` loaded from its file path (no import-path changes); registered in
    ``sys.modules`` first, as its dataclass needs."""
    spec = importlib.util.spec_from_file_location("_flightnav_bench_ulogwriter", ROOT / "tests" / "ulogwriter.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


@dataclass
class LazyTopic:
    """A uORB topic instance whose data are made a slice at a time: ``rows(i0, i1)`` -> ``{field: array}``
    for the messages ``i0:i1``; ``timestamp`` (us, sorted) orders them in the log."""

    name: str
    fields: list
    timestamp: np.ndarray
    rows: Callable[[int, int], dict]
    multi_id: int = 0


def _us(t_s) -> np.ndarray:
    return BOOT_US + np.round(np.asarray(t_s) * 1e6).astype(np.int64)


def ulog_topics(W, rec: dict, truth: dict) -> list[LazyTopic]:
    """The flight as PX4 topics (FRD/NED, PX4 units and types), as ``tests/test_import_logs.py`` lays them out."""
    f32 = np.float32
    t_us = _us(rec["t"])
    dt_us = int(round(rec["ts"] * 1e6))
    dth, dv = rec["dtheta_b"], rec["dv_b"]

    def imu_rows(a, b):
        n = b - a
        return {"timestamp": t_us[a:b] + 300, "timestamp_sample": t_us[a:b], "delta_angle": frd(dth[a:b]).astype(f32),
                "delta_velocity": frd(dv[a:b]).astype(f32), "delta_angle_dt": np.full(n, dt_us),
                "delta_velocity_dt": np.full(n, dt_us)}

    fx = rec["fix"]
    fx_us = _us(fx["t"])
    utc0_us = int(UTC0.timestamp()) * 1_000_000

    def gps_rows(a, b):
        n = b - a
        v = frd(fx["v_n"][a:b]).astype(f32)
        sp, sv = fx["sigma_pos_n"][a:b], fx["sigma_vel_n"][a:b]
        return {"timestamp": fx_us[a:b], "timestamp_sample": fx_us[a:b], "latitude_deg": np.degrees(fx["lat"][a:b]),
                "longitude_deg": np.degrees(fx["lon"][a:b]), "altitude_ellipsoid_m": fx["h"][a:b],
                "altitude_msl_m": fx["h"][a:b] - UNDULATION_M, "s_variance_m_s": sv[:, 0].astype(f32),
                "fix_type": np.full(n, 3), "eph": sp[:, :2].mean(axis=1).astype(f32), "epv": sp[:, 2].astype(f32),
                "vel_n_m_s": v[:, 0], "vel_e_m_s": v[:, 1], "vel_d_m_s": v[:, 2], "vel_ned_valid": np.ones(n, bool),
                "time_utc_usec": (utc0_us + np.round(fx["t"][a:b] * 1e6).astype(np.int64)).astype(np.uint64),
                "satellites_used": np.full(n, 14)}

    n_tr = truth["time_s"].size
    k10, k50, k100 = np.arange(0, n_tr, 20), np.arange(2, n_tr, 4), np.arange(1, n_tr, 2)
    t10, t50, t100 = (_us(truth["time_s"][k]) for k in (k10, k50, k100))
    lat10, lon10, h10 = (np.asarray(truth[c][k10]) for c in ("lat_rad", "lon_rad", "h_m"))
    v50 = frd(truth["v_n"][k50]).astype(f32)
    q100 = px4_q(truth["q_nb"][k100]).astype(f32)

    def air_rows(a, b):
        return {"timestamp": t10[a:b] + 1000, "timestamp_sample": t10[a:b],
                "baro_alt_meter": (h10[a:b] - UNDULATION_M).astype(f32), "baro_pressure_pa": np.full(b - a, 90000.0)}

    def gpos_rows(a, b):
        n = b - a
        return {"timestamp": t10[a:b], "timestamp_sample": t10[a:b], "lat": np.degrees(lat10[a:b]), "lon": np.degrees(lon10[a:b]),
                "alt": (h10[a:b] - UNDULATION_M).astype(f32), "alt_ellipsoid": h10[a:b].astype(f32),
                "lat_lon_valid": np.ones(n, bool), "alt_valid": np.ones(n, bool)}

    def lpos_rows(a, b):
        n = b - a
        return {"timestamp": t50[a:b], "timestamp_sample": t50[a:b], "vx": v50[a:b, 0], "vy": v50[a:b, 1], "vz": v50[a:b, 2],
                "v_xy_valid": np.ones(n, bool), "v_z_valid": np.ones(n, bool)}

    def att_rows(a, b):
        return {"timestamp": t100[a:b], "timestamp_sample": t100[a:b], "q": q100[a:b]}

    return [LazyTopic("vehicle_imu", W.VEHICLE_IMU, t_us + 300, imu_rows),
            LazyTopic("sensor_gps", W.SENSOR_GPS, fx_us, gps_rows),
            LazyTopic("vehicle_air_data", W.VEHICLE_AIR_DATA, t10 + 1000, air_rows),
            LazyTopic("vehicle_global_position", W.VEHICLE_GLOBAL_POSITION, t10, gpos_rows),
            LazyTopic("vehicle_local_position", W.VEHICLE_LOCAL_POSITION, t50, lpos_rows),
            LazyTopic("vehicle_attitude", W.VEHICLE_ATTITUDE, t100, att_rows)]


def write_ulog(W, path: Path, topics: list[LazyTopic], start_us: int) -> int:
    """Write ``topics`` as a ULog (the definitions, then the data messages of all topics in timestamp
    order, :data:`ULOG_CHUNK_US` of log at a time); the messages are ``tests/ulogwriter.py``'s.
    Returns the file size in bytes."""
    head = [W.MAGIC + bytes([W.VERSION]) + struct.pack("<Q", start_us), W.flag_bits(),
            W.info("char", "sys_name", "PX4"), W.info("char", "ver_hw", "FLIGHTNAV_BENCH")]
    head += [W.format_message(tp.name, tp.fields) for tp in topics]
    head += [W.add_logged(tp.multi_id, i, tp.name) for i, tp in enumerate(topics)]
    lo = min(int(tp.timestamp[0]) for tp in topics if tp.timestamp.size)
    hi = max(int(tp.timestamp[-1]) for tp in topics if tp.timestamp.size)
    size = 0
    with open(path, "wb") as fh:
        size += fh.write(b"".join(head))
        for a in range(lo, hi + 1, ULOG_CHUNK_US):
            recs = []
            for i, tp in enumerate(topics):
                i0, i1 = np.searchsorted(tp.timestamp, [a, a + ULOG_CHUNK_US], side="left")
                if i1 > i0:
                    recs.append(W.data_records(W.Topic(tp.name, tp.fields, tp.rows(int(i0), int(i1)), tp.multi_id), i))
            size += fh.write(_merge(recs))
    return size


def _merge(recs) -> bytes:
    """The 'D' records of several topics as one byte string in (timestamp, topic) order."""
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
        body[offset[start:start + len(r)][:, None] + np.arange(r.dtype.itemsize)] = rows
        start += len(r)
    return body.tobytes()


# --------------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------------


def _replay_row(summary: Path, timing: dict) -> dict:
    s = json.loads(summary.read_text())
    sb = s["sins_bdii"]
    return {**timing, "sins_bdii_horizontal_rms_m": sb["horizontal_position_error_m"]["rms"],
            "nees_mean": sb["nees"]["mean"], "nees_dof": sb["nees"]["dof"],
            "nees_fraction_in_95_band": sb["nees"]["fraction_in_95_band"], "duration_s": s.get("duration_s")}


def _size_mb(paths) -> float:
    return sum(Path(p).stat().st_size for p in paths) / MB


def run(args, tmp: Path) -> dict:
    res = {"cpu": os.cpu_count(), "repeat": args.repeat, "when": time.strftime("%Y-%m-%d %H:%M:%S")}
    flight = args.flight
    fly = None
    if args.fly_seconds is not None:
        fly = {"wall_s": args.fly_seconds, "peak_rss_mb": None, "given": True}
    if flight is None:
        flight = tmp / "paper5h.h5"
        print("flying the 5-hour paper flight ...", flush=True)
        fly = fly or _child(["run", "paper", "-o", flight, "--quiet", "--force"], tmp / "fly.log")
    res["flight"] = str(flight)

    print("setup: the sensor stage's measurements ...", flush=True)
    t0 = time.perf_counter()
    rec = sensor_record(flight)
    truth = read_truth(flight)
    res["setup_sensor_pass_s"] = time.perf_counter() - t0
    res["imu_rows"], res["fixes"] = int(rec["t"].size), int(rec["fix"]["t"].size)
    res["flight_s"] = float(rec["t"][-1] - rec["t"][0] + rec["ts"])

    navego_dir = tmp / "navego"
    navego_dir.mkdir()
    t0 = time.perf_counter()
    mats = write_navego(rec, truth, navego_dir)
    res["setup_navego_write_s"] = time.perf_counter() - t0
    res["navego_files_mb"] = _size_mb(mats)

    W = _ulogwriter()
    ulg = tmp / "flight.ulg"
    t0 = time.perf_counter()
    write_ulog(W, ulg, ulog_topics(W, rec, truth), start_us=BOOT_US - 2_000_000)
    res["setup_ulog_write_s"] = time.perf_counter() - t0
    res["ulog_file_mb"] = _size_mb([ulg])
    del rec, truth
    print(f"  sensor pass {res['setup_sensor_pass_s']:.1f} s; NaveGo .mat {res['setup_navego_write_s']:.1f} s "
          f"({res['navego_files_mb']:.0f} MB); ULog {res['setup_ulog_write_s']:.1f} s ({res['ulog_file_mb']:.0f} MB)", flush=True)

    x_h5, y_h5 = tmp / "navego.h5", tmp / "ulog.h5"
    print(f"import navego x{args.repeat} ...", flush=True)
    res["import_navego"] = _timed(["import", "navego", *mats, "-o", x_h5, "--force"], tmp / "import-navego.log", args.repeat)
    print(f"import ulog x{args.repeat} ...", flush=True)
    res["import_ulog"] = _timed(["import", "ulog", ulg, "-o", y_h5, "--force"], tmp / "import-ulog.log", args.repeat)
    res["import_navego"]["flight_file_mb"] = _size_mb([x_h5])
    res["import_ulog"]["flight_file_mb"] = _size_mb([y_h5])

    print("replays ...", flush=True)
    for key, path, extra in (("replay_direct", flight, []), ("replay_navego", x_h5, ["--imu", "paper"]),
                             ("replay_ulog", y_h5, ["--imu", "paper"])):
        summary = tmp / f"{key}.json"
        timing = _child(["replay", path, "--quiet", "--summary", summary, *extra], tmp / f"{key}.log")
        res[key] = _replay_row(summary, timing)
        res[key]["args"] = extra

    if fly is None:  # --flight given: fly it once now, in the same run, for the side-by-side figure
        print("flying the 5-hour paper flight (baseline) ...", flush=True)
        fly = _child(["run", "paper", "-o", tmp / "fly-again.h5", "--quiet", "--force"], tmp / "fly.log")
        (tmp / "fly-again.h5").unlink(missing_ok=True)
    res["fly"] = fly
    res["bench_peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # the setup's (this process)
    return res


def table(res: dict) -> str:
    fly = res["fly"]["wall_s"]

    def rss(r):
        return "-" if r.get("peak_rss_mb") is None else f"{r['peak_rss_mb']:.0f}"

    lines = [f"flight {Path(res['flight']).name}: {res['flight_s']:.0f} s, {res['imu_rows']:,} IMU rows, {res['fixes']:,} fixes; "
             f"{res['cpu']} CPUs; median of {res['repeat']}",
             "",
             f"{'':34s} {'wall s':>8s} {'peak RSS MB':>12s} {'/ flying':>9s}",
             f"{'fly (flightnav run paper)':34s} {fly:8.1f} {rss(res['fly']):>12s} {1.0:9.2f}"
             + ("  (given)" if res["fly"].get("given") else "")]
    for key, label in (("import_navego", f"import navego ({res['navego_files_mb']:.0f} MB .mat)"),
                       ("import_ulog", f"import ulog ({res['ulog_file_mb']:.0f} MB .ulg)")):
        r = res[key]
        lines.append(f"{label:34s} {r['wall_s']:8.1f} {rss(r):>12s} {r['wall_s'] / fly:9.2f}")
    lines += ["",
              f"setup (not timed against flying): sensor pass {res['setup_sensor_pass_s']:.1f} s, NaveGo files "
              f"{res['setup_navego_write_s']:.1f} s, ULog {res['setup_ulog_write_s']:.1f} s; peak RSS {res['bench_peak_rss_mb']:.0f} MB",
              "",
              f"{'replay':34s} {'wall s':>8s} {'peak RSS MB':>12s} {'SINS/BDII horiz RMS m':>22s} {'NEES mean (dof)':>16s} {'in band':>8s}"]
    for key, label in (("replay_direct", "direct (the flight)"), ("replay_navego", "imported navego, --imu paper"),
                       ("replay_ulog", "imported ulog, --imu paper")):
        r = res[key]
        lines.append(f"{label:34s} {r['wall_s']:8.1f} {rss(r):>12s} {r['sins_bdii_horizontal_rms_m']:22.3f} "
                     f"{r['nees_mean']:11.2f} ({r['nees_dof']:2d}) {100 * r['nees_fraction_in_95_band']:7.0f}%")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flight", type=Path, help="the 5-hour paper flight (default: fly it)")
    ap.add_argument("--fly-seconds", type=float, help="the baseline's wall time of flying it, s (default: fly it once and time it)")
    ap.add_argument("--repeat", type=int, default=1, help="runs of each import (the median is reported; default 1)")
    ap.add_argument("--workdir", type=Path, help="keep the source files and imported flights here (default: a temp dir)")
    ap.add_argument("--json", type=Path, help="write the results here")
    args = ap.parse_args()
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    if args.flight is not None and not args.flight.is_file():
        ap.error(f"--flight {args.flight}: no such file; give a flight file written by 'flightnav run paper'")
    if args.flight is not None:
        args.flight = args.flight.resolve()
    if args.workdir is not None:
        args.workdir.mkdir(parents=True, exist_ok=True)
        if any(args.workdir.iterdir()):
            ap.error(f"--workdir {args.workdir}: not empty; give a new or empty directory")
        res = run(args, args.workdir.resolve())
    else:
        with tempfile.TemporaryDirectory(prefix="import-logs-speed-") as tmp:
            res = run(args, Path(tmp))
    print()
    print(table(res))
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
