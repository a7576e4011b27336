"""``flightnav import navego|ulog``: NaveGo .mat structures and PX4 ULogs in flightnav's frames and units.

The test files are written here from each format's public specification: NaveGo's structures
(``ins-gnss/ins_gnss.m``: imu t fb wb and its error profile, gnss t lat lon h vel stdm stdv, ref
t lat lon h vel roll pitch yaw / DCMnb) through ``scipy.io.savemat`` (and a MATLAB v7.3 file as
MATLAB lays one out in HDF5), and PX4 ULogs through ``tests/ulogwriter.py`` (the ULog file-format
spec, PX4's message definitions), which pyulog reads back. The data are a short simulated flight
(the replay's measured increments with paper-grade errors, its receiver's fixes, the truth)
converted to NaveGo's and PX4's frames (body X-forward Y-right Z-down, NED) and units. The frame
references are scipy's ``Rotation`` (Euler ZYX, matrices, xyzw quaternions), not flightnav's.
"""

from __future__ import annotations

import datetime as dt

import h5py
import numpy as np
import pytest
import scipy.io
import ulogwriter as W
from clitools import without_compile_note
from scipy.spatial.transform import Rotation

from flightnav.app.cli import main
from flightnav.app.interop import navego, ulog
from flightnav.app.interop.common import LogError
from flightnav.nav import sensors as S

T = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # ENU <-> NED, RFU <-> FRD
D2R = np.pi / 180.0


def frd(x):
    """RFU -> FRD (or ENU -> NED), written out: [y, x, -z]."""
    x = np.asarray(x, float)
    return np.stack([x[..., 1], x[..., 0], -x[..., 2]], axis=-1)


def C_nb(q_wxyz):
    """flightnav q_nb (wxyz) -> C (RFU -> ENU) through scipy (xyzw)."""
    return Rotation.from_quat(np.asarray(q_wxyz)[..., [1, 2, 3, 0]]).as_matrix()


def same_attitude(q, q_ref, atol):
    """Largest rotation angle (rad) between two quaternion sequences, checked below ``atol``."""
    ang = (Rotation.from_quat(np.asarray(q)[:, [1, 2, 3, 0]]).inv() * Rotation.from_quat(np.asarray(q_ref)[:, [1, 2, 3, 0]])).magnitude()
    assert ang.max() < atol, ang.max()
    return ang.max()


def one_error_line(capsys):
    err = without_compile_note(capsys.readouterr().err)
    assert len(err.splitlines()) == 1, err
    assert err.startswith("flightnav: error: ") and "Traceback" not in err, err
    return err


# --------------------------------------------------------------------------------------------
# A short simulated flight: the replay's measured increments and fixes, and the truth
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    from flying import fly_file

    from flightnav.app.flightfile import open_flight
    from flightnav.app.interop.common import SensorRun

    path = fly_file(tmp_path_factory, "maneuvers-short", 60)
    t, dth, dv, fixes = [], [], [], []
    with SensorRun(path) as run:
        for block, aid in run.blocks():
            t.append(block.t_s)
            dth.append(aid.dtheta_b)
            dv.append(aid.dv_b)
            if aid.fixes is not None and len(aid.fixes):
                fixes.append(aid.fixes.valid_only())
        ts = float(run.ts)
    r = {"t": np.concatenate(t), "dtheta_b": np.concatenate(dth), "dv_b": np.concatenate(dv), "ts": ts}
    r["fix"] = {k: np.concatenate([getattr(f, k) for f in fixes]) for k in ("t", "lat", "lon", "h", "v_n", "sigma_pos_n", "sigma_vel_n")}
    with open_flight(path) as fl:
        r["truth"] = {k: fl.dataset(f"truth/{k}")[:] for k in ("time_s", "lat_rad", "lon_rad", "h_m", "v_n", "q_nb")}
    assert np.ptp(r["truth"]["q_nb"][:, 3]) > 0.1  # it turns: the attitudes are not all level and north
    return r


# --------------------------------------------------------------------------------------------
# NaveGo
# --------------------------------------------------------------------------------------------

T0_NAVEGO = 1000.0  # NaveGo times with their own origin


def ned_euler_scipy(q_nb):
    """NaveGo's roll, pitch, yaw (ZYX of C_ned_frd = T C_nb T) through scipy."""
    yaw, pitch, roll = Rotation.from_matrix(T @ C_nb(q_nb) @ T).as_euler("ZYX").T
    return roll, pitch, yaw


