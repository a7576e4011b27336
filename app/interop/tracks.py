"""KML and GPX export: the true, pure-SINS and SINS/BDII tracks for Google Earth and map tools.

The navigators run as ``flightnav replay`` runs them (:mod:`app.replay`, run 0): the flight file
through the pipeline's sensor stage with the flight's sensors, seeds and outages, the pure SINS
(two-sample attitude, its vertical channel damped by the barometric altimeter, or free when the
scenario has none) and the closed-loop SINS/BDII filter, both from the replay's initial state.
The tracks are their positions, and the truth's, at every SINS update whose number is a multiple
of ``round(TRACK_STEP_S / (2 ts))`` (about 1 Hz: the replay's figure series).

Plain XML from :mod:`xml.etree.ElementTree`: KML 2.2 (one ``Placemark`` with a ``LineString``
per track, ``lon,lat,h``) and GPX 1.1 (one ``trk`` per track, ``trkpt lat lon`` with ``ele``
and, when the flight has a readable ``created_utc``, ``time``). Degrees with 9 decimals (0.1 mm),
heights in metres with 3 decimals. Heights are flightnav's, above the WGS-84 ellipsoid; KML's
``absolute`` and GPX's ``ele`` mean above mean sea level, so a viewer shows them offset by the
geoid height (tens of metres); docs/interop.md.
"""

from __future__ import annotations

import datetime as _dt
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from flightnav.nav import sensors as S

from .. import pipeline as P
from ..navsetup import load_specs, scenario_choice
from ..replay import ReplaySettings, make_navigators
from ..sources import FlightFileSource
from .common import BLOCK_ROWS, ExportError, SensorRun

__all__ = ["TRACK_STEP_S", "TRACK_NAMES", "KML_FILE", "GPX_FILE", "KML_NS", "GPX_NS", "Tracks", "navigate_tracks",
           "kml_tree", "gpx_tree", "write_kml", "write_gpx"]

#: Spacing of the track points, s (rounded to whole SINS updates).
TRACK_STEP_S = 1.0
#: The tracks, in the files' order: the truth, the pure SINS, the SINS/BDII filter.
TRACK_NAMES = ("truth", "sins", "sins_bdii")
_TITLES = {"truth": "truth", "sins": "pure SINS", "sins_bdii": "SINS/BDII"}
#: KML line colours, aabbggrr: truth white, SINS red, SINS/BDII green.
_KML_COLOURS = {"truth": "ffffffff", "sins": "ff0000ff", "sins_bdii": "ff00ff00"}
KML_FILE = "tracks.kml"
GPX_FILE = "tracks.gpx"
KML_NS = "http://www.opengis.net/kml/2.2"
GPX_NS = "http://www.topografix.com/GPX/1/1"
_DEG_FMT = "%.9f"
_H_FMT = "%.3f"


class Tracks:
    """The three tracks at the same times: ``t`` (m,) s and ``pos[name]`` (m, 3) lat, lon (rad), h (m);
    ``vertical`` is the pure SINS's vertical channel (``"baro"`` or ``"free"``)."""

    def __init__(self, t: np.ndarray, pos: dict, vertical: str):
        self.t, self.pos, self.vertical = t, pos, vertical


class _Recorder:
    """Pipeline consumer: the navigators' and the truth's positions at every ``dec``-th SINS update."""

    def __init__(self, dec: int):
        self.dec = dec
        self.t, self.pos = [], {n: [] for n in TRACK_NAMES}

    def consume(self, block, aiding, steps) -> None:
        sol = steps["sins"].solutions
        pick = np.nonzero(sol.pair % self.dec == 0)[0]
        rows = 2 * sol.pair[pick] - block.row0  # update ``pair`` ends at reference row ``2 pair``
        ref = block.reference
        self.t.append(ref["time_s"][rows])
        self.pos["truth"].append(np.column_stack([ref["lat_rad"][rows], ref["lon_rad"][rows], ref["h_m"][rows]]))
        self.pos["sins"].append(sol.pos[pick])
        kf = steps["sins_bdii"].solutions  # the same updates as the pure SINS's
        self.pos["sins_bdii"].append(kf.pos[kf.pair % self.dec == 0])


def navigate_tracks(run: SensorRun) -> Tracks:
    """Run the replay's pure SINS and SINS/BDII on ``run``'s flight, sensors and seeds; their tracks and the truth's."""
    if run.measured:  # its own stage and source (recorded sensors; no altimeter loop: the vertical runs free)
        specs, vertical, source, stage = run.specs, "height-aid", run.source, run.stage
        init = run.initial_state()
        t0 = float(run.source.t0)
    else:
        choice = dict(run.choice, baro=scenario_choice(run.flight)[0]["baro"])
        try:
            specs = load_specs(choice)
        except S.SensorSpecError as exc:  # the scenario's altimeter (the other sensors were read by SensorRun)
            raise ExportError(str(exc)) from None
        vertical = "baro" if specs.baro is not None else "free"
        source = FlightFileSource(run.flight, BLOCK_ROWS)
        init = P.initial_state(source.start, specs.initial, run.seeds["initial_errors"])
        stage = P.SensorStage(specs, run.seeds, source.ts, outages=run.outages_s)
        t0 = 0.0
    navigators = make_navigators(ReplaySettings(vertical=vertical), specs, init, source.ts, keep_covariance=False, t0=t0)
    rec = _Recorder(max(1, int(round(TRACK_STEP_S / (2 * source.ts)))))
    try:
        P.Pipeline(stage, navigators, [rec]).run(source)
    except P.PipelineError as exc:
        raise ExportError(str(exc)) from None
    cat = lambda xs, k: np.concatenate(xs) if xs else np.zeros((0,) + k)  # noqa: E731
    return Tracks(cat(rec.t, ()), {n: cat(rec.pos[n], (3,)) for n in TRACK_NAMES}, vertical)


