"""Fresh memory faulted in at once keeps the values; the compiled histogram update and segment
scatter give what the numpy passes they replaced gave."""

from __future__ import annotations

import numpy as np
import pytest

from pnd_fly.planner import clustering, memory, selection, visibility
from pnd_fly.planner.camera import load_camera

CAM = load_camera("lx3")


def test_populated_arrays_keep_their_values_and_the_advice_is_restored() -> None:
    a = np.arange(5_000_000, dtype=np.int64)  # 40 MB: above the call's minimum
    memory.populate(a, 1_000_001, 4_000_003)
    memory.populate(a, min_bytes=0)
    np.testing.assert_array_equal(a, np.arange(5_000_000))
    from numpy._core import multiarray

    before = multiarray._get_madvise_hugepage()
    b = memory.empty(3_000_000, np.uint32)
    assert multiarray._get_madvise_hugepage() == before
    assert b.shape == (3_000_000,) and b.dtype == np.uint32
    b[:] = 7
    assert int(b.sum()) == 21_000_000


def test_resized_arrays_keep_their_values_and_stay_writeable() -> None:
    a = memory.empty(1 << 22, np.int32, fault_in=False)  # 16 MiB: a mapped block
    a[:] = np.arange(1 << 22, dtype=np.int32)
    b = memory.resized(a, 3 << 22)
    assert b is a and a.shape == (3 << 22,) and a.flags.writeable and a.flags.owndata
    np.testing.assert_array_equal(a[: 1 << 22], np.arange(1 << 22))
    a[1 << 22 :] = 5
    memory.resized(a, 1000)
    np.testing.assert_array_equal(a, np.arange(1000))
    small = memory.resized(np.arange(10), 25)  # a heap block: moved by copying, the same values
    np.testing.assert_array_equal(small[:10], np.arange(10))


def _random_histograms(seed: int, duplicate: bool = False) -> clustering.Histograms:
    rng = np.random.default_rng(seed)
    n_cams, n_tris = 70, 300
    cam_i, tri_i = np.nonzero(rng.random((n_cams, n_tris)) < 0.25)
    if duplicate:  # camera 0 lists its first triangle twice
        first = int(np.flatnonzero(cam_i == 0)[0])
        cam_i, tri_i = np.insert(cam_i, first, 0), np.insert(tri_i, first, tri_i[first])
    k = len(cam_i)
    cos = np.cos(rng.uniform(0, np.radians(60), k)).astype(np.float32)
    if duplicate:  # in the same bin: the same (triangle, bin) slot
        cos[first] = cos[first + 1]
    pairs = visibility.Pairs(
        cam=cam_i.astype(np.int32),
        tri=tri_i.astype(np.int32),
        cos_angle=cos,
        u_px=rng.uniform(0, CAM.width_px, k).astype(np.float32),
        v_px=rng.uniform(0, CAM.height_px, k).astype(np.float32),
        depth_m=np.full(k, 20.0, dtype=np.float32),
    )
    centres, positions = rng.normal(size=(n_tris, 3)), rng.normal(size=(n_cams, 3)) + 20.0
    return clustering.Histograms.build(
        pairs, centres, positions, CAM, np.radians(10), np.radians(40)
    )


def test_a_triangle_listed_twice_by_one_camera_is_still_refused() -> None:
    with pytest.raises(ValueError, match="duplicate"):
        _random_histograms(1, duplicate=True)


def test_histogram_update_takes_each_cleared_slot_s_cameras_once() -> None:
    h = _random_histograms(2)
    support = selection._Support(h)
    expected = h.cam_hist_count.astype(np.int64)
    cleared = np.zeros(h.n_tris * (h.n_bins + 1), dtype=bool)
    cleared[h.n_bins :: h.n_bins + 1] = True  # beyond the maximum angle: never counted
    rng = np.random.default_rng(4)
    for _ in range(30):
        slots = rng.choice(len(cleared), size=rng.integers(1, 40), replace=False)
        for s in slots[~cleared[slots]]:  # the plain update, slot by slot
            cams = h.cams(np.arange(h.slot_ptr[s], h.slot_ptr[s + 1])).astype(np.int64)
            np.subtract.at(expected, cams, 1)
        cleared[slots] = True
        support.clear(slots)
        np.testing.assert_array_equal(support.support, expected)
        np.testing.assert_array_equal(support.cleared, cleared)


def test_slot_of_is_the_binary_search_over_all_slots() -> None:
    h = _random_histograms(5)
    rng = np.random.default_rng(6)
    for idx in (np.arange(len(h)), rng.integers(0, len(h), 500), np.sort(h.cam_pairs(3))):
        np.testing.assert_array_equal(
            h.slot_of(idx), np.searchsorted(h.slot_ptr, idx, side="right") - 1
        )