def navego_structs(rec, **imu_extra):
    """NaveGo's imu, gnss and ref structures of the flight (MATLAB shapes: columns N x 1, rows 1 x 3)."""
    t = rec["t"] + T0_NAVEGO
    dt_k = np.diff(t, prepend=t[0] - rec["ts"])
    dt_k[0] = rec["ts"]
    imu = {"t": t[:, None], "wb": frd(rec["dtheta_b"]) / dt_k[:, None], "fb": frd(rec["dv_b"]) / dt_k[:, None],
           "freq": 1.0 / rec["ts"], "ini_align": np.zeros((1, 3))}
    imu.update(imu_extra)
    f = rec["fix"]
    sig = f["sigma_pos_n"][0]
    gnss = {"t": (f["t"] + T0_NAVEGO)[:, None], "lat": f["lat"][:, None], "lon": f["lon"][:, None], "h": f["h"][:, None],
            "vel": frd(f["v_n"]), "stdm": np.array([[sig[1], sig[0], sig[2]]]),
            "stdv": np.abs(frd(f["sigma_vel_n"][0]))[None, :], "larm": np.zeros((3, 1)), "freq": 1.0, "eps": 1e-3}
    tr = rec["truth"]
    roll, pitch, yaw = ned_euler_scipy(tr["q_nb"])
    ref = {"t": (tr["time_s"] + T0_NAVEGO)[:, None], "lat": tr["lat_rad"][:, None], "lon": tr["lon_rad"][:, None],
           "h": tr["h_m"][:, None], "vel": frd(tr["v_n"]), "roll": roll[:, None], "pitch": pitch[:, None], "yaw": yaw[:, None],
           "freq": 1.0 / rec["ts"]}
    return imu, gnss, ref


def save(path, **variables):
    scipy.io.savemat(path, variables, format="5")
    return path


@pytest.fixture(scope="module")
def navego_dir(rec, tmp_path_factory):
    d = tmp_path_factory.mktemp("navego")
    imu, gnss, ref = navego_structs(rec)
    save(d / "imu.mat", imu=imu)
    save(d / "gnss.mat", gnss=gnss)
    save(d / "ref.mat", ref=ref)
    return d


def test_navego_arrays_round_trip_in_flightnav_frames(rec, navego_dir):
    log = navego.read([navego_dir])
    np.testing.assert_array_equal(log.imu.t_s, rec["t"] + T0_NAVEGO)
    np.testing.assert_allclose(log.imu.dtheta_b, rec["dtheta_b"], rtol=1e-13, atol=1e-19)
    np.testing.assert_allclose(log.imu.dv_b, rec["dv_b"], rtol=1e-13, atol=1e-19)
    assert log.imu.rate_hz == pytest.approx(200.0)
    f, g = rec["fix"], log.gnss
    for k in ("lat", "lon", "h"):
        np.testing.assert_array_equal(getattr(g, f"{k}_rad" if k != "h" else "h_m"), f[k])
    np.testing.assert_array_equal(g.v_n, f["v_n"])
    np.testing.assert_array_equal(g.sigma_pos_n, np.broadcast_to(f["sigma_pos_n"][0], g.sigma_pos_n.shape))
    np.testing.assert_allclose(g.sigma_vel_n[5], f["sigma_vel_n"][0], rtol=1e-15)
    r, tr = log.reference, rec["truth"]
    assert r.label == "NaveGo ref"
    np.testing.assert_array_equal(r.v_n, tr["v_n"])
    np.testing.assert_array_equal(r.h_m, tr["h_m"])
    same_attitude(r.q_nb, tr["q_nb"], atol=1e-12)
    assert log.imu_model_toml is None  # no error profile in this imu
    assert any("increments = rate x interval" in n for n in log.notes)


def test_navego_attitude_from_dcmnb_equals_the_euler_one(rec, tmp_path):
    _, _, ref = navego_structs(rec)
    C_ned_frd = T @ C_nb(rec["truth"]["q_nb"]) @ T
    dcm_nb = C_ned_frd.transpose(0, 2, 1)  # NaveGo's DCMnb: nav to body, stored by columns
    ref = {k: v for k, v in ref.items() if k not in ("roll", "pitch", "yaw")}
    ref["DCMnb"] = dcm_nb.transpose(0, 2, 1).reshape(-1, 9)  # [a11 a21 a31 a12 ...]
    assert ref["DCMnb"][7, 1] == dcm_nb[7, 1, 0]
    imu, _, _ = navego_structs(rec)
    save(tmp_path / "imu.mat", imu=imu)
    save(tmp_path / "ref.mat", ref=ref)
    log = navego.read([tmp_path / "imu.mat", tmp_path / "ref.mat"])
    same_attitude(log.reference.q_nb, rec["truth"]["q_nb"], atol=1e-12)
    assert log.gnss is None and any("no NaveGo gnss" in n for n in log.notes)


def test_navego_rates_become_increments_over_the_real_intervals_less_the_static_biases(tmp_path):
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.009, 0.011, 50)) + 5.0
    t = np.delete(t, [10, 30])  # dropped samples
    wb, fb = rng.normal(0, 0.1, (48, 3)), rng.normal(0, 1, (48, 3)) + [0, 0, -9.8]
    gb_sta, ab_sta = np.array([1e-3, -2e-3, 3e-3]), np.array([0.05, -0.02, 0.1])
    save(tmp_path / "x.mat", imu_a={"t": t[:, None], "wb": wb, "fb": fb, "freq": 100.0, "gb_sta": gb_sta[None], "ab_sta": ab_sta[None]})
    log = navego.read([tmp_path / "x.mat"])
    dt_k = np.r_[0.01, np.diff(t)]
    want_th = (wb - gb_sta) * dt_k[:, None]
    want_dv = (fb - ab_sta) * dt_k[:, None]
    # FRD (x fwd, y right, z down) -> RFU: right = y, forward = x, up = -z
    np.testing.assert_allclose(log.imu.dtheta_b, np.column_stack([want_th[:, 1], want_th[:, 0], -want_th[:, 2]]), rtol=1e-14)
    np.testing.assert_allclose(log.imu.dv_b, np.column_stack([want_dv[:, 1], want_dv[:, 0], -want_dv[:, 2]]), rtol=1e-14)
    assert any("static biases" in n for n in log.notes)


