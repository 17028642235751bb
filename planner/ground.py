"""The selected views and the ground behind the building (departures, README "Near ground" and
"Near roof").

The far ground is the least accurate part of an SfM model: seen from few directions, from far,
across narrow baselines. Each rule keeps it out of the images of one kind of building:

- near ground, on a building no taller than it is wide: a view whose image's top edge would
  meet the ground farther than `far_ground_m` is pitched down until it meets it there;
- near roof, on a taller one: a view looking down at the building (more than
  `NEAR_ROOF_DOWN_DEG` below the horizon) with the ground behind its target more than
  `NEAR_ROOF_GROUND_RATIO` times as far as the target is moved along its optical axis to a
  fraction of that distance, so that the roof fills more of its image (finer GSD, the same
  view direction). On `tall` (52 m, a 12 m roof) the 2 x 2 roof grid 72 m above the ground saw
  it over three quarters of its images: 36-42 % of the ground points were off by > 5 cm.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import trimesh

from pnd_fly.planner import candidates as cand
from pnd_fly.planner.camera import Camera
from pnd_fly.planner.orientation import R_world_from_cam_from_yaw_pitch, pitch_for_near_ground
from pnd_fly.planner.raycast import RayCaster

# near ground turns no view below this pitch (deg): a roof view pitched nearer to nadir no
# longer sees the walls it is joined through (measured, README: `eaves` with its roof views
# turned to -73..-78 deg registered 39 of 39, with a 20 m bound, to -79..-86 deg, 34 of 39; the
# tower's, to -83..-86, were lost); -75 keeps most of the gain (`eaves` 98.2 % of points < 5 cm,
# 98.4 without the floor, 96.3 without the turn)
NEAR_GROUND_MIN_PITCH_DEG = -75.0
NEAR_ROOF_DOWN_DEG = 60.0  # views looking down more steeply than this are roof views
NEAR_ROOF_GROUND_RATIO = 2.0  # ... moved when the ground is more than this times as far


def is_tall(mesh: trimesh.Trimesh, ground_z: float) -> bool:
    """Whether the building is taller than it is wide: near roof applies, not near ground.
    Measured (README): on the five low buildings of the quality suite near ground makes 0.3-2.1
    points more of all points < 5 cm at the same completeness; on a tower the roof views it turns
    (34-37 m up, by 4-15 deg on the example tower) are joined to the rest of the network through
    the far ground, and 6 of its 49 images stop registering."""
    height = float(mesh.bounds[1, 2]) - ground_z
    return height > float(max(mesh.extents[:2]))


def without_roof_views(c: cand.Candidates, top_m: float) -> cand.Candidates:
    """`c` without the candidates higher than `top_m` (the roof rim's height: the rim sees the
    roof from its edge). Measured on the example tower with the rim (SfM): the greedy choice
    added views 5-13 m over the rim, which saw the ground 30 m below across 2-3 m baselines;
    with the two looking down > 60 deg dropped, all points < 5 cm 95.52 -> 96.77 % (59 images,
    completeness @0.25 m 98.99 -> 98.89 %); the next one it took, 9 m over the rim's corner at
    58 deg, held 280 of the 954 points > 5 cm of the model it was in."""
    return c.take(c.positions[:, 2] <= top_m)


def near_ground(
    c: cand.Candidates, k: np.ndarray, camera: Camera, ground_z: float, far_ground_m: float
) -> cand.Candidates:
    """`c` with the selected candidates `k` pitched down so that their image's top edge meets
    the ground within `far_ground_m` (`orientation.pitch_for_near_ground`); yaw and position
    unchanged."""
    pitch = c.pitch_rad.copy()
    pitch[k] = pitch_for_near_ground(
        c.pitch_rad[k],
        c.positions[k, 2] - ground_z,
        math.atan2(camera.cy_px, camera.fy_px),
        far_ground_m,
        math.radians(max(camera.gimbal_pitch_min_deg, NEAR_GROUND_MIN_PITCH_DEG)),
    )
    R = c.R_world_from_cam.copy()
    R[k] = R_world_from_cam_from_yaw_pitch(c.yaw_rad[k], pitch[k])
    return dataclasses.replace(c, pitch_rad=pitch, R_world_from_cam=R)


def _nearest_depth(
    c: cand.Candidates, k: np.ndarray, camera: Camera, caster: RayCaster
) -> np.ndarray:
    """(len(k),) depth (m, along the optical axis) of the nearest surface each of the views `k`
    sees through a 7 x 5 grid of its pixels (inf: none)."""
    u = (np.linspace(0.0, 1.0, 7) * camera.width_px - camera.cx_px) / camera.fx_px
    v = (np.linspace(0.0, 1.0, 5) * camera.height_px - camera.cy_px) / camera.fy_px
    uu, vv = np.meshgrid(u, v)
    rays_cam = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)], axis=1)  # depth 1 each
    rays = np.einsum("kij,rj->kri", c.R_world_from_cam[k], rays_cam).reshape(-1, 3)
    origins = np.repeat(c.positions[k], len(rays_cam), axis=0)
    _, dist = caster.first_hit(origins, rays)
    depth = dist / np.linalg.norm(rays, axis=1)  # a unit of depth per unit of these rays
    return depth.reshape(len(k), len(rays_cam)).min(axis=1)


def near_roof(
    c: cand.Candidates,
    k: np.ndarray,
    mesh: trimesh.Trimesh,
    camera: Camera,
    caster: RayCaster,
    ground_z: float,
    margin_m: float,
    fraction: float,
) -> cand.Candidates:
    """`c` with those of the selected candidates `k` that look down at the building with the
    ground more than `NEAR_ROOF_GROUND_RATIO` times as deep in the image as the nearest surface
    they see (`caster`: the whole scene) moved along their optical axis to `fraction` of that
    surface's depth, where that keeps them `margin_m` from every surface of `mesh`; orientation
    unchanged."""
    axis = c.R_world_from_cam[k, :, 2]
    down = -axis[:, 2] > math.sin(math.radians(NEAR_ROOF_DOWN_DEG))
    k_down, axis = k[down], axis[down]
    depth = _nearest_depth(c, k_down, camera, caster)
    to_ground = (c.positions[k_down, 2] - ground_z) / -axis[:, 2]  # along the axis
    move = np.isfinite(depth) & (to_ground > NEAR_ROOF_GROUND_RATIO * depth)
    k_move, step = k_down[move], (1.0 - fraction) * depth[move]
    moved = c.positions[k_move] + axis[move] * step[:, None]
    clear = np.ones(len(moved), dtype=bool)
    if len(moved):
        clear = trimesh.proximity.closest_point(mesh, moved)[1] >= margin_m
    positions, distance = c.positions.copy(), c.distance_m.copy()
    positions[k_move[clear]] = moved[clear]
    distance[k_move[clear]] *= fraction
    return dataclasses.replace(c, positions=positions, distance_m=distance)
