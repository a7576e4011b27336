"""Sensor error models: IMU, BDII (BeiDou) receiver, barometric altimeter, initial errors.

The paper's eqs. 1-4 (PAPER.md): every gyro and accelerometer axis measures the truth plus a
constant bias, a first-order Gauss-Markov process and white noise. This module applies those
errors to the error-free IMU increments of a flight, makes GNSS position/velocity fixes and
barometric heights from the truth, and perturbs the initial navigation state. The format of
the TOML preset files, every parameter, the equations and the presets' numbers are in
``docs/sensors.md``.

Conventions (:mod:`nav`): SI inside (rad, m, s); unit suffixes only in names and in the TOML
files, where every key carries its unit and is converted here; **sensor error = measured -
true**; ENU navigation frame, Right-Forward-Up body frame.

Determinism. Every stateful model (:class:`ImuErrors`, :class:`GnssReceiver`,
:class:`BaroAltimeter`) owns its random streams, made from the ``rng`` argument (an ``int``
seed, a :class:`numpy.random.SeedSequence` or a :class:`numpy.random.Generator`; use
:func:`sensor_seed` to derive one per sensor from a scenario's master seed). The normal
deviates are drawn sample by sample in a fixed order, and the recursions carry their state
between calls, so a record processed in one block or in many blocks of any sizes gives
bit-identical results (the live loop feeds one sample at a time, replays millions).

Public API
----------
Specs (frozen dataclasses in SI, loaded from TOML presets or files):
    :class:`ImuSpec`, :class:`GnssSpec`, :class:`BaroSpec`, :class:`InitialErrorSpec`;
    :func:`load_imu_spec`, :func:`load_gnss_spec`, :func:`load_baro_spec`,
    :func:`load_initial_spec`, :func:`list_presets`; errors raise :class:`SensorSpecError`.
Models:
    :class:`ImuErrors` (``apply(dtheta_b, dv_b)``), :class:`GnssReceiver` (``process(t, lat,
    lon, h, v_n)`` -> :class:`GnssFixes`), :class:`BaroAltimeter` (``process(t, h)`` ->
    :class:`BaroSamples`), :func:`draw_initial_errors` -> :class:`InitialErrors` (``apply``).
Tools:
    :func:`sensor_seed`, :func:`allan_deviation`, unit constants (``DEG_H``, ``UG`` ...).

Sources: IEEE Std 952-1997 (Annex B/C: angle random walk, Allan variance of white noise and of
correlated noise); Titterton & Weston, *Strapdown Inertial Navigation Technology*, 2nd ed.,
§4.2 and §8 (sensor error models); Gelb, *Applied Optimal Estimation*, 1974, §3.8 (first-order
Gauss-Markov process and its exact discretization); Qin Yongyuan, *Inertial Navigation*, 2nd
ed., §9 and Yan Gongmin's PSINS (``imuerrset``, ``imuadderr``) for the error model of the paper.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import pathlib
import tomllib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from . import attitude as att
from . import earth

__all__ = [
    # errors, units, seeds
    "SensorSpecError",
    "DEG", "ARCMIN", "ARCSEC", "DEG_H", "DEG_SQRT_H", "G0", "MG", "UG",
    "sensor_seed",
    # specs and loaders
    "ImuSpec", "GnssSpec", "BaroSpec", "InitialErrorSpec",
    "load_imu_spec", "load_gnss_spec", "load_baro_spec", "load_initial_spec", "list_presets",
    # models
    "ImuErrors", "ImuTrueErrors",
    "GnssReceiver", "GnssFixes",
    "BaroAltimeter", "BaroSamples",
    "InitialErrors", "PerturbedState", "draw_initial_errors",
    # tools
    "allan_deviation",
]

# --------------------------------------------------------------------------------------------
# Units (SI value of one unit)
# --------------------------------------------------------------------------------------------

#: One degree, rad.
DEG = math.pi / 180.0
#: One arc minute, rad.
ARCMIN = DEG / 60.0
#: One arc second, rad.
ARCSEC = DEG / 3600.0
#: One degree per hour, rad/s.
DEG_H = DEG / 3600.0
#: One degree per root hour (angle random walk), rad/sqrt(s).
DEG_SQRT_H = DEG / 60.0
#: Standard gravity, m/s^2 (the unit ``g``; :data:`nav.earth.G0`).
G0 = earth.G0
#: One milli-g, m/s^2.
MG = 1e-3 * G0
#: One micro-g, m/s^2.
UG = 1e-6 * G0

#: Unit suffixes accepted in the TOML files, per quantity kind: suffix -> SI factor.
UNITS = {
    # gyro rate (bias, Markov sigma): SI rad/s
    "rate": {"rad_s": 1.0, "deg_s": DEG, "deg_h": DEG_H},
    # angle random walk = rate-noise density: SI rad/sqrt(s) = (rad/s)/sqrt(Hz)
    "arw": {"rad_sqrt_s": 1.0, "rad_s_sqrt_hz": 1.0, "deg_sqrt_s": DEG, "deg_s_sqrt_hz": DEG,
            "deg_sqrt_h": DEG_SQRT_H, "deg_h_sqrt_hz": DEG_H},
    # specific force (bias, Markov sigma): SI m/s^2
    "accel": {"m_s2": 1.0, "g": G0, "mg": MG, "ug": UG},
    # velocity random walk = acceleration-noise density: SI m/s/sqrt(s) = (m/s^2)/sqrt(Hz)
    "vrw": {"m_s_sqrt_s": 1.0, "m_s2_sqrt_hz": 1.0, "m_s_sqrt_h": 1.0 / 60.0,
            "ft_s_sqrt_h": 0.3048 / 60.0, "g_sqrt_hz": G0, "mg_sqrt_hz": MG, "ug_sqrt_hz": UG},
    "time": {"s": 1.0, "min": 60.0, "h": 3600.0},
    "ppm": {"ppm": 1.0},
    "length": {"m": 1.0, "ft": 0.3048},
    "speed": {"m_s": 1.0},
    "angle": {"rad": 1.0, "mrad": 1e-3, "deg": DEG, "arcmin": ARCMIN, "arcsec": ARCSEC},
    "freq": {"hz": 1.0},
}


class SensorSpecError(ValueError):
    """A sensor spec (TOML file or values) that cannot be used; the message is one line."""


# --------------------------------------------------------------------------------------------
# Random streams
# --------------------------------------------------------------------------------------------

#: Stream numbers of :func:`sensor_seed` (fixed: changing them changes every realization).
SENSOR_STREAMS = {"imu": 1, "gnss": 2, "baro": 3, "initial": 4}


def sensor_seed(seed: int, sensor: str) -> np.random.SeedSequence:
    """Independent, reproducible seed of one sensor from a scenario's master seed.

    Parameters
    ----------
    seed : int
        Master seed (>= 0), e.g. ``Scenario.seed``.
    sensor : {"imu", "gnss", "baro", "initial"}

    Returns
    -------
    numpy.random.SeedSequence
        ``SeedSequence([seed, stream])``: the sensors' noises are independent of each other and
        of anything else seeded with the plain master seed, and do not depend on the order in
        which the models are created.
    """
    if sensor not in SENSOR_STREAMS:
        raise ValueError(f"sensor_seed: unknown sensor {sensor!r}; allowed: {', '.join(SENSOR_STREAMS)}")
    return np.random.SeedSequence([int(seed), SENSOR_STREAMS[sensor]])


def _seed_sequence(rng) -> np.random.SeedSequence:
    if isinstance(rng, np.random.SeedSequence):
        return rng
    if isinstance(rng, np.random.Generator):
        # deterministic given the generator's state; consumes 4 draws of it
        return np.random.SeedSequence(rng.integers(0, 2**63, size=4, dtype=np.uint64).tolist())
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) and rng >= 0:
        return np.random.SeedSequence(int(rng))
    raise TypeError(f"rng must be a non-negative int seed, a numpy SeedSequence or Generator, not {rng!r}")


def _generator(ss: np.random.SeedSequence) -> np.random.Generator:
    # SFC64: the fastest of numpy's bit generators here (normals ~20% faster than PCG64),
    # statistically sound (numpy.random docs)
    return np.random.Generator(np.random.SFC64(ss))


# --------------------------------------------------------------------------------------------
# Spec machinery: parameters with units, TOML parsing, validation
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Param:
    field: str  # dataclass field (SI, suffix = SI unit)
    base: str  # TOML key without unit suffix
    kind: str  # key of UNITS
    shape: str  # "vec3" | "scalar" | "intervals"
    check: str  # "any" (finite) | "nonneg" | "tau" (> 0, inf allowed) | "positive" (finite > 0)
    doc: str


def _fmt_units(p: _Param) -> str:
    units = list(UNITS[p.kind])
    return f"{p.base}_{units[0]}" if len(units) == 1 else f"{p.base}_{{{','.join(units)}}}"


def _key_table(params) -> dict:
    table = {}
    for p in params:
        for unit, factor in UNITS[p.kind].items():
            key = f"{p.base}_{unit}"
            assert key not in table, key
            table[key] = (p, factor)
    return table


def _is_number(x) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def _describe(x) -> str:
    r = repr(x)
    return r if len(r) <= 40 else r[:37] + "..."


def _check_values(arr, p: _Param, where: str, shown=None):
    if p.check == "tau":
        bad = np.isnan(arr) | (arr <= 0.0)
        need = "> 0 (inf allowed)"
    else:
        bad = ~np.isfinite(arr)
        need = "finite"
        if p.check == "nonneg":
            bad |= arr < 0.0
            need = "finite and >= 0"
        elif p.check == "positive":
            bad |= arr <= 0.0
            need = "finite and > 0"
    if np.any(bad):
        shown = arr.tolist() if shown is None else shown
        raise SensorSpecError(f"{where}: {_describe(shown)} out of range; allowed: {need}")


def _convert_toml(value, p: _Param, factor: float, where: str):
    """TOML value -> SI float, (3,) array or intervals tuple (validated)."""
    if p.shape == "scalar":
        if not _is_number(value):
            raise SensorSpecError(f"{where}: {_describe(value)} is not a number; allowed: a number")
        arr = np.array(float(value))
    elif p.shape == "vec3":
        if _is_number(value):
            arr = np.full(3, float(value))
        elif isinstance(value, list) and len(value) == 3 and all(_is_number(v) for v in value):
            arr = np.array([float(v) for v in value])
        else:
            raise SensorSpecError(f"{where}: {_describe(value)} is not a number or a list of 3 numbers; "
                                  "allowed: a number (all axes) or [x, y, z]")
    else:  # intervals
        ok = isinstance(value, list) and all(
            isinstance(v, list) and len(v) == 2 and all(_is_number(u) for u in v) for v in value)
        if not ok:
            raise SensorSpecError(f"{where}: {_describe(value)} is not a list of [start, end] pairs; "
                                  "allowed: e.g. [[600, 720], [3000, 3300]]")
        arr = np.array(value, dtype=float).reshape(-1, 2)
    _check_values(arr, p, where, value)  # on the value as written (factors are positive)
    arr = arr * factor
    if p.shape == "scalar":
        return float(arr)
    if p.shape == "intervals":
        return _intervals(arr, where)
    return arr


def _intervals(arr, where: str) -> tuple:
    arr = np.asarray(arr, dtype=float).reshape(-1, 2)
    if np.any(~np.isfinite(arr)) or np.any(arr[:, 1] <= arr[:, 0]):
        raise SensorSpecError(f"{where}: {_describe(arr.tolist())} has an interval with end <= start; "
                              "allowed: [start, end] pairs with start < end, seconds")
    return tuple((float(a), float(b)) for a, b in arr)


def _normalize_field(value, p: _Param, owner: str):
    """Python value (SI) of a spec field -> validated float / read-only (3,) array / intervals."""
    where = f"{owner}: {p.field}"
    if p.shape == "intervals":
        try:
            arr = np.asarray(value if value is not None else [], dtype=float).reshape(-1, 2)
        except (TypeError, ValueError):
            raise SensorSpecError(f"{where}: {_describe(value)} is not a sequence of (start, end) pairs") from None
        return _intervals(arr, where)
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise SensorSpecError(f"{where}: {_describe(value)} is not a number") from None
    if p.shape == "scalar":
        if arr.shape != ():
            raise SensorSpecError(f"{where}: shape {arr.shape} given; allowed: a scalar")
        _check_values(arr, p, where)
        return float(arr)
    if arr.shape == ():
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise SensorSpecError(f"{where}: shape {arr.shape} given; allowed: a scalar or (3,)")
    _check_values(arr, p, where)
    arr.setflags(write=False)
    return arr


class _SpecBase:
    """Shared behaviour of the spec dataclasses (validation, dict view, TOML loading)."""

    _PARAMS: tuple = ()

    def __post_init__(self):
        owner = type(self).__name__
        for p in self._PARAMS:
            object.__setattr__(self, p.field, _normalize_field(getattr(self, p.field), p, owner))
        self._validate()

    def _validate(self):
        pass

    def as_dict(self) -> dict:
        """Field values in SI (floats, lists), plus ``name``/``description``/``source``; for records."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else (
                [list(iv) for iv in v] if isinstance(v, tuple) else v)
        return out

    @classmethod
    def from_mapping(cls, data: dict, source: str = "<dict>", name: str = ""):
        """Build a spec from a mapping with unit-suffixed keys, as in the TOML files.

        Parameters
        ----------
        data : dict
            Keys such as ``gyro_bias_deg_h``; ``name`` and ``description`` (strings) allowed.
        source : str
            Used in error messages (the file name).
        name : str
            Default name if ``data`` has none.

        Raises
        ------
        SensorSpecError
            One line naming the source and the key: unknown keys (with the allowed list), a
            parameter given twice in different units, wrong types, out-of-range values.
        """
        table = _key_table(cls._PARAMS)
        values = {}
        given = {}
        extra = {"name": name, "description": ""}
        for key, value in data.items():
            if key in ("name", "description"):
                if not isinstance(value, str):
                    raise SensorSpecError(f"{source}: {key}: {_describe(value)} is not a string; allowed: a string")
                extra[key] = value
                continue
            if key not in table:
                close = difflib.get_close_matches(key, list(table) + ["name", "description"], n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                allowed = ", ".join(["name", "description"] + [_fmt_units(p) for p in cls._PARAMS])
                raise SensorSpecError(f"{source}: {key}: unknown key{hint}; allowed: {allowed}")
            p, factor = table[key]
            if p.field in given:
                raise SensorSpecError(f"{source}: {key}: {p.base} already given as {given[p.field]}; "
                                      "allowed: one unit per parameter")
            given[p.field] = key
            values[p.field] = _convert_toml(value, p, factor, f"{source}: {key}")
        try:
            return cls(**values, **extra, source=source)
        except SensorSpecError as exc:
            msg = str(exc).removeprefix(f"{cls.__name__}: ")
            raise SensorSpecError(f"{source}: {msg}") from None


def _spec_field(default=0.0):
    return dataclasses.field(default=default)


# --------------------------------------------------------------------------------------------
# Loading presets and files
# --------------------------------------------------------------------------------------------

_KINDS = ("imu", "gnss", "baro", "initial")


def _preset_dir(kind: str) -> pathlib.Path:
    from flightnav.assets import path as asset_path

    return asset_path("sensors", kind)


def list_presets(kind: str) -> list[str]:
    """Names of the shipped presets of one sensor kind (``"imu"``, ``"gnss"``, ``"baro"``, ``"initial"``)."""
    if kind not in _KINDS:
        raise ValueError(f"list_presets: unknown kind {kind!r}; allowed: {', '.join(_KINDS)}")
    d = _preset_dir(kind)
    return sorted(p.stem for p in d.glob("*.toml")) if d.is_dir() else []


def _resolve(kind: str, name_or_path, base_dir) -> pathlib.Path:
    text = os.fspath(name_or_path)
    plain = isinstance(text, str) and "/" not in text and os.sep not in text and not text.endswith(".toml")
    if plain and text:
        preset = _preset_dir(kind) / f"{text}.toml"
        if preset.is_file():
            return preset
    p = pathlib.Path(text)
    if not p.is_absolute() and base_dir is not None:
        p = pathlib.Path(base_dir) / p
    if p.is_file():
        return p
    extra = ", off" if kind in ("gnss", "baro") else ""
    raise SensorSpecError(f"{kind} spec {text!r}: no such preset or file ({p.absolute()}); "
                          f"presets: {', '.join(list_presets(kind))}{extra}")


def _load(cls, kind: str, name_or_path, base_dir):
    if isinstance(name_or_path, cls):
        return name_or_path
    path = _resolve(kind, name_or_path, base_dir)
    source = path.name if path.parent == _preset_dir(kind) else str(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        msg = " ".join(str(exc).split())
        raise SensorSpecError(f"{source}: TOML syntax error: {msg}") from None
    except UnicodeDecodeError as exc:
        raise SensorSpecError(f"{source}: not UTF-8 text (byte {exc.start}); TOML files must be UTF-8: "
                              "save it as UTF-8") from None
    except OSError as exc:
        raise SensorSpecError(f"{source}: cannot read: {exc.strerror}") from None
    spec = cls.from_mapping(data, source=source, name=path.stem)
    return dataclasses.replace(spec, source=str(path))


def load_imu_spec(name_or_path, base_dir=None) -> "ImuSpec":
    """IMU spec from a preset name (``assets/sensors/imu/<name>.toml``) or a TOML file path.

    Parameters
    ----------
    name_or_path : str, os.PathLike or ImuSpec
        A plain name (no folder separator, no ``.toml``) is looked up among the presets first
        (:func:`list_presets`), then as a file; anything else is a file path. A spec instance
        is returned as is.
    base_dir : path, optional
        Folder that relative file paths are taken from (e.g. the scenario file's folder).

    Returns
    -------
    ImuSpec
        ``source`` is the resolved file path.

    Raises
    ------
    SensorSpecError
        One line: missing file (with the preset names), TOML syntax, unknown key (with the
        allowed keys), wrong type or value.
    """
    return _load(ImuSpec, "imu", name_or_path, base_dir)


def load_gnss_spec(name_or_path, base_dir=None) -> "GnssSpec | None":
    """GNSS (BDII) receiver spec, as :func:`load_imu_spec`; ``"off"`` (or ``None``) gives ``None``: no receiver."""
    if name_or_path is None or (isinstance(name_or_path, str) and name_or_path == "off"):
        return None
    return _load(GnssSpec, "gnss", name_or_path, base_dir)


def load_baro_spec(name_or_path, base_dir=None) -> "BaroSpec | None":
    """Barometric altimeter spec, as :func:`load_imu_spec`; ``"off"`` (or ``None``) gives ``None``."""
    if name_or_path is None or (isinstance(name_or_path, str) and name_or_path == "off"):
        return None
    return _load(BaroSpec, "baro", name_or_path, base_dir)


def load_initial_spec(name_or_path, base_dir=None) -> "InitialErrorSpec":
    """Initial navigation error spec, as :func:`load_imu_spec` (presets ``none``, ``paper``, ``default``)."""
    return _load(InitialErrorSpec, "initial", name_or_path, base_dir)


# --------------------------------------------------------------------------------------------
# IMU
# --------------------------------------------------------------------------------------------

_IMU_PARAMS = (
    _Param("gyro_bias_rad_s", "gyro_bias", "rate", "vec3", "any", "constant gyro bias (drift), fixed value"),
    _Param("gyro_bias_sigma_rad_s", "gyro_bias_sigma", "rate", "vec3", "nonneg",
           "1-sigma of a random constant gyro bias drawn once per run (turn-on bias)"),
    _Param("gyro_markov_sigma_rad_s", "gyro_markov_sigma", "rate", "vec3", "nonneg",
           "steady-state 1-sigma of the first-order Gauss-Markov gyro drift"),
    _Param("gyro_markov_tau_s", "gyro_markov_tau", "time", "vec3", "tau", "its correlation time"),
    _Param("gyro_arw_rad_sqrt_s", "gyro_arw", "arw", "vec3", "nonneg",
           "angle random walk = rate white-noise density"),
    _Param("gyro_scale_ppm", "gyro_scale", "ppm", "vec3", "any", "gyro scale-factor error"),
    _Param("acc_bias_m_s2", "acc_bias", "accel", "vec3", "any", "constant accelerometer bias, fixed value"),
    _Param("acc_bias_sigma_m_s2", "acc_bias_sigma", "accel", "vec3", "nonneg",
           "1-sigma of a random constant accelerometer bias drawn once per run"),
    _Param("acc_markov_sigma_m_s2", "acc_markov_sigma", "accel", "vec3", "nonneg",
           "steady-state 1-sigma of the Gauss-Markov accelerometer bias"),
    _Param("acc_markov_tau_s", "acc_markov_tau", "time", "vec3", "tau", "its correlation time"),
    _Param("acc_vrw_m_s_sqrt_s", "acc_vrw", "vrw", "vec3", "nonneg",
           "velocity random walk = specific-force white-noise density"),
    _Param("acc_scale_ppm", "acc_scale", "ppm", "vec3", "any", "accelerometer scale-factor error"),
)


@dataclass(frozen=True, eq=False)
class ImuSpec(_SpecBase):
    """IMU error parameters in SI, per body axis (Right, Forward, Up).

    Every numeric field is stored as a read-only ``(3,)`` array (a scalar is broadcast to the
    three axes). All zero (the default) is an error-free IMU.

    Attributes
    ----------
    gyro_bias_rad_s : (3,)
        Constant gyro bias ``eps_b`` (the paper's "constant drift"), rad/s.
    gyro_bias_sigma_rad_s : (3,)
        1-sigma of a random constant added to it, drawn once per :class:`ImuErrors` (turn-on
        bias repeatability), rad/s.
    gyro_markov_sigma_rad_s, gyro_markov_tau_s : (3,)
        Steady-state 1-sigma (rad/s) and correlation time (s) of the first-order Gauss-Markov
        drift ``eps_r`` (``d eps_r/dt = -eps_r/tau + w``, ``E[w w] = 2 sigma^2/tau delta``).
        ``tau`` may be ``inf`` only where ``sigma`` is 0.
    gyro_arw_rad_sqrt_s : (3,)
        Angle random walk ``N``, the density of the white rate noise ``w_g``, rad/sqrt(s) =
        (rad/s)/sqrt(Hz) (IEEE Std 952-1997: Allan deviation ``N / sqrt(T)``).
    gyro_scale_ppm : (3,)
        Scale-factor error, parts per million (measured = (1 + s 1e-6) true + ...).
    acc_bias_m_s2, acc_bias_sigma_m_s2, acc_markov_sigma_m_s2, acc_markov_tau_s : (3,)
        The same for the accelerometers (``nabla_b``, ``nabla_r``), m/s^2 and s.
    acc_vrw_m_s_sqrt_s : (3,)
        Velocity random walk, density of the white specific-force noise ``w_a``,
        m/s/sqrt(s) = (m/s^2)/sqrt(Hz).
    acc_scale_ppm : (3,)
        Accelerometer scale-factor error, ppm.
    name, description, source : str
        Preset name, free text, file the spec was read from.
    """

    _PARAMS = _IMU_PARAMS

    gyro_bias_rad_s: np.ndarray = _spec_field()
    gyro_bias_sigma_rad_s: np.ndarray = _spec_field()
    gyro_markov_sigma_rad_s: np.ndarray = _spec_field()
    gyro_markov_tau_s: np.ndarray = _spec_field(math.inf)
    gyro_arw_rad_sqrt_s: np.ndarray = _spec_field()
    gyro_scale_ppm: np.ndarray = _spec_field()
    acc_bias_m_s2: np.ndarray = _spec_field()
    acc_bias_sigma_m_s2: np.ndarray = _spec_field()
    acc_markov_sigma_m_s2: np.ndarray = _spec_field()
    acc_markov_tau_s: np.ndarray = _spec_field(math.inf)
    acc_vrw_m_s_sqrt_s: np.ndarray = _spec_field()
    acc_scale_ppm: np.ndarray = _spec_field()
    name: str = ""
    description: str = ""
    source: str = ""

    def _validate(self):
        for s in ("gyro", "acc"):
            unit = "rad_s" if s == "gyro" else "m_s2"
            sigma = getattr(self, f"{s}_markov_sigma_{unit}")
            tau = getattr(self, f"{s}_markov_tau_s")
            if np.any((sigma > 0.0) & ~np.isfinite(tau)):
                raise SensorSpecError(f"ImuSpec: {s}_markov_tau: required, finite and > 0 where "
                                      f"{s}_markov_sigma > 0; got {_describe(tau.tolist())} s")

    @property
    def is_ideal(self) -> bool:
        """True if every error parameter is zero (an error-free IMU)."""
        return all(not np.any(getattr(self, p.field)) for p in self._PARAMS if p.check != "tau")


class ImuTrueErrors(NamedTuple):
    """True sensor errors per IMU sample (measured - true), the states an error-state filter estimates.

    Row ``k`` is the error at the *end* of increment ``k`` (time ``t_{k+1}``): the constant
    bias (fixed plus turn-on) plus the Gauss-Markov state there. White noise and scale-factor
    error are not included.
    """

    gyro: np.ndarray
    """(n, 3) gyro error ``eps_b + eps_r``, rad/s, body axes."""
    acc: np.ndarray
    """(n, 3) accelerometer error ``nabla_b + nabla_r``, m/s^2, body axes."""


def _x_minus_tanh(x):
    """``x - tanh(x)`` without cancellation for small ``x`` (array)."""
    x = np.asarray(x, dtype=float)
    small = x < 1e-2
    xs = np.where(small, x, 0.0)
    series = xs**3 / 3.0 - 2.0 * xs**5 / 15.0 + 17.0 * xs**7 / 315.0
    with np.errstate(invalid="ignore"):
        direct = x - np.tanh(x)
    return np.where(small, series, direct)


def _markov_discrete(sigma, tau, ts):
    """Exact discretization of a first-order Gauss-Markov process and of its integral.

    Over one interval ``ts``: ``x+ = a x + c n1`` and ``int x dt = beta (x + x+) + d n2``
    with independent unit normals ``n1, n2`` (the integral's part correlated with ``n1`` is
    carried by ``x+``): ``a = exp(-ts/tau)``, ``c = sigma sqrt(1 - a^2)``,
    ``beta = tau tanh(ts/(2 tau))`` (-> ts/2, the trapezoid), ``d^2 = 4 sigma^2 tau^2
    (u - tanh u)``, ``u = ts/(2 tau)`` (-> ``sigma^2 ts^3/(6 tau)``). Arrays (k,) in, out.
    """
    sigma = np.asarray(sigma, dtype=float)
    tau = np.asarray(tau, dtype=float)
    on = sigma > 0.0
    tau_s = np.where(on, tau, 1.0)
    a = np.where(on, np.exp(-ts / tau_s), 0.0)
    c = np.where(on, sigma * np.sqrt(-np.expm1(-2.0 * ts / tau_s)), 0.0)
    beta = np.where(on, tau_s * np.tanh(ts / (2.0 * tau_s)), 0.0)
    d2 = np.where(on, 4.0 * sigma**2 * tau_s**2 * _x_minus_tanh(ts / (2.0 * tau_s)), 0.0)
    return a, c, beta, d2


@njit(cache=True)
def _imu_kernel(dth, dv, zw, zm, have_w, have_m, gain, binc, bias, sdw, a, c, beta, x, out_th, out_dv, err):
    # one sample after the other, the same arithmetic for every sample whatever the block
    m = dth.shape[0]
    for k in range(m):
        for i in range(6):
            xi = x[i]
            xn = a[i] * xi
            if have_m:
                xn += c[i] * zm[k, i]
            e = binc[i] + beta[i] * (xi + xn)
            if have_w:
                e += sdw[i] * zw[k, i]
            if i < 3:
                out_th[k, i] = gain[i] * dth[k, i] + e
            else:
                out_dv[k, i - 3] = gain[i] * dv[k, i - 3] + e
            err[k, i] = bias[i] + xn
            x[i] = xn


_POOL: ThreadPoolExecutor | None = None


def _pool() -> ThreadPoolExecutor:
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="nav-sensors")
    return _POOL


class ImuErrors:
    """Stateful IMU error generator: applies an :class:`ImuSpec` to error-free increments.

    For each axis, over the increment interval ``[t_k, t_k + ts]`` (paper eqs. 1-4)::

        dtheta_meas = (1 + s_g 1e-6) dtheta + eps_b ts + int eps_r dt + N sqrt(ts) n
        dv_meas     = (1 + s_a 1e-6) dv     + nabla_b ts + int nabla_r dt + V sqrt(ts) n

    with the Gauss-Markov processes propagated exactly, ``x_{k+1} = exp(-ts/tau) x_k +
    sigma sqrt(1 - exp(-2 ts/tau)) w_k``, and their integrals over the interval exact in
    distribution (:func:`_markov_discrete`: ``beta (x_k + x_{k+1})`` plus an independent
    residual merged into the white term). The Markov states start from their stationary
    distribution ``N(0, sigma^2)`` (or at zero with ``stationary=False``).

    Parameters
    ----------
    spec : ImuSpec
    ts : float
        IMU sample interval, s (``1 / imu_hz``).
    rng : int, numpy.random.SeedSequence or numpy.random.Generator
        Seed of the model's own random streams (see :func:`sensor_seed`). Three independent
        streams are derived: constants (turn-on biases, initial Markov states; 12 deviates
        drawn at construction whatever the spec), white noise and Markov driving noise (6
        deviates per sample each, drawn only if that part of the model is non-zero).
    stationary : bool
        Start the Markov states from ``N(0, sigma^2)`` (default) or from zero.

    Attributes
    ----------
    gyro_bias : (3,) rad/s and acc_bias : (3,) m/s^2
        The constant biases in effect (fixed value plus the drawn turn-on part).
    n_samples : int
        Samples processed so far.
    """

    BLOCK = 1 << 16  # rows per internal chunk (bounds memory, keeps the buffers in cache)
    _THREAD_MIN = 4096  # draw the two streams in parallel from this many rows on

    def __init__(self, spec: ImuSpec, ts: float, rng, *, stationary: bool = True):
        if not isinstance(spec, ImuSpec):
            raise TypeError(f"ImuErrors: spec must be an ImuSpec, not {type(spec).__name__}")
        ts = float(ts)
        if not (ts > 0.0 and math.isfinite(ts)):
            raise ValueError(f"ImuErrors: ts = {ts!r} s; allowed: finite and > 0")
        self.spec = spec
        self.ts = ts
        const_ss, white_ss, markov_ss = _seed_sequence(rng).spawn(3)
        z0 = _generator(const_ss).standard_normal(12)
        self._rng_white = _generator(white_ss)
        self._rng_markov = _generator(markov_ss)

        bias = np.concatenate([spec.gyro_bias_rad_s, spec.acc_bias_m_s2])
        bias_sigma = np.concatenate([spec.gyro_bias_sigma_rad_s, spec.acc_bias_sigma_m_s2])
        self._bias = bias + bias_sigma * z0[:6]
        sigma = np.concatenate([spec.gyro_markov_sigma_rad_s, spec.acc_markov_sigma_m_s2])
        tau = np.concatenate([spec.gyro_markov_tau_s, spec.acc_markov_tau_s])
        self._a, self._c, self._beta, d2 = _markov_discrete(sigma, tau, ts)
        density = np.concatenate([spec.gyro_arw_rad_sqrt_s, spec.acc_vrw_m_s_sqrt_s])
        self._sdw = np.sqrt(density**2 * ts + d2)
        self._gain = 1.0 + 1e-6 * np.concatenate([spec.gyro_scale_ppm, spec.acc_scale_ppm])
        self._binc = self._bias * ts
        self._x = sigma * z0[6:] if stationary else np.zeros(6)
        self._have_w = bool(np.any(self._sdw > 0.0))
        self._have_m = bool(np.any(sigma > 0.0))
        self.n_samples = 0

    @property
    def gyro_bias(self) -> np.ndarray:
        """Constant gyro bias in effect (fixed + turn-on), (3,) rad/s."""
        return self._bias[:3].copy()

    @property
    def acc_bias(self) -> np.ndarray:
        """Constant accelerometer bias in effect, (3,) m/s^2."""
        return self._bias[3:].copy()

    @property
    def markov_state(self) -> np.ndarray:
        """Current Gauss-Markov states ``[eps_r (3) rad/s, nabla_r (3) m/s^2]``, (6,)."""
        return self._x.copy()

    def apply(self, dtheta_b, dv_b):
        """Add the sensor errors to a block of error-free increments.

        Parameters
        ----------
        dtheta_b : (n, 3) or (3,)
            True angle increments over consecutive intervals ``ts``, body frame, rad.
        dv_b : (n, 3) or (3,)
            True velocity increments, body frame, m/s.

        Returns
        -------
        dtheta_meas : (n, 3) or (3,)
            Measured angle increments, rad.
        dv_meas : (n, 3) or (3,)
            Measured velocity increments, m/s.
        err : ImuTrueErrors
            ``gyro`` (n, 3) rad/s and ``acc`` (n, 3) m/s^2: the true bias + Gauss-Markov error
            at the end of each interval (see :class:`ImuTrueErrors`); ``(3,)`` each for a
            single-sample call.

        Blocks of any size may follow each other: the output equals that of one call with
        the concatenated input, bit for bit.
        """
        dth = np.asarray(dtheta_b, dtype=float)
        dv = np.asarray(dv_b, dtype=float)
        single = dth.ndim == 1
        if single:
            dth = dth[None, :]
            dv = dv[None, :]
        if dth.ndim != 2 or dth.shape[1] != 3 or dv.shape != dth.shape:
            raise ValueError(f"ImuErrors.apply: dtheta_b {np.shape(dtheta_b)} and dv_b {np.shape(dv_b)}; "
                             "allowed: equal shapes (n, 3) or (3,)")
        n = dth.shape[0]
        out_th = np.empty((n, 3))
        out_dv = np.empty((n, 3))
        err = np.empty((n, 6))
        B = min(n, self.BLOCK)
        zw = np.empty((B, 6)) if self._have_w else np.zeros((1, 6))
        zm = np.empty((B, 6)) if self._have_m else np.zeros((1, 6))
        for s in range(0, n, self.BLOCK):
            e = min(n, s + self.BLOCK)
            m = e - s
            fut = None
            if self._have_w and self._have_m and m >= self._THREAD_MIN:
                fut = _pool().submit(self._rng_white.standard_normal, out=zw[:m])
            elif self._have_w:
                self._rng_white.standard_normal(out=zw[:m])
            if self._have_m:
                self._rng_markov.standard_normal(out=zm[:m])
            if fut is not None:
                fut.result()
            _imu_kernel(np.ascontiguousarray(dth[s:e]), np.ascontiguousarray(dv[s:e]), zw, zm,
                        self._have_w, self._have_m, self._gain, self._binc, self._bias, self._sdw,
                        self._a, self._c, self._beta, self._x, out_th[s:e], out_dv[s:e], err[s:e])
        self.n_samples += n
        if single:
            return out_th[0], out_dv[0], ImuTrueErrors(err[0, :3].copy(), err[0, 3:].copy())
        return out_th, out_dv, ImuTrueErrors(err[:, :3], err[:, 3:])


# --------------------------------------------------------------------------------------------
# Shared by GNSS and baro: receiver epochs, variable-step Gauss-Markov
# --------------------------------------------------------------------------------------------


class _EpochClock:
    """Picks, from a stream of truth samples, the first sample at or after each receiver epoch.

    Epochs are at ``offset + k / rate`` (k integer). A sample belongs to epoch
    ``floor((t - offset) rate + 1e-6)``; it is an epoch sample if that index is larger than the
    previous sample's (the first sample counts if it lies on an epoch). The state is the last
    index, so blocks may be split anywhere.
    """

    TOL = 1e-6

    def __init__(self, rate_hz: float, offset_s: float, owner: str):
        self.rate = float(rate_hz)
        self.offset = float(offset_s)
        self.owner = owner
        self._prev = None
        self._t_last = -math.inf

    def select(self, t: np.ndarray) -> np.ndarray:
        if t.size == 0:
            return np.zeros(0, dtype=np.int64)
        if not np.all(np.isfinite(t)) or t[0] < self._t_last or np.any(np.diff(t) < 0.0):
            raise ValueError(f"{self.owner}: truth times must be finite and non-decreasing across calls")
        u = (t - self.offset) * self.rate
        idx = np.floor(u + self.TOL)
        prev = math.ceil(u[0] - self.TOL) - 1.0 if self._prev is None else self._prev
        prevs = np.concatenate([[prev], idx[:-1]])
        self._prev = float(idx[-1])
        self._t_last = float(t[-1])
        return np.nonzero(idx > prevs)[0]


@njit(cache=True)
def _gm_steps(x, a, c, z, out):
    # x (k,) state in/out; a, c, z (m, k); out (m, k) states after each step
    for j in range(a.shape[0]):
        for i in range(x.shape[0]):
            x[i] = a[j, i] * x[i] + c[j, i] * z[j, i]
            out[j, i] = x[i]


def _gm_coefficients(sigma, tau, dt):
    """Per-step ``a = exp(-dt/tau)``, ``c = sigma sqrt(1 - a^2)`` for steps dt (m,) and axes (k,)."""
    sigma = np.asarray(sigma, dtype=float)[None, :]
    on = sigma > 0.0
    tau = np.where(on, np.asarray(tau, dtype=float)[None, :], 1.0)
    r = dt[:, None] / tau
    a = np.where(on, np.exp(-r), 0.0)
    c = np.where(on, sigma * np.sqrt(-np.expm1(-2.0 * r)), 0.0)
    return a, c


def _in_intervals(t, intervals) -> np.ndarray:
    out = np.zeros(t.shape, dtype=bool)
    for start, end in intervals:
        out |= (t >= start) & (t < end)
    return out


# --------------------------------------------------------------------------------------------
# GNSS (BDII)
# --------------------------------------------------------------------------------------------

_GNSS_PARAMS = (
    _Param("rate_hz", "rate", "freq", "scalar", "positive", "fix rate"),
    _Param("epoch_offset_s", "epoch_offset", "time", "scalar", "any", "time of the epochs modulo the period"),
    _Param("pos_sigma_m", "pos_sigma", "length", "vec3", "nonneg", "white position error 1-sigma, E N U"),
    _Param("pos_markov_sigma_m", "pos_markov_sigma", "length", "vec3", "nonneg",
           "Gauss-Markov position error steady-state 1-sigma, E N U"),
    _Param("pos_markov_tau_s", "pos_markov_tau", "time", "vec3", "tau", "its correlation time"),
    _Param("vel_sigma_m_s", "vel_sigma", "speed", "vec3", "nonneg", "white velocity error 1-sigma, E N U"),
    _Param("vel_markov_sigma_m_s", "vel_markov_sigma", "speed", "vec3", "nonneg",
           "Gauss-Markov velocity error steady-state 1-sigma"),
    _Param("vel_markov_tau_s", "vel_markov_tau", "time", "vec3", "tau", "its correlation time"),
    _Param("outages_s", "outages", "time", "intervals", "any", "[start, end) intervals without fixes"),
)


@dataclass(frozen=True, eq=False)
class GnssSpec(_SpecBase):
    """GNSS (BDII) receiver: fix rate and position/velocity errors, ENU per axis, SI.

    Attributes
    ----------
    rate_hz : float
        Fix rate, Hz (default 1). Epochs are at ``epoch_offset_s + k / rate_hz`` on the truth
        time axis; a fix is made at the first truth sample at or after each epoch.
    epoch_offset_s : float
        Epoch time offset, s (default 0).
    pos_sigma_m, vel_sigma_m_s : (3,)
        1-sigma of the white (fix-to-fix independent) position (m) and velocity (m/s) errors,
        East, North, Up.
    pos_markov_sigma_m, pos_markov_tau_s, vel_markov_sigma_m_s, vel_markov_tau_s : (3,)
        Steady-state 1-sigma and correlation time of first-order Gauss-Markov errors added to
        them (slowly varying atmospheric, orbit and clock errors).
    outages_s : tuple of (start, end)
        Intervals ``start <= t < end`` (s, truth time) without fixes.
    name, description, source : str
    """

    _PARAMS = _GNSS_PARAMS

    rate_hz: float = 1.0
    epoch_offset_s: float = 0.0
    pos_sigma_m: np.ndarray = _spec_field()
    pos_markov_sigma_m: np.ndarray = _spec_field()
    pos_markov_tau_s: np.ndarray = _spec_field(math.inf)
    vel_sigma_m_s: np.ndarray = _spec_field()
    vel_markov_sigma_m_s: np.ndarray = _spec_field()
    vel_markov_tau_s: np.ndarray = _spec_field(math.inf)
    outages_s: tuple = ()
    name: str = ""
    description: str = ""
    source: str = ""

    def _validate(self):
        for q, unit in (("pos", "m"), ("vel", "m_s")):
            sigma = getattr(self, f"{q}_markov_sigma_{unit}")
            tau = getattr(self, f"{q}_markov_tau_s")
            if np.any((sigma > 0.0) & ~np.isfinite(tau)):
                raise SensorSpecError(f"GnssSpec: {q}_markov_tau: required, finite and > 0 where "
                                      f"{q}_markov_sigma > 0; got {_describe(tau.tolist())} s")

    @property
    def pos_std_m(self) -> np.ndarray:
        """Total position error 1-sigma per ENU axis, ``sqrt(white^2 + markov^2)``, (3,) m."""
        return np.hypot(self.pos_sigma_m, self.pos_markov_sigma_m)

    @property
    def vel_std_m_s(self) -> np.ndarray:
        """Total velocity error 1-sigma per ENU axis, (3,) m/s."""
        return np.hypot(self.vel_sigma_m_s, self.vel_markov_sigma_m_s)


@dataclass(frozen=True, eq=False)
class GnssFixes:
    """A block of receiver fixes (one row per epoch, outage epochs included and flagged).

    Attributes
    ----------
    t : (m,)
        Fix time (the truth sample's time), s.
    lat, lon, h : (m,)
        Measured geodetic latitude, longitude (rad) and ellipsoidal height (m); NaN at outage
        epochs.
    v_n : (m, 3)
        Measured ENU velocity, m/s; NaN at outage epochs.
    sigma_pos_n : (m, 3)
        Position error 1-sigma to use as the filter's R, ENU, m (total: white and Markov).
    sigma_vel_n : (m, 3)
        Velocity error 1-sigma, ENU, m/s.
    valid : (m,) bool
        False at epochs inside an outage.
    err_pos_n, err_vel_n : (m, 3)
        True errors (measured - true), ENU, m and m/s (defined at outage epochs too: the
        receiver's error processes keep running).
    index : (m,) int
        Row of each fix in the truth block that was passed to :meth:`GnssReceiver.process`.
    """

    t: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    h: np.ndarray
    v_n: np.ndarray
    sigma_pos_n: np.ndarray
    sigma_vel_n: np.ndarray
    valid: np.ndarray
    err_pos_n: np.ndarray
    err_vel_n: np.ndarray
    index: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def select(self, mask) -> "GnssFixes":
        """The fixes where ``mask`` (bool (m,) or indices) selects."""
        return GnssFixes(**{f.name: getattr(self, f.name)[mask] for f in dataclasses.fields(self)})

    def valid_only(self) -> "GnssFixes":
        """The fixes outside outages."""
        return self.select(self.valid)

    @staticmethod
    def concatenate(blocks) -> "GnssFixes":
        """Concatenate blocks in time order (``index`` keeps each block's own rows)."""
        blocks = list(blocks)
        if not blocks:
            return _empty_fixes()
        return GnssFixes(**{f.name: np.concatenate([getattr(b, f.name) for b in blocks])
                            for f in dataclasses.fields(GnssFixes)})


def _empty_fixes() -> GnssFixes:
    z1, z3 = np.zeros(0), np.zeros((0, 3))
    return GnssFixes(z1, z1, z1, z1, z3, z3, z3, np.zeros(0, bool), z3, z3, np.zeros(0, np.int64))


def _check_truth(owner: str, t, *arrays):
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"{owner}: t has shape {t.shape}; allowed: (n,)")
    out = [t]
    for name, a, tail in arrays:
        a = np.asarray(a, dtype=float)
        if a.shape != t.shape + tail:
            raise ValueError(f"{owner}: {name} has shape {a.shape}; allowed: {t.shape + tail}")
        out.append(a)
    return out


