"""Free viewing cones: the exact cone-triangle test never misses a triangle that enters the
cone, nor puts its least entry angle above that of any sample (against dense samples), and
visibility with the free angles skipping their rays gives the pairs of casting every ray."""

from __future__ import annotations

import numpy as np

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
    whole = free >= max_angle
    # walls under the eaves and the chimney's roof are not wholly free, most of them in part
    assert 0.2 < whole.mean() < 0.9
    assert ((free > np.radians(10)) & ~whole).sum() > 0.5 * (~whole).sum()
    args = (caster, sub.triangles_center, sub.face_normals, c.positions, c.R_world_from_cam, CAM)
    every = visibility.visible_pairs(*args, max_angle, max_gsd, chunk=32)
    skipped = visibility.visible_pairs(*args, max_angle, max_gsd, chunk=32, free_rad=free)
    # only the wholly free cones, as before the free angles
    wholly = visibility.visible_pairs(
        *args, max_angle, max_gsd, chunk=32, free_rad=np.where(whole, free, -1.0)
    )
    for f in ("cam", "tri", "cos_angle", "u_px", "v_px", "depth_m"):
        np.testing.assert_array_equal(getattr(every, f), getattr(skipped, f))
        np.testing.assert_array_equal(getattr(every, f), getattr(wholly, f))
    assert every.n_tested == skipped.n_tested == every.n_cast > len(every) > 0
    assert skipped.n_cast < 0.7 * wholly.n_cast < 0.8 * 0.7 * skipped.n_tested
