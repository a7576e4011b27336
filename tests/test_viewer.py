"""The Rerun viewer (app/viewer.py, app/viewerlayout.py): what lands in the .rrd, decimation, bounded tracks, spawn errors.

The recordings are read back with ``rerun.chunk.RrdReader`` (rerun-sdk 0.41): a file holds a
recording store and, separately, the blueprint store the viewer lays out from. The order of an
entity's chunks in the file is not fixed (a static series-style chunk may come before or after
its first data chunk), so tests pick chunks by their columns (:func:`_chunks`), never by position.
Costs (CPU per simulated second) are measured by ``bench/unit_costs.py``, not asserted here.
"""

from __future__ import annotations

import math
import sys
from collections import defaultdict

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from flightnav import assets
from flightnav.app import viewer as V
from flightnav.app import viewerlayout as VL
from flightnav.app.demoflight import feed, synthetic_flight
from flightnav.nav import earth

DURATION = 120.0
RATE = 200.0


def _read(path):
    """Per entity: rows, sim_time values (s), component columns, static flag; and the blueprint."""
    reader = RrdReader(path)
    recs, bps = reader.recordings(), reader.blueprints()
    assert len(recs) == 1 and len(bps) == 1
    ents = defaultdict(lambda: {"rows": 0, "t": [], "cols": set(), "static": False, "data": []})
    for chunk in reader.stream(store=recs[0]):
        e = ents[chunk.entity_path]
        rb = chunk.to_record_batch()
        e["static"] |= chunk.is_static
        if not chunk.is_static:  # static rows (series styles, the mesh) are not samples
            e["rows"] += chunk.num_rows
        e["cols"].update(rb.schema.names)
        if "sim_time" in rb.schema.names:
            e["t"].append(rb.column("sim_time").cast("int64").to_numpy() / 1e9)
        e["data"].append((chunk.is_static, rb))
    for e in ents.values():
        e["t"] = np.sort(np.concatenate(e["t"])) if e["t"] else np.zeros(0)
        # Static chunks first, whatever order the file had: a test that took chunks by position
        # would then fail every time instead of on some machines (see _chunks).
        e["data"] = [rb for _, rb in sorted(e["data"], key=lambda c: not c[0])]
    views, containers = [], []
    for chunk in reader.stream(store=bps[0]):
        rb = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" in rb.schema.names:
            views += [v[0] for v in rb.column("ViewBlueprint:class_identifier").to_pylist() if v]
        if "ContainerBlueprint:display_name" in rb.schema.names:
            containers += [v[0] for v in rb.column("ContainerBlueprint:display_name").to_pylist() if v]
    return recs[0], bps[0], dict(ents), views, containers