class GnssReceiver:
    """Stateful BDII/GNSS receiver: position and velocity fixes from the truth trajectory.

    At each epoch the error (ENU) is ``white + markov``, the white parts independent from fix to
    fix, the Gauss-Markov parts propagated exactly over the actual time since the previous
    epoch (``x+ = exp(-dt/tau) x + sigma sqrt(1 - exp(-2 dt/tau)) w``; they start stationary).
    Position errors in metres become ``lat + dN/(R_M + h)``, ``lon + dE/((R_N + h) cos lat)``,
    ``h + dU`` (:func:`nav.earth.radii` at the true position). No lever arm, no latency.

    Parameters
    ----------
    spec : GnssSpec
    rng : int, numpy.random.SeedSequence or numpy.random.Generator
        Seed of the receiver's streams: constants (6 deviates, initial Markov states) and
        12 deviates per epoch (outage epochs included, so outages do not change the other
        fixes' errors).
    outages : sequence of (start_s, end_s), optional
        Overrides ``spec.outages_s``.
    """

    def __init__(self, spec: GnssSpec, rng, *, outages=None):
        if not isinstance(spec, GnssSpec):
            raise TypeError(f"GnssReceiver: spec must be a GnssSpec, not {type(spec).__name__}")
        self.spec = spec
        self.outages = spec.outages_s if outages is None else _intervals(outages, "GnssReceiver: outages")
        const_ss, fix_ss = _seed_sequence(rng).spawn(2)
        z0 = _generator(const_ss).standard_normal(6)
        self._rng = _generator(fix_ss)
        self._msigma = np.concatenate([spec.pos_markov_sigma_m, spec.vel_markov_sigma_m_s])
        self._mtau = np.concatenate([spec.pos_markov_tau_s, spec.vel_markov_tau_s])
        self._x = self._msigma * z0
        self._wsigma = np.concatenate([spec.pos_sigma_m, spec.vel_sigma_m_s])
        self._clock = _EpochClock(spec.rate_hz, spec.epoch_offset_s, "GnssReceiver")
        self._t_fix = None
        self.n_fixes = 0

    def process(self, t, lat, lon, h, v_n) -> GnssFixes:
        """Fixes for the epochs that fall in a block of truth samples.

        Parameters
        ----------
        t : (n,)
            Truth time, s, non-decreasing within and across calls.
        lat, lon, h : (n,)
            True geodetic latitude, longitude (rad) and ellipsoidal height (m).
        v_n : (n, 3)
            True ENU velocity, m/s.

        Returns
        -------
        GnssFixes
            One row per epoch in the block (possibly none). Blocks may be split anywhere: the
            concatenated fixes equal those of one call.
        """
        t, lat, lon, h, v_n = _check_truth("GnssReceiver.process", t, ("lat", lat, ()), ("lon", lon, ()),
                                           ("h", h, ()), ("v_n", v_n, (3,)))
        idx = self._clock.select(t)
        m = idx.size
        if m == 0:
            return _empty_fixes()
        tf = t[idx]
        z = self._rng.standard_normal((m, 12))
        prev = tf[0] if self._t_fix is None else self._t_fix
        dt = np.diff(np.concatenate([[prev], tf]))
        a, c = _gm_coefficients(self._msigma, self._mtau, dt)
        xs = np.empty((m, 6))
        _gm_steps(self._x, a, c, np.ascontiguousarray(z[:, [3, 4, 5, 9, 10, 11]]), xs)
        self._t_fix = float(tf[-1])
        self.n_fixes += m
        err_pos = self._wsigma[:3] * z[:, 0:3] + xs[:, :3]
        err_vel = self._wsigma[3:] * z[:, 6:9] + xs[:, 3:]
        lat_t, h_t = lat[idx], h[idx]
        R_M, R_N = earth.radii(lat_t)
        valid = ~_in_intervals(tf, self.outages)
        nan = np.where(valid, 1.0, np.nan)
        lat_m = (lat_t + err_pos[:, 1] / (R_M + h_t)) * nan
        lon_m = (lon[idx] + err_pos[:, 0] / ((R_N + h_t) * np.cos(lat_t))) * nan
        h_m = (h_t + err_pos[:, 2]) * nan
        v_m = (v_n[idx] + err_vel) * nan[:, None]
        return GnssFixes(
            t=tf, lat=lat_m, lon=lon_m, h=h_m, v_n=v_m,
            sigma_pos_n=np.broadcast_to(self.spec.pos_std_m, (m, 3)).copy(),
            sigma_vel_n=np.broadcast_to(self.spec.vel_std_m_s, (m, 3)).copy(),
            valid=valid, err_pos_n=err_pos, err_vel_n=err_vel, index=idx,
        )


