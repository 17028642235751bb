"""Which cameras see which surface points: frustum, viewing angle, resolution and occlusion.

All functions are batched over arrays; occlusion is one Embree occlusion query
(`raycast.RayCaster`) per candidate pair, after the cheap vectorised tests have
removed every pair that fails them. Frames: everything in `local` metres; cameras are given by
centres (k, 3) and `R_world_from_cam` (k, 3, 3) with OpenCV axes.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_limits

from pnd_fly.errors import PlanningError
from pnd_fly.planner.camera import Camera
from pnd_fly.planner.cones import FreeCones, outside_near_cones
from pnd_fly.planner.raycast import RayCaster

RAY_EPS_M = 0.01  # ray origins are lifted this far off the surface along the normal


def segment_clear(
    caster: RayCaster,
    points: np.ndarray,
    normals: np.ndarray,
    targets: np.ndarray,
) -> np.ndarray:
    """(n,) True where the segment from surface points `points` (n, 3) (lifted `RAY_EPS_M`
    along their unit `normals` (n, 3)) to `targets` (n, 3) crosses no part of the mesh (m)."""
    if len(points) == 0:
        return np.zeros(0, dtype=bool)
    return caster.segment_clear(points + RAY_EPS_M * normals, targets)


@dataclass(frozen=True)
class Pairs:
    """Camera-triangle pairs where the camera sees the triangle centre (parallel arrays)."""

    cam: np.ndarray  # (p,) int camera index
    tri: np.ndarray  # (p,) int triangle index
    # (p,) float32 cosine of the angle between triangle normal and the ray to the camera, in
    # [-1, 1] (the histograms bin it by cosine thresholds, `clustering._reduce_pairs`: no arccos)
    cos_angle: np.ndarray
    u_px: np.ndarray  # (p,) image column of the triangle centre
    v_px: np.ndarray  # (p,) image row
    depth_m: np.ndarray  # (p,) depth along the optical axis
    n_tested: int = 0  # pairs passing the cheap tests (each needs a clear segment)
    n_cast: int = 0  # of them, rays cast (the others within their triangles' free cones)

    def __len__(self) -> int:
        return len(self.cam)

    @staticmethod
    def concat(parts: list[Pairs], first_cams: list[int]) -> Pairs:
        """The pairs of `parts` (non-empty) in one, each part's cameras counted from its entry
        of `first_cams`; tested and cast segments summed."""

        def cat(field: str) -> np.ndarray:
            return np.concatenate([getattr(q, field) for q in parts])

        return Pairs(
            cam=np.concatenate(
                [q.cam + np.int32(k) for q, k in zip(parts, first_cams, strict=True)]
            ),
            tri=cat("tri"),
            cos_angle=cat("cos_angle"),
            u_px=cat("u_px"),
            v_px=cat("v_px"),
            depth_m=cat("depth_m"),
            n_tested=sum(q.n_tested for q in parts),
            n_cast=sum(q.n_cast for q in parts),
        )

    @property
    def angle_rad(self) -> np.ndarray:
        """(p,) float32 angle between triangle normal and the ray to the camera."""
        return np.arccos(self.cos_angle)


@dataclass(frozen=True)
class Blocks:
    """Triangles grouped into spatial blocks of similar normal, for conservative culling.

    `order` lists the triangles block by block: block b holds order[ptr[b]:ptr[b + 1]].
    """

    order: np.ndarray  # (n,)
    ptr: np.ndarray  # (nb + 1,)
    centre: np.ndarray  # (nb, 3) mean of the triangle centres
    radius: np.ndarray  # (nb,) max distance of a centre from `centre`
    axis: np.ndarray  # (nb, 3) unit mean normal
    spread_rad: np.ndarray  # (nb,) max angle between a normal and `axis`
    tree: cKDTree  # of `centre`: the blocks near a camera chunk, without testing all of them

    @classmethod
    def build(cls, centres: np.ndarray, normals: np.ndarray, size_m: float) -> Blocks:
        cell = np.floor(centres / size_m).astype(np.int64)
        cell -= cell.min(axis=0)
        dims = cell.max(axis=0) + 1
        dominant = np.argmax(np.abs(normals), axis=1)
        sign = normals[np.arange(len(normals)), dominant] > 0
        normal_class = 2 * dominant + sign
        key = ((cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]) * 6 + normal_class
        _, block = np.unique(key, return_inverse=True)
        nb = int(block.max()) + 1
        order = np.argsort(block, kind="stable")
        ptr = np.zeros(nb + 1, dtype=np.int64)
        np.cumsum(np.bincount(block, minlength=nb), out=ptr[1:])
        count = np.diff(ptr)[:, None]
        centre = np.stack([np.bincount(block, centres[:, k], nb) for k in range(3)], 1) / count
        radius = np.zeros(nb)
        np.maximum.at(radius, block, np.linalg.norm(centres - centre[block], axis=1))
        axis = np.stack([np.bincount(block, normals[:, k], nb) for k in range(3)], 1).astype(float)
        axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-12)
        cos = np.clip(np.einsum("ij,ij->i", normals, axis[block]), -1.0, 1.0)
        spread = np.zeros(nb)
        np.maximum.at(spread, block, np.arccos(cos))
        return cls(order, ptr, centre, radius, axis, spread, cKDTree(centre))

    def candidates(
        self,
        C: np.ndarray,
        R: np.ndarray,
        camera: Camera,
        max_angle_rad: float,
        max_depth_m: float,
    ) -> np.ndarray:
        """(nb,) bool: blocks that may hold a triangle one of the cameras (C (c, 3), R (c, 3, 3))
        sees. Conservative: a block rejected here holds no visible triangle. Only the blocks
        within reach of the chunk (by `tree`) are tested one by one, so the work per chunk is
        bounded by its neighbourhood, not by the scene."""
        half_diag = np.hypot(camera.width_px, camera.height_px) / (
            2 * min(camera.fx_px, camera.fy_px)
        )
        # A block passes the depth test below only within this of some camera centre.
        reach = max_depth_m / np.cos(np.arctan(half_diag)) + float(self.radius.max(initial=0.0))
        mid = C.mean(axis=0)
        spread = float(np.sqrt(((C - mid) ** 2).sum(axis=1)).max(initial=0.0))
        near = np.sort(self.tree.query_ball_point(mid, spread + reach + 1e-3))
        out = np.zeros(len(self.centre), dtype=bool)
        if len(near) == 0:
            return out
        rel = self.centre[None, near, :] - C[:, None, :]  # (c, nb near, 3)
        sq = rel * rel  # the norm's sum (x^2 + y^2) + z^2 as np.linalg.norm adds it, 7x faster
        dist = np.add(sq[..., 0], sq[..., 1])
        dist += sq[..., 2]
        np.sqrt(dist, out=dist)
        rho = self.radius[None, near]
        # Angle between the block's normals and the rays to the camera can reach the limit?
        cos_a = -np.einsum("cbi,bi->cb", rel, self.axis[near]) / np.maximum(dist, 1e-9)
        slack = self.spread_rad[None, near] + np.arcsin(np.clip(rho / np.maximum(dist, 1e-9), 0, 1))
        ok = (dist <= rho) | (np.arccos(np.clip(cos_a, -1, 1)) <= max_angle_rad + slack)
        # The bounding sphere meets the view frustum (4 side planes, in front, within depth)?
        Xc = rel @ R  # (c, nb near, 3) camera coordinates (matmul: 15x einsum here)
        ok &= Xc[..., 2] > -rho
        ok &= (dist - rho) * np.cos(np.arctan(half_diag)) <= max_depth_m
        for ax, f, c0, size in (
            (0, camera.fx_px, camera.cx_px, camera.width_px),
            (1, camera.fy_px, camera.cy_px, camera.height_px),
        ):
            for lo, edge in ((True, 0.0), (False, float(size))):
                # plane through the camera centre and the image edge u = edge (or v = edge)
                nrm = np.array([f, -(edge - c0)]) * (1 if lo else -1)
                nrm = nrm / np.linalg.norm(nrm)
                signed = nrm[0] * Xc[..., ax] + nrm[1] * Xc[..., 2]
                ok &= signed >= -rho
        out[near] = ok.any(axis=0)
        return out


@dataclass(frozen=True)
class _Scene:
    """What every camera chunk of `iter_visible_pairs` reads (shared by the worker threads):
    the triangles, and what the dense tests and the rays need of them, converted once."""

    caster: RayCaster
    centres: np.ndarray  # (n, 3)
    normals: np.ndarray  # (n, 3)
    blocks: Blocks
    camera: Camera
    max_angle_rad: float
    max_depth_m: float
    T32: np.ndarray  # (3, n) float32 centres, transposed
    N32: np.ndarray  # (3, n) float32 normals, transposed
    tn32: np.ndarray  # (n,) float32 centre . normal
    cc32: np.ndarray  # (n,) float32 centre . centre
    ray_start: np.ndarray  # (n, 3) ray origins: centres lifted RAY_EPS_M along the normals
    ray_start32: np.ndarray  # (n, 3) the same in the caster's float32 scene coordinates
    free: np.ndarray | None  # (n,) bool: no face meets the triangle's viewing cone (no ray)
    # (n,) float32 squared cosine of the free angle of the triangles whose cone is free only
    # within it (`cones.free_angles`), inf for the others: no ray where along^2 >= it * dist^2
    free_cos2: np.ndarray | None
    # (n,) float32 the same of the near cones (`cones.FreeCones.near_angle_rad`), inf where none,
    # and (n,) m their reach (0: none): no ray either where the segment is shorter and
    # along^2 >= it dist^2 (`_beyond_near_cones`); None where no triangle has a near cone
    near_cos2: np.ndarray | None
    near_m: np.ndarray | None

    @classmethod
    def build(
        cls,
        caster: RayCaster,
        centres: np.ndarray,
        normals: np.ndarray,
        camera: Camera,
        max_angle_rad: float,
        max_depth_m: float,
        block_m: float,
        free_cones: FreeCones | None = None,
    ) -> _Scene:
        start = centres + RAY_EPS_M * normals
        free = free_cos2 = near_cos2 = near_m = None
        if free_cones is not None:
            free = free_cones.angle_rad >= max_angle_rad
            free_cos2 = _cos2_within(free_cones.angle_rad, (free_cones.angle_rad > 0) & ~free)
            near = (free_cones.near_m > 0) & (free_cones.near_angle_rad > 0)
            if near.any():  # else no pair needs the near test
                near_cos2 = _cos2_within(free_cones.near_angle_rad, near)
                near_m = np.where(near, free_cones.near_m, 0.0)
        return cls(
            caster,
            centres,
            normals,
            Blocks.build(centres, normals, block_m),
            camera,
            max_angle_rad,
            max_depth_m,
            T32=np.ascontiguousarray(centres.T, dtype=np.float32),
            N32=np.ascontiguousarray(normals.T, dtype=np.float32),
            tn32=np.einsum("ij,ij->i", centres, normals).astype(np.float32),
            cc32=np.einsum("ij,ij->i", centres, centres).astype(np.float32),
            ray_start=start,
            ray_start32=caster.to_scene32(start),
            free=free,
            free_cos2=free_cos2,
            near_cos2=near_cos2,
            near_m=near_m,
        )


def _cos2_within(angle_rad: np.ndarray, where: np.ndarray) -> np.ndarray:
    """(n,) float32 squared cosine of `angle_rad` (n,) where `where` (n,) holds, inf elsewhere."""
    out = np.full(len(angle_rad), np.inf, dtype=np.float32)
    out[where] = np.cos(angle_rad[where]) ** 2
    return out


def _dense_tests(
    scene: _Scene, C: np.ndarray, R: np.ndarray, sub: np.ndarray
) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """The cheap tests of cameras (C (c, 3), R (c, 3, 3)) against triangles `sub` (m,), dense
    (c, m) in float32 from BLAS products: (c, m) bool, the pair passes, and the (c, m) arrays
    along-normal distance, squared distance, camera x, y, z."""
    camera = scene.camera
    T32, N32 = np.take(scene.T32, sub, axis=1), np.take(scene.N32, sub, axis=1)
    C32 = C.astype(np.float32)
    cos_max = np.cos(scene.max_angle_rad)
    along = C32 @ N32
    along -= scene.tn32[sub][None, :]
    two_ct = C32 @ T32
    two_ct *= 2.0
    dist2 = np.einsum("ij,ij->i", C32, C32)[:, None] + scene.cc32[sub][None, :]
    dist2 -= two_ct
    del two_ct
    ok = along > 0
    sq = along * along
    ok &= sq >= (cos_max * cos_max) * dist2  # float64 right side, as numpy promotes it
    del sq
    x, y, z = (_camera_coord(R[:, :, j].astype(np.float32), C32, T32) for j in range(3))
    fx, fy, cx, cy = camera.fx_px, camera.fy_px, camera.cx_px, camera.cy_px
    half_w, half_h = 0.5 * camera.width_px, 0.5 * camera.height_px
    ok &= z > 0
    ok &= z <= scene.max_depth_m
    # |f coord + (c0 - half) z| < half z, in two scratch arrays reused for x and y; the term
    # (c0 - half) z only where the principal point is off the image centre (adding 0 changes
    # no |value|).
    lhs, bound, inside = np.empty_like(z), np.empty_like(z), np.empty(z.shape, dtype=bool)
    for coord, f, c0, half in ((x, fx, cx, half_w), (y, fy, cy, half_h)):
        np.multiply(f, coord, out=lhs)
        if c0 != half:
            lhs += (c0 - half) * z
        np.abs(lhs, out=lhs)
        np.multiply(half, z, out=bound)
        ok &= np.less(lhs, bound, out=inside)
    return ok, (along, dist2, x, y, z)


def _camera_coord(Rj: np.ndarray, C32: np.ndarray, T32: np.ndarray) -> np.ndarray:
    """(c, m) float32 camera coordinate j of the points T32 (3, m): Rj (c, 3) column j of
    `R_world_from_cam`, C32 (c, 3) the centres; the offset subtracted in place."""
    out = Rj @ T32
    out -= np.einsum("ij,ij->i", Rj, C32)[:, None]
    return out


def _tested_pairs(
    scene: _Scene, C: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    """The triangles `sub` (m,) of the live blocks of cameras (C (c, 3), R (c, 3, 3)), ascending,
    and `_dense_tests` of them: (c, m) bool, the pair passes the cheap tests, and the (c, m)
    float32 arrays along-normal distance, squared distance, camera x, y, z."""
    blocks = scene.blocks
    live = np.flatnonzero(
        blocks.candidates(C, R, scene.camera, scene.max_angle_rad, scene.max_depth_m)
    )
    if len(live) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((len(C), 0), dtype=bool), ()
    sub = np.sort(blocks.order[_ranges(blocks.ptr, live)])
    ok, dense = _dense_tests(scene, C, R, sub)
    return sub, ok, dense


CULL_GROUP = 32
"""Cameras tested together, with one block culling and one batch of ray casts
(`_chunk_pairs`); a chunk of at most this many cameras is never concatenated from groups."""


def _chunk_pairs(scene: _Scene, C: np.ndarray, R: np.ndarray, group: int = CULL_GROUP) -> Pairs:
    """The visible pairs of one camera chunk (C (c, 3), R (c, 3, 3); `cam` local to the chunk,
    sorted by camera then triangle), with the segments tested and rays cast. The tests run on
    groups of `group` cameras, each with its own block culling (fewer triangles per camera
    than one culling for the whole chunk) and its own ray casts; a chunk of one group is
    returned as is (no concatenation)."""
    parts = [
        _group_pairs(scene, C[g : g + group], R[g : g + group]) for g in range(0, len(C), group)
    ]
    if len(parts) == 1:
        return parts[0]
    cam = np.concatenate(
        [p.cam + np.int32(g) for p, g in zip(parts, range(0, len(C), group), strict=True)]
    )
    tri, cos, u, v, depth = (
        np.concatenate([getattr(p, f) for p in parts])
        for f in ("tri", "cos_angle", "u_px", "v_px", "depth_m")
    )
    tested, cast = sum(p.n_tested for p in parts), sum(p.n_cast for p in parts)
    return Pairs(cam, tri, cos, u, v, depth, n_tested=tested, n_cast=cast)


def _group_pairs(scene: _Scene, C: np.ndarray, R: np.ndarray) -> Pairs:
    """`_chunk_pairs` of one group of cameras: the cheap tests, the rays of the pairs that pass
    them, and the fields of the visible pairs, gathered from the dense arrays once the rays
    have removed the occluded pairs."""
    camera = scene.camera
    sub, ok, dense = _tested_pairs(scene, C, R)
    n_tested = int(np.count_nonzero(ok))
    if n_tested == 0:
        return _empty_pairs()
    n_cast = _occlude(scene, C, sub, ok, dense[0], dense[1])
    # The visible pairs, camera-major: indices into the dense (c, m) arrays, found once the rays
    # have cleared the occluded ones (no per-pair compaction of the tested pairs).
    flat = np.flatnonzero(ok)
    ci = flat // len(sub)
    ti = np.take(sub, flat - ci * len(sub))
    along, dist2, x, y, zz = (np.take(a, flat) for a in dense)  # flat indices: 1-D gathers
    del dense
    # The fields in place in the gathered (float32) arrays: along / sqrt(max(dist2, 1e-12))
    # clipped to [-1, 1], f x / z + c0, f y / z + c0, z (no temporaries).
    np.sqrt(np.maximum(dist2, 1e-12, out=dist2), out=dist2)
    cos = np.clip(np.divide(along, dist2, out=along), -1.0, 1.0, out=along)
    for coord, f, c0 in ((x, camera.fx_px, camera.cx_px), (y, camera.fy_px, camera.cy_px)):
        coord *= f
        coord /= zz
        coord += c0
    return Pairs(
        cam=ci.astype(np.int32),
        tri=ti.astype(np.int32),
        cos_angle=cos,
        u_px=x,
        v_px=y,
        depth_m=zz,
        n_tested=n_tested,
        n_cast=n_cast,
    )


def _occlude(
    scene: _Scene,
    C: np.ndarray,
    sub: np.ndarray,
    ok: np.ndarray,
    along: np.ndarray,
    dist2: np.ndarray,
) -> int:
    """Clear `ok` (c, m) (the pairs of cameras C (c, 3) and triangles `sub` (m,) that passed the
    cheap tests, with their (c, m) float32 along-normal and squared distances) where the segment
    from the lifted triangle centre to the camera is occluded, and return the number of rays
    cast: none for the triangles with free cones, nor for the cameras within the free angle of
    the others (`cones.free_angles`)."""
    cast = ok if scene.free is None else ok & ~np.take(scene.free, sub)[None, :]
    if scene.free_cos2 is not None:
        # within the free angle: along >= cos(free angle) dist (along > 0 for every tested
        # pair); a NaN product (inf * 0) casts the ray. Dense (c, m), contiguous: cheaper than
        # gathering the tested pairs' values (the same float32 products)
        within = np.greater_equal(along * along, np.take(scene.free_cos2, sub)[None, :] * dist2)
        cast = np.logical_and(cast, ~within, out=None if cast is ok else cast)
    flat = np.flatnonzero(cast)
    ci = flat // len(sub)
    ti = np.take(sub, flat - ci * len(sub))
    if scene.near_m is not None:
        flat, ci, ti = _beyond_near_cones(scene, C, flat, ci, ti, along, dist2)
    # Rays from the lifted triangle centres to the cameras (camera-major).
    d = np.take(C, ci, axis=0)  # np.take: ~3x faster than fancy indexing of rows
    d -= np.take(scene.ray_start, ti, axis=0)
    norm = np.einsum("ij,ij->i", d, d)
    np.sqrt(norm, out=norm)
    # Unit directions: divided in float64, written as float32 in the same pass.
    unit = np.empty(d.shape, dtype=np.float32)
    np.divide(d, (norm if norm.all() else np.where(norm > 0, norm, 1.0))[:, None], out=unit)
    seg_clear = scene.caster.segments_clear32(
        np.take(scene.ray_start32, ti, axis=0), unit, norm.astype(np.float32)
    )
    np.put(ok, flat[~seg_clear], False)  # flat indices, in place whatever the layout
    return len(flat)


def _beyond_near_cones(
    scene: _Scene,
    C: np.ndarray,
    flat: np.ndarray,
    ci: np.ndarray,
    ti: np.ndarray,
    along: np.ndarray,
    dist2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs (flat indices into the (c, m) float32 along-normal and squared distances
    `along`, `dist2`; cameras `ci` of C (c, 3), triangles `ti`) whose segment is not within its
    triangle's near cone (`cones.FreeCones`): within it, every point of the segment is within
    its length + RAY_EPS_M of the centre (the ball holds both ends), nearer than the faces
    that could narrow the cone (`cones.outside_near_cones`)."""
    return outside_near_cones(
        flat,
        ci,
        ti,
        np.ascontiguousarray(C, dtype=float),
        scene.ray_start,
        scene.near_m,
        scene.near_cos2,
        along.reshape(-1),
        dist2.reshape(-1),
        RAY_EPS_M,
    )


