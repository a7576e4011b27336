"""``flightnav import kf-gins|csv`` and the compiled text writer.

Every test file here is written by the test itself from the format's public specification
(KF-GINS's column layouts: ``src/fileio/imufileloader.h``, ``gnssfileloader.h``,
``src/kf_gins.cpp``; the csv mapping of docs/interop.md), or exported by flightnav and read back
(the round trips compare with the export's own source: the sensor stage's measurements and the
flight's truth). The writer is compared byte for byte with ``np.savetxt``.
"""

from __future__ import annotations

import io
import math
import re
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from clitools import without_compile_note

from flightnav.app.cli import main
from flightnav.app.interop import export
from flightnav.app.interop.common import SensorRun, gps_time, q_nb_from_ned_euler, write_rows
from flightnav.app.interop.importers import import_log
from flightnav.app.interop.kfgins import imu_noise
from flightnav.app.interop.kfgins_read import classify, q_nb_from_ned_euler_fast
from flightnav.app.interop.textio import write_table
from flightnav.nav import sensors as S
from flightnav.nav.attitude import q_to_dcm
from flightnav.nav.errorstate import sensor_state_model
from flightnav.nav.units import DEG, DEG_H, DEG_SQRT_H, G0

ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------------------------
# The text writer: np.savetxt's bytes
# --------------------------------------------------------------------------------------------


def _savetxt(table, fmt, delimiter=" ") -> str:
    fh = io.StringIO()
    np.savetxt(fh, table, fmt=fmt, delimiter=delimiter)
    return fh.getvalue()


def _mine(table, fmt, delimiter=" ") -> str:
    fh = io.StringIO()
    write_table(fh, table, fmt, delimiter)
    return fh.getvalue()


def _tables():
    rng = np.random.default_rng(11)
    n = 40000
    bits = rng.integers(0, 2**63, size=n, dtype=np.int64).view(np.float64)  # every exponent, subnormals too
    typical = np.column_stack([4e5 + np.arange(n) * 0.005, rng.normal(size=n) * 1e-3, rng.normal(size=n) * 1e-7,
                               29.0 + rng.normal(size=n) * 1e-3, 1000 + rng.normal(size=n)])
    decimal = np.column_stack([np.round(rng.normal(size=n) * 1e3, 3), rng.integers(-10**9, 10**9, n) / 1000.0,
                               rng.integers(-20, 20, n) * 0.5, 10.0 ** rng.integers(-25, 25, n)])
    special = np.array([[0.0, -0.0, np.nan, np.inf, -np.inf, 0.125, 0.375, 2.5, 2.675, 1.005, 9.5, 99.5, 0.05,
                         9.9999999999999995e-5, 1e22, 1e23, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
                         -1e-12, 0.1, 123456789012345678.0, 4.0e18, 9.2e18]]).reshape(-1, 2)
    return {"bits": np.column_stack([bits, -bits[::-1]]), "typical": typical, "decimal": decimal, "special": special}


TABLES = _tables()


@pytest.mark.parametrize("fmt", ["%.9f", "%.12e", "%.17g", "%g", "%.6f", "%.0f", "%.3e", "%.0e", "%.1g", "%.18g", "%.15g",
                                 "%.12f", "%e", "%f", "%.16e", "%10.4f", "%s"])
def test_write_table_writes_np_savetxts_bytes(fmt):
    for name, table in TABLES.items():
        assert _mine(table, fmt) == _savetxt(table, fmt), (fmt, name)


def test_write_table_takes_savetxts_format_forms_handles_and_errors():
    t = TABLES["typical"]
    per_column = ["%d", "%.9f", "%.12e", "%.12f", "%.6f"]  # KF-GINS's truth.nav mix, week as %d
    week = np.column_stack([np.full(len(t), 2300.0), t[:, 1:]])
    assert _mine(week, per_column) == _savetxt(week, per_column)
    assert _mine(t[:, :3], "%.3f,%.4e;%g", ",") == _savetxt(t[:, :3], "%.3f,%.4e;%g", ",")  # a whole row's format
    assert _mine(t, "%.17g", ",") == _savetxt(t, "%.17g", ",")
    ints = np.column_stack([t[:, 0], -t[:, 1] * 1e9, np.full(len(t), -0.0)])
    assert _mine(ints, "%d") == _savetxt(ints, "%d")  # truncation toward zero, '0' for -0.0
    b = io.BytesIO()
    write_table(b, t[:100], "%.12e")
    assert b.getvalue().decode("latin1") == _savetxt(t[:100], "%.12e")
    for bad in (["%.3f"] * 4, "%.3f %.3f"):
        with pytest.raises((AttributeError, ValueError)) as mine:
            write_table(io.StringIO(), t, bad)
        with pytest.raises(type(mine.value)):
            np.savetxt(io.StringIO(), t, fmt=bad)
    # the exporters' entry point: columns side by side, then the same bytes
    fh = io.StringIO()
    write_rows(fh, [t[:, 0], t[:, 1:4], t[:, 4]], ["%.9f"] + ["%.12e"] * 4)
    assert fh.getvalue() == _savetxt(t, ["%.9f"] + ["%.12e"] * 4)


# --------------------------------------------------------------------------------------------
# The text reader: np.loadtxt's doubles
# --------------------------------------------------------------------------------------------


def _bits(a):
    return np.ascontiguousarray(a).view(np.int64)


