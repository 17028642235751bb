"""Near ground (`PlanParams.far_ground_m`, `pnd-fly plan --far-ground`, on by default): on a
building no taller than it is wide, selected views are pitched down until the image's top edge
meets the ground within the distance; a tower keeps its views' pitch."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scenes import box_building, small_building

from pnd_fly.errors import InputError
from pnd_fly.planner import mesh as meshmod
from pnd_fly.planner.camera import load_camera
from pnd_fly.planner.ground import NEAR_GROUND_MIN_PITCH_DEG
from pnd_fly.planner.orientation import R_world_from_cam_from_yaw_pitch, pitch_for_near_ground
from pnd_fly.planner.pipeline import PlanParams, plan_viewpoints

HALF = math.radians(29.4)


def _reach(pitch: np.ndarray, h: np.ndarray, top_half: float = HALF) -> np.ndarray:
    """Horizontal distance at which the image's top edge (`top_half` above the optical axis)
    meets the ground, `h` below the camera (inf: at or above the horizon)."""
    top = -pitch - top_half
    return np.where(top > 0, h / np.tan(np.maximum(top, 1e-12)), np.inf)


def test_only_views_seeing_far_ground_are_pitched_down_to_the_distance():
    pitch = np.radians([-50.0, -80.0, -10.0, -45.0])
    h = np.array([20.0, 20.0, 20.0, 20.0])
    out = pitch_for_near_ground(pitch, h, HALF, 25.0, math.radians(-90.0))
    assert _reach(pitch[:1], h[:1])[0] > 25.0  # it did see the ground farther away
    assert _reach(out[:1], h[:1])[0] == pytest.approx(25.0)
    assert out[1] == pitch[1]  # its top edge meets the ground at 16 m already
    assert out[2] == pitch[2]  # looking across: the sky beyond, no far ground
    assert out[3] < pitch[3]
    # never below the gimbal's limit
    tight = pitch_for_near_ground(pitch, h, HALF, 1.0, math.radians(-90.0))
    assert tight[0] == pytest.approx(math.radians(-90.0)) and tight.min() >= math.radians(-90.0)
    # a floor above a view's pitch never raises it: views are only ever pitched down
    floor = pitch_for_near_ground(pitch, h, HALF, 1.0, math.radians(-75.0))
    assert floor[0] == pytest.approx(math.radians(-75.0)) and floor[1] == pitch[1]
    assert (floor <= pitch).all()


def test_plan_with_far_ground_keeps_positions_and_bounds_the_ground_in_view():
    m, _ = meshmod.validate_mesh(small_building())
    cam = load_camera("lx3")
    base = PlanParams(gsd_m=0.012)
    plain, s0 = plan_viewpoints(m, cam, replace(base, far_ground_m=None))
    near, s1 = plan_viewpoints(m, cam, replace(base, far_ground_m=12.0))
    assert s0["pitched_down_for_near_ground"] == 0
    changed = sum(
        a.gimbal_pitch_deg != b.gimbal_pitch_deg for a, b in zip(plain, near, strict=True)
    )
    assert s1["pitched_down_for_near_ground"] == changed > 0
    pos = np.array([v.position_local_m for v in near])
    assert np.allclose(pos, [v.position_local_m for v in plain])
    assert [v.yaw_deg for v in near] == pytest.approx([v.yaw_deg for v in plain])
    p0 = np.radians([v.gimbal_pitch_deg for v in plain])
    p1 = np.radians([v.gimbal_pitch_deg for v in near])
    assert (p1 <= p0 + 1e-12).all() and (p1 < p0 - 1e-6).any()
    reach = _reach(p1, pos[:, 2], math.atan2(cam.cy_px, cam.fy_px))  # the ground is at z = 0
    at_limit = p1 <= math.radians(NEAR_GROUND_MIN_PITCH_DEG) + 1e-9  # turned to the floor, or below
    assert (np.isinf(reach) | (reach <= 12.0 + 1e-6) | at_limit).all()  # inf: looks across
    R = np.array([v.R_world_from_cam for v in near])
    assert np.allclose(
        R_world_from_cam_from_yaw_pitch(np.radians([v.yaw_deg for v in near]), p1), R
    )
    with pytest.raises(InputError, match="far ground"):
        PlanParams(far_ground_m=0.0).validate()


def test_a_tower_keeps_its_views_pitch():
    """Taller than wide: the rule does not apply (a tower's roof views are joined to the rest
    of the network through the far ground; turned, they stop registering)."""
    m, _ = meshmod.validate_mesh(box_building((4, 4, 9)))
    cam = load_camera("lx3")
    base = PlanParams(gsd_m=0.012)
    plain, _ = plan_viewpoints(m, cam, replace(base, far_ground_m=None))
    near, summary = plan_viewpoints(m, cam, replace(base, far_ground_m=5.0))
    assert summary["pitched_down_for_near_ground"] == 0
    assert [v.R_world_from_cam for v in near] == [v.R_world_from_cam for v in plain]
    # the same views with the tower's top cut to its width: the rule applies, some are turned
    low, _ = meshmod.validate_mesh(small_building())
    _, s_low = plan_viewpoints(low, cam, replace(base, far_ground_m=5.0))
    assert s_low["pitched_down_for_near_ground"] > 0


def test_cli_default_is_on_and_zero_turns_it_off():
    from pnd_fly.cli import parse_args
    from pnd_fly.commands.plan import params_from_args

    default = params_from_args(parse_args(["plan", "mesh.ply", "-o", "out"]))
    assert default.far_ground_m == PlanParams().far_ground_m == 25.0
    off = params_from_args(parse_args(["plan", "mesh.ply", "-o", "out", "--far-ground", "0"]))
    assert off.far_ground_m is None
    with pytest.raises(InputError, match="far ground"):
        params_from_args(parse_args(["plan", "m.ply", "-o", "o", "--far-ground", "-3"])).validate()
