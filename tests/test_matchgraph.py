"""The predicted match graph (`planner.matchgraph`) and the orbit views that join its parts
(`PlanParams.join_parts`, `pnd-fly plan --no-join`, on by default)."""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import trimesh
from scenes import box_building

from pnd_fly.planner import jobs
from pnd_fly.planner import matchgraph as mg
from pnd_fly.planner.camera import load_camera
from pnd_fly.planner.orientation import R_world_from_cam_from_yaw_pitch, new_poses
from pnd_fly.planner.pipeline import PlanParams, plan_viewpoints
from pnd_fly.planner.raycast import RayCaster

CAM = load_camera("lx3")


def _rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def test_transition_tilt_is_one_for_a_similarity_and_the_singular_value_ratio_otherwise():
    rng = np.random.default_rng(1)
    Ja = rng.normal(size=(200, 2, 2))
    similar = np.stack([2.5 * _rot(t) for t in rng.uniform(0, 6, 200)]) @ Ja
    assert np.allclose(mg.transition_tilt(Ja, similar), 1.0)
    tilted = np.stack([_rot(t) @ np.diag([1.0, math.cos(0.8)]) for t in rng.uniform(0, 6, 200)])
    assert np.allclose(mg.transition_tilt(Ja, tilted @ Ja), 1 / math.cos(0.8))
    Jb = rng.normal(size=(200, 2, 2))
    sv = np.linalg.svd(Jb @ np.linalg.inv(Ja), compute_uv=False)
    tau = mg.transition_tilt(Ja, Jb)
    assert np.allclose(tau, sv[:, 0] / sv[:, 1])
    assert np.array_equal(mg._within_tilt(Ja, Jb, 1.5), tau <= 1.5)
    assert mg.transition_tilt(np.zeros((1, 2, 2)), Jb[:1])[0] == np.inf  # seen edge-on


def test_pair_instances_and_chunks_enumerate_every_pair_sharing_a_triangle_once():
    rng = np.random.default_rng(2)
    tri = np.sort(rng.integers(0, 40, 300))
    a, b = mg._pair_instances(tri)
    brute = {(i, j) for i in range(300) for j in range(i + 1, 300) if tri[i] == tri[j]}
    assert set(zip(a.tolist(), b.tolist(), strict=True)) == brute and len(a) == len(brute)
    chunks = mg._chunks(tri, 50)
    assert chunks[0][0] == 0 and chunks[-1][1] == 300 and len(chunks) > 3
    got = set()
    for e0, e1 in chunks:
        assert e0 == 0 or tri[e0] != tri[e0 - 1]  # on triangle boundaries
        a, b = mg._pair_instances(tri[e0:e1])
        got |= set(zip((a + e0).tolist(), (b + e0).tolist(), strict=True))
    assert got == brute


def _views(yaw_deg: list[float], dist: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Views at `height` looking horizontally at the origin's vertical axis from `dist`."""
    yaw = np.radians(np.asarray(yaw_deg, dtype=float))
    pos = np.column_stack([-dist * np.cos(yaw), -dist * np.sin(yaw), np.full(len(yaw), height)])
    return pos, R_world_from_cam_from_yaw_pitch(yaw, np.zeros(len(yaw)))


def _shares(mesh, pos, R):
    surface = mg.Surface.of(mesh, 0.0)
    d = CAM.distance_for_gsd(0.008)
    pairs = mg.surface_pairs(RayCaster(mesh), surface, pos, R, CAM, d)
    return mg.match_shares(pairs, surface, R, CAM)


def test_fronto_views_of_one_wall_match_and_views_of_two_walls_do_not():
    box = box_building((16, 16, 15))
    # two views of the -x wall (yaw 0, one shifted along it) and one of the -y wall (yaw 90)
    pos, R = _views([0.0, 0.0, 90.0], 27.5, 7.5)
    pos[1, 1] += 5.0
    s = _shares(box, pos, R)
    assert np.allclose(s, s.T) and np.all(np.diag(s) == 0)
    assert s[0, 1] > 2 * mg.MIN_SHARE  # same wall, both fronto: a similarity, whatever the shift
    assert s[0, 2] < 0.2 * mg.MIN_SHARE and s[1, 2] < 0.2 * mg.MIN_SHARE
    # turned by 20 deg the -x wall is still matched, by 60 deg (tilt 2 and more) no longer
    pos3, R3 = _views([0.0, 20.0, 60.0], 27.5, 7.5)
    s3 = _shares(box, pos3, R3)
    assert s3[0, 1] >= mg.MIN_SHARE and s3[0, 2] < 0.2 * mg.MIN_SHARE


def _graph(n: int, pairs: list[tuple[int, int]]) -> np.ndarray:
    e = np.zeros((n, n))
    for i, j in pairs:
        e[i, j] = e[j, i] = 1.0
    return e


MAIN = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]  # views 0-3, all matching
SIDE = [(4, 5), (4, 6), (5, 6)]  # views 4-6


