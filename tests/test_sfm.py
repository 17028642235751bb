"""Synthetic SfM check: alignment maths (always) and a real pycolmap run (marked sfm)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scenes import gabled_house

from pnd_fly.planner.camera import Camera
from pnd_fly.planner.evaluation.render import with_ground_plane
from pnd_fly.planner.evaluation.sfm import covisible_pairs, match_pairs, run_sfm_check, umeyama
from pnd_fly.planner.orbit import plan_orbit
from pnd_fly.planner.orientation import R_world_from_cam_from_yaw_pitch

CAM = Camera("test", 640, 480, 6.4, 0.01, 640.0, 640.0, 320.0, 240.0)
HAVE_PYCOLMAP = importlib.util.find_spec("pycolmap") is not None


def test_umeyama_recovers_similarity() -> None:
    rng = np.random.default_rng(7)
    src = rng.normal(size=(20, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = q if np.linalg.det(q) > 0 else -q
    dst = 2.5 * src @ R.T + np.array([1.0, -2.0, 3.0])
    s, R_est, t = umeyama(src, dst)
    assert s == pytest.approx(2.5)
    assert np.allclose(R_est, R, atol=1e-9)
    assert np.allclose(t, [1.0, -2.0, 3.0])


def test_covisible_pairs() -> None:
    visible = np.zeros((4, 100), dtype=bool)
    visible[0, :40] = visible[1, 20:60] = visible[2, 50:90] = True  # 0-1 and 1-2 overlap
    visible[3, 95:] = True  # 3 overlaps nobody
    pairs = covisible_pairs(visible, 0.1, 5)
    assert {tuple(p) for p in pairs} == {(0, 1), (1, 2)}


def test_pairs_to_match_include_views_that_share_only_ground() -> None:
    house = gabled_house()
    # views 0, 1 look at the same wall; views 2, 3 straight down at the ground 25 m beside it
    pos = np.array([[0.0, -15, 3], [2, -15, 3], [25, 0, 12], [26, 0, 12]])
    yaw_pitch = [(np.pi / 2, 0.0), (np.pi / 2, 0.0), (0.0, -np.pi / 2), (0.0, -np.pi / 2)]
    R = np.array([R_world_from_cam_from_yaw_pitch(y, p)[0] for y, p in yaw_pitch])
    args = (None, 0.1, 80.0, 5)
    only_building = match_pairs(pos, R, CAM, house, house, *args)
    assert {tuple(p) for p in only_building} == {(0, 1)}
    scene = with_ground_plane(house, half_extent_m=40.0)
    assert {(0, 1), (2, 3)} <= {tuple(p) for p in match_pairs(pos, R, CAM, house, scene, *args)}


@pytest.mark.sfm
@pytest.mark.slow
@pytest.mark.skipif(not HAVE_PYCOLMAP, reason="pycolmap not installed")
def test_good_plan_reconstructs_better_than_sparse_plan(tmp_path: Path) -> None:
    mesh = gabled_house()
    pos, R = plan_orbit(mesh, CAM, 0.012, 3.0, 2.0, overlap=0.5)
    good = run_sfm_check(pos, R, CAM, mesh, tmp_path / "good", downscale=2, max_features=1024)
    sparse = run_sfm_check(
        pos[::5], R[::5], CAM, mesh, tmp_path / "sparse", downscale=2, max_features=1024
    )
    assert good.images == len(pos) and sparse.images == len(pos[::5])
    assert good.registered / good.images >= 0.6
    assert good.registered / good.images > sparse.registered / sparse.images + 0.3
    assert good.points > 5 * max(sparse.points, 1)
    assert good.points_within_5cm_pct > 90.0
    assert good.camera_error_mean_m < 0.05
    assert good.cameras_within_50cm == good.registered
    assert (tmp_path / "good" / "images" / "view_0000.png").exists()
    # completeness of the observable surface: the connected network covers far more of it
    assert good.completeness_25cm_pct > 60.0
    assert good.completeness_25cm_pct > sparse.completeness_25cm_pct + 20.0
    assert good.completeness_10cm_pct <= good.completeness_25cm_pct
    assert set(good.completeness["by_class"]) == {"wall", "roof"}
    assert good.models >= 1
    assert set(good.to_json()) >= {
        "registered",
        "points",
        "points_within_5cm_pct",
        "camera_error_max_m",
    }


def _fake_model(centres: np.ndarray, names: list[str], points: np.ndarray | None = None):
    """A stand-in for a pycolmap reconstruction with these camera centres and 3D points."""
    from types import SimpleNamespace

    images = {
        i: SimpleNamespace(name=n, has_pose=True, projection_center=lambda c=c: c)
        for i, (n, c) in enumerate(zip(names, centres, strict=True))
    }
    pts = {} if points is None else {i: SimpleNamespace(xyz=p) for i, p in enumerate(points)}
    return SimpleNamespace(num_reg_images=lambda: len(images), images=images, points3D=pts)


def test_a_model_that_registers_every_image_but_places_them_wrong_is_told_apart() -> None:
    from pnd_fly.planner.evaluation.completeness import surface_samples
    from pnd_fly.planner.evaluation.sfm import _score

    mesh = gabled_house()
    samples = surface_samples(mesh, 3.0, 2.0)
    rng = np.random.default_rng(3)
    pos = rng.uniform(-20.0, 20.0, size=(12, 3))
    names = [f"view_{i:04d}.png" for i in range(len(pos))]
    right = _score(
        {0: _fake_model(0.3 * pos + 5.0, names)}, names, pos, mesh, len(mesh.faces), samples
    )
    assert right["registered"] == 12 and right["cameras_within_50cm"] == 12
    folded = pos * np.array([1.0, 1.0, -1.0])  # a mirror: no similarity maps it back
    wrong = _score({0: _fake_model(folded, names)}, names, pos, mesh, len(mesh.faces), samples)
    assert wrong["registered"] == 12 and wrong["cameras_within_50cm"] < 6
    assert wrong["camera_error_mean_m"] > 1.0


def test_building_accuracy_counts_the_points_nearest_the_building_not_the_ground() -> None:
    from pnd_fly.planner.evaluation.completeness import surface_samples
    from pnd_fly.planner.evaluation.render import with_ground_plane
    from pnd_fly.planner.evaluation.sfm import _score

    mesh = gabled_house()
    scene = with_ground_plane(mesh, half_extent_m=30.0)
    samples = surface_samples(mesh, 3.0, 2.0)
    rng = np.random.default_rng(4)
    pos = rng.uniform(-20.0, 20.0, size=(6, 3))
    names = [f"view_{i:04d}.png" for i in range(len(pos))]
    on_building, _ = trimesh.sample.sample_surface(mesh, 300, seed=5)
    z0 = float(mesh.bounds[0, 2])
    # ground points 10 cm above a ground 10-20 m from the building: all farther than 5 cm
    ground = np.column_stack(
        [
            rng.uniform(15.0, 25.0, 200) + mesh.bounds[1, 0],
            rng.uniform(-5, 5, 200),
            np.full(200, z0 + 0.1),
        ]
    )
    points = np.concatenate([on_building, ground])
    res = _score({0: _fake_model(pos, names, points)}, names, pos, scene, len(mesh.faces), samples)
    assert res["building_points"] == 300
    assert res["building_points_within_5cm_pct"] == pytest.approx(100.0)
    assert res["points_within_5cm_pct"] == pytest.approx(60.0)
