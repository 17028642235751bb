"""Near roof (`PlanParams.near_roof`, `pnd-fly plan --near-roof`, on by default): on a building
taller than it is wide, a selected view looking down at it with the ground more than twice as
deep in its image is moved along its optical axis, so the roof fills more of the image."""

from __future__ import annotations

import dataclasses
from dataclasses import replace

import numpy as np
import pytest
import trimesh
from scenes import box_building

from pnd_fly.errors import InputError
from pnd_fly.planner import candidates as cand
from pnd_fly.planner import ground
from pnd_fly.planner import mesh as meshmod
from pnd_fly.planner.camera import load_camera
from pnd_fly.planner.orientation import R_world_from_cam_from_yaw_pitch
from pnd_fly.planner.pipeline import PlanParams, plan_viewpoints
from pnd_fly.planner.raycast import RayCaster

CAM = load_camera("lx3")


def _candidates(pos: np.ndarray, pitch_deg: list[float]) -> cand.Candidates:
    yaw, pitch = np.zeros(len(pos)), np.radians(pitch_deg)
    return cand.Candidates(
        positions=pos,
        R_world_from_cam=R_world_from_cam_from_yaw_pitch(yaw, pitch),
        yaw_rad=yaw,
        pitch_rad=pitch,
        triangle=np.zeros(len(pos), dtype=np.int64),
        distance_m=np.full(len(pos), 20.0),
        n_total=len(pos),
        n_moved=0,
        n_feasible=len(pos),
        dropped={},
    )


def test_a_roof_view_high_over_the_ground_moves_down_its_axis_and_nothing_else_does():
    tall = box_building((12, 12, 50))
    c = _candidates(
        np.array([[0.0, 0, 70], [0.0, 0, 70], [-30.0, 0, 30], [0.0, 0, 53.5]]),
        [-90.0, -45.0, 0.0, -90.0],
    )
    k = np.arange(4)
    out = ground.near_roof(c, k, tall, CAM, RayCaster(tall), 0.0, 3.0, 0.5)
    assert out.positions[0] == pytest.approx([0.0, 0.0, 60.0], abs=0.3)  # 20 -> ~10 m above
    assert out.distance_m[0] == pytest.approx(10.0)
    assert np.array_equal(out.R_world_from_cam, c.R_world_from_cam)  # orientation kept
    assert np.array_equal(out.positions[1:3], c.positions[1:3])  # not looking down
    assert np.array_equal(out.positions[3], c.positions[3])  # 1.75 m would break the margin
    assert np.array_equal(c.positions[0], [0.0, 0.0, 70.0])  # the input is not changed
    # a low building: the ground is less than twice as deep as the roof, nothing moves
    low = box_building((12, 12, 8))
    view = _candidates(np.array([[0.0, 0, 28]]), [-90.0])
    same = ground.near_roof(view, np.arange(1), low, CAM, RayCaster(low), 0.0, 3.0, 0.5)
    assert np.array_equal(same.positions, view.positions)


def test_plan_of_a_tower_flies_its_roof_views_closer_and_keeps_the_margin():
    m, _ = meshmod.validate_mesh(box_building((10, 10, 40)))
    base = PlanParams(gsd_m=0.012)
    plain, s0 = plan_viewpoints(m, CAM, replace(base, near_roof=None))
    near, s1 = plan_viewpoints(m, CAM, base)
    assert s0["moved_closer_for_near_roof"] == 0 and s1["moved_closer_for_near_roof"] >= 1
    p0 = np.array([v.position_local_m for v in plain])
    p1 = np.array([v.position_local_m for v in near])
    assert p1[:, 2].max() < p0[:, 2].max() - 3.0  # the roof grid flies lower
    assert trimesh.proximity.closest_point(m, p1)[1].min() >= base.margin_m
    # a low building keeps every position (near ground applies there instead)
    low, _ = meshmod.validate_mesh(box_building((10, 10, 6)))
    _, s_low = plan_viewpoints(low, CAM, base)
    assert s_low["moved_closer_for_near_roof"] == 0


def test_cli_default_is_on_and_one_turns_it_off():
    from pnd_fly.cli import parse_args
    from pnd_fly.commands.plan import params_from_args

    default = params_from_args(parse_args(["plan", "mesh.ply", "-o", "out"]))
    assert default.near_roof == PlanParams().near_roof == 0.5
    off = params_from_args(parse_args(["plan", "mesh.ply", "-o", "out", "--near-roof", "1"]))
    assert off.near_roof is None
    with pytest.raises(InputError, match="near roof"):
        params_from_args(parse_args(["plan", "m.ply", "-o", "o", "--near-roof", "0"])).validate()
    assert dataclasses.replace(default, near_roof=0.3).validate() is None
