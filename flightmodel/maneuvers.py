"""Maneuver definitions flown by the virtual pilot, and their scenario-file schema.

A maneuver is an immutable record in SI units (m, s, rad, m/s). Scenario files spell the
same fields with unit suffixes (``bank_deg``, ``alt_m``, ``duration_s``...);
:func:`parse_maneuver` is the one place that converts and validates them.

Maneuver types (scenario key ``type``):

``hold``
    Hold altitude, heading and airspeed for ``duration_s``. Optional ``alt_m``,
    ``heading_deg``, ``airspeed_m_s`` (default: the values when the maneuver starts).
``wings_level``
    Wings level, pitch attitude held at its value at the start, for ``duration_s``.
``turn``
    Coordinated turn to ``heading_deg`` at ``bank_deg`` (default 25), ``direction`` one of
    ``shortest`` (default), ``left``, ``right``; altitude held. Ends on the heading.
``climb``
    Climb or descend to ``alt_m`` at ``rate_m_s`` (default 3, magnitude), heading held.
    Ends at the altitude.
``speed``
    Change airspeed to ``airspeed_m_s`` with throttle, altitude and heading held. Ends when
    within 1 m/s for 5 s, or after ``timeout_s`` (default 180).
``roll_doublet``
    Bank ``amplitude_deg`` (default 15) one way then the other, each for ``period_s / 2``
    (default period 6 s), then wings level.
``pitch_doublet``
    Pitch ``amplitude_deg`` (default 3) up then down around the held pitch, each for
    ``period_s / 2`` (default 4 s).
``s_turns``
    ``count`` (default 4) alternating turns at ``bank_deg`` (default 20), each
    ``half_period_s`` long (default 30), altitude held.
``wobble``
    Sustained sinusoidal roll (``roll_amplitude_deg``, default 8) and pitch
    (``pitch_amplitude_deg``, default 2) at ``period_s`` (default 10; pitch at a different,
    incommensurate rate) for ``duration_s``, altitude and mean heading held.

Every maneuver accepts an optional ``label`` (string) recorded in the flight's events.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightnav.nav.tomlcheck import Checker, show
from flightnav.nav.units import DEG


@dataclass(frozen=True)
class Maneuver:
    """One maneuver, SI units. ``None`` means 'the value when the maneuver starts'."""

    type: str
    label: str = ""
    duration_s: float | None = None
    alt_m: float | None = None
    heading_rad: float | None = None
    airspeed_m_s: float | None = None
    bank_rad: float | None = None
    direction: str = "shortest"
    rate_m_s: float | None = None
    amplitude_rad: float | None = None
    period_s: float | None = None
    half_period_s: float | None = None
    count: int | None = None
    roll_amplitude_rad: float | None = None
    pitch_amplitude_rad: float | None = None
    timeout_s: float | None = None


# scenario key -> (field name, scale to SI, kind) ; kind: "float" | "int" | "str"
KEYS = {
    "duration_s": ("duration_s", 1.0, "float"),
    "alt_m": ("alt_m", 1.0, "float"),
    "heading_deg": ("heading_rad", DEG, "float"),
    "airspeed_m_s": ("airspeed_m_s", 1.0, "float"),
    "bank_deg": ("bank_rad", DEG, "float"),
    "direction": ("direction", None, "str"),
    "rate_m_s": ("rate_m_s", 1.0, "float"),
    "amplitude_deg": ("amplitude_rad", DEG, "float"),
    "period_s": ("period_s", 1.0, "float"),
    "half_period_s": ("half_period_s", 1.0, "float"),
    "count": ("count", None, "int"),
    "roll_amplitude_deg": ("roll_amplitude_rad", DEG, "float"),
    "pitch_amplitude_deg": ("pitch_amplitude_rad", DEG, "float"),
    "timeout_s": ("timeout_s", 1.0, "float"),
    "label": ("label", None, "str"),
}

#: type -> (required keys, optional keys with defaults in scenario units)
SCHEMA: dict[str, tuple[tuple[str, ...], dict[str, object]]] = {
    "hold": (("duration_s",), {"alt_m": None, "heading_deg": None, "airspeed_m_s": None}),
    "wings_level": (("duration_s",), {}),
    "turn": (("heading_deg",), {"bank_deg": 25.0, "direction": "shortest"}),
    "climb": (("alt_m",), {"rate_m_s": 3.0}),
    "speed": (("airspeed_m_s",), {"timeout_s": 180.0}),
    "roll_doublet": ((), {"amplitude_deg": 15.0, "period_s": 6.0}),
    "pitch_doublet": ((), {"amplitude_deg": 3.0, "period_s": 4.0}),
    "s_turns": ((), {"bank_deg": 20.0, "half_period_s": 30.0, "count": 4}),
    "wobble": (("duration_s",), {"roll_amplitude_deg": 8.0, "pitch_amplitude_deg": 2.0, "period_s": 10.0}),
}

#: Limits on values, scenario units: key -> (min, max), inclusive.
LIMITS = {
    "duration_s": (0.1, 1.0e6),
    "alt_m": (0.0, 20000.0),
    "heading_deg": (0.0, 360.0),
    "airspeed_m_s": (10.0, 700.0),
    "bank_deg": (1.0, 75.0),
    "rate_m_s": (0.1, 100.0),
    "amplitude_deg": (0.1, 60.0),
    "period_s": (0.5, 600.0),
    "half_period_s": (1.0, 600.0),
    "count": (1, 1000),
    "roll_amplitude_deg": (0.0, 60.0),
    "pitch_amplitude_deg": (0.0, 20.0),
    "timeout_s": (1.0, 1.0e5),
}

DIRECTIONS = ("shortest", "left", "right")


def parse_maneuver(table: dict, where: str = "maneuver", check: Checker | None = None) -> Maneuver:
    """Validate one scenario-file maneuver table and convert it to SI.

    Parameters
    ----------
    table : dict
        The TOML table, e.g. ``{"type": "turn", "heading_deg": 90, "bank_deg": 25}``.
    where : str
        Where the table sits in the file (``"pilot.maneuvers[3]"``), used in messages.
    check : nav.tomlcheck.Checker, optional
        The checker of the file (its name and exception class); default: messages without a
        file name, raised as :class:`~flightnav.nav.tomlcheck.ConfigError`.

    Raises
    ------
    ValueError
        (``check``'s error class) One line naming the key, the problem and what is allowed.
    """
    ck = check if check is not None else Checker("")
    if not isinstance(table, dict):
        ck.fail(where, "must be a table with a 'type' key")
    kind = table.get("type")
    if not isinstance(kind, str) or kind not in SCHEMA:
        problem = "required" if "type" not in table else f"{show(kind)} is not a maneuver"
        ck.fail(f"{where}.type", f"{problem}; allowed: {', '.join(SCHEMA)}")
    required, optional = SCHEMA[kind]
    allowed = set(required) | set(optional) | {"type", "label"}
    for key in table:
        if key not in allowed:
            ck.fail(f"{where}.{key}", f"unknown key for a '{kind}' maneuver; allowed: {', '.join(sorted(allowed - {'type'}))}")
    for key in required:
        if key not in table:
            ck.fail(f"{where}.{key}", f"required for a '{kind}' maneuver")
    values = dict(optional)
    values.update({k: v for k, v in table.items() if k != "type"})
    fields: dict[str, object] = {}
    for key, value in values.items():
        if value is None:
            continue
        name, scale, vkind = KEYS[key]
        at = f"{where}.{key}"
        if vkind == "str":
            fields[name] = ck.string(at, value, DIRECTIONS if key == "direction" else None)
        elif vkind == "int":
            fields[name] = ck.integer(at, value, *LIMITS[key])
        else:
            fields[name] = ck.number(at, value, *LIMITS[key]) * scale
    if "heading_rad" in fields:
        fields["heading_rad"] = math.fmod(fields["heading_rad"], 2.0 * math.pi)
    return Maneuver(type=kind, **fields)