def _deg(x) -> str:
    return _DEG_FMT % float(np.degrees(x))


def kml_tree(tracks: Tracks, name: str) -> ET.ElementTree:
    """A KML 2.2 document: a style and a ``Placemark``/``LineString`` (``lon,lat,h``) per track."""
    ET.register_namespace("", KML_NS)
    q = lambda tag: f"{{{KML_NS}}}{tag}"  # noqa: E731
    kml = ET.Element(q("kml"))
    doc = ET.SubElement(kml, q("Document"))
    ET.SubElement(doc, q("name")).text = name
    for n in TRACK_NAMES:
        style = ET.SubElement(doc, q("Style"), id=n)
        line = ET.SubElement(style, q("LineStyle"))
        ET.SubElement(line, q("color")).text = _KML_COLOURS[n]
        ET.SubElement(line, q("width")).text = "2"
    for n in TRACK_NAMES:
        pm = ET.SubElement(doc, q("Placemark"))
        ET.SubElement(pm, q("name")).text = _TITLES[n]
        ET.SubElement(pm, q("styleUrl")).text = f"#{n}"
        ls = ET.SubElement(pm, q("LineString"))
        ET.SubElement(ls, q("altitudeMode")).text = "absolute"
        p = tracks.pos[n]
        ET.SubElement(ls, q("coordinates")).text = " ".join(
            f"{_deg(lon)},{_deg(lat)},{_H_FMT % h}" for lat, lon, h in p)
    return ET.ElementTree(kml)


def _utc0(created_utc) -> _dt.datetime | None:
    try:
        t = _dt.datetime.fromisoformat(str(created_utc))
    except (TypeError, ValueError):
        return None
    return t.replace(tzinfo=_dt.timezone.utc) if t.tzinfo is None else t.astimezone(_dt.timezone.utc)


def gpx_tree(tracks: Tracks, name: str, created_utc=None) -> ET.ElementTree:
    """A GPX 1.1 document: a ``trk``/``trkseg`` per track, ``trkpt lat lon`` with ``ele`` (and ``time``)."""
    ET.register_namespace("", GPX_NS)
    q = lambda tag: f"{{{GPX_NS}}}{tag}"  # noqa: E731
    gpx = ET.Element(q("gpx"), version="1.1", creator="flightnav")
    meta = ET.SubElement(gpx, q("metadata"))
    ET.SubElement(meta, q("name")).text = name
    t0 = _utc0(created_utc)
    stamps = None
    if t0 is not None:
        stamps = [(t0 + _dt.timedelta(seconds=float(t))).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z" for t in tracks.t]
    for n in TRACK_NAMES:
        trk = ET.SubElement(gpx, q("trk"))
        ET.SubElement(trk, q("name")).text = _TITLES[n]
        seg = ET.SubElement(trk, q("trkseg"))
        for i, (lat, lon, h) in enumerate(tracks.pos[n]):
            pt = ET.SubElement(seg, q("trkpt"), lat=_deg(lat), lon=_deg(lon))
            ET.SubElement(pt, q("ele")).text = _H_FMT % h
            if stamps is not None:
                ET.SubElement(pt, q("time")).text = stamps[i]
    return ET.ElementTree(gpx)


def _save(tree: ET.ElementTree, path: Path) -> None:
    ET.indent(tree)
    tree.write(path, encoding="UTF-8", xml_declaration=True)


def _readme(tracks: Tracks, what: str) -> list[str]:
    vert = ("damped by the scenario's barometric altimeter" if tracks.vertical == "baro"
            else "free (the scenario has no altimeter)")
    return [
        f"## {what}",
        "",
        f"Three tracks, {len(tracks.t)} points each (every {TRACK_STEP_S:g} s of flight, at the SINS updates): the truth, "
        f"the pure SINS (two-sample attitude, vertical channel {vert}) and the closed-loop SINS/BDII filter, both run "
        "as `flightnav replay` runs them with these sensors and seeds, from its initial state. Latitude and longitude "
        "in degrees with 9 decimals, heights in metres with 3 decimals above the WGS-84 ellipsoid (map tools read them "
        "as above mean sea level: offset by the geoid height).",
    ]


def write_kml(run: SensorRun, out: Path, **_) -> list[str]:
    """Write ``tracks.kml`` of ``run`` into ``out``; returns the README lines that describe it."""
    tracks = navigate_tracks(run)
    _save(kml_tree(tracks, f"flightnav {run.flight.path.name}"), out / KML_FILE)
    return _readme(tracks, f"KML file (`{KML_FILE}`, KML 2.2: one Placemark with a LineString per track)")


def write_gpx(run: SensorRun, out: Path, **_) -> list[str]:
    """Write ``tracks.gpx`` of ``run`` into ``out``; returns the README lines that describe it."""
    tracks = navigate_tracks(run)
    _save(gpx_tree(tracks, f"flightnav {run.flight.path.name}", run.attrs.get("created_utc")), out / GPX_FILE)
    lines = _readme(tracks, f"GPX file (`{GPX_FILE}`, GPX 1.1: one trk per track)")
    if _utc0(run.attrs.get("created_utc")) is not None:
        lines.append("Point times are the flight's `created_utc` plus flight time (UTC).")
    return lines
