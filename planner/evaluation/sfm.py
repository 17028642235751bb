"""Synthetic structure-from-motion check (the paper's validation, as a feature).

Every planned view is rendered (`render.render_view`: Embree ray casting, procedural texture,
the camera's intrinsics scaled by 1/downscale) and the renders go through COLMAP via pycolmap
(optional dependency group `sfm`):

1. feature extraction (SIFT, CPU) into a fresh database, one shared PINHOLE camera with the
   known intrinsics;
2. matching: exhaustive for up to `exhaustive_max_views` images, otherwise the image pairs whose
   planned views see common surface (`covisible_pairs` on the evaluation's visibility of
   triangle centres; like spatial matching with pose priors, but aware of where the cameras
   look), at most `max_pairs_per_view` best partners per view, once on the building and once
   on the rendered scene with its ground (the union: views of two walls can share only
   ground; building pairs alone left a 24 x 12 x 10 m box at 33 of 43 registered, 73.6 %
   complete, where every pair matched gives 43 of 43, 97.75 %);
3. incremental mapping with the intrinsics held fixed (no focal, principal point or extra
   parameter refinement); the largest model is kept;
4. alignment of the model to the mesh frame by the registered camera centres (similarity,
   Umeyama's closed form, planned centres as targets);
5. the paper's table: registered images, 3D points, % of points within 5 cm and 50 cm of the
   rendered scene (building and ground; trimesh closest-point distance), camera centre error
   mean/max after alignment, the cameras placed within 0.5 m of their planned centre (a model
   that registers every image can still be wrong: all registered, few placed), the number of
   models; and the completeness of the observable
   building surface at 0.10 and 0.25 m, in total, per surface class and per height band
   (`completeness.py`).

The renders show the building on a textured ground plane (`render.with_ground_plane`), as a
real site has, unless `ground_plane=False`. Resolution is the camera's divided by `downscale`;
the history of bench/bench_quality_paper.md gives run times and the ranking's stability over
resolutions.

Renders are exact (no noise, perfect poses), so the check measures the network geometry and
texture overlap, not image quality. Run time on 2 CPU cores is dominated by SIFT matching.
"""

from __future__ import annotations

import logging
import math
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from pnd_fly.errors import InputError, PlanningError
from pnd_fly.planner.camera import Camera
from pnd_fly.planner.evaluation.completeness import SurfaceSamples, completeness, surface_samples
from pnd_fly.planner.evaluation.evaluate import evaluate_views
from pnd_fly.planner.evaluation.render import render_view, with_ground_plane
from pnd_fly.planner.raycast import RayCaster

log = logging.getLogger(__name__)

GROUND_EDGE_M = 2.0  # the rendered scene's faces for the ground pairs (building and ground)

Progress = Callable[[str, int, int], None]
"""progress(stage, done, total): called as work advances (stage names: render, features,
matching, mapping, analysis)."""


def pycolmap_available() -> bool:
    try:
        import pycolmap  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass(frozen=True)