# --------------------------------------------------------------------------------------------
# Barometric altimeter
# --------------------------------------------------------------------------------------------

_BARO_PARAMS = (
    _Param("rate_hz", "rate", "freq", "scalar", "positive", "output rate"),
    _Param("epoch_offset_s", "epoch_offset", "time", "scalar", "any", "time of the epochs modulo the period"),
    _Param("noise_m", "noise", "length", "scalar", "nonneg", "white height noise 1-sigma"),
    _Param("bias_m", "bias", "length", "scalar", "any", "constant height bias, fixed value"),
    _Param("bias_sigma_m", "bias_sigma", "length", "scalar", "nonneg",
           "1-sigma of a random constant bias drawn once per run"),
    _Param("markov_sigma_m", "markov_sigma", "length", "scalar", "nonneg", "Gauss-Markov drift steady-state 1-sigma"),
    _Param("markov_tau_s", "markov_tau", "time", "scalar", "tau", "its correlation time"),
)


@dataclass(frozen=True, eq=False)
class BaroSpec(_SpecBase):
    """Barometric altimeter: height measurement errors, SI.

    Attributes
    ----------
    rate_hz : float
        Output rate, Hz (default 10); epochs as for :class:`GnssSpec`.
    epoch_offset_s : float
        Epoch time offset, s.
    noise_m : float
        White noise 1-sigma per output, m.
    bias_m, bias_sigma_m : float
        Constant bias (fixed value, and 1-sigma of a random part drawn once per run), m.
    markov_sigma_m, markov_tau_s : float
        Steady-state 1-sigma (m) and correlation time (s) of a Gauss-Markov drift (weather,
        temperature).
    name, description, source : str
    """

    _PARAMS = _BARO_PARAMS

    rate_hz: float = 10.0
    epoch_offset_s: float = 0.0
    noise_m: float = 0.0
    bias_m: float = 0.0
    bias_sigma_m: float = 0.0
    markov_sigma_m: float = 0.0
    markov_tau_s: float = math.inf
    name: str = ""
    description: str = ""
    source: str = ""

    def _validate(self):
        if self.markov_sigma_m > 0.0 and not math.isfinite(self.markov_tau_s):
            raise SensorSpecError(f"BaroSpec: markov_tau: required, finite and > 0 where markov_sigma > 0; "
                                  f"got {self.markov_tau_s!r} s")

    @property
    def std_m(self) -> float:
        """Total 1-sigma of the height error about its fixed bias, m: ``sqrt(noise^2 + bias_sigma^2 + markov^2)``."""
        return math.sqrt(self.noise_m**2 + self.bias_sigma_m**2 + self.markov_sigma_m**2)


