"""Free viewing cones: the exact cone-triangle test never misses a triangle that enters the
cone, nor puts its least entry angle above that of any sample (against dense samples), and
visibility with the free angles skipping their rays gives the pairs of casting every ray."""

from __future__ import annotations

import numpy as np
import trimesh

from pnd_fly import examples
from pnd_fly.planner import cones, visibility
from pnd_fly.planner import mesh as meshmod
from pnd_fly.planner.camera import load_camera
from pnd_fly.planner.candidates import place_candidates
from pnd_fly.planner.raycast import RayCaster

CAM = load_camera("lx3")


def _inside_cone(points, apex, axis, tan_half, cap):
    """(k, s) bool: sample points (k, s, 3) inside the cone above the cap (plain form)."""
    rel = points - apex[:, None, :]
    z = np.einsum("ksi,ki->ks", rel, axis)
    radial = np.linalg.norm(rel - z[..., None] * axis[:, None, :], axis=2)
    return (z >= cap) & (radial <= tan_half * z)


def test_the_cone_test_misses_no_triangle_that_enters_the_cone() -> None:
    rng = np.random.default_rng(3)
    k = 4000
    apex = rng.normal(size=(k, 3))
    axis = rng.normal(size=(k, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    # triangles around the apex: some cross the cap, some lie behind, some far off the axis
    tri = apex[:, None, :] + rng.normal(size=(k, 1, 3)) * 2.0 + rng.normal(size=(k, 3, 3))
    tan_half, cap = float(np.tan(np.radians(50))), 0.05
    met = cones.cone_meets_triangle(apex, axis, tri, tan_half, cap)
    # dense barycentric samples of every triangle (edges and corners included)
    g = np.linspace(0, 1, 41)
    a, b = np.meshgrid(g, g, indexing="ij")
    keep = a + b <= 1
    w = np.stack([1 - a[keep] - b[keep], a[keep], b[keep]], axis=1)  # (s, 3)
    points = np.einsum("sv,kvi->ksi", w, tri)
    sampled = _inside_cone(points, apex, axis, tan_half, cap).any(axis=1)
    assert not np.any(sampled & ~met)  # never free where a sample is inside
    assert 0.2 * k < sampled.sum() and (~met).sum() > 0.2 * k  # both outcomes occur
    # where the test says "met" but no sample is, the triangle passes close to the cone
    near = _inside_cone(points, apex, axis, tan_half * 1.2 + 0.05, cap * 0.5).any(axis=1)
    assert np.all(near[met & ~sampled])
    # the least entry angle: no sample above the cap lies closer to the axis, and off the axis
    # the nearest sample is close to it
    entry = np.sqrt(cones.cone_entry_tan2(apex, axis, tri, cap))
    rel = points - apex[:, None, :]
    z = np.einsum("ksi,ki->ks", rel, axis)
    radial = np.linalg.norm(rel - z[..., None] * axis[:, None, :], axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        tan_sample = np.where(z >= cap, radial / z, np.inf).min(axis=1)
    assert np.all(entry <= tan_sample * (1 + 1e-9) + 1e-12)
    seen = np.isfinite(tan_sample) & (tan_sample < 3.0) & (entry > 0)
    assert seen.sum() > 0.3 * k
    assert np.all(tan_sample[seen] - entry[seen] <= 0.1 * (1 + tan_sample[seen]))


def test_free_angles_skip_rays_and_keep_the_pairs() -> None:
    mesh, _ = meshmod.validate_mesh(examples.house())
    sub, source = meshmod.subdivide(mesh, 0.8)
    caster = RayCaster(mesh)
    c = place_candidates(caster, sub, CAM, 12.0, 3.0, float(mesh.vertices[:, 2].min()), 2.0)
    max_angle, max_gsd = np.radians(60), 0.012
    free = cones.free_angles(
        sub.triangles_center,
        sub.face_normals,
        source,
        mesh.vertices,
        mesh.faces,
        max_angle,
        visibility.max_reach_m(CAM, max_gsd),
        visibility.RAY_EPS_M,
    )
    angle = free.angle_rad
    whole = angle >= max_angle
    # walls under the eaves and the chimney's roof are not wholly free, most of them in part
    assert 0.2 < whole.mean() < 0.9
    assert ((angle > np.radians(10)) & ~whole).sum() > 0.5 * (~whole).sum()
    assert not np.any(free.near_m)  # one house: every face is near, no wider near cone
    args = (caster, sub.triangles_center, sub.face_normals, c.positions, c.R_world_from_cam, CAM)
    every = visibility.visible_pairs(*args, max_angle, max_gsd, chunk=32)
    skipped = visibility.visible_pairs(*args, max_angle, max_gsd, chunk=32, free=free)
    # only the wholly free cones, as before the free angles
    only_whole = np.where(whole, angle, -1.0)
    wholly = visibility.visible_pairs(
        *args, max_angle, max_gsd, chunk=32, free=cones.FreeCones(only_whole, only_whole, 0 * angle)
    )
    for f in ("cam", "tri", "cos_angle", "u_px", "v_px", "depth_m"):
        np.testing.assert_array_equal(getattr(every, f), getattr(skipped, f))
        np.testing.assert_array_equal(getattr(every, f), getattr(wholly, f))
    assert every.n_tested == skipped.n_tested == every.n_cast > len(every) > 0
    assert skipped.n_cast < 0.7 * wholly.n_cast < 0.8 * 0.7 * skipped.n_tested


def _two_houses() -> tuple[trimesh.Trimesh, float]:
    """The example house and a copy `GAP_M` east of it (between their walls), and a GSD at which
    the other house is within reach but beyond the near faces of the first."""
    house = examples.house()
    other = house.copy().apply_translation((house.extents[0] + GAP_M, 0.0, 0.0))
    return trimesh.util.concatenate([house, other]), MAX_GSD_M


GAP_M, MAX_GSD_M = 27.0, 0.016  # reach 53.3 m: near faces within 26.7 m


def _free_cones(mesh: trimesh.Trimesh, max_gsd_m: float) -> tuple:
    """The mesh subdivided at 0.8 m, its source faces and its free cones at 60 deg."""
    sub, source = meshmod.subdivide(mesh, 0.8)
    free = cones.free_angles(
        sub.triangles_center, sub.face_normals, source, mesh.vertices, mesh.faces,
        np.radians(60), visibility.max_reach_m(CAM, max_gsd_m), visibility.RAY_EPS_M,
    )  # fmt: skip
    return sub, source, free


def test_near_cones_hold_no_face_within_their_reach() -> None:
    """Against dense samples of every face: no sample nearer the centre than `near_m` lies
    inside the near cone (above the cap), and the near cones are wider than the whole ones."""
    mesh, max_gsd = _two_houses()
    mesh, _ = meshmod.validate_mesh(mesh)
    sub, _, free = _free_cones(mesh, max_gsd)
    reach = visibility.max_reach_m(CAM, max_gsd)
    has = np.flatnonzero(free.near_m > 0)
    assert 0.03 * len(sub.faces) < len(has)  # the walls facing the other house, at least
    assert np.all(free.near_angle_rad[has] > free.angle_rad[has])
    assert np.all(free.near_m[has] <= reach) and np.median(free.near_m[has]) > 0.5 * reach
    g = np.linspace(0, 1, 61)
    a, b = np.meshgrid(g, g, indexing="ij")
    keep = a + b <= 1
    w = np.stack([1 - a[keep] - b[keep], a[keep], b[keep]], axis=1)
    points = np.einsum("sv,fvi->fsi", w, mesh.triangles).reshape(-1, 3)
    t = np.random.default_rng(5).choice(has, 300, replace=False)
    rel = points[None, :, :] - sub.triangles_center[t][:, None, :]  # (300, s, 3)
    z = np.einsum("tsi,ti->ts", rel, sub.face_normals[t])
    dist = np.linalg.norm(rel, axis=2)
    # the near angle is the least entry angle less the margin (samples on it: equality)
    cos_near = np.cos(free.near_angle_rad[t] + cones.MARGIN_RAD - 1e-7)[:, None]
    inside = (z >= 0.5 * visibility.RAY_EPS_M) & (z >= cos_near * dist)
    assert not np.any(inside & (dist < free.near_m[t][:, None]))
    # and the bound is tight enough to matter: the near cones meet the other house beyond it
    assert np.any(inside)


def test_near_cones_skip_rays_and_keep_the_pairs() -> None:
    """Two houses 27 m apart (nearer than the reach): the near cones skip rays the whole
    cones cannot, with the pairs of casting every ray. Cameras beyond the other house look
    back at the first through it: near cones without their reach (a shortcut that ignored the
    distance of the other house) would keep those occluded pairs."""
    mesh, max_gsd = _two_houses()
    mesh, _ = meshmod.validate_mesh(mesh)
    sub, _, free = _free_cones(mesh, max_gsd)
    caster = RayCaster(mesh)
    c = place_candidates(caster, sub, CAM, 12.0, 3.0, float(mesh.vertices[:, 2].min()), 2.0)
    yz = np.stack(np.meshgrid(np.linspace(0, 9, 10), np.linspace(1, 6, 6)), -1).reshape(-1, 2)
    behind = np.column_stack([np.full(len(yz), mesh.bounds[1, 0] + 2.0), yz])
    look_west = np.array([[0.0, 0, -1], [1, 0, 0], [0, -1, 0]])  # columns: right, down, ahead
    C = np.concatenate([c.positions, behind])
    R = np.concatenate([c.R_world_from_cam, np.repeat(look_west[None], len(behind), 0)])
    args = (caster, sub.triangles_center, sub.face_normals, C, R, CAM, np.radians(60), max_gsd)
    every = visibility.visible_pairs(*args, chunk=32)
    skipped = visibility.visible_pairs(*args, chunk=32, free=free)
    whole_only = cones.FreeCones(free.angle_rad, free.angle_rad, 0 * free.near_m)
    far = visibility.visible_pairs(*args, chunk=32, free=whole_only)
    for f in ("cam", "tri", "cos_angle", "u_px", "v_px", "depth_m"):
        np.testing.assert_array_equal(getattr(every, f), getattr(skipped, f))
        np.testing.assert_array_equal(getattr(every, f), getattr(far, f))
    assert skipped.n_cast < 0.99 * far.n_cast  # the walls facing the other house
    unbounded = cones.FreeCones(free.angle_rad, free.near_angle_rad, np.where(free.near_m, 1e9, 0))
    wrong = visibility.visible_pairs(*args, chunk=32, free=unbounded)
    assert len(wrong) > len(every)


def test_free_angles_prune_no_face_that_narrows_a_cone() -> None:
    """The pruned pass (patches, bounding spheres, cones narrowed as faces are tried) gives the
    free angles of trying every face against every triangle's cone: two houses, every face
    within reach."""
    mesh, max_gsd = _two_houses()
    mesh, _ = meshmod.validate_mesh(mesh)
    sub, source = meshmod.subdivide(mesh, 1.6)
    free = cones.free_angles(
        sub.triangles_center, sub.face_normals, source, mesh.vertices, mesh.faces,
        np.radians(60), visibility.max_reach_m(CAM, max_gsd), visibility.RAY_EPS_M,
    )  # fmt: skip
    n, f = len(sub.faces), len(mesh.faces)
    assert np.ptp(mesh.vertices, axis=0).max() < visibility.max_reach_m(CAM, max_gsd)
    t, g = np.repeat(np.arange(n), f), np.tile(np.arange(f), n)
    centres, normals = sub.triangles_center, sub.face_normals
    r2 = cones.cone_entry_tan2(
        centres[t], normals[t], mesh.triangles[g], 0.5 * visibility.RAY_EPS_M
    )
    angle = np.radians(60) + cones.MARGIN_RAD
    entry2 = np.full(n, np.inf)
    met = r2 <= np.tan(angle) ** 2
    np.minimum.at(entry2, t[met], r2[met])
    with np.errstate(divide="ignore"):
        every = np.where(
            met.reshape(n, f).any(axis=1),
            np.arctan(np.sqrt(entry2)) - cones.MARGIN_RAD,
            np.radians(60),
        )
    np.testing.assert_array_equal(free.angle_rad, every)
    assert 0.2 < np.mean(every < np.radians(60)) < 0.9
