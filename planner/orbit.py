"""Baseline planner: the structure scan a careful pilot flies (`pnd-fly plan --method orbit`).

Facade rings
    The footprint is the convex hull of the mesh's vertices projected on the local xy plane.
    R >= 3 rings (more when the facade is taller than the image footprints cover with the side
    overlap) are spread over the building's height: ring k of R aims at the target height
    t_k = z_bot + (k + 0.5) / R * (z_top - z_bot) from an elevation angle e_k rising linearly
    from 0 (lowest ring) to `top_elevation_deg` (default 40 deg, the highest ring looks down on
    the roof's edge). A ring follows the hull offset outwards by the horizontal standoff
    max(d cos e_k, margin_m), d = max(camera.distance_for_gsd(gsd_m), margin_m) (a rounded
    offset: straight parallels of the hull edges joined by circular arcs around the hull
    corners), so the slant distance to the target is about d and every camera is at least the
    margin from the object. The camera flies at t_k + standoff tan e_k, raised to
    `min_height_m` if lower (so low rings look slightly down rather than up), yaw towards the
    nearest hull point, gimbal pitched at the target height within the camera's gimbal limits.
    Stations along a ring are spread evenly by length (arcs count as (1 - overlap) * W per
    (1 - overlap) * fov_x of turn, W = d * width_px / fx the image footprint width), their
    number set by the front overlap `overlap` (default 70%) or by the image count `views`.
Roof grid
    A nadir lawnmower grid at d above the highest vertex (at least `min_height_m`) over the
    footprint's bounding box, flight lines along local x. With `overlap`: front overlap along
    the track (image height) and side overlap across it (image width), points kept within half
    a grid step of the hull; with `views`: g x g cell centres of the bounding box, g = 2 below
    75 views, 3 below 160 and so on (g = round(sqrt(views / 10)), at least 2). Gimbal at -90
    deg, or the camera's lowest pitch if it cannot reach nadir.
Image count
    `views` = N fixes the total: the grid takes g^2, the rings share the rest evenly (the
    lower rings take the remainder); rings are dropped (down to 1) when fewer than 10 stations
    per ring would be left (10: neighbours 36 deg apart). So any plan can be compared with an
    orbit of the same count.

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
from pnd_fly.planner.ground import is_tall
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
    ring: np.ndarray
    """(n,) ring index of each view (-1 for grid views)."""
    standoff_m: float
    ring_heights_m: tuple[float, ...]
    ring_targets_m: tuple[float, ...]
    ring_standoffs_m: tuple[float, ...]
    ring_stations: tuple[int, ...]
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
            "ring_targets_m": [round(h, 3) for h in self.ring_targets_m],
            "ring_standoffs_m": [round(h, 3) for h in self.ring_standoffs_m],
            "ring_stations": list(self.ring_stations),
            "grid_shape": list(self.grid_shape),
            "grid_altitude_m": round(self.grid_altitude_m, 3),
            "front_overlap": self.front_overlap,
            "side_overlap": self.side_overlap,
        }


def _ring(
    hull_xy: np.ndarray, d: float, step_m: float, step_rad: float, count: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Stations on the hull offset by d. hull_xy: (h, 2) CCW. Returns (k, 2) xy and (k,) yaw
    of the inward (looking) direction. Straight parts are measured in metres, arcs in
    radians converted to `step_m / step_rad` metres per radian; `count` stations evenly
    spread by that measure, or as many as a spacing of `step_m` needs (at least 3)."""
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
    if count is None:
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