@dataclass(frozen=True, eq=False)
class BaroSamples:
    """A block of barometric heights.

    Attributes
    ----------
    t : (m,)
        Sample time (the truth sample's time), s.
    h : (m,)
        Measured height, m (the ellipsoidal height plus the error; the altimeter is taken as
        calibrated to it).
    sigma : (m,)
        1-sigma for the filter's R, m (:attr:`BaroSpec.std_m`).
    err : (m,)
        True error (measured - true), m.
    index : (m,) int
        Row in the truth block.
    """

    t: np.ndarray
    h: np.ndarray
    sigma: np.ndarray
    err: np.ndarray
    index: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @staticmethod
    def concatenate(blocks) -> "BaroSamples":
        blocks = list(blocks)
        if not blocks:
            z = np.zeros(0)
            return BaroSamples(z, z, z, z, np.zeros(0, np.int64))
        return BaroSamples(**{f.name: np.concatenate([getattr(b, f.name) for b in blocks])
                              for f in dataclasses.fields(BaroSamples)})


class BaroAltimeter:
    """Stateful barometric altimeter: ``h_meas = h + bias + markov + noise`` at its rate.

    This is the height aid that damps the SINS vertical channel (an unaided one diverges with a
    time constant of about 570 s, NOTES.md).

    Parameters
    ----------
    spec : BaroSpec
    rng : int, numpy.random.SeedSequence or numpy.random.Generator
        Seed: constants (2 deviates: turn-on bias, initial Markov state) and 2 per sample.
    """

    def __init__(self, spec: BaroSpec, rng):
        if not isinstance(spec, BaroSpec):
            raise TypeError(f"BaroAltimeter: spec must be a BaroSpec, not {type(spec).__name__}")
        self.spec = spec
        const_ss, s_ss = _seed_sequence(rng).spawn(2)
        z0 = _generator(const_ss).standard_normal(2)
        self._rng = _generator(s_ss)
        self.bias = spec.bias_m + spec.bias_sigma_m * z0[0]
        self._x = np.array([spec.markov_sigma_m * z0[1]])
        self._clock = _EpochClock(spec.rate_hz, spec.epoch_offset_s, "BaroAltimeter")
        self._t_prev = None
        self.n_samples = 0

    def process(self, t, h) -> BaroSamples:
        """Heights for the output epochs in a block of truth samples.

        Parameters
        ----------
        t : (n,)
            Truth time, s, non-decreasing within and across calls.
        h : (n,)
            True ellipsoidal height, m.

        Returns
        -------
        BaroSamples
            One row per output epoch in the block; chunk-independent like :class:`GnssReceiver`.
        """
        t, h = _check_truth("BaroAltimeter.process", t, ("h", h, ()))
        idx = self._clock.select(t)
        m = idx.size
        if m == 0:
            return BaroSamples.concatenate([])
        tf = t[idx]
        z = self._rng.standard_normal((m, 2))
        prev = tf[0] if self._t_prev is None else self._t_prev
        dt = np.diff(np.concatenate([[prev], tf]))
        a, c = _gm_coefficients([self.spec.markov_sigma_m], [self.spec.markov_tau_s], dt)
        xs = np.empty((m, 1))
        _gm_steps(self._x, a, c, np.ascontiguousarray(z[:, 1:2]), xs)
        self._t_prev = float(tf[-1])
        self.n_samples += m
        err = self.bias + xs[:, 0] + self.spec.noise_m * z[:, 0]
        return BaroSamples(t=tf, h=h[idx] + err, sigma=np.full(m, self.spec.std_m), err=err, index=idx)


