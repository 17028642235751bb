"""Kernels that keep the planner's work bounded by neighbourhoods give what their plain forms
give: the voxel-grid margin test, the lazy feasible distance, block culling near a chunk."""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from pnd_fly.planner import candidates, visibility
from pnd_fly.planner import mesh as meshmod
from pnd_fly.planner.camera import load_camera
from pnd_fly.planner.orientation import look_at
from pnd_fly.planner.raycast import RayCaster


def _two_boxes() -> trimesh.Trimesh:
    a = trimesh.creation.box(extents=(6, 4, 4))
    a.apply_translation((0, 0, 2))
    b = trimesh.creation.box(extents=(3, 3, 8))
    b.apply_translation((9, 2, 4))
    m, _ = meshmod.validate_mesh(trimesh.util.concatenate([a, b]))
    return m


def test_vertex_clearance_equals_the_tree() -> None:
    rng = np.random.default_rng(21)
    sub, _ = meshmod.subdivide(_two_boxes(), 0.4)
    radius = 3.0 + 0.4 / np.sqrt(3)
    # points at all distances from the surface, many right at the radius
    tri = rng.integers(0, len(sub.faces), 20000)
    t = np.concatenate([rng.uniform(0, 12, 15000), radius + rng.normal(0, 0.05, 5000)])
    pts = sub.triangles_center[tri] + t[:, None] * sub.face_normals[tri]
    pts += rng.normal(0, 0.3, pts.shape)
    near, _ = cKDTree(sub.vertices).query(pts, distance_upper_bound=radius + 1e-9)
    plain = near > radius
    test = candidates.VertexClearance(sub.vertices, radius, 13.0)
    assert test.state is not None
    np.testing.assert_array_equal(test.clear(pts), plain)
    assert 0.1 < plain.mean() < 0.9
    far = pts + 50.0  # outside the grid: the tree decides
    near, _ = cKDTree(sub.vertices).query(far, distance_upper_bound=radius + 1e-9)
    np.testing.assert_array_equal(test.clear(far), near > radius)


def test_vertex_clearance_without_grid_is_the_tree(monkeypatch) -> None:
    rng = np.random.default_rng(22)
    v = rng.uniform(0, 10, (500, 3))
    pts = rng.uniform(-5, 15, (3000, 3))
    monkeypatch.setattr(candidates, "MAX_GRID_CELLS", 10)
    test = candidates.VertexClearance(v, 1.0, 5.0)
    assert test.state is None
    near, _ = cKDTree(v).query(pts, distance_upper_bound=1.0 + 1e-9)
    np.testing.assert_array_equal(test.clear(pts), near > 1.0)


def test_lazy_feasible_distance_equals_the_full_grid() -> None:
    mesh = _two_boxes()
    sub, _ = meshmod.subdivide(mesh, 0.4)
    caster = RayCaster(mesh)
    centres, dirs = sub.triangles_center, sub.face_normals
    grid = np.unique(np.concatenate([[7.3], np.linspace(3.0, 11.0, 24)]))
    radius = 3.0 + float(sub.edges_unique_length.max()) / np.sqrt(3)
    margin = candidates.VertexClearance(sub.vertices, radius, float(grid.max()))
    min_z = 1.5
    got = candidates._feasible_distance(caster, margin, centres, dirs, grid, 7.3, min_z)
    # plain form: every grid distance of every triangle tested
    _, hit = caster.first_hit(centres + visibility.RAY_EPS_M * dirs, dirs)
    pts = centres[:, None, :] + grid[None, :, None] * dirs[:, None, :]
    near, _ = cKDTree(sub.vertices).query(pts.reshape(-1, 3), distance_upper_bound=radius + 1e-9)
    clear = (near > radius).reshape(pts.shape[:2])
    unoccluded = grid[None, :] < hit[:, None] - visibility.RAY_EPS_M
    feasible = clear & unoccluded & (pts[..., 2] >= min_z)
    score = np.where(feasible, np.abs(grid[None, :] - 7.3) - 1e-9 * grid[None, :], np.inf)
    best = score.argmin(axis=1)
    ok = np.isfinite(score[np.arange(len(dirs)), best])
    np.testing.assert_array_equal(got[1], ok)
    np.testing.assert_array_equal(got[0][ok], grid[best][ok])
    np.testing.assert_array_equal(got[2], ~(clear & unoccluded).any(axis=1))
    assert ok.any() and (~ok).any() and got[2].any()
    assert (got[0][ok] != 7.3).any()  # some moved off d


def test_block_culling_near_the_chunk_equals_all_blocks() -> None:
    rng = np.random.default_rng(23)
    parts = []
    for k in range(6):  # houses 40 m apart: a chunk reaches only some
        b = trimesh.creation.box(extents=(8, 6, 5))
        b.apply_translation((40.0 * k, 0, 2.5))
        parts.append(b)
    sub, _ = meshmod.subdivide(trimesh.util.concatenate(parts), 0.8)
    blocks = visibility.Blocks.build(sub.triangles_center, sub.face_normals, 3.0)
    cam = load_camera("lx3")
    for x in (0.0, 40.0, 100.0):
        C = np.array([x, -22.0, 3.0]) + rng.normal(0, 4.0, (16, 3))
        R = look_at(C, C + np.array([0.0, 1.0, 0.0]))
        got = blocks.candidates(C, R, cam, np.radians(60), 0.012 * cam.fx_px)
        # plain form: every block tested (a tree that returns every block)
        everything = visibility.Blocks(
            blocks.order,
            blocks.ptr,
            blocks.centre,
            blocks.radius,
            blocks.axis,
            blocks.spread_rad,
            cKDTree(np.zeros((len(blocks.centre), 3)) + C.mean(axis=0)),
        )
        plain = everything.candidates(C, R, cam, np.radians(60), 0.012 * cam.fx_px)
        np.testing.assert_array_equal(got, plain)
        assert got.any() and not got.all()