def _chunks(e, column):
    """The record batches of entity ``e`` (from :func:`_read`) that hold ``column``."""
    out = [rb for rb in e["data"] if column in rb.schema.names]
    assert out, f"no chunk with {column}"
    return out


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A synthetic 2-minute flight (circle at 29 deg N), fed in 1 s blocks, read back."""
    path = tmp_path_factory.mktemp("viewer") / "flight.rrd"
    f = synthetic_flight(DURATION, RATE)
    v = V.Viewer(f["lat"][0], f["lon"][0], f["h"][0], rrd_path=path, recording_name="test flight")
    feed(v, f)
    v.close()
    return f, v, _read(path)


def _hz_ok(t, hz=50.0):
    """Rows at least 1/hz apart (1 us slack: times are whole ns in the file), so <= hz in any second."""
    counts = np.searchsorted(t, t + 1.0 - 2e-6) - np.arange(t.size)
    return bool(np.all(np.diff(t) >= 1.0 / hz - 2e-6) and counts.max() <= hz)


def test_recording_and_blueprint_stores(recorded):
    _, _, (rec, bp, _, views, containers) = recorded
    assert rec.application_id == "flightnav" and bp.application_id == "flightnav"
    assert views.count("3D") == 2 and views.count("Map") == 1 and views.count("TextLog") == 1
    # 8 position + 6 velocity + 6 attitude + 6 sensor + 6 innovation plots + controls.
    assert views.count("TimeSeries") == 8 + 6 + 6 + 6 + 6 + 1
    for name in ("Navigation errors", "Position error", "Velocity error", "Attitude error",
                 "Sensor errors", "Innovations", "Pilot and events"):
        assert name in containers


def test_entity_paths(recorded):
    _, v, (_, _, ents, _, _) = recorded
    expected = [
        "/world", "/world/start", "/world/aircraft", "/world/aircraft/body", "/world/aircraft/body/mesh",
        "/world/true/track/tail", "/world/true/track/l00", "/world/sins/track/tail", "/world/sins/track/l00",
        "/world/sins_bdii/track/tail", "/world/sins_bdii/track/l00", "/world/fixes/tail", "/world/fixes/l00",
        "/map/true/tail", "/map/true/l00", "/map/sins/l00", "/map/sins_bdii/l00", "/map/fixes/l00",
        "/map/aircraft", "/map/start",
        "/errors/sins/position", "/errors/sins/velocity", "/errors/sins/attitude",
        "/errors/sins_bdii/position", "/errors/sins_bdii/position/sigma3", "/errors/sins_bdii/velocity/sigma3",
        "/errors/sins_bdii/attitude/sigma3",
        "/sensors/gyro/estimated", "/sensors/gyro/true", "/sensors/gyro/estimated/sigma3",
        "/sensors/acc/estimated", "/sensors/acc/true",
        "/filter/innovation", "/filter/innovation/sigma3", "/pilot/controls", "/events",
    ]
    missing = [p for p in expected if p not in ents]
    assert not missing, missing
    # The pure SINS has no filter, so no sigma series.
    assert "/errors/sins/position/sigma3" not in ents or ents["/errors/sins/position/sigma3"]["t"].size == 0
    # Mesh: a static GLB asset under a static glTF->RFU transform; the pose is temporal.
    mesh = ents["/world/aircraft/body/mesh"]
    assert mesh["static"] and "Asset3D:blob" in mesh["cols"] and "Transform3D:mat3x3" in mesh["cols"]
    blob = _chunks(mesh, "Asset3D:blob")[0].column("Asset3D:blob").to_pylist()[0][0]
    assert bytes(blob[:4]) == b"glTF"
    assert "Transform3D:translation" in ents["/world/aircraft"]["cols"]
    assert "Transform3D:quaternion" in ents["/world/aircraft/body"]["cols"]
    assert set(v.entity_paths()) <= {p.lstrip("/") for p in ents}


def test_row_counts_follow_decimation(recorded):
    f, _, (_, _, ents, _, _) = recorded
    n50 = int(DURATION * 50)
    # Truth 200 Hz, errors at the 100 Hz SINS update rate, controls 200 Hz: all -> 50 Hz exactly.
    for p in ("/world/aircraft", "/world/aircraft/body", "/pilot/controls", "/errors/sins/position", "/errors/sins/velocity",
              "/errors/sins/attitude", "/errors/sins_bdii/position", "/errors/sins_bdii/attitude"):
        e = ents[p]
        assert e["rows"] == n50, (p, e["rows"])
        assert _hz_ok(e["t"]), p
    # 1 Hz series pass through untouched; innovations only where there was a fix.
    n_fix = len(f["tf"])
    for p in ("/errors/sins_bdii/position/sigma3", "/sensors/gyro/estimated", "/sensors/acc/true"):
        assert ents[p]["rows"] == n_fix, p
    assert ents["/filter/innovation"]["rows"] == int(f["fix_valid"].sum()) < n_fix
    # Values: 4 columns of position errors (horizontal, E, N, U), 8 of their sigma bounds.
    rb = _chunks(ents["/errors/sins_bdii/position"], "Scalars:scalars")[0]
    row = np.asarray(rb.column("Scalars:scalars").to_pylist()[0])
    assert row.shape == (4,) and math.isclose(row[0], math.hypot(row[1], row[2]), rel_tol=1e-9)
    rb = _chunks(ents["/errors/sins_bdii/position/sigma3"], "Scalars:scalars")[0]
    srow = np.asarray(rb.column("Scalars:scalars").to_pylist()[0])
    assert srow.shape == (8,) and np.allclose(srow[0::2], -srow[1::2]) and np.all(srow[0::2] > 0)


def test_time_ranges(recorded):
    f, _, (_, _, ents, _, _) = recorded
    t_end = f["t"][-1]
    for p, lo, hi in (("/world/aircraft", 0.0, t_end - 0.015), ("/errors/sins/position", 0.005, t_end - 0.01),
                      ("/pilot/controls", 0.0, t_end - 0.015), ("/sensors/gyro/true", 0.0, f["tf"][-1])):
        t = ents[p]["t"]
        assert t[0] == pytest.approx(lo, abs=1e-6) and t[-1] == pytest.approx(hi, abs=1e-6), p
    # Tracks are updated up to the end (the last decimated track point, 2 Hz).
    for p, last in (("/world/true/track/tail", t_end - 0.495), ("/map/true/tail", t_end - 0.495),
                    ("/map/sins/tail", t_end - 0.49), ("/world/sins_bdii/track/tail", t_end - 0.49)):
        assert ents[p]["t"][-1] == pytest.approx(last, abs=1e-6), p
    # Every timed entity lives on sim_time only (no log_time / log_tick).
    for p, e in ents.items():
        assert not {"log_time", "log_tick"} & e["cols"], p


def test_tracks_reconstruct(recorded):
    """Latest-at union of the track entities at the end equals the whole 2 Hz true track."""
    f, v, (_, _, ents, _, _) = recorded
    parts = {}
    for p, e in ents.items():
        if p.startswith("/world/true/track/"):
            last = None
            for rb in _chunks(e, "LineStrips3D:strips"):
                t = rb.column("sim_time").cast("int64").to_numpy()
                strips = rb.column("LineStrips3D:strips").to_pylist()
                for ti, s in zip(t, strips, strict=True):
                    if last is None or ti >= last[0]:
                        last = (ti, s)
            parts[p.rsplit("/", 1)[1]] = np.asarray(last[1][0]) if last[1] else np.zeros((0, 3))
    levels = sorted((k for k in parts if k.startswith("l")), reverse=True)  # highest level = oldest
    pts = [parts[k] for k in levels if len(parts[k])] + ([parts["tail"]] if len(parts["tail"]) else [])
    got = np.vstack([pts[0]] + [p[1:] for p in pts[1:]])  # consecutive parts share their joint point
    j = np.arange(0, len(f["t"]), int(RATE / 2))
    want = v.enu(f["lat"][j], f["lon"][j], f["h"][j])
    assert got.shape == want.shape
    assert np.allclose(got, want, atol=0.01)  # float32 in the file


def test_flushes_follow_simulated_time(recorded):
    """Fed as fast as possible: sends about once a wall-clock second, at the latest every 30 s of
    flight and never more than once per simulated second, however fast or slow the machine.
    (Its CPU cost, ~5 ms per simulated second in docs/viewer.md, is measured by bench/unit_costs.py.)"""
    _, v, _ = recorded
    assert DURATION / 30.0 <= v.stats.flushes <= DURATION


def test_decimator_is_block_independent():
    t = np.cumsum(np.random.default_rng(1).uniform(0.001, 0.006, 40000))
    whole = VL.Decimator(50.0).select(t)
    d = VL.Decimator(50.0)
    cuts = np.sort(np.random.default_rng(2).choice(len(t), 300, replace=False))
    parts = [a + d.select(t[a:b]) for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(t)], strict=True)]
    assert np.array_equal(whole, np.concatenate(parts))
    assert _hz_ok(t[whole]) and len(whole) >= 50 * (t[-1] - t[0]) / (1 + 0.006 * 50)
    assert np.array_equal(VL.Decimator(None).select(t[:10]), np.arange(10))


@pytest.mark.parametrize("line", [True, False])
def test_growing_set_bounded_and_complete(line):
    """A 5-hour track at 2 Hz: each flush sends O(piece) points; the entities always hold the set."""
    latest, sent = {}, []

    def log(path, t, pts):
        latest[path] = pts
        sent.append(len(pts))

    g = VL.GrowingSet("x", lambda p: p, 32, line, 2)
    allpts = []
    for k in range(18000):  # one flush per simulated second, 2 points each
        pts = np.column_stack([np.arange(2 * k, 2 * k + 2), np.zeros(2)]).astype(float)
        allpts.append(pts)
        g.add(np.array([k, k + 0.5]), pts)
        g.drain(log)
        if k in (7, 100, 4095, 17999):
            parts = [latest[p] for p in sorted(latest, reverse=True) if p != "x/tail" and len(latest[p])]
            if len(latest.get("x/tail", ())):
                parts.append(latest["x/tail"])
            got = np.vstack([parts[0]] + [q[1:] if line else q for q in parts[1:]])
            assert np.array_equal(got, np.vstack(allpts))
    n_levels = sum(1 for p in latest if p != "x/tail")
    assert n_levels <= math.ceil(math.log2(36000 / 32)) + 1
    # Points sent per flush: the tail (<= piece + joint) except at merges; in total O(n log n).
    assert np.mean(sent) < 100 and sum(sent) < 36000 * (n_levels + 20)


def test_frames(tmp_path):
    lat0, lon0, h0 = math.radians(29.0), math.radians(-95.0), 1000.0
    R_M, _ = earth.radii(lat0)
    level = V.Viewer(lat0, lon0, h0, rrd_path=tmp_path / "a.rrd")
    tangent = V.Viewer(lat0, lon0, h0, rrd_path=tmp_path / "b.rrd", frame="tangent")
    try:
        north = lat0 + 10_000.0 / (R_M + h0)
        assert np.allclose(level.enu(lat0, lon0, h0), 0.0) and np.allclose(tangent.enu(lat0, lon0, h0), 0.0, atol=1e-6)
        p = level.enu(north, lon0, h0)[0]
        assert p == pytest.approx([0.0, 10_000.0, 0.0], abs=1e-6)
        q = tangent.enu(north, lon0, h0)[0]
        assert q[1] == pytest.approx(10_000.0, rel=1e-4) and q[2] == pytest.approx(-10_000.0**2 / (2 * (R_M + h0)), rel=0.02)
        # Tangent frame: a level aircraft heading north 10 km north of the start pitches down
        # by the angle between the two verticals; in the level frame it stays level.
        q_level = np.array([[1.0, 0.0, 0.0, 0.0]])
        assert np.allclose(level._attitude(north, lon0, q_level), q_level)
        qt = tangent._attitude(np.array([north]), np.array([lon0]), q_level)[0]
        angle = 2 * math.acos(min(1.0, abs(qt[0])))
        assert angle == pytest.approx(10_000.0 / (R_M + h0), rel=0.01)
        assert qt[1] < 0  # rotation about east, nose down seen from the start's frame
    finally:
        level.close()
        tangent.close()


def test_bad_input(tmp_path):
    v = V.Viewer(0.5, -1.6, 100.0, rrd_path=tmp_path / "c.rrd")
    try:
        with pytest.raises(ValueError, match="unknown solution"):
            v.log_solution("gps", [0.0], [0.5], [-1.6], [100.0])
        with pytest.raises(ValueError, match=r"q_nb must have shape \(n, 4\)"):
            v.log_truth([0.0, 1.0], [0.5, 0.5], [-1.6, -1.6], [100.0, 100.0], np.zeros((2, 3)))
        with pytest.raises(ValueError, match="rows"):
            v.log_controls([0.0, 1.0], np.zeros((3, 4)))
    finally:
        v.close()
    with pytest.raises(V.ViewerError, match="closed"):
        v.log_event(0.0, "late")
    with pytest.raises(ValueError, match="spawn=True or an rrd_path"):
        V.Viewer(0.5, -1.6, 100.0)


def test_spawn_failures_are_one_line(tmp_path, monkeypatch):
    rrd = tmp_path / "d.rrd"
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sys.platform.startswith("linux"):
        with pytest.raises(V.ViewerSpawnError) as e:
            V.Viewer(0.5, -1.6, 100.0, spawn=True, rrd_path=rrd)
        assert "no display" in str(e.value) and "\n" not in str(e.value)
        assert not rrd.exists()  # nothing recorded by the failed viewer
    monkeypatch.setenv("DISPLAY", ":999")

    def boom(**kw):
        raise RuntimeError("Failed to find Rerun Viewer executable in PATH.\n\n    You can install ...\n")

    monkeypatch.setattr(rr, "spawn", boom)
    with pytest.raises(V.ViewerSpawnError) as e:
        V.Viewer(0.5, -1.6, 100.0, spawn=True, rrd_path=rrd)
    assert str(e.value).startswith("cannot start the Rerun viewer: Failed to find Rerun Viewer executable in PATH.")
    assert "\n" not in str(e.value)
    # The app then keeps recording to the file.
    with V.Viewer(0.5, -1.6, 100.0, rrd_path=rrd) as v:
        v.log_event(0.0, "viewer could not start")
    assert RrdReader(rrd).recordings()


def test_sigma3_from_filter():
    sigma = np.zeros((2, 15))
    sigma[:, 6] = 1e-5  # dlat, rad
    sigma[:, 7] = 2e-5  # dlon
    sigma[:, 8] = 3.0  # dh
    sigma[:, 0:3] = 1e-4
    out = VL.sigma3_from_filter(sigma, np.radians([29.0, 29.0]), np.array([0.0, 1000.0]))
    R_M, R_N = earth.radii(np.radians(29.0))
    assert out["d_enu_m"][0] == pytest.approx([3 * 2e-5 * R_N * math.cos(math.radians(29.0)), 3 * 1e-5 * R_M, 9.0])
    assert out["phi_rad"][1] == pytest.approx([3e-4] * 3)


def test_mesh_axes():
    """aircraft.glb is in glTF axes (nose +Z, up +Y, left wing +X); GLTF_TO_RFU maps them to RFU."""
    import json
    import struct

    data = assets.path("meshes", "aircraft.glb").read_bytes()
    magic, version, length = struct.unpack_from("<III", data, 0)
    assert magic == 0x46546C67 and version == 2 and length == len(data)
    jlen, _ = struct.unpack_from("<II", data, 12)
    gltf = json.loads(data[20:20 + jlen])
    binary = data[20 + jlen + 8:]
    lo, hi = {}, {}
    for prim in gltf["meshes"][0]["primitives"]:
        name = gltf["materials"][prim["material"]]["name"]
        acc = gltf["accessors"][prim["attributes"]["POSITION"]]
        view = gltf["bufferViews"][acc["bufferView"]]
        assert "indices" in prim  # rerun's loader needs indexed triangles
        xyz = np.frombuffer(binary, np.float32, acc["count"] * 3, view["byteOffset"]).reshape(-1, 3)
        rfu = xyz @ VL.GLTF_TO_RFU.T
        lo[name], hi[name] = rfu.min(axis=0), rfu.max(axis=0)
    span = max(hi.values(), key=lambda h: h[0])[0] - min(lo.values(), key=lambda v: v[0])[0]
    assert span == pytest.approx(11.2, abs=0.3)  # wing span along RFU x
    assert hi["red"][0] < -5.0 and lo["green"][0] > 5.0  # port (left) light red, starboard green
    assert hi["black"][1] > 3.5 and lo["blue"][1] < -4.0  # propeller at the nose (+y), fin at the tail
    assert hi["blue"][2] > 1.8  # fin on top (+z)
    assert np.isclose(np.linalg.det(VL.GLTF_TO_RFU), 1.0)