def _ranges(ptr: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Concatenated ptr[i]:ptr[i + 1] for every i in `ids`."""
    starts, counts = ptr[ids], ptr[ids + 1] - ptr[ids]
    offsets = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    return offsets + np.arange(int(counts.sum()))


def _empty_pairs() -> Pairs:
    i, f = np.zeros(0, dtype=np.int32), np.zeros(0, dtype=np.float32)
    return Pairs(i, i, f, f, f, f)


def max_reach_m(camera: Camera, max_gsd_m: float) -> float:
    """The longest segment from a surface point to a camera that sees it at up to `max_gsd_m`
    (depth fx * max_gsd_m at the image corner), m."""
    half_diag = np.hypot(camera.width_px, camera.height_px) / (2 * min(camera.fx_px, camera.fy_px))
    return float(max_gsd_m * camera.fx_px * np.hypot(1.0, half_diag))


def default_workers() -> int:
    """Threads for visibility: the CPUs this process may run on (Embree releases the GIL)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def iter_visible_pairs(
    caster: RayCaster,
    centres: np.ndarray,
    normals: np.ndarray,
    positions: np.ndarray,
    R_world_from_cam: np.ndarray,
    camera: Camera,
    max_angle_rad: float,
    max_gsd_m: float,
    chunk: int = 128,
    block_m: float = 3.0,
    workers: int | None = None,
    free: FreeCones | None = None,
) -> Iterator[tuple[int, Pairs]]:
    """The pairs of `visible_pairs`, camera chunk by camera chunk, in camera order: yields
    (first camera of the chunk, its pairs with `cam` counted from that camera), the segments
    tested in `Pairs.n_tested` and the rays cast for them in `Pairs.n_cast`. Chunks run on `workers` threads (default: all CPUs), at most
    two chunks per thread ahead of the consumer, so memory stays bounded by what the consumer
    keeps. `free`: the free viewing cones of the triangles
    (`cones.free_angles` at `max_angle_rad` and `max_reach_m`): segments to the cameras within
    them are clear without a ray cast, the same answer (`Pairs.n_cast` counts the rays cast)."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    Rs = np.asarray(R_world_from_cam, dtype=float).reshape(-1, 3, 3)
    centres = np.asarray(centres, dtype=float)
    normals = np.asarray(normals, dtype=float)
    scene = _Scene.build(
        caster,
        centres,
        normals,
        camera,
        max_angle_rad,
        max_gsd_m * camera.fx_px,
        block_m,
        free,
    )
    starts = list(range(0, len(positions), chunk))

    def run(start: int) -> tuple[int, Pairs]:
        return start, _chunk_pairs(
            scene, positions[start : start + chunk], Rs[start : start + chunk]
        )

    n_workers = workers or default_workers()
    # One BLAS thread: the (chunk x 3) @ (3 x triangles) products are memory-bound, and
    # OpenBLAS's own threads made them 10-30x slower on a loaded machine (bench_planner.md).
    with threadpool_limits(1, user_api="blas"):
        if n_workers == 1:
            yield from map(run, starts)
            return
        with ThreadPoolExecutor(n_workers) as pool:
            window: deque[Future[tuple[int, Pairs]]] = deque()
            for start in starts:
                window.append(pool.submit(run, start))
                if len(window) > 2 * n_workers:
                    yield window.popleft().result()
            while window:
                yield window.popleft().result()


def visible_pairs(
    caster: RayCaster,
    centres: np.ndarray,
    normals: np.ndarray,
    positions: np.ndarray,
    R_world_from_cam: np.ndarray,
    camera: Camera,
    max_angle_rad: float,
    max_gsd_m: float,
    chunk: int = 128,
    progress: Callable[[int], None] | None = None,
    block_m: float = 3.0,
    max_pairs: int | None = None,
    workers: int | None = None,
    free: FreeCones | None = None,
) -> Pairs:
    """All (camera, triangle) pairs where camera k sees centre t: it projects inside the
    image, lies in front of the camera, the angle between the triangle normal and the ray to the
    camera is <= `max_angle_rad`, the GSD (depth / fx) is <= `max_gsd_m`, and the segment is
    unoccluded by the mesh of `caster`. Pairs come out sorted by camera, then triangle.

    Cameras are processed in chunks; for each chunk, blocks of triangles (`Blocks`, `block_m`
    across) that no camera of the chunk can see are culled conservatively, the remaining
    (camera x triangle) block is tested densely with BLAS products, and the survivors are ray
    cast. Spatially coherent camera order (nearby cameras in one chunk) makes culling effective,
    so the cost grows about linearly with the scene. More than `max_pairs` visible pairs raise
    `PlanningError` (the memory guard), before the machine runs out of memory. The planner
    itself streams the chunks (`iter_visible_pairs`) into the compact histograms instead.

    centres, normals: (n, 3) triangle centres and unit outward normals (local).
    positions: (k, 3); R_world_from_cam: (k, 3, 3).
    """
    n_cams = len(np.asarray(positions).reshape(-1, 3))
    parts: list[Pairs] = []
    starts: list[int] = []
    n_pairs = 0
    for start, p in iter_visible_pairs(
        caster,
        centres,
        normals,
        positions,
        R_world_from_cam,
        camera,
        max_angle_rad,
        max_gsd_m,
        chunk,
        block_m,
        workers,
        free,
    ):
        n_pairs += len(p)
        if max_pairs is not None and n_pairs > max_pairs:
            raise PlanningError(
                f"more than {max_pairs:,} camera-triangle pairs after {min(start + chunk, n_cams)}"
                f" of {n_cams} cameras: too large for this machine's memory; "
                "raise --r (coarser subdivision) or --gsd"
            )
        parts.append(p)
        starts.append(start)
        if progress:
            progress(min(chunk, n_cams - start))
    return Pairs.concat(parts, starts) if parts else _empty_pairs()