def _allocate(views: int, n_rings: int) -> tuple[int, list[int]]:
    """(grid side g, stations per ring) for a total of `views` images; see module docstring."""
    g = max(2, round(math.sqrt(views / 10.0)))
    rest = views - g * g
    if rest < 6:
        raise InputError(f"orbit: {views} views are too few (need at least {g * g + 6})")
    n_rings = max(1, min(n_rings, rest // 10))
    base, extra = divmod(rest, n_rings)
    return g, [base + (1 if k < extra else 0) for k in range(n_rings)]


def _grid(
    hull: ConvexHull, hull_xy: np.ndarray, step: tuple[float, float] | None, side: int
) -> tuple[np.ndarray, tuple[int, int]]:
    """Roof grid xy (k, 2), serpentine along x: by overlap steps (kept within half a step of
    the hull) or, with step None, the side x side cell centres of the bounding box."""
    lo, hi = hull_xy.min(axis=0), hull_xy.max(axis=0)
    if step is None:
        nx = ny = side
        gx = lo[0] + (np.arange(nx) + 0.5) * (hi[0] - lo[0]) / nx
        gy = lo[1] + (np.arange(ny) + 0.5) * (hi[1] - lo[1]) / ny
    else:
        nx = max(2, 1 + math.ceil((hi[0] - lo[0]) / step[0] - 1e-9))
        ny = max(2, 1 + math.ceil((hi[1] - lo[1]) / step[1] - 1e-9))
        gx = np.linspace(lo[0], hi[0], nx) if hi[0] > lo[0] else np.full(nx, lo[0])
        gy = np.linspace(lo[1], hi[1], ny) if hi[1] > lo[1] else np.full(ny, lo[1])
    gxx, gyy = np.meshgrid(gx, gy)  # (ny, nx): row j is flight line j
    gxx[1::2] = gxx[1::2, ::-1]  # serpentine
    grid_xy = np.column_stack([gxx.ravel(), gyy.ravel()])
    if step is not None:
        eq = hull.equations  # A x + b <= 0 inside
        slack = 0.5 * max(gx[1] - gx[0], gy[1] - gy[0])
        grid_xy = grid_xy[np.max(grid_xy @ eq[:, :2].T + eq[:, 2], axis=1) <= slack + 1e-9]
    return grid_xy, (ny, nx)


def plan_orbit_layout(
    mesh: trimesh.Trimesh,
    camera: Camera,
    gsd_m: float,
    margin_m: float,
    min_height_m: float,
    overlap: float = 0.7,
    side_overlap: float | None = None,
    views: int | None = None,
    top_elevation_deg: float = 40.0,
    min_rings: int = 3,
) -> OrbitPlan:
    """The structure scan of `mesh` (local frame, m, z up); see the module docstring."""
    side = overlap - 0.1 if side_overlap is None else side_overlap
    for name, value in (("overlap", overlap), ("side overlap", side)):
        if not 0.0 <= value < 1.0:
            raise InputError(f"orbit: {name} must be in [0, 1), got {value!r}")
    if gsd_m <= 0 or margin_m < 0:
        raise InputError(f"orbit: need gsd > 0 and margin >= 0, got {gsd_m!r}, {margin_m!r}")
    if not 0.0 <= top_elevation_deg < 90.0 or min_rings < 1:
        raise InputError("orbit: top elevation must be in [0, 90) deg and min rings >= 1")
    vertices = np.asarray(mesh.vertices, dtype=float)
    if len(vertices) < 3:
        raise InputError("orbit: mesh has too few vertices")
    try:
        hull = ConvexHull(vertices[:, :2])
    except QhullError:
        raise PlanningError("orbit: the mesh's footprint is degenerate (no area)") from None
    hull_xy = vertices[hull.vertices, :2]
    z_bot, z_top = float(vertices[:, 2].min()), float(vertices[:, 2].max())
    span = z_top - z_bot
    d = max(camera.distance_for_gsd(gsd_m), margin_m)
    w_m = d * camera.width_px / camera.fx_px
    h_m = d * camera.height_px / camera.fy_px
    pmin, pmax = (
        math.radians(camera.gimbal_pitch_min_deg),
        math.radians(camera.gimbal_pitch_max_deg),
    )
    n_rings = max(min_rings, math.ceil(span / ((1.0 - side) * h_m) - 1e-9))
    if views is None:
        stations: list[int | None] = [None] * n_rings
        g = 0
    else:
        g, counts = _allocate(views, n_rings)
        stations = list(counts)
        n_rings = len(counts)
    targets = z_bot + (np.arange(n_rings) + 0.5) / n_rings * span
    elev = np.radians(np.linspace(0.0, top_elevation_deg, n_rings)) if n_rings > 1 else np.zeros(1)
    standoff = np.maximum(d * np.cos(elev), margin_m)
    cam_z = np.maximum(targets + standoff * np.tan(elev), min_height_m)
    pitch = np.clip(np.arctan2(targets - cam_z, standoff), pmin, pmax)
    ring_step = (1.0 - overlap) * w_m
    step_rad = (1.0 - overlap) * camera.fov_x_rad
    pos_l, yaw_l, pitch_l, ring_l = [], [], [], []
    for j in range(n_rings):
        xy, yaw = _ring(hull_xy, float(standoff[j]), ring_step, step_rad, stations[j])
        order = np.arange(len(xy)) if j % 2 == 0 else np.arange(len(xy))[::-1]
        pos_l.append(np.column_stack([xy[order], np.full(len(xy), cam_z[j])]))
        yaw_l.append(yaw[order])
        pitch_l.append(np.full(len(xy), pitch[j]))
        ring_l.append(np.full(len(xy), j))

    alt = max(z_top + d, min_height_m)
    depth = alt - z_top
    wg, hg = depth * camera.width_px / camera.fx_px, depth * camera.height_px / camera.fy_px
    grid_step = None if views is not None else ((1.0 - overlap) * hg, (1.0 - side) * wg)
    grid_xy, grid_shape = _grid(hull, hull_xy, grid_step, g)
    grid_pos = np.column_stack([grid_xy, np.full(len(grid_xy), alt)])
    nadir = max(-math.pi / 2.0, pmin)
    positions = np.concatenate([*pos_l, grid_pos])
    yaws = np.concatenate([*yaw_l, np.zeros(len(grid_pos))])
    pitches = np.concatenate([*pitch_l, np.full(len(grid_pos), nadir)])
    ring_idx = np.concatenate([*ring_l, np.full(len(grid_pos), -1)]).astype(np.int64)
    return OrbitPlan(
        positions_local_m=positions,
        R_world_from_cam=R_world_from_cam_from_yaw_pitch(yaws, pitches),
        kind=(ring_idx < 0).astype(np.int64),
        ring=ring_idx,
        standoff_m=d,
        ring_heights_m=tuple(float(z) for z in cam_z),
        ring_targets_m=tuple(float(z) for z in targets),
        ring_standoffs_m=tuple(float(x) for x in standoff),
        ring_stations=tuple(len(p) for p in pos_l),
        grid_shape=grid_shape,
        grid_altitude_m=alt,
        front_overlap=overlap,
        side_overlap=side,
    )


# roof rim (quality option `--rim`, README "Roof rim"): a tall roof seen from just outside its edge
RIM_OUT_M = 1.0  # stations this far outside the footprint hull
RIM_ABOVE_M = 1.5  # ... and the margin plus this above the building's top
RIM_SPACING_M = 3.0  # along the hull (a corner's quarter turn counts as one spacing)
RIM_PITCH_DEG = -62.0  # looking in and down: the far edge's inner faces near the image's top


def rim_height_m(mesh: trimesh.Trimesh, margin_m: float) -> float:
    """The roof rim's height (local z, m): `margin_m + RIM_ABOVE_M` above `mesh`'s top."""
    return float(mesh.bounds[1, 2]) + margin_m + RIM_ABOVE_M


def uses_rim(mesh: trimesh.Trimesh, rim: bool) -> bool:
    """Whether the planner takes `mesh`'s roof from its rim: `rim` asked for and the building
    taller than it is wide above its lowest point (where its orbit stands: `ground.is_tall`)."""
    return rim and is_tall(mesh, float(mesh.bounds[0, 2]))


def rim_layout(
    mesh: trimesh.Trimesh, camera: Camera, margin_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """The roof rim of `mesh`: positions (k, 3) and R_world_from_cam (k, 3, 3) of stations on
    its footprint hull offset by `RIM_OUT_M`, `margin_m + RIM_ABOVE_M` above its top (so at
    least that far from it), every `RIM_SPACING_M`, each looking inwards (across the hull edge
    or, at a corner, along its bisector) at `RIM_PITCH_DEG` (within the gimbal's limits).

    Measured on the example tower (SfM): its 2 x 2 roof grid 19.5 m over the roof and a top
    ring 20 m out see the inner faces of the parapet from 28 m, across the ground 30-60 m away
    (a third of the ground points seen only from the top ring off by > 5 cm); the rim sees
    them from 10-12 m with the roof well filling the image. `--rim --target 1 --views 62`, 62
    images: completeness @0.25 m 99.06 %, points < 5 cm 97.40 % (the 89-image orbit 98.68 /
    93.13 %, the plan without the rim 95.33 / 96.76 %; README, "Roof rim")."""
    vertices = np.asarray(mesh.vertices, dtype=float)
    try:
        hull = ConvexHull(vertices[:, :2])
    except QhullError:
        return np.zeros((0, 3)), np.zeros((0, 3, 3))
    xy, yaw = _ring(vertices[hull.vertices, :2], RIM_OUT_M, RIM_SPACING_M, math.pi / 2.0)
    z = rim_height_m(mesh, margin_m)
    pitch = np.clip(
        math.radians(RIM_PITCH_DEG),
        math.radians(camera.gimbal_pitch_min_deg),
        math.radians(camera.gimbal_pitch_max_deg),
    )
    positions = np.column_stack([xy, np.full(len(xy), z)])
    return positions, R_world_from_cam_from_yaw_pitch(yaw, np.full(len(xy), pitch))


def pool_layout(
    mesh: trimesh.Trimesh,
    camera: Camera,
    gsd_m: float,
    margin_m: float,
    min_height_m: float,
    overlap: float,
    rim: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """The orbit of `mesh` as the planner takes its views (positions (k, 3), R_world_from_cam
    (k, 3, 3)): `plan_orbit_layout`'s, and where `uses_rim`, its top ring and roof grid
    replaced by its roof rim (`rim_layout`)."""
    layout = plan_orbit_layout(mesh, camera, gsd_m, margin_m, min_height_m, overlap)
    pos, R = layout.positions_local_m, layout.R_world_from_cam
    if not uses_rim(mesh, rim):
        return pos, R
    keep = (layout.ring >= 0) & (layout.ring < layout.ring.max())
    rim_pos, rim_R = rim_layout(mesh, camera, margin_m)
    return np.concatenate([pos[keep], rim_pos]), np.concatenate([R[keep], rim_R])


def plan_orbit(
    mesh: trimesh.Trimesh,
    camera: Camera,
    gsd_m: float,
    margin_m: float,
    min_height_m: float,
    overlap: float = 0.7,
    views: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Structure-scan views: (positions_local_m (n, 3) m, R_world_from_cam (n, 3, 3)).

    overlap is the front overlap; side overlap is overlap - 0.1; `views` fixes the image
    count instead (see `plan_orbit_layout` for the full record).
    """
    plan = plan_orbit_layout(mesh, camera, gsd_m, margin_m, min_height_m, overlap, views=views)
    return plan.positions_local_m, plan.R_world_from_cam