# --------------------------------------------------------------------------------------------
# Initial navigation errors
# --------------------------------------------------------------------------------------------

_INITIAL_PARAMS = (
    _Param("roll_rad", "roll", "angle", "scalar", "any", "roll error, fixed value"),
    _Param("pitch_rad", "pitch", "angle", "scalar", "any", "pitch error, fixed value"),
    _Param("heading_rad", "heading", "angle", "scalar", "any", "heading error, fixed value"),
    _Param("roll_sigma_rad", "roll_sigma", "angle", "scalar", "nonneg", "roll error 1-sigma (random part)"),
    _Param("pitch_sigma_rad", "pitch_sigma", "angle", "scalar", "nonneg", "pitch error 1-sigma"),
    _Param("heading_sigma_rad", "heading_sigma", "angle", "scalar", "nonneg", "heading error 1-sigma"),
    _Param("vel_n_m_s", "vel_n", "speed", "vec3", "any", "velocity error, fixed value, E N U"),
    _Param("vel_sigma_m_s", "vel_sigma", "speed", "vec3", "nonneg", "velocity error 1-sigma, E N U"),
    _Param("pos_n_m", "pos_n", "length", "vec3", "any", "position error, fixed value, E N U metres"),
    _Param("pos_sigma_m", "pos_sigma", "length", "vec3", "nonneg", "position error 1-sigma, E N U metres"),
)


