"""Synthetic test scenes shared by the test modules (metres, z up, no floor, outward normals)."""

from __future__ import annotations

import numpy as np
import trimesh


def box_building(extents: tuple[float, float, float]) -> trimesh.Trimesh:
    """A box of `extents` (m) centred on the z axis, standing on z = 0, no floor (like a DSM
    mesh)."""
    box = trimesh.creation.box(extents=extents)
    box.apply_translation((0, 0, extents[2] / 2))
    box.update_faces(~(box.face_normals[:, 2] < -0.99))
    return box


def small_building() -> trimesh.Trimesh:
    """A 6 x 4 x 4 m box standing on z = 0, no floor (like a DSM mesh)."""
    return box_building((6, 4, 4))


def gabled_house(
    length: float = 8.0, width: float = 6.0, eave: float = 4.0, ridge: float = 6.0
) -> trimesh.Trimesh:
    """A box house with a gabled roof (ridge along x), no floor, outward normals."""
    L, W, h, H = length, width, eave, ridge
    v = np.array(
        [
            [0, 0, 0],
            [L, 0, 0],
            [L, W, 0],
            [0, W, 0],
            [0, 0, h],
            [L, 0, h],
            [L, W, h],
            [0, W, h],
            [0, W / 2, H],
            [L, W / 2, H],
        ],
        dtype=float,
    )
    f = [
        [0, 1, 5],
        [0, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [5, 6, 9],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
        [7, 4, 8],
        [4, 5, 9],
        [4, 9, 8],
        [6, 7, 8],
        [6, 8, 9],
    ]
    return trimesh.Trimesh(v, np.array(f), process=False)


def viewpoint(i: int, p, target: tuple[float, float, float] = (0.0, 0.0, 4.0)):
    """A Viewpoint `i` at `p` (local m) looking at `target`, zero roll."""
    from pnd_fly.planner.orientation import look_at, yaw_pitch_from_look
    from pnd_fly.planner.viewpoints import Viewpoint

    p = np.asarray(p, dtype=float)
    R = look_at(p[None], np.asarray(target, dtype=float)[None])[0]
    yaw, pitch = yaw_pitch_from_look(np.asarray(target, dtype=float) - p)
    return Viewpoint(
        id=i,
        position_local_m=(float(p[0]), float(p[1]), float(p[2])),
        R_world_from_cam=tuple(tuple(float(v) for v in row) for row in R),  # type: ignore[arg-type]
        yaw_deg=float(np.degrees(yaw[0])),
        gimbal_pitch_deg=float(np.degrees(pitch[0])),
        triangle=0,
    )