def test_parts_are_the_components_largest_first():
    label = mg.parts(_graph(9, [*MAIN, *SIDE]))
    assert label[:4].tolist() == [0] * 4 and label[4:7].tolist() == [1] * 3
    assert set(label[7:].tolist()) == {2, 3}  # single views
    some = np.arange(9) < 7
    assert mg.n_parts(_graph(9, [*MAIN, *SIDE]), some) == 2
    assert mg.parts(_graph(9, [*MAIN, *SIDE]), some)[7:].tolist() == [-1, -1]
    assert mg.n_parts(_graph(9, [*MAIN, *SIDE, (3, 4)]), some) == 1


def test_bridge_joins_parts_through_few_pool_views_with_a_straddling_one_per_step():
    # plan 0-6; pool 7-10: 7 matches 2 and 4 (the path 2-7-4), 8 matches 2, 7 and 4 (a view
    # that matches both ends of the step 2-7, which no plan view does), 9 matches 8 only
    path = [(2, 7), (7, 4)]
    e = _graph(11, [*MAIN, *SIDE, *path, (8, 2), (8, 7), (8, 4), (9, 8)])
    assert mg.bridge(e, 7).tolist() == [7, 8]
    assert mg.bridge(_graph(11, [*MAIN, *SIDE, *path]), 7).tolist() == [7]  # no support to add
    assert mg.bridge(_graph(11, [*MAIN, *SIDE, (3, 4)]), 7).tolist() == []  # one part already
    assert mg.bridge(_graph(11, [*MAIN, *SIDE, (9, 10)]), 7).tolist() == []  # no pool path


def _links(obs_cams: list[int], matched: list[tuple[int, int]], px: float = 0.1) -> mg.Links:
    """Links of observations (one per entry of `obs_cams`, each covering `px` of an image of
    1 pixel) and the matched observation pairs `matched`."""
    a, b = np.array(matched, dtype=np.int32).T
    n = len(obs_cams)
    return mg.Links(np.array(obs_cams), np.full(n, px), a, b, np.arange(n))


# observations 0-2 of views 0-2 at one triangle, all matched (a 3D point); view 3's only
# observation 3 matches view 2's observation 4 of another triangle that no other view sees
CHAIN = _links([0, 1, 2, 3, 2], [(0, 1), (0, 2), (1, 2), (3, 4)])


def test_a_view_registers_through_triangulated_points_not_through_a_lone_match():
    shares = _graph(4, [(0, 1), (0, 2), (1, 2), (2, 3)]) * 0.1
    reg = mg.registered(CHAIN, shares, np.ones(4, dtype=bool), 1.0)
    assert reg.registered.tolist() == [True, True, True, False]  # 3 matches 2, untriangulated
    # a view 4 that also sees the second triangle (observation 5) triangulates it: 3 registers
    both = _links([0, 1, 2, 3, 2, 4, 4], [(0, 1), (0, 2), (1, 2), (3, 4), (3, 5), (4, 5), (2, 6)])
    shares5 = _graph(5, [(0, 1), (0, 2), (1, 2), (2, 3), (3, 4), (2, 4)]) * 0.1
    members = np.arange(5) < 4
    assert mg.registered(both, shares5, members, 1.0).registered.tolist() == [1, 1, 1, 0, 0]
    net, n_registered = mg.reinforce(both, shares5, 4, members, 1.0)
    assert net.tolist() == [True] * 5 and n_registered == 5  # the pool view 4 lets view 3 in
    assert mg.registered(both, shares5, net, 1.0).registered.all()
    useless = _links([0, 1, 2, 3, 2, 4], [(0, 1), (0, 2), (1, 2), (3, 4), (2, 5)])
    net, n_registered = mg.reinforce(useless, shares5, 4, members, 1.0)
    assert net.tolist() == [1, 1, 1, 1, 0] and n_registered == 3  # 4 dropped: it lets none in


def test_plan_of_a_flat_roofed_box_joins_its_walls_and_roof_with_orbit_views():
    box = box_building((16, 16, 15))
    params = PlanParams(skeleton_overlap=None)  # the paper's selection (the skeleton joins it)
    vps, summary = plan_viewpoints(box, CAM, params)
    assert summary["match_graph_parts"] > 1  # fronto views of each wall and the roof apart
    assert summary["match_graph_parts_joined"] == 1 and summary["joining_views"] >= 1
    assert summary["selected"] == len(vps) == summary["predicted_registered"]
    assert summary["predicted_registered_unjoined"] < len(vps) - summary["joining_views"]
    joining = [v for v in vps if v.triangle == -1]
    assert len(joining) == summary["joining_views"]
    assert [v.id for v in vps] == list(range(len(vps)))
    plain, s0 = plan_viewpoints(box, CAM, replace(params, join_parts=False))
    assert s0["joining_views"] == 0 and len(plain) == len(vps) - len(joining)
    capped, s1 = plan_viewpoints(box, CAM, replace(params, views=len(plain)))
    assert len(capped) == len(plain) and s1["joining_views"] == summary["joining_views"]


