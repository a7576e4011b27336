"""Write ``aircraft.glb``: a low-poly high-wing light aircraft (Cessna 172 proportions).

Run ``python assets/meshes/make_aircraft.py`` to regenerate the file next to this script; it
needs only numpy. The geometry is written here in the body frame of :mod:`nav`
(Right-Forward-Up, metres, origin near the centre of gravity under the wing) and converted to
glTF's axes at export (glTF 2.0: +Y up, +Z forward, -X right), so the file is a standard
glTF asset that any glTF viewer shows upright. See README.md beside this file.

Approximate dimensions: length 8.2 m, span 11.0 m, height 2.7 m. Colours: white airframe,
dark blue fin and cheat line, grey windows, black propeller and tyres, and navigation
lights: red on the left (port) wing tip, green on the right (starboard).
"""

from __future__ import annotations

import json
import pathlib
import struct

import numpy as np

OUT = pathlib.Path(__file__).with_name("aircraft.glb")

#: Materials: name -> linear RGBA base colour.
MATERIALS = {
    "white": (0.92, 0.92, 0.90, 1.0),
    "blue": (0.05, 0.12, 0.45, 1.0),
    "glass": (0.10, 0.13, 0.18, 1.0),
    "black": (0.03, 0.03, 0.03, 1.0),
    "red": (0.90, 0.05, 0.05, 1.0),
    "green": (0.05, 0.80, 0.15, 1.0),
}

#: Body RFU (x right, y forward, z up) to glTF (X left, Y up, Z forward): X=-x, Y=z, Z=y.
#: A proper rotation (det +1), so triangle winding is kept.
RFU_TO_GLTF = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])