class SfmResult:
    """Outcome of one SfM check (the paper's Table columns plus timings)."""

    images: int
    registered: int
    points: int
    points_within_5cm_pct: float
    points_within_50cm_pct: float
    camera_error_mean_m: float
    camera_error_max_m: float
    models: int
    downscale: int
    texture_cell_m: float
    pairs_matched: int
    # registered cameras within 0.5 m of their planned centre after the alignment: a model can
    # register every image and still be wrong (a fold, a planar ambiguity); this says how many
    # of them it placed right
    cameras_within_50cm: int = 0
    # the points whose nearest rendered surface is the building (not the ground plane), and the
    # share of them within 5 cm: the accuracy of the object surveyed; the ground's points (often
    # half of all, at grazing angles far from the building) weigh on points_within_5cm_pct
    building_points: int = 0
    building_points_within_5cm_pct: float = 0.0
    completeness: dict[str, Any] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def completeness_25cm_pct(self) -> float:
        value = self.completeness.get("at_0.25_m_pct")
        return float(value) if value is not None else 0.0

    @property
    def completeness_10cm_pct(self) -> float:
        value = self.completeness.get("at_0.10_m_pct")
        return float(value) if value is not None else 0.0

    def to_json(self) -> dict[str, Any]:
        return {
            "images": self.images,
            "registered": self.registered,
            "points": self.points,
            "points_within_5cm_pct": round(self.points_within_5cm_pct, 2),
            "points_within_50cm_pct": round(self.points_within_50cm_pct, 2),
            "camera_error_mean_m": _round(self.camera_error_mean_m, 4),
            "camera_error_max_m": _round(self.camera_error_max_m, 4),
            "cameras_within_50cm": self.cameras_within_50cm,
            "building_points": self.building_points,
            "building_points_within_5cm_pct": round(self.building_points_within_5cm_pct, 2),
            "models": self.models,
            "downscale": self.downscale,
            "texture_cell_m": round(self.texture_cell_m, 4),
            "pairs_matched": self.pairs_matched,
            "completeness": self.completeness,
            "seconds": {k: round(v, 2) for k, v in self.seconds.items()},
        }


