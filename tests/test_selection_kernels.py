"""The selection's overlap-update kernels give what their plain numpy forms give: the open-pair
index compacted as cameras close, and the overlap of the cameras sharing centres with a new one."""

from __future__ import annotations

import dataclasses

import numpy as np

from pnd_fly.planner import clustering, selection, visibility
from pnd_fly.planner.camera import Camera


def _random_histograms(rng: np.random.Generator, n_cams: int, n_tris: int, p: float):
    seen = rng.random((n_cams, n_tris)) < p
    cam_i, tri_i = np.nonzero(seen)
    k = len(cam_i)
    camera = Camera("t", 1000, 750, 10.0, 0.01, 1000.0, 1000.0, 500.0, 375.0)
    pairs = visibility.Pairs(
        cam=cam_i.astype(np.int32),
        tri=tri_i.astype(np.int32),
        cos_angle=np.cos(rng.uniform(0, np.radians(60), k)).astype(np.float32),
        u_px=rng.uniform(0, 1000, k).astype(np.float32),
        v_px=rng.uniform(0, 750, k).astype(np.float32),
        depth_m=np.full(k, 20.0, dtype=np.float32),
    )
    centres = rng.normal(size=(n_tris, 3))
    positions = rng.normal(size=(n_cams, 3)) + 20.0
    return clustering.Histograms.build(
        pairs, centres, positions, camera, np.radians(10), np.radians(40)
    )


def test_open_pairs_equal_the_filtered_triangle_runs() -> None:
    rng = np.random.default_rng(11)
    h = _random_histograms(rng, 60, 300, 0.3)
    index = selection._OpenPairs(h)
    open_cam = np.ones(h.n_cams, dtype=bool)
    for _ in range(40):
        open_cam &= rng.random(h.n_cams) > 0.08  # cameras only close
        tris = rng.choice(h.n_tris, rng.integers(0, 80), replace=False)
        got_cam, got_cell, got_value = index.shared(tris, open_cam, 3 * tris + 1)
        plain = clustering.ranges(h.tri_ptr, tris)
        kept = plain[open_cam[h.cam[plain]]]
        np.testing.assert_array_equal(got_cam, h.cam[kept])
        np.testing.assert_array_equal(got_cell, h.cell[kept])
        np.testing.assert_array_equal(got_value, 3 * h.tri_bin_of(kept)[0] + 1)
    assert not open_cam.all()
    assert index.cam.dtype == np.uint16  # 60 cameras: 16 bits


def test_open_pairs_keep_wide_camera_indices() -> None:
    rng = np.random.default_rng(14)
    h = _random_histograms(rng, 40, 200, 0.3)
    h = dataclasses.replace(h, cam=h.cam + np.int32(70_000), n_cams=h.n_cams + 70_000)
    index = selection._OpenPairs(h)
    open_cam = np.ones(h.n_cams, dtype=bool)
    open_cam[70_000:70_020] = False
    tris = np.arange(0, 200, 3)
    got_cam, _, _ = index.shared(tris, open_cam, tris)
    plain = clustering.ranges(h.tri_ptr, tris)
    np.testing.assert_array_equal(got_cam, h.cam[plain][open_cam[h.cam[plain]]])
    assert got_cam.min() >= 70_020


def _plain_overlap(h, shared, cell_in_new, cells_seen, c, min_shared):
    """The overlap update as a (cameras x cells) table, every camera."""
    n_cells = h.grid[0] * h.grid[1]
    sc = h.cam[shared]
    in_other = clustering.distinct_per_camera(sc, h.cell[shared], h.n_cams, n_cells) / cells_seen
    in_new = clustering.distinct_per_camera(
        sc, cell_in_new[h.tri_bin_of(shared)[0]], h.n_cams, n_cells
    )
    ov = np.minimum(in_other, in_new / cells_seen[c])
    ov[np.bincount(sc, minlength=h.n_cams) < min_shared] = 0.0
    return ov


def test_overlap_with_new_equals_the_full_table() -> None:
    rng = np.random.default_rng(12)
    h = _random_histograms(rng, 50, 400, 0.2)
    n_cells = h.grid[0] * h.grid[1]
    cells_seen = np.maximum(clustering.distinct_per_camera(h.cam, h.cell, h.n_cams, n_cells), 1)
    for c in (0, 7, 31):
        own = h.cam_pairs(c)
        cell_in_new = np.full(h.n_tris, -1, dtype=np.int64)
        cell_in_new[h.tri_bin_of(own)[0]] = h.cell[own]
        open_cam = rng.random(h.n_cams) > 0.3
        plain = clustering.ranges(h.tri_ptr, h.tri_bin_of(own)[0])
        shared = plain[open_cam[h.cam[plain]]]
        for min_shared in (0, 1, 20, 60):
            new_cells = cell_in_new[h.tri_bin_of(shared)[0]]
            cams, ov = selection._overlap_with_new(
                h, h.cam[shared], h.cell[shared], new_cells, cells_seen, c, min_shared
            )
            full = np.zeros(h.n_cams)
            full[cams] = ov
            np.testing.assert_array_equal(
                full, _plain_overlap(h, shared, cell_in_new, cells_seen, c, min_shared)
            )
            assert (ov > 0).any() or min_shared == 60