def test_navego_error_profile_becomes_the_equivalent_imu_spec(rec, tmp_path):
    # ADIS16488-like profile in NaveGo's SI units, different per axis (X forward, Y right, Z down)
    arw = np.array([0.3, 0.33, 0.36]) / 60 * D2R
    vrw = np.array([0.029, 0.03, 0.031]) / 60
    gb_sta, ab_sta = np.array([0.2, -0.25, 0.3]) * D2R, np.array([16.0, 17.0, -18.0]) * 1e-3 * 9.80665
    gb_dyn, ab_dyn = np.array([6.5, 7.0, 7.5]) / 3600 * D2R, np.array([0.1, 0.11, 0.12]) * 1e-3 * 9.80665
    gb_corr, ab_corr = np.array([100.0, 110.0, 120.0]), np.array([200.0, 210.0, 220.0])
    imu, _, _ = navego_structs(rec, arw=arw[None], vrw=vrw[None], gb_sta=gb_sta[None], ab_sta=ab_sta[None], gb_dyn=gb_dyn[None],
                               ab_dyn=ab_dyn[None], gb_corr=gb_corr[None], ab_corr=ab_corr[None], arrw=np.zeros((1, 3)))
    save(tmp_path / "imu.mat", imu=imu)
    log = navego.read([tmp_path / "imu.mat"], rate_hz=200.0)
    (tmp_path / "spec.toml").write_text(log.imu_model_toml)
    spec = S.load_imu_spec(tmp_path / "spec.toml")
    sw = [1, 0, 2]  # X Y Z (forward, right, down) -> Right Forward Up, magnitudes
    np.testing.assert_allclose(spec.gyro_arw_rad_sqrt_s, arw[sw], rtol=1e-15)
    np.testing.assert_allclose(spec.acc_vrw_m_s_sqrt_s, vrw[sw], rtol=1e-15)
    np.testing.assert_allclose(spec.gyro_markov_sigma_rad_s, gb_dyn[sw], rtol=1e-15)
    np.testing.assert_allclose(spec.gyro_markov_tau_s, gb_corr[sw], rtol=1e-15)
    np.testing.assert_allclose(spec.acc_markov_sigma_m_s2, ab_dyn[sw], rtol=1e-15)
    np.testing.assert_allclose(spec.acc_markov_tau_s, ab_corr[sw], rtol=1e-15)
    # the static biases are removed from the data; what is left is NaveGo's +-10 % uniform run-to-run part
    np.testing.assert_allclose(spec.gyro_bias_sigma_rad_s, 0.1 * np.abs(gb_sta[sw]) / np.sqrt(3), rtol=1e-14)
    np.testing.assert_allclose(spec.acc_bias_sigma_m_s2, 0.1 * np.abs(ab_sta[sw]) / np.sqrt(3), rtol=1e-14)
    assert not spec.gyro_bias_rad_s.any() and not spec.gyro_scale_ppm.any()
    assert "NaveGo error profile" in log.imu_model_origin
    # without arw, the white noise comes back from g_std = arw / sqrt(dt) (imu_si_errors)
    imu2, _, _ = navego_structs(rec, g_std=(arw / np.sqrt(0.005))[None], a_std=(vrw / np.sqrt(0.005))[None])
    save(tmp_path / "imu2.mat", imu=imu2)
    (tmp_path / "spec2.toml").write_text(navego.read([tmp_path / "imu2.mat"]).imu_model_toml)
    spec2 = S.load_imu_spec(tmp_path / "spec2.toml")
    np.testing.assert_allclose(spec2.gyro_arw_rad_sqrt_s, arw[sw], rtol=1e-12)
    np.testing.assert_allclose(spec2.acc_vrw_m_s_sqrt_s, vrw[sw], rtol=1e-12)


