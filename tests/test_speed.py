"""The planner's fast kernels give what the plain numpy forms give: run ranges,
closed-form eigenvalues, the counting sort's guard, one BLAS thread."""

from __future__ import annotations

import numpy as np
import pytest

from pnd_fly.planner import clustering, uncertainty, visibility
from pnd_fly.planner.camera import load_camera


def _naive_ranges(ptr: np.ndarray, ids: np.ndarray) -> np.ndarray:
    parts = [np.arange(ptr[i], ptr[i + 1]) for i in ids]
    return np.concatenate(parts).astype(np.int64) if parts else np.zeros(0, np.int64)


def test_ranges_equal_the_concatenated_runs() -> None:
    rng = np.random.default_rng(3)
    counts = rng.integers(0, 4, 200)  # many empty runs
    ptr = np.concatenate([[0], np.cumsum(counts)])
    for ids in (
        rng.choice(200, 50, replace=False),  # any order
        np.array([7, 7, 3, 199, 0]),  # repeated ids
        np.flatnonzero(counts == 0),  # only empty runs
        np.zeros(0, dtype=np.int64),
    ):
        got = clustering.ranges(ptr, ids)
        assert got.dtype == np.int64
        np.testing.assert_array_equal(got, _naive_ranges(ptr, ids))


def _information(rng: np.random.Generator, n: int, views: int) -> np.ndarray:
    out = np.zeros((n, 3, 3))
    for _ in range(views):
        for _row in range(2):
            a = rng.normal(size=(n, 3)) * rng.uniform(10, 300, (n, 1))
            out += a[:, :, None] * a[:, None, :]
    return out


def test_closed_form_eigenvalues_match_lapack() -> None:
    rng = np.random.default_rng(5)
    info = _information(rng, 2000, 3)
    lo, hi = uncertainty.extreme_eigenvalues(info)
    ev = np.linalg.eigvalsh(info)
    np.testing.assert_allclose(hi, ev[:, 2], rtol=1e-12)
    np.testing.assert_allclose(lo, ev[:, 0], rtol=0, atol=1e-12 * ev[:, 2].max())
    # repeated eigenvalues (p = 0 and the acos argument at its ends)
    lo, hi = uncertainty.extreme_eigenvalues(np.stack([np.eye(3) * 4.0, np.diag([1.0, 1, 5])]))
    np.testing.assert_allclose(lo, [4.0, 1.0])
    np.testing.assert_allclose(hi, [4.0, 5.0])


def test_e_optimality_is_inf_for_one_view_and_finite_for_two() -> None:
    rng = np.random.default_rng(6)
    one, two = _information(rng, 500, 1), _information(rng, 500, 2)
    assert np.isinf(uncertainty.e_optimality(one)).all()
    phi = uncertainty.e_optimality(two)
    assert np.isfinite(phi).all()
    np.testing.assert_allclose(phi, 1.0 / np.linalg.eigvalsh(two)[:, 0], rtol=1e-9)


def test_the_counting_sort_refuses_a_triangle_listed_twice_by_one_camera() -> None:
    cam = load_camera("lx3")
    i = np.array([0, 0, 1], dtype=np.int32)
    f = np.full(3, 100.0, dtype=np.float32)
    pairs = visibility.Pairs(i, np.array([2, 2, 2], np.int32), f * 0.01, f, f, f)
    centres, positions = np.zeros((3, 3)), np.zeros((2, 3))
    with pytest.raises(ValueError, match="duplicate"):
        clustering.Histograms.build(pairs, centres, positions, cam, np.radians(10), np.radians(40))