class Builder:
    """Collects triangles per material, in RFU metres."""

    def __init__(self):
        self.tris: dict[str, list[np.ndarray]] = {m: [] for m in MATERIALS}

    def tri(self, mat, a, b, c):
        self.tris[mat].append(np.array([a, b, c], dtype=float))

    def quad(self, mat, a, b, c, d):
        """Quad a-b-c-d, counter-clockwise seen from outside."""
        self.tri(mat, a, b, c)
        self.tri(mat, a, c, d)

    def loft(self, mat, rings, cap_start=True, cap_end=True):
        """Skin a list of rings (each (k, 3), same k, ordered consistently) into a closed solid.

        The winding is fixed afterwards by :meth:`orient`, so the ring order only needs to be
        consistent (each section convex).
        """
        rings = [np.asarray(r, dtype=float) for r in rings]
        k = len(rings[0])
        for r0, r1 in zip(rings[:-1], rings[1:], strict=True):
            start = len(self.tris[mat])
            for i in range(k):
                j = (i + 1) % k
                self.quad(mat, r0[i], r0[j], r1[j], r1[i])
            # Each band faces away from its own axis point (the sections are convex).
            self.orient(mat, start, np.vstack([r0, r1]).mean(axis=0))
        for ring, other, cap in ((rings[0], rings[1], cap_start), (rings[-1], rings[-2], cap_end)):
            if cap:
                start = len(self.tris[mat])
                c = ring.mean(axis=0)
                for i in range(k):
                    self.tri(mat, c, ring[i], ring[(i + 1) % k])
                self.orient(mat, start, other.mean(axis=0))

    def box(self, mat, lo, hi):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        x0, y0, z0 = lo
        x1, y1, z1 = hi
        front = [(x0, y1, z0), (x1, y1, z0), (x1, y1, z1), (x0, y1, z1)]
        back = [(x0, y0, z0), (x1, y0, z0), (x1, y0, z1), (x0, y0, z1)]
        self.loft(mat, [front, back])

    def beam(self, mat, p0, p1, w, t):
        """A thin rectangular beam from p0 to p1 (strut, gear leg): width w, thickness t."""
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        d = (p1 - p0) / np.linalg.norm(p1 - p0)
        u = np.cross(d, [0.0, 1.0, 0.0])
        if np.linalg.norm(u) < 1e-6:
            u = np.cross(d, [1.0, 0.0, 0.0])
        u /= np.linalg.norm(u)
        v = np.cross(d, u)
        ring = [p0 + a * u * w / 2 + b * v * t / 2 for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        self.loft(mat, [ring, [p + (p1 - p0) for p in ring]])

    def orient(self, mat, start, centre):
        """Make the triangles added since ``start`` face away from ``centre`` (convex parts)."""
        tris = self.tris[mat]
        for i in range(start, len(tris)):
            a, b, c = tris[i]
            n = np.cross(b - a, c - a)
            if np.dot(n, (a + b + c) / 3.0 - centre) < 0.0:
                tris[i] = np.array([a, c, b])


def fuselage_ring(y, w, zb, zt, chamfer=0.35):
    """Octagonal fuselage section at station y: half-width w, bottom zb, top zt."""
    h = zt - zb
    cw, ch = w * chamfer, h * chamfer * 0.6
    pts = [(-w + cw, zb), (w - cw, zb), (w, zb + ch), (w, zt - ch), (w - cw, zt), (-w + cw, zt),
           (-w, zt - ch), (-w, zb + ch)]
    return [(x, y, z) for x, z in pts]


def airfoil_ring(x, y_le, chord, z, t):
    """Hexagonal airfoil section at span station x: leading edge at y_le, chord, thickness t."""
    pts = [(y_le, 0.0), (y_le - 0.15 * chord, 0.5 * t), (y_le - 0.6 * chord, 0.4 * t),
           (y_le - chord, 0.05 * t), (y_le - chord, -0.05 * t), (y_le - 0.6 * chord, -0.3 * t),
           (y_le - 0.15 * chord, -0.4 * t)]
    return [(x, yy, z + zz) for yy, zz in pts]


def build() -> Builder:
    b = Builder()
    # Fuselage: nose (+y) to tail (-y). Stations: y, half-width, bottom, top.
    stations = [
        (3.35, 0.40, -0.40, 0.30),
        (3.00, 0.50, -0.52, 0.45),
        (2.10, 0.56, -0.60, 0.55),
        (1.30, 0.58, -0.62, 1.00),
        (-0.30, 0.58, -0.58, 1.00),
        (-1.30, 0.46, -0.40, 0.78),
        (-3.00, 0.22, -0.05, 0.50),
        (-4.30, 0.10, 0.18, 0.42),
        (-4.65, 0.05, 0.25, 0.38),
    ]
    b.loft("white", [fuselage_ring(*s) for s in stations])
    # Cheat line along both sides.
    for sx in (-1.0, 1.0):
        x = sx * 0.585
        b.box("blue", (min(x, x + sx * 0.02), -3.0, -0.05), (max(x, x + sx * 0.02), 2.9, 0.08))
    # Windshield and side windows (thin dark panels just proud of the skin).
    b.quad("glass", (-0.50, 2.05, 0.58), (0.50, 2.05, 0.58), (0.50, 1.32, 0.98), (-0.50, 1.32, 0.98))
    for sx in (-1.0, 1.0):
        x = sx * 0.59
        b.box("glass", (min(x, x + sx * 0.015), -1.1, 0.45), (max(x, x + sx * 0.015), 1.25, 0.92))
    # High wing with 1.7 deg dihedral, tapered outboard of 2.5 m.
    dih = np.tan(np.radians(1.7))
    span = 5.5
    wing = []
    for x in (-span, -2.5, 0.0, 2.5, span):
        tap = 1.0 if abs(x) <= 2.5 else 1.0 - 0.3 * (abs(x) - 2.5) / (span - 2.5)
        chord = 1.62 * tap
        wing.append(airfoil_ring(x, 1.25 - (1.62 - chord) * 0.25, chord, 1.08 + abs(x) * dih, 0.20 * tap))
    b.loft("white", wing)
    # Navigation lights on the wing tips: red left (port), green right (starboard).
    for x, mat in ((-span, "red"), (span, "green")):
        z = 1.08 + span * dih
        b.box(mat, (x - 0.08 if x < 0 else x, 0.75, z - 0.07), (x if x < 0 else x + 0.08, 1.15, z + 0.07))
    # Wing struts.
    for sx in (-1.0, 1.0):
        b.beam("white", (sx * 0.55, 0.55, -0.35), (sx * 2.6, 0.55, 1.0 + 2.6 * dih), 0.12, 0.05)
    # Horizontal tail.
    b.loft("white", [airfoil_ring(x, -3.65 + 0.15 * abs(x) / 1.7, 1.0 - 0.3 * abs(x) / 1.7, 0.33, 0.08)
                     for x in (-1.7, 0.0, 1.7)])
    # Vertical fin (swept), dark blue.
    fin = []
    for z, y_le, chord in ((0.35, -3.05, 1.55), (1.20, -3.85, 0.95), (1.95, -4.25, 0.6)):
        fin.append([(xx, yy, z) for yy, xx in ((y_le, 0.0), (y_le - 0.3 * chord, 0.05),
                                              (y_le - chord, 0.01), (y_le - chord, -0.01),
                                              (y_le - 0.3 * chord, -0.05))])
    b.loft("blue", fin)
    # Spinner and two-blade propeller (blades at 20 deg from vertical).
    spinner = []
    for y, r in ((3.30, 0.22), (3.55, 0.17), (3.72, 0.07)):
        spinner.append([(r * np.cos(a), y, 0.0 + r * np.sin(a)) for a in np.linspace(0, 2 * np.pi, 9)[:-1]])
    b.loft("black", spinner)
    a = np.radians(20.0)
    tip = np.array([np.sin(a), 0.0, np.cos(a)]) * 0.95
    b.beam("black", np.array([0.0, 3.45, 0.0]) - tip, np.array([0.0, 3.45, 0.0]) + tip, 0.14, 0.03)
    # Fixed tricycle gear: legs and wheels.
    for sx in (-1.0, 1.0):
        b.beam("white", (sx * 0.45, -0.05, -0.55), (sx * 1.20, -0.15, -1.25), 0.08, 0.04)
        x = sx * 1.20
        b.box("black", (x - 0.08, -0.37, -1.45), (x + 0.08, 0.07, -1.05))
    b.beam("white", (0.0, 2.70, -0.45), (0.0, 2.85, -1.25), 0.07, 0.05)
    b.box("black", (-0.06, 2.67, -1.42), (0.06, 3.03, -1.10))
    return b


def _pad(data: bytes, fill: bytes) -> bytes:
    return data + fill * ((4 - len(data) % 4) % 4)


def write_glb(b: Builder, path: pathlib.Path) -> None:
    """Flat-shaded glTF 2.0 binary: one mesh, one indexed primitive per material."""
    blob = bytearray()
    accessors, views, prims, materials = [], [], [], []
    for mat, rgba in MATERIALS.items():
        tris = b.tris[mat]
        if not tris:
            continue
        v = np.asarray(tris).reshape(-1, 3, 3)
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        pos = (v.reshape(-1, 3) @ RFU_TO_GLTF.T).astype(np.float32)
        nor = (np.repeat(n, 3, axis=0) @ RFU_TO_GLTF.T).astype(np.float32)
        mi = len(materials)
        materials.append({"name": mat, "pbrMetallicRoughness": {"baseColorFactor": list(rgba),
                                                                 "metallicFactor": 0.0, "roughnessFactor": 0.7},
                          "doubleSided": True})
        attrs = {}
        for name, arr in (("POSITION", pos), ("NORMAL", nor)):
            offset = len(blob)
            blob += arr.tobytes()
            views.append({"buffer": 0, "byteOffset": offset, "byteLength": arr.nbytes, "target": 34962})
            acc = {"bufferView": len(views) - 1, "componentType": 5126, "count": len(arr), "type": "VEC3"}
            if name == "POSITION":
                acc["min"] = pos.min(axis=0).tolist()
                acc["max"] = pos.max(axis=0).tolist()
            accessors.append(acc)
            attrs[name] = len(accessors) - 1
        idx = np.arange(len(pos), dtype=np.uint32)  # rerun's loader wants indexed triangles
        offset = len(blob)
        blob += idx.tobytes()
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": idx.nbytes, "target": 34963})
        accessors.append({"bufferView": len(views) - 1, "componentType": 5125, "count": len(idx), "type": "SCALAR"})
        prims.append({"attributes": attrs, "indices": len(accessors) - 1, "material": mi, "mode": 4})
    gltf = {
        "asset": {"version": "2.0", "generator": "flightnav assets/meshes/make_aircraft.py"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": "aircraft"}],
        "meshes": [{"name": "aircraft", "primitives": prims}],
        "materials": materials,
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": len(blob)}],
    }
    js = _pad(json.dumps(gltf, separators=(",", ":")).encode(), b" ")
    bin_ = _pad(bytes(blob), b"\0")
    out = struct.pack("<III", 0x46546C67, 2, 12 + 8 + len(js) + 8 + len(bin_))
    out += struct.pack("<II", len(js), 0x4E4F534A) + js
    out += struct.pack("<II", len(bin_), 0x004E4942) + bin_
    path.write_bytes(out)


def main() -> None:
    b = build()
    write_glb(b, OUT)
    n = sum(len(t) for t in b.tris.values())
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes, {n} triangles)")


if __name__ == "__main__":
    main()
