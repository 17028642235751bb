"""Mesh loading, validation, repair and subdivision.

The planner works on a triangle mesh in the `local` frame: metres, z up, ground near the
mesh's lowest point, normals pointing out of the object. `load_mesh` reads any format trimesh
reads and either repairs what can be repaired without guessing (documented below) or raises a
`MeshError` naming the file and the problem:

- empty file, point cloud or lines only, NaN/inf vertices: refused.
- degenerate (zero-area) and duplicate faces: removed, counted in `MeshReport`.
- inconsistent winding: made consistent (trimesh.repair.fix_winding).
- inward normals: detected per connected component by casting a ray from every face centre
  along its normal; a component whose normals mostly run into the object is flipped. This
  works for open meshes too (a DSM or reconstruction has no floor), where a volume sign does not.
- up axis: the `local` frame is z up. glTF (.gltf, .glb) is y up by its specification, so it is
  turned z up ((x, y, z) -> (x, -z, y), as Blender's importer does); other formats are taken as
  z up unless `up="y"` says otherwise (many OBJ exports are y up). A y-up mesh read as z up
  would be planned lying on its side.
- absurd scale: an object larger than `MAX_EXTENT_M` (e.g. millimetres read as metres) or
  smaller than `MIN_EXTENT_M`, or a mesh far from the origin (e.g. raw UTM coordinates, which
  Embree's float32 cannot resolve to better than decimetres), is refused with the fix to apply
  (`--scale`, or move it near the origin and describe the offset in a georef file).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import trimesh

from pnd_fly.errors import MeshError, PndFlyError
from pnd_fly.planner.raycast import RayCaster

log = logging.getLogger(__name__)

SizeCheck = Callable[[np.ndarray], None]  # (f,) face areas (m^2) -> raises when too large

MAX_EXTENT_M = 2000.0
MIN_EXTENT_M = 0.5
MAX_OFFSET_M = 10_000.0
GROUND_LEVEL_M = 0.5  # faces this close to the lowest point and facing up are ground level
GROUND_LEVEL_WARN_PCT = 25.0  # warn when more of the area than this is ground level
UNITS_HINT_M = 300.0  # a refusal for size names --scale when the object is wider than this
UP_AXES = ("auto", "z", "y")  # auto: y for glTF (its specification), z for other formats
Y_UP_SUFFIXES = (".gltf", ".glb")
# (x, y, z) of a y-up file -> (x, -z, y): a proper rotation (+90 deg about x), so the winding
# and the outward normals are kept
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


@dataclass(frozen=True)
class MeshReport:
    """What `load_mesh` found and fixed."""

    faces_in: int
    degenerate_removed: int
    duplicate_removed: int
    winding_fixed: bool
    components_flipped: int
    components: int
    extent_m: tuple[float, float, float]
    watertight: bool
    ground_level_pct: float = 0.0  # % of the area flat at the lowest level (terrain?)
    up_axis: str = "z"  # the file's up axis, turned to the local frame's z


def load_mesh(
    path: str | Path,
    scale: float = 1.0,
    size_check: SizeCheck | None = None,
    up: str = "auto",
) -> tuple[trimesh.Trimesh, MeshReport]:
    """Read, validate and repair a mesh file; `scale` multiplies coordinates (e.g. 0.001 for mm),
    `up` is the file's up axis (`UP_AXES`: "auto" is y for glTF, z otherwise), turned to z.
    `size_check`: see `validate_mesh`."""
    path = Path(path)
    if up not in UP_AXES:
        raise ValueError(f"up must be one of {UP_AXES}, got {up!r}")
    if up == "auto":
        up = "y" if path.suffix.lower() in Y_UP_SUFFIXES else "z"
    if not path.exists():
        raise MeshError("mesh file not found", path)
    try:
        loaded = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise MeshError(f"cannot read mesh ({exc.__class__.__name__}: {exc})", path) from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise MeshError(f"file holds no triangle mesh (got {type(loaded).__name__})", path)
    if up == "y":
        loaded.vertices = np.asarray(loaded.vertices, dtype=float) @ Y_UP_TO_Z_UP.T
    mesh, report = validate_mesh(loaded, path, scale, size_check)
    return mesh, replace(report, up_axis=up)


def validate_mesh(
    mesh: trimesh.Trimesh,
    path: str | Path | None = None,
    scale: float = 1.0,
    size_check: SizeCheck | None = None,
) -> tuple[trimesh.Trimesh, MeshReport]:
    """Validate and repair a mesh (see module docstring). Returns a new mesh; the input is
    not modified. `size_check(face_areas_m2)` runs once degenerate and duplicate faces are gone
    and before the costly repairs (winding, orientation by ray casting), so that a mesh too
    large to plan is refused in seconds (`pipeline.plan_size_check`)."""
    vertices = np.asarray(mesh.vertices, dtype=float) * float(scale)
    faces = np.asarray(mesh.faces)
    if faces.ndim != 2 or len(faces) == 0 or faces.shape[1] != 3:
        raise MeshError("mesh has no triangles", path)
    if not np.all(np.isfinite(vertices)):
        bad = int((~np.isfinite(vertices)).any(axis=1).sum())
        raise MeshError(f"{bad} vertices have NaN or infinite coordinates", path)
    faces_in = len(faces)
    m = trimesh.Trimesh(vertices, faces, process=True, validate=False)
    tri = m.triangles
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1) / 2
    ok = area > 1e-10
    ok &= np.ptp(np.sort(m.faces, axis=1), axis=1) > 0
    degenerate = int((~ok).sum())
    if degenerate == len(ok):
        raise MeshError("all faces are degenerate (zero area)", path)
    m.update_faces(ok)
    n_before = len(m.faces)
    m.update_faces(m.unique_faces())
    duplicates = n_before - len(m.faces)
    m.remove_unreferenced_vertices()
    extent = np.ptp(m.vertices, axis=0)
    _check_extent(m, extent, path)
    if size_check is not None:
        try:
            size_check(m.area_faces)
        except PndFlyError as exc:
            exc.path = None if path is None else Path(path)
            if extent.max() > UNITS_HINT_M:  # e.g. a house in centimetres
                exc.message += (
                    f" (the object is {extent.max():.0f} m across: if the mesh is not in "
                    "metres, use --scale, e.g. 0.01 for centimetres)"
                )
            raise

    winding_fixed = not m.is_winding_consistent
    if winding_fixed:
        trimesh.repair.fix_winding(m)
    flipped, components = _orient_outwards(m)
    log.info(
        "mesh: %d faces (%d degenerate, %d duplicate removed), %d/%d components flipped",
        len(m.faces),
        degenerate,
        duplicates,
        flipped,
        components,
    )
    report = MeshReport(
        faces_in=faces_in,
        degenerate_removed=degenerate,
        duplicate_removed=duplicates,
        winding_fixed=winding_fixed,
        components_flipped=flipped,
        components=components,
        extent_m=(float(extent[0]), float(extent[1]), float(extent[2])),
        watertight=bool(m.is_watertight),
        ground_level_pct=_ground_level_pct(m),
    )
    if report.ground_level_pct > GROUND_LEVEL_WARN_PCT:
        log.warning(
            "%s: %.0f %% of the mesh's area is flat ground at its lowest level (terrain of a DSM "
            "or a reconstruction?): it is planned as part of the object; crop the mesh to the "
            "building to plan the building alone",
            path or "mesh",
            report.ground_level_pct,
        )
    return m, report


def _check_extent(m: trimesh.Trimesh, extent: np.ndarray, path: str | Path | None) -> None:
    """Refuse an absurd scale (`extent`: (3,) the mesh's extent, m) or a mesh far from the
    origin (module docstring)."""
    size = float(extent.max())
    if size > MAX_EXTENT_M:
        raise MeshError(
            f"object is {size:.0f} m across: not a building in metres "
            f"(millimetres or centimetres? use --scale 0.001 or 0.01)",
            path,
        )
    if size < MIN_EXTENT_M:
        raise MeshError(
            f"object is only {size:.3g} m across (kilometres or another unit? use --scale)", path
        )
    centre = (m.vertices.min(axis=0) + m.vertices.max(axis=0)) / 2
    if np.linalg.norm(centre[:2]) > MAX_OFFSET_M or abs(m.vertices[:, 2].min()) > MAX_OFFSET_M:
        raise MeshError(
            f"mesh lies {np.linalg.norm(centre[:2]) / 1000:.0f} km from the origin (georeferenced "
            "coordinates?): translate it near the origin and put the offset in a georef file "
            "(similarity transform)",
            path,
        )


def _ground_level_pct(mesh: trimesh.Trimesh) -> float:
    """% of the mesh's area in faces facing up (within ~18 deg) with every vertex within
    `GROUND_LEVEL_M` of the lowest point: the terrain around a building, which a mesh of the
    building alone (no floor) does not have."""
    low = mesh.vertices[:, 2].min() + GROUND_LEVEL_M
    flat = (mesh.face_normals[:, 2] > 0.95) & (mesh.triangles[:, :, 2].max(axis=1) <= low)
    return round(100.0 * float(mesh.area_faces[flat].sum()) / max(float(mesh.area), 1e-12), 2)


def _orient_outwards(mesh: trimesh.Trimesh) -> tuple[int, int]:
    """Flip, in place, every connected component whose normals point into the object.

    A ray from each face centre along its outward normal escapes or hits the far side of an
    object only rarely; along an inward normal it almost always hits the object. Per component,
    compare the fraction of hits along +n and -n. Returns (components flipped, components).
    """
    labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, len(mesh.faces))
    normals = mesh.face_normals
    eps = 1e-4 * float(mesh.scale)
    centres = mesh.triangles_center
    caster = RayCaster(mesh)
    hits_out = caster.any_hit(centres + eps * normals, normals)
    hits_in = caster.any_hit(centres - eps * normals, -normals)
    n_comp = int(labels.max()) + 1
    frac_out = np.bincount(labels, hits_out, n_comp) / np.bincount(labels, minlength=n_comp)
    frac_in = np.bincount(labels, hits_in, n_comp) / np.bincount(labels, minlength=n_comp)
    flip = frac_out > frac_in
    if flip.any():
        faces = mesh.faces.copy()
        sel = flip[labels]
        faces[sel] = faces[sel][:, ::-1]
        mesh.faces = faces
    return int(flip.sum()), n_comp


def subdivide(mesh: trimesh.Trimesh, max_edge_m: float) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Split triangles until every edge is at most `max_edge_m`.

    Conforming longest-edge bisection (Rivara): each pass bisects the longest edge of every
    face whose longest edge is too long, and every face sharing a bisected edge is split along it
    too, so no T-junctions appear. Unlike a 1-to-4 midpoint split, which keeps the shape of a
    long thin CAD triangle, this drives triangles towards well-shaped ones with edges between
    about l/2 and l, so a facade gets close to the fewest triangles the edge bound allows.

    Returns the new mesh (same orientation) and (m,) the source-face index of each new face.
    """
    if max_edge_m <= 0:
        raise ValueError("max_edge_m must be > 0")
    vertices = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    source = np.arange(len(faces))
    for _ in range(64):
        edges = np.stack([faces, np.roll(faces, -1, axis=1)], axis=2)  # (m, 3, 2): (v_k, v_k+1)
        length = np.linalg.norm(vertices[edges[..., 1]] - vertices[edges[..., 0]], axis=2)
        longest = length.argmax(axis=1)
        request = length[np.arange(len(faces)), longest] > max_edge_m
        if not request.any():
            break
        key = np.sort(edges, axis=2)
        key = key[..., 0] * len(vertices) + key[..., 1]  # (m, 3) undirected edge ids
        split_keys = np.unique(key[request, longest[request]])
        is_split = np.isin(key, split_keys)  # (m, 3)
        # One midpoint per split edge, shared by both faces.
        a, b = split_keys // len(vertices), split_keys % len(vertices)
        mid_index = len(vertices) + np.arange(len(split_keys))
        vertices = np.vstack([vertices, (vertices[a] + vertices[b]) / 2])
        where = np.minimum(np.searchsorted(split_keys, key), len(split_keys) - 1)
        mid = np.where(is_split, mid_index[where], -1)
        faces, source = _split_faces(faces, mid, is_split, source, vertices)
    out = trimesh.Trimesh(vertices, faces, process=False)
    return out, source


def _split_faces(
    faces: np.ndarray,
    mid: np.ndarray,
    is_split: np.ndarray,
    source: np.ndarray,
    vertices: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Split each face (m, 3) by the midpoints `mid` (m, 3) of its marked edges (edge k runs
    from vertex k to vertex k+1); keeps the winding. Returns new faces and their sources."""
    count = is_split.sum(axis=1)
    new_faces = [faces[count == 0]]
    new_source = [source[count == 0]]
    # One split edge k: (v_k, m, v_k+2), (m, v_k+1, v_k+2).
    sel = np.flatnonzero(count == 1)
    k = is_split[sel].argmax(axis=1)
    v0, v1, v2 = (faces[sel, (k + i) % 3] for i in range(3))
    m = mid[sel, k]
    new_faces += [np.stack([v0, m, v2], 1), np.stack([m, v1, v2], 1)]
    new_source += [source[sel]] * 2
    # Two split edges: rotate so the unsplit edge is (v0, v1); p on (v1, v2), q on (v2, v0).
    sel = np.flatnonzero(count == 2)
    u = (~is_split[sel]).argmax(axis=1)
    v0, v1, v2 = (faces[sel, (u + i) % 3] for i in range(3))
    p, q = mid[sel, (u + 1) % 3], mid[sel, (u + 2) % 3]
    # The quad (v0, v1, p, q) is cut along its shorter diagonal.
    d_v0p = np.linalg.norm(vertices[v0] - vertices[p], axis=1)
    d_v1q = np.linalg.norm(vertices[v1] - vertices[q], axis=1)
    diag = d_v0p <= d_v1q
    t1 = np.where(diag[:, None], np.stack([v0, v1, p], 1), np.stack([v0, v1, q], 1))
    t2 = np.where(diag[:, None], np.stack([v0, p, q], 1), np.stack([v1, p, q], 1))
    new_faces += [np.stack([q, p, v2], 1), t1, t2]
    new_source += [source[sel]] * 3
    # Three split edges: the 1-to-4 split.
    sel = np.flatnonzero(count == 3)
    v0, v1, v2 = faces[sel, 0], faces[sel, 1], faces[sel, 2]
    m01, m12, m20 = mid[sel, 0], mid[sel, 1], mid[sel, 2]
    new_faces += [
        np.stack([v0, m01, m20], 1),
        np.stack([m01, v1, m12], 1),
        np.stack([m20, m12, v2], 1),
        np.stack([m01, m12, m20], 1),
    ]
    new_source += [source[sel]] * 4
    return np.concatenate(new_faces), np.concatenate(new_source)
