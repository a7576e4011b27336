"""``flightnav export``: KF-GINS and CSV files hold the flight's (error-corrupted) measurements in the peer frames."""

from __future__ import annotations

import csv
import re

import numpy as np
import pytest
from clitools import without_compile_note

from flightnav.app.cli import main
from flightnav.app.flightfile import open_flight
from flightnav.app.interop import export
from flightnav.app.interop.common import SECONDS_PER_WEEK, enu_to_ned, gps_time, ned_euler_rad, rfu_to_frd
from flightnav.app.interop.kfgins import MGAL
from flightnav.nav import sensors as S
from flightnav.nav.attitude import q_to_dcm
from flightnav.nav.units import DEG_H, DEG_SQRT_H


def _flight_arrays(path):
    """The flight's increments (whole SINS pairs), truth, seeds and IMU interval."""
    with open_flight(path) as fl:
        n = fl.shape("imu/dtheta_b")[0]
        n -= n % 2
        d = {k: fl.dataset(f"truth/{k}")[: n + 1] for k in ("time_s", "lat_rad", "lon_rad", "h_m", "v_n", "q_nb", "euler_rad")}
        d["dtheta_b"], d["dv_b"] = fl.dataset("imu/dtheta_b")[:n], fl.dataset("imu/dv_b")[:n]
        d["seeds"] = {k: int(v) for k, v in fl.seeds.items()}
        d["ts"] = 1.0 / float(fl.attrs["imu_rate_hz"])
        d["created_utc"] = fl.attrs.get("created_utc")
        d["pilot_t"], d["pilot"] = fl.dataset("pilot/time_s"), fl.dataset("pilot/controls")
        d["events"] = fl.events
    return d


def _frd_to_rfu(x):
    return rfu_to_frd(x)  # the permutation is its own inverse


def _read_yaml(path) -> dict:
    """The few keys of a flat kf-gins.yaml (scalars, [lists], one nested level): PyYAML may be absent."""
    out, parent = {}, None
    for line in path.read_text().splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        m = re.match(r"^(\s*)(\w+):\s*(.*)$", line)
        assert m, line
        indent, key, val = m.groups()
        if not val:
            parent = out.setdefault(key, {})
            continue
        if val.startswith("["):
            v = [float(x) for x in val.strip("[] ").split(",")]
        elif val.startswith('"'):
            v = val.strip('"')
        else:
            v = float(val)
        (parent if indent else out)[key] = v
        if not indent:
            parent = None
    return out


@pytest.fixture(scope="module")
def kfgins_dir(level_flight, tmp_path_factory):
    out = tmp_path_factory.mktemp("kg") / "kf"
    export("kf-gins", level_flight, out)
    return out


def test_kfgins_imu_is_the_flights_corrupted_increments(level_flight, kfgins_dir):
    f = _flight_arrays(level_flight)
    imu = np.loadtxt(kfgins_dir / "imu.txt")
    assert imu.shape == (len(f["dtheta_b"]), 7)
    dth, dv, _ = S.ImuErrors(S.load_imu_spec("paper"), f["ts"], f["seeds"]["imu"]).apply(f["dtheta_b"], f["dv_b"])
    assert not np.allclose(dth, f["dtheta_b"], rtol=1e-6, atol=0)  # errors were added
    np.testing.assert_allclose(_frd_to_rfu(imu[:, 1:4]), dth, rtol=1e-11, atol=1e-20)
    np.testing.assert_allclose(_frd_to_rfu(imu[:, 4:7]), dv, rtol=1e-11, atol=1e-20)
    gt = gps_time(f["created_utc"], len(dth) * f["ts"])
    np.testing.assert_allclose(imu[:, 0], gt.sow0_s + f["time_s"][1:], rtol=0, atol=1e-9)


