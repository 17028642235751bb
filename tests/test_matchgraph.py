"""The predicted match graph (`planner.matchgraph`) and the orbit views that join its parts
(`PlanParams.join_parts`, `pnd-fly plan --no-join`, on by default)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scenes import box_building

from pnd_fly.planner import matchgraph as mg
from pnd_fly.planner.camera import load_camera
from pnd_fly.planner.orientation import R_world_from_cam_from_yaw_pitch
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


def test_parts_count_only_edges_a_third_view_supports():
    # 0-1-2 a triangle, 2-3 a lone edge: view 3 would not register through 2 alone
    e = np.zeros((4, 4), dtype=bool)
    for i, j in [(0, 1), (1, 2), (0, 2), (2, 3)]:
        e[i, j] = e[j, i] = True
    label = mg.parts(e)
    assert label[0] == label[1] == label[2] != label[3]
    e[1, 3] = e[3, 1] = True  # 1 and 2 both match 3 and each other
    assert len(set(mg.parts(e).tolist())) == 1
    assert mg.n_parts(e, np.array([True, True, False, True])) == 3  # without 2: lone edges


def _graph(n: int, pairs: list[tuple[int, int]]) -> np.ndarray:
    e = np.zeros((n, n))
    for i, j in pairs:
        e[i, j] = e[j, i] = 1.0
    return e


def test_bridge_takes_few_pool_views_and_supports_each_step():
    # plan: triangles 0-1-2 and 3-4-5; pool 6-9. Pool 6 matches 2 and 3, pool 7 matches 2, 3
    # and 6: the path 2-6-3 needs 7 as well so that a third view supports each step
    tri = [(0, 1), (1, 2), (0, 2), (3, 4), (4, 5), (3, 5)]
    e = _graph(10, [*tri, (2, 6), (6, 3), (2, 7), (7, 3), (6, 7), (8, 9)])
    e[2, 7] = e[7, 2] = e[7, 3] = e[3, 7] = 0.5  # 7 matches less well than 6 (1.0)
    add = mg.bridge(e, 6)
    assert sorted(add.tolist()) == [6, 7]
    assert mg.n_parts(e >= mg.MIN_SHARE, np.isin(np.arange(10), np.r_[:6, add])) == 1
    # only a lone pool view between them: nothing supports its steps, the parts stay apart
    lone = _graph(10, [*tri, (2, 6), (6, 3)])
    assert (
        mg.n_parts(lone >= mg.MIN_SHARE, np.isin(np.arange(10), np.r_[:6, mg.bridge(lone, 6)])) == 2
    )
    assert mg.bridge(_graph(10, [*tri, (2, 3), (1, 3)]), 6).tolist() == []  # already one part
    assert mg.bridge(_graph(10, [*tri, (8, 9)]), 6).tolist() == []  # no pool path at all


def test_plan_of_a_flat_roofed_box_joins_its_walls_and_roof_with_orbit_views():
    box = box_building((16, 16, 15))
    params = PlanParams()
    vps, summary = plan_viewpoints(box, CAM, params)
    assert summary["match_graph_parts"] > 1  # fronto views of each wall and the roof apart
    assert summary["match_graph_parts_joined"] == 1 and summary["joining_views"] >= 1
    assert summary["selected"] == len(vps)
    joining = [v for v in vps if v.triangle == -1]
    assert len(joining) == summary["joining_views"]
    assert [v.id for v in vps] == list(range(len(vps)))
    plain, s0 = plan_viewpoints(box, CAM, replace(params, join_parts=False))
    assert s0["joining_views"] == 0 and len(plain) == len(vps) - len(joining)
    capped, s1 = plan_viewpoints(box, CAM, replace(params, views=len(plain)))
    assert len(capped) == len(plain) and s1["joining_views"] == summary["joining_views"]


def test_cli_joins_by_default_and_no_join_turns_it_off():
    from pnd_fly.cli import parse_args
    from pnd_fly.commands.plan import params_from_args

    assert params_from_args(parse_args(["plan", "m.ply", "-o", "o"])).join_parts
    off = params_from_args(parse_args(["plan", "m.ply", "-o", "o", "--no-join"]))
    assert not off.join_parts