def _round(value: float, digits: int) -> float | None:
    return round(value, digits) if math.isfinite(value) else None


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Similarity dst ~ s * R @ src + t minimising squared error (Umeyama 1991).

    src, dst: (k, 3), k >= 3 not collinear. Returns (s, R (3, 3), t (3,)).
    """
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    xs, xd = src - mu_s, dst - mu_d
    var_s = float((xs**2).sum()) / len(src)
    cov = xd.T @ xs / len(src)
    U, S, Vt = np.linalg.svd(cov)
    sign = np.ones(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        sign[2] = -1.0
    R = U @ np.diag(sign) @ Vt
    s = float((S * sign).sum()) / var_s if var_s > 0 else 1.0
    t = mu_d - s * R @ mu_s
    return s, R, t


def covisible_pairs(
    visible: np.ndarray, min_shared_fraction: float, max_per_view: int
) -> np.ndarray:
    """(p, 2) index pairs i < j of views that see common surface points.

    visible: (n, m) bool, views x points. A pair qualifies when the points both see are at
    least `min_shared_fraction` of the points seen by the view that sees fewer (and at least 3);
    each view keeps its `max_per_view` qualifying partners with the most shared points, and a
    pair is matched when either end keeps it.
    """
    v = visible.astype(np.float32)
    shared = v @ v.T
    count = np.diag(shared).copy()
    np.fill_diagonal(shared, 0.0)
    n = len(shared)
    ok = shared >= np.maximum(3.0, min_shared_fraction * np.minimum(count[:, None], count[None, :]))
    score = np.where(ok, shared, -1.0)
    keep = np.zeros((n, n), dtype=bool)
    if n > 1:
        k = min(max_per_view, n - 1)
        best = np.argsort(-score, axis=1, kind="stable")[:, :k]
        keep[np.repeat(np.arange(n), k), best.ravel()] = True
    keep &= ok
    keep |= keep.T
    i, j = np.nonzero(np.triu(keep, 1))
    return np.stack([i, j], axis=1)


def match_pairs(
    pos: np.ndarray,
    rot: np.ndarray,
    camera: Camera,
    mesh: trimesh.Trimesh,
    scene: trimesh.Trimesh,
    visible: np.ndarray | None,
    min_shared_fraction: float,
    max_angle_deg: float,
    max_per_view: int,
) -> np.ndarray:
    """(p, 2) the image pairs to match (module docstring, step 2): `covisible_pairs` on the
    building (`visible`, default `evaluate_views` of `mesh` at `max_angle_deg`) and, where the
    rendered `scene` adds ground, on the scene too (faces of `GROUND_EDGE_M`), united."""
    if visible is None:
        visible = evaluate_views(pos, rot, camera, mesh, max_angle_deg=max_angle_deg).visible
    pairs = covisible_pairs(visible, min_shared_fraction, max_per_view)
    if scene is not mesh:
        seen = evaluate_views(
            pos, rot, camera, scene, max_edge_m=GROUND_EDGE_M, max_angle_deg=max_angle_deg
        ).visible
        more = covisible_pairs(seen, min_shared_fraction, max_per_view)
        pairs = np.unique(np.concatenate([pairs, more]), axis=0)
    return pairs


def run_sfm_check(
    positions_local_m: np.ndarray,
    R_world_from_cam: np.ndarray,
    camera: Camera,
    mesh: trimesh.Trimesh,
    workdir: str | Path,
    *,
    downscale: int = 4,
    texture_cell_m: float | None = None,
    visible: np.ndarray | None = None,
    exhaustive_max_views: int = 40,
    min_shared_fraction: float = 0.1,
    pair_max_angle_deg: float = 80.0,
    max_pairs_per_view: int = 20,
    max_features: int = 4096,
    first_octave: int = -1,
    num_threads: int = -1,
    seed: int = 0,
    keep_files: bool = True,
    progress: Progress | None = None,
    margin_m: float = 3.0,
    min_height_m: float = 2.0,
    ground_plane: bool = True,
    samples: SurfaceSamples | None = None,
) -> SfmResult:
    """Render the views, run COLMAP (pycolmap) and score the model; see module docstring.

    positions_local_m (n, 3) m and R_world_from_cam (n, 3, 3) in the local frame of `mesh`.
    workdir receives images/, database.db and sparse/ (removed afterwards unless keep_files).
    texture_cell_m: finest texture scale; default 2.5 pixels of the median render GSD.
    visible: (n, m) views x surface points used for pair selection when there are more than
    `exhaustive_max_views` views; by default `evaluate.evaluate_views` with the viewing-angle
    limit relaxed to `pair_max_angle_deg` (SIFT matches well beyond the 40 deg of the paper's
    reconstruction rule, and views aimed at a corner see both walls at ~45 deg).
    first_octave: SIFT's first octave; -1 (COLMAP's default) upsamples the image first. 0 is
    about 4x faster to extract but finds far fewer fine features: on the example house at 1/6
    resolution, completeness @0.25 m dropped from ~58 % (1/8, -1) to ~31 % (bench history).
    margin_m, min_height_m: the plan's limits, which decide which surface is observable
    (completeness.py); samples: precomputed `surface_samples` of `mesh` (reuse across plans).
    """
    try:
        import pycolmap
    except ImportError:
        raise InputError("the SfM check needs pycolmap: pip install 'pnd-fly[sfm]'") from None
    from PIL import Image

    pos = np.asarray(positions_local_m, dtype=float).reshape(-1, 3)
    rot = np.asarray(R_world_from_cam, dtype=float).reshape(-1, 3, 3)
    n = len(pos)
    if n < 2:
        raise PlanningError("the SfM check needs at least 2 views")
    report = progress or (lambda stage, done, total: None)
    seconds: dict[str, float] = {}
    work = Path(workdir)
    images_dir = work / "images"
    for sub in ("images", "sparse"):
        shutil.rmtree(work / sub, ignore_errors=True)
    (work / "database.db").unlink(missing_ok=True)
    images_dir.mkdir(parents=True, exist_ok=True)
    (work / "sparse").mkdir(exist_ok=True)

    if texture_cell_m is None:
        depth = np.einsum("ij,ij->i", mesh.centroid - pos, rot[:, :, 2])
        depth = depth[depth > 0]
        median_depth = float(np.median(depth)) if len(depth) else camera.distance_for_gsd(0.01)
        texture_cell_m = 2.5 * downscale * float(camera.gsd_at(median_depth))
    t0 = time.perf_counter()
    scene = mesh
    if ground_plane:
        reach = float(np.max(np.linalg.norm(pos[:, :2] - mesh.centroid[:2], axis=1)))
        height = float(np.max(pos[:, 2]) - mesh.vertices[:, 2].min())
        scene = with_ground_plane(mesh, half_extent_m=reach + 3.0 * max(height, 1.0))
    caster = RayCaster(scene)
    names = [f"view_{i:04d}.png" for i in range(n)]
    for i in range(n):
        img = render_view(scene, camera, pos[i], rot[i], downscale, texture_cell_m, caster=caster)
        Image.fromarray(img).save(images_dir / names[i])
        report("render", i + 1, n)
    seconds["render"] = time.perf_counter() - t0

    pycolmap.set_random_seed(seed)
    previous_level = pycolmap.logging.minloglevel
    if not log.isEnabledFor(logging.DEBUG):
        pycolmap.logging.minloglevel = 2  # COLMAP INFO and WARNING lines only with -vv
    try:
        models, pairs_matched = _colmap(
            pycolmap,
            work,
            images_dir,
            names,
            camera,
            downscale,
            n,
            pos,
            rot,
            mesh,
            scene,
            visible,
            exhaustive_max_views,
            min_shared_fraction,
            pair_max_angle_deg,
            max_pairs_per_view,
            max_features,
            first_octave,
            num_threads,
            seed,
            report,
            seconds,
        )
    finally:
        pycolmap.logging.minloglevel = previous_level

    t0 = time.perf_counter()
    report("analysis", 0, 1)
    if samples is None:
        samples = surface_samples(mesh, margin_m, min_height_m)
    result = _score(models, names, pos, scene, len(mesh.faces), samples)
    seconds["analysis"] = time.perf_counter() - t0
    report("analysis", 1, 1)
    if not keep_files:
        shutil.rmtree(work, ignore_errors=True)
    return SfmResult(
        images=n,
        downscale=downscale,
        texture_cell_m=texture_cell_m,
        pairs_matched=pairs_matched,
        models=len(models),
        seconds=seconds,
        **result,
    )


def _colmap(
    pycolmap: Any,
    work: Path,
    images_dir: Path,
    names: list[str],
    camera: Camera,
    downscale: int,
    n: int,
    pos: np.ndarray,
    rot: np.ndarray,
    mesh: trimesh.Trimesh,
    scene: trimesh.Trimesh,
    visible: np.ndarray | None,
    exhaustive_max_views: int,
    min_shared_fraction: float,
    pair_max_angle_deg: float,
    max_pairs_per_view: int,
    max_features: int,
    first_octave: int,
    num_threads: int,
    seed: int,
    report: Progress,
    seconds: dict[str, float],
) -> tuple[dict[int, Any], int]:
    """Features, matching and incremental mapping; returns (models, pairs matched)."""
    db = work / "database.db"
    k = downscale
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    reader.camera_params = ",".join(
        f"{v:.6f}" for v in (camera.fx_px / k, camera.fy_px / k, camera.cx_px / k, camera.cy_px / k)
    )
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = num_threads
    extraction.sift.max_num_features = max_features
    extraction.sift.first_octave = first_octave
    t0 = time.perf_counter()
    report("features", 0, n)
    pycolmap.extract_features(
        db,
        images_dir,
        image_names=names,
        camera_mode=pycolmap.CameraMode.SINGLE,
        reader_options=reader,
        extraction_options=extraction,
        device=pycolmap.Device.cpu,
    )
    report("features", n, n)
    seconds["features"] = time.perf_counter() - t0

    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = num_threads
    t0 = time.perf_counter()
    if n <= exhaustive_max_views:
        pairs_matched = n * (n - 1) // 2
        report("matching", 0, pairs_matched)
        pycolmap.match_exhaustive(db, matching_options=matching, device=pycolmap.Device.cpu)
    else:
        pairs = match_pairs(
            pos, rot, camera, mesh, scene, visible, min_shared_fraction, pair_max_angle_deg,
            max_pairs_per_view,
        )  # fmt: skip
        pairs_matched = len(pairs)
        report("matching", 0, pairs_matched)
        pair_file = work / "pairs.txt"
        pair_file.write_text("".join(f"{names[i]} {names[j]}\n" for i, j in pairs))
        pairing = pycolmap.ImportedPairingOptions()
        pairing.match_list_path = pair_file
        pycolmap.match_image_pairs(
            db, matching_options=matching, pairing_options=pairing, device=pycolmap.Device.cpu
        )
    report("matching", pairs_matched, pairs_matched)
    seconds["matching"] = time.perf_counter() - t0

    options = pycolmap.IncrementalPipelineOptions()
    options.ba_refine_focal_length = False
    options.ba_refine_principal_point = False
    options.ba_refine_extra_params = False
    options.num_threads = num_threads
    options.random_seed = seed
    options.mapper.abs_pose_refine_focal_length = False
    options.mapper.abs_pose_refine_extra_params = False
    t0 = time.perf_counter()
    registered_count = [0]

    def next_image() -> None:
        registered_count[0] += 1
        report("mapping", registered_count[0], n)

    report("mapping", 0, n)
    models = pycolmap.incremental_mapping(
        db, images_dir, work / "sparse", options=options, next_image_callback=next_image
    )
    seconds["mapping"] = time.perf_counter() - t0
    return models, pairs_matched


def _score(
    models: dict[int, Any],
    names: list[str],
    pos: np.ndarray,
    scene: trimesh.Trimesh,
    building_faces: int,
    samples: SurfaceSamples,
) -> dict[str, Any]:
    """Align the largest model to the planned centres and measure it (accuracy against the
    rendered `scene`, whose first `building_faces` faces are the building, completeness of the
    building's observable `samples`)."""
    empty: dict[str, Any] = {
        "completeness": completeness(samples, np.zeros((0, 3))),
        "registered": 0,
        "points": 0,
        "points_within_5cm_pct": 0.0,
        "points_within_50cm_pct": 0.0,
        "camera_error_mean_m": math.nan,
        "camera_error_max_m": math.nan,
        "cameras_within_50cm": 0,
        "building_points": 0,
        "building_points_within_5cm_pct": 0.0,
    }
    if not models:
        return empty
    rec = max(models.values(), key=lambda r: r.num_reg_images())
    index = {name: i for i, name in enumerate(names)}
    est, truth = [], []
    for image in rec.images.values():
        if image.has_pose and image.name in index:
            est.append(np.asarray(image.projection_center(), dtype=float))
            truth.append(pos[index[image.name]])
    registered = len(est)
    xyz = np.array([p.xyz for p in rec.points3D.values()], dtype=float).reshape(-1, 3)
    out = dict(empty, registered=registered, points=len(xyz))
    if registered < 3:
        return out
    est_a, truth_a = np.array(est), np.array(truth)
    s, R, t = umeyama(est_a, truth_a)
    err = np.linalg.norm(s * est_a @ R.T + t - truth_a, axis=1)
    out["camera_error_mean_m"] = float(err.mean())
    out["camera_error_max_m"] = float(err.max())
    out["cameras_within_50cm"] = int(np.count_nonzero(err <= 0.5))
    if len(xyz):
        aligned = s * xyz @ R.T + t
        out["completeness"] = completeness(samples, aligned)
        _, dist, face = trimesh.proximity.closest_point(scene, aligned)
        out["points_within_5cm_pct"] = 100.0 * float(np.mean(dist <= 0.05))
        out["points_within_50cm_pct"] = 100.0 * float(np.mean(dist <= 0.5))
        on_building = face < building_faces
        out["building_points"] = int(np.count_nonzero(on_building))
        if on_building.any():
            out["building_points_within_5cm_pct"] = 100.0 * float(
                np.mean(dist[on_building] <= 0.05)
            )
    return out
