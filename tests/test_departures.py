"""The planner's departures from the paper for plan quality: oblique candidates, no
upward-looking candidates, matchability, every seen triangle counted, the gain stop rule."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scenes import small_building

from pnd_fly.planner import candidates, clustering, visibility
from pnd_fly.planner import mesh as meshmod
from pnd_fly.planner.camera import Camera, load_camera
from pnd_fly.planner.orientation import look_at
from pnd_fly.planner.raycast import RayCaster
from pnd_fly.planner.selection import select_views


def test_tilted_up_keeps_azimuth_and_adds_elevation() -> None:
    n = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
    t = candidates.tilted_up(n, np.radians(30.0))
    assert np.allclose(np.linalg.norm(t, axis=1), 1.0)
    assert np.degrees(np.arcsin(t[0, 2])) == pytest.approx(30.0)
    assert t[1, 0] == pytest.approx(0.0) and t[1, 1] < 0
    assert np.allclose(t[2], n[2])  # straight down: no vertical plane, unchanged


def test_oblique_candidates_for_walls_near_the_ground() -> None:
    m, _ = meshmod.validate_mesh(small_building())
    sub, _ = meshmod.subdivide(m, 0.8)
    cam = load_camera("lx3")
    caster = RayCaster(m)
    plain = candidates.place_candidates(caster, sub, cam, 10.0, 3.0, 0.0, 2.0)
    obl = candidates.place_candidates(
        caster, sub, cam, 10.0, 3.0, 0.0, 2.0, oblique_deg=(15.0, 30.0), max_pitch_deg=0.0
    )
    wall = np.abs(sub.face_normals[:, 2]) < 0.1
    low = wall & (sub.triangles_center[:, 2] < 1.9)
    # fronto-parallel candidates of the lowest wall triangles are below 2 m: none in plain
    assert not np.isin(np.flatnonzero(low), plain.triangle).any()
    got = np.isin(np.flatnonzero(low), obl.triangle)
    assert got.mean() > 0.9 and obl.n_oblique > 0
    assert obl.positions[:, 2].min() >= 2.0
    assert np.degrees(obl.pitch_rad).max() <= 1e-6  # nobody looks up
    d, _, _ = trimesh.proximity.closest_point(m, obl.positions)
    assert np.linalg.norm(d - obl.positions, axis=1).min() >= 3.0
    # each oblique candidate stays within 40 deg of its own triangle's normal
    look = obl.R_world_from_cam[:, :, 2]
    cos = -np.einsum("ij,ij->i", look, sub.face_normals[obl.triangle])
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() <= 40.0 + 1e-6


def _scene(max_angle_deg: float = 40.0):
    """Triangles near the origin facing +x; cameras on an arc at 20 m, looking at the origin:
    0 at 0 deg, 1 at 5 deg (same bin), 2 at 35 deg, 3 at 15 deg. Triangles 0-3 are seen by all
    cameras; 4 and 5 only by 0 and 2 (so camera 2 has more support than 3); 6 by 0 and 2 at
    50 deg only (outside the histograms, inside the overlap angle)."""
    cam = Camera("t", 1000, 1000, 10.0, 0.01, 1000.0, 1000.0, 500.0, 500.0)
    centres = np.array([[0.0, 0.3 * k, 0.0] for k in range(7)])
    angles = np.radians([0.0, 5.0, 35.0, 15.0])
    positions = 20.0 * np.stack([np.cos(angles), np.sin(angles), np.zeros(4)], axis=1)
    cam_i, tri_i, ang = [], [], []
    for c in range(4):
        for t in range(4):
            cam_i.append(c), tri_i.append(t), ang.append(angles[c])
    for c in (0, 2):
        for t in (4, 5):
            cam_i.append(c), tri_i.append(t), ang.append(angles[c])
        cam_i.append(c), tri_i.append(6), ang.append(np.radians(50.0))
    tri_a = np.array(tri_i, dtype=np.int32)
    pairs = visibility.Pairs(
        cam=np.array(cam_i, dtype=np.int32),
        tri=tri_a,
        cos_angle=np.cos(ang).astype(np.float32),
        u_px=(300.0 + 60.0 * tri_a).astype(np.float32),
        v_px=np.full(len(tri_a), 500.0, dtype=np.float32),
        depth_m=np.full(len(tri_a), 20.0, dtype=np.float32),
    )
    h = clustering.Histograms.build(
        pairs, centres, positions, cam, np.radians(10), np.radians(max_angle_deg)
    )
    return h, look_at(positions, np.zeros((4, 3))), cam


def _select(h, R, cam, **kw):
    return select_views(h, R, cam, target=1.0, overlap_threshold=0.0, min_shared=1, **kw)


def test_matchability_prefers_a_neighbour_within_the_angle() -> None:
    h, R, cam = _scene()
    # paper: after cam 0 the histogram update removes cam 1 (same bin); cam 2 (35 deg away,
    # most support) comes next
    paper = _select(h, R, cam, match_angle_deg=None)
    assert paper.selected.tolist()[:2] == [0, 2]
    # matchability: cam 3 (15 deg from cam 0) first, then cam 2 (20 deg from cam 3)
    sel = _select(h, R, cam, match_angle_deg=30.0)
    assert sel.selected.tolist()[:3] == [0, 3, 2]
    assert set(sel.block.tolist()) == {0}


def test_count_all_and_condition_3() -> None:
    h, R, cam = _scene()
    paper = _select(h, R, cam, match_angle_deg=None)
    assert not paper.reconstructable[6] and paper.reconstructed[6] == 0
    sel = _select(h, R, cam, match_angle_deg=None, count_all=True)
    assert sel.reconstructable[6]  # seen only outside the histograms, still counted
    assert sel.reconstructed[6] == 3  # by two selected cameras (0 and 2)


def test_min_gain_stops_early() -> None:
    h, R, cam = _scene()
    full = _select(h, R, cam, match_angle_deg=30.0)
    stopped = _select(h, R, cam, match_angle_deg=30.0, min_gain=0.5, patience=1)
    assert len(stopped.selected) < len(full.selected)
    assert "added" in stopped.stop_reason


def test_preselected_skeleton_first_then_greedy() -> None:
    h, R, cam = _scene()
    # the skeleton (cams 1 and 3, whatever their support) is taken first, in its order, as one
    # block; the greedy choice then adds what they leave: cam 2 (it alone sees 4 and 5 with 0)
    sel = _select(h, R, cam, match_angle_deg=None, preselected=np.array([3, 1]))
    assert sel.selected.tolist()[:2] == [3, 1]
    assert 2 in sel.selected.tolist()[2:]
    assert set(sel.block.tolist()) == {0} and np.isnan(sel.overlap_with_earlier[0])
    # the skeleton is never cut short by the target: all of it is kept
    full = _select(h, R, cam, match_angle_deg=None, preselected=np.array([0, 1, 2, 3]))
    assert full.selected.tolist()[:4] == [0, 1, 2, 3]


def test_min_views_needs_matchable_views_near_the_normal() -> None:
    h, R, cam = _scene()
    # paper: cameras 0 (0 deg) and 2 (35 deg) reconstruct triangles 0-3 by condition 2
    paper = _select(h, R, cam, match_angle_deg=None)
    assert paper.selected.tolist() == [0, 2]
    assert paper.reconstructed[:4].tolist() == [2, 2, 2, 2]
    # with min_views, triangles 0-3 (candidates in the 0-10 and 10-20 deg bins) need two
    # selected cameras within 30 deg of the normal: camera 3 (15 deg) is added
    sel = _select(h, R, cam, match_angle_deg=None, min_views=3)
    assert sel.selected.tolist() == [0, 2, 3]
    assert (sel.reconstructed[:6] > 0).all()
    two = _select(h, R, cam, match_angle_deg=None, min_views=3, max_views=2)
    assert two.reconstructed[:4].tolist() == [0, 0, 0, 0]
    # triangles 4 and 5 have one close bin (camera 0's): one close view is all they can get
    assert two.reconstructed[4:6].tolist() == [1, 1]