def test_join_leaves_the_plan_as_is_when_no_orbit_fits_the_mesh():
    # a lone vertical wall (its footprint a line: no orbit) seen from its two sides: two parts
    wall = trimesh.Trimesh([[-5, 0, 0], [5, 0, 0], [5, 0, 8], [-5, 0, 8]], [[0, 1, 2], [0, 2, 3]])
    wall = trimesh.util.concatenate([wall, trimesh.Trimesh(wall.vertices, wall.faces[:, ::-1])])
    pos, R = _views([90.0, -90.0], 20.0, 4.0)
    joined = mg.join(wall, RayCaster(wall), CAM, pos, R, 0.0, (0.008, 3.0, 2.0, 0.7, False))
    assert joined.parts_before == joined.parts_after == 2
    assert len(joined.positions_local_m) == 0


ORBIT = (0.008, 3.0, 2.0, 0.7, False)  # gsd, margin, min height, front overlap, rim


def test_join_is_per_building_each_with_its_own_orbit_clear_of_the_others():
    box = box_building((16, 16, 15))
    # two views of the -x wall and two of the -y wall: two parts, joined round the corner
    pos, R = _views([0.0, 0.0, 90.0, 90.0], 27.5, 7.5)
    pos[1, 1] += 5.0
    pos[3, 0] += 5.0
    alone = mg.join(box, RayCaster(box), CAM, pos, R, 0.0, ORBIT)
    assert alone.parts_before == 2 and alone.parts_after == 1
    assert len(alone.positions_local_m) >= 1
    d = CAM.distance_for_gsd(0.008)
    for shift in (45.0, 36.5):  # 29 m and 20.5 m apart: two buildings (> d = 19.5 m)
        scene = trimesh.util.concatenate([box, box.copy().apply_translation((shift, 0, 0))])
        pos2 = np.concatenate([pos, pos + np.array([shift, 0.0, 0.0])])
        R2 = np.concatenate([R, R])
        caster = RayCaster(scene)
        groups = jobs.independent_groups(scene, d)
        assert len(groups) == 2
        of = mg.building_of_views(scene, caster, groups, pos2, R2, d)
        assert of.tolist() == [0] * 4 + [1] * 4
        joined = mg.join(scene, caster, CAM, pos2, R2, 0.0, ORBIT)
        assert joined.parts_before == 4 and joined.parts_after == 2
        clear = trimesh.proximity.closest_point(scene, joined.positions_local_m)[1]
        assert clear.min() >= ORBIT[1]
    # at 20.5 m the first box's orbit passes 1 m from the second: those views are left out
    pool, _ = mg.orbit_pool(box, CAM, ORBIT)
    kept, _ = mg.orbit_pool(box, CAM, ORBIT, scene)
    assert 0 < len(kept) < len(pool)
    assert trimesh.proximity.closest_point(scene, kept)[1].min() >= ORBIT[1]
    assert trimesh.proximity.closest_point(scene, pool)[1].min() < ORBIT[1]
    near = trimesh.util.concatenate([box, box.copy().apply_translation((30.0, 0, 0))])
    assert len(jobs.independent_groups(near, d)) == 1  # 14 m apart: one building, one orbit


def test_cli_joins_by_default_and_no_join_turns_it_off():
    from pnd_fly.cli import parse_args
    from pnd_fly.commands.plan import params_from_args

    assert params_from_args(parse_args(["plan", "m.ply", "-o", "o"])).join_parts
    off = params_from_args(parse_args(["plan", "m.ply", "-o", "o", "--no-join"]))
    assert not off.join_parts


def test_new_poses_drops_only_a_repeat_of_a_taken_pose():
    pos, R = _views([0.0, 0.0, 90.0], 27.5, 7.5)
    pos[1, 1] += 5.0
    taken = (pos[:1] + np.array([0.2, 0.0, 0.1]), R[:1])  # 0.22 m from view 0, same axis
    kept, kept_R = new_poses((pos, R), taken)
    assert np.allclose(kept, pos[1:]) and np.allclose(kept_R, R[1:])
    turned = R_world_from_cam_from_yaw_pitch(np.array([math.radians(30.0)]), np.zeros(1))
    assert len(new_poses((pos, R), (pos[:1], turned))[0]) == 3  # same place, other axis
    assert (
        len(new_poses((pos, R), (pos[:1] + np.array([1.0, 0.0, 0.0]), R[:1]))[0]) == 3
    )  # 1 m away
    assert len(new_poses((pos, R), (np.zeros((0, 3)), np.zeros((0, 3, 3))))[0]) == 3


def test_no_default_plan_repeats_a_pose_of_its_own():
    # the courtyard's skeleton and join pool are orbits of one building: a ring station of
    # both once came back as a joining view, a second image from one pose (no baseline)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from buildings import BUILDINGS

    vps, summary = plan_viewpoints(BUILDINGS["courtyard"](), CAM, PlanParams())
    assert summary["joining_views"] >= 1
    pos = np.array([v.position_local_m for v in vps])
    R = np.array([v.R_world_from_cam for v in vps])
    for k in range(1, len(pos)):
        assert len(new_poses((pos[k:], R[k:]), (pos[:k], R[:k]))[0]) == len(pos) - k
