"""Candidate camera placement (paper, sec. 3.1).

One fronto-parallel candidate per (subdivided) triangle T: at C = Tc + d * Tn looking along -Tn,
with d = s * f / p the distance giving the ground sampling distance s. A candidate that would
be inside the object, occluded from Tc, or within the safety margin of any surface is moved
along Tn to the feasible distance closest to d, searched on a grid of distances in
[margin, gsd_max_factor * d] (moving further than that would break the GSD bound). It is dropped
when no distance is feasible, when it is below the minimum height above ground, or when looking
along -Tn needs a gimbal pitch outside the camera's limits.

Distance to the surface is computed against the mesh vertices with a KD-tree: after subdivision
every surface point is within l / sqrt(3) of a vertex (l = the longest edge), so a candidate
counts as outside the margin only if its vertex distance exceeds margin + l / sqrt(3). That is
conservative: no feasible candidate is ever inside the margin.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numba
import numpy as np
import trimesh
from scipy.spatial import cKDTree

from pnd_fly.planner.camera import Camera
from pnd_fly.planner.orientation import (
    R_world_from_cam_from_yaw_pitch,
    yaw_pitch_from_look,
    yaw_pitch_from_R,
)
from pnd_fly.planner.raycast import RayCaster
from pnd_fly.planner.visibility import RAY_EPS_M


@dataclass(frozen=True)
class Candidates:
    """Feasible candidate cameras (parallel arrays, local frame)."""

    positions: np.ndarray  # (k, 3) m
    R_world_from_cam: np.ndarray  # (k, 3, 3)
    yaw_rad: np.ndarray  # (k,)
    pitch_rad: np.ndarray  # (k,)
    triangle: np.ndarray  # (k,) index of the subdivided triangle each was made for
    distance_m: np.ndarray  # (k,) distance from its triangle centre
    n_total: int  # candidates before feasibility (one per triangle)
    n_moved: int  # kept candidates not at the nominal distance d
    n_feasible: int  # feasible candidates before thinning
    dropped: dict[str, int]  # reasons -> counts (of the fronto-parallel candidates)
    n_oblique: int = 0  # oblique candidates placed where the fronto-parallel one is infeasible

    def __len__(self) -> int:
        return len(self.positions)

    def take(self, idx: np.ndarray) -> Candidates:
        """The candidates at `idx` (indices or a boolean mask), in that order; counts kept."""
        return replace(
            self,
            positions=self.positions[idx],
            R_world_from_cam=self.R_world_from_cam[idx],
            yaw_rad=self.yaw_rad[idx],
            pitch_rad=self.pitch_rad[idx],
            triangle=self.triangle[idx],
            distance_m=self.distance_m[idx],
        )


def smoothed_normals(sub: trimesh.Trimesh, radius_m: float) -> np.ndarray:
    """(n, 3) unit normals averaged (area-weighted) over the triangles whose centres lie within
    `radius_m` of each centre. Away from edges this is the face normal; near a sharp edge it
    tilts towards the bisector, so candidates there see both faces (see `place_candidates`)."""
    normals = sub.face_normals
    if radius_m <= 0:
        return normals.copy()
    centres = sub.triangles_center
    tree = cKDTree(centres)
    pairs = tree.query_pairs(radius_m, output_type="ndarray")
    weighted = normals * sub.area_faces[:, None]
    acc = _neighbour_sums(pairs, weighted)
    out = acc / np.linalg.norm(acc, axis=1, keepdims=True)
    bad = ~np.all(np.isfinite(out), axis=1) | (np.einsum("ij,ij->i", out, normals) < 0.1)
    out[bad] = normals[bad]
    return out


@numba.njit(cache=True, nogil=True)
def _neighbour_sums(pairs: np.ndarray, weighted: np.ndarray) -> np.ndarray:
    """(n, 3) `weighted` (n, 3) plus, for each row i, the rows j of the `pairs` (p, 2) (i, j)
    then those of the pairs (j, i), each sum accumulated in pair order: the bits of
    `weighted[i] + bincount(pairs[:, 0], weighted[pairs[:, 1]]) + bincount(pairs[:, 1], ...)`
    column by column, in one compiled pass without the (p,) gathers (cache misses of the
    scene's rows: 28x grid1 at 16x its triangles)."""
    n = len(weighted)
    by_first, by_second = np.zeros((n, 3)), np.zeros((n, 3))
    for p in range(len(pairs)):
        i, j = pairs[p, 0], pairs[p, 1]
        for k in range(3):
            by_first[i, k] += weighted[j, k]
            by_second[j, k] += weighted[i, k]
    return (weighted + by_first) + by_second


def tilted_up(normals: np.ndarray, angle_rad: float) -> np.ndarray:
    """(k, 3) unit directions: each normal (k, 3) rotated by `angle_rad` towards +z in its
    vertical plane (at most to vertical). Normals within 18 deg of vertical are returned as
    they are (no defined vertical plane)."""
    up = np.array([0.0, 0.0, 1.0])
    u = up - normals[:, 2:3] * normals
    norm = np.linalg.norm(u, axis=1, keepdims=True)
    ok = norm[:, 0] > 0.3
    u = np.where(ok[:, None], u / np.maximum(norm, 1e-12), 0.0)
    elev = np.arcsin(np.clip(normals[:, 2], -1.0, 1.0))
    a = np.minimum(angle_rad, np.pi / 2 - elev)[:, None]
    horiz = normals - normals[:, 2:3] * up
    horiz /= np.maximum(np.linalg.norm(horiz, axis=1, keepdims=True), 1e-12)
    out = np.cos(elev[:, None] + a) * horiz + np.sin(elev[:, None] + a) * up
    return np.where(ok[:, None], out, normals)


MAX_GRID_CELLS = 1 << 25  # the voxel grid of `VertexClearance` (1 byte per cell)


class VertexClearance:
    """Which points are farther than `radius_m` from every one of `vertices` (n, 3) (m), among
    points within `reach_m` of the vertices' bounding box: the KD-tree's answer (nearest vertex
    farther than `radius_m`), mostly decided without it.

    A voxel grid of cell `radius_m` / 3 marks the cells within `radius_m` (box to box) of a cell
    holding a vertex, and those within `radius_m` of one by their farthest corners: a point
    outside the first is clear, one inside the second is not, and only the points in between
    are queried on the tree (a query costs a tree descent each, even far from every vertex).
    Decisions keep 1 um of slack, so the answer is the tree's. A grid that would exceed
    `MAX_GRID_CELLS` is not built (every point goes to the tree)."""

    def __init__(self, vertices: np.ndarray, radius_m: float, reach_m: float) -> None:
        self.tree = cKDTree(vertices)
        self.radius_m = radius_m
        self.state: np.ndarray | None = None  # 0 clear, 1 undecided, 2 blocked
        h, tol = radius_m / 3.0, 1e-6
        if len(vertices) == 0 or radius_m <= 0:
            return
        self.h, self.lo = h, vertices.min(axis=0) - reach_m - h
        dims = np.floor((vertices.max(axis=0) + reach_m + h - self.lo) / h) + 1
        if float(np.prod(dims)) > MAX_GRID_CELLS:
            return
        dims = dims.astype(np.int64)
        occupied = np.unique(np.floor((vertices - self.lo) / h).astype(np.int64), axis=0)
        d = np.stack(np.meshgrid(*[np.arange(-4, 5)] * 3, indexing="ij"), -1).reshape(-1, 3)
        box_min = h * np.sqrt((np.maximum(np.abs(d) - 1, 0) ** 2).sum(axis=1))
        box_max = h * np.sqrt(((np.abs(d) + 1) ** 2).sum(axis=1))
        state = np.zeros(dims, dtype=np.int8)
        for offsets, value in (
            (d[box_min <= radius_m + tol], 1),
            (d[box_max <= radius_m - tol], 2),
        ):
            for o in offsets:  # one vectorised write per offset (<= 729)
                cells = occupied + o
                cells = cells[np.all((cells >= 0) & (cells < dims), axis=1)]
                state[cells[:, 0], cells[:, 1], cells[:, 2]] = value
        self.state = state

    def clear(self, points: np.ndarray) -> np.ndarray:
        """(k,) bool for points (k, 3) (m): no vertex within `radius_m`."""
        r = self.radius_m
        if len(points) == 0 or self.tree.n == 0:
            return np.ones(len(points), dtype=bool)
        if self.state is None:
            near, _ = self.tree.query(points, distance_upper_bound=r + 1e-9)
            return near > r
        q = np.floor((points - self.lo) / self.h).astype(np.int64)
        dims = np.array(self.state.shape)
        inside = np.all((q >= 0) & (q < dims), axis=1)
        s = np.ones(len(points), dtype=np.int8)  # outside the grid: the tree decides
        s[inside] = self.state[q[inside, 0], q[inside, 1], q[inside, 2]]
        clear = s == 0
        todo = np.flatnonzero(s == 1)
        near, _ = self.tree.query(points[todo], distance_upper_bound=r + 1e-9)
        clear[todo] = near > r
        return clear


def _feasible_distance(
    caster: RayCaster,
    margin: VertexClearance,
    centres: np.ndarray,
    dirs: np.ndarray,
    grid: np.ndarray,
    distance_m: float,
    min_z_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For k triangle centres (k, 3) and placement directions (k, 3): the feasible distance
    closest to d on `grid` (ties to the larger), (k,) m; (k,) bool some distance is feasible;
    (k,) bool no distance is clear of the margin and unoccluded.

    Feasible: unoccluded from Tc, clear of the margin (`margin`), at least at `min_z_m`. The
    margin is tested lazily, distance by distance from the closest to d, only for the
    triangles without a feasible distance yet (most have one at d itself)."""
    # Occlusion from Tc along the direction: the candidate lies before the first surface hit.
    _, hit = caster.first_hit(centres + RAY_EPS_M * dirs, dirs)
    k = len(dirs)
    unoccluded = grid[None, :] < hit[:, None] - RAY_EPS_M  # (k, g)
    z_ok = centres[:, 2:3] + grid[None, :] * dirs[:, 2:3] >= min_z_m
    best = np.full(k, -1, dtype=np.int64)
    todo = np.arange(k)
    for j in np.argsort(np.abs(grid - distance_m) - 1e-9 * grid, kind="stable"):
        rows = todo[unoccluded[todo, j] & z_ok[todo, j]]
        if len(rows):
            ok = margin.clear(centres[rows] + grid[j] * dirs[rows])
            best[rows[ok]] = j
            todo = todo[best[todo] < 0]
    any_ok = best >= 0
    # No distance clear and unoccluded at all (a feasible one is): test the rest's other ones.
    no_clear = ~any_ok
    rows, cols = np.nonzero(unoccluded[todo] & ~z_ok[todo])
    rows = todo[rows]
    ok = margin.clear(centres[rows] + grid[cols][:, None] * dirs[rows])
    no_clear[rows[ok]] = False
    return grid[np.maximum(best, 0)], any_ok, no_clear


def _pitch_ok(dirs: np.ndarray, camera: Camera, max_pitch_deg: float) -> np.ndarray:
    """(k,) bool: looking along -dirs needs a pitch within the gimbal and `max_pitch_deg`."""
    _, pitch = yaw_pitch_from_look(-dirs)
    p = np.degrees(pitch)
    top = min(camera.gimbal_pitch_max_deg, max_pitch_deg)
    return (p >= camera.gimbal_pitch_min_deg - 1e-9) & (p <= top + 1e-9)


def _thin(
    centres: np.ndarray,
    dirs: np.ndarray,
    yaw: np.ndarray,
    pitch: np.ndarray,
    keep: np.ndarray,
    t: np.ndarray,
    spacing_m: float,
    distance_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Thinning: of the candidates (triangles `keep`, distances t) in one `spacing_m` cell
    whose viewing directions agree within the angle the cell subtends at distance d, keep the
    one closest to d (first triangle on ties). Such candidates fall in the same histogram bins
    of every triangle."""
    pos = centres[keep] + t[:, None] * dirs[keep]
    step = max(spacing_m / distance_m, 1e-3)  # rad
    look_yaw, look_pitch = yaw[keep], pitch[keep]
    key = np.column_stack(
        [
            np.floor(pos / spacing_m).astype(np.int64),
            np.floor(look_pitch / step).astype(np.int64),
            np.floor(np.cos(look_pitch) * look_yaw / step).astype(np.int64),
        ]
    )
    rank = np.lexsort((keep, np.abs(t - distance_m)))
    _, first = np.unique(key[rank], axis=0, return_index=True)
    chosen = np.sort(rank[first])
    return keep[chosen], t[chosen]


def place_candidates(
    caster: RayCaster,
    sub: trimesh.Trimesh,
    camera: Camera,
    distance_m: float,
    margin_m: float,
    ground_z_m: float,
    min_height_m: float,
    gsd_max_factor: float = 1.5,
    steps: int = 24,
    smoothing_m: float = 0.0,
    spacing_m: float = 0.0,
    oblique_deg: tuple[float, ...] = (),
    max_pitch_deg: float = 90.0,
) -> Candidates:
    """Place and filter one candidate per triangle of `sub` (the subdivided mesh).

    caster: ray caster on the validated original mesh; sub: its subdivision (triangle samples).
    smoothing_m > 0 places candidates along normals smoothed over that radius instead of the
    exact face normals (a departure from the paper for meshes with sharp edges; see README).
    spacing_m > 0 thins near-duplicate candidates (see README).
    oblique_deg: where the fronto-parallel candidate is infeasible (below the minimum height,
    outside the gimbal limits, occluded), try directions tilted up by these angles in turn
    (departure, see README). max_pitch_deg: candidates may not look up more than this (on top
    of the gimbal limit; departure: no low images pitched up at the sky).
    """
    centres = sub.triangles_center
    normals = smoothed_normals(sub, smoothing_m)
    n = len(centres)
    dropped: dict[str, int] = {}
    dirs = normals.copy()
    gimbal_ok = _pitch_ok(dirs, camera, max_pitch_deg)
    dropped["gimbal_limits"] = int((~gimbal_ok).sum())

    # Distances along the direction to try: d itself plus a grid over [margin, gsd_max_factor d].
    t_max = gsd_max_factor * distance_m
    grid = np.unique(np.concatenate([[distance_m], np.linspace(margin_m, t_max, steps)]))
    grid = grid[(grid >= margin_m) & (grid <= t_max)]
    slack = float(sub.edges_unique_length.max()) / np.sqrt(3.0)
    margin = VertexClearance(sub.vertices, margin_m + slack, float(grid.max(initial=0.0)))
    min_z = ground_z_m + min_height_m
    idx = np.flatnonzero(gimbal_ok)
    t_all = np.zeros(n)
    ok = np.zeros(n, dtype=bool)
    t_all[idx], ok[idx], no_clear = _feasible_distance(
        caster, margin, centres[idx], dirs[idx], grid, distance_m, min_z
    )
    dropped["inside_margin_or_occluded"] = int(no_clear.sum())
    dropped["below_min_height"] = int((~ok[idx] & ~no_clear).sum())
    n_oblique = 0
    for angle in oblique_deg:
        todo = np.flatnonzero(~ok)
        tilted = tilted_up(normals[todo], np.radians(angle))
        good = _pitch_ok(tilted, camera, max_pitch_deg)
        todo, tilted = todo[good], tilted[good]
        if len(todo) == 0:
            continue
        t_new, ok_new, _ = _feasible_distance(
            caster, margin, centres[todo], tilted, grid, distance_m, min_z
        )
        hit = todo[ok_new]
        dirs[hit], t_all[hit], ok[hit] = tilted[ok_new], t_new[ok_new], True
        n_oblique += len(hit)
    yaw, pitch = yaw_pitch_from_look(-dirs)
    normals = dirs  # from here on: the placement direction of each candidate
    keep = np.flatnonzero(ok)
    t = t_all[keep]
    n_feasible = len(keep)
    if spacing_m > 0 and len(keep):
        keep, t = _thin(centres, normals, yaw, pitch, keep, t, spacing_m, distance_m)
    # Spatially coherent order (by view direction class, then 6 m cells): nearby cameras with
    # similar views end up in one visibility chunk, which makes block culling effective.
    pos = centres[keep] + t[:, None] * normals[keep]
    look_class = 2 * np.argmax(np.abs(normals[keep]), axis=1) + (
        normals[keep][np.arange(len(keep)), np.argmax(np.abs(normals[keep]), axis=1)] > 0
    )
    cell = np.floor(pos / 6.0).astype(np.int64)
    spatial = np.lexsort((cell[:, 2], cell[:, 1], cell[:, 0], look_class))
    keep, t = keep[spatial], t[spatial]
    positions = centres[keep] + t[:, None] * normals[keep]
    R = R_world_from_cam_from_yaw_pitch(yaw[keep], pitch[keep])
    return Candidates(
        positions=positions,
        R_world_from_cam=R,
        yaw_rad=yaw[keep],
        pitch_rad=pitch[keep],
        triangle=keep,
        distance_m=t,
        n_total=n,
        n_moved=int(np.sum(np.abs(t - distance_m) > 1e-9)),
        n_feasible=n_feasible,
        dropped=dropped,
        n_oblique=n_oblique,
    )


def with_fixed(
    c: Candidates, positions: np.ndarray, R_world_from_cam: np.ndarray, sub: trimesh.Trimesh
) -> Candidates:
    """`c` followed by fixed cameras (a seeded selection's skeleton: (k, 3) m positions and
    (k, 3, 3) orientations, local frame); their `triangle` is -1 and their distance the one to
    the nearest triangle centre of `sub`."""
    pos = np.asarray(positions, dtype=float).reshape(-1, 3)
    R = np.asarray(R_world_from_cam, dtype=float).reshape(-1, 3, 3)
    yaw, pitch = yaw_pitch_from_R(R)
    k = len(pos)
    return Candidates(
        positions=np.concatenate([c.positions, pos]),
        R_world_from_cam=np.concatenate([c.R_world_from_cam, R]),
        yaw_rad=np.concatenate([c.yaw_rad, yaw]),
        pitch_rad=np.concatenate([c.pitch_rad, pitch]),
        triangle=np.concatenate([c.triangle, np.full(k, -1, dtype=c.triangle.dtype)]),
        distance_m=np.concatenate([c.distance_m, cKDTree(sub.triangles_center).query(pos)[0]]),
        n_total=c.n_total,
        n_moved=c.n_moved,
        n_feasible=c.n_feasible,
        dropped=c.dropped,
        n_oblique=c.n_oblique,
    )