def test_kfgins_ideal_imu_is_the_flights_own_increments(level_flight, tmp_path):
    f = _flight_arrays(level_flight)
    export("kf-gins", level_flight, tmp_path / "ideal", imu="ideal")
    imu = np.loadtxt(tmp_path / "ideal" / "imu.txt")
    np.testing.assert_allclose(_frd_to_rfu(imu[:, 1:4]), f["dtheta_b"], rtol=1e-11, atol=1e-20)
    np.testing.assert_allclose(_frd_to_rfu(imu[:, 4:7]), f["dv_b"], rtol=1e-11, atol=1e-20)
    assert "imu `ideal` (from --imu)" in (tmp_path / "ideal" / "README.md").read_text()


def test_kfgins_gnss_is_the_replays_receiver(level_flight, kfgins_dir, tmp_path):
    f = _flight_arrays(level_flight)
    rx = S.GnssReceiver(S.load_gnss_spec("paper"), f["seeds"]["gnss"])
    fx = rx.process(f["time_s"], f["lat_rad"], f["lon_rad"], f["h_m"], f["v_n"]).valid_only()
    gt = gps_time(f["created_utc"], (len(f["time_s"]) - 1) * f["ts"])
    g = np.loadtxt(kfgins_dir / "gnss.txt")
    assert g.shape == (len(fx), 7)
    np.testing.assert_allclose(g[:, 0], gt.sow0_s + fx.t, rtol=0, atol=1e-9)
    np.testing.assert_allclose(g[:, 1], np.degrees(fx.lat), rtol=0, atol=1e-11)
    np.testing.assert_allclose(g[:, 2], np.degrees(fx.lon), rtol=0, atol=1e-11)
    np.testing.assert_allclose(g[:, 3], fx.h, rtol=0, atol=1e-6)
    np.testing.assert_allclose(g[:, 4:7], np.abs(enu_to_ned(fx.sigma_pos_n)), rtol=0, atol=1e-6)
    export("kf-gins", level_flight, tmp_path / "v", gnss_velocity=True)
    g13 = np.loadtxt(tmp_path / "v" / "gnss.txt")
    assert g13.shape == (len(fx), 13)
    np.testing.assert_allclose(g13[:, 4:7], enu_to_ned(fx.v_n), rtol=0, atol=1e-6)
    np.testing.assert_allclose(g13[:, 7:10], g[:, 4:7], rtol=0, atol=0)
    np.testing.assert_allclose(g13[:, 10:13], np.abs(enu_to_ned(fx.sigma_vel_n)), rtol=0, atol=1e-6)


def test_truth_nav_attitude_converts_back_to_the_truth_quaternions(maneuvers_short_flight, tmp_path):
    export("kf-gins", maneuvers_short_flight, tmp_path / "m", imu="ideal")
    nav = np.loadtxt(tmp_path / "m" / "truth.nav")
    f = _flight_arrays(maneuvers_short_flight)
    assert nav.shape == (len(f["time_s"]), 11)
    roll, pitch, yaw = np.radians(nav[:, 8:11]).T
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    C_ned = np.empty((len(roll), 3, 3))  # Rz(yaw) Ry(pitch) Rx(roll)
    C_ned[:, 0] = np.column_stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr])
    C_ned[:, 1] = np.column_stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr])
    C_ned[:, 2] = np.column_stack([-sp, cp * sr, cp * cr])
    T = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    np.testing.assert_allclose(T @ C_ned @ T, q_to_dcm(f["q_nb"]), rtol=0, atol=1e-9)
    assert np.ptp(f["euler_rad"][:, 0]) > 0.3  # the flight does roll: the test is not only level
    np.testing.assert_allclose(nav[:, 5:8], enu_to_ned(f["v_n"]), rtol=0, atol=1e-8)
    np.testing.assert_allclose(nav[:, 2], np.degrees(f["lat_rad"]), rtol=0, atol=1e-11)
    # the yaw of a level attitude is flightnav's heading
    np.testing.assert_allclose(ned_euler_rad(np.array([[np.cos(0.3), 0, 0, -np.sin(0.3)]]))[0], [0, 0, 0.6], atol=1e-12)


