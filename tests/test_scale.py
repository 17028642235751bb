"""Planner at scale: streamed histograms equal the one-shot sort, threads do not change the
pairs, size estimates refuse in advance what cannot fit, independent buildings plan apart."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np
import pytest
import trimesh
from scenes import box_building

from pnd_fly.errors import PlanningError
from pnd_fly.planner import budget, clustering, jobs, visibility
from pnd_fly.planner import mesh as meshmod
from pnd_fly.planner.camera import load_camera
from pnd_fly.planner.candidates import place_candidates
from pnd_fly.planner.pipeline import PlanParams, _estimate_pairs, plan_viewpoints
from pnd_fly.planner.raycast import RayCaster

CAM = load_camera("lx3")


def _building(
    x: float = 0.0, size: tuple[float, float, float] = (8.0, 6.0, 5.0)
) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=size)
    box.apply_translation((x, 0.0, size[2] / 2))
    box.update_faces(~(box.face_normals[:, 2] < -0.99))  # no floor
    return box


@pytest.fixture(scope="module")
def scene():
    mesh, _ = meshmod.validate_mesh(_building())
    sub, _ = meshmod.subdivide(mesh, 0.8)
    caster = RayCaster(mesh)
    c = place_candidates(caster, sub, CAM, 12.0, 3.0, 0.0, 2.0)
    args = (caster, sub.triangles_center, sub.face_normals, c.positions, c.R_world_from_cam, CAM)
    return sub, c, args


def _reference_histograms(pairs: visibility.Pairs, n_tris: int, grid=(16, 12)):
    """The histogram arrays by a plain stable sort of the whole pair list (the old way)."""
    n_bins = 4
    b = clustering.bin_index(pairs.angle_rad, np.radians(10), np.radians(40))
    b[pairs.angle_rad > np.radians(40) + 1e-6] = n_bins
    slot = pairs.tri.astype(np.int64) * (n_bins + 1) + b
    order = np.argsort(slot, kind="stable")
    col = np.minimum((pairs.u_px * np.float32(grid[0] / CAM.width_px)).astype(int), grid[0] - 1)
    row = np.minimum((pairs.v_px * np.float32(grid[1] / CAM.height_px)).astype(int), grid[1] - 1)
    cell = np.clip(col, 0, None) + grid[0] * np.clip(row, 0, None)
    ptr = np.concatenate([[0], np.cumsum(np.bincount(slot, minlength=n_tris * (n_bins + 1)))])
    return pairs.cam[order], pairs.tri[order], b[order], cell[order], ptr


@pytest.mark.parametrize("first_pairs", [clustering.FIRST_PAIRS, 3000])
def test_streamed_histograms_equal_the_one_shot_sort(scene, monkeypatch, first_pairs) -> None:
    """Also with the pair buffer grown many times (from room for 3000 pairs)."""
    monkeypatch.setattr(clustering, "FIRST_PAIRS", first_pairs)
    sub, c, args = scene
    pairs = visibility.visible_pairs(*args, np.radians(60), 1.5 * 0.008, chunk=16)
    assert len(pairs) > 10_000
    cam, tri, b, cell, ptr = _reference_histograms(pairs, len(sub.faces))
    chunks = visibility.iter_visible_pairs(*args, np.radians(60), 1.5 * 0.008, chunk=16)
    h = clustering.Histograms.from_chunks(
        chunks, sub.triangles_center, c.positions, CAM, np.radians(10), np.radians(40)
    )
    every = np.arange(len(h))
    np.testing.assert_array_equal(h.cams(every), cam)
    np.testing.assert_array_equal(h.slot_of(every), tri.astype(np.int64) * 5 + b)
    np.testing.assert_array_equal(h.tri_bin_of(every)[0], tri)
    np.testing.assert_array_equal(h.tri_bin_of(every)[1], b)
    np.testing.assert_array_equal(h.cells(every), cell)
    distinct = [len(np.unique(cell[cam == k])) for k in range(len(c))]
    np.testing.assert_array_equal(h.cells_seen, distinct)
    np.testing.assert_array_equal(h.slot_ptr, ptr)
    np.testing.assert_array_equal(h.in_hist(), b < 4)
    np.testing.assert_array_equal(h.cam_hist_count, np.bincount(pairs.cam[b < 4], minlength=len(c)))
    # the camera index lists every pair of each camera exactly once
    for k in (0, len(c) // 2, len(c) - 1):
        np.testing.assert_array_equal(np.sort(h.cam_pairs(k)), np.flatnonzero(h.cams(every) == k))
    assert np.array_equal(np.sort(h.cam_order), np.arange(len(h)))


def test_segments_keep_cameras_that_see_nothing_in_place(monkeypatch) -> None:
    """Chunks whose last cameras, or all cameras, see nothing, in a pair buffer grown every
    few chunks: the same histograms as one chunk of every pair."""
    rng = np.random.default_rng(5)
    n_cams, n_tris = 96, 200
    seen = rng.random((n_cams, n_tris)) < 0.2
    seen[10:16] = seen[40:48] = seen[90:] = False  # chunk tails and a whole chunk (40-47)
    cam_i, tri_i = np.nonzero(seen)
    k = len(cam_i)
    pairs = visibility.Pairs(
        cam=cam_i.astype(np.int32),
        tri=tri_i.astype(np.int32),
        cos_angle=np.cos(rng.uniform(0, np.radians(60), k)).astype(np.float32),
        u_px=rng.uniform(0, CAM.width_px, k).astype(np.float32),
        v_px=rng.uniform(0, CAM.height_px, k).astype(np.float32),
        depth_m=np.full(k, 20.0, dtype=np.float32),
    )
    centres, positions = rng.normal(size=(n_tris, 3)), rng.normal(size=(n_cams, 3)) + 20.0
    geometry = (centres, positions, CAM, np.radians(10), np.radians(40))
    whole = clustering.Histograms.build(pairs, *geometry)
    chunks = []
    for start in range(0, n_cams, 8):
        sel = (cam_i >= start) & (cam_i < start + 8)
        fields = (pairs.cam[sel] - start, *(f[sel] for f in (pairs.tri, pairs.cos_angle)))
        rest = (pairs.u_px[sel], pairs.v_px[sel], pairs.depth_m[sel])
        chunks.append((start, visibility.Pairs(*fields, *rest)))
    monkeypatch.setattr(clustering, "FIRST_PAIRS", 700)  # grown after 2-3 chunks, then more
    streamed = clustering.Histograms.from_chunks(chunks, *geometry)
    for f in (
        "key",
        "slot_ptr",
        "cam_ptr",
        "cam_order",
        "bins_mask",
        "cam_hist_count",
        "cells_seen",
    ):
        np.testing.assert_array_equal(getattr(streamed, f), getattr(whole, f))


def test_visible_pairs_of_an_off_centre_principal_point(scene) -> None:
    """The frustum test follows the principal point (its term is skipped when it is centred):
    the pairs project inside the image, up to its edge, and the pairs both cameras see move by
    the shift."""
    caster, centres, normals, positions, R, _ = scene[2]
    shifted = replace(CAM, cx_px=CAM.cx_px + 400.0, cy_px=CAM.cy_px - 300.0)
    geometry = (np.radians(60), 0.012)
    p = visibility.visible_pairs(caster, centres, normals, positions, R, shifted, *geometry)
    centred = visibility.visible_pairs(*scene[2], *geometry)
    assert len(p) > 1000 and len(p) != len(centred)
    for coord, size in ((p.u_px, CAM.width_px), (p.v_px, CAM.height_px)):
        assert 0 <= coord.min() and coord.max() <= size
    assert p.u_px.max() > 0.98 * CAM.width_px > centred.u_px.max() + 150  # cut at the edge
    key, key0 = (
        p.cam.astype(np.int64) << 32 | p.tri,
        centred.cam.astype(np.int64) << 32 | centred.tri,
    )
    both, i, i0 = np.intersect1d(key, key0, return_indices=True)
    assert len(both) > 0.3 * len(p)
    np.testing.assert_allclose(p.u_px[i] - centred.u_px[i0], 400.0, atol=0.01)
    np.testing.assert_allclose(p.v_px[i] - centred.v_px[i0], -300.0, atol=0.01)
    np.testing.assert_array_equal(p.depth_m[i], centred.depth_m[i0])


def test_threads_do_not_change_the_pairs(scene) -> None:
    _, _, args = scene
    one = visibility.visible_pairs(*args, np.radians(60), 0.012, chunk=8, workers=1)
    two = visibility.visible_pairs(*args, np.radians(60), 0.012, chunk=8, workers=3)
    # chunks of several culling groups (32 cameras), the last one short
    groups = visibility.visible_pairs(*args, np.radians(60), 0.012, chunk=100, workers=2)
    for f in ("cam", "tri", "cos_angle", "u_px", "v_px", "depth_m"):
        np.testing.assert_array_equal(getattr(one, f), getattr(two, f))
        np.testing.assert_array_equal(getattr(one, f), getattr(groups, f))
    assert one.n_tested == two.n_tested == groups.n_tested >= len(one) > 0
    assert one.n_cast == groups.n_cast


def test_estimates_match_the_counts(scene) -> None:
    sub, _, args = scene
    mesh, _ = meshmod.validate_mesh(_building())
    n_est = budget.estimate_triangles(mesh.area_faces, 0.8)
    assert 0.6 * len(sub.faces) <= n_est <= 1.6 * len(sub.faces)
    exact = cKDTree_pairs(sub.triangles_center, 1.0)
    every = budget.estimate_neighbours(sub.triangles_center, 1.0, sample=len(sub.faces))
    assert every == pytest.approx(exact, rel=0.01)  # sampling all centres counts exactly
    assert budget.estimate_neighbours(sub.triangles_center, 1.0, sample=300) == pytest.approx(
        exact, rel=0.2
    )
    caster, centres, normals, positions, R, cam = args
    vis_args = (caster, centres, normals, cam, np.radians(60), 0.012, None)
    estimate = _estimate_pairs(vis_args, positions, R)  # from 192 of the candidates
    exact = len(visibility.visible_pairs(*args, np.radians(60), 0.012))
    assert estimate == pytest.approx(exact, rel=0.15)


def cKDTree_pairs(points: np.ndarray, radius: float) -> int:
    from scipy.spatial import cKDTree

    return len(cKDTree(points).query_pairs(radius, output_type="ndarray"))


def test_a_scene_that_cannot_fit_is_refused_before_the_work(monkeypatch) -> None:
    mesh, _ = meshmod.validate_mesh(_building(size=(30.0, 30.0, 40.0)))
    monkeypatch.setenv("PND_FLY_MEMORY_GB", "1.2")
    monkeypatch.setattr(budget, "COARSER_SPACINGS", ())  # no coarser lattice to fall back to
    params = PlanParams(candidate_spacing=0.05)  # the old, denser candidates: ~2 GB of pairs
    with pytest.raises(PlanningError, match=r"--r \d+") as err:
        plan_viewpoints(mesh, CAM, params)
    assert err.value.exit_code == 2 and "pairs" in str(err.value)
    # the r it proposes fits
    r_fit = float(str(err.value).split("--r ")[1].split()[0])
    _, summary = plan_viewpoints(mesh, CAM, replace(params, r=r_fit))
    assert summary["selected"] > 0


def test_a_scene_whose_pairs_do_not_fit_is_coarsened_and_says_so(monkeypatch) -> None:
    mesh, _ = meshmod.validate_mesh(_building(size=(30.0, 30.0, 40.0)))
    monkeypatch.setenv("PND_FLY_MEMORY_GB", "1.2")
    _, summary = plan_viewpoints(mesh, CAM, PlanParams(candidate_spacing=0.05))
    assert summary["coarsened_to_fit"] and summary["candidate_spacing_used"] > 0.05
    assert budget.fits(summary["visibility_pairs"] * budget.BYTES_PER_PAIR, int(1.2 * 2**30))
    assert summary["selected"] > 0 and summary["reconstructed_pct"] > 90
    # a scene that fits keeps the spacing asked for
    _, small = plan_viewpoints(meshmod.validate_mesh(_building())[0], CAM, PlanParams(r=100))
    assert not small["coarsened_to_fit"] and small["candidate_spacing_used"] == 0.05


def test_coarser_thinning_of_thinned_candidates_equals_placing_them_coarser(scene) -> None:
    sub, _, args = scene
    caster = args[0]
    d = 12.0

    def place(spacing: float):
        return place_candidates(caster, sub, CAM, d, 3.0, 0.0, 2.0, spacing_m=spacing * d)

    fine = place(0.05)
    for spacing in (0.1, 0.25):
        direct, again = place(spacing), budget.thinned(fine, spacing * d, d)
        assert 0 < len(direct) < len(fine)
        for f in ("positions", "R_world_from_cam", "triangle", "distance_m", "yaw_rad"):
            np.testing.assert_array_equal(getattr(again, f), getattr(direct, f))
        assert again.n_moved == direct.n_moved


def test_a_mesh_finer_than_the_subdivision_is_refused_with_advice(monkeypatch) -> None:
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=6.0)  # 82k faces of ~0.15 m
    sphere.apply_translation((0, 0, 8.0))
    mesh, _ = meshmod.validate_mesh(sphere)
    monkeypatch.setenv("PND_FLY_MEMORY_GB", "0.65")
    with pytest.raises(PlanningError, match="simplify"):
        plan_viewpoints(mesh, CAM, PlanParams())


def test_independent_groups_split_far_buildings_only() -> None:
    sep = jobs.separation_m(CAM, 0.008, 1.5)
    assert sep == pytest.approx(2 * 1.5 * CAM.distance_for_gsd(0.008))
    near = trimesh.util.concatenate([_building(0.0), _building(20.0)])
    far = trimesh.util.concatenate([_building(0.0), _building(sep + 40.0), _building(15.0)])
    assert len(jobs.independent_groups(near, sep)) == 1
    groups = jobs.independent_groups(far, sep)
    assert len(groups) == 2
    assert sorted(len(g) for g in groups) == [10, 20]  # 10 faces per floorless box


def test_each_building_of_one_job_reaches_the_target_on_its_own() -> None:
    # two 6 x 4 x 4 m boxes 30 m apart: one job (< the separation), two buildings, two blocks.
    # With the target over both, the first block ran until no candidate had support left: 59
    # views (98.9 %) against 2 x 27
    box = _building(0.0, (6.0, 4.0, 4.0))
    one, _ = plan_viewpoints(box, CAM, PlanParams())
    pair = trimesh.util.concatenate([box, _building(30.0, (6.0, 4.0, 4.0))])
    two, s2 = plan_viewpoints(pair, CAM, PlanParams())
    assert "independent_jobs" not in s2 and s2["image_blocks"] == 2
    assert len(two) <= 2 * len(one) + 1
    assert s2["reconstructed_pct"] >= 95.0


def _campus(n: int, spacing: float) -> trimesh.Trimesh:
    return trimesh.util.concatenate([_building(spacing * k) for k in range(n)])


def test_independent_jobs_plan_like_separate_plans() -> None:
    params = PlanParams(r=100)
    sep = jobs.separation_m(CAM, params.gsd_m, params.gsd_max_factor)
    mesh, _ = meshmod.validate_mesh(_campus(2, sep + 30.0))
    serial, s1 = plan_viewpoints(mesh, CAM, params, executor=None)
    with ProcessPoolExecutor(2) as pool:
        parallel, s2 = plan_viewpoints(mesh, CAM, params, executor=pool)
    assert s1["independent_jobs"] == s2["independent_jobs"] == 2
    assert [v.position_local_m for v in serial] == [v.position_local_m for v in parallel]
    assert [v.id for v in serial] == list(range(len(serial)))
    alone, _ = plan_viewpoints(
        meshmod.validate_mesh(_building())[0], CAM, replace(params, ground_z_m=0.0)
    )
    first = [v.position_local_m for v in serial[: len(alone)]]
    assert first == [v.position_local_m for v in alone]
    one_job, s3 = plan_viewpoints(mesh, CAM, replace(params, independent_jobs=False))
    assert "independent_jobs" not in s3
    assert abs(len(one_job) - len(serial)) <= 0.2 * len(serial)


def test_dask_local_cluster_runs_the_jobs() -> None:
    distributed = pytest.importorskip("distributed")
    params = PlanParams(r=100)
    sep = jobs.separation_m(CAM, params.gsd_m, params.gsd_max_factor)
    mesh, _ = meshmod.validate_mesh(_campus(3, sep + 30.0))
    local, _ = plan_viewpoints(mesh, CAM, params, executor=None)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        remote, summary = plan_viewpoints(mesh, CAM, params, executor=client.get_executor())
    assert summary["independent_jobs"] == 3
    assert [v.position_local_m for v in remote] == [v.position_local_m for v in local]


def test_a_too_fine_mesh_file_is_refused_before_the_repairs(tmp_path, monkeypatch) -> None:
    from pnd_fly.planner.pipeline import plan_size_check

    sphere = trimesh.creation.icosphere(subdivisions=6, radius=6.0)
    sphere.apply_translation((0, 0, 8.0))
    path = tmp_path / "fine.ply"
    sphere.export(path)
    monkeypatch.setenv("PND_FLY_MEMORY_GB", "0.65")

    def no_repairs(_mesh):
        raise AssertionError("orientation repair ran before the size check")

    monkeypatch.setattr(meshmod, "_orient_outwards", no_repairs)
    with pytest.raises(PlanningError, match="simplify") as err:
        meshmod.load_mesh(path, size_check=plan_size_check(PlanParams()))
    assert str(path) in str(err.value) and err.value.exit_code == 2


def _kernel_bins(cos: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """The bins `clustering._reduce_pairs` (the histograms' pass) gives the cosines `cos`: the
    slots of triangle 0, each pair by its own camera; also checks its slot and histogram counts."""
    n, n_bins = len(cos), len(thresholds)
    slot, cell = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int16)
    slot_count, hist_count = np.zeros(n_bins + 1, dtype=np.int64), np.zeros(n, dtype=np.int64)
    zero = np.zeros(n, dtype=np.float32)
    clustering._reduce_pairs(
        cos, zero, zero, np.zeros(n, dtype=np.int32), np.arange(n, dtype=np.int32), thresholds,
        1, 1, np.float32(1.0), np.float32(1.0), slot, cell, slot_count, hist_count,
    )  # fmt: skip
    np.testing.assert_array_equal(slot_count, np.bincount(slot, minlength=n_bins + 1))
    np.testing.assert_array_equal(hist_count, slot < n_bins)
    return slot


def test_bins_from_cosine_thresholds_are_the_bins_of_the_arccos() -> None:
    """The histograms' bins (`clustering._reduce_pairs`, by the cosine thresholds) are
    `bin_index` of the float32 arccos (n_bins beyond the maximum angle) on every float32 within
    2,000 values of each threshold and on random cosines (the check over all float32 of
    [-1, 1] is in bench_planner.md)."""
    rng = np.random.default_rng(21)
    for bw_deg, max_deg in ((10.0, 40.0), (10.0, 60.0), (7.5, 40.0), (15.0, 45.0)):
        bw, mx = np.radians(bw_deg), np.radians(max_deg)
        n_bins = int(np.ceil(mx / bw - 1e-9))
        thresholds = np.array(clustering._cos_thresholds(bw, mx), dtype=np.float32)
        assert len(thresholds) == n_bins and (thresholds > 0).all()
        bits = thresholds.view(np.uint32)[:, None] + np.arange(-2000, 2001, dtype=np.int64)
        cos = np.concatenate(
            [
                bits.ravel().astype(np.uint32).view(np.float32),
                rng.uniform(-1, 1, 100_000).astype(np.float32),
                np.array([-1.0, -0.0, 0.0, 1.0], dtype=np.float32),
            ]
        )
        angle = np.arccos(cos)
        want = clustering.bin_index(angle, bw, mx)
        want[angle > mx + 1e-6] = n_bins
        np.testing.assert_array_equal(_kernel_bins(cos, thresholds), want)
        assert set(np.unique(want)) == set(range(n_bins + 1))


def test_a_refusal_for_size_names_the_units_when_the_object_is_huge(tmp_path, monkeypatch) -> None:
    from pnd_fly.planner.pipeline import plan_size_check

    monkeypatch.setenv("PND_FLY_MEMORY_GB", "14")  # ~150 GB needed

    house = box_building((8.8, 9.8, 7.4))
    house.apply_scale(100.0)
    path = tmp_path / "house_cm.ply"
    house.export(path)  # in centimetres: 980 m across read as metres
    check = plan_size_check(PlanParams())
    with pytest.raises(PlanningError, match=r"980 m across.*--scale, e.g. 0.01") as err:
        meshmod.load_mesh(path, size_check=check)
    assert str(path) in str(err.value) and err.value.exit_code == 2
    mesh, _ = meshmod.load_mesh(path, scale=0.01, size_check=check)
    assert mesh.extents.max() == pytest.approx(9.8)