def test_visibility_runs_on_one_blas_thread_and_restores_it() -> None:
    from threadpoolctl import threadpool_info

    def blas_threads() -> list[int]:
        return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]

    before = blas_threads()
    seen: list[list[int]] = []
    mesh_free = visibility.iter_visible_pairs(
        _NoMesh(),
        np.zeros((1, 3)),
        np.array([[0.0, 0, 1]]),
        np.array([[0.0, 0, 10]]),
        np.diag([1.0, -1, -1])[None],
        load_camera("lx3"),
        np.radians(60),
        0.012,
        workers=1,
    )
    for _ in mesh_free:
        seen.append(blas_threads())
    assert seen and all(t == [1] * len(t) for t in seen)
    assert blas_threads() == before


class _NoMesh:
    """A ray caster of an empty scene: every segment is clear."""

    def to_scene32(self, points: np.ndarray) -> np.ndarray:
        return np.asarray(points, dtype=np.float32)

    def segments_clear32(self, o: np.ndarray, d: np.ndarray, n: np.ndarray) -> np.ndarray:
        return np.ones(len(o), dtype=bool)


def _reduced(rng: np.random.Generator, n_cams: int, n_tris: int, grid):
    """Random `clustering.ReducedPairs` (each camera's slots distinct, some cameras without
    pairs), and the (cam, slot, cell) of its pairs in camera order."""
    n_bins, n_slots = 4, n_tris * 5
    per_cam = rng.integers(0, 40, n_cams)
    per_cam[[0, 5, -1]] = 0
    cam = np.repeat(np.arange(n_cams), per_cam)
    slot = np.concatenate([rng.choice(n_slots, k, replace=False) for k in per_cam])
    cell = rng.integers(0, grid[0] * grid[1], len(cam))
    reduced = clustering.ReducedPairs(
        slot.astype(np.int32),
        cell.astype(clustering.cell_dtype(grid)),
        np.bincount(slot, minlength=n_slots),
        per_cam,
        per_cam.copy(),
        n_bins,
        grid,
        0,
    )
    return reduced, cam, slot, cell


@pytest.mark.parametrize("at", [0.2, 0.8])  # in the cameras filling from the start, the end
def test_the_counting_sort_refuses_a_triangle_listed_twice_by_a_camera(at) -> None:
    rng = np.random.default_rng(22)
    reduced, cam, _, _ = _reduced(rng, 300, 120, (16, 12))
    two = np.flatnonzero(reduced.cam_count >= 2)
    c = int(two[np.searchsorted(two, cam[int(at * len(cam))])])
    q = int(reduced.cam_count[:c].sum())  # camera c's first two pairs: the same slot
    reduced.slot_count[reduced.slot[q + 1]] -= 1
    reduced.slot[q + 1] = reduced.slot[q]
    reduced.slot_count[reduced.slot[q]] += 1
    with pytest.raises(ValueError, match="duplicate"):
        clustering.Histograms.from_reduced(reduced, np.zeros((120, 3)), np.zeros((300, 3)))


@pytest.mark.parametrize("grid", [(16, 12), (20, 15)])  # uint8 cells, 8-bit keys; int16, 9-bit
def test_the_counting_sort_equals_a_stable_argsort(grid) -> None:
    rng = np.random.default_rng(21)
    n_cams, n_tris = 300, 120
    reduced, cam, slot, cell = _reduced(rng, n_cams, n_tris, grid)
    h = clustering.Histograms.from_reduced(reduced, np.zeros((n_tris, 3)), np.zeros((n_cams, 3)))
    order = np.argsort(slot, kind="stable")  # camera order within a slot
    bits = clustering.cell_bits(grid)
    np.testing.assert_array_equal(h.key, ((cam << bits) | cell)[order])
    assert h.key.dtype == np.uint32
    dest = np.empty(len(order), dtype=np.int64)
    dest[order] = np.arange(len(order))
    np.testing.assert_array_equal(h.cam_order, dest)  # pair i of camera order is at dest[i]
    np.testing.assert_array_equal(h.slot_ptr, np.r_[0, np.cumsum(np.bincount(slot, minlength=600))])
    distinct = [len(np.unique(cell[cam == k])) for k in range(n_cams)]
    np.testing.assert_array_equal(h.cells_seen, distinct)
