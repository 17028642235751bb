"""Renders: deterministic, textured where the mesh is, sky where it is not."""

from __future__ import annotations

import numpy as np
import trimesh

from pnd_fly.planner.camera import Camera
from pnd_fly.planner.evaluation.render import SKY_VALUE, albedo, render_view
from pnd_fly.planner.orientation import R_world_from_cam_from_yaw_pitch

CAM = Camera("test", 320, 240, 8.0, 0.01, 400.0, 400.0, 160.0, 120.0)


def _wall() -> trimesh.Trimesh:
    """A 20 x 0.2 x 10 m wall, its big faces facing -y and +y, centred at the origin."""
    return trimesh.creation.box(extents=(20.0, 0.2, 10.0))


def _facing_wall(distance_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Camera on -y looking at the wall along +y (yaw 90 deg), horizontal."""
    R = R_world_from_cam_from_yaw_pitch(np.array([np.pi / 2]), np.array([0.0]))[0]
    return np.array([0.0, -distance_m, 0.0]), R


def test_render_is_deterministic() -> None:
    mesh = _wall()
    pos, R = _facing_wall(5.0)
    a = render_view(mesh, CAM, pos, R, texture_cell_m=0.02)
    b = render_view(
        trimesh.creation.box(extents=(20.0, 0.2, 10.0)), CAM, pos, R, texture_cell_m=0.02
    )
    assert a.dtype == np.uint8 and a.shape == (240, 320)
    assert a.tobytes() == b.tobytes()


def test_wall_is_textured_and_sky_elsewhere() -> None:
    mesh = _wall()
    pos, R = _facing_wall(5.0)  # the wall fills the whole image (footprint 4 x 3 m)
    img = render_view(mesh, CAM, pos, R, texture_cell_m=0.02)
    assert not np.any(img == SKY_VALUE) or np.mean(img == SKY_VALUE) < 0.01
    assert img.astype(float).std() > 25.0
    # neighbouring pixels differ: texture at pixel scale, not just a gradient
    assert np.abs(np.diff(img.astype(float), axis=1)).mean() > 5.0
    # looking away from the wall: only sky
    R_away = R_world_from_cam_from_yaw_pitch(np.array([-np.pi / 2]), np.array([0.0]))[0]
    assert np.all(render_view(mesh, CAM, pos, R_away) == SKY_VALUE)
    # from far away the wall covers the middle band only; above and below is sky
    far = render_view(mesh, CAM, np.array([0.0, -60.0, 0.0]), R)
    assert np.all(far[:40] == SKY_VALUE) and np.all(far[-40:] == SKY_VALUE)
    assert far[110:130, 100:220].astype(float).std() > 10.0


def test_downscale_and_world_fixed_texture() -> None:
    mesh = _wall()
    pos, R = _facing_wall(5.0)
    small = render_view(mesh, CAM, pos, R, downscale=4)
    assert small.shape == (60, 80)
    # the texture is a function of the 3D point: same point, same albedo, whatever the view
    pts = np.random.default_rng(3).uniform(-5, 5, (100, 3))
    assert np.array_equal(albedo(pts, 0.05), albedo(pts.copy(), 0.05))
    a = albedo(pts, 0.05)
    assert a.min() >= 0.0 and a.max() <= 1.0 and a.std() > 0.1


def test_the_texture_never_repeats() -> None:
    """A periodic texture makes SIFT match a wall with a shifted copy of itself (the old 64-cell
    table repeated every 6.4-102 m: 0.83 correlation 12.8 m up a wall, models folded)."""
    from pnd_fly.planner.evaluation.render import albedo

    rng = np.random.default_rng(5)
    wall = np.c_[np.full(4000, 3.0), rng.uniform(0.0, 12.0, (4000, 2))]
    a = albedo(wall, 0.1)
    assert np.corrcoef(a, albedo(wall + np.array([0.0, 0.0, 0.02]), 0.1))[0, 1] > 0.5  # smooth
    for axis in range(3):
        for shift in (6.4, 12.8, 25.6, 51.2, 102.4):
            moved = wall.copy()
            moved[:, axis] += shift
            assert abs(np.corrcoef(a, albedo(moved, 0.1))[0, 1]) < 0.1, (axis, shift)