def test_navego_structures_are_found_by_their_fields(rec, tmp_path):
    imu, gnss, ref = navego_structs(rec)
    # position sigmas as NaveGo's gnss_err_profile leaves them in gnss.std: [lat lon] in rad at the first fix
    a, e2 = 6378137.0, 6.69437999014e-3  # WGS-84
    lat0, h0 = gnss["lat"][0, 0], gnss["h"][0, 0]
    w = 1.0 - e2 * np.sin(lat0) ** 2
    R_M, R_N = a * (1 - e2) / w**1.5, a / np.sqrt(w)
    sig_n, sig_e, sig_u = gnss.pop("stdm")[0]
    gnss["std"] = np.array([[sig_n / (R_M + h0), sig_e / ((R_N + h0) * np.cos(lat0)), sig_u]])
    save(tmp_path / "imu1.mat", imu1=imu)
    save(tmp_path / "data.mat", ekinox_gnss=gnss, ref=ref, notes=np.arange(3.0))
    log = navego.read([tmp_path])
    assert len(log.gnss.t_s) == len(rec["fix"]["t"]) and log.reference.label == "NaveGo ref"
    np.testing.assert_allclose(log.gnss.sigma_pos_n[0], [sig_e, sig_n, sig_u], rtol=1e-12)
    np.testing.assert_allclose(log.gnss.sigma_pos_n, np.broadcast_to([sig_e, sig_n, sig_u], log.gnss.sigma_pos_n.shape), rtol=1e-3)
    assert sorted(log.source_files) == ["data.mat", "imu1.mat"]
    save(tmp_path / "imu2.mat", imu2=imu)
    with pytest.raises(LogError, match="several NaveGo imu structures"):
        navego.read([tmp_path])


def save_v73(path, structs, cell_fields=()):
    """A MATLAB v7.3 MAT-file as MATLAB writes one: HDF5 with a 512-byte user block whose first 128
    bytes are the MAT header (text, subsystem offset, version 0x0200, endian 'IM'); a struct is a
    group (MATLAB_class 'struct'), each numeric field a dataset holding the transposed array
    (MATLAB is column-major) with MATLAB_class 'double'; a cell holds object references."""
    with h5py.File(path, "w", userblock_size=512) as f:
        refs = f.create_group("#refs#")
        for name, fields in structs.items():
            g = f.create_group(name)
            g.attrs["MATLAB_class"] = np.bytes_("struct")
            for k, v in fields.items():
                a = np.asarray(v, float)
                a = a.reshape(1, 1) if a.ndim == 0 else a
                if k in cell_fields:
                    inner = refs.create_dataset(f"{name}_{k}", data=a.T)
                    inner.attrs["MATLAB_class"] = np.bytes_("double")
                    ds = g.create_dataset(k, data=np.array([[inner.ref]], dtype=h5py.ref_dtype))
                    ds.attrs["MATLAB_class"] = np.bytes_("cell")
                else:
                    ds = g.create_dataset(k, data=a.T)
                    ds.attrs["MATLAB_class"] = np.bytes_("double")
    text = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5 schema 1.00 ."
    with open(path, "r+b") as fh:
        fh.write(text.ljust(116, b" ") + bytes(8) + b"\x00\x02" + b"IM")
    return path


def test_navego_v73_file_reads_as_the_v7_one(rec, tmp_path, navego_dir):
    imu, gnss, ref = navego_structs(rec)
    save_v73(tmp_path / "all.mat", {"imu": imu, "gnss": gnss, "ref": ref})
    with pytest.raises(NotImplementedError):  # scipy refuses it: the file really is v7.3
        scipy.io.loadmat(tmp_path / "all.mat")
    a, b = navego.read([tmp_path / "all.mat"]), navego.read([navego_dir])
    np.testing.assert_array_equal(a.imu.dtheta_b, b.imu.dtheta_b)
    np.testing.assert_array_equal(a.gnss.v_n, b.gnss.v_n)
    np.testing.assert_array_equal(a.gnss.sigma_pos_n, b.gnss.sigma_pos_n)
    np.testing.assert_array_equal(a.reference.q_nb, b.reference.q_nb)


def test_cli_import_navego_writes_a_measured_flight(rec, navego_dir, tmp_path, capsys):
    out = tmp_path / "ng.h5"
    imu, _, _ = navego_structs(rec, arw=np.full((1, 3), 1e-4), vrw=np.full((1, 3), 1e-3))
    d = tmp_path / "src"
    d.mkdir()
    for name in ("gnss.mat", "ref.mat"):
        (d / name).write_bytes((navego_dir / name).read_bytes())
    save(d / "imu.mat", imu=imu)
    assert main(["import", "navego", str(d), "-o", str(out)]) == 0
    assert "imported" in capsys.readouterr().out
    with h5py.File(out, "r") as f:
        assert f.attrs["source_format"] == "navego" and f.attrs["imu_kind"] == "measured"
        assert f["reference"].attrs["label"] == "NaveGo ref"
        np.testing.assert_allclose(f["imu/dv_b"][:], rec["dv_b"], rtol=1e-13, atol=1e-19)
        t0 = float(f.attrs["source_time_origin_s"])
        np.testing.assert_allclose(f["imu/time_s"][:] + t0, rec["t"] + T0_NAVEGO, rtol=0, atol=1e-9)
        toml = f["imu_model"].attrs["toml"]
    (tmp_path / "m.toml").write_text(toml)
    np.testing.assert_allclose(S.load_imu_spec(tmp_path / "m.toml").gyro_arw_rad_sqrt_s, 1e-4)