@pytest.mark.parametrize("fmt", ["%.17g", "%.12e", "%.9f", "%g", "%.3f", "%.12f", "%d", "%.25g"])
def test_load_numbers_reads_np_loadtxts_doubles(fmt, monkeypatch):
    from flightnav.app.interop import textread

    t = TABLES["typical"] if fmt not in ("%.17g", "%.12e", "%g", "%.25g") else np.column_stack(
        [TABLES["typical"], TABLES["decimal"]])
    t = t.copy()
    t[::97, 1], t[::89, 2], t[::83, 3] = np.nan, -np.inf, -0.0
    if fmt == "%d":
        t = np.nan_to_num(t, posinf=7.0, neginf=-7.0)
    monkeypatch.setattr(textread, "_CHUNK", 1 << 16)  # many chunks: lines cut at every chunk's end
    for delimiter in (None, ","):
        raw = io.StringIO()
        write_table(raw, t, fmt, delimiter or " ")
        text = "# a comment\n\n" + raw.getvalue()
        ref = np.loadtxt(io.StringIO(text), delimiter=delimiter)
        got = textread.load_numbers(io.BytesIO(text.encode()), delimiter=delimiter)
        np.testing.assert_array_equal(_bits(got), _bits(ref), err_msg=f"{fmt} {delimiter!r}")
        cols = [3, 0]
        got = textread.load_numbers(io.BytesIO(text.encode()), delimiter=delimiter, usecols=cols)
        np.testing.assert_array_equal(_bits(got), _bits(ref[:, cols]))


def test_load_numbers_headers_empty_fields_kfgins_separators_and_errors(tmp_path):
    from flightnav.app.interop.textread import TextTableError, _parse, load_numbers

    text = b'"a","b","c"\n1, 2 ,3\n,5,\n7,,9\r\n'
    got = load_numbers(io.BytesIO(text), delimiter=",", skiprows=1, empty=-1.0)
    np.testing.assert_array_equal(got, [[1, 2, 3], [-1, 5, -1], [7, -1, 9]])
    got = load_numbers(io.BytesIO(b"a\tb\tc\n\t2\t3\n 4 \t5\t\n"), delimiter="\t", skiprows=1, empty=-1.0)
    np.testing.assert_array_equal(got, [[-1, 2, 3], [4, 5, -1]])  # the tab is the delimiter, not blank
    # KF-GINS's FileLoader: any run of spaces, tabs and commas separates; '%' lines are comments here
    got = load_numbers(io.BytesIO(b"% header\n1,\t2  3\n4 ,5,,6\n"))
    np.testing.assert_array_equal(got, [[1, 2, 3], [4, 5, 6]])
    # quoted numbers: np.loadtxt reads them (the compiled parser leaves them to it)
    assert _parse(io.BytesIO(b'"1","2"\n'), ",", 0, None, None) is None
    np.testing.assert_array_equal(load_numbers(io.BytesIO(b'"1","2"\n'), delimiter=","), [[1, 2]])
    for body, words in ((b"1 2 3\n\n4 5\n", "line 3 has 2 columns where line 1 has 3"),
                        (b"# c\n1 2 3\n4 x 6\n", "line 3: 'x' is not a number"),
                        (b"1,2\n3,4\n", None)):
        f = tmp_path / "t.txt"
        f.write_bytes(body)
        if words is None:
            with pytest.raises(TextTableError, match="line 1"):
                load_numbers(f, delimiter=";")
            continue
        with pytest.raises(TextTableError) as e:
            load_numbers(f, fix="fix it")
        assert str(e.value) == f"{f}: {words}; fix it"
    with pytest.raises(TextTableError, match="no such file"):
        load_numbers(tmp_path / "none.txt")


# --------------------------------------------------------------------------------------------
# KF-GINS: golden files written from the column spec
# --------------------------------------------------------------------------------------------


def _write(path: Path, rows, fmt: str) -> Path:
    path.write_text("".join(fmt.format(*r) + "\n" for r in rows))
    return path


IMU_ROWS = [(456300.005 + 0.005 * k, 1e-5 * (k + 1), -2e-5, 3e-5 * k, 0.01, -0.02 * k, -0.049) for k in range(8)]
GNSS13_ROWS = [(456300.0 + k, 30.5 + 1e-5 * k, 114.25 - 1e-5 * k, 20.0 + k, 1.0 + k, -2.0, 0.5, 0.02, 0.03, 0.05,
                0.004, 0.005, 0.006) for k in range(2)]
NAV_ROWS = [(2200, 456300.0, 30.5, 114.25, 20.0, 1.0, -2.0, 0.5, 0.0, 0.0, 90.0),
            (2200, 456300.02, 30.5, 114.25, 20.0, 1.0, -2.0, 0.5, 0.0, 10.0, 0.0),
            (2200, 456300.04, 30.5, 114.25, 20.0, 1.0, -2.0, 0.5, 30.0, 0.0, 0.0)]


@pytest.fixture()
def golden(tmp_path):
    d = tmp_path / "ds"
    d.mkdir()
    _write(d / "imu.txt", IMU_ROWS, "{:.9f} {:.12e} {:.12e} {:.12e} {:.12e} {:.12e} {:.12e}")
    _write(d / "gnss.txt", GNSS13_ROWS, " ".join(["{:.9f}", "{:.12f}", "{:.12f}"] + ["{:.6f}"] * 10))
    _write(d / "truth.nav", NAV_ROWS, "{:d} " + " ".join(["{:.9f}"] * 10))
    return d