@dataclass(frozen=True, eq=False)
class InitialErrorSpec(_SpecBase):
    """Errors of the initial navigation state (computed - true), fixed values plus 1-sigma random parts.

    Attributes
    ----------
    roll_rad, pitch_rad, heading_rad : float
        Fixed Euler-angle errors, rad (computed angle - true angle).
    roll_sigma_rad, pitch_sigma_rad, heading_sigma_rad : float
        1-sigma of zero-mean random errors added to them, rad.
    vel_n_m_s, vel_sigma_m_s : (3,)
        ENU velocity error, fixed and 1-sigma, m/s.
    pos_n_m, pos_sigma_m : (3,)
        Position error as East, North, Up metres, fixed and 1-sigma.
    name, description, source : str
    """

    _PARAMS = _INITIAL_PARAMS

    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    heading_rad: float = 0.0
    roll_sigma_rad: float = 0.0
    pitch_sigma_rad: float = 0.0
    heading_sigma_rad: float = 0.0
    vel_n_m_s: np.ndarray = _spec_field()
    vel_sigma_m_s: np.ndarray = _spec_field()
    pos_n_m: np.ndarray = _spec_field()
    pos_sigma_m: np.ndarray = _spec_field()
    name: str = ""
    description: str = ""
    source: str = ""

    @property
    def euler_rad(self) -> np.ndarray:
        """Fixed (roll, pitch, heading) errors, (3,) rad."""
        return np.array([self.roll_rad, self.pitch_rad, self.heading_rad])

    @property
    def euler_sigma_rad(self) -> np.ndarray:
        """(roll, pitch, heading) 1-sigmas, (3,) rad."""
        return np.array([self.roll_sigma_rad, self.pitch_sigma_rad, self.heading_sigma_rad])

    def covariances(self, q_nb):
        """Mean-square initial errors for a filter's P0, at the true attitude ``q_nb`` (4,).

        Returns
        -------
        P_phi : (3, 3)
            Covariance of the attitude error ``phi`` (ENU, rad^2) implied by the Euler-angle
            errors (variance = fixed^2 + sigma^2 per angle), mapped with the Jacobian of
            :func:`_euler_error_to_phi` at ``q_nb``.
        P_vel : (3, 3)
            Diagonal, ENU, (m/s)^2.
        P_pos_n : (3, 3)
            Diagonal, ENU metres^2 (convert to lat/lon with :func:`nav.earth.radii`).
        """
        euler = att.q_to_euler(np.asarray(q_nb, dtype=float))
        J = np.empty((3, 3))
        step = 1e-6
        for j in range(3):
            d = np.zeros(3)
            d[j] = step
            J[:, j] = (_euler_error_to_phi(euler, d) - _euler_error_to_phi(euler, -d)) / (2 * step)
        ms_att = self.euler_rad**2 + self.euler_sigma_rad**2
        return (J @ np.diag(ms_att) @ J.T, np.diag(self.vel_n_m_s**2 + self.vel_sigma_m_s**2),
                np.diag(self.pos_n_m**2 + self.pos_sigma_m**2))


