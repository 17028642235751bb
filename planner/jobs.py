"""Independent planning jobs: buildings far enough apart are planned apart, possibly in parallel.

Two parts of a mesh are *independent* when every point of one is more than `separation_m`
from every point of the other, with `separation_m` = 2 x the largest viewing distance
(gsd_max_factor * d): no candidate camera of one part (all within the viewing distance of
their own surface) can see, or be occluded by, the other part. `independent_groups` splits a
mesh into such groups (connected components merged while closer than the separation), and
`plan_groups` plans each group on its own with any `concurrent.futures.Executor`: a
`ProcessPoolExecutor` on one machine, or, with the optional `distributed` extra, a Dask
cluster's executor (`dask.distributed.Client(...).get_executor()`), which implements the same
interface. Results are merged in group order, so they do not depend on the executor.

Why Dask rather than Ray: `Client.get_executor()` is a standard `concurrent.futures.Executor`,
so the job code has one path for a laptop and a cluster; `distributed` is pure Python and a
`LocalCluster` starts in about a second inside a test; Ray needs its own runtime (raylet, GCS,
object store) and a much larger binary install for what is here a map over a few dozen jobs.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import replace
from typing import Any

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from pnd_fly.planner.camera import Camera
from pnd_fly.planner.viewpoints import Viewpoint

log = logging.getLogger(__name__)


def separation_m(camera: Camera, gsd_m: float, gsd_max_factor: float) -> float:
    """Distance beyond which two parts of a scene are planned apart: 2 x the largest viewing
    distance (m)."""
    return 2.0 * gsd_max_factor * camera.distance_for_gsd(gsd_m)


def independent_groups(mesh: trimesh.Trimesh, separation: float) -> list[np.ndarray]:
    """Face indices (sorted) of each independent group of `mesh`, ordered by their first face.

    Connected components closer than `separation` (m) end up in one group. Distances are
    measured between points sampled on the faces at most separation / 8 apart, so two parts are
    split only when they are at least ~7/8 of the separation apart everywhere.
    """
    n_faces = len(mesh.faces)
    labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, n_faces)
    n_comp = int(labels.max()) + 1 if n_faces else 0
    if n_comp <= 1:
        return [np.arange(n_faces)]
    step = separation / 8.0
    vertices, faces, source = trimesh.remesh.subdivide_to_size(
        mesh.vertices, mesh.faces, max_edge=step, return_index=True
    )
    points = np.vstack([vertices[faces].mean(axis=1), vertices[faces].reshape(-1, 3)])
    point_label = np.concatenate([labels[source], np.repeat(labels[source], 3)])
    lo = np.full((n_comp, 3), np.inf)
    hi = np.full((n_comp, 3), -np.inf)
    np.minimum.at(lo, point_label, points)
    np.maximum.at(hi, point_label, points)
    gap = np.maximum(lo[:, None, :] - hi[None, :, :], lo[None, :, :] - hi[:, None, :])
    near_box = np.linalg.norm(np.maximum(gap, 0.0), axis=2) < separation
    trees = [cKDTree(points[point_label == k]) for k in range(n_comp)]
    rows, cols = [], []
    for a, b in zip(*np.nonzero(np.triu(near_box, 1)), strict=True):
        d, _ = trees[b].query(trees[a].data, distance_upper_bound=separation)
        if np.isfinite(d).any():
            rows.append(a)
            cols.append(b)
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_comp, n_comp))
    _, group_of_comp = connected_components(graph, directed=False)
    group = group_of_comp[labels]
    first = np.unique(group, return_index=True)[1]
    return [np.flatnonzero(group == g) for g in group[np.sort(first)]]


def face_labels(groups: list[np.ndarray], n_faces: int) -> np.ndarray:
    """(n_faces,) int64: the index of the group (`independent_groups`) of each face."""
    label = np.zeros(n_faces, dtype=np.int64)
    for g, faces in enumerate(groups):
        label[faces] = g
    return label


PlanFn = Callable[[trimesh.Trimesh], tuple[list[Viewpoint], dict[str, Any]]]


def plan_groups(
    mesh: trimesh.Trimesh,
    groups: list[np.ndarray],
    plan_one: PlanFn,
    executor: Executor | None = None,
) -> tuple[list[Viewpoint], dict[str, Any]]:
    """Plan every group of faces with `plan_one(submesh)` (a picklable callable when the executor
    runs elsewhere), on `executor` (None: one after the other here), and merge the results:
    viewpoints renumbered in group order, triangle indices offset per group, counts summed."""
    parts = [submesh(mesh, g) for g in groups]
    if executor is None:
        results = [plan_one(p) for p in parts]
    else:
        results = list(executor.map(plan_one, parts))
    return merge(results)


def submesh(mesh: trimesh.Trimesh, faces: np.ndarray) -> trimesh.Trimesh:
    """The faces `faces` of `mesh` as a mesh of their own (unreferenced vertices dropped)."""
    used, inverse = np.unique(np.asarray(mesh.faces)[faces], return_inverse=True)
    return trimesh.Trimesh(np.asarray(mesh.vertices)[used], inverse.reshape(-1, 3), process=False)


_SUMMED = (
    "faces_in",
    "triangles",
    "candidates",
    "feasible",
    "candidates_kept",
    "moved",
    "visibility_pairs",
    "visibility_pairs_estimated",
    "segments_tested",
    "rays_cast",
    "pitched_down_for_near_ground",
    "moved_closer_for_near_roof",
    "match_graph_parts",
    "joining_views",
    "match_graph_parts_joined",
    "predicted_registered_unjoined",
    "predicted_registered",
    "reconstructable_triangles",
    "selected",
    "image_blocks",
)
_WEIGHTED = (
    "reconstructed_pct",
    "reconstructed_by_condition1_pct",
    "reconstructed_by_condition2_pct",
)


def merge(
    results: list[tuple[list[Viewpoint], dict[str, Any]]],
) -> tuple[list[Viewpoint], dict[str, Any]]:
    """One plan from per-group plans (in group order); see `plan_groups`."""
    vps: list[Viewpoint] = []
    tri_offset = 0
    for group_vps, summary in results:
        vps += [
            replace(v, id=len(vps) + i, triangle=v.triangle + tri_offset)
            for i, v in enumerate(group_vps)
        ]
        tri_offset += int(summary.get("triangles", 0))
    summaries: list[dict[str, Any]] = [s for _, s in results]
    out: dict[str, Any] = dict(summaries[0])
    for key in _SUMMED:
        values = [int(s[key]) for s in summaries if s.get(key) is not None]
        if key in out:
            out[key] = int(sum(values)) if values else None
    weight = np.array([s.get("reconstructable_triangles", 0) for s in summaries], dtype=float)
    for key in _WEIGHTED:
        if key in out and weight.sum() > 0:
            out[key] = round(float(np.dot([s[key] for s in summaries], weight) / weight.sum()), 2)
    if "reconstructed_all_pct" in out:
        tris = np.array([s["triangles"] for s in summaries], dtype=float)
        values = [s["reconstructed_all_pct"] for s in summaries]
        out["reconstructed_all_pct"] = round(float(np.dot(values, tris) / tris.sum()), 2)
    if "dropped" in out:
        out["dropped"] = {k: int(sum(s["dropped"][k] for s in summaries)) for k in out["dropped"]}
    if "min_overlap_with_earlier" in out:
        out["min_overlap_with_earlier"] = min(s["min_overlap_with_earlier"] for s in summaries)
    out["stop_reason"] = "; ".join(sorted({s["stop_reason"] for s in summaries}))
    stages: dict[str, float] = {}
    for s in summaries:
        for k, v in s.get("stage_seconds", {}).items():
            stages[k] = round(stages.get(k, 0.0) + v, 3)
    out["stage_seconds"] = stages
    out["independent_jobs"] = len(results)
    return vps, out
