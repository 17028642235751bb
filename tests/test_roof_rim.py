"""Roof rim (quality option `--rim`, README "Roof rim"): a building taller than it is wide has
its roof seen from stations just outside the roof's edge, not from the orbit's top ring and
roof grid."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import trimesh
from scenes import box_building

from pnd_fly.examples import tower
from pnd_fly.planner import mesh as meshmod
from pnd_fly.planner import orbit
from pnd_fly.planner.camera import load_camera
from pnd_fly.planner.orientation import yaw_pitch_from_look
from pnd_fly.planner.pipeline import PlanParams, plan_viewpoints

CAM = load_camera("lx3")


def test_rim_stations_ring_the_roof_edge_look_in_and_down_and_keep_the_margin():
    mesh = tower()
    pos, R = orbit.rim_layout(mesh, CAM, 3.0)
    top = float(mesh.bounds[1, 2])
    assert len(pos) >= 12
    assert pos[:, 2] == pytest.approx(top + 3.0 + orbit.RIM_ABOVE_M)
    assert trimesh.proximity.closest_point(mesh, pos)[1].min() >= 3.0
    # on the hull offset by RIM_OUT_M: within ~1 m outside the footprint's bounding box
    lo, hi = mesh.bounds[0, :2], mesh.bounds[1, :2]
    outside = np.maximum(lo - pos[:, :2], pos[:, :2] - hi).max(axis=1)
    assert outside.max() <= orbit.RIM_OUT_M + 1e-6 and outside.min() > 0.0
    # neighbours at most RIM_SPACING_M apart (the whole ring covered)
    gaps = np.linalg.norm(pos[:, :2] - np.roll(pos[:, :2], 1, axis=0), axis=1)
    assert gaps.max() <= orbit.RIM_SPACING_M + 1e-6
    _, pitch = yaw_pitch_from_look(R[:, :, 2])
    assert np.degrees(pitch) == pytest.approx(orbit.RIM_PITCH_DEG)
    inward = mesh.bounds[:, :2].mean(axis=0) - pos[:, :2]
    assert np.all(np.einsum("ij,ij->i", R[:, :2, 2], inward) > 0)  # each looks at the roof
    assert np.allclose(R[:, :, 0][:, 2], 0.0)  # no roll


def test_pool_of_a_tall_building_swaps_top_ring_and_grid_for_the_rim_a_low_one_is_unchanged():
    tall = box_building((10, 10, 40))
    layout = orbit.plan_orbit_layout(tall, CAM, 0.008, 3.0, 2.0, 0.1)
    pos, R = orbit.pool_layout(tall, CAM, 0.008, 3.0, 2.0, 0.1, True)
    rim_pos, _ = orbit.rim_layout(tall, CAM, 3.0)
    lower = (layout.ring >= 0) & (layout.ring < layout.ring.max())
    assert len(pos) == lower.sum() + len(rim_pos)
    assert np.array_equal(pos[: lower.sum()], layout.positions_local_m[lower])
    assert not np.any(R[:, 2, 2] < -math.cos(math.radians(10)))  # no nadir view left
    off, _ = orbit.pool_layout(tall, CAM, 0.008, 3.0, 2.0, 0.1, False)
    assert np.array_equal(off, layout.positions_local_m)
    low = box_building((12, 12, 6))
    same, _ = orbit.pool_layout(low, CAM, 0.008, 3.0, 2.0, 0.1, True)
    assert np.array_equal(
        same, orbit.plan_orbit_layout(low, CAM, 0.008, 3.0, 2.0, 0.1).positions_local_m
    )


def test_plan_of_a_tower_takes_its_roof_from_the_rim_with_the_option():
    from pnd_fly.cli import parse_args
    from pnd_fly.commands.plan import params_from_args

    m, _ = meshmod.validate_mesh(box_building((10, 10, 40)))
    base = PlanParams(gsd_m=0.012)
    rim_pos, _ = orbit.rim_layout(m, CAM, base.margin_m)
    vps, summary = plan_viewpoints(m, CAM, replace(base, roof_rim=True))
    p = np.array([v.position_local_m for v in vps])
    taken = np.linalg.norm(p[:, None] - rim_pos[None], axis=2).min(axis=0) < 1e-6
    assert taken.all()  # the skeleton: every rim station is flown, where it was placed
    assert summary["moved_closer_for_near_roof"] == 0
    assert p[:, 2].max() <= orbit.rim_height_m(m, base.margin_m) + 1e-9  # nothing over it
    off, _ = plan_viewpoints(m, CAM, base)  # the default: its top ring and roof grid
    q = np.array([v.position_local_m for v in off])
    assert np.linalg.norm(q[:, None] - rim_pos[None], axis=2).min() > 0.5
    assert not params_from_args(parse_args(["plan", "m.ply", "-o", "o"])).roof_rim
    assert params_from_args(parse_args(["plan", "m.ply", "-o", "o", "--rim"])).roof_rim
