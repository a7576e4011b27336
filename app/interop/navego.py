"""NaveGo (Gonzalez, Giribet and Patino's MATLAB/Octave INS/GNSS toolbox) import: its ``imu``, ``gnss`` and ``ref`` structures.

NaveGo keeps a dataset as MATLAB structures, each usually saved in its own ``.mat`` file
(``imu1.mat`` holding ``imu1``, ``gnss.mat``, ``ref.mat``); their fields are documented in
NaveGo's ``ins-gnss/ins_gnss.m`` and ``examples/synthetic-data/navego_example_synth.m``
(docs/interop.md has the column table):

* ``imu``: ``t`` (I, s), ``fb`` (I x 3, m/s^2) and ``wb`` (I x 3, rad/s), the specific force and
  turn rate in the body frame X-forward, Y-right, Z-down; ``freq`` (Hz); and its error profile
  in SI as ``imu_si_errors`` leaves it: ``arw`` (rad/s/sqrt(Hz)), ``vrw`` (m/s^2/sqrt(Hz)),
  ``gb_sta``/``ab_sta`` (static biases, rad/s, m/s^2), ``gb_dyn``/``ab_dyn`` (bias instabilities,
  the steady-state sigma of a first-order Gauss-Markov process, ``simulation/noise_b_dyn.m``),
  ``gb_corr``/``ab_corr`` (its correlation times, s), per axis X Y Z;
* ``gnss``: ``t``, ``lat``, ``lon`` (rad), ``h`` (m), ``vel`` (G x 3, NED m/s), ``stdm`` (1 x 3,
  [lat lon h] m) or ``std`` (1 x 3, [lat lon h] in rad rad m), ``stdv`` (1 x 3, [Vn Ve Vd] m/s),
  ``larm`` (3 x 1, lever arm, FRD m), ``freq``;
* ``ref``: ``t``, ``lat``, ``lon``, ``h``, ``vel`` (NED), ``roll``, ``pitch``, ``yaw`` (rad, ZYX
  from NED, yaw clockwise from north) or ``DCMnb`` (N x 9, nav-to-body, by columns).

A structure is found by its variable name (``imu``, ``gnss``, ``ref``), else by the fields it has.
Everything is converted once, here: FRD -> RFU and NED -> ENU are the same permutation
``[y, x, -z]`` (:func:`.common.rfu_to_frd`); NaveGo's rates become increments over each
sample's interval, ``rate_k (t_k - t_{k-1})`` (the first one over ``1/freq``), with the static
biases removed as NaveGo's ``ins_gnss`` removes them; the error profile becomes a flightnav IMU
spec (:func:`imu_spec_toml`). MATLAB v7.3 files (HDF5) are read with h5py when their structures
hold plain numeric arrays.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from flightnav.nav.earth import radii

from ..flightfile.measured import GnssRecord, ImuRecord, MeasuredLog, ReferenceRecord
from ..text import one_line
from .common import LogError, enu_to_ned, q_nb_from_ned_euler, rfu_to_frd

__all__ = ["ROLES", "REFERENCE_LABEL", "load_mat", "find_structures", "imu_record", "imu_spec_toml", "gnss_record",
           "reference_record", "read"]

#: Roles and the fields each needs.
ROLES = {"imu": ("t", "fb", "wb"), "gnss": ("t", "lat", "lon", "h"), "ref": ("t", "lat", "lon", "h", "vel")}
#: The reference's label in the flight file.
REFERENCE_LABEL = "NaveGo ref"
#: An ``ab_sta`` this large holds gravity, not a bias (m/s^2).
_MAX_ACC_STATIC_BIAS = 2.0
#: An ``arw`` this large is in deg/sqrt(h) (NaveGo's manufacturer unit), not rad/s/sqrt(Hz).
_MAX_ARW_SI = 0.01
_NUMERIC = {"double", "single", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64", "logical"}
_SAVE_V7 = "save it again with save(FILE, VARIABLE, '-v7') in MATLAB"


# --------------------------------------------------------------------------------------------
# .mat files -> {variable: {field: array}}
# --------------------------------------------------------------------------------------------


def _squeeze(a) -> np.ndarray | None:
    try:
        return np.squeeze(np.asarray(a, dtype=np.float64))
    except (TypeError, ValueError):
        return None


def _mat_class(obj) -> str:
    c = obj.attrs.get("MATLAB_class", b"")
    return c.decode("ascii", "replace") if isinstance(c, bytes) else str(c)


def _load_v73(path: Path) -> dict:
    """Structures of a MATLAB v7.3 (HDF5) file: numeric fields only (MATLAB stores arrays transposed)."""
    import h5py

    out = {}
    try:
        with h5py.File(path, "r") as f:
            for name, obj in f.items():
                if name.startswith("#") or not isinstance(obj, h5py.Group) or _mat_class(obj) != "struct":
                    continue
                fields, unreadable = {}, []
                for k, ds in obj.items():
                    if isinstance(ds, h5py.Dataset) and _mat_class(ds) in _NUMERIC:
                        a = np.zeros(0) if ds.attrs.get("MATLAB_empty", 0) else _squeeze(np.asarray(ds[()]).T)
                        if a is not None:
                            fields[k] = a
                            continue
                    unreadable.append(k)
                out[name] = {"fields": fields, "unreadable": unreadable, "v73": True}
    except (OSError, KeyError, ValueError) as exc:
        raise LogError(f"{path}: cannot be read as a MATLAB v7.3 (HDF5) file ({one_line(exc)}); {_SAVE_V7}") from None
    return out


def load_mat(path) -> dict:
    """The structures of one ``.mat`` file: ``{variable: {"fields": {field: float array}, "unreadable": [...]}}``.

    MATLAB v4 to v7 files through ``scipy.io.loadmat`` (``simplify_cells``: a 1 x 3 field becomes
    (3,), an N x 1 one (N,)); v7.3 files (HDF5) through h5py, numeric fields only. Variables that
    are not 1 x 1 structures are left out. Raises :class:`LogError` (one line) for a file that is
    not a MAT-file.
    """
    import h5py
    import scipy.io

    path = Path(path)
    if h5py.is_hdf5(path):
        return _load_v73(path)
    try:
        raw = scipy.io.loadmat(path, simplify_cells=True)
    except NotImplementedError:  # a v7.3 header without an HDF5 body
        raise LogError(f"{path}: is a MATLAB v7.3 file that h5py cannot open; {_SAVE_V7}") from None
    except (ValueError, TypeError, OSError, EOFError, scipy.io.matlab.MatReadError) as exc:
        raise LogError(f"{path}: is not a readable MATLAB .mat file ({one_line(exc)}); give the .mat files NaveGo saved "
                       "(save imu.mat imu)") from None
    out = {}
    for name, v in raw.items():
        if name.startswith("__") or not isinstance(v, dict):
            continue
        fields, unreadable = {}, []
        for k, x in v.items():
            a = None if isinstance(x, (str, dict, list)) else _squeeze(x)
            (unreadable.append(k) if a is None or a.dtype == object else fields.__setitem__(k, a))
        out[name] = {"fields": fields, "unreadable": unreadable, "v73": False}
    return out


def _mat_files(sources) -> list[Path]:
    files = []
    for p in map(Path, sources):
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() == ".mat" and q.is_file())
            if not found:
                raise LogError(f"{p}: holds no .mat file; give NaveGo's .mat files (imu, gnss, ref) or their directory")
            files.extend(found)
        else:
            files.append(p)
    return files


def _role(name: str, fields) -> str | None:
    if name in ROLES:
        return name
    has = set(fields)
    if {"t", "fb", "wb"} <= has:
        return "imu"
    if set(ROLES["ref"]) <= has and ({"roll", "pitch", "yaw"} <= has or "DCMnb" in has):
        return "ref"
    if set(ROLES["gnss"]) <= has:
        return "gnss"
    return None


def find_structures(files) -> tuple[dict, list[str]]:
    """``{role: (variable, file, fields)}`` of the files' structures, and notes.

    A variable named ``imu``, ``gnss`` or ``ref`` takes its role; any other structure takes the
    role its fields say (``t, fb, wb``: imu; ``t, lat, lon, h, vel`` and the Euler angles or
    ``DCMnb``: ref; ``t, lat, lon, h``: gnss). Two candidates for one role without one of them
    named so is an error (the user says which by the files given).
    """
    cand: dict[str, list] = {r: [] for r in ROLES}
    seen = []
    for f in files:
        for name, s in load_mat(f).items():
            seen.append(f"{name} ({f.name})")
            role = _role(name, list(s["fields"]) + s["unreadable"])
            if role is not None:
                cand[role].append((name, f, s))
    roles, notes = {}, []
    for role, c in cand.items():
        named = [x for x in c if x[0] == role]
        pick = named[:1] if named else c
        if len(named) > 1 or len(pick) > 1:
            both = ", ".join(f"{n} in {f.name}" for n, f, _ in (named or c))
            raise LogError(f"several NaveGo {role} structures ({both}); give only the files of the one to import")
        if pick:
            roles[role] = pick[0]
            others = [f"{n} ({f.name})" for n, f, _ in c if (n, f) != (pick[0][0], pick[0][1])]
            if others:
                notes.append(f"also found {role}-like {', '.join(others)}: not imported (the variable named {role} was)")
    if "imu" not in roles:
        got = ", ".join(seen) if seen else "no MATLAB structures"
        raise LogError(f"{', '.join(f.name for f in files)}: no NaveGo imu structure (a struct with t, fb, wb) among "
                       f"{got}; give the .mat file that holds it")
    return roles, notes


def _field(entry, key: str, what: str, *, width: int | None = None, n: int | None = None, optional=False,
           broadcast=False):
    name, f, s = entry
    if key in s["unreadable"]:
        how = _SAVE_V7 if s["v73"] else "store it as a numeric array"
        raise LogError(f"{f}: {name}.{key} is not a plain numeric array; {how}")
    if key not in s["fields"]:
        if optional:
            return None
        raise LogError(f"{f}: the NaveGo {what} structure {name} has no field {key!r} (it has {', '.join(sorted(s['fields']))}); "
                       f"NaveGo's {what} needs {', '.join(ROLES[what])}")
    a = s["fields"][key]
    if width is not None:
        if a.ndim == 1 and a.size == width and (n == 1 or (broadcast and n is not None)):
            a = np.broadcast_to(a, (n, width))  # one row for all samples (NaveGo's 1 x 3 sigmas), or one sample
        if a.ndim != 2 or a.shape[1] != width or (n is not None and a.shape[0] != n):
            want = f"{n} x {width}" if n is not None else f"N x {width}"
            raise LogError(f"{f}: {name}.{key} is {' x '.join(map(str, a.shape)) or 'a scalar'}, expected {want}; "
                           "check the structure (one row per sample)")
    else:
        a = np.atleast_1d(a)
        if a.ndim != 1 or (n is not None and a.shape[0] != n):
            raise LogError(f"{f}: {name}.{key} has {a.size} values, expected {n if n is not None else 'one per sample'} "
                           "(a column vector); check the structure")
    return np.asarray(a, dtype=np.float64)


def _axes(entry, key: str, what: str):
    """A per-axis [X Y Z] FRD profile value as RFU (3,) magnitudes, or None."""
    a = _field(entry, key, what, optional=True)
    if a is None:
        return None
    a = np.atleast_1d(a).ravel()
    if a.size == 1:
        a = np.repeat(a, 3)
    if a.size != 3:
        name, f, _ = entry
        raise LogError(f"{f}: {name}.{key} has {a.size} values, expected 3 (X Y Z); check the error profile")
    return a


# --------------------------------------------------------------------------------------------
# The structures -> records
# --------------------------------------------------------------------------------------------


def _scalar(entry, key):
    a = _field(entry, key, "imu", optional=True)
    if a is None or a.size == 0 or not np.all(np.isfinite(a)):
        return None
    return float(np.ravel(a)[0])


def imu_record(entry, rate_hz: float | None = None) -> tuple[ImuRecord, list[str]]:
    """The measured increments (RFU) of a NaveGo ``imu`` structure, and notes.

    ``dtheta_k = (wb_k - gb_sta) (t_k - t_{k-1})`` and ``dv_k = (fb_k - ab_sta) (t_k - t_{k-1})``:
    NaveGo's ``ins_gnss`` integrates sample ``k`` over the interval ending at ``t_k`` and
    removes the static biases ``gb_sta``/``ab_sta`` first (when the structure has them). The
    first sample's interval is ``1/freq`` (``rate_hz`` if given, else ``imu.freq``, else the median
    interval). FRD -> RFU.
    """
    name, f, _ = entry
    t = _field(entry, "t", "imu")
    n = t.size
    wb = _field(entry, "wb", "imu", width=3, n=n)
    fb = _field(entry, "fb", "imu", width=3, n=n)
    notes = []
    freq = rate_hz if rate_hz is not None else _scalar(entry, "freq")
    if freq is None or not freq > 0:
        d = np.diff(t)
        freq = 1.0 / float(np.median(d)) if d.size and np.median(d) > 0 else None
        if freq is None:
            raise LogError(f"{f}: {name}.t does not increase; NaveGo's imu.t must be the sample times (s), increasing")
    dt = np.empty(n)
    dt[0] = 1.0 / freq
    dt[1:] = np.diff(t)
    gb = _axes(entry, "gb_sta", "imu")
    ab = _axes(entry, "ab_sta", "imu")
    if ab is not None and np.max(np.abs(ab)) > _MAX_ACC_STATIC_BIAS:
        raise LogError(f"{f}: {name}.ab_sta = {np.array2string(ab, precision=4)} m/s^2 holds more than a bias (gravity?); "
                       "subtract it (NaveGo's Ekinox example uses ab_sta - [0 0 9.80665]) and save the file again")
    w = wb - (0.0 if gb is None else gb)
    a = fb - (0.0 if ab is None else ab)
    dtheta_b = rfu_to_frd(w * dt[:, None])
    dv_b = rfu_to_frd(a * dt[:, None])
    notes.append(f"IMU {name} ({f.name}) given as rates (NaveGo wb rad/s, fb m/s^2, body X-forward Y-right Z-down): "
                 f"increments = rate x interval (t_k - t_(k-1); the first sample's 1/freq = {1.0 / freq:.6g} s), "
                 "FRD -> RFU")
    if gb is not None or ab is not None:
        notes.append("NaveGo's static biases imu.gb_sta / imu.ab_sta removed from the rates, as NaveGo's ins_gnss does")
    return ImuRecord(t, dtheta_b, dv_b, rate_hz=rate_hz if rate_hz is not None else _scalar(entry, "freq")), notes


def _toml_list(a) -> str:
    return "[" + ", ".join("inf" if math.isinf(x) else repr(float(x)) for x in np.asarray(a, float)) + "]"


def imu_spec_toml(entry, dt_s: float) -> tuple[str | None, list[str]]:
    """A flightnav IMU spec (TOML, docs/sensors.md keys, axes Right Forward Up) of a NaveGo imu's error profile.

    ``arw`` -> ``gyro_arw_rad_sqrt_s`` ((rad/s)/sqrt(Hz) = rad/sqrt(s)); without it ``g_std sqrt(dt)``
    (the inverse of ``imu_si_errors``); ``vrw`` -> ``acc_vrw_m_s_sqrt_s``; ``gb_dyn``, ``gb_corr``
    -> ``gyro_markov_sigma_rad_s``, ``gyro_markov_tau_s`` (NaveGo's dynamic bias is a first-order
    Gauss-Markov process of that steady-state sigma, ``noise_b_dyn.m``); an infinite correlation
    time makes the dynamic bias a random constant (``gyro_bias_sigma``). ``gb_sta`` is removed
    from the data (:func:`imu_record`); what remains of it is the run-to-run part NaveGo draws,
    uniform within +-10 % (``noise_b_sta.m``), 1-sigma ``0.1 |gb_sta| / sqrt(3)`` ->
    ``gyro_bias_sigma_rad_s``. The same for the accelerometers (``a*``). X Y Z (FRD) ->
    Right Forward Up (magnitudes: a swap). None when the structure has no error profile.
    """
    name, f, _ = entry

    def ax(key):
        a = _axes(entry, key, "imu")
        return None if a is None else np.abs(rfu_to_frd(a))

    notes = []
    lines, found = [], []
    for s, unit, white_key, white_unit, std_key in (("g", "rad_s", "arw", "gyro_arw_rad_sqrt_s", "g_std"),
                                                   ("a", "m_s2", "vrw", "acc_vrw_m_s_sqrt_s", "a_std")):
        full = "gyro" if s == "g" else "acc"
        white = ax(white_key)
        if white is None and ax(std_key) is not None:
            white = ax(std_key) * math.sqrt(dt_s)
            found.append(f"{std_key} x sqrt(dt)")
        elif white is not None:
            found.append(white_key)
        if white is not None:
            if s == "g" and np.max(white) > _MAX_ARW_SI:
                raise LogError(f"{f}: {name}.arw = {np.array2string(white, precision=4)} looks like deg/sqrt(h), NaveGo's "
                               "manufacturer unit; give the structure imu_si_errors made (rad/s/sqrt(Hz))")
            lines.append(f"{white_unit} = {_toml_list(white)}")
        sta, dyn, corr = ax(f"{s}b_sta"), ax(f"{s}b_dyn"), ax(f"{s}b_corr")
        bias_var = np.zeros(3)
        if sta is not None:
            bias_var += (0.1 * sta / math.sqrt(3.0)) ** 2
            found.append(f"{s}b_sta")
        if dyn is not None:
            found.append(f"{s}b_dyn")
            tau = np.full(3, math.inf) if corr is None else corr
            gm = np.isfinite(tau) & (tau > 0) & (dyn > 0)
            if np.any(~gm & (dyn > 0)):
                bias_var += np.where(gm, 0.0, dyn**2)
                notes.append(f"imu.{s}b_dyn without a finite {s}b_corr: a random constant bias in the IMU model")
            if np.any(gm):
                lines.append(f"{full}_markov_sigma_{unit} = {_toml_list(np.where(gm, dyn, 0.0))}")
                lines.append(f"{full}_markov_tau_s = {_toml_list(np.where(gm, tau, math.inf))}")
                found.append(f"{s}b_corr")
        if np.any(bias_var > 0):
            lines.append(f"{full}_bias_sigma_{unit} = {_toml_list(np.sqrt(bias_var))}")
        rr = "arrw" if s == "g" else "vrrw"
        v = ax(rr)
        if v is not None and np.any(v > 0):
            notes.append(f"imu.{rr} (rate random walk) is not part of flightnav's IMU model: left out")
    if not lines:
        return None, notes
    head = [f"# flightnav IMU spec from the NaveGo error profile of {name} ({f.name}): {', '.join(found)};",
            "# axes Right Forward Up (NaveGo's X Y Z are forward, right, down); see docs/interop.md.",
            f'name = "navego-{name}"',
            f'description = "NaveGo imu error profile of {name} in {f.name}"']
    return "\n".join(head + lines) + "\n", notes


def _check_radians(entry, lat, lon, what: str) -> None:
    name, f, _ = entry
    if lat.size and (np.nanmax(np.abs(lat)) > math.pi / 2 + 1e-9 or np.nanmax(np.abs(lon)) > 2 * math.pi + 1e-9):
        raise LogError(f"{f}: {name}.lat / {name}.lon exceed 90 / 360 degrees as radians: they look like degrees; NaveGo's "
                       f"{what} keeps them in radians: save them multiplied by pi/180")


def gnss_record(entry) -> tuple[GnssRecord, list[str]]:
    """The receiver's fixes of a NaveGo ``gnss`` structure (ENU), and notes.

    Position sigmas from ``stdm`` ([lat lon h] m), else from ``std`` ([lat lon h] rad rad m,
    scaled by the radii at each fix: ``N = std_lat (R_M + h)``, ``E = std_lon (R_N + h) cos(lat)``);
    velocity sigmas from ``stdv`` ([Vn Ve Vd]); both NED -> ENU (a swap, no sign). A sigma <= 0
    becomes NaN (unknown).
    """
    name, f, _ = entry
    t = _field(entry, "t", "gnss")
    m = t.size
    lat, lon, h = (_field(entry, k, "gnss", n=m) for k in ("lat", "lon", "h"))
    _check_radians(entry, lat, lon, "gnss")
    notes = []
    vel = _field(entry, "vel", "gnss", width=3, n=m, optional=True)
    v_n = None if vel is None else enu_to_ned(vel)
    stdm = _field(entry, "stdm", "gnss", width=3, n=m, optional=True, broadcast=True)
    std = _field(entry, "std", "gnss", width=3, n=m, optional=True, broadcast=True)
    sig_pos = None
    if stdm is not None:
        sig_pos = np.abs(enu_to_ned(stdm))
    elif std is not None:
        R_M, R_N = radii(lat)
        north, east = std[:, 0] * (R_M + h), std[:, 1] * (R_N + h) * np.cos(lat)
        sig_pos = np.abs(np.column_stack([east, north, std[:, 2]]))
        notes.append(f"GNSS position sigmas from {name}.std (rad rad m) scaled by the radii of curvature at each fix")
    stdv = _field(entry, "stdv", "gnss", width=3, n=m, optional=True, broadcast=True)
    sig_vel = None if stdv is None else np.abs(enu_to_ned(stdv))
    for s in (sig_pos, sig_vel):
        if s is not None and np.any(s <= 0):
            s[s <= 0] = np.nan
            notes.append(f"GNSS sigmas <= 0 in {name} taken as unknown")
    larm = _field(entry, "larm", "gnss", optional=True)
    if larm is not None and larm.size == 3 and np.any(larm != 0):
        notes.append(f"{name}.larm {np.array2string(larm.ravel(), precision=3)} m (FRD) not applied: the fixes are taken "
                     "as of the IMU's position")
    notes.append(f"GNSS {name} ({f.name}): lat lon rad, h m, velocity NED -> ENU" + ("" if vel is not None else " (no velocity)"))
    return GnssRecord(t, lat, lon, h, v_n=v_n, sigma_pos_n=None if sig_pos is None else np.array(sig_pos),
                      sigma_vel_n=None if sig_vel is None else np.array(sig_vel)), notes


def reference_record(entry) -> tuple[ReferenceRecord, list[str]]:
    """The reference trajectory of a NaveGo ``ref`` structure (ENU, ``q_nb`` RFU -> ENU), and notes.

    Attitude from ``roll``, ``pitch``, ``yaw`` (ZYX from NED, yaw clockwise from north) through
    :func:`.common.q_nb_from_ned_euler`, else from ``DCMnb`` (N x 9, the nav-to-body matrix by
    columns: ``C_ned_frd = DCMnb^T``, ``C_enu_rfu = T C_ned_frd T``).
    """
    from flightnav.nav.attitude import dcm_to_q

    name, f, s = entry
    t = _field(entry, "t", "ref")
    k = t.size
    lat, lon, h = (_field(entry, c, "ref", n=k) for c in ("lat", "lon", "h"))
    _check_radians(entry, lat, lon, "ref")
    v_n = enu_to_ned(_field(entry, "vel", "ref", width=3, n=k))
    if all(c in s["fields"] for c in ("roll", "pitch", "yaw")):
        q = q_nb_from_ned_euler(*(_field(entry, c, "ref", n=k) for c in ("roll", "pitch", "yaw")))
        how = "roll, pitch, yaw"
    elif "DCMnb" in s["fields"]:
        C_nb_navego = _field(entry, "DCMnb", "ref", width=9, n=k).reshape(k, 3, 3).transpose(0, 2, 1)  # by columns
        C_ned_frd = C_nb_navego.transpose(0, 2, 1)
        T = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        q = dcm_to_q(T @ C_ned_frd @ T)
        how = "DCMnb"
    else:
        raise LogError(f"{f}: the NaveGo ref structure {name} has no attitude (roll, pitch, yaw or DCMnb); add it or give no ref")
    label = REFERENCE_LABEL if name == "ref" else f"NaveGo {name}"
    return (ReferenceRecord(t, lat, lon, h, v_n, q, label=label),
            [f"reference {name} ({f.name}): lat lon rad, h m, velocity NED -> ENU, attitude from {how} (NED ZYX)"])


def read(sources, *, config=None, mapping=None, rate_hz=None) -> MeasuredLog:
    """Read NaveGo ``.mat`` files (or a directory of them) as a :class:`MeasuredLog` (flightnav frames, SI)."""
    files = _mat_files(sources)
    roles, notes = find_structures(files)
    if config is not None:
        notes.append(f"--config {Path(config).name} ignored: NaveGo's IMU noise comes from the imu structure")
    if mapping is not None:
        notes.append(f"--mapping {Path(mapping).name} ignored (it is for csv)")
    imu, n_imu = imu_record(roles["imu"], rate_hz)
    dt_s = 1.0 / imu.rate_hz if imu.rate_hz else float(np.median(np.diff(imu.t_s)))
    model, n_model = imu_spec_toml(roles["imu"], dt_s)
    log = MeasuredLog(imu=imu, source_format="navego", source_files=[f.name for f in files],
                      time_system="NaveGo time (s; the source's own origin)", notes=n_imu)
    if model is not None:
        log.imu_model_toml = model
        log.imu_model_origin = f"the NaveGo error profile of {roles['imu'][0]} ({roles['imu'][1].name})"
    else:
        log.notes.append(f"{roles['imu'][0]} has no error profile (arw, vrw, gb_dyn...): no IMU noise model stored")
    log.notes.extend(n_model)
    if "gnss" in roles:
        log.gnss, n = gnss_record(roles["gnss"])
        log.notes.extend(n)
    else:
        log.notes.append("no NaveGo gnss structure: no GNSS fixes")
    if "ref" in roles:
        log.reference, n = reference_record(roles["ref"])
        log.notes.extend(n)
    log.notes.extend(notes)
    return log
