"""CSV export: one file per group (truth, imu, gnss, pilot, events), header names with frames and units;
and CSV import (:func:`read`, any CSV described by a TOML mapping: :mod:`.csv_read`).

Plain comma-separated text with one header line, readable by ``pandas.read_csv``, MATLAB
``readtable`` and ``numpy.genfromtxt(..., delimiter=",", names=True)``. Numbers are written with
17 significant digits (``%.17g``: float64 round-trips exactly); frames are flightnav's own
(navigation ENU, body Right-Forward-Up, :mod:`flightnav.nav`), angles in degrees where the name says
``_deg``. docs/interop.md has the column tables.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .common import SensorRun, write_rows

__all__ = ["FILES", "COLUMNS", "write", "read"]

#: Column names per file.
COLUMNS = {
    "truth.csv": ["time_s", "lat_deg", "lon_deg", "h_m", "v_e_m_s", "v_n_m_s", "v_u_m_s", "q_nb_w", "q_nb_x", "q_nb_y",
                  "q_nb_z", "roll_deg", "pitch_deg", "heading_deg", "omega_ib_b_r_rad_s", "omega_ib_b_f_rad_s",
                  "omega_ib_b_u_rad_s", "f_b_r_m_s2", "f_b_f_m_s2", "f_b_u_m_s2"],
    "imu.csv": ["time_s", "dtheta_b_r_rad", "dtheta_b_f_rad", "dtheta_b_u_rad", "dv_b_r_m_s", "dv_b_f_m_s", "dv_b_u_m_s"],
    "gnss.csv": ["time_s", "lat_deg", "lon_deg", "h_m", "v_e_m_s", "v_n_m_s", "v_u_m_s", "sigma_pos_e_m", "sigma_pos_n_m",
                 "sigma_pos_u_m", "sigma_vel_e_m_s", "sigma_vel_n_m_s", "sigma_vel_u_m_s"],
    "pilot.csv": ["time_s", "roll_norm", "pitch_norm", "rudder_norm", "throttle_norm"],
    "events.csv": ["time_s", "kind", "detail"],
}
#: The files of a CSV export.
FILES = tuple(COLUMNS)
_FMT = "%.17g"


def _open(out: Path, name: str):
    fh = open(out / name, "w", newline="")
    fh.write(",".join(COLUMNS[name]) + "\n")
    return fh


def write(run: SensorRun, out: Path, **_) -> list[str]:
    """Write the CSV files of ``run`` into ``out``; returns the README lines that describe them."""
    files = {name: _open(out, name) for name in ("truth.csv", "imu.csv", "gnss.csv")}
    try:
        for block, aid in run.blocks():
            write_rows(files["imu.csv"], [block.t_s, aid.dtheta_b, aid.dv_b], _FMT, ",")
            fx = aid.fixes
            if fx is not None and len(fx):
                fx = fx.valid_only()
                write_rows(files["gnss.csv"], [fx.t, np.degrees(fx.lat), np.degrees(fx.lon), fx.h, fx.v_n, fx.sigma_pos_n,
                                               fx.sigma_vel_n], _FMT, ",")
            tr = block.reference_new()
            write_rows(files["truth.csv"], [tr["time_s"], np.degrees(tr["lat_rad"]), np.degrees(tr["lon_rad"]), tr["h_m"],
                                            tr["v_n"], tr["q_nb"], np.degrees(run.truth_rows("euler_rad", block)),
                                            run.truth_rows("omega_ib_b", block), run.truth_rows("f_b", block)], _FMT, ",")
    finally:
        for fh in files.values():
            fh.close()
    fl = run.flight
    from .csv_read import FLIGHTNAV_MAPPING, MAPPING_NAME

    (out / MAPPING_NAME).write_text(FLIGHTNAV_MAPPING, encoding="utf-8")  # `flightnav import csv DIR` reads it back
    with _open(out, "pilot.csv") as fh:  # (a measured flight has no pilot: the header alone)
        if fl.has("pilot"):
            write_rows(fh, [fl.dataset("pilot/time_s"), fl.dataset("pilot/controls")], _FMT, ",")
    with _open(out, "events.csv") as fh:
        w = csv.writer(fh, lineterminator="\n")
        for t, kind, detail in fl.events:
            w.writerow([_FMT % float(t), kind, detail])
    return [
        "## CSV files",
        "",
        "One header line, comma-separated, numbers with 17 significant digits; navigation frame East-North-Up, body "
        "frame Right-Forward-Up (suffixes `_e _n _u`, `_r _f _u`), units in the names (`_deg`, `_m`, `_m_s`, `_rad`).",
        "",
        "- `truth.csv`: the truth at the IMU rate (position, ENU velocity, attitude quaternion wxyz and flightnav's Euler "
        "angles, body rates, specific force).",
        "- `imu.csv`: the measured increments at each interval's end time, sensor errors included.",
        "- `gnss.csv`: the receiver's valid fixes (outage epochs left out) with their 1-sigma per ENU axis.",
        "- `pilot.csv`: the pilot's normalized controls (roll, pitch, rudder in [-1, 1], throttle in [0, 1]).",
        "- `events.csv`: the flight's events (time, kind, detail; quoted where needed).",
        "- `mapping.toml`: the mapping `flightnav import csv` reads these files with (`flightnav import csv DIR -o F.h5`).",
    ]


def read(sources, *, config=None, mapping=None, rate_hz=None):
    """``flightnav import csv``: CSV files through a TOML mapping as a
    :class:`flightnav.app.flightfile.MeasuredLog` (:func:`.csv_read.read`)."""
    from .csv_read import read as _read

    return _read(sources, config=config, mapping=mapping, rate_hz=rate_hz)