def test_cli_import_navego_bad_inputs_are_one_line(rec, navego_dir, tmp_path, capsys):
    imu, gnss, ref = navego_structs(rec)
    cases = {
        "no NaveGo imu structure": save(tmp_path / "g.mat", gnss=gnss),
        "has no field 'wb'": save(tmp_path / "nowb.mat", imu={k: v for k, v in imu.items() if k != "wb"}),
        "'-v7'": save_v73(tmp_path / "cell.mat", {"imu": imu}, cell_fields=("t",)),
        "look like degrees": save(tmp_path / "deg.mat", imu=imu, gnss={**gnss, "lat": np.degrees(gnss["lat"])}),
        "gravity": save(tmp_path / "grav.mat", imu={**imu, "ab_sta": np.array([[0.0, 0.0, -9.80665]])}),
        f"is {len(imu['t']) - 1} x 3, expected {len(imu['t'])} x 3": save(tmp_path / "short.mat", imu={**imu, "fb": imu["fb"][:-1]}),
    }
    (tmp_path / "text.mat").write_text("not a mat file\n")
    cases["not a readable MATLAB .mat file"] = tmp_path / "text.mat"
    for want, path in cases.items():
        assert main(["import", "navego", str(path), "-o", str(tmp_path / "x.h5")]) == 2, want
        err = one_error_line(capsys)
        assert want in err, (want, err)
        assert not (tmp_path / "x.h5").exists()


# --------------------------------------------------------------------------------------------
# PX4 ULog
# --------------------------------------------------------------------------------------------

BOOT_US = 12_345_678  # PX4 time of the flight's t = 0 (us since boot)
UTC0 = dt.datetime(2024, 6, 1, 12, 0, 0, tzinfo=dt.timezone.utc)  # UTC of the flight's t = 0


def px4_q(q_nb):
    """PX4's vehicle_attitude q (FRD -> NED, wxyz) of flightnav's q_nb, through scipy."""
    xyzw = Rotation.from_matrix(T @ C_nb(q_nb) @ T).as_quat()
    return xyzw[:, [3, 0, 1, 2]]


def us(t_s):
    return BOOT_US + np.round(np.asarray(t_s) * 1e6).astype(np.int64)


def ulog_topics(rec, *, imu="vehicle_imu", gps="sensor_gps", ellipsoid=True):
    """The flight as PX4 topics (FRD/NED, PX4 units and types)."""
    t_us = us(rec["t"])
    n = t_us.size
    f32 = np.float32
    topics = []
    if imu == "vehicle_imu":
        topics.append(W.Topic("vehicle_imu", W.VEHICLE_IMU, {
            "timestamp": t_us + 300, "timestamp_sample": t_us, "delta_angle": frd(rec["dtheta_b"]).astype(f32),
            "delta_velocity": frd(rec["dv_b"]).astype(f32), "delta_angle_dt": np.full(n, 5000), "delta_velocity_dt": np.full(n, 5000)}))
        topics.append(W.Topic("vehicle_imu", W.VEHICLE_IMU, {  # a second IMU: not the one to take
            "timestamp": t_us + 400, "timestamp_sample": t_us, "delta_angle": np.full((n, 3), 0.5, f32)}, multi_id=1))
    elif imu == "sensor_combined":
        rel = np.zeros(n, np.int32)
        rel[7] = W_INVALID
        topics.append(W.Topic("sensor_combined", W.SENSOR_COMBINED, {
            "timestamp": t_us, "gyro_rad": (frd(rec["dtheta_b"]) / rec["ts"]).astype(f32), "gyro_integral_dt": np.full(n, 5000),
            "accelerometer_timestamp_relative": rel, "accelerometer_m_s2": (frd(rec["dv_b"]) / rec["ts"]).astype(f32),
            "accelerometer_integral_dt": np.full(n, 5000)}))
    fx = rec["fix"]
    m = fx["t"].size
    fix_type = np.full(m, 3)
    fix_type[[2, 3, 11]] = [2, 0, 1]
    utc = np.array([int((UTC0 + dt.timedelta(seconds=float(s))).timestamp() * 1e6) for s in fx["t"]], np.uint64)
    v_ned = frd(fx["v_n"]).astype(f32)
    eph = fx["sigma_pos_n"][:, :2].mean(axis=1).astype(f32)
    common = {"timestamp": us(fx["t"]), "s_variance_m_s": fx["sigma_vel_n"][:, 0].astype(f32), "fix_type": fix_type,
              "eph": eph, "epv": fx["sigma_pos_n"][:, 2].astype(f32), "vel_n_m_s": v_ned[:, 0], "vel_e_m_s": v_ned[:, 1],
              "vel_d_m_s": v_ned[:, 2], "vel_ned_valid": np.ones(m, bool), "time_utc_usec": utc, "satellites_used": np.full(m, 14)}
    if gps == "sensor_gps":
        topics.append(W.Topic("sensor_gps", W.SENSOR_GPS, {**common, "timestamp_sample": us(fx["t"]),
                                                           "latitude_deg": np.degrees(fx["lat"]), "longitude_deg": np.degrees(fx["lon"]),
                                                           "altitude_ellipsoid_m": fx["h"], "altitude_msl_m": fx["h"] - 20.0}))
    else:
        fields = [f for f in W.VEHICLE_GPS_POSITION_V1_12 if ellipsoid or f[1] != "alt_ellipsoid"]
        data = {**common, "lat": np.round(np.degrees(fx["lat"]) * 1e7).astype(np.int32),
                "lon": np.round(np.degrees(fx["lon"]) * 1e7).astype(np.int32), "alt": np.round((fx["h"] - 20.0) * 1e3).astype(np.int32)}
        if ellipsoid:
            data["alt_ellipsoid"] = np.round(fx["h"] * 1e3).astype(np.int32)
        topics.append(W.Topic("vehicle_gps_position", fields, data))
    tr = rec["truth"]
    k10, k50, k100 = np.arange(0, tr["time_s"].size, 20), np.arange(2, tr["time_s"].size, 4), np.arange(1, tr["time_s"].size, 2)
    topics.append(W.Topic("vehicle_air_data", W.VEHICLE_AIR_DATA, {
        "timestamp": us(tr["time_s"][k10]) + 1000, "timestamp_sample": us(tr["time_s"][k10]),
        "baro_alt_meter": (tr["h_m"][k10] - 20.0).astype(f32), "baro_pressure_pa": np.full(k10.size, 90000.0)}))
    topics.append(W.Topic("vehicle_global_position", W.VEHICLE_GLOBAL_POSITION, {
        "timestamp": us(tr["time_s"][k10]), "timestamp_sample": us(tr["time_s"][k10]), "lat": np.degrees(tr["lat_rad"][k10]),
        "lon": np.degrees(tr["lon_rad"][k10]), "alt": (tr["h_m"][k10] - 20.0).astype(f32), "alt_ellipsoid": tr["h_m"][k10].astype(f32),
        "lat_lon_valid": np.ones(k10.size, bool), "alt_valid": np.ones(k10.size, bool)}))
    v50 = frd(tr["v_n"][k50]).astype(f32)
    topics.append(W.Topic("vehicle_local_position", W.VEHICLE_LOCAL_POSITION, {
        "timestamp": us(tr["time_s"][k50]), "timestamp_sample": us(tr["time_s"][k50]), "vx": v50[:, 0], "vy": v50[:, 1],
        "vz": v50[:, 2], "v_xy_valid": np.ones(k50.size, bool), "v_z_valid": np.ones(k50.size, bool)}))
    q = px4_q(tr["q_nb"][k100])
    q[::3] *= -1.0  # q and -q are the same attitude: the importer must not care
    topics.append(W.Topic("vehicle_attitude", W.VEHICLE_ATTITUDE, {
        "timestamp": us(tr["time_s"][k100]), "timestamp_sample": us(tr["time_s"][k100]), "q": q.astype(f32)}))
    return topics