def test_kfgins_times_increase_and_stay_in_the_week(kfgins_dir):
    weeks = set()
    for name, col in (("imu.txt", 0), ("gnss.txt", 0), ("truth.nav", 1)):
        a = np.loadtxt(kfgins_dir / name)
        t = a[:, col]
        assert np.all(np.diff(t) > 0), name
        assert t[0] >= 0 and t[-1] < SECONDS_PER_WEEK, name
        if name == "truth.nav":
            weeks |= set(a[:, 0].tolist())
    assert len(weeks) == 1
    readme = (kfgins_dir / "README.md").read_text()
    assert f"GPS week {int(weeks.pop())}" in readme and "1-2e-5 m/s^2" in readme and "corrtime" in readme


def test_gps_time_wraps_to_the_next_week_and_refuses_a_longer_flight():
    late = gps_time("2024-06-08T23:59:00+00:00", 3600.0)  # Saturday night: past the week's end
    assert late.sow0_s == 0 and "next week" in late.how
    early = gps_time("2024-06-03T00:00:00+00:00", 3600.0)
    assert late.week == early.week + 1 and early.sow0_s == 86400 + 18
    assert gps_time(None, 10.0).sow0_s == 0
    with pytest.raises(Exception, match="longer than a GPS week"):
        gps_time(None, 700000.0)


def test_kfgins_yaml_has_the_imu_specs_noise_and_the_initial_state(level_flight, kfgins_dir):
    cfg = _read_yaml(kfgins_dir / "kf-gins.yaml")
    spec = S.load_imu_spec("paper")
    n = cfg["imunoise"]
    frd = lambda a: np.abs(rfu_to_frd(a))  # noqa: E731  (sigmas per FRD axis)
    np.testing.assert_allclose(n["arw"], frd(spec.gyro_arw_rad_sqrt_s) / DEG_SQRT_H, rtol=1e-11)
    np.testing.assert_allclose(n["vrw"], frd(spec.acc_vrw_m_s_sqrt_s) * 60.0, rtol=1e-11)
    gb = np.sqrt(spec.gyro_bias_rad_s**2 + spec.gyro_bias_sigma_rad_s**2 + spec.gyro_markov_sigma_rad_s**2) / DEG_H
    ab = np.sqrt(spec.acc_bias_m_s2**2 + spec.acc_bias_sigma_m_s2**2 + spec.acc_markov_sigma_m_s2**2) / MGAL
    np.testing.assert_allclose(n["gbstd"], frd(gb), rtol=1e-11)
    np.testing.assert_allclose(n["abstd"], frd(ab), rtol=1e-11)
    np.testing.assert_allclose(n["gsstd"], 0.0)
    # the gyro's effective correlation time: Markov time x total / Markov variance = 2 x 300 s
    np.testing.assert_allclose(n["corrtime"], 600.0 / 3600.0, rtol=1e-11)
    f = _flight_arrays(level_flight)
    imu = np.loadtxt(kfgins_dir / "imu.txt")
    assert cfg["starttime"] == pytest.approx(imu[0, 0], abs=1e-9) and cfg["endtime"] == pytest.approx(imu[-1, 0], abs=1e-9)
    assert cfg["imupath"] == "imu.txt" and cfg["gnsspath"] == "gnss.txt" and cfg["imudatalen"] == 7
    assert cfg["imudatarate"] == pytest.approx(1.0 / f["ts"])
    assert cfg["antlever"] == [0.0, 0.0, 0.0]
    init = S.load_initial_spec("default")
    np.testing.assert_allclose(cfg["initposstd"], np.abs(enu_to_ned(init.pos_sigma_m)), rtol=1e-11)
    # the sigmas flightnav's filter starts from: root mean square of fixed and random parts, never below
    # the P0 floor (1e-4 m/s), so never zero, which KF-GINS could not start from
    np.testing.assert_allclose(cfg["initvelstd"], np.maximum(np.abs(enu_to_ned(init.vel_sigma_m_s)), 1e-4), rtol=1e-11)
    assert min(cfg["initposstd"] + cfg["initvelstd"] + cfg["initattstd"]) > 0
    # the initial state: the truth at the first IMU row, within the drawn initial errors
    assert cfg["initpos"][0] == pytest.approx(np.degrees(f["lat_rad"][1]), abs=10 * 3 / 111e3)
    np.testing.assert_allclose(cfg["initvel"], enu_to_ned(f["v_n"][1]), atol=1.0)
    assert cfg["initatt"][2] == pytest.approx(np.degrees(f["euler_rad"][1, 2]), abs=0.2)
    for key in ("initatt", "initattstd", "initvelstd", "outputpath", "initgyrbias", "initaccbias"):
        assert key in cfg


