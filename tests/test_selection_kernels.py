"""The selection's overlap-update kernels give what their plain numpy forms give: the open-pair
index's shared centres and distinct cells per camera, compacted as cameras close, and the
overlap of the cameras sharing centres with a new one."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pnd_fly.planner import clustering, selection, visibility
from pnd_fly.planner.camera import Camera


def _random_histograms(rng: np.random.Generator, n_cams: int, n_tris: int, p: float, grid=(16, 12)):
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
        pairs, centres, positions, camera, np.radians(10), np.radians(40), grid
    )


def _plain_cells(cams: np.ndarray, cells: np.ndarray, n_cams: int) -> np.ndarray:
    """(n_cams,) distinct `cells` among each camera's pairs, by np.unique per camera."""
    return np.array([len(np.unique(cells[cams == k])) for k in range(n_cams)])


def _shared(h, tris: np.ndarray, open_cam: np.ndarray) -> np.ndarray:
    """Positions of the pairs of the triangles `tris` whose camera is open, in triangle order."""
    plain = clustering.ranges(h.tri_ptr, tris)
    return plain[open_cam[h.cams(plain)]]


@pytest.mark.parametrize("grid", [(16, 12), (20, 15)])  # uint8 cells, 8-bit keys; int16, 9-bit
def test_open_pairs_count_the_shared_cells_of_open_cameras(grid) -> None:
    rng = np.random.default_rng(11)
    h = _random_histograms(rng, 60, 300, 0.3, grid)
    index = selection._OpenPairs(h)
    n_cells = grid[0] * grid[1]
    cell_of_new = rng.integers(0, n_cells, h.n_tris)
    every = np.arange(len(h))
    assert h.cells(every).max() == n_cells - 1  # (20, 15): past 8 bits
    np.testing.assert_array_equal(
        h.cells_seen, _plain_cells(h.cams(every), h.cells(every), h.n_cams)
    )
    open_cam = np.ones(h.n_cams, dtype=bool)
    for i in range(40):
        open_cam &= rng.random(h.n_cams) > 0.08  # cameras only close
        tris = np.sort(rng.choice(h.n_tris, rng.integers(0, 80), replace=False))
        min_count = (1, 3)[i % 2]
        cams, own, new = index.overlap_cells(tris, open_cam, cell_of_new[tris], min_count)
        kept = _shared(h, tris, open_cam)
        kept_cams = h.cams(kept)
        count = np.bincount(kept_cams, minlength=h.n_cams)
        np.testing.assert_array_equal(cams, np.flatnonzero(count >= min_count))
        plain_own = _plain_cells(kept_cams, h.cells(kept), h.n_cams)
        np.testing.assert_array_equal(own, plain_own[cams])
        in_new = cell_of_new[h.tri_bin_of(kept)[0]]
        np.testing.assert_array_equal(new, _plain_cells(kept_cams, in_new, h.n_cams)[cams])
    assert not open_cam.all()
    everything = np.arange(h.n_tris)  # once read, each run holds its open cameras' pairs
    index.overlap_cells(everything, open_cam, cell_of_new, 1)
    kept = _shared(h, everything, open_cam)
    np.testing.assert_array_equal(
        index.end - index.start, np.bincount(h.tri_bin_of(kept)[0], minlength=h.n_tris)
    )
    np.testing.assert_array_equal(
        index.key[clustering.runs(index.start, index.end)] >> index.shift, h.cams(kept)
    )


def test_open_pairs_keep_wide_camera_indices() -> None:
    rng = np.random.default_rng(14)
    h = _random_histograms(rng, 40, 200, 0.3)
    wide = h.key + np.uint32(70_000 << h.cell_bits)
    h = dataclasses.replace(h, key=wide, n_cams=h.n_cams + 70_000)
    index = selection._OpenPairs(h)
    open_cam = np.ones(h.n_cams, dtype=bool)
    open_cam[70_000:70_020] = False
    tris = np.arange(0, 200, 3)
    cams, _, _ = index.overlap_cells(tris, open_cam, np.zeros(len(tris), dtype=np.uint8), 1)
    kept = _shared(h, tris, open_cam)
    np.testing.assert_array_equal(cams, np.unique(h.cams(kept)))
    assert cams.min() >= 70_020


def _plain_overlap(h, shared, cell_in_new, cells_seen, c, min_shared):
    """The overlap update as a (cameras x cells) table, every camera."""
    sc = h.cams(shared)
    in_other = _plain_cells(sc, h.cells(shared), h.n_cams) / cells_seen
    in_new = _plain_cells(sc, cell_in_new[h.tri_bin_of(shared)[0]], h.n_cams)
    ov = np.minimum(in_other, in_new / cells_seen[c])
    ov[np.bincount(sc, minlength=h.n_cams) < max(min_shared, 1)] = 0.0
    return ov


def test_overlap_with_new_equals_the_full_table() -> None:
    rng = np.random.default_rng(12)
    h = _random_histograms(rng, 50, 400, 0.2)
    cells_seen = np.maximum(
        _plain_cells(h.cams(np.arange(len(h))), h.cells(np.arange(len(h))), h.n_cams), 1
    )
    for c in (0, 7, 31):
        own = h.cam_pairs(c)
        tris = h.tri_bin_of(own)[0]
        cell_in_new = np.zeros(h.n_tris, dtype=np.uint8)
        cell_in_new[tris] = h.cells(own)
        open_cam = rng.random(h.n_cams) > 0.3
        shared = _shared(h, tris, open_cam)
        for min_shared in (0, 1, 20, 60):
            index = selection._OpenPairs(h)  # fresh: a read compacts it
            cams, ov = selection._overlap_with_new(
                index, tris, open_cam, h.cells(own), cells_seen, c, min_shared
            )
            full = np.zeros(h.n_cams)
            full[cams] = ov
            np.testing.assert_array_equal(
                full, _plain_overlap(h, shared, cell_in_new, cells_seen, c, min_shared)
            )
            assert (ov > 0).any() or min_shared == 60
