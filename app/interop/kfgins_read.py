"""KF-GINS dataset import: its IMU, GNSS and reference text files (and ``kf-gins.yaml``) as a measured flight.

The formats are KF-GINS's own (i2Nav-WHU/KF-GINS: ``src/fileio/imufileloader.h``,
``src/fileio/gnssfileloader.h``, ``src/fileio/fileloader.cc`` -- numbers separated by spaces,
tabs or commas --, ``src/kf_gins.cpp`` for the yaml keys and the 11-column navigation result,
``dataset/kf-gins.yaml``); docs/interop.md has the column tables. Frames are converted here, once:
body Forward-Right-Down -> Right-Forward-Up, navigation North-East-Down -> East-North-Up (the
same permutation ``[y, x, -z]``), ZYX Euler angles -> ``q_nb``; degrees -> rad. Times stay GPS
seconds of week (:func:`flightnav.app.flightfile.write_measured` moves time 0 to the start).

SOURCE may be a ``kf-gins.yaml`` (its ``imupath`` and ``gnsspath``; a ``.nav`` beside it is the
reference), a directory (its ``kf-gins.yaml``, else its ``.txt`` / ``.nav`` files) or the files
themselves, told apart by their column count (IMU 7, GNSS 7 or 13, reference 11) and, for 7
columns, by their content. The yaml (SOURCE or ``--config``) also gives the IMU noise model
(``imunoise`` -> a flightnav IMU spec, :func:`noise_model_toml`), the nominal rate
(``imudatarate``) and the antenna lever arm (noted: flightnav's filter has none).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numba import njit

from flightnav.nav.tomlcheck import Checker, ConfigError

from ..flightfile.measured import GnssRecord, ImuRecord, MeasuredLog, ReferenceRecord
from .common import LogError, rfu_to_frd
from .kfgins import MGAL
from .textread import TextTableError, data_line, load_numbers

__all__ = ["read", "REFERENCE_LABEL", "noise_model_toml", "classify", "q_nb_from_ned_euler_fast"]

#: What an imported ``.nav`` is called in the flight file.
REFERENCE_LABEL = "KF-GINS reference (.nav)"
#: KF-GINS treats an IMU interval of this length or more as a gap and uses 1/rate instead, s.
KFGINS_GAP_S = 0.1
#: A 7-column file whose columns 2-4 all stay below this is an IMU (angle increments, rad).
IMU_ANGLE_MAX_RAD = 0.5

_YAML_NAMES = ("kf-gins.yaml", "kf-gins.yml")
#: Text files of a folder that are no input: KF-GINS's own outputs besides its .nav result, a readme.
_NOT_DATA = ("kf_gins_imu_err.txt", "kf_gins_std.txt", "readme.txt")
_DEG = math.pi / 180.0


class _YamlError(ConfigError):
    """A kf-gins.yaml key that cannot be used (the checker's one line)."""


# --------------------------------------------------------------------------------------------
# Files: which is which
# --------------------------------------------------------------------------------------------


def _table(path: Path, what: str) -> np.ndarray:
    """A KF-GINS text table: numbers separated by spaces, tabs or commas (its FileLoader's
    ``ByAnyChar(", \\t")``, empty fields skipped)."""
    try:
        a = load_numbers(path, fix=f"KF-GINS {what} files hold numbers only, the same count on every line")
    except TextTableError as exc:
        raise LogError(str(exc)) from None
    if a.size == 0:
        raise LogError(f"{path}: holds no numbers; give the log's {what} file")
    return a


def classify(a: np.ndarray) -> str | None:
    """What a KF-GINS table is by its shape and content: ``"imu"``, ``"gnss"``, ``"reference"``,
    ``"ambiguous"`` (7 columns that fit both) or None (no KF-GINS layout)."""
    k = a.shape[1]
    if k == 11:
        return "reference"
    if k == 13:
        return "gnss"
    if k != 7:
        return None
    sample = a[:: max(1, len(a) // 20000)]  # the content, from 20,000 rows spread over the file
    finite = sample[np.isfinite(sample).all(axis=1)]
    if len(finite) == 0:
        return None
    imu = bool(np.all(np.abs(finite[:, 1:4]) < IMU_ANGLE_MAX_RAD))
    gnss = bool(np.all(np.abs(finite[:, 1]) <= 90.0) and np.all(np.abs(finite[:, 2]) <= 360.0)
                and np.all(finite[:, 4:7] > 0.0))
    if imu and gnss:
        return "ambiguous"
    return "imu" if imu else "gnss" if gnss else None


def _pick_nav(folder: Path) -> Path | None:
    """The reference ``.nav`` of a folder: the only one, or the only one named truth/ref."""
    navs = sorted(p for p in folder.glob("*.nav") if p.is_file())
    if len(navs) <= 1:
        return navs[0] if navs else None
    named = [p for p in navs if "truth" in p.name.lower() or "ref" in p.name.lower()]
    if len(named) == 1:
        return named[0]
    raise LogError(f"{folder}: holds several .nav files ({', '.join(p.name for p in navs)}); "
                   "give the reference as a SOURCE: flightnav import kf-gins kf-gins.yaml REFERENCE.nav -o ...")


def _yaml_in(folder: Path) -> Path | None:
    for name in _YAML_NAMES:
        if (folder / name).is_file():
            return folder / name
    ymls = sorted([*folder.glob("*.yaml"), *folder.glob("*.yml")])
    return ymls[0] if len(ymls) == 1 else None


def _resolve(yaml_path: Path, key: str, value: str, notes: list) -> Path:
    """A path of the yaml: beside the yaml, else from the current directory (KF-GINS's own
    reading), else its file name beside the yaml."""
    p = Path(value)
    tries = [p] if p.is_absolute() else [yaml_path.parent / p, p, yaml_path.parent / p.name]
    for i, c in enumerate(tries):
        if c.is_file():
            if i:
                notes.append(f"{yaml_path.name}: {key} {value!r} found as {c}")
            return c
    raise LogError(f"{yaml_path}: {key} {value!r}: no such file (looked for {', '.join(str(c) for c in tries)}); "
                   f"correct {key} or give the file as a SOURCE")


# --------------------------------------------------------------------------------------------
# kf-gins.yaml
# --------------------------------------------------------------------------------------------


def _load_yaml(path: Path) -> dict:
    import yaml

    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise LogError(f"{path}: not UTF-8 text (byte {exc.start}); give KF-GINS's yaml configuration") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot be read ({exc.strerror or exc}); check the path") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}: " if mark is not None else ""
        what = " ".join(str(getattr(exc, "problem", None) or exc).split())
        raise LogError(f"{path}: {where}YAML syntax error: {what}; fix the file (KF-GINS's dataset/kf-gins.yaml "
                       "shows the layout)") from None
    if not isinstance(data, dict):
        raise LogError(f"{path}: not a KF-GINS configuration (a YAML mapping with imupath, gnsspath, imunoise...); "
                       "give KF-GINS's kf-gins.yaml")
    return data


def _vec3(ck: Checker, key: str, value, lo: float = -math.inf) -> np.ndarray:
    if not (isinstance(value, list) and len(value) == 3):
        ck.fail(key, f"must be a list of 3 numbers ([x, y, z]), got {value!r}")
    return np.array([ck.number(f"{key}[{i}]", v, lo) for i, v in enumerate(value)])


def _config(path: Path, data: dict, need_noise: bool) -> dict:
    """The keys flightnav uses, checked: ``imunoise`` (SI-free, KF-GINS units, FRD), ``rate``, ``antlever``."""
    ck = Checker(str(path), _YamlError)
    out = {}
    try:
        if "imunoise" in data:
            sec = ck.section(data, "imunoise")
            sec.keys(("arw", "vrw", "gbstd", "abstd", "gsstd", "asstd", "corrtime"))
            noise = {}
            for k in ("arw", "vrw", "gbstd", "abstd"):
                if k not in sec:
                    sec.fail(k, "required (3 numbers per FRD axis, KF-GINS units)")
                noise[k] = _vec3(ck, sec.key(k), sec[k], 0.0)
            for k in ("gsstd", "asstd"):
                if k in sec:
                    noise[k] = _vec3(ck, sec.key(k), sec[k], 0.0)
            noise["corrtime"] = sec.number("corrtime", 0.0, lo_open=True)
            out["imunoise"] = noise
        elif need_noise:
            ck.fail("imunoise", "required in --config (arw, vrw, gbstd, abstd, gsstd, asstd, corrtime: the IMU noise)")
        if "imudatarate" in data:
            out["rate"] = ck.number("imudatarate", data["imudatarate"], 0.0, lo_open=True)
        if "imudatalen" in data:
            out["imudatalen"] = ck.integer("imudatalen", data["imudatalen"], 7)
        if "antlever" in data:
            out["antlever"] = _vec3(ck, "antlever", data["antlever"])
        if "initpos" in data:
            pos = _vec3(ck, "initpos", data["initpos"])
            out["initpos"] = ck.number("initpos[0]", pos[0], -90.0, 90.0), float(pos[1])
        for k in ("starttime", "endtime"):
            if k in data:
                out[k] = ck.number(k, data[k])
        for k in ("imupath", "gnsspath"):
            if k in data:
                out[k] = ck.string(k, data[k])
    except _YamlError as exc:
        raise LogError(f"{exc}; see KF-GINS's dataset/kf-gins.yaml") from None
    return out


def _num(x: float) -> str:
    """A TOML float that reads back as the same double."""
    x = float(x)
    return repr(x) if math.isfinite(x) else ("inf" if x > 0 else "-inf" if x < 0 else "nan")


def _rfu(v) -> str:
    """A KF-GINS per-FRD-axis triple as a TOML list per RFU axis (sigmas: no sign)."""
    return "[" + ", ".join(_num(x) for x in np.abs(rfu_to_frd(np.asarray(v, float)))) + "]"


def noise_model_toml(noise: dict, source: str) -> str:
    """A flightnav IMU spec (TOML, docs/sensors.md) for KF-GINS's ``imunoise`` (its units, per FRD axis).

    ``arw`` (deg/sqrt(h)) and ``vrw`` (m/s/sqrt(h)) are the white noises; ``gbstd`` (deg/h) and
    ``abstd`` (mGal) are KF-GINS's bias states, first-order Gauss-Markov processes of that sigma
    and of the one ``corrtime`` (h): they become flightnav's Markov biases with the same sigma and
    that time for the gyros and the accelerometers both (no fixed or turn-on part), which
    flightnav's filter (``sensor_model = "markov"``) models exactly as KF-GINS does.
    ``gsstd``/``asstd`` (scale-factor sigmas) have no flightnav key: its filter has no
    scale-factor states, and its spec's scale keys are fixed errors, not sigmas.
    """
    tau_h = float(noise["corrtime"])
    lines = [
        f"# IMU noise model read by flightnav import from {source} (KF-GINS imunoise, per FRD axis;",
        "# here per Right-Forward-Up axis: x_RFU = y_FRD, y_RFU = x_FRD, z_RFU = z_FRD, sigmas without sign).",
        "# gbstd and abstd are KF-GINS's bias states, Gauss-Markov with the one corrtime: flightnav's Markov",
        "# biases of that sigma and time, for the gyros and the accelerometers both.",
    ]
    for k in ("gsstd", "asstd"):
        if k in noise:
            lines.append(f"# {k} {list(map(float, noise[k]))} ppm not kept: flightnav's filter has no scale-factor states.")
    lines += [
        'name = "kf-gins"',
        f'description = "KF-GINS imunoise of {source}: arw, vrw, gbstd, abstd, corrtime {_num(tau_h)} h"',
        f"gyro_arw_deg_sqrt_h = {_rfu(noise['arw'])}",
        f"gyro_markov_sigma_deg_h = {_rfu(noise['gbstd'])}",
        f"gyro_markov_tau_h = {_num(tau_h)}",
        f"acc_vrw_m_s_sqrt_h = {_rfu(noise['vrw'])}",
        f"acc_markov_sigma_m_s2 = {_rfu(np.asarray(noise['abstd'], float) * MGAL)}",
        f"acc_markov_tau_h = {_num(tau_h)}",
    ]
    return "\n".join(lines) + "\n"


def _check_model(text: str, source: str) -> None:
    """The spec loader must accept the model (a bad value is the config's, one line)."""
    import tomllib

    from flightnav.nav.sensors import ImuSpec, SensorSpecError

    try:
        ImuSpec.from_mapping(tomllib.loads(text), source=source)
    except SensorSpecError as exc:
        raise LogError(f"{source}: imunoise gives no usable IMU model ({exc}); correct imunoise") from None


# --------------------------------------------------------------------------------------------
# Converting the tables
# --------------------------------------------------------------------------------------------


def _check_rows(path: Path, a: np.ndarray, what: str, tcol: int = 0) -> None:
    """Every number finite, the times (column ``tcol``) increasing; else one line naming the file line."""
    bad = ~np.isfinite(a).all(axis=1)
    if bad.any():
        r = int(np.argmax(bad))
        raise LogError(f"{path}: line {data_line(path, r)}: not a number (NaN or inf) in the {what}; "
                       "remove or repair that line")
    t = a[:, tcol]
    d = np.diff(t)
    if (d <= 0).any():
        r = int(np.argmax(d <= 0)) + 1
        raise LogError(f"{path}: line {data_line(path, r)}: time {t[r]:.6f} s does not follow {t[r - 1]:.6f} s; "
                       "the times must increase: sort the file or remove the repeated lines")


def _check_latlon(path: Path, lat_deg, lon_deg, evidence) -> None:
    """Latitudes and longitudes in degrees, not radians; ``evidence``: (lat, lon deg, what) known in degrees."""
    bad = np.abs(lat_deg) > 90.0
    if bad.any():
        r = int(np.argmax(bad))
        raise LogError(f"{path}: line {data_line(path, r)}: latitude {lat_deg[r]:g} deg is outside +-90; column 2 must "
                       "be the latitude in degrees (KF-GINS's column order: time, lat, lon, h, ...)")
    if np.abs(lat_deg).max() > math.pi / 2 or np.abs(lon_deg).max() > math.pi:
        return
    lat0, lon0 = float(lat_deg[0]), float(lon_deg[0])
    for elat, elon, what in evidence:
        if abs(lat0 - elat) < 0.5 and abs(lon0 - elon) < 0.5:
            return  # degrees, and really within 1.6 deg of lat 0, lon 0
        if abs(lat0 / _DEG - elat) < 0.5 and abs((lon0 / _DEG - elon + 180.0) % 360.0 - 180.0) < 0.5:
            raise LogError(f"{path}: latitudes and longitudes are in radians ({lat0:.6f}, {lon0:.6f} read as degrees, while "
                           f"{what} says {elat:.6f}, {elon:.6f} deg); KF-GINS files hold degrees: convert columns 2-3 "
                           "(deg = rad * 180/pi)")
    raise LogError(f"{path}: every position lies within 1.6 deg of lat 0, lon 0 ({lat0:.6f}, {lon0:.6f}): they look like "
                   "radians; KF-GINS files hold degrees: convert columns 2-3 (deg = rad * 180/pi), or, if the log really "
                   "is there, give its kf-gins.yaml (initpos) or reference .nav to confirm")


@njit(cache=True)
def _ned_euler_q(roll, pitch, yaw, scale, q):
    n = roll.shape[0]
    for i in range(n):
        hr, hp, hy = 0.5 * scale * roll[i], 0.5 * scale * pitch[i], 0.5 * scale * yaw[i]
        cr, sr, cp, sp, cy, sy = math.cos(hr), math.sin(hr), math.cos(hp), math.sin(hp), math.cos(hy), math.sin(hy)
        w = cr * cp * cy + sr * sp * sy
        x = sr * cp * cy - cr * sp * sy
        y = cr * sp * cy + sr * cp * sy
        z = cr * cp * sy - sr * sp * cy
        s = -1.0 if w < 0.0 else 1.0
        q[i, 0], q[i, 1], q[i, 2], q[i, 3] = s * w, s * y, s * x, -s * z


def q_nb_from_ned_euler_fast(roll, pitch, yaw, scale: float = 1.0) -> np.ndarray:
    """flightnav's ENU/RFU ``q_nb`` (N, 4), ``w >= 0``, from NED/FRD ZYX Euler angles (rad, or
    degrees with ``scale = pi/180``): the closed form of :func:`.common.q_nb_from_ned_euler`, the
    same rotation, in one compiled pass (millions of rows, no temporaries). The ZYX quaternion of
    ``C_ned_frd = Rz(yaw) Ry(pitch) Rx(roll)``, then the frame change ``T C T`` (``T``, a half turn
    about (1, 1, 0)/sqrt(2)), which maps its vector part ``[x, y, z]`` to ``[y, x, -z]``."""
    r, p, y = np.broadcast_arrays(*(np.atleast_1d(np.asarray(v, float)) for v in (roll, pitch, yaw)))
    q = np.empty((r.shape[0], 4))
    _ned_euler_q(r, p, y, float(scale), q)
    return q


def _swap(a) -> np.ndarray:
    """NED/FRD (n, 3) -> ENU/RFU: ``[y, x, -z]`` (:func:`.common.rfu_to_frd`, written into one new array)."""
    out = np.empty((a.shape[0], 3))
    out[:, 0] = a[:, 1]
    out[:, 1] = a[:, 0]
    np.negative(a[:, 2], out=out[:, 2])
    return out


def _imu(path: Path, a: np.ndarray, rate_hz, notes: list) -> ImuRecord:
    if a.shape[1] > 7:
        notes.append(f"{path.name}: {a.shape[1]} columns: the first 7 read (time, dtheta, dv), the rest ignored")
    a = a[:, :7]
    _check_rows(path, a, "IMU")
    t = a[:, 0]
    if len(t) > 1:
        dt = np.diff(t)
        gaps = dt >= KFGINS_GAP_S
        if gaps.any():
            notes.append(f"IMU times kept as recorded: {int(gaps.sum())} intervals of {KFGINS_GAP_S:g} s or more (longest "
                         f"{dt.max():.3f} s at {t[int(np.argmax(dt))]:.3f} s), which KF-GINS would replace by 1/rate; "
                         "replay integrates the real intervals and reports the gaps")
        else:
            notes.append(f"IMU times kept as recorded (no interval of {KFGINS_GAP_S:g} s or more, which KF-GINS would "
                         "replace by 1/rate)")
    return ImuRecord(t_s=t.copy(), dtheta_b=_swap(a[:, 1:4]), dv_b=_swap(a[:, 4:7]), rate_hz=rate_hz)


def _gnss(path: Path, a: np.ndarray, evidence, notes: list) -> GnssRecord:
    _check_rows(path, a, "GNSS fixes")
    _check_latlon(path, a[:, 1], a[:, 2], evidence)
    g = GnssRecord(t_s=a[:, 0].copy(), lat_rad=np.radians(a[:, 1]), lon_rad=np.radians(a[:, 2]), h_m=a[:, 3].copy())
    if a.shape[1] == 13:
        g.v_n = _swap(a[:, 4:7])
        g.sigma_pos_n = np.abs(_swap(a[:, 7:10]))
        g.sigma_vel_n = np.abs(_swap(a[:, 10:13]))
        notes.append(f"{path.name}: 13 columns: position, velocity N E D and their sigmas")
    else:
        g.sigma_pos_n = np.abs(_swap(a[:, 4:7]))
        notes.append(f"{path.name}: 7 columns: position and its sigmas, no velocity")
    return g


def _reference(path: Path, a: np.ndarray, evidence) -> tuple[ReferenceRecord, int]:
    _check_rows(path, a, "reference", tcol=1)
    _check_latlon(path, a[:, 2], a[:, 3], evidence)
    weeks = a[:, 0]
    week = int(weeks[0]) if weeks[0] > 0 and float(weeks[0]).is_integer() else -1
    q = q_nb_from_ned_euler_fast(a[:, 8], a[:, 9], a[:, 10], _DEG)
    ref = ReferenceRecord(t_s=a[:, 1].copy(), lat_rad=np.radians(a[:, 2]), lon_rad=np.radians(a[:, 3]), h_m=a[:, 4].copy(),
                          v_n=_swap(a[:, 5:8]), q_nb=q, label=REFERENCE_LABEL)
    return ref, week


# --------------------------------------------------------------------------------------------
# read
# --------------------------------------------------------------------------------------------


def _gather(sources) -> tuple[Path | None, list[Path], list[str]]:
    """``(yaml, data files, notes)`` from the SOURCE paths."""
    yaml_path, files, notes = None, [], []

    def take_yaml(p: Path) -> None:
        nonlocal yaml_path
        if yaml_path is not None and yaml_path.resolve() != p.resolve():
            raise LogError(f"{p}: a second KF-GINS configuration besides {yaml_path}; give one (the other as --config)")
        yaml_path = p

    for p in map(Path, sources):
        if p.is_dir():
            y = _yaml_in(p)
            if y is not None:
                take_yaml(y)
                continue
            found = sorted(q for q in p.glob("*.txt") if q.is_file() and q.name.lower() not in _NOT_DATA)
            nav = _pick_nav(p)
            found += [nav] if nav is not None else []
            if not found:
                raise LogError(f"{p}: holds no kf-gins.yaml and no .txt or .nav file; give the KF-GINS files or their folder")
            files += found
            notes.append(f"{p}: no kf-gins.yaml: its files told apart by their columns")
        elif p.suffix.lower() in (".yaml", ".yml"):
            take_yaml(p)
        elif not p.is_file():
            raise LogError(f"{p}: no such file or directory; check the path")
        else:
            files.append(p)
    return yaml_path, files, notes


def read(sources, *, config=None, mapping=None, rate_hz=None) -> MeasuredLog:
    """Read KF-GINS files (module docstring) as a :class:`MeasuredLog` (flightnav frames, SI, GPS seconds of week).

    Raises :class:`LogError` (one line naming the file, the problem and the fix).
    """
    if mapping is not None:
        raise LogError("--mapping is for csv; kf-gins reads its files by their columns (and a kf-gins.yaml)")
    yaml_path, files, notes = _gather(sources)
    cfg = _config(yaml_path, _load_yaml(yaml_path), False) if yaml_path is not None else {}
    role: dict[str, tuple[Path, np.ndarray]] = {}

    def assign(kind: str, p: Path, a: np.ndarray) -> None:
        if kind in role and role[kind][0].resolve() != p.resolve():
            raise LogError(f"{p}: a second {kind.upper() if kind != 'reference' else kind} file besides {role[kind][0]}; "
                           "give one")
        role[kind] = (p, a)

    if yaml_path is not None:
        for key, kind in (("imupath", "imu"), ("gnsspath", "gnss")):
            value = cfg.get(key, "")
            if value.strip():
                p = _resolve(yaml_path, key, value, notes)
                a = _table(p, kind.upper())
                if kind == "imu" and a.shape[1] < 7:
                    raise LogError(f"{p}: {a.shape[1]} columns; a KF-GINS IMU file has 7 (time, dtheta x y z, dv x y z)")
                if kind == "gnss" and a.shape[1] not in (7, 13):
                    raise LogError(f"{p}: {a.shape[1]} columns; a KF-GINS GNSS file has 7 (time, lat, lon, h, sigma N E D) "
                                   "or 13 (with velocity N E D and its sigmas)")
                assign(kind, p, a)
        if not any(Path(f).suffix.lower() == ".nav" for f in files):
            nav = _pick_nav(yaml_path.parent)
            if nav is not None:
                files.append(nav)
    for p in files:
        a = _table(p, "KF-GINS")
        kind = classify(a)
        if kind == "ambiguous":
            raise LogError(f"{p}: 7 columns that fit both an IMU file (angles below {IMU_ANGLE_MAX_RAD} rad) and a GNSS file "
                           "(lat, lon, h, positive sigmas); name it in a kf-gins.yaml (imupath or gnsspath)")
        if kind is None:
            raise LogError(f"{p}: {a.shape[1]} columns, no KF-GINS layout: IMU 7 (time, dtheta x y z rad, dv x y z m/s), "
                           "GNSS 7 (time, lat, lon, h, sigma N E D) or 13 (with velocity), reference .nav 11 "
                           "(week, time, lat, lon, h, v N E D, roll, pitch, yaw)"
                           + ("; a 7-column GNSS file's sigmas (columns 5-7) must be positive" if a.shape[1] == 7 else ""))
        assign(kind, p, a)
    if "imu" not in role:
        raise LogError("no KF-GINS IMU file among the sources (7 columns: time s, dtheta x y z rad, dv x y z m/s, FRD); "
                       "give it, or its kf-gins.yaml (imupath)")

    conf = cfg
    conf_path = yaml_path
    if config is not None:
        conf_path = Path(config)
        conf = {**cfg, **_config(conf_path, _load_yaml(conf_path), True)}  # --config's keys win
        if yaml_path is not None and conf_path.resolve() != yaml_path.resolve():
            notes.append(f"noise model and rate from --config {conf_path.name}, files from {yaml_path.name}")
    rate = rate_hz if rate_hz is not None else conf.get("rate")
    log = MeasuredLog(imu=_imu(*role["imu"], rate, notes), source_format="kf-gins", time_system="GPS seconds of week")
    evidence = []
    if "initpos" in conf:
        evidence.append((*conf["initpos"], f"{conf_path.name} initpos"))
    ref_a = role.get("reference")
    gnss_a = role.get("gnss")

    def first_pos(item, c_lat):
        if item is None:
            return []
        a = item[1]
        ok = np.isfinite(a[:, c_lat]).all() and (np.abs(a[:, c_lat]).max() > math.pi / 2 or np.abs(a[:, c_lat + 1]).max() > math.pi)
        return [(float(a[0, c_lat]), float(a[0, c_lat + 1]), item[0].name)] if ok else []

    if gnss_a is not None:
        log.gnss = _gnss(*gnss_a, evidence + first_pos(ref_a, 2), notes)
    else:
        notes.append("no GNSS file: the flight has no fixes")
    if ref_a is not None:
        log.reference, week = _reference(*ref_a, evidence + first_pos(gnss_a, 1))
        log.gps_week = week
        notes.append(f"reference: {ref_a[0].name}" + (f", GPS week {week}" if week >= 0 else
                                                       " (its week column is 0: GPS week unknown)"))
    if conf_path is not None and "imunoise" in conf:
        text = noise_model_toml(conf["imunoise"], conf_path.name)
        _check_model(text, conf_path.name)
        log.imu_model_toml = text
        log.imu_model_origin = f"KF-GINS imunoise of {conf_path.name}"
        notes.append(f"IMU noise model from {conf_path.name} imunoise: arw, vrw -> gyro_arw, acc_vrw; gbstd, abstd with the "
                     f"one corrtime {conf['imunoise']['corrtime']:g} h -> gyro_ and acc_markov_sigma and _tau (KF-GINS's "
                     "Gauss-Markov bias states); gsstd, asstd not kept (no scale-factor states)")
    elif conf_path is not None:
        notes.append(f"{conf_path.name} has no imunoise: no IMU noise model stored (replay --imu sets one)")
    lever = conf.get("antlever")
    if lever is not None and np.any(lever != 0.0):
        notes.append(f"antenna lever arm {list(map(float, lever))} m (FRD) in {conf_path.name}: flightnav's filter has no "
                     f"lever arm, the fixes are used at the IMU (an error of up to {float(np.linalg.norm(lever)):.3g} m)")
    t = log.imu.t_s
    start, end = conf.get("starttime", -math.inf), conf.get("endtime", -1.0)
    if start > t[0] + 1e-6 or 0 <= end < t[-1] - 1e-6:
        notes.append(f"the whole record imported ({conf_path.name} has KF-GINS process {start:.3f} s to "
                     f"{'the end' if end < 0 else f'{end:.3f} s'})")
    if "initpos" in conf:
        notes.append(f"{conf_path.name}'s initial state (initpos, initvel, initatt) not used: replay starts from the "
                     "reference, or aligns")
    if rate_hz is None and "rate" in conf:
        notes.append(f"nominal IMU rate {conf['rate']:g} Hz from {conf_path.name} imudatarate")
    log.notes = notes
    log.source_files = [p.name for p, _ in role.values()] + ([yaml_path.name] if yaml_path is not None else [])
    if config is not None and conf_path.name not in log.source_files:
        log.source_files.append(conf_path.name)
    return log
