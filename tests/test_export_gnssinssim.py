"""``flightnav export gnss-ins-sim``: a directory gnss-ins-sim's logged-data loader reads, checked against the flight.

The loader is re-implemented here from gnss-ins-sim's own source (Aceinna/gnss-ins-sim,
``gnss_ins_sim/sim/ins_sim.py``: ``__gen_data_from_files``, ``__get_data_name_and_key``,
``__get_data_units``; ``sim_data.py``: ``Sim_data.add_data``, ``unit_conversion_scale``,
``Sim_data.save_to_file``'s header; the data names, units and legends of ``ins_data_manager.py``;
``attitude.py``'s ``euler2dcm`` ZYX), so nothing here trusts flightnav's own frame helpers.
"""

from __future__ import annotations

import io
import math
import os

import numpy as np
import pytest
from clitools import without_compile_note

from flightnav.app.cli import main
from flightnav.app.flightfile import open_flight
from flightnav.app.interop import export
from flightnav.app.interop.common import write_rows
from flightnav.nav import sensors as S
from flightnav.nav.attitude import q_to_dcm

D2R = math.pi / 180.0
#: gnss-ins-sim's InsDataMgr (ref_frame 0): name -> (units, output_units, legend); None legend: a one-column datum.
MANAGER = {
    "time": (["sec"], ["sec"], None),
    "gps_time": (["sec"], ["sec"], None),
    "gps_visibility": ([""], [""], None),
    "ref_pos": (["rad", "rad", "m"], ["deg", "deg", "m"], ["ref_pos_lat", "ref_pos_lon", "ref_pos_alt"]),
    "ref_vel": (["m/s"] * 3, ["m/s"] * 3, ["ref_vel_x", "ref_vel_y", "ref_vel_z"]),
    "ref_att_euler": (["rad"] * 3, ["deg"] * 3, ["ref_Yaw", "ref_Pitch", "ref_Roll"]),
    "ref_gyro": (["rad/s"] * 3, ["deg/s"] * 3, ["ref_gyro_x", "ref_gyro_y", "ref_gyro_z"]),
    "ref_accel": (["m/s^2"] * 3, ["m/s^2"] * 3, ["ref_accel_x", "ref_accel_y", "ref_accel_z"]),
    "ref_gps": (["rad", "rad", "m"] + ["m/s"] * 3, ["deg", "deg", "m"] + ["m/s"] * 3,
                ["ref_gps_lat", "ref_gps_lon", "ref_gps_alt", "ref_gps_vN", "ref_gps_vE", "ref_gps_vD"]),
    "gyro": (["rad/s"] * 3, ["deg/s"] * 3, ["gyro_x", "gyro_y", "gyro_z"]),
    "accel": (["m/s^2"] * 3, ["m/s^2"] * 3, ["accel_x", "accel_y", "accel_z"]),
    "gps": (["rad", "rad", "m"] + ["m/s"] * 3, ["deg", "deg", "m"] + ["m/s"] * 3,
            ["gps_lat", "gps_lon", "gps_alt", "gps_vN", "gps_vE", "gps_vD"]),
}
#: unit_conversion_scale: the (file unit, manager unit) pairs it converts.
SCALE = {("deg", "rad"): D2R, ("deg/s", "rad/s"): D2R, ("deg/hr", "rad/s"): D2R / 3600.0}


def _name_and_key(file_name):
    data_name = data_key = None
    file_name = file_name.lower()
    if file_name[-4:] == ".csv":
        data_name = file_name[:-4]
        i = data_name.rfind("-")
        if i != -1:
            data_key, data_name = data_name[i + 1:], data_name[:i]
            if data_key.isdigit():
                data_key = int(data_key)
    return data_name, data_key


def _units(path):
    with open(path) as fp:
        line = fp.readline().split(",")
    units = [i[i.find("(") + 1:i.rfind(")")] for i in line if -1 < i.find("(") < i.rfind(")")]
    return units if len(units) == len(line) else None