W_INVALID = 2147483647  # sensor_combined RELATIVE_TIMESTAMP_INVALID


@pytest.fixture(scope="module")
def ulg(rec, tmp_path_factory):
    path = tmp_path_factory.mktemp("ulog") / "flight.ulg"
    W.write_ulog(path, ulog_topics(rec), start_us=BOOT_US - 2_000_000)
    return path


def test_ulog_writer_follows_the_spec_pyulog_reads_it_back(rec, ulg):
    from pyulog import ULog

    u = ULog(str(ulg))
    assert not u.file_corruption
    assert u.start_timestamp == BOOT_US - 2_000_000 and u.msg_info_dict["sys_name"] == "PX4"
    names = {(d.name, d.multi_id) for d in u.data_list}
    assert names == {("vehicle_imu", 0), ("vehicle_imu", 1), ("sensor_gps", 0), ("vehicle_air_data", 0),
                     ("vehicle_global_position", 0), ("vehicle_local_position", 0), ("vehicle_attitude", 0)}
    imu = u.get_dataset("vehicle_imu", 0).data
    np.testing.assert_array_equal(imu["timestamp_sample"], us(rec["t"]))
    np.testing.assert_array_equal(imu["delta_angle[2]"], (-rec["dtheta_b"][:, 2]).astype(np.float32))
    assert imu["delta_angle_dt"].dtype == np.uint16 and imu["delta_angle_dt"][5] == 5000
    gps = u.get_dataset("sensor_gps").data
    np.testing.assert_array_equal(gps["latitude_deg"], np.degrees(rec["fix"]["lat"]))
    assert gps["fix_type"][2] == 2 and gps["satellites_used"][0] == 14
    assert u.get_dataset("vehicle_imu", 1).data["delta_angle[0]"][0] == np.float32(0.5)