def test_kfgins_golden_files_are_converted_to_flightnavs_frames_and_units(golden, tmp_path):
    out, log = import_log("kf-gins", [golden / "imu.txt", golden / "gnss.txt", golden / "truth.nav"], tmp_path / "g.h5")
    imu, g, ref = np.array(IMU_ROWS), np.array(GNSS13_ROWS), np.array(NAV_ROWS)
    with h5py.File(out) as f:
        # body FRD -> RFU: x_RFU = y_FRD, y_RFU = x_FRD, z_RFU = -z_FRD
        np.testing.assert_allclose(f["imu/dtheta_b"][:], np.column_stack([imu[:, 2], imu[:, 1], -imu[:, 3]]), rtol=1e-12)
        np.testing.assert_allclose(f["imu/dv_b"][:], np.column_stack([imu[:, 5], imu[:, 4], -imu[:, 6]]), rtol=1e-12)
        # time 0: the start of the first interval; the second of week kept as the origin
        origin = f.attrs["source_time_origin_s"]
        np.testing.assert_allclose(origin, 456300.0, atol=1e-9)
        np.testing.assert_allclose(f["imu/time_s"][:], imu[:, 0] - origin, atol=1e-9)
        assert f.attrs["source_time_system"] == "GPS seconds of week" and int(f.attrs["gps_week"]) == 2200
        np.testing.assert_allclose(f["gnss/time_s"][:], g[:, 0] - origin, atol=1e-9)
        np.testing.assert_allclose(f["gnss/lat_rad"][:], np.radians(g[:, 1]), rtol=1e-15)
        np.testing.assert_allclose(f["gnss/lon_rad"][:], np.radians(g[:, 2]), rtol=1e-15)
        np.testing.assert_array_equal(f["gnss/h_m"][:], g[:, 3])
        np.testing.assert_array_equal(f["gnss/v_n"][:], np.column_stack([g[:, 5], g[:, 4], -g[:, 6]]))  # N E D -> E N U
        np.testing.assert_array_equal(f["gnss/sigma_pos_n"][:], g[:, [8, 7, 9]])
        np.testing.assert_array_equal(f["gnss/sigma_vel_n"][:], g[:, [11, 10, 12]])
        assert f["reference"].attrs["label"] == "KF-GINS reference (.nav)"
        np.testing.assert_array_equal(f["reference/v_n"][:], np.column_stack([ref[:, 6], ref[:, 5], -ref[:, 7]]))
        C = q_to_dcm(f["reference/q_nb"][:])  # body RFU -> ENU
    fwd, right = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
    # yaw 90 deg, level: the nose points east; pitch 10 deg: the nose 10 deg up, north;
    # roll 30 deg (right wing down in NED/FRD): the right wing points east and 30 deg down
    np.testing.assert_allclose(C[0] @ fwd, [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(C[1] @ fwd, [0.0, math.cos(10 * DEG), math.sin(10 * DEG)], atol=1e-15)
    np.testing.assert_allclose(C[2] @ right, [math.cos(30 * DEG), 0.0, -math.sin(30 * DEG)], atol=1e-15)
    assert any("13 columns" in n for n in log.notes)


def test_the_fast_euler_conversion_is_the_common_one():
    rng = np.random.default_rng(3)
    r, p, y = rng.uniform(-np.pi, np.pi, 5000), rng.uniform(-1.5, 1.5, 5000), rng.uniform(0, 2 * np.pi, 5000)
    a, b = q_nb_from_ned_euler(r, p, y), q_nb_from_ned_euler_fast(r, p, y)
    np.testing.assert_allclose(b * np.sign(np.sum(a * b, axis=1))[:, None], a, atol=1e-15)
    assert (b[:, 0] >= 0).all()
    np.testing.assert_allclose(q_nb_from_ned_euler_fast(np.degrees(r), np.degrees(p), np.degrees(y), DEG), b, atol=1e-15)


def test_seven_column_files_are_told_apart_by_their_content(golden, tmp_path):
    imu = np.array(IMU_ROWS)
    g7 = np.array(GNSS13_ROWS)[:, [0, 1, 2, 3, 7, 8, 9]]
    assert classify(imu) == "imu" and classify(g7) == "gnss" and classify(np.array(NAV_ROWS, float)) == "reference"
    near_null = g7.copy()
    near_null[:, 1:4] = [0.1, 0.2, 0.3]
    assert classify(near_null) == "ambiguous"
    assert classify(np.ones((3, 9))) is None
    # a 7-column GNSS file, comma separated (KF-GINS splits on spaces, tabs and commas), given before the IMU
    _write(golden / "gnss.txt", g7, "{:.9f}, {:.12f},{:.12f}\t{:.6f} {:.6f},{:.6f},{:.6f}")
    out, _ = import_log("kf-gins", [golden / "gnss.txt", golden / "imu.txt"], tmp_path / "g7.h5")
    with h5py.File(out) as f:
        np.testing.assert_allclose(f["gnss/lat_rad"][:], np.radians(g7[:, 1]), rtol=1e-15)
        np.testing.assert_array_equal(f["gnss/sigma_pos_n"][:], g7[:, [5, 4, 6]])
        assert np.isnan(f["gnss/v_n"][:]).all()
        assert "reference" not in f


YAML = """# KF-GINS configuration (the keys of KF-GINS's dataset/kf-gins.yaml)
imupath: "imu.txt"
gnsspath: "gnss.txt"
outputpath: "."
imudatalen: 7
imudatarate: 200
starttime: 456300
endtime: -1
initpos: [ 30.5, 114.25, 20.0 ]
initvel: [ 0.0, 0.0, 0.0 ]
initatt: [ 0.0, 0.0, 90.0 ]
initgyrbias: [ 0, 0, 0 ]
initaccbias: [ 0, 0, 0 ]
initgyrscale: [ 0, 0, 0 ]
initaccscale: [ 0, 0, 0 ]
initposstd: [ 0.005, 0.004, 0.008 ]
initvelstd: [ 0.003, 0.004, 0.004 ]
initattstd: [ 0.003, 0.003, 0.023 ]
imunoise:
  arw: [0.003, 0.004, 0.005]          # [deg/sqrt(hr)]
  vrw: [0.03, 0.04, 0.05]          # [m/s/sqrt(hr)]
  gbstd: [0.027, 0.028, 0.029]        # [deg/hr]
  abstd: [15.0, 16.0, 17.0]     # [mGal]
  gsstd: [300.0, 300.0, 300.0]  # [ppm]
  asstd: [300.0, 300.0, 300.0]  # [ppm]
  corrtime: 4.0                    # [hr]
antlever:  [ 0.136, -0.301, -0.184 ]
"""


def test_a_kfgins_yaml_gives_the_files_rate_lever_arm_and_a_flightnav_imu_spec(golden, tmp_path):
    (golden / "kf-gins.yaml").write_text(YAML)
    out, log = import_log("kf-gins", [golden / "kf-gins.yaml"], tmp_path / "y.h5")
    with h5py.File(out) as f:
        toml = f["imu_model"].attrs["toml"]
        assert float(f.attrs["imu_rate_hz"]) == 200.0
        assert "reference" in f  # the .nav beside the yaml
    spec_file = tmp_path / "kfgins-imu.toml"
    spec_file.write_text(toml)
    spec = S.load_imu_spec(spec_file)  # the spec loader accepts the text
    # per FRD axis in KF-GINS, per RFU axis here: [y, x, z]
    np.testing.assert_allclose(spec.gyro_arw_rad_sqrt_s, np.array([0.004, 0.003, 0.005]) * DEG_SQRT_H, rtol=1e-15)
    np.testing.assert_allclose(spec.acc_vrw_m_s_sqrt_s, np.array([0.04, 0.03, 0.05]) / 60.0, rtol=1e-15)
    np.testing.assert_allclose(spec.gyro_markov_sigma_rad_s, np.array([0.028, 0.027, 0.029]) * DEG_H, rtol=1e-15)
    np.testing.assert_allclose(spec.acc_markov_sigma_m_s2, np.array([16.0, 15.0, 17.0]) * 1e-5, rtol=1e-15)
    np.testing.assert_array_equal(spec.gyro_markov_tau_s, 4.0 * 3600.0)
    np.testing.assert_array_equal(spec.acc_markov_tau_s, 4.0 * 3600.0)
    assert not spec.gyro_bias_rad_s.any() and not spec.gyro_scale_ppm.any()
    # flightnav's filter models the biases exactly as KF-GINS: Gauss-Markov, sigma gbstd, time corrtime
    m = sensor_state_model(spec, "markov")
    np.testing.assert_allclose(m.gyro_tau_s, 4.0 * 3600.0, rtol=1e-15)
    np.testing.assert_allclose(np.sqrt(m.gyro_var0), np.array([0.028, 0.027, 0.029]) * DEG_H, rtol=1e-15)
    np.testing.assert_allclose(np.sqrt(m.acc_var0), np.array([16.0, 15.0, 17.0]) * 1e-5, rtol=1e-15)
    notes = " ".join(log.notes)
    assert "lever arm" in notes and "at the IMU" in notes and "corrtime 4 h" in notes and "gsstd" in notes
    # --config gives the model to files given one by one
    (tmp_path / "other.yaml").write_text(YAML.replace("corrtime: 4.0", "corrtime: 2.0"))
    out2, log2 = import_log("kf-gins", [golden / "imu.txt", golden / "gnss.txt"], tmp_path / "c.h5",
                            config=tmp_path / "other.yaml")
    assert "gyro_markov_tau_h = 2.0" in log2.imu_model_toml and "other.yaml" in log2.imu_model_origin


# --------------------------------------------------------------------------------------------
# Bad KF-GINS input: one line, exit 2, no traceback
# --------------------------------------------------------------------------------------------


def _cli(capsys, *args):
    try:
        code = main([str(a) for a in args])
    except SystemExit as e:
        code = e.code
    _, err = capsys.readouterr()
    err = without_compile_note(err)
    assert code == 2 and err.count("\n") == 0 and err.startswith("flightnav: error: ") and "Traceback" not in err, (code, err)
    return err


def test_bad_kfgins_input_is_one_line_naming_the_file_and_the_fix(golden, tmp_path, capsys):
    d = golden
    out = tmp_path / "x.h5"
    err = _cli(capsys, "import", "kf-gins", d / "missing.txt", "-o", out)
    assert "missing.txt" in err and "no such file" in err
    _write(d / "nine.txt", [tuple(range(9))] * 3, " ".join(["{}"] * 9))
    err = _cli(capsys, "import", "kf-gins", d / "nine.txt", "-o", out)
    assert "nine.txt" in err and "9 columns" in err and "IMU 7" in err
    rows = [list(r) for r in IMU_ROWS]
    rows[4][3] = float("nan")
    _write(d / "nan.txt", rows, " ".join(["{}"] * 7))
    err = _cli(capsys, "import", "kf-gins", d / "nan.txt", "-o", out)
    assert "nan.txt: line 5" in err and "NaN" in err
    rows = [list(r) for r in IMU_ROWS]
    rows[3][0] = rows[2][0]
    _write(d / "back.txt", rows, " ".join(["{}"] * 7))
    err = _cli(capsys, "import", "kf-gins", d / "back.txt", "-o", out)
    assert "back.txt: line 4" in err and "increase" in err
    (d / "text.txt").write_text("1 2 3 4 5 6 7\n1 2 x 4 5 6 7\n")
    err = _cli(capsys, "import", "kf-gins", d / "text.txt", "-o", out)
    assert "text.txt: line 2: 'x' is not a number" in err
    # latitudes in radians by mistake: the reference (degrees) says so; without one, they look like it
    rad = np.array(GNSS13_ROWS)
    rad[:, 1:3] = np.radians(rad[:, 1:3])
    _write(d / "rad.txt", rad, " ".join(["{:.12f}"] * 13))
    err = _cli(capsys, "import", "kf-gins", d / "imu.txt", d / "rad.txt", d / "truth.nav", "-o", out)
    assert "rad.txt" in err and "radians" in err and "180/pi" in err and "truth.nav says 30.5" in err
    err = _cli(capsys, "import", "kf-gins", d / "imu.txt", d / "rad.txt", "-o", out)
    assert "look like radians" in err and "initpos" in err
    big = np.array(GNSS13_ROWS)
    big[:, 1] = 95.0
    _write(d / "lat.txt", big, " ".join(["{:.12f}"] * 13))
    err = _cli(capsys, "import", "kf-gins", d / "imu.txt", d / "lat.txt", "-o", out)
    assert "lat.txt: line 1: latitude 95 deg is outside +-90" in err
    near = np.array(GNSS13_ROWS)[:, [0, 1, 2, 3, 7, 8, 9]]
    near[:, 1:4] = [0.1, 0.2, 0.3]
    _write(d / "amb.txt", near, " ".join(["{:.12f}"] * 7))
    err = _cli(capsys, "import", "kf-gins", d / "imu.txt", d / "amb.txt", "-o", out)
    assert "amb.txt" in err and "both" in err and "kf-gins.yaml" in err
    (d / "kf-gins.yaml").write_text(YAML.replace("arw: [0.003, 0.004, 0.005]", "arw: [0.003, 0.004]"))
    err = _cli(capsys, "import", "kf-gins", d / "kf-gins.yaml", "-o", out)
    assert "kf-gins.yaml: imunoise.arw: must be a list of 3 numbers" in err
    (d / "kf-gins.yaml").write_text(YAML.replace('imupath: "imu.txt"', 'imupath: "nowhere/imu.dat"'))
    err = _cli(capsys, "import", "kf-gins", d / "kf-gins.yaml", "-o", out)
    assert "imupath 'nowhere/imu.dat': no such file" in err
    (d / "kf-gins.yaml").write_text("imupath: [unclosed\n")
    err = _cli(capsys, "import", "kf-gins", d / "kf-gins.yaml", "-o", out)
    assert "YAML syntax error" in err and "line" in err
    err = _cli(capsys, "import", "kf-gins", d / "gnss.txt", "-o", out)
    assert "no KF-GINS IMU file" in err
    assert not out.exists()


def test_the_command_itself_prints_no_traceback_for_a_bad_log(golden, tmp_path):
    _write(golden / "nine.txt", [tuple(range(9))] * 3, " ".join(["{}"] * 9))
    p = subprocess.run([sys.executable, "-m", "flightnav.app.cli", "import", "kf-gins", str(golden / "nine.txt"),
                        "-o", str(tmp_path / "x.h5")], capture_output=True, text=True, cwd=ROOT, timeout=300)
    err = without_compile_note(p.stderr)
    assert p.returncode == 2 and "\n" not in err and "Traceback" not in err and "nine.txt" in err, (p.returncode, p.stderr)


# --------------------------------------------------------------------------------------------
# Round trips: export a simulated flight, import it back
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def source_data(level_flight):
    """What the exports are made from: the sensor stage's measurements (as replay draws them) and the truth."""
    t, dth, dv, fixes, ref = [], [], [], [], []
    with SensorRun(level_flight) as run:
        created = run.attrs.get("created_utc")
        for block, aid in run.blocks():
            t.append(block.t_s)
            dth.append(aid.dtheta_b)
            dv.append(aid.dv_b)
            if aid.fixes is not None and len(aid.fixes):
                fixes.append(aid.fixes.valid_only())
            ref.append(block.reference_new())
    d = {"t": np.concatenate(t), "dtheta_b": np.concatenate(dth), "dv_b": np.concatenate(dv),
         "fixes": S.GnssFixes.concatenate(fixes)}
    d["ref"] = {k: np.concatenate([r[k] for r in ref]) for k in ("time_s", "lat_rad", "lon_rad", "h_m", "v_n", "q_nb")}
    d["week"] = gps_time(created, float(d["t"][-1])).week
    return d


@pytest.fixture(scope="module")
def kf_dirs(level_flight, tmp_path_factory):
    base = tmp_path_factory.mktemp("kfrt")
    export("kf-gins", level_flight, base / "kf7")
    export("kf-gins", level_flight, base / "kf13", gnss_velocity=True)
    return base


def _import(capsys, *args):
    code = main(["import", *map(str, args)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return captured.out


def _arrays(path) -> dict:
    with h5py.File(path) as f:
        return {f"{g}/{k}": f[g][k][:] for g in ("imu", "gnss", "reference") if g in f for k in f[g]}


def _same_rotation(q, q_ref, atol):
    np.testing.assert_allclose(q * np.sign(np.sum(q * q_ref, axis=1))[:, None], q_ref, atol=atol)


def test_kfgins_export_imports_back_to_its_source_data(kf_dirs, source_data, tmp_path, capsys):
    src = source_data
    out = _import(capsys, "kf-gins", kf_dirs / "kf7" / "kf-gins.yaml", "-o", tmp_path / "rt.h5")
    assert "imu noise model" in out and "reference" in out
    with h5py.File(tmp_path / "rt.h5") as f:
        assert int(f.attrs["gps_week"]) == src["week"] and f.attrs["source_format"] == "kf-gins"
        # text precision: times %.9f, increments %.12e (13 digits)
        np.testing.assert_allclose(f["imu/time_s"][:], src["t"], rtol=0, atol=2e-9)
        np.testing.assert_allclose(f["imu/dtheta_b"][:], src["dtheta_b"], rtol=6e-13, atol=1e-300)
        np.testing.assert_allclose(f["imu/dv_b"][:], src["dv_b"], rtol=6e-13, atol=1e-300)
        fx = src["fixes"]
        np.testing.assert_allclose(f["gnss/time_s"][:], fx.t, rtol=0, atol=2e-9)
        np.testing.assert_allclose(f["gnss/lat_rad"][:], fx.lat, rtol=0, atol=1e-14)  # %.12f deg
        np.testing.assert_allclose(f["gnss/lon_rad"][:], fx.lon, rtol=0, atol=1e-14)
        np.testing.assert_allclose(f["gnss/h_m"][:], fx.h, rtol=0, atol=5e-7)  # %.6f
        np.testing.assert_allclose(f["gnss/sigma_pos_n"][:], fx.sigma_pos_n, rtol=0, atol=5e-7)
        assert np.isnan(f["gnss/v_n"][:]).all()
        r = src["ref"]
        np.testing.assert_allclose(f["reference/time_s"][:], r["time_s"], rtol=0, atol=2e-9)
        np.testing.assert_allclose(f["reference/lat_rad"][:], r["lat_rad"], rtol=0, atol=1e-14)
        np.testing.assert_allclose(f["reference/h_m"][:], r["h_m"], rtol=0, atol=5e-7)
        np.testing.assert_allclose(f["reference/v_n"][:], r["v_n"], rtol=0, atol=5e-10)  # %.9f
        _same_rotation(f["reference/q_nb"][:], r["q_nb"], atol=2e-10)  # Euler angles %.9f deg
        toml = f["imu_model"].attrs["toml"]
    # the noise model read from the yaml is the one the export wrote: the export's own mapping
    # (kfgins.imu_noise) of the imported spec gives the yaml's imunoise back, to print precision
    spec_file = tmp_path / "model.toml"
    spec_file.write_text(toml)
    back, _ = imu_noise(S.load_imu_spec(spec_file))
    written = yaml.safe_load((kf_dirs / "kf7" / "kf-gins.yaml").read_text())["imunoise"]
    for k in ("arw", "vrw", "gbstd", "abstd", "corrtime"):
        np.testing.assert_allclose(back[k], written[k], rtol=1e-12, err_msg=k)
    assert written["gbstd"][0] > 0 and written["corrtime"] > 0  # a model with biases, not an ideal IMU


def test_kfgins_files_one_by_one_and_the_directory_import_the_same(kf_dirs, tmp_path, capsys):
    d = kf_dirs / "kf7"
    _import(capsys, "kf-gins", d / "kf-gins.yaml", "-o", tmp_path / "yaml.h5")
    _import(capsys, "kf-gins", d / "truth.nav", d / "gnss.txt", d / "imu.txt", "-o", tmp_path / "files.h5")
    _import(capsys, "kf-gins", d, "-o", tmp_path / "dir.h5")
    a, b, c = (_arrays(tmp_path / n) for n in ("yaml.h5", "files.h5", "dir.h5"))
    assert a.keys() == b.keys() == c.keys()
    for k in a:
        np.testing.assert_array_equal(c[k], a[k], err_msg=k)
        np.testing.assert_allclose(b[k], a[k], rtol=0, atol=1e-9, err_msg=k)  # time 0 from the median interval
    with h5py.File(tmp_path / "files.h5") as f:
        assert "imu_model" not in f  # no yaml, no noise model


def test_kfgins_13_column_gnss_imports_velocity_and_its_sigmas(kf_dirs, source_data, tmp_path, capsys):
    _import(capsys, "kf-gins", kf_dirs / "kf13", "-o", tmp_path / "v.h5")
    fx = source_data["fixes"]
    with h5py.File(tmp_path / "v.h5") as f:
        np.testing.assert_allclose(f["gnss/v_n"][:], fx.v_n, rtol=0, atol=5e-7)
        np.testing.assert_allclose(f["gnss/sigma_vel_n"][:], fx.sigma_vel_n, rtol=0, atol=5e-7)
        np.testing.assert_allclose(f["gnss/sigma_pos_n"][:], fx.sigma_pos_n, rtol=0, atol=5e-7)


def _docs_mapping() -> str:
    """The worked example of docs/interop.md (Import csv): the mapping of flightnav's own csv export."""
    text = (ROOT / "docs" / "interop.md").read_text()
    section = text[text.index("## Import `csv`"):]
    return re.search(r"```toml\n(.*?)```", section, re.S).group(1)


def test_csv_export_imports_back_bit_for_bit_with_the_documented_mapping(level_flight, source_data, tmp_path, capsys):
    d = tmp_path / "csv"
    export("csv", level_flight, d)
    (d / "flightnav-csv.toml").write_text(_docs_mapping())
    _import(capsys, "csv", d, "--mapping", d / "flightnav-csv.toml", "-o", tmp_path / "c.h5", "--imu-rate", 200)
    src = source_data
    with h5py.File(tmp_path / "c.h5") as f:
        assert float(f.attrs["source_time_origin_s"]) == 0.0  # the first interval starts at flight time 0
        np.testing.assert_array_equal(f["imu/time_s"][:], src["t"])
        np.testing.assert_array_equal(f["imu/dtheta_b"][:], src["dtheta_b"])
        np.testing.assert_array_equal(f["imu/dv_b"][:], src["dv_b"])
        fx = src["fixes"]
        np.testing.assert_array_equal(f["gnss/time_s"][:], fx.t)
        np.testing.assert_allclose(f["gnss/lat_rad"][:], fx.lat, rtol=2e-16)  # rad -> deg -> rad
        np.testing.assert_array_equal(f["gnss/h_m"][:], fx.h)
        np.testing.assert_array_equal(f["gnss/v_n"][:], fx.v_n)
        np.testing.assert_array_equal(f["gnss/sigma_pos_n"][:], fx.sigma_pos_n)
        np.testing.assert_array_equal(f["gnss/sigma_vel_n"][:], fx.sigma_vel_n)
        r = src["ref"]
        np.testing.assert_array_equal(f["reference/time_s"][:], r["time_s"])
        np.testing.assert_allclose(f["reference/lon_rad"][:], r["lon_rad"], rtol=2e-16)
        np.testing.assert_array_equal(f["reference/v_n"][:], r["v_n"])
        np.testing.assert_allclose(f["reference/q_nb"][:], r["q_nb"], rtol=0, atol=3e-16)  # renormalized
        assert f["reference"].attrs["label"] == "truth (flightnav simulation)"


# --------------------------------------------------------------------------------------------
# csv: golden files through mappings, and bad mappings
# --------------------------------------------------------------------------------------------

RATE_MAP = """
time_system = "seconds since power-on"
[imu]
file = "log.csv"
frame = "FRD"
rate_hz = 100
time = { column = "t_ms", unit = "ms" }
gyro = { columns = ["gx", "gy", "gz"], unit = "deg/s" }
acc = { columns = ["ax", "ay", "az"], unit = "g" }

[gnss]
file = "log.csv"
time = { column = "t_ms", unit = "ms" }
lat = { column = "lat", unit = "deg" }
lon = { column = "lon", unit = "deg" }
h = { column = "alt", unit = "m" }
velocity = { columns = ["vn", "ve", "vd"], unit = "m/s", frame = "NED" }
sigma_pos = { columns = ["eph", "eph", "epv"], unit = "m", frame = "NED" }

[reference]
file = "ref.csv"
label = "post-processed INS"
time = { column = "t_ms", unit = "ms" }
lat = { column = "lat", unit = "rad" }
lon = { column = "lon", unit = "rad" }
h = { column = "h", unit = "m" }
velocity = { columns = ["ve", "vn", "vu"], unit = "m/s", frame = "ENU" }
attitude = { kind = "euler", columns = ["roll", "pitch", "yaw"], unit = "deg" }

[baro]
file = "baro.csv"
time = { column = "t_ms", unit = "ms" }
h = { column = "baro_m", unit = "m" }
"""


def _csv_log(d: Path) -> tuple[np.ndarray, np.ndarray]:
    """A shared IMU + GNSS log (rates, FRD, milliseconds; GNSS rows fill the IMU columns' blanks)."""
    rng = np.random.default_rng(7)
    t_ms = 1000.0 + 10.0 * np.arange(1, 21)
    t_ms[7] += 3.0  # a jittered sample: its interval is 13 ms, the next 7 ms
    gyro = rng.normal(size=(20, 3))
    acc = rng.normal(size=(20, 3)) * 0.01 + [0, 0, -1]
    lines = ['"t_ms","gx","gy","gz","ax","ay","az","lat","lon","alt","vn","ve","vd","eph","epv"']
    for k in range(20):
        lines.append(",".join(repr(float(v)) for v in [t_ms[k], *gyro[k], *acc[k]]) + ",,,,,,,,")
        if k % 10 == 4:  # a fix between two IMU rows; its velocity left empty at the first
            vel = ",,," if k == 4 else "1.5,-2.5,0.25,"
            lines.append(f"{float(t_ms[k]) + 5.0!r},,,,,,,30.5,114.25,21.5,{vel}2.0,3.0")
    (d / "log.csv").write_text("\n".join(lines) + "\n")
    (d / "ref.csv").write_text("t_ms,lat,lon,h,ve,vn,vu,roll,pitch,yaw\n"
                               f"1000,{math.radians(30.5)!r},{math.radians(114.25)!r},21,1,2,3,0,0,90\n"
                               f"1010,{math.radians(30.5)!r},{math.radians(114.25)!r},21,1,2,3,30,0,0\n")
    (d / "baro.csv").write_text("t_ms,baro_m\n1000,20\n1100,21\n")
    (d / "map.toml").write_text(RATE_MAP)
    return t_ms, np.hstack([gyro, acc])


def test_csv_rates_frames_units_and_a_shared_file_through_a_mapping(tmp_path, capsys):
    t_ms, raw = _csv_log(tmp_path)
    out = _import(capsys, "csv", tmp_path / "log.csv", tmp_path / "ref.csv", tmp_path / "baro.csv",
                  "--mapping", tmp_path / "map.toml", "-o", tmp_path / "m.h5")
    assert "rates" in out and "FRD" in out and "gnss: 2 of" in out
    t = t_ms * 1e-3
    interval = np.concatenate([[0.01], np.diff(t)])[:, None]  # first row: the nominal 1/100 s
    frd_to_rfu = lambda a: np.column_stack([a[:, 1], a[:, 0], -a[:, 2]])  # noqa: E731
    with h5py.File(tmp_path / "m.h5") as f:
        assert f.attrs["source_time_system"] == "seconds since power-on" and float(f.attrs["imu_rate_hz"]) == 100.0
        origin = float(f.attrs["source_time_origin_s"])
        np.testing.assert_allclose(origin, t[0] - 0.01, rtol=1e-15)
        np.testing.assert_allclose(f["imu/time_s"][:] + origin, t, rtol=1e-15)
        np.testing.assert_allclose(f["imu/dtheta_b"][:], frd_to_rfu(raw[:, :3] * DEG * interval), rtol=1e-12)
        np.testing.assert_allclose(f["imu/dv_b"][:], frd_to_rfu(raw[:, 3:] * G0 * interval), rtol=1e-12)
        np.testing.assert_allclose(f["gnss/time_s"][:] + origin, t[[4, 14]] + 0.005, rtol=1e-15)
        assert np.isnan(f["gnss/v_n"][0]).all()  # left empty: unknown
        np.testing.assert_array_equal(f["gnss/v_n"][1], [-2.5, 1.5, -0.25])  # N E D -> E N U
        np.testing.assert_array_equal(f["gnss/sigma_pos_n"][:], [[2.0, 2.0, 3.0]] * 2)
        np.testing.assert_allclose(f["gnss/lat_rad"][:], math.radians(30.5), rtol=1e-15)
        np.testing.assert_array_equal(f["reference/lat_rad"][:], math.radians(30.5))
        C = q_to_dcm(f["reference/q_nb"][:])
        np.testing.assert_array_equal(f["baro/h_m"][:], [20.0, 21.0])
        assert f["reference"].attrs["label"] == "post-processed INS"
    np.testing.assert_allclose(C[0] @ [0, 1, 0], [1, 0, 0], atol=1e-15)  # yaw 90: the nose east
    np.testing.assert_allclose(C[1] @ [1, 0, 0], [math.cos(30 * DEG), 0, -math.sin(30 * DEG)], atol=1e-15)


def test_csv_body_frame_flu_and_ned_frd_quaternions(tmp_path, capsys):
    (tmp_path / "imu.csv").write_text("t,wx,wy,wz,fx,fy,fz\n" + "".join(
        f"{0.01 * k},0.1,0.2,0.3,1,2,3\n" for k in range(1, 6)))
    # q_ned_frd of yaw 90 deg (a quarter turn about down): w = cos 45, z = sin 45
    c = math.cos(math.pi / 4)
    (tmp_path / "ref.csv").write_text(f"t,lat,lon,h,vn,ve,vd,qw,qx,qy,qz\n0,30,114,10,1,2,3,{c!r},0,0,{c!r}\n")
    (tmp_path / "m.toml").write_text("""
[imu]
file = "imu.csv"
frame = "FLU"
time = { column = "t", unit = "s" }
dtheta = { columns = ["wx", "wy", "wz"], unit = "rad" }
dv = { columns = ["fx", "fy", "fz"], unit = "m/s" }
[reference]
file = "ref.csv"
label = "vehicle EKF"
time = { column = "t", unit = "s" }
lat = { column = "lat", unit = "deg" }
lon = { column = "lon", unit = "deg" }
h = { column = "h", unit = "m" }
velocity = { columns = ["vn", "ve", "vd"], unit = "m/s", frame = "NED" }
attitude = { kind = "quaternion", columns = ["qw", "qx", "qy", "qz"], frame = "ned-frd" }
""")
    _import(capsys, "csv", tmp_path / "imu.csv", tmp_path / "ref.csv", "--mapping", tmp_path / "m.toml", "-o", tmp_path / "q.h5")
    with h5py.File(tmp_path / "q.h5") as f:
        np.testing.assert_array_equal(f["imu/dtheta_b"][0], [-0.2, 0.1, 0.3])  # FLU -> RFU: right = -left
        np.testing.assert_array_equal(f["imu/dv_b"][0], [-2.0, 1.0, 3.0])
        np.testing.assert_array_equal(f["reference/v_n"][0], [2.0, 1.0, -3.0])
        C = q_to_dcm(f["reference/q_nb"][:])[0]
    np.testing.assert_allclose(C @ [0, 1, 0], [1, 0, 0], atol=1e-15)  # the nose east


def test_bad_mappings_and_csv_rows_are_one_line_naming_the_key_or_line(tmp_path, capsys):
    _csv_log(tmp_path)
    files = [tmp_path / n for n in ("log.csv", "ref.csv", "baro.csv")]
    out = tmp_path / "x.h5"

    def bad(mapping_text, *words, extra=()):
        (tmp_path / "bad.toml").write_text(mapping_text)
        err = _cli(capsys, "import", "csv", *files, *extra, "--mapping", tmp_path / "bad.toml", "-o", out)
        assert all(w in err for w in words), (words, err)

    bad(RATE_MAP.replace('frame = "FRD"', 'frme = "FRD"'), "bad.toml: imu.frme: unknown key", "did you mean 'frame'?")
    bad(RATE_MAP.replace('unit = "deg/s"', "unit = 5"), "imu.gyro.unit: must be a string", "'rad/s'")
    bad(RATE_MAP.replace('unit = "deg/s"', 'unit = "rpm"'), "imu.gyro.unit: 'rpm' not allowed", "'deg/s'")
    bad(RATE_MAP.replace('"gz"', '"gzz"'), "imu.gyro.columns: column 'gzz' is not in the header of log.csv", "correct the name")
    bad(RATE_MAP.replace('lat = { column = "lat", unit = "deg" }', 'lat = { column = "lat", unit = "rad" }', 1),
        "gnss.lat.unit: latitudes reach 30.5 rad", "deg against rad")
    bad(RATE_MAP.replace("[imu]", "[imus]"), "bad.toml: imus: unknown key")
    bad(RATE_MAP.replace('acc = { columns = ["ax", "ay", "az"], unit = "g" }',
                         'acc = { columns = ["ax", "ay", "az"], unit = "g" }\ndv = { columns = ["ax", "ay", "az"], unit = "m/s" }'),
        "give either increments (dtheta and dv) or rates (gyro and acc)")
    bad(RATE_MAP.replace('label = "post-processed INS"\n', ""), "reference.label: required")
    bad(RATE_MAP.replace('file = "baro.csv"', "file = 3"), "baro.file: must be a string")
    (tmp_path / "stray.csv").write_text("a\n1\n")
    bad(RATE_MAP, "stray.csv: no group of bad.toml reads it", extra=[tmp_path / "stray.csv"])
    # rows: a NaN in the IMU, a GNSS row with only some of its columns
    text = (tmp_path / "log.csv").read_text().splitlines()
    fields = text[3].split(",")
    fields[2] = "nan"
    text[3] = ",".join(fields)
    (tmp_path / "log.csv").write_text("\n".join(text) + "\n")
    bad(RATE_MAP, "log.csv: line 4: column 'gy' (imu) is not a number")
    _csv_log(tmp_path)
    text = (tmp_path / "log.csv").read_text().replace(",30.5,114.25,21.5,", ",30.5,,21.5,", 1)
    (tmp_path / "log.csv").write_text(text)
    bad(RATE_MAP, "log.csv: line 7: no number in column 'lon' (gnss)")
    err = _cli(capsys, "import", "csv", *files, "-o", out)
    assert "csv needs --mapping" in err
    assert not out.exists()