def load_like_gnss_ins_sim(data_dir) -> dict:
    """``{name or (name, key): data in the manager's units}``, as ``Sim(..., motion_def=data_dir)`` loads it."""
    out = {}
    for f in sorted(os.listdir(data_dir)):
        name, key = _name_and_key(f)
        if name not in MANAGER:
            continue
        data = np.genfromtxt(os.path.join(data_dir, f), delimiter=",", skip_header=1)
        units, mgr_units = _units(os.path.join(data_dir, f)), MANAGER[name][0]
        assert units is not None and len(units) == len(mgr_units), f  # else add_data raises 'Units are of different lengths'
        for i, (u, m) in enumerate(zip(units, mgr_units, strict=True)):
            assert u == m or (u, m) in SCALE, (f, u, m)  # else gnss-ins-sim prints 'Cannot convert unit' and keeps it
            if u != m:
                data[..., i] = data[..., i] * SCALE[(u, m)] if data.ndim == 2 else data * SCALE[(u, m)]
        out[name if key is None else (name, key)] = data
    return out


def _header_gnss_ins_sim_writes(name: str) -> str:
    _, out_units, legend = MANAGER[name]
    if legend is None:
        return f"{name} ({out_units[0]})"
    return ",".join(f"{lg} ({u})" for lg, u in zip(legend, out_units, strict=True))


def _euler2dcm_zyx(a):
    """gnss-ins-sim's ``attitude.euler2dcm(angles, 'zyx')``: C from NED to body of ``[yaw, pitch, roll]`` (N, 3)."""
    (c0, c1, c2), (s0, s1, s2) = np.cos(a).T, np.sin(a).T
    return np.stack([np.stack([c1 * c0, c1 * s0, -s1], -1),
                     np.stack([s2 * s1 * c0 - c2 * s0, s2 * s1 * s0 + c2 * c0, c1 * s2], -1),
                     np.stack([s1 * c2 * c0 + s0 * s2, s1 * c2 * s0 - c0 * s2, c1 * c2], -1)], -2)


_T = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # ENU<->NED, RFU<->FRD


def _flight(path):
    with open_flight(path) as fl:
        n = fl.shape("imu/dtheta_b")[0]
        n -= n % 2
        d = {k: fl.dataset(f"truth/{k}")[: n + 1] for k in ("time_s", "lat_rad", "lon_rad", "h_m", "v_n", "q_nb")}
        d["dtheta_b"], d["dv_b"] = fl.dataset("imu/dtheta_b")[:n], fl.dataset("imu/dv_b")[:n]
        d["seeds"] = {k: int(v) for k, v in fl.seeds.items()}
        d["ts"] = 1.0 / float(fl.attrs["imu_rate_hz"])
    return d


@pytest.fixture(scope="module")
def gis_dir(level_flight, tmp_path_factory):
    out = tmp_path_factory.mktemp("gis") / "g"
    export("gnss-ins-sim", level_flight, out)
    return out


def test_the_loader_reads_every_file_with_its_units_and_headers(gis_dir):
    names = sorted(os.listdir(gis_dir))
    assert names == sorted(["README.md", "time.csv", "ref_pos.csv", "ref_vel.csv", "ref_att_euler.csv", "ref_gyro.csv",
                            "ref_accel.csv", "gyro-0.csv", "accel-0.csv", "gps_time.csv", "ref_gps.csv", "gps-0.csv",
                            "gps_visibility.csv"])
    d = load_like_gnss_ins_sim(gis_dir)
    assert set(d) == {"time", "ref_pos", "ref_vel", "ref_att_euler", "ref_gyro", "ref_accel", ("gyro", 0), ("accel", 0),
                      "gps_time", "ref_gps", ("gps", 0), "gps_visibility"}  # README.md is skipped, as the loader skips it
    for f in names[1:]:
        name = _name_and_key(f)[0]
        assert (gis_dir / f).read_text().splitlines()[0] == _header_gnss_ins_sim_writes(name), f
    n, m = len(d["time"]), len(d["gps_time"])
    assert d["time"].ndim == 1 and n == 4000 and 15 <= m <= 25
    for k in ("ref_pos", "ref_vel", "ref_att_euler", "ref_gyro", "ref_accel", ("gyro", 0), ("accel", 0)):
        assert d[k].shape == (n, 3), k
    for k in ("ref_gps", ("gps", 0)):
        assert d[k].shape == (m, 6), k
    np.testing.assert_array_equal(d["gps_visibility"], np.ones(m))
    readme = (gis_dir / "README.md").read_text()
    assert "ins_sim.Sim([200, 1, None]" in readme and "rate = increment / ts" in readme and "ref_frame=0" in readme