def test_ulog_import_round_trips_the_flight(rec, ulg):
    log = ulog.read([ulg])
    f32 = lambda a: np.asarray(a, np.float32).astype(np.float64)  # noqa: E731
    np.testing.assert_array_equal(log.imu.t_s, us(rec["t"]) * 1e-6)
    np.testing.assert_array_equal(log.imu.dtheta_b, frd(f32(frd(rec["dtheta_b"]))))  # FRD -> RFU is the same swap
    np.testing.assert_array_equal(log.imu.dv_b, frd(f32(frd(rec["dv_b"]))))
    assert any("vehicle_imu has 2 instances" in n and "instance 0 used" in n for n in log.notes)
    assert log.time_system.startswith("PX4 time since boot")
    # GNSS: the 3 fixes without a 3D fix are dropped; eph is each horizontal sigma, epv the vertical one
    fx, g = rec["fix"], log.gnss
    keep = np.setdiff1d(np.arange(fx["t"].size), [2, 3, 11])
    assert g.t_s.size == keep.size and any("3 of" in n and "dropped" in n for n in log.notes)
    np.testing.assert_allclose(g.lat_rad, fx["lat"][keep], rtol=1e-15)
    np.testing.assert_array_equal(g.h_m, fx["h"][keep])
    np.testing.assert_array_equal(g.v_n, frd(f32(frd(fx["v_n"][keep]))))
    eph = f32(fx["sigma_pos_n"][keep, :2].mean(axis=1))
    np.testing.assert_array_equal(g.sigma_pos_n, np.column_stack([eph, eph, f32(fx["sigma_pos_n"][keep, 2])]))
    np.testing.assert_array_equal(g.sigma_vel_n[:, 2], f32(fx["sigma_vel_n"][keep, 0]))
    assert set(g.quality) == {3.0} and set(g.n_sat) == {14.0}
    # GPS week of 2024-06-01 12:00 UTC (GPS = UTC + 18 s), and the boot's second of week
    gps_s = (UTC0 - dt.datetime(1980, 1, 6, tzinfo=dt.timezone.utc)).total_seconds() + 18
    assert dt.date(1980, 1, 6) + dt.timedelta(weeks=log.gps_week) == dt.date(2024, 5, 26)  # the Sunday before Sat 1 June 2024
    sow_boot = gps_s % 604800 - BOOT_US * 1e-6
    assert f"GPS second of week {sow_boot:.3f}" in log.time_system
    tr = rec["truth"]
    k10 = np.arange(0, tr["time_s"].size, 20)
    np.testing.assert_array_equal(log.baro.h_m, f32(tr["h_m"][k10] - 20.0))
    # the vehicle EKF reference at the global position's times (inside the attitude's and velocity's spans)
    r = log.reference
    assert r.label == "vehicle EKF"
    inside = (k10 >= 2) & (k10 <= tr["time_s"].size - 3)
    kk = k10[inside]
    np.testing.assert_array_equal(r.t_s, us(tr["time_s"][kk]) * 1e-6)
    np.testing.assert_allclose(r.lat_rad, tr["lat_rad"][kk], rtol=1e-15)
    np.testing.assert_array_equal(r.h_m, f32(tr["h_m"][kk]))
    np.testing.assert_allclose(r.v_n, tr["v_n"][kk], rtol=0, atol=2e-3)  # 50 Hz velocity interpolated, float32
    k50 = np.arange(2, tr["time_s"].size, 4)
    v50 = f32(frd(tr["v_n"][k50]))
    want = np.column_stack([np.interp(r.t_s, us(tr["time_s"][k50]) * 1e-6, v50[:, j]) for j in (1, 0)] +
                           [-np.interp(r.t_s, us(tr["time_s"][k50]) * 1e-6, v50[:, 2])])
    np.testing.assert_allclose(r.v_n, want, rtol=1e-12, atol=1e-12)
    # the attitude: PX4's float32 quaternions slerped (scipy) to those times and turned into RFU -> ENU ...
    from scipy.spatial.transform import Slerp

    k100 = np.arange(1, tr["time_s"].size, 2)
    q32 = f32(px4_q(tr["q_nb"][k100]))
    slerp = Slerp(us(tr["time_s"][k100]) * 1e-6, Rotation.from_quat(q32[:, [1, 2, 3, 0]]))
    want_q = Rotation.from_matrix(T @ slerp(r.t_s).as_matrix() @ T).as_quat()[:, [3, 0, 1, 2]]
    same_attitude(r.q_nb, want_q, atol=1e-9)  # nlerp and slerp differ by O(angle^3) over 10 ms
    # ... which is the truth up to the interpolation between 100 Hz samples and float32 rounding
    same_attitude(r.q_nb, tr["q_nb"][kk], atol=5e-5)


