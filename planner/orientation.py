"""Camera orientation on a multicopter gimbal: vehicle yaw + gimbal pitch, roll fixed at 0.

Frames: `local` (metres, z up). Camera axes follow OpenCV (x right, y down, z forward);
`R_world_from_cam` has those axes as its columns, expressed in the local frame. Yaw is the
direction of the optical axis projected on the local xy plane, counter-clockwise from +x;
pitch is the elevation of the optical axis (0 horizontal, -pi/2 straight down).
"""

from __future__ import annotations

import numpy as np

_UP = np.array([0.0, 0.0, 1.0])


def R_world_from_cam_from_yaw_pitch(yaw_rad: np.ndarray, pitch_rad: np.ndarray) -> np.ndarray:
    """(k,) yaw, (k,) pitch (rad) -> (k, 3, 3) R_world_from_cam with zero roll."""
    yaw = np.asarray(yaw_rad, dtype=float).reshape(-1)
    pitch = np.asarray(pitch_rad, dtype=float).reshape(-1)
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    z_cam = np.stack([cp * cy, cp * sy, sp], axis=1)  # forward
    x_cam = np.stack([sy, -cy, np.zeros_like(yaw)], axis=1)  # right, horizontal
    y_cam = np.cross(z_cam, x_cam)  # down-ish
    return np.stack([x_cam, y_cam, z_cam], axis=2)


def yaw_pitch_from_look(
    look: np.ndarray, yaw_if_vertical_rad: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """(k, 3) viewing directions (local) -> (k,) yaw and (k,) pitch in rad. A vertical view has
    no yaw of its own; it gets `yaw_if_vertical_rad`."""
    look = np.asarray(look, dtype=float).reshape(-1, 3)
    look = look / np.linalg.norm(look, axis=1, keepdims=True)
    horizontal = np.hypot(look[:, 0], look[:, 1])
    yaw = np.where(horizontal > 1e-6, np.arctan2(look[:, 1], look[:, 0]), yaw_if_vertical_rad)
    pitch = np.arcsin(np.clip(look[:, 2], -1.0, 1.0))
    return yaw, pitch


def yaw_pitch_from_R(R_world_from_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(k, 3, 3) zero-roll R_world_from_cam -> (k,) yaw and (k,) pitch in rad. The yaw of a
    vertical view is its image's: the right axis is (sin yaw, -cos yaw, 0)."""
    R = np.asarray(R_world_from_cam, dtype=float).reshape(-1, 3, 3)
    yaw, pitch = yaw_pitch_from_look(R[:, :, 2])
    vertical = np.hypot(R[:, 0, 2], R[:, 1, 2]) <= 1e-6
    return np.where(vertical, np.arctan2(R[:, 0, 0], -R[:, 1, 0]), yaw), pitch


def look_at(positions: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(k, 3) camera centres and (k, 3) targets (local) -> (k, 3, 3) zero-roll R_world_from_cam."""
    yaw, pitch = yaw_pitch_from_look(np.asarray(targets) - np.asarray(positions))
    return R_world_from_cam_from_yaw_pitch(yaw, pitch)


def pitch_for_near_ground(
    pitch_rad: np.ndarray,
    height_m: np.ndarray,
    top_half_fov_rad: float,
    max_ground_m: float,
    min_pitch_rad: float,
) -> np.ndarray:
    """(k,) gimbal pitch (rad) at which the image's top edge meets the ground at most
    `max_ground_m` (horizontal) from the camera, `height_m` (k,) above it. Views whose top edge
    already meets it nearer, or looks at or above the horizon (a view looking across, the sky
    beyond), keep their pitch; none is turned below `min_pitch_rad` (a view already below it
    keeps its pitch: views are only ever pitched down).
    `top_half_fov_rad`: angle between the optical axis and the ray through the image's top edge
    (atan(cy / fy))."""
    pitch = np.asarray(pitch_rad, dtype=float)
    h = np.asarray(height_m, dtype=float)
    top = -pitch - top_half_fov_rad  # depression of the top edge ray
    reach = np.divide(h, np.tan(top), out=np.full_like(h, np.inf), where=top > 0)
    far = (top > 0) & (h > 0) & (reach > max_ground_m)
    need = -(np.arctan2(h, max_ground_m) + top_half_fov_rad)
    return np.where(far, np.minimum(np.maximum(need, min_pitch_rad), pitch), pitch)


SAME_POSE_M = 0.5  # two views closer than this ...
SAME_POSE_RAD = np.radians(10.0)  # ... whose optical axes are closer than this are one view


def new_poses(
    poses: tuple[np.ndarray, np.ndarray], taken: tuple[np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """The `poses` (positions (k, 3) m, R_world_from_cam (k, 3, 3)) that repeat none of `taken`
    (the same): an orbit pool's station can coincide with a plan view (the skeleton is an orbit
    too), and a second image from one pose adds no baseline (a join view on the courtyard was
    one, a track fill view on the tall building two)."""
    (pos, R), (taken_pos, taken_R) = poses, taken
    if len(pos) == 0 or len(taken_pos) == 0:
        return pos, R
    near = np.linalg.norm(pos[:, None, :] - taken_pos[None, :, :], axis=2) < SAME_POSE_M
    same = near & (np.einsum("ki,ti->kt", R[:, :, 2], taken_R[:, :, 2]) > np.cos(SAME_POSE_RAD))
    new = ~same.any(axis=1)
    return pos[new], R[new]