def test_reference_is_the_truth_at_each_intervals_start(level_flight, gis_dir):
    d, f = load_like_gnss_ins_sim(gis_dir), _flight(level_flight)
    np.testing.assert_allclose(d["time"], f["time_s"][:-1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(d["ref_pos"][:, 0], f["lat_rad"][:-1], rtol=0, atol=1e-13)  # 1e-12 deg written
    np.testing.assert_allclose(d["ref_pos"][:, 1], f["lon_rad"][:-1], rtol=0, atol=1e-13)
    np.testing.assert_allclose(d["ref_pos"][:, 2], f["h_m"][:-1], rtol=0, atol=1e-6)
    np.testing.assert_allclose(d["ref_vel"], f["v_n"][:-1] @ _T, rtol=0, atol=1e-9)  # N E D
    C_bn = _euler2dcm_zyx(d["ref_att_euler"])
    np.testing.assert_allclose(_T @ np.swapaxes(C_bn, -1, -2) @ _T, q_to_dcm(f["q_nb"][:-1]), rtol=0, atol=1e-9)
    assert np.all(np.abs(d["ref_att_euler"][:, 0]) <= np.pi)  # yaw in (-180, 180], as gnss-ins-sim's quat2euler
    assert d["ref_att_euler"][0, 0] == pytest.approx(-39.0 * D2R, abs=1e-6)  # the level scenario's heading 321 deg


def test_sensor_rows_are_the_measured_increments_over_ts(level_flight, gis_dir):
    d, f = load_like_gnss_ins_sim(gis_dir), _flight(level_flight)
    ts = f["ts"]
    dth, dv, _ = S.ImuErrors(S.load_imu_spec("paper"), ts, f["seeds"]["imu"]).apply(f["dtheta_b"], f["dv_b"])
    np.testing.assert_allclose(d[("gyro", 0)] * ts, dth @ _T, rtol=1e-11, atol=1e-20)  # FRD rows of the RFU increments
    np.testing.assert_allclose(d[("accel", 0)] * ts, dv @ _T, rtol=1e-11, atol=1e-20)
    np.testing.assert_allclose(d["ref_gyro"] * ts, f["dtheta_b"] @ _T, rtol=1e-11, atol=1e-20)
    np.testing.assert_allclose(d["ref_accel"] * ts, f["dv_b"] @ _T, rtol=1e-11, atol=1e-20)
    assert not np.allclose(d[("gyro", 0)], d["ref_gyro"], rtol=1e-6, atol=0)  # the sensor errors are there
    assert np.mean(d["ref_accel"][:, 2]) == pytest.approx(-9.79, abs=0.05)  # level flight: specific force up = -z FRD


def test_gnss_rows_are_the_replays_receiver_and_the_truth_at_its_epochs(level_flight, gis_dir):
    d, f = load_like_gnss_ins_sim(gis_dir), _flight(level_flight)
    fx = S.GnssReceiver(S.load_gnss_spec("paper"), f["seeds"]["gnss"]).process(
        f["time_s"], f["lat_rad"], f["lon_rad"], f["h_m"], f["v_n"]).valid_only()
    g = d[("gps", 0)]
    np.testing.assert_allclose(d["gps_time"], fx.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(g[:, :2], np.column_stack([fx.lat, fx.lon]), rtol=0, atol=1e-13)
    np.testing.assert_allclose(g[:, 2], fx.h, rtol=0, atol=1e-6)
    np.testing.assert_allclose(g[:, 3:], fx.v_n @ _T, rtol=0, atol=1e-9)
    r = d["ref_gps"]
    np.testing.assert_allclose(r[:, :2], np.column_stack([f["lat_rad"], f["lon_rad"]])[fx.index], rtol=0, atol=1e-13)
    np.testing.assert_allclose(r[:, 3:], f["v_n"][fx.index] @ _T, rtol=0, atol=1e-9)
    assert np.max(np.abs(g[:, 2] - r[:, 2])) > 1.0  # the fixes are the receiver's, not the truth


def test_gyro_row_k_carries_the_attitude_from_row_k_to_k_plus_1(maneuvers_short_flight, tmp_path):
    from scipy.spatial.transform import Rotation

    export("gnss-ins-sim", maneuvers_short_flight, tmp_path / "m", imu="ideal")
    d = load_like_gnss_ins_sim(tmp_path / "m")
    C_nb = np.swapaxes(_euler2dcm_zyx(d["ref_att_euler"]), -1, -2)
    assert np.ptp(d["ref_att_euler"][:, 2]) > 0.3  # the flight rolls

    def step_error(rows):  # angle between row k + 1 and row k turned by gyro row ``rows`` over ts
        turned = C_nb[:-1] @ Rotation.from_rotvec(d[("gyro", 0)][rows] / 200.0).as_matrix()
        return Rotation.from_matrix(np.swapaxes(C_nb[1:], -1, -2) @ turned).magnitude()

    aligned, shifted = step_error(slice(0, -1)), step_error(slice(1, None))
    # what is left is the navigation frame's own turn (Earth and transport rate, ~4e-7 rad per 5 ms)
    assert aligned.max() < 1e-6
    assert shifted.max() > 5 * aligned.max()


def test_export_is_reproducible_and_a_new_seed_changes_only_the_sensors(level_flight, tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["export", "gnss-ins-sim", str(level_flight), "-o", str(out), "--force"]) == 0  # the same command twice
    assert "exported" in capsys.readouterr().out
    first = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(["export", "gnss-ins-sim", str(level_flight), "-o", str(out), "--force"]) == 0
    assert {p.name: p.read_bytes() for p in out.iterdir()} == first
    export("gnss-ins-sim", level_flight, out, force=True, seed=7)
    again = {p.name: p.read_bytes() for p in out.iterdir()}
    assert again["gyro-0.csv"] != first["gyro-0.csv"] and again["gps-0.csv"] != first["gps-0.csv"]
    assert again["ref_gyro.csv"] == first["ref_gyro.csv"] and again["ref_pos.csv"] == first["ref_pos.csv"]
    assert main(["export", "gnss-ins-sim", str(level_flight), "-o", str(out)]) == 2  # not empty, no --force
    assert len(without_compile_note(capsys.readouterr().err).splitlines()) == 1


def test_write_rows_writes_what_numpy_savetxt_writes():
    rng = np.random.default_rng(5)
    m = rng.normal(size=(7, 3))
    m[1:4, 1] = np.nan, np.inf, -0.0
    cols = [rng.normal(size=7) * 1e3, m, np.array([1.0, 0.0, 2.0, 7.0, 2200.0, 1.0, 3.0])]
    for fmt, delim in (("%.17g", ","), (["%.9f"] + ["%.12e"] * 3 + ["%d"], " ")):
        a, b = io.StringIO(), io.StringIO()
        write_rows(a, cols, fmt, delim)
        np.savetxt(b, np.column_stack([c.reshape(7, -1) for c in cols]), fmt=fmt, delimiter=delim)
        assert a.getvalue() == b.getvalue()
    with pytest.raises(ValueError, match="2 formats for 5 columns"):
        write_rows(io.StringIO(), cols, ["%g", "%g"])
