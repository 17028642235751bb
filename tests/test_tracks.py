"""Track fill (`planner.tracks`, `PlanParams.fill_views`, `pnd-fly plan --fill-views N`): orbit
views added where the selected views' predicted feature tracks are short."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import trimesh
from scenes import box_building

from pnd_fly.errors import InputError
from pnd_fly.planner import matchgraph as mg
from pnd_fly.planner import tracks
from pnd_fly.planner.camera import load_camera
from pnd_fly.planner.pipeline import PlanParams, plan_viewpoints
from pnd_fly.planner.raycast import RayCaster

CAM = load_camera("lx3")


def test_gains_count_a_track_of_three_whole_and_one_link_half():
    # one triangle (area 2) seen by views 0..3; links 0-1, 1-2, and 3 linked to nothing
    found = mg.Links(np.arange(4), np.ones(4), np.array([0, 1]), np.array([1, 2]), np.zeros(4))
    t = tracks._Tracks(found, 4, 1)
    area = np.array([2.0])
    t.selected[0] = True
    assert t.gains(area).tolist() == [0.0, 1.0, 0.0, 0.0]  # 1 links to 0: half the area
    assert t.tracked(area) == 0.0
    t.selected[1] = True
    assert t.gains(area).tolist() == [0.0, 0.0, 1.0, 0.0]  # 2 makes 1's links two: the rest
    t.selected[2] = True
    assert t.tracked(area) == 1.0 and not t.gains(area).any()


def _parapet_tower() -> trimesh.Trimesh:
    """A 10 x 10 x 16 m tower whose flat roof is ringed by a 1.2 m parapet 0.5 m thick, no
    floor."""
    solid = trimesh.boolean.difference(
        [
            trimesh.creation.box(extents=(10, 10, 17.2)),
            trimesh.creation.box(extents=(9, 9, 2)).apply_translation((0, 0, 8.6)),
        ],
        engine="manifold",
    ).apply_translation((0, 0, 8.6))
    solid.update_faces(
        ~((solid.face_normals[:, 2] < -0.99) & (solid.triangles_center[:, 2] < 1e-6))
    )
    solid.remove_unreferenced_vertices()
    return solid


def test_fill_adds_orbit_views_that_lengthen_the_tracks_within_the_view_cap():
    tower = _parapet_tower()
    params = PlanParams(gsd_m=0.012, views=30)
    plain, s0 = plan_viewpoints(tower, CAM, params)
    vps, s1 = plan_viewpoints(tower, CAM, replace(params, fill_views=6))
    assert "track_fill_views" not in s0
    assert 1 <= s1["track_fill_views"] <= 6
    assert s1["tracked_pct"] > s1["tracked_pct_before_fill"]
    assert len(vps) <= 30 and s1["selected"] == len(vps)
    n_selected = len(vps) - s1["joining_views"] - s1["track_fill_views"]
    filled = vps[n_selected : n_selected + s1["track_fill_views"]]
    assert all(v.triangle == -1 for v in filled)  # orbit views, not candidates
    pool, _ = mg.orbit_pool(tower, CAM, (0.012, 3.0, 2.0, tracks.POOL_OVERLAP, False))
    at = np.array([v.position_local_m for v in filled])
    assert np.abs(pool[None, :, :] - at[:, None, :]).max(axis=2).min(axis=1).max() < 1e-9
    kept = [v.position_local_m for v in vps[:n_selected]]
    assert kept == [v.position_local_m for v in plain[: len(kept)]]  # the selection's first


def test_fill_views_are_checked():
    with pytest.raises(InputError, match="fill views"):
        PlanParams(fill_views=-1).validate()
    with pytest.raises(InputError, match="fewer than views"):
        PlanParams(views=10, fill_views=10).validate()


def test_cli_fill_views_is_off_by_default():
    from pnd_fly.cli import parse_args
    from pnd_fly.commands.plan import params_from_args

    assert params_from_args(parse_args(["plan", "m.ply", "-o", "o"])).fill_views == 0
    on = params_from_args(parse_args(["plan", "m.ply", "-o", "o", "--fill-views", "8"]))
    assert on.fill_views == 8


def test_fill_adds_nothing_where_every_triangle_is_tracked():
    box = box_building((8, 8, 6))  # its orbit tracks all of it
    pool = mg.orbit_pool(box, CAM, (0.012, 3.0, 2.0, tracks.POOL_OVERLAP, False))
    got = tracks.fill(box, RayCaster(box), CAM, pool, pool, CAM.distance_for_gsd(0.012), 5)
    assert got.added.size == 0 and got.tracked_before == got.tracked_after == 1.0


def test_a_fill_that_adds_fewer_views_leaves_the_cap_to_the_selection():
    block = box_building((16, 16, 15))  # its seeded orbit already tracks all of it
    params = PlanParams(gsd_m=0.012, views=30, target=1.0)  # the selection alone fills 30
    vps, s = plan_viewpoints(block, CAM, replace(params, fill_views=25))
    assert s["track_fill_views"] < 25
    assert len(vps) == 30