def _euler_error_to_phi(euler, d_euler):
    """``phi`` (ENU, rad) of the attitude ``euler + d_euler`` relative to ``euler``.

    ``C_n'b = C(euler + d_euler)``, ``C_n'n = C_n'b C_nb^T = exp(-[phi x])``, i.e.
    ``phi = -q2rv(q_n'b ⊗ q_nb*)`` (nav/__init__.py: ``C_n'b = (I - [phi x]) C_nb``).
    """
    q = att.euler_to_q(np.asarray(euler, dtype=float))
    q2 = att.euler_to_q(np.asarray(euler, dtype=float) + np.asarray(d_euler, dtype=float))
    return -att.q_to_rv(att.q_mult(q2, att.q_conj(q)))


class PerturbedState(NamedTuple):
    """An initial navigation state with errors, and those errors in the filter's terms."""

    lat: float
    """Computed latitude, rad."""
    lon: float
    """Computed longitude, rad."""
    h: float
    """Computed height, m."""
    v_n: np.ndarray
    """(3,) computed ENU velocity, m/s."""
    q_nb: np.ndarray
    """(4,) computed attitude ``q_n'b``."""
    phi: np.ndarray
    """(3,) attitude error, ENU, rad: ``C_n'b = exp(-[phi x]) C_nb`` (first order ``(I - [phi x]) C_nb``)."""
    dv_n: np.ndarray
    """(3,) velocity error (computed - true), m/s."""
    dlat: float
    """Latitude error, rad."""
    dlon: float
    """Longitude error, rad."""
    dh: float
    """Height error, m."""


