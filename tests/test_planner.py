"""Planner: known answers per stage and an integration test on a small building."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scenes import gabled_house, small_building

from pnd_fly.actions.plan import plan_to_dir
from pnd_fly.errors import MeshError
from pnd_fly.planner import candidates, clustering, uncertainty, visibility
from pnd_fly.planner import mesh as meshmod
from pnd_fly.planner.camera import Camera, load_camera
from pnd_fly.planner.orientation import (
    R_world_from_cam_from_yaw_pitch,
    look_at,
    yaw_pitch_from_R,
)
from pnd_fly.planner.pipeline import PlanParams
from pnd_fly.planner.raycast import RayCaster
from pnd_fly.planner.selection import select_views
from pnd_fly.planner.viewpoints import ViewpointSet


def test_distance_from_gsd_matches_paper():
    cam = load_camera("lx3")
    # d = s * f / p with p = 36 mm / 3648 px: 0.008 * 24 / (36 / 3648) = 19.456 m (paper: ~20 m)
    assert cam.distance_for_gsd(0.008) == pytest.approx(0.008 * 24 / (36 / 3648))
    assert cam.K()[0, 2] == 3648 / 2


def test_subdivision_respects_edge_bound_and_keeps_surface():
    m, _ = meshmod.validate_mesh(small_building())
    sub, source = meshmod.subdivide(m, 0.4)
    assert sub.edges_unique_length.max() <= 0.4 + 1e-9
    assert sub.area == pytest.approx(m.area)
    assert np.allclose(sub.face_normals, m.face_normals[source], atol=1e-9)
    assert sub.is_winding_consistent


def test_inward_normals_are_flipped_and_bad_meshes_refused(tmp_path):
    m = small_building()
    m.invert()
    fixed, report = meshmod.validate_mesh(m)
    assert report.components_flipped == 1
    centre = fixed.triangles_center.mean(axis=0)
    assert (
        np.mean(np.einsum("ij,ij->i", fixed.face_normals, fixed.triangles_center - centre) > 0)
        > 0.99
    )
    bad = small_building()
    v = bad.vertices.copy()
    v[0, 0] = np.nan
    with pytest.raises(MeshError, match="NaN"):
        meshmod.validate_mesh(trimesh.Trimesh(v, bad.faces, process=False))
    with pytest.raises(MeshError, match="millimetres"):
        meshmod.validate_mesh(small_building(), scale=1000.0)
    with pytest.raises(MeshError, match="origin"):
        far = small_building()
        far.apply_translation((500_000.0, 5_200_000.0, 0))
        meshmod.validate_mesh(far)
    (tmp_path / "empty.obj").write_text("# nothing\n")
    with pytest.raises(MeshError):
        meshmod.load_mesh(tmp_path / "empty.obj")


def test_visibility_blocked_by_occluder():
    wall = trimesh.creation.box(extents=(0.2, 10, 10))  # occluder at x = 5
    wall.apply_translation((5, 0, 0))
    cam = load_camera("lx3")
    point = np.array([[0.0, 0.0, 0.0], [0.0, 8.0, 0.0]])
    normal = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    C = np.array([[10.0, 0.0, 0.0], [10.0, 8.0, 0.0]])
    R = look_at(C, point)
    pairs = visibility.visible_pairs(RayCaster(wall), point, normal, C, R, cam, np.radians(40), 1.0)
    seen = set(zip(pairs.cam.tolist(), pairs.tri.tolist(), strict=True))
    assert (0, 0) not in seen  # behind the wall
    assert (1, 1) in seen  # beside it
    assert (0, 1) not in seen  # outside the frustum of camera 0? no: too oblique
    assert pairs.angle_rad[pairs.tri == 1][0] == pytest.approx(0.0, abs=1e-6)


def test_yaw_and_pitch_come_back_from_the_rotation_even_for_vertical_views():
    yaw = np.array([0.3, -2.0, 1.1, 3.0, -0.7])
    pitch = np.array([0.2, -np.pi / 2, -np.pi / 2, np.pi / 2, -0.4])  # nadir, zenith included
    yaw_back, pitch_back = yaw_pitch_from_R(R_world_from_cam_from_yaw_pitch(yaw, pitch))
    assert np.allclose(pitch_back, pitch)
    assert np.allclose(np.angle(np.exp(1j * (yaw_back - yaw))), 0.0, atol=1e-9)


def test_bin_assignment():
    b = clustering.bin_index(
        np.radians([0, 9.99, 10, 25, 39.9, 40]), np.radians(10), np.radians(40)
    )
    assert b.tolist() == [0, 0, 1, 2, 3, 3]


def test_e_optimality_smaller_for_wide_baseline():
    cam = load_camera("lx3")
    X = np.zeros(3)

    def phi(baseline_deg: float) -> float:
        a = np.radians(baseline_deg / 2)
        C = 20 * np.array([[np.sin(a), 0, np.cos(a)], [-np.sin(a), 0, np.cos(a)]])
        R = look_at(C, np.zeros((2, 3)))
        Xc = np.einsum("pi,pij->pj", X - C, R)
        a0, a1 = uncertainty.projection_jacobian_rows(
            R, Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2], Xc[:, 2], cam.fx_px, cam.fy_px
        )
        info = uncertainty.information_sum(a0, a1, np.zeros(2, dtype=int), 1)
        return float(uncertainty.e_optimality(info)[0])

    assert phi(90) < phi(5)
    assert np.isfinite(phi(5))
    # one camera: cannot triangulate
    assert np.isinf(uncertainty.e_optimality(np.zeros((1, 3, 3)))[0])


def test_histogram_update_removes_the_bin_of_the_chosen_camera():
    # triangle 0 at the origin facing +x; cams 0 and 1 in bin 0, cam 2 in bin 2 of its histogram
    cam = Camera("t", 1000, 1000, 10.0, 0.01, 1000.0, 1000.0, 500.0, 500.0)
    centres = np.array([[0.0, 0.0, 0.0], [0.0, 5.0, 0.0]])
    angles = np.radians([2.0, 5.0, 25.0])
    positions = 20.0 * np.stack([np.cos(angles), np.sin(angles), np.zeros(3)], axis=1)
    pairs = visibility.Pairs(
        cam=np.array([0, 1, 2, 0], dtype=np.int32),
        tri=np.array([0, 0, 0, 1], dtype=np.int32),
        cos_angle=np.cos(np.radians([2.0, 5.0, 25.0, 3.0])).astype(np.float32),
        u_px=np.full(4, 500.0, dtype=np.float32),
        v_px=np.full(4, 500.0, dtype=np.float32),
        depth_m=np.full(4, 20.0, dtype=np.float32),
    )
    h = clustering.Histograms.build(pairs, centres, positions, cam, np.radians(10), np.radians(40))
    assert h.bins_mask.tolist() == [0b101, 0b001]
    R = look_at(positions, np.zeros((3, 3)))
    sel = select_views(h, R, cam, target=1.0, overlap_threshold=0.0, min_shared=1)
    # cam 0 first (support 2); its update removes cam 1 from bin 0, so cam 2 comes next, never cam 1
    assert sel.selected.tolist() == [0, 2]
    assert sel.reconstructed[0] == 1  # condition 1: both bins covered


def test_candidates_respect_margin_height_and_gimbal():
    m, _ = meshmod.validate_mesh(small_building())
    sub, _ = meshmod.subdivide(m, 0.8)
    cam = load_camera("lx3")
    c = candidates.place_candidates(RayCaster(m), sub, cam, 10.0, 3.0, 0.0, 2.0)
    assert len(c) > 0
    d, _, _ = trimesh.proximity.closest_point(m, c.positions)
    dist = np.linalg.norm(d - c.positions, axis=1)
    assert dist.min() >= 3.0
    assert c.positions[:, 2].min() >= 2.0
    pitch = np.degrees(c.pitch_rad)
    assert pitch.min() >= -90 - 1e-9 and pitch.max() <= 30 + 1e-9


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    out = tmp_path_factory.mktemp("plan")
    mesh_path = out / "building.ply"
    small_building().export(mesh_path)
    params = PlanParams(r=50, gsd_m=0.008 * 1.5)
    vset, mission = plan_to_dir(mesh_path, out / "mission", load_camera("lx3"), params)
    return out, vset, mission


def test_integration_small_building(planned):
    out, vset, mission = planned
    s = vset.summary
    assert s["reconstructed_pct"] >= 95.0
    assert s["selected"] == len(vset.viewpoints) > 1
    assert s["min_overlap_with_earlier"] > 0.3 - 1e-9
    mesh = trimesh.load(out / "mission" / "mesh.ply")
    pos = vset.positions_local_m()
    closest, _, _ = trimesh.proximity.closest_point(mesh, pos)
    assert np.linalg.norm(closest - pos, axis=1).min() >= 3.0
    assert pos[:, 2].min() >= 2.0
    for v in vset.viewpoints:
        assert -90 <= v.gimbal_pitch_deg <= 30
        R = np.array(v.R_world_from_cam)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-6)
        assert v.lat_deg is not None and v.heading_deg is not None
        assert R[2, 0] == pytest.approx(0.0, abs=1e-6)  # zero roll: camera x axis horizontal
    again = ViewpointSet.load(out / "mission" / "viewpoints.json")
    assert again.positions_local_m() == pytest.approx(pos, abs=1e-3)
    assert mission is not None and len(mission.sorties) >= 1


def test_plan_is_deterministic(planned, tmp_path):
    out, vset, _ = planned
    params = PlanParams(r=50, gsd_m=0.008 * 1.5)
    again, _ = plan_to_dir(
        out / "building.ply", tmp_path / "m", load_camera("lx3"), params, build_path=False
    )
    assert [v.triangle for v in again.viewpoints] == [v.triangle for v in vset.viewpoints]


def test_cli_bad_mesh_is_one_line_exit_2(tmp_path):
    bad = tmp_path / "broken.obj"
    bad.write_text("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n")
    r = subprocess.run(
        [sys.executable, "-m", "pnd_fly.cli", "plan", str(bad), "-o", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "broken.obj" in r.stderr
    assert not (tmp_path / "o" / "viewpoints.json").exists()


def test_cli_plan_json_summary(tmp_path):
    mesh_path = tmp_path / "b.ply"
    small_building().export(mesh_path)
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "pnd_fly.cli",
            "plan",
            str(mesh_path),
            "-o",
            str(tmp_path / "o"),
            "--gsd",
            "0.012",
            "--json",
            "--no-path",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["selected"] > 1 and summary["feasible"] <= summary["candidates"]
    data = json.loads(Path(tmp_path / "o" / "viewpoints.json").read_text())
    assert data["format"] == "pnd-fly-viewpoints" and data["version"] == 1
    assert set(data["camera"]["intrinsics"]) == {"fx_px", "fy_px", "cx_px", "cy_px"}


@pytest.mark.parametrize("ext", ["obj", "stl", "glb", "off", "ply"])
def test_mesh_formats_load_the_same_surface(tmp_path, ext):
    path = tmp_path / f"b.{ext}"
    small_building().export(path)
    m, report = meshmod.load_mesh(path)
    assert m.area == pytest.approx(small_building().area, rel=1e-6)
    assert report.components_flipped == 0


def test_gltf_is_read_y_up_and_other_formats_as_told(tmp_path):
    z_up = gabled_house()  # 8 x 6 x 6 m, ridge along x
    y_up = z_up.copy()
    y_up.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, (1, 0, 0)))
    y_up.export(tmp_path / "b.glb")
    y_up.export(tmp_path / "b.obj")
    want, _ = meshmod.validate_mesh(z_up)
    for path, up in ((tmp_path / "b.glb", "auto"), (tmp_path / "b.obj", "y")):
        m, report = meshmod.load_mesh(path, up=up)
        assert report.up_axis == "y" and report.components_flipped == 0
        np.testing.assert_allclose(m.bounds, want.bounds, atol=1e-6)
        nz = m.face_normals[:, 2]
        assert nz.min() > -0.5 and nz.max() > 0.5  # the roof faces up, no face down (no floor)
    for path, up in ((tmp_path / "b.obj", "auto"), (tmp_path / "b.glb", "z")):
        m, report = meshmod.load_mesh(path, up=up)  # as the file says: lying on its side
        assert report.up_axis == "z"
        np.testing.assert_allclose(m.extents, y_up.extents, atol=1e-6)
    with pytest.raises(ValueError, match="up must be one of"):
        meshmod.load_mesh(tmp_path / "b.obj", up="x")


def test_terrain_around_the_building_is_reported(caplog):
    house = gabled_house()
    terrain = trimesh.Trimesh(
        [(-20, -20, 0), (28, -20, 0), (28, 26, 0), (-20, 26, 0)], [(0, 1, 2), (0, 2, 3)]
    )  # a DSM's ground around the house, facing up
    _, alone = meshmod.validate_mesh(house)
    assert alone.ground_level_pct == 0.0
    with caplog.at_level("WARNING"):
        _, report = meshmod.validate_mesh(trimesh.util.concatenate([house, terrain]), "dsm.ply")
    assert report.ground_level_pct > 80
    assert "dsm.ply" in caplog.text and "crop the mesh to the building" in caplog.text


def test_two_buildings_get_two_image_blocks():
    a = small_building()
    b = small_building()
    b.apply_translation((80.0, 0, 0))  # far beyond any camera's overlap with the first
    m, _ = meshmod.validate_mesh(trimesh.util.concatenate([a, b]))
    from pnd_fly.planner.pipeline import plan_viewpoints

    # the paper's selection (no skeleton, whose orbits would open the blocks themselves)
    params = PlanParams(gsd_m=0.012, skeleton_overlap=None)
    vps, summary = plan_viewpoints(m, load_camera("lx3"), params)
    assert summary["image_blocks"] == 2
    assert summary["reconstructed_pct"] >= 95.0
    xs = np.array([v.position_local_m[0] for v in vps])
    assert (xs < 40).any() and (xs > 40).any()
    _, single = plan_viewpoints(m, load_camera("lx3"), replace(params, new_blocks=False))
    assert single["image_blocks"] == 1 and single["reconstructed_pct"] < 60.0


def test_memory_guard_refuses_with_advice():
    from pnd_fly.errors import PlanningError

    m, _ = meshmod.validate_mesh(small_building())
    sub, _ = meshmod.subdivide(m, 0.8)
    cam = load_camera("lx3")
    c = candidates.place_candidates(RayCaster(m), sub, cam, 10.0, 3.0, 0.0, 2.0)
    with pytest.raises(PlanningError, match="--r"):
        visibility.visible_pairs(
            RayCaster(m),
            sub.triangles_center,
            sub.face_normals,
            c.positions,
            c.R_world_from_cam,
            cam,
            np.radians(40),
            1.0,
            max_pairs=10,
        )


def test_seeded_selection_starts_with_the_orbit_and_fills_the_rest():
    """--skeleton: the orbit's views first (triangle -1), then the paper's choice adds views
    until the raised target is met; every view keeps the margin and the minimum height (near
    ground off: it would pitch the orbit's views down too)."""
    from pnd_fly.planner.orbit import plan_orbit_layout
    from pnd_fly.planner.pipeline import plan_viewpoints

    m, _ = meshmod.validate_mesh(small_building())
    cam = load_camera("lx3")
    params = PlanParams(
        gsd_m=0.012, skeleton_overlap=0.3, target=0.999, far_ground_m=None, join_parts=False
    )
    vps, summary = plan_viewpoints(m, cam, params)
    ring = plan_orbit_layout(m, cam, 0.012, 3.0, 2.0, 0.3)
    k = len(ring.positions_local_m)
    assert summary["skeleton_views"] == k
    pos = np.array([v.position_local_m for v in vps])
    assert np.allclose(pos[:k], ring.positions_local_m)
    assert [v.triangle for v in vps[:k]] == [-1] * k
    assert all(v.triangle >= 0 for v in vps[k:]) and len(vps) > k
    assert all(np.isfinite(v.distance_m) and v.distance_m > 3.0 for v in vps)
    R = np.array([v.R_world_from_cam for v in vps[:k]])
    assert np.allclose(R, ring.R_world_from_cam)
    # yaw and pitch of the skeleton's views agree with their orientation (nadir views too)
    from pnd_fly.planner.orientation import R_world_from_cam_from_yaw_pitch

    yaw = np.radians([v.yaw_deg for v in vps[:k]])
    pitch = np.radians([v.gimbal_pitch_deg for v in vps[:k]])
    assert np.allclose(R_world_from_cam_from_yaw_pitch(yaw, pitch), R, atol=1e-6)
    with pytest.raises(Exception, match="skeleton overlap"):
        PlanParams(skeleton_overlap=1.0).validate()


def test_default_plan_is_seeded_with_each_buildings_own_orbit():
    """By default each building of a job gets its own orbit first (not one ring round the
    group): two houses 45 m apart (a 39 m gap: closer than twice the viewing distance, 29 m,
    so one job, farther than it, so two buildings) get the two houses' orbits, none inside the
    other's margin; `skeleton_overlap=None` (`--no-skeleton`) is the paper's selection."""
    from pnd_fly.planner.orbit import plan_orbit_layout
    from pnd_fly.planner.pipeline import plan_viewpoints

    a = small_building()
    b = small_building()
    b.apply_translation((45.0, 0, 0))
    m, _ = meshmod.validate_mesh(trimesh.util.concatenate([a, b]))
    cam = load_camera("lx3")
    params = PlanParams(gsd_m=0.012, join_parts=False)
    assert params.skeleton_overlap == 0.1
    vps, summary = plan_viewpoints(m, cam, params)
    assert summary.get("independent_jobs") in (None, 1)
    one = plan_orbit_layout(a, cam, 0.012, 3.0, 2.0, 0.1).positions_local_m
    both = np.concatenate([one, one + np.array([45.0, 0.0, 0.0])])
    k = summary["skeleton_views"]
    assert k == len(both)
    ring = np.array([v.position_local_m for v in vps[:k]])
    assert [v.triangle for v in vps[:k]] == [-1] * k
    gap = np.linalg.norm(ring[:, None, :] - both[None, :, :], axis=2)
    assert gap.min(axis=1).max() < 1e-6 and gap.min(axis=0).max() < 1e-6
    assert trimesh.proximity.closest_point(m, ring)[1].min() >= 3.0 - 1e-6
    assert summary["reconstructed_pct"] >= 95.0
    _, paper = plan_viewpoints(m, cam, replace(params, skeleton_overlap=None))
    assert paper["skeleton_views"] == 0