def test_ulog_sensor_combined_rates_and_an_older_int32_gps(rec, tmp_path):
    path = tmp_path / "old.ulg"
    topics = ulog_topics(rec, imu="sensor_combined", gps="vehicle_gps_position", ellipsoid=False)
    lp = next(tp for tp in topics if tp.name == "vehicle_local_position")
    lp.data["v_xy_valid"][100:110] = False  # the EKF's velocity not valid there: left out of the reference
    lp.data["vx"][100:110] = 1e3
    W.write_ulog(path, topics)
    log = ulog.read([path])
    assert any("10 rows with v_xy_valid or v_z_valid false dropped" in n for n in log.notes)
    assert np.abs(log.reference.v_n).max() < 200.0
    f32 = lambda a: np.asarray(a, np.float32).astype(np.float64)  # noqa: E731
    keep = np.ones(rec["t"].size, bool)
    keep[7] = False  # its accelerometer sample is flagged invalid
    np.testing.assert_array_equal(log.imu.t_s, us(rec["t"][keep]) * 1e-6)
    np.testing.assert_allclose(log.imu.dtheta_b, frd(f32(frd(rec["dtheta_b"]) / rec["ts"]) * 0.005)[keep], rtol=1e-15, atol=0)
    np.testing.assert_allclose(log.imu.dv_b, frd(f32(frd(rec["dv_b"]) / rec["ts"]) * 0.005)[keep], rtol=1e-15, atol=0)
    np.testing.assert_allclose(log.imu.dtheta_b, rec["dtheta_b"][keep], rtol=1e-6, atol=1e-12)
    assert any("invalid accelerometer" in n for n in log.notes)
    fx = rec["fix"]
    sel = np.setdiff1d(np.arange(fx["t"].size), [2, 3, 11])
    np.testing.assert_allclose(log.gnss.lat_rad, np.radians(np.round(np.degrees(fx["lat"][sel]) * 1e7) * 1e-7), rtol=1e-15)
    np.testing.assert_allclose(log.gnss.lat_rad, fx["lat"][sel], rtol=0, atol=1e-9)  # 1e-7 deg: 1 cm
    np.testing.assert_allclose(log.gnss.h_m, np.round((fx["h"][sel] - 20.0) * 1e3) * 1e-3, rtol=0, atol=1e-9)
    assert any("AMSL altitude is used" in n for n in log.notes)


def test_ulog_attitude_conversion_closed_forms():
    # PX4 level and facing north: FRD = NED, so RFU = ENU; facing east (yaw 90 deg clockwise): forward = east
    c = np.cos(np.pi / 4)
    q = ulog.q_nb_from_px4(np.array([[1.0, 0, 0, 0], [c, 0, 0, c]]))
    np.testing.assert_allclose(q[0], [1, 0, 0, 0], atol=1e-15)
    np.testing.assert_allclose(C_nb(q[1]) @ [0, 1, 0], [1, 0, 0], atol=1e-15)  # body forward -> east
    np.testing.assert_allclose(C_nb(q[1]) @ [1, 0, 0], [0, -1, 0], atol=1e-15)  # body right -> south
    # nlerp across a sign flip: half way between yaw 0 and yaw 0.2 (given as -q) is yaw 0.1
    qa, qb = np.array([1.0, 0, 0, 0]), -np.array([np.cos(0.1), 0, 0, np.sin(0.1)])
    mid = ulog.nlerp(np.array([0.0, 1.0]), np.stack([qa, qb]), np.array([0.5]))[0]
    np.testing.assert_allclose(np.abs(mid), [np.cos(0.05), 0, 0, np.sin(0.05)], atol=1e-15)


def test_ulog_cut_inside_the_data_imports_what_is_there(rec, ulg, tmp_path):
    raw = ulg.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(raw[: len(raw) * 2 // 3 + 5])
    log = ulog.read([cut])
    n = log.imu.t_s.size
    assert rec["t"].size // 2 < n < rec["t"].size
    np.testing.assert_array_equal(log.imu.t_s, us(rec["t"][:n]) * 1e-6)
    assert any("cut short" in x for x in log.notes)


def test_cli_import_ulog_writes_a_measured_flight(rec, ulg, tmp_path, capsys):
    out = tmp_path / "px4.h5"
    assert main(["import", "ulog", str(ulg), "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "reference:" in printed and "vehicle EKF" in printed
    with h5py.File(out, "r") as f:
        assert f.attrs["source_format"] == "ulog" and f.attrs["gps_week"] == 2316
        assert f["reference"].attrs["label"] == "vehicle EKF"
        assert f["imu/dtheta_b"].shape == rec["dtheta_b"].shape and f["gnss/n_sat"][0] == 14
        np.testing.assert_allclose(f["imu/time_s"][:] + float(f.attrs["source_time_origin_s"]), us(rec["t"]) * 1e-6, atol=1e-9)


def test_cli_import_ulog_bad_inputs_are_one_line(rec, ulg, tmp_path, capsys):
    no_imu = tmp_path / "noimu.ulg"
    W.write_ulog(no_imu, [tp for tp in ulog_topics(rec) if tp.name != "vehicle_imu"])
    raw = ulg.read_bytes()
    (tmp_path / "head.ulg").write_bytes(raw[:10])
    (tmp_path / "defs.ulg").write_bytes(raw[:raw.index(b"vehicle_imu:uint64_t timestamp;") + 20])  # inside a format message
    (tmp_path / "text.ulg").write_text("this is not a PX4 log at all\n")
    cases = {"no IMU data: looked for the topics vehicle_imu and sensor_combined": no_imu,
             "not a readable PX4 ULog": tmp_path / "head.ulg", "Failed to parse header": tmp_path / "text.ulg",
             "no IMU data (the file is cut short": tmp_path / "defs.ulg"}
    for want, path in cases.items():
        assert main(["import", "ulog", str(path), "-o", str(tmp_path / "x.h5")]) == 2, want
        err = one_error_line(capsys)
        assert want in err, (want, err)
    assert main(["import", "ulog", str(tmp_path), "-o", str(tmp_path / "x.h5")]) == 2  # a directory of several logs
    assert "give one PX4 .ulg" in one_error_line(capsys)