def _csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def test_csv_files_round_trip_to_the_flights_arrays(level_flight, tmp_path):
    out = tmp_path / "c"
    export("csv", level_flight, out, imu="ideal")
    f = _flight_arrays(level_flight)
    truth = np.genfromtxt(out / "truth.csv", delimiter=",", names=True)
    assert truth.dtype.names[:4] == ("time_s", "lat_deg", "lon_deg", "h_m")
    np.testing.assert_array_equal(truth["time_s"], f["time_s"])
    np.testing.assert_array_equal(np.radians(truth["lat_deg"]), np.radians(np.degrees(f["lat_rad"])))
    np.testing.assert_array_equal(truth["h_m"], f["h_m"])
    np.testing.assert_array_equal(np.column_stack([truth[k] for k in ("v_e_m_s", "v_n_m_s", "v_u_m_s")]), f["v_n"])
    np.testing.assert_array_equal(np.column_stack([truth[f"q_nb_{c}"] for c in "wxyz"]), f["q_nb"])
    imu = np.genfromtxt(out / "imu.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(np.column_stack([imu[f"dtheta_b_{c}_rad"] for c in "rfu"]), f["dtheta_b"])
    np.testing.assert_array_equal(np.column_stack([imu[f"dv_b_{c}_m_s"] for c in "rfu"]), f["dv_b"])
    np.testing.assert_array_equal(imu["time_s"], f["time_s"][1:])
    gnss = np.genfromtxt(out / "gnss.csv", delimiter=",", names=True)
    fx = S.GnssReceiver(S.load_gnss_spec("paper"), f["seeds"]["gnss"]).process(
        f["time_s"], f["lat_rad"], f["lon_rad"], f["h_m"], f["v_n"]).valid_only()
    np.testing.assert_array_equal(gnss["h_m"], fx.h)
    np.testing.assert_array_equal(gnss["sigma_pos_e_m"], fx.sigma_pos_n[:, 0])
    pilot = np.genfromtxt(out / "pilot.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(np.column_stack([pilot[k] for k in pilot.dtype.names[1:]]), f["pilot"])
    head, rows = _csv(out / "events.csv")
    assert head == ["time_s", "kind", "detail"]
    assert [(float(t), k, d) for t, k, d in rows] == [(float(t), k, d) for t, k, d in f["events"]]


def test_export_is_reproducible(level_flight, tmp_path):
    out = tmp_path / "r"
    for fmt in ("kf-gins", "csv"):
        export(fmt, level_flight, out, force=True)
        first = {p.name: p.read_bytes() for p in out.iterdir()}
        export(fmt, level_flight, out, force=True)
        assert {p.name: p.read_bytes() for p in out.iterdir()} == first
    a = {p.name: p.read_bytes() for p in out.iterdir()}
    export("csv", level_flight, out, force=True, seed=7)
    assert {p.name: p.read_bytes() for p in out.iterdir()}["imu.csv"] != a["imu.csv"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging directory left


def test_cli_export_refuses_a_non_empty_dir_and_a_bad_format(level_flight, tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    assert main(["export", "kf-gins", str(level_flight), "-o", str(out)]) == 2
    err = without_compile_note(capsys.readouterr().err)
    assert len(err.splitlines()) == 1 and "not empty" in err and "--force" in err
    assert (out / "mine.txt").read_text() == "keep me"
    assert main(["export", "psinz", str(level_flight), "-o", str(tmp_path / "p")]) == 2
    err = without_compile_note(capsys.readouterr().err)
    assert len(err.splitlines()) == 1 and "'psinz'" in err and "kf-gins" in err and "csv" in err
    assert main(["export", "csv", str(tmp_path / "missing.h5"), "-o", str(tmp_path / "q")]) == 2
    assert len(without_compile_note(capsys.readouterr().err).splitlines()) == 1
    assert main(["export", "csv", str(level_flight), "-o", str(tmp_path / "q"), "--imu", "nonesuch"]) == 2
    err = without_compile_note(capsys.readouterr().err)
    assert len(err.splitlines()) == 1 and "nonesuch" in err
    assert not (tmp_path / "q").exists()
    assert main(["export", "kf-gins", str(level_flight), "-o", str(out), "--force"]) == 0
    assert "exported" in capsys.readouterr().out
    assert not (out / "mine.txt").exists() and (out / "kf-gins.yaml").is_file()


# --- psins, kml, gpx -------------------------------------------------------------------------------------------------

def _psins_a2mat(att):
    """PSINS's ``a2mat`` (base/base0/a2mat.m): ``Cnb`` of ``att = [pitch, roll, yaw]``, written from its formula."""
    si, sj, sk = np.sin(att)
    ci, cj, ck = np.cos(att)
    return np.array([[cj * ck - si * sj * sk, -ci * sk, sj * ck + si * cj * sk],
                     [cj * sk + si * sj * ck, ci * ck, sj * sk - si * cj * ck],
                     [-ci * sj, si, ci * cj]])


def _psins_att_of_truth(f, rows):
    """PSINS's [pitch, roll, yaw] from flightnav's Euler angles: yaw = -heading in (-pi, pi]."""
    e = f["euler_rad"][rows]
    yaw = -np.angle(np.exp(1j * e[..., 2]))
    return np.stack([e[..., 1], e[..., 0], yaw], axis=-1)


def test_psins_attitude_is_psins_a2mat_of_flightnavs_dcm():
    from flightnav.app.interop.psins import psins_att_rad

    rng = np.random.default_rng(3)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    att = psins_att_rad(q)
    assert np.all(np.abs(att[:, 0]) <= np.pi / 2) and np.all(np.abs(att[:, 1:]) <= np.pi)
    for a, C in zip(att, q_to_dcm(q), strict=True):
        np.testing.assert_allclose(_psins_a2mat(a), C, atol=1e-12)


@pytest.fixture(scope="module")
def psins_mat(level_flight, tmp_path_factory):
    import scipy.io

    out = tmp_path_factory.mktemp("ps") / "ps"
    files = export("psins", level_flight, out)
    assert [p.name for p in files] == ["README.md", "flightnav.mat"]
    return scipy.io.loadmat(out / "flightnav.mat"), (out / "README.md").read_text()


def test_psins_mat_holds_the_corrupted_increments_the_truth_and_the_fixes(level_flight, psins_mat):
    m, readme = psins_mat
    f = _flight_arrays(level_flight)
    n = len(f["dtheta_b"])
    dth, dv, _ = S.ImuErrors(S.load_imu_spec("paper"), f["ts"], f["seeds"]["imu"]).apply(f["dtheta_b"], f["dv_b"])
    assert m["imu"].shape == (n, 7)
    np.testing.assert_array_equal(m["imu"][:, 0:3], dth)  # PSINS's body is Right-Front-Up: no permutation
    np.testing.assert_array_equal(m["imu"][:, 3:6], dv)
    np.testing.assert_array_equal(m["imu"][:, 6], f["time_s"][1:])
    assert m["avp0"].shape == (9, 1) and m["avp"].shape == (n, 10)
    avp0 = m["avp0"][:, 0]
    np.testing.assert_allclose(avp0[0:3], _psins_att_of_truth(f, 0), atol=1e-12)
    np.testing.assert_array_equal(avp0[3:6], f["v_n"][0])
    np.testing.assert_array_equal(avp0[6:9], [f["lat_rad"][0], f["lon_rad"][0], f["h_m"][0]])
    np.testing.assert_allclose(m["avp"][:, 0:3], _psins_att_of_truth(f, slice(1, None)), atol=1e-12)
    np.testing.assert_array_equal(m["avp"][:, 3:6], f["v_n"][1:])
    np.testing.assert_array_equal(m["avp"][:, 6:9], np.column_stack([f["lat_rad"], f["lon_rad"], f["h_m"]])[1:])
    np.testing.assert_array_equal(m["avp"][:, 9], f["time_s"][1:])
    fx = S.GnssReceiver(S.load_gnss_spec("paper"), f["seeds"]["gnss"]).process(
        f["time_s"], f["lat_rad"], f["lon_rad"], f["h_m"], f["v_n"]).valid_only()
    assert m["gps"].shape == (len(fx), 7) and len(fx) > 10
    np.testing.assert_array_equal(m["gps"], np.column_stack([fx.v_n, fx.lat, fx.lon, fx.h, fx.t]))
    np.testing.assert_array_equal(m["gps_std"], np.column_stack([fx.sigma_vel_n, fx.sigma_pos_n]))
    assert m["ts"].item() == f["ts"]
    assert "## PSINS file" in readme and "[pitch; roll; yaw]" in readme and "1-2e-5 m/s^2" in readme


def test_psins_avp0_ins_is_the_replays_initial_state_and_ideal_is_the_flights_increments(level_flight, tmp_path):
    import scipy.io

    from flightnav.app.pipeline import initial_state

    export("psins", level_flight, tmp_path / "i", imu="ideal")
    m = scipy.io.loadmat(tmp_path / "i" / "flightnav.mat")
    f = _flight_arrays(level_flight)
    np.testing.assert_array_equal(m["imu"][:, 0:3], f["dtheta_b"])
    np.testing.assert_array_equal(m["imu"][:, 3:6], f["dv_b"])
    start = {k: f[k][0] for k in ("lat_rad", "lon_rad", "h_m", "v_n", "q_nb")}
    st = initial_state(start, S.load_initial_spec("default"), f["seeds"]["initial_errors"])
    a = m["avp0_ins"][:, 0]
    np.testing.assert_array_equal(a[3:9], [*st.v_n, st.lat, st.lon, st.h])
    np.testing.assert_allclose(_psins_a2mat(a[0:3]), q_to_dcm(st.q_nb), atol=1e-12)
    assert not np.allclose(a, m["avp0"][:, 0], rtol=0, atol=1e-9)  # the initial errors are there


def _track_rows(f):
    """Truth rows of the track points: the SINS updates whose number is a multiple of 1 s / (2 ts)."""
    dec = int(round(1.0 / (2 * f["ts"])))
    pairs = np.arange(1, len(f["dtheta_b"]) // 2 + 1)
    return 2 * pairs[pairs % dec == 0]


@pytest.fixture(scope="module")
def track_dirs(level_flight, tmp_path_factory):
    base = tmp_path_factory.mktemp("tr")
    for fmt in ("kml", "gpx"):
        export(fmt, level_flight, base / fmt)
    return base


def test_kml_has_three_tracks_and_the_true_one_is_the_truth(level_flight, track_dirs):
    import xml.etree.ElementTree as ET

    ns = {"k": "http://www.opengis.net/kml/2.2"}
    root = ET.parse(track_dirs / "kml" / "tracks.kml").getroot()
    assert root.tag == "{http://www.opengis.net/kml/2.2}kml"
    marks = root.findall("k:Document/k:Placemark", ns)
    assert [pm.findtext("k:name", namespaces=ns) for pm in marks] == ["truth", "pure SINS", "SINS/BDII"]
    f = _flight_arrays(level_flight)
    rows = _track_rows(f)
    tracks = []
    for pm in marks:
        text = pm.findtext("k:LineString/k:coordinates", namespaces=ns)
        tracks.append(np.array([[float(x) for x in p.split(",")] for p in text.split()]))
        assert tracks[-1].shape == (len(rows), 3)
    np.testing.assert_allclose(tracks[0][:, 0], np.degrees(f["lon_rad"][rows]), rtol=0, atol=5.1e-10)
    np.testing.assert_allclose(tracks[0][:, 1], np.degrees(f["lat_rad"][rows]), rtol=0, atol=5.1e-10)
    np.testing.assert_allclose(tracks[0][:, 2], f["h_m"][rows], rtol=0, atol=5.1e-4)
    for est in tracks[1:]:  # the navigators' tracks: near the truth, not equal to it
        d = np.abs(est - tracks[0])
        assert np.all(d[:, :2] < 0.01) and np.any(d[:, :2] > 1e-8)


def test_gpx_has_three_tracks_and_the_true_one_is_the_truth(level_flight, track_dirs):
    import datetime as dt
    import xml.etree.ElementTree as ET

    ns = {"g": "http://www.topografix.com/GPX/1/1"}
    root = ET.parse(track_dirs / "gpx" / "tracks.gpx").getroot()
    assert root.tag == "{http://www.topografix.com/GPX/1/1}gpx" and root.get("version") == "1.1" and root.get("creator")
    trks = root.findall("g:trk", ns)
    assert [t.findtext("g:name", namespaces=ns) for t in trks] == ["truth", "pure SINS", "SINS/BDII"]
    f = _flight_arrays(level_flight)
    rows = _track_rows(f)
    pts = trks[0].findall("g:trkseg/g:trkpt", ns)
    assert len(pts) == len(rows) and all(len(t.findall("g:trkseg/g:trkpt", ns)) == len(rows) for t in trks)
    lat = np.array([float(p.get("lat")) for p in pts])
    lon = np.array([float(p.get("lon")) for p in pts])
    ele = np.array([float(p.findtext("g:ele", namespaces=ns)) for p in pts])
    np.testing.assert_allclose(lat, np.degrees(f["lat_rad"][rows]), rtol=0, atol=5.1e-10)
    np.testing.assert_allclose(lon, np.degrees(f["lon_rad"][rows]), rtol=0, atol=5.1e-10)
    np.testing.assert_allclose(ele, f["h_m"][rows], rtol=0, atol=5.1e-4)
    t0 = dt.datetime.fromisoformat(str(f["created_utc"])).replace(tzinfo=dt.timezone.utc)
    times = [dt.datetime.fromisoformat(p.findtext("g:time", namespaces=ns).replace("Z", "+00:00")) for p in pts]
    np.testing.assert_allclose([(t - t0).total_seconds() for t in times], f["time_s"][rows], atol=1e-3)


def test_tracks_are_the_replays_navigation(level_flight):
    from flightnav.app.interop.common import SensorRun
    from flightnav.app.interop.tracks import navigate_tracks
    from flightnav.app.replay import ReplaySettings, replay
    from flightnav.nav import metrics

    with SensorRun(level_flight) as run:
        tr = navigate_tracks(run)
    res = replay(level_flight, ReplaySettings(), warn=None)
    np.testing.assert_array_equal(tr.t, res.time_s)
    zeros = np.zeros((len(tr.t), 3))
    q = np.tile([1.0, 0.0, 0.0, 0.0], (len(tr.t), 1))
    for name, err in (("sins", res.sins_error), ("sins_bdii", res.sins_bdii_error)):
        mine = metrics.nav_error(tr.pos[name], zeros, q, tr.pos["truth"], zeros, q)
        np.testing.assert_array_equal(mine.d_enu_m, err.d_enu_m)


def test_cli_export_new_formats_refuse_bad_input_in_one_line(level_flight, tmp_path, capsys):
    for args, words in ((["gpx", "--gnss-velocity"], ["--gnss-velocity", "kf-gins"]),
                        (["psins", "--imu", "off"], ["--imu off", "preset"]),
                        (["kml", "--gnss", "off"], ["--gnss off", "preset"]),
                        (["kml", "--gnss", str(tmp_path / "nonesuch.toml")], ["nonesuch.toml"])):
        out = tmp_path / args[0]
        assert main(["export", args[0], str(level_flight), "-o", str(out), *args[1:]]) == 2, args
        err = without_compile_note(capsys.readouterr().err)
        assert len(err.splitlines()) == 1 and all(w in err for w in words), (args, err)
        assert not out.exists()
    assert main(["export", "psinz", str(level_flight), "-o", str(tmp_path / "z")]) == 2
    err = without_compile_note(capsys.readouterr().err)
    assert all(f in err for f in ("psins", "kml", "gpx"))
    assert main(["export", "gpx", str(level_flight), "-o", str(tmp_path / "g")]) == 0
    assert "tracks.gpx" in capsys.readouterr().out
