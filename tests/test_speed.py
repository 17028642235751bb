"""The planner's fast kernels give what the plain numpy forms give: run ranges, flags per run,
batches of runs, closed-form eigenvalues, the counting sort's guard, one BLAS thread."""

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


def test_per_run_counts_the_true_flags_of_each_run() -> None:
    rng = np.random.default_rng(6)
    lengths = rng.integers(0, 300, 400)  # empty runs, and runs beyond 255 (the flags' bytes)
    lengths[:3] = (0, 300, 0)
    flags = rng.random(int(lengths.sum())) < 0.7
    got = clustering.per_run(flags, lengths)
    ends = np.cumsum(lengths)
    expected = [int(flags[e - n : e].sum()) for n, e in zip(lengths, ends, strict=True)]
    assert got.dtype == np.int64
    np.testing.assert_array_equal(got, expected)
    np.testing.assert_array_equal(clustering.per_run(np.ones(300, bool), np.array([300])), [300])
    long_runs = np.array([2**16 - 1, 2**16, 3])  # the uint16 sums' limit, and past it
    got = clustering.per_run(np.ones(int(long_runs.sum()), bool), long_runs)
    np.testing.assert_array_equal(got, long_runs)


def test_run_batches_cut_after_each_multiple_of_the_size() -> None:
    rng = np.random.default_rng(4)
    lengths = rng.integers(0, 40, 300)
    lengths[10] = 500  # a run longer than a batch
    for size in (1, 37, 100, 10_000):
        bounds = clustering.run_batches(lengths, size)
        assert bounds[0] == 0 and bounds[-1] == len(lengths) and np.all(np.diff(bounds) > 0)
        sums = np.add.reduceat(lengths, bounds[:-1])
        last = lengths[bounds[1:] - 1]
        assert np.all(sums - last < size)  # at most `size` elements before its last run
        assert np.all(sums[:-1] >= 1)
        assert sums.sum() == lengths.sum()
    np.testing.assert_array_equal(clustering.run_batches(np.zeros(0, np.int64), 5), [0])
    np.testing.assert_array_equal(
        clustering.run_batches(np.array([3, 3, 3, 10, 1, 1]), 5), [0, 2, 4, 5, 6]
    )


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
