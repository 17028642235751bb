"""The planning pipeline: mesh file -> viewpoints.json (+ the mission files of the path builder).

Stages (timed, with progress on a terminal): load and validate the mesh, subdivide it to edge
length r * s, place candidates, compute visibility, build the angle histograms, select views,
then (departures, README) pitch views for near ground and join the predicted match graph.
The result is written to DIR/viewpoints.json together with DIR/mesh.ply, the validated mesh in
the local frame (what every later stage checks collisions against).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import resource
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import trimesh

from pnd_fly.errors import InputError, PlanningError
from pnd_fly.planner import (
    budget,
    clustering,
    cones,
    ground,
    jobs,
    matchgraph,
    selection,
    visibility,
)
from pnd_fly.planner import candidates as cand
from pnd_fly.planner import mesh as meshmod
from pnd_fly.planner.camera import Camera
from pnd_fly.planner.orbit import plan_orbit_layout, rim_height_m, uses_rim
from pnd_fly.planner.raycast import RayCaster
from pnd_fly.planner.tracks import POOL_OVERLAP, fill_network
from pnd_fly.planner.viewpoints import Viewpoint, viewpoints_from_poses

log = logging.getLogger(__name__)

METHODS = ("hoppe2012", "orbit")


@dataclass(frozen=True)
class PlanParams:
    """Planner parameters (paper defaults). Lengths in m, angles in degrees (file/CLI edge)."""

    gsd_m: float = 0.008
    r: float = 50.0  # subdivision factor: max edge length l = r * gsd
    margin_m: float = 3.0
    min_height_m: float = 2.0
    ground_z_m: float | None = None  # None: the mesh's lowest point
    max_angle_deg: float = 40.0
    bin_deg: float = 10.0
    overlap_angle_deg: float = 60.0
    overlap: float = 0.3
    overlap_grid: tuple[int, int] = (16, 12)
    min_shared: int = 20
    gsd_max_factor: float = 1.5
    target: float = 0.95
    mc_trials: int = 20
    sigma_px: float = 1.0
    seed: int = 0
    scale: float = 1.0
    orbit_overlap: float = 0.7
    normal_smoothing_m: float = 1.0  # candidates follow normals smoothed over this radius
    # thin candidates closer than this fraction of d (0: keep all). 0.25 d (a sixth of the image
    # footprint) plans 5-11x fewer pairs at 0.2-0.7 points less predicted coverage (README)
    candidate_spacing: float = 0.05
    new_blocks: bool = True  # start a new image block when the overlap chain cannot go on
    independent_jobs: bool = True  # plan parts > 2x the viewing distance apart as separate jobs
    # matchable views (departure, README): a triangle also needs this many selected cameras
    # within 30 deg of its normal; 0: the paper's conditions alone
    min_views: int = 3
    # Quality options (README, "measured, not on by default"): off = the paper's rules.
    match_angle_deg: float | None = None  # matchability: prefer neighbours within this angle
    oblique_deg: tuple[float, ...] = ()  # tilts tried where fronto-parallel fails, e.g. (15, 30)
    max_pitch_deg: float = 90.0  # candidates may not look up more than this (0: never up)
    count_all: bool = False  # every triangle some candidate sees counts toward the target
    min_gain: float = 0.0  # stop when the last 5 views added less than this share
    views: int | None = None  # orbit: the image count; hoppe2012: at most this many images
    # seeded selection (departure, README): each building's orbit at this front overlap is
    # selected first, the paper's greedy selection adds what it leaves unreconstructed (SfM:
    # points triangulated from wider angles, house 98.6 -> 99.4 % < 5 cm); None: the paper's rule
    skeleton_overlap: float | None = 0.1
    # near ground (departure, README): a selected view whose image's top edge would meet the
    # ground farther than this (m, horizontal) is pitched down until it meets it there (the far
    # ground, seen from few directions, is the least accurate part of the model); only on a
    # building no taller than it is wide (`ground.is_tall`); None: the candidates' pitch
    far_ground_m: float | None = 25.0
    # near roof (departure, README): on a taller building, a selected view looking down at it
    # with the ground more than twice as far is moved along its axis to this fraction of its
    # distance to the surface (`ground.near_roof`); None: where it was placed
    near_roof: float | None = 0.5
    # joined network (departure, README): where the predicted match graph of the selected views
    # (`planner.matchgraph`) has several parts, add the fewest orbit views that join them
    join_parts: bool = True
    # track fill (departure, README): up to this many views of a dense orbit where the selected
    # views' predicted feature tracks are short (`planner.tracks`); with `views`, within it
    fill_views: int = 0
    # roof rim (quality option, README): on a building taller than it is wide, the orbits' top
    # ring and roof grid (skeleton, joining and fill views) give way to its roof rim
    # (`orbit.rim_layout`)
    roof_rim: bool = False

    def orbit(self, overlap: float) -> tuple[float, float, float, float, bool]:
        """(gsd, margin, min height, front overlap, rim) of the building's orbit at `overlap`."""
        return (self.gsd_m, self.margin_m, self.min_height_m, overlap, self.roof_rim)

    def validate(self) -> None:
        checks = [
            (self.gsd_m > 0, "gsd must be > 0"),
            (self.r > 0, "r must be > 0"),
            (self.margin_m >= 0, "margin must be >= 0"),
            (0 < self.max_angle_deg < 90, "max angle must be in (0, 90) deg"),
            (
                0 < self.bin_deg <= self.max_angle_deg,
                "bin width must be in (0, max angle]",
            ),
            (
                self.overlap_angle_deg >= self.max_angle_deg,
                "overlap angle must be >= max angle",
            ),
            (0 <= self.overlap <= 1, "overlap must be in [0, 1]"),
            (0 < self.target <= 1, "target must be in (0, 1]"),
            (self.gsd_max_factor >= 1, "gsd max factor must be >= 1"),
            (self.mc_trials >= 1, "mc trials must be >= 1"),
            (self.scale > 0, "scale must be > 0"),
            (self.views is None or self.views >= 2, "views must be >= 2"),
            (0 <= self.min_gain < 1, "min gain must be in [0, 1)"),
            (self.min_views >= 0, "min views must be >= 0"),
            (
                self.skeleton_overlap is None or 0 <= self.skeleton_overlap < 1,
                "skeleton overlap must be in [0, 1)",
            ),
            (
                self.match_angle_deg is None or 0 < self.match_angle_deg < 180,
                "match angle must be in (0, 180) deg",
            ),
            (self.far_ground_m is None or self.far_ground_m > 0, "far ground must be > 0 m"),
            (self.near_roof is None or 0 < self.near_roof <= 1, "near roof must be in (0, 1]"),
            (self.fill_views >= 0, "fill views must be >= 0"),
            (
                self.views is None or self.fill_views < self.views,
                "fill views must be fewer than views",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(message)


class StageTimer:
    """Wall-clock and CPU seconds (all threads of this process) per named stage, and the
    process's peak RSS (MiB) at each stage's end. A stage entered twice adds up."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self.cpu_seconds: dict[str, float] = {}
        self.peak_rss_mib: dict[str, float] = {}

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            dt, dc = time.perf_counter() - t0, time.process_time() - c0
            self.seconds[name] = round(self.seconds.get(name, 0.0) + dt, 3)
            self.cpu_seconds[name] = round(self.cpu_seconds.get(name, 0.0) + dc, 3)
            self.peak_rss_mib[name] = round(
                resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            )


Progress = Callable[[str, float, float], None]  # (stage, done, total)


def plan_size_check(params: PlanParams) -> Callable[[np.ndarray], None]:
    """The check `mesh.load_mesh(..., size_check=)` runs before the costly repairs: refuses a
    mesh whose subdivided triangles or smoothing neighbours would not fit (PlanningError)."""
    return functools.partial(
        budget.check_mesh_size,
        max_edge_m=params.r * params.gsd_m,
        r=params.r,
        smoothing_m=params.normal_smoothing_m,
        limit_bytes=budget.memory_limit_bytes(),
    )


VIS_CHUNK = visibility.CULL_GROUP
"""Cameras per visibility chunk: one culling group, so a chunk's pairs are never concatenated
from groups."""

# caster, triangle centres, normals, camera, max angle (rad), max GSD (m), free viewing cones
VisArgs = tuple[RayCaster, np.ndarray, np.ndarray, Camera, float, float, cones.FreeCones | None]


def _estimate_pairs(vis_args: VisArgs, positions: np.ndarray, R: np.ndarray) -> int:
    """Visible pairs of all candidates, from the exact visibility of an even sample of them."""
    idx = budget.sample_cameras(len(positions))
    caster, centres, normals, camera, max_angle, max_gsd, free = vis_args
    n = sum(
        len(p)
        for _, p in visibility.iter_visible_pairs(
            caster,
            centres,
            normals,
            positions[idx],
            R[idx],
            camera,
            max_angle,
            max_gsd,
            chunk=16,
            free=free,
        )
    )
    return int(n * len(positions) / max(len(idx), 1))


def _stream_visibility(
    vis_args: VisArgs,
    c: cand.Candidates,
    params: PlanParams,
    limit: int | None,
    progress: Progress | None,
) -> clustering.ReducedPairs:
    """Visibility of all candidates, streamed chunk by chunk into the compact histogram form."""
    caster, centres, normals, camera, max_angle, max_gsd, free = vis_args
    total = len(c)

    def vis_progress(start: int, n_pairs: int) -> None:
        if progress:
            progress("visibility", min(start + VIS_CHUNK, total), total)

    chunks = visibility.iter_visible_pairs(
        caster,
        centres,
        normals,
        c.positions,
        c.R_world_from_cam,
        camera,
        max_angle,
        max_gsd,
        chunk=VIS_CHUNK,
        free=free,
    )
    return clustering.reduce_chunks(
        chunks,
        len(centres),
        total,
        camera,
        np.radians(params.bin_deg),
        np.radians(params.max_angle_deg),
        grid=params.overlap_grid,
        max_pairs=None if limit is None else limit // budget.BYTES_PER_PAIR,
        on_chunk=vis_progress,
    )


def plan_viewpoints(
    mesh: trimesh.Trimesh,
    camera: Camera,
    params: PlanParams,
    method: str = "hoppe2012",
    progress: Progress | None = None,
    timer: StageTimer | None = None,
    executor: Executor | None = None,
) -> tuple[list[Viewpoint], dict[str, Any]]:
    """Viewpoints for a validated mesh (local frame) and the summary of the run.

    With `params.independent_jobs`, parts of the mesh farther apart than twice the viewing
    distance are planned as independent jobs (`planner.jobs`) on `executor` (default: a process
    pool over the CPUs; a Dask client's `get_executor()` for a cluster)."""
    params.validate()
    timer = timer or StageTimer()
    ground_z = float(mesh.vertices[:, 2].min()) if params.ground_z_m is None else params.ground_z_m
    if method == "orbit":
        with timer.stage("orbit"):
            layout = plan_orbit_layout(
                mesh,
                camera,
                params.gsd_m,
                params.margin_m,
                params.min_height_m,
                params.orbit_overlap,
                views=params.views,
            )
        vps = viewpoints_from_poses(layout.positions_local_m, layout.R_world_from_cam, 0)
        summary = {"method": "orbit", "selected": len(vps), "orbit": layout.summary()}
        return vps, {**summary, "stage_seconds": timer.seconds}
    if method != "hoppe2012":
        raise InputError(f"unknown method {method!r} (have {', '.join(METHODS)})")
    params = dataclasses.replace(params, ground_z_m=ground_z)
    limit = budget.memory_limit_bytes()
    with timer.stage("estimate"):
        plan_size_check(params)(mesh.area_faces)
    if params.independent_jobs:
        sep = jobs.separation_m(camera, params.gsd_m, params.gsd_max_factor)
        groups = jobs.independent_groups(mesh, sep)
        if len(groups) > 1:
            log.info("%d independent groups (more than %.0f m apart)", len(groups), sep)
            workers = min(len(groups), visibility.default_workers())
            job_limit = None if limit is None else limit // workers
            plan_one = functools.partial(_plan_group, camera=camera, params=params, limit=job_limit)
            with timer.stage("jobs"):
                if executor is not None:
                    return jobs.plan_groups(mesh, groups, plan_one, executor)
                if workers == 1:
                    return jobs.plan_groups(mesh, groups, plan_one)
                with ProcessPoolExecutor(workers) as pool:
                    return jobs.plan_groups(mesh, groups, plan_one, pool)
    return _plan_hoppe(mesh, camera, params, limit, progress, timer)


def _check_smoothing(
    centres: np.ndarray, params: PlanParams, limit: int | None, timer: StageTimer
) -> None:
    """Refuse a subdivided mesh whose normal smoothing (neighbour pairs of the (n, 3) triangle
    centres) would not fit; counted only when the bound (all pairs) might not fit."""
    n = len(centres)
    if budget.fits(n * (n - 1) // 2 * budget.BYTES_PER_NEIGHBOUR, limit):
        return
    with timer.stage("estimate"):
        n_nb = budget.estimate_neighbours(centres, params.normal_smoothing_m)
        need = budget.Need(
            "neighbour pairs for the normal smoothing", n_nb, n_nb * budget.BYTES_PER_NEIGHBOUR
        )
        budget.check(
            need, params.r, limit, "simplify the mesh (fewer, larger faces) or use a coarser --r"
        )


def _check_pairs(
    vis_args: VisArgs,
    c: cand.Candidates,
    params: PlanParams,
    distance_m: float,
    limit: int | None,
    timer: StageTimer,
) -> budget.Fit:
    """Candidates whose visible pairs fit (`budget.fit_candidates`: thinned at a coarser
    spacing when those asked for would not fit, refused when none does), with the estimate
    (None when the bound, every candidate sees every triangle, fits and nothing was estimated)."""
    if budget.fits(len(c) * len(vis_args[1]) * budget.BYTES_PER_PAIR, limit):
        return budget.Fit(c, None, params.candidate_spacing, False)
    with timer.stage("estimate"):
        return budget.fit_candidates(
            c,
            lambda k: _estimate_pairs(vis_args, k.positions, k.R_world_from_cam),
            params.candidate_spacing,
            distance_m,
            params.r,
            limit,
        )


def _plan_group(
    mesh: trimesh.Trimesh, camera: Camera, params: PlanParams, limit: int | None
) -> tuple[list[Viewpoint], dict[str, Any]]:
    """One independent job (module level, so that process pools and Dask can pickle it)."""
    return _plan_hoppe(mesh, camera, params, limit, None, StageTimer())


def _plan_hoppe(
    mesh: trimesh.Trimesh,
    camera: Camera,
    params: PlanParams,
    limit: int | None,
    progress: Progress | None,
    timer: StageTimer,
) -> tuple[list[Viewpoint], dict[str, Any]]:
    """The paper's method on one mesh (params.ground_z_m set)."""
    ground_z = float(params.ground_z_m)  # type: ignore[arg-type]
    l_max = params.r * params.gsd_m
    d = camera.distance_for_gsd(params.gsd_m)
    with timer.stage("subdivide"):
        sub, source = meshmod.subdivide(mesh, l_max)
        buildings = jobs.independent_groups(mesh, d)  # closer than the viewing distance: one
    n_tris = len(sub.faces)
    _check_smoothing(sub.triangles_center, params, limit, timer)
    caster = RayCaster(mesh)
    with timer.stage("candidates"):
        c = cand.place_candidates(
            caster,
            sub,
            camera,
            d,
            params.margin_m,
            ground_z,
            params.min_height_m,
            params.gsd_max_factor,
            smoothing_m=params.normal_smoothing_m,
            spacing_m=params.candidate_spacing * d,
            oblique_deg=params.oblique_deg,
            max_pitch_deg=params.max_pitch_deg,
        )
    if len(c) == 0:
        raise PlanningError(
            f"no feasible candidate: every position at up to {params.gsd_max_factor * d:.1f} m is "
            f"inside the {params.margin_m:g} m margin, occluded or below {params.min_height_m:g} m "
            "(lower --margin or raise --gsd)"
        )
    max_angle, max_gsd = np.radians(params.overlap_angle_deg), params.gsd_max_factor * params.gsd_m
    with timer.stage("cones"):
        free = cones.free_angles(
            sub.triangles_center,
            sub.face_normals,
            source,
            mesh.vertices,
            mesh.faces,
            max_angle,
            visibility.max_reach_m(camera, max_gsd),
            visibility.RAY_EPS_M,
        )
    vis_args = (caster, sub.triangles_center, sub.face_normals, camera, max_angle, max_gsd, free)
    fit = _check_pairs(vis_args, c, params, d, limit, timer)
    c, est_pairs = fit.candidates, fit.pairs_estimated
    c, n_fixed = _with_skeleton(c, mesh, sub, camera, params, timer, buildings)
    with timer.stage("visibility"):
        reduced = _stream_visibility(vis_args, c, params, limit, progress)
    with timer.stage("clustering"):
        n_pairs, n_rays, n_cast = len(reduced), reduced.n_rays, reduced.n_cast
        h = clustering.Histograms.from_reduced(reduced, sub.triangles_center, c.positions)
        del reduced
    with timer.stage("selection"):
        group = jobs.face_labels(buildings, len(mesh.faces))[source]
        sel = _select(h, c, camera, params, n_fixed, progress, group)
    vps, finish = _finish(
        mesh, caster, camera, params, c, sel.selected, h.cam_hist_count, timer, buildings
    )
    counts = {
        "faces_in": len(mesh.faces),
        "max_edge_m": l_max,
        "distance_m": d,
        "triangles": n_tris,
        "candidates": c.n_total,
        "feasible": c.n_feasible,
        "candidates_kept": len(c),
        "moved": c.n_moved,
        "dropped": c.dropped,
        "oblique_candidates": c.n_oblique,
        "skeleton_views": n_fixed,
        "visibility_pairs": n_pairs,
        "visibility_pairs_estimated": est_pairs,
        "candidate_spacing_used": fit.spacing,  # coarser than asked when the pairs would not fit
        "coarsened_to_fit": fit.coarsened,
        # segments tested for occlusion (candidates' placement rays included) and rays cast
        # for them (none where the triangle's viewing cone is free)
        "segments_tested": n_rays + c.n_total,
        "rays_cast": n_cast + c.n_total,
    }
    summary = {"method": "hoppe2012", **counts, **selection.summary(sel, n_tris), **finish}
    summary["stage_seconds"] = timer.seconds
    return vps, summary


def _with_skeleton(
    c: cand.Candidates,
    mesh: trimesh.Trimesh,
    sub: trimesh.Trimesh,
    camera: Camera,
    params: PlanParams,
    timer: StageTimer,
    buildings: list[np.ndarray],
) -> tuple[cand.Candidates, int]:
    """The candidates followed by the seeded selection's skeleton (the orbit at
    `params.skeleton_overlap` of each building, `buildings` (face indices of `mesh`), clear of
    the others' margin; after any thinning to fit, so it is never thinned), and its size; with
    the roof rim on a tall building, less the roof views it replaces."""
    if uses_rim(mesh, params.roof_rim):  # the rim sees the roof
        c = ground.without_roof_views(c, rim_height_m(mesh, params.margin_m))
    if params.skeleton_overlap is None:
        return c, 0
    with timer.stage("candidates"):
        orbit = params.orbit(params.skeleton_overlap)
        pos, R = matchgraph.orbit_pools(mesh, camera, orbit, buildings)
    return cand.with_fixed(c, pos, R, sub), len(pos)


def _select(
    h: clustering.Histograms,
    c: cand.Candidates,
    camera: Camera,
    params: PlanParams,
    n_fixed: int,
    progress: Progress | None,
    group: np.ndarray,
) -> selection.Selection:
    """Algorithm 1 with the plan's parameters; the last `n_fixed` candidates are the skeleton;
    `group` (n_tris,): the building of each triangle (each reaches the target on its own)."""
    return selection.select_views(
        h,
        c.R_world_from_cam,
        camera,
        target=params.target,
        overlap_threshold=params.overlap,
        min_shared=params.min_shared,
        mc_trials=params.mc_trials,
        sigma_px=params.sigma_px,
        seed=params.seed,
        new_blocks=params.new_blocks,
        max_views=params.views,
        match_angle_deg=params.match_angle_deg,
        count_all=params.count_all,
        min_gain=params.min_gain,
        min_views=params.min_views,
        close_bins=max(1, round(selection.CLOSE_ANGLE_DEG / params.bin_deg)),
        preselected=np.arange(len(c) - n_fixed, len(c)),
        group=group,
        progress=(lambda n, f: progress("selection", f, params.target)) if progress else None,
    )


def _finish(
    mesh: trimesh.Trimesh,
    caster: RayCaster,
    camera: Camera,
    params: PlanParams,
    c: cand.Candidates,
    k: np.ndarray,
    support0: np.ndarray,
    timer: StageTimer,
    buildings: list[np.ndarray],
) -> tuple[list[Viewpoint], dict[str, int]]:
    """The selected candidates `k` as viewpoints, pitched for near ground, then the orbit views
    that join their predicted match graph (`matchgraph.join`, with `params.join_parts`); with a
    view cap (`params.views`) the greedy choice's last views make room for the track fill's
    (`params.fill_views`) and for them (none when they alone would fill it). Returns the
    viewpoints and their summary figures."""
    ground_z = float(params.ground_z_m)  # type: ignore[arg-type]
    pitch_before, pos_before = c.pitch_rad[k], c.positions[k]
    if not ground.is_tall(mesh, ground_z):
        if params.far_ground_m is not None:
            c = ground.near_ground(c, k, camera, ground_z, params.far_ground_m)
    elif params.near_roof is not None and not uses_rim(mesh, params.roof_rim):  # rim stays
        c = ground.near_roof(
            c, k, mesh, camera, caster, ground_z, params.margin_m, params.near_roof
        )
    n_turned = int(np.count_nonzero(c.pitch_rad[k] != pitch_before))
    n_closer = int(np.count_nonzero(np.any(c.positions[k] != pos_before, axis=1)))
    k_all = k
    if params.views is not None:  # room for the track fill
        k = k[: params.views - params.fill_views]
    filled, fill_summary = (np.zeros((0, 3)), np.zeros((0, 3, 3))), {}
    if params.fill_views:
        with timer.stage("track fill"):
            orbit = params.orbit(POOL_OVERLAP)
            views = (c.positions[k], c.R_world_from_cam[k])
            filled, fill_summary = fill_network(
                mesh, caster, camera, views, orbit, buildings, params.fill_views
            )
    n_fill = len(filled[0])
    joined = matchgraph.Joined.none(0, 0)  # not predicted
    if params.join_parts:
        with timer.stage("match graph"):
            joined = matchgraph.join(
                mesh, caster, camera, np.concatenate([c.positions[k], filled[0]]),
                np.concatenate([c.R_world_from_cam[k], filled[1]]), ground_z,
                params.orbit(params.orbit_overlap),
                buildings,
            )  # fmt: skip
    n_join = len(joined.positions_local_m)
    if params.views is not None and n_fill + n_join >= params.views:
        joined, n_join = matchgraph.Joined.none(joined.parts_before, joined.registered_before), 0
    if params.views is not None:  # the selection's next views where the fill added fewer
        k = k_all[: params.views - n_fill - n_join]
    vps = _viewpoints(c, k, support0)
    vps += viewpoints_from_poses(*filled, len(vps))
    vps += viewpoints_from_poses(joined.positions_local_m, joined.R_world_from_cam, len(vps))
    return vps, {
        **fill_summary,
        "pitched_down_for_near_ground": n_turned,
        "moved_closer_for_near_roof": n_closer,
        "match_graph_parts": joined.parts_before,
        "joining_views": n_join,
        "match_graph_parts_joined": joined.parts_after,
        "predicted_registered_unjoined": joined.registered_before,
        "predicted_registered": joined.registered_after,
        "selected": len(vps),
    }


def _viewpoints(c: cand.Candidates, k: np.ndarray, support0: np.ndarray) -> list[Viewpoint]:
    """The selected candidates `k` as viewpoints (ids in selection order)."""
    return [
        Viewpoint(
            id=i,
            position_local_m=tuple(float(x) for x in c.positions[j]),
            R_world_from_cam=tuple(tuple(float(x) for x in row) for row in c.R_world_from_cam[j]),
            yaw_deg=float(np.degrees(c.yaw_rad[j])),
            gimbal_pitch_deg=float(np.degrees(c.pitch_rad[j])),
            triangle=int(c.triangle[j]),
            support=int(support0[j]),
            distance_m=round(float(c.distance_m[j]), 4),
        )
        for i, j in enumerate(k)
    ]
