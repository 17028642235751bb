"""Baseline planner: the structure scan a ground station flies (`pnd-fly plan --method orbit`).

Facade rings
    The footprint is the convex hull of the mesh's vertices projected on the local xy plane.
    Rings follow that hull offset outwards by the standoff distance
    d = max(camera.distance_for_gsd(gsd_m), margin_m) (a rounded offset: straight parallels of
    the hull edges joined by circular arcs of radius d around the hull corners), so every
    camera is at least d horizontally from the object. The camera looks horizontally at the
    facade (towards the nearest hull point); stations along a ring are spaced so that
    consecutive images overlap by `overlap` (front overlap, default 70%) at the facade: a step of
    (1 - overlap) * W along straight parts, W = d * width_px / fx the image footprint width,
    and (1 - overlap) * fov_x of rotation around corners.
    Rings are stacked from the lowest to the highest vertex of the mesh with side overlap
    `side_overlap` (default overlap - 0.1, i.e. 60%): layer spacing (1 - side_overlap) * H,
    H = d * height_px / fy. A ring's camera flies at its layer's centre height, raised to
    `min_height_m` if lower; the gimbal then pitches down to aim at the layer centre (the
    facade), within the camera's gimbal limits.
Roof grid
    A nadir lawnmower grid at d above the highest vertex (at least `min_height_m`), over the
    footprint's bounding box (points kept within half a grid step of the hull), flight lines
    along local x, front overlap along the track (image height) and side overlap across it
    (image width). Gimbal at -90 deg, or the camera's lowest pitch if it cannot reach nadir.

Views are ordered ring by ring (bottom up, alternating direction) then grid line by line.
Roll is always 0; camera axes are OpenCV (x right, y down, z forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from pnd_fly.errors import InputError, PlanningError
from pnd_fly.planner.camera import Camera
from pnd_fly.planner.orientation import R_world_from_cam_from_yaw_pitch


@dataclass(frozen=True)
class OrbitPlan:
    """The structure scan: views plus the numbers that produced them."""

    positions_local_m: np.ndarray
    """(n, 3) camera centres, local frame (m)."""
    R_world_from_cam: np.ndarray
    """(n, 3, 3) camera-to-local rotations."""
    kind: np.ndarray
    """(n,) 0 for a facade ring view, 1 for a roof grid view."""
    standoff_m: float
    ring_heights_m: tuple[float, ...]
    ring_station_count: int
    ring_step_m: float
    layer_step_m: float
    grid_shape: tuple[int, int]
    grid_altitude_m: float
    front_overlap: float
    side_overlap: float

    def summary(self) -> dict[str, object]:
        return {
            "views": len(self.positions_local_m),
            "ring_views": int((self.kind == 0).sum()),
            "grid_views": int((self.kind == 1).sum()),
            "standoff_m": round(self.standoff_m, 3),
            "rings": len(self.ring_heights_m),
            "ring_heights_m": [round(h, 3) for h in self.ring_heights_m],
            "ring_stations": self.ring_station_count,
            "ring_step_m": round(self.ring_step_m, 3),
            "layer_step_m": round(self.layer_step_m, 3),
            "grid_shape": list(self.grid_shape),
            "grid_altitude_m": round(self.grid_altitude_m, 3),
            "front_overlap": self.front_overlap,
            "side_overlap": self.side_overlap,
        }


def _ring(
    hull_xy: np.ndarray, d: float, step_m: float, step_rad: float
) -> tuple[np.ndarray, np.ndarray]:
    """Stations on the hull offset by d. hull_xy: (h, 2) CCW. Returns (k, 2) xy and (k,) yaw
    of the inward (looking) direction. Straight parts are measured in metres, arcs in
    radians converted to `step_m / step_rad` metres per radian."""
    p = hull_xy
    e = np.roll(p, -1, axis=0) - p
    length = np.linalg.norm(e, axis=1)
    n_out = np.stack([e[:, 1], -e[:, 0]], axis=1) / length[:, None]
    ang_out = np.arctan2(n_out[:, 1], n_out[:, 0])
    ang_in = np.roll(ang_out, 1)  # outward angle of the previous edge
    turn = np.mod(ang_out - ang_in, 2.0 * np.pi)  # arc at vertex i, CCW
    arc_measure = turn * step_m / step_rad
    # segments in order: arc at vertex i, then edge i
    measure = np.stack([arc_measure, length], axis=1).ravel()
    total = float(measure.sum())
    count = max(3, math.ceil(total / step_m - 1e-9))
    mu = np.arange(count) * total / count
    cum = np.concatenate([[0.0], np.cumsum(measure)])
    seg = np.clip(np.searchsorted(cum, mu, side="right") - 1, 0, len(measure) - 1)
    frac = np.where(measure[seg] > 0, (mu - cum[seg]) / np.maximum(measure[seg], 1e-12), 0.0)
    vert = seg // 2
    is_arc = seg % 2 == 0
    theta = np.where(is_arc, ang_in[vert] + frac * turn[vert], ang_out[vert])
    radial = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    along = np.where(is_arc[:, None], 0.0, frac[:, None] * e[vert])
    xy = p[vert] + along + d * radial
    return xy, np.mod(theta + np.pi, 2.0 * np.pi)


def plan_orbit_layout(
    mesh: trimesh.Trimesh,
    camera: Camera,
    gsd_m: float,
    margin_m: float,
    min_height_m: float,
    overlap: float = 0.7,
    side_overlap: float | None = None,
) -> OrbitPlan:
    """The structure scan of `mesh` (local frame, m, z up); see the module docstring."""
    side = overlap - 0.1 if side_overlap is None else side_overlap
    for name, value in (("overlap", overlap), ("side overlap", side)):
        if not 0.0 <= value < 1.0:
            raise InputError(f"orbit: {name} must be in [0, 1), got {value!r}")
    if gsd_m <= 0 or margin_m < 0:
        raise InputError(f"orbit: need gsd > 0 and margin >= 0, got {gsd_m!r}, {margin_m!r}")
    vertices = np.asarray(mesh.vertices, dtype=float)
    if len(vertices) < 3:
        raise InputError("orbit: mesh has too few vertices")
    try:
        hull = ConvexHull(vertices[:, :2])
    except QhullError:
        raise PlanningError("orbit: the mesh's footprint is degenerate (no area)") from None
    hull_xy = vertices[hull.vertices, :2]
    z_bot, z_top = float(vertices[:, 2].min()), float(vertices[:, 2].max())
    d = max(camera.distance_for_gsd(gsd_m), margin_m)
    w_m = d * camera.width_px / camera.fx_px
    h_m = d * camera.height_px / camera.fy_px
    pmin, pmax = (
        math.radians(camera.gimbal_pitch_min_deg),
        math.radians(camera.gimbal_pitch_max_deg),
    )

    # facade rings
    ring_step = (1.0 - overlap) * w_m
    xy, yaw = _ring(hull_xy, d, ring_step, (1.0 - overlap) * camera.fov_x_rad)
    layer_step = (1.0 - side) * h_m
    span = z_top - z_bot
    n_layers = 1 + max(0, math.ceil((span - h_m) / layer_step - 1e-9))
    if n_layers == 1:
        targets = np.array([z_bot + span / 2.0])
    else:
        targets = np.linspace(z_bot + h_m / 2.0, z_top - h_m / 2.0, n_layers)
    cam_z = np.maximum(targets, min_height_m)
    pitch = np.clip(np.arctan2(targets - cam_z, d), pmin, pmax)
    k = len(xy)
    ring_pos, ring_yaw, ring_pitch = [], [], []
    for j in range(n_layers):
        order = np.arange(k) if j % 2 == 0 else np.arange(k)[::-1]
        ring_pos.append(np.column_stack([xy[order], np.full(k, cam_z[j])]))
        ring_yaw.append(yaw[order])
        ring_pitch.append(np.full(k, pitch[j]))

    # roof grid
    alt = max(z_top + d, min_height_m)
    depth = alt - z_top
    wg, hg = depth * camera.width_px / camera.fx_px, depth * camera.height_px / camera.fy_px
    lo, hi = hull_xy.min(axis=0), hull_xy.max(axis=0)
    step_x, step_y = (1.0 - overlap) * hg, (1.0 - side) * wg
    nx = max(2, 1 + math.ceil((hi[0] - lo[0]) / step_x - 1e-9))
    ny = max(2, 1 + math.ceil((hi[1] - lo[1]) / step_y - 1e-9))
    gx = np.linspace(lo[0], hi[0], nx) if hi[0] > lo[0] else np.full(nx, lo[0])
    gy = np.linspace(lo[1], hi[1], ny) if hi[1] > lo[1] else np.full(ny, lo[1])
    gxx, gyy = np.meshgrid(gx, gy)  # (ny, nx): row j is flight line j
    gxx[1::2] = gxx[1::2, ::-1]  # serpentine
    grid_xy = np.column_stack([gxx.ravel(), gyy.ravel()])
    eq = hull.equations  # A x + b <= 0 inside
    slack = 0.5 * max(gx[1] - gx[0], gy[1] - gy[0])
    inside = np.max(grid_xy @ eq[:, :2].T + eq[:, 2], axis=1) <= slack + 1e-9
    grid_xy = grid_xy[inside]
    nadir = max(-math.pi / 2.0, pmin)
    grid_pos = np.column_stack([grid_xy, np.full(len(grid_xy), alt)])

    positions = np.concatenate([*ring_pos, grid_pos])
    yaws = np.concatenate([*ring_yaw, np.zeros(len(grid_pos))])
    pitches = np.concatenate([*ring_pitch, np.full(len(grid_pos), nadir)])
    kind = np.concatenate(
        [np.zeros(k * n_layers, dtype=np.int64), np.ones(len(grid_pos), dtype=np.int64)]
    )
    return OrbitPlan(
        positions_local_m=positions,
        R_world_from_cam=R_world_from_cam_from_yaw_pitch(yaws, pitches),
        kind=kind,
        standoff_m=d,
        ring_heights_m=tuple(float(z) for z in cam_z),
        ring_station_count=k,
        ring_step_m=ring_step,
        layer_step_m=layer_step,
        grid_shape=(ny, nx),
        grid_altitude_m=alt,
        front_overlap=overlap,
        side_overlap=side,
    )


def plan_orbit(
    mesh: trimesh.Trimesh,
    camera: Camera,
    gsd_m: float,
    margin_m: float,
    min_height_m: float,
    overlap: float = 0.7,
) -> tuple[np.ndarray, np.ndarray]:
    """Structure-scan views: (positions_local_m (n, 3) m, R_world_from_cam (n, 3, 3)).

    overlap is the front overlap; side overlap is overlap - 0.1 (see `plan_orbit_layout` for
    the full record and an explicit side overlap).
    """
    plan = plan_orbit_layout(mesh, camera, gsd_m, margin_m, min_height_m, overlap)
    return plan.positions_local_m, plan.R_world_from_cam