@dataclass(frozen=True, eq=False)
class InitialErrors:
    """One realization of initial navigation errors (computed - true).

    Attributes
    ----------
    d_euler : (3,)
        (roll, pitch, heading) errors, rad.
    dv_n : (3,)
        ENU velocity error, m/s.
    dpos_n : (3,)
        Position error, East, North, Up metres.
    """

    d_euler: np.ndarray
    dv_n: np.ndarray
    dpos_n: np.ndarray

    def apply(self, lat, lon, h, v_n, q_nb) -> PerturbedState:
        """The computed (erroneous) initial state from the true one.

        Parameters
        ----------
        lat, lon, h : float
            True position (rad, rad, m).
        v_n : (3,)
            True ENU velocity, m/s.
        q_nb : (4,)
            True attitude quaternion (wxyz).

        Returns
        -------
        PerturbedState
            Euler angles of ``q_nb`` plus ``d_euler`` give ``q_n'b``; ``v_n + dv_n``;
            ``lat + dN/(R_M + h)``, ``lon + dE/((R_N + h) cos lat)``, ``h + dU``; and the
            errors as the filter's states (``phi``, ``dv_n``, ``dlat, dlon, dh``).
        """
        lat, lon, h = float(lat), float(lon), float(h)
        q_nb = att.q_normalize(np.asarray(q_nb, dtype=float))
        euler = att.q_to_euler(q_nb)
        q2 = att.euler_to_q(euler + self.d_euler)
        phi = -att.q_to_rv(att.q_mult(q2, att.q_conj(q_nb)))
        R_M, R_N = earth.radii(lat)
        dlat = float(self.dpos_n[1] / (R_M + h))
        dlon = float(self.dpos_n[0] / ((R_N + h) * math.cos(lat)))
        dh = float(self.dpos_n[2])
        v = np.asarray(v_n, dtype=float) + self.dv_n
        return PerturbedState(lat + dlat, lon + dlon, h + dh, v, q2, phi, self.dv_n.copy(), dlat, dlon, dh)


def draw_initial_errors(spec: InitialErrorSpec, rng) -> InitialErrors:
    """Draw one realization of the initial errors of ``spec``.

    Parameters
    ----------
    spec : InitialErrorSpec
    rng : int, numpy.random.SeedSequence or numpy.random.Generator
        Seed (see :func:`sensor_seed` with ``"initial"``); 9 deviates are always drawn
        (Euler, velocity, position), so the realization of one part does not depend on whether
        the others are random.

    Returns
    -------
    InitialErrors
        Fixed values plus sigma times unit normals.
    """
    z = _generator(_seed_sequence(rng)).standard_normal(9)
    return InitialErrors(
        d_euler=spec.euler_rad + spec.euler_sigma_rad * z[0:3],
        dv_n=spec.vel_n_m_s + spec.vel_sigma_m_s * z[3:6],
        dpos_n=spec.pos_n_m + spec.pos_sigma_m * z[6:9],
    )


# --------------------------------------------------------------------------------------------
# Allan deviation
# --------------------------------------------------------------------------------------------


def allan_deviation(increments, ts: float, m=None):
    """Overlapping Allan deviation of a rate signal given as increments (IEEE Std 952-1997, Annex C).

    Parameters
    ----------
    increments : (n,) or (n, k)
        Per-sample increments (``dtheta`` rad or ``dv`` m/s, or rate times ``ts``), e.g. a
        static record's measured increments.
    ts : float
        Sample interval, s.
    m : int or sequence of int, optional
        Cluster sizes (averaging time ``T = m ts``); default about 60 log-spaced sizes from 1
        to ``n // 10``.

    Returns
    -------
    T : (j,)
        Averaging times, s.
    adev : (j,) or (j, k)
        Allan deviation of the rate, in the increments' unit per second (rad/s, m/s^2):
        ``sigma^2(T) = < (theta_{i+2m} - 2 theta_{i+m} + theta_i)^2 > / (2 T^2)`` with
        ``theta`` the cumulated increments. White rate noise of density ``N`` gives
        ``N / sqrt(T)``.
    """
    x = np.asarray(increments, dtype=float)
    squeeze = x.ndim == 1
    x = x.reshape(x.shape[0], -1)
    n = x.shape[0]
    if m is None:
        m = np.unique(np.round(np.logspace(0, np.log10(max(n // 10, 1)), 60)).astype(int))
    m = np.atleast_1d(np.asarray(m, dtype=int))
    if np.any(m < 1) or np.any(2 * m >= n):
        raise ValueError(f"allan_deviation: cluster sizes must be in 1 .. {(n - 1) // 2}")
    theta = np.zeros((n + 1, x.shape[1]))
    np.cumsum(x - x.mean(axis=0), axis=0, out=theta[1:])  # a constant rate does not change it
    out = np.empty((m.size, x.shape[1]))
    for j, mj in enumerate(m):
        d = theta[2 * mj:] - 2.0 * theta[mj:-mj] + theta[:-2 * mj]
        out[j] = np.sqrt(np.mean(d * d, axis=0) / 2.0) / (mj * ts)
    T = m * ts
    return T, (out[:, 0] if squeeze else out)
