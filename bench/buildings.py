"""Benchmark buildings for the quality suite (bench/bench_quality.py).

Metres, local frame, z up, ground at z = 0, no floor faces (like a mesh from a DSM), outward
normals. Besides the two example buildings (`pnd_fly.examples`: the meshes shipped in
pnd_fly/data/), the five below are read from bench/meshes/<name>.ply, the files the quality
suite was measured on, so every machine benchmarks the same triangles. The functions below made
them with manifold3d booleans, whose triangulation differs between manifold3d versions (4.0:
the example house came out with 70 faces instead of 98); `python bench/buildings.py` writes
them again (then the suite's figures are of new meshes):

- `eaves`: a 12 x 14.6 m house, eaves at 6.2 m, ridge at 9.8 m, 0.8 m roof overhangs all round
  (their undersides face down), a dormer and a chimney.
- `courtyard`: a 22 x 22 m block, 8 m high, around a 10 x 10 m open courtyard, flat roof with
  a 1 m parapet.
- `lshape`: an L-shaped building (18 x 7 m and 7 x 15 m wings, 7.5 m, gabled roofs) with a
  recessed entrance (3 m wide, 2 m deep, 3 m high) in the inner corner, and a 1 m deep
  first-floor balcony slab.
- `tall`: a 12 x 12 m tower, 36 m high, set back to 8 x 8 m up to 48 m, with a 3 x 3 x 4 m
  roof structure (52 m).
- `pair`: two gabled houses (9 x 7 m, eaves 5 m, ridge 7.5 m) 5 m apart: closer than two
  safety margins, so no camera fits between them.
- `block`: a 16 x 16 x 15 m block with a flat roof, nothing else (the commonest building; no
  slope or corner detail between its faces, which meet at 90 deg).
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np
import trimesh

from pnd_fly import examples
from pnd_fly.jsonfile import write_bytes_atomic

MESHES = Path(__file__).resolve().parent / "meshes"


def _box(lo: tuple[float, float, float], hi: tuple[float, float, float]) -> trimesh.Trimesh:
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(
        extents=hi_a - lo_a, transform=trimesh.transformations.translation_matrix((lo_a + hi_a) / 2)
    )


def _gable(
    axis: str, start: float, end: float, lo: float, hi: float, eave_z: float, ridge_z: float
) -> trimesh.Trimesh:
    """A triangular prism roof, ridge along `axis` ('x' or 'y') from start to end, spanning
    lo..hi across, from eave_z to ridge_z; a thin slab (0.3 m) below it makes the overhang."""
    mid = (lo + hi) / 2
    profile = [(lo, eave_z), (hi, eave_z), (mid, ridge_z)]
    verts = [(a, s, z) if axis == "x" else (s, a, z) for a in (start, end) for s, z in profile]
    faces = [[0, 2, 1], [3, 4, 5], [0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4], [2, 0, 3], [2, 3, 5]]
    m = trimesh.Trimesh(np.array(verts, dtype=float), np.array(faces), process=True)
    if m.volume < 0:
        m.invert()
    slab_lo = (start, lo, eave_z - 0.3) if axis == "x" else (lo, start, eave_z - 0.3)
    slab_hi = (end, hi, eave_z) if axis == "x" else (hi, end, eave_z)
    return trimesh.boolean.union([m, _box(slab_lo, slab_hi)], engine="manifold")


def _solid(parts: list[trimesh.Trimesh], cut: list[trimesh.Trimesh] | None = None):
    solid = trimesh.boolean.union(parts, engine="manifold")
    if cut:
        solid = trimesh.boolean.difference([solid, *cut], engine="manifold")
    n, c = solid.face_normals, solid.triangles_center
    solid.update_faces(~((n[:, 2] < -0.99) & (c[:, 2] < 1e-6)))
    solid.remove_unreferenced_vertices()
    return solid


def eaves() -> trimesh.Trimesh:
    ov = 0.8
    body = _box((0, 0, 0), (12, 14.6, 6.2))
    roof = _gable("y", -ov, 14.6 + ov, -ov, 12 + ov, 6.2, 9.8)
    dormer = _box((4.5, -0.2, 6.2), (7.5, 3.0, 8.6))
    dormer_roof = _gable("y", -0.5, 3.5, 4.2, 7.8, 8.6, 9.4)
    chimney = _box((8.5, 9.0, 7.0), (9.3, 9.8, 10.8))
    return _solid([body, roof, dormer, dormer_roof, chimney])


def courtyard() -> trimesh.Trimesh:
    outer = _box((0, 0, 0), (22, 22, 9))
    court = _box((6, 6, -1), (16, 16, 10))
    roof_cut = _box((0.4, 0.4, 8), (21.6, 21.6, 10))
    parapet_in = _box((5.6, 5.6, 8), (16.4, 16.4, 10))
    ring_roof = trimesh.boolean.difference([roof_cut, parapet_in], engine="manifold")
    return _solid([outer], [court, ring_roof])


def lshape() -> trimesh.Trimesh:
    ov = 0.5
    a = _box((0, 0, 0), (18, 7, 5.5))
    b = _box((0, 7, 0), (7, 22, 5.5))
    roof_a = _gable("x", -ov, 18 + ov, -ov, 7 + ov, 5.5, 7.5)
    roof_b = _gable("y", 3.5, 22 + ov, -ov, 7 + ov, 5.5, 7.5)
    balcony = _box((10, -1.0, 2.8), (15, 0.01, 3.0))
    entrance = _box((7 - 2.0, 7.5, -1), (7.01, 10.5, 3.0))  # recess in the inner corner wall
    return _solid([a, b, roof_a, roof_b, balcony], [entrance])


def tall() -> trimesh.Trimesh:
    base = _box((0, 0, 0), (12, 12, 36))
    top = _box((2, 2, 36), (10, 10, 48))
    plant = _box((4.5, 4.5, 48), (7.5, 7.5, 52))
    return _solid([base, top, plant])


def pair() -> trimesh.Trimesh:
    parts = []
    for x0 in (0.0, 14.0):
        parts.append(_box((x0, 0, 0), (x0 + 9, 7, 5)))
        parts.append(_gable("y", -0.4, 7.4, x0 - 0.4, x0 + 9.4, 5, 7.5))
    return _solid(parts)


def block() -> trimesh.Trimesh:
    m = _box((-8, -8, 0), (8, 8, 15))
    m.update_faces(~(m.face_normals[:, 2] < -0.99))  # no floor
    return m


def box24() -> trimesh.Trimesh:
    m = _box((-12, -6, 0), (12, 6, 10))
    m.update_faces(~(m.face_normals[:, 2] < -0.99))  # no floor
    return m


def warehouse() -> trimesh.Trimesh:
    return _solid([_box((0, 0, 0), (30, 14, 7)), _gable("x", -0.5, 30.5, -0.5, 14.5, 7, 9)])


def stepped() -> trimesh.Trimesh:
    return _solid([_box((0, 0, 0), (20, 20, 6)), _box((3, 8, 6), (13, 18, 14))])


def silo() -> trimesh.Trimesh:
    """A 9 m wide, 24 m tall cylinder (48 segments) with a conical roof to 28 m, beside a
    6 x 5 x 5 m shed: curved walls, every face seen from a wide arc."""
    cyl = trimesh.creation.cylinder(radius=4.5, height=24.0, sections=48)
    cyl.apply_translation((0, 0, 12.0))
    cone = trimesh.creation.cone(radius=4.8, height=4.0, sections=48)
    cone.apply_translation((0, 0, 24.0))
    return _solid([cyl, cone, _box((4.0, -2.5, 0), (10.0, 2.5, 5.0))])


def church() -> trimesh.Trimesh:
    """A 20 x 9 m nave (walls 8 m, gable to 13 m) with a 5 x 5 m tower to 22 m and an
    octagonal spire to 32 m at its west end: a tall thin part on a low wide building."""
    spire = trimesh.creation.cone(radius=3.2, height=10.0, sections=8)
    spire.apply_translation((-2.5, 4.5, 22.0))
    nave, roof = _box((0, 0, 0), (20, 9, 8)), _gable("x", 0, 20, 0, 9, 8, 13)
    return _solid([nave, roof, _box((-5, 2, 0), (0, 7, 22)), spire])


# Buildings outside the suite, built on demand, not part of the suite's tables: box24,
# warehouse and stepped, on which registration failures were found and fixed (issue 12, README
# "Joined image network"); silo and church, checks of the default on shapes it was not tuned on.
OUTSIDE: dict[str, Callable[[], trimesh.Trimesh]] = {
    "box24": box24,
    "warehouse": warehouse,
    "stepped": stepped,
    "silo": silo,
    "church": church,
}


BUILT: dict[str, Callable[[], trimesh.Trimesh]] = {
    "eaves": eaves,
    "courtyard": courtyard,
    "lshape": lshape,
    "tall": tall,
    "pair": pair,
    "block": block,
}


def _load(name: str) -> trimesh.Trimesh:
    """The committed mesh of a built benchmark building (as built: no merging or cleaning)."""
    mesh = trimesh.load(MESHES / f"{name}.ply", process=False)
    assert isinstance(mesh, trimesh.Trimesh)
    return mesh


BUILDINGS: dict[str, Callable[[], trimesh.Trimesh]] = {
    "house": examples.house,
    "tower": examples.tower,
    **{name: partial(_load, name) for name in BUILT},
}


if __name__ == "__main__":
    for name, build in BUILT.items():
        write_bytes_atomic(MESHES / f"{name}.ply", build().export(file_type="ply"))
        print(f"bench/meshes/{name}.ply")
