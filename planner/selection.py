"""View selection (paper, sec. 3.3, Algorithm 1): greedy by support under an overlap constraint,
with the histogram update, until enough of the surface is reconstructed.

A triangle T is *reconstructed* by the selected set R when
- condition 1: R holds a camera from every bin of T's original histogram, or
- condition 2: Phi(Tc, cameras of R that see Tc) <= phi(Tc), the Monte Carlo threshold.
Departure from the paper (documented in README): a point seen by a single camera cannot be
triangulated, so condition 1 only counts for triangles whose histogram has >= 2 non-empty bins;
a single-bin triangle can only be reconstructed by condition 2, whose Monte Carlo draws then
take two distinct cameras of that bin. The completeness target is measured over the
*reconstructable* triangles (seen by >= 2 candidates); the share of all triangles is reported.

Overlap(Ci, Cj): the triangle centres both cameras see (in frustum, unoccluded, at up to the
*overlap* angle, default 60 deg: features still match there, while the 40 deg limit is a
triangulation-quality bound; with 40 deg a camera looking at a roof and one looking at a wall
of a building with sharp eaves would share nothing, and the overlap chain could not pass the
eaves) and their spread over the image (the
paper's coverage criterion): over a coarse grid on the image (default 16 x 12 cells), the
share of the cells holding any centre the camera sees that also hold a centre both see; the
smaller of the two images' values. Normalising by the cells the object occupies rather than by
the whole image keeps the measure meaningful when the building fills only part of the frame.
At least `min_shared` common centres are required too.

Matchability (departure): SIFT matching degrades past about 30 deg of viewpoint change, and an
overlap of shared points seen at up to 60 deg does not guarantee it. With `match_angle_deg`
(off by default; `pnd-fly plan --match-angle 30`) the next camera is taken among those that overlap a selected camera whose optical
axis is within that angle of their own; only when no such camera has support left does the
plain overlap rule apply, and only then a new block.

Matchable views (departure, `min_views`; the pipeline's default 3, `--min-views 0` the paper's):
COLMAP keeps almost only points seen in >= 3 images (measured: 28 of 33,411 points of an SfM
model have a track of 2), and SIFT matches views within about 30 deg of a surface's normal best, so a
triangle whose conditions 1 or 2 hold with a single near-normal view is not yet reconstructed
in practice. With `min_views` = k a triangle also needs k selected cameras in its histogram's
first `close_bins` bins (0-30 deg), or one per non-empty such bin when it has fewer than k.
Measured by SfM on the seven buildings of bench/bench_quality.py (README): more complete on all
seven, and the two-building scene's model right in 2 of 2 runs (the paper's: 1 of 3).

Departure from Algorithm 1: when no candidate overlaps the selected set but some still have
support (a second building, or a part the overlap chain cannot reach), the paper stops; with
`new_blocks` (default) selection starts a new *image block* at the best of them, and the
number of blocks is reported: each block is connected for SfM, blocks are not connected to
each other.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from pnd_fly.planner import memory
from pnd_fly.planner.camera import Camera
from pnd_fly.planner.clustering import Histograms
from pnd_fly.planner.uncertainty import e_optimality, information_sum, projection_jacobian_rows
from pnd_fly.planner.visibility import default_workers

log = logging.getLogger(__name__)

CLOSE_ANGLE_DEG = 30.0
"""Matchable views (`min_views`): views this close to a triangle's normal count (SIFT's range)."""


@dataclass(frozen=True)
class Selection:
    selected: np.ndarray  # (r,) candidate indices in selection order
    reconstructed: np.ndarray  # (n_tris,) 0 no, 1/2/3 by condition 1/2/3
    reconstructable: np.ndarray  # (n_tris,) bool: counted toward the target
    phi: np.ndarray  # (n_tris,) Monte Carlo threshold (m^2), inf where undefined
    # (r,) best overlap of each selected camera with an earlier one (nan: first of a block,
    # or a view of the skeleton)
    overlap_with_earlier: np.ndarray
    block: np.ndarray  # (r,) image block of each selected camera (0, 1, ...)
    stop_reason: str


def _jacobian_rows(
    h: Histograms, pair_idx: np.ndarray, tri: np.ndarray, R: np.ndarray, camera: Camera
):
    """Projection Jacobian rows (a0, a1: (k, 3)) of the pairs `pair_idx` (k,) of triangles
    `tri` (k,), from the geometry."""
    cam = h.cams(pair_idx)
    Rk = np.take(R, cam, axis=0)  # np.take: ~3x faster than fancy indexing of rows
    X = np.take(h.centres, tri, axis=0) - np.take(h.positions, cam, axis=0)
    Xc = np.einsum("ki,kij->kj", X, Rk)
    z = Xc[:, 2]
    return projection_jacobian_rows(Rk, Xc[:, 0] / z, Xc[:, 1] / z, z, camera.fx_px, camera.fy_px)


class _OpenPairs:
    """The pairs of the cameras whose overlap may still matter (`open_cam`), by triangle: a copy
    of each triangle's run of pairs' keys (`Histograms.key`, camera << `shift` | cell of the
    triangle centre in the camera's image), compacted to the pairs of open cameras
    whenever it is read (cameras only ever close), so the overlap update reads about the pairs of
    open cameras instead of every pair of the triangles a chosen camera sees, contiguously (4
    bytes per pair while the keys fit 32 bits), in one compiled pass (`_shared_cells`).
    """

    def __init__(self, h: Histograms) -> None:
        self.start = h.tri_ptr[:-1]  # (n_tris,) triangle t's open pairs: start[t]:end[t]
        self.end = h.tri_ptr[1:].copy()
        self.n_cams = h.n_cams
        self.shift = h.cell_bits
        room = h.key_room
        self.key = (
            room.take(len(h.key), h.key.dtype)
            if room is not None
            else memory.empty(len(h.key), h.key.dtype)
        )
        np.copyto(self.key, h.key)
        # (n_cams, 2 * words) uint64 bit scratch of `_shared_cells`, all 0 between reads
        self.seen = np.zeros((h.n_cams, 2 * max(1, (1 << h.cell_bits) // 64)), dtype=np.uint64)

    def overlap_cells(
        self, tris: np.ndarray, open_cam: np.ndarray, cell_new: np.ndarray, min_count: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Over the pairs of the distinct triangles `tris` whose camera is open (`open_cam`:
        (n_cams,) bool): (m,) int64 the cameras with at least `min_count` (>= 1) of them (the
        triangle centres they share with the new camera) and, for each, (m,) int64 the distinct
        cells these centres hold in its image and in the new camera's image (`cell_new`: one
        per triangle of `tris`). Compacts the triangles' runs to the pairs of open cameras."""
        count = np.zeros((3, self.n_cams), dtype=np.int64)  # shared centres, own cells, new
        _shared_cells(
            self.key,
            self.start,
            self.end,
            np.asarray(tris, dtype=np.intp),
            np.asarray(cell_new, dtype=np.intp),
            np.asarray(open_cam, dtype=np.uint8),
            self.shift,
            self.seen,
            count,
        )
        cams = np.flatnonzero(count[0] >= min_count)
        return cams, count[1, cams], count[2, cams]


@numba.njit(cache=True, nogil=True)
def _shared_cells(
    key: np.ndarray,
    start: np.ndarray,
    end: np.ndarray,
    tris: np.ndarray,
    cell_new: np.ndarray,
    open_cam: np.ndarray,
    shift: int,
    seen: np.ndarray,
    count: np.ndarray,
) -> None:
    """`_OpenPairs.overlap_cells`'s pass: over the keys key[start[t]:end[t]] of the triangles
    t = tris[i], keep (compacted to the front of the run, `end` moved) those of open cameras
    (`open_cam` (n_cams,) uint8 0/1), and count per camera into `count` (3, n_cams): the kept keys,
    their distinct cells and the distinct cells `cell_new[i]` of their triangles in the new
    camera's image. `seen`: (n_cams, 2 * words) uint64 scratch, all 0 on entry and on return,
    a camera's own cells then its new cells as bits (one 64-byte row for 256 cells: both look-ups
    in one cache line). Compiled (numba): one pass, no temporaries."""
    cell_mask = (np.int64(1) << shift) - 1
    half = seen.shape[1] // 2
    for i in range(len(tris)):
        t = tris[i]
        w = start[t]
        c_new = cell_new[i]
        for q in range(start[t], end[t]):
            k = np.int64(key[q])
            cam = k >> shift
            if open_cam[cam]:
                key[w] = key[q]
                w += 1
                count[0, cam] += 1
                cl = k & cell_mask
                bit = np.uint64(1) << np.uint64(cl & 63)
                word = seen[cam, cl >> 6]
                count[1, cam] += (word & bit) == 0
                seen[cam, cl >> 6] = word | bit
                bit = np.uint64(1) << np.uint64(c_new & 63)
                word = seen[cam, half + (c_new >> 6)]
                count[2, cam] += (word & bit) == 0
                seen[cam, half + (c_new >> 6)] = word | bit
        end[t] = w
    for j in range(len(open_cam)):  # clear the scratch: the rows of the cameras counted
        if count[0, j]:
            seen[j, :] = 0


class _Support:
    """Each camera's support, its pairs in the histograms T_H of the triangles (`support`), as
    the histogram update removes cameras: whole (triangle, bin) slots at a time, so a flag per
    slot (`cleared`) says which pairs still count, not a mask per pair (a slot cleared once is
    not read again); the slots beyond the maximum angle never count."""

    def __init__(self, h: Histograms) -> None:
        self.h = h
        self.support = h.cam_hist_count.astype(np.int64)  # a copy
        self.cleared = np.zeros(h.n_tris * (h.n_bins + 1), dtype=bool)
        self.cleared[h.n_bins :: h.n_bins + 1] = True

    def clear(self, slots: np.ndarray) -> None:
        """Remove the cameras of the distinct slots `slots` from their histograms."""
        h = self.h
        _clear_slots(
            np.asarray(slots, dtype=np.int64), self.cleared, h.slot_ptr, h.key, h.cell_bits,
            self.support,
        )  # fmt: skip


@numba.njit(cache=True, nogil=True)
def _clear_slots(
    slots: np.ndarray,
    cleared: np.ndarray,
    slot_ptr: np.ndarray,
    key: np.ndarray,
    shift: int,
    support: np.ndarray,
) -> None:
    """`_Support.clear`'s pass: for each slot of `slots` (distinct) not yet `cleared`, mark it
    and take one from the support of the camera (key >> shift) of each of its pairs
    key[slot_ptr[s]:slot_ptr[s + 1]]. Compiled: no gathered arrays, no pass over all cameras
    (a bincount per update cost grid16's selection 0.6 s)."""
    for i in range(len(slots)):
        s = slots[i]
        if cleared[s]:
            continue
        cleared[s] = True
        for q in range(slot_ptr[s], slot_ptr[s + 1]):
            support[np.int64(key[q]) >> shift] -= 1


class _Buildings:
    """The completeness target building by building (`group`: (n_tris,) int, the building of
    each triangle). A building that reached the target on its own counted triangles supports
    no camera any more (its open histograms are cleared) and the next view starts a new image
    block: a global target met by the sum would run the first buildings' blocks until no
    candidate has support left (measured on four example houses 40 m apart: 99.8 % of the first
    three, 67-68 views each, and 81.7 % of the last, against 95 % with 41 views alone)."""

    def __init__(self, group: np.ndarray, reconstructable: np.ndarray, target: float) -> None:
        self.group = np.asarray(group, dtype=np.int64)
        self.n = int(self.group.max(initial=0)) + 1
        self.target = target
        self.counted = np.bincount(self.group[reconstructable], minlength=self.n)
        self.done = np.zeros(self.n, dtype=np.int64)
        self.closed = np.zeros(self.n, dtype=bool)
        self.reached_one = False  # a building was closed by the last view: start a new block

    def count(self, tris: np.ndarray, reconstructable: np.ndarray) -> None:
        """Count the newly reconstructed triangles `tris` (those of them that are counted)."""
        self.done += np.bincount(self.group[tris[reconstructable[tris]]], minlength=self.n)

    def _reached(self) -> np.ndarray:
        return self.done >= self.target * np.maximum(self.counted, 1)

    def all_reached(self) -> bool:
        """Every building with counted triangles reached the target (never when none has)."""
        return bool(self.counted.any()) and bool(np.all(self._reached() | (self.counted == 0)))

    def close_reached(self, histograms: _Support, done: np.ndarray) -> None:
        """Clear the open histograms of the buildings that just reached the target."""
        new = self._reached() & ~self.closed
        self.reached_one = bool(new.any())
        if not self.reached_one:
            return
        self.closed |= new
        tris = np.flatnonzero(new[self.group] & (done == 0))
        nb = histograms.h.n_bins
        histograms.clear((tris[:, None] * (nb + 1) + np.arange(nb)).ravel())


def _overlap_with_new(
    open_pairs: _OpenPairs,
    tris: np.ndarray,
    open_cam: np.ndarray,
    cell_new: np.ndarray,
    cells_seen: np.ndarray,
    c: int,
    min_shared: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Overlap of the open cameras (`open_cam` (n_cams,) bool) with the new camera c (module
    docstring), over the triangle centres of `tris` (the distinct triangles c sees; `cell_new`
    their cells in c's image) that they see: (m,) the cameras sharing at least `min_shared`
    (and one) centres with c, and (m,) their overlap; every other camera's is 0. `cells_seen`
    (n_cams,): cells each camera's centres occupy."""
    cams, in_other, in_new = open_pairs.overlap_cells(tris, open_cam, cell_new, max(min_shared, 1))
    return cams, np.minimum(in_other / cells_seen[cams], in_new / cells_seen[c])


MC_CHUNK_TRIS = 1 << 14
"""Triangles per pass of `monte_carlo_threshold`: its (k, 3, 3) information matrices stay in
the cache (1.2 MB; grid16's 207k triangles at once: 2.0-2.5 -> 1.75 s, the same values)."""


def monte_carlo_threshold(
    h: Histograms,
    R: np.ndarray,
    camera: Camera,
    trials: int,
    rng: np.random.Generator,
    sigma_px: float = 1.0,
) -> np.ndarray:
    """(n_tris,) phi(Tc) = mean over `trials` draws of Phi(Tc, one random camera per non-empty
    bin) (Eq. 2); two distinct cameras for single-bin triangles; inf where impossible."""
    counts = h.bin_counts()  # (n_tris, n_bins)
    tri_of_key, bin_of_key = np.nonzero(counts > 0)
    start = h.slot_ptr[tri_of_key * (h.n_bins + 1) + bin_of_key]
    count = counts[tri_of_key, bin_of_key]
    nonempty = np.bincount(tri_of_key, minlength=h.n_tris)
    extra = np.flatnonzero((nonempty[tri_of_key] == 1) & (count >= 2))
    total = np.zeros(h.n_tris)
    # the draws of a trial cover every triangle; Phi is computed MC_CHUNK_TRIS triangles at a
    # time (keys and extras are in triangle order), the same values
    tri_lo = np.arange(0, h.n_tris, MC_CHUNK_TRIS)
    n_chunks = len(tri_lo)
    key_at, extra_at = (
        np.append(np.searchsorted(t, tri_lo), len(t)) for t in (tri_of_key, tri_of_key[extra])
    )
    second = np.zeros(0, dtype=np.int64)

    def add_chunk(k: int, first: np.ndarray, second: np.ndarray) -> None:  # a trial's Phi
        keys, ex = slice(key_at[k], key_at[k + 1]), slice(extra_at[k], extra_at[k + 1])
        idx = np.concatenate([start[keys] + first[keys], start[extra[ex]] + second[ex]])
        tri = np.concatenate([tri_of_key[keys], tri_of_key[extra[ex]]])
        a0, a1 = _jacobian_rows(h, idx, tri, R, camera)
        lo = int(tri_lo[k])
        n = min(MC_CHUNK_TRIS, h.n_tris - lo)
        total[lo : lo + n] += e_optimality(information_sum(a0, a1, tri - lo, n, sigma_px))

    # chunks on all CPUs (numpy releases the GIL: 1.65x on 2), the trials in turn: the same sums
    with ThreadPoolExecutor(max(1, min(default_workers(), n_chunks))) as pool:
        for _ in range(trials):
            first = rng.integers(0, count)
            if len(extra):
                c = count[extra]
                second = (first[extra] + 1 + rng.integers(0, c - 1)) % c
            list(pool.map(add_chunk, range(n_chunks), [first] * n_chunks, [second] * n_chunks))
    return total / trials


def select_views(
    h: Histograms,
    R: np.ndarray,
    camera: Camera,
    *,
    target: float = 0.95,
    overlap_threshold: float = 0.3,
    min_shared: int = 20,
    mc_trials: int = 20,
    sigma_px: float = 1.0,
    seed: int = 0,
    max_views: int | None = None,
    new_blocks: bool = True,
    match_angle_deg: float | None = None,
    count_all: bool = False,
    min_gain: float = 0.0,
    min_views: int = 0,
    close_bins: int = 3,
    patience: int = 5,
    progress: Callable[[int, float], None] | None = None,
    preselected: np.ndarray | None = None,
    group: np.ndarray | None = None,
) -> Selection:
    """Algorithm 1 on the histograms `h` of candidates with orientations R (k, 3, 3).

    match_angle_deg: matchability (departure, see module docstring): prefer cameras that
    overlap a selected camera whose optical axis is within this angle; None: the paper's rule.
    count_all: every triangle some candidate sees (at up to the overlap angle) counts toward
    the target; those without two candidates in their histogram are reconstructed by
    condition 3 (seen by two selected cameras). min_gain > 0: stop when the last `patience`
    cameras together reconstructed less than this share of the counted triangles.
    preselected: candidate indices taken first, in this order, whatever their support (the
    skeleton of a seeded selection, one image block); the greedy choice goes on from them.
    group: (n_tris,) int, the building of each triangle (None: one); each building reaches the
    target on its own (`_Buildings`).
    """
    rng = np.random.default_rng(seed)
    n_cams, n_tris = h.n_cams, h.n_tris
    phi = monte_carlo_threshold(h, R, camera, mc_trials, rng, sigma_px)
    bin_counts = h.bin_counts()  # (n_tris, n_bins) cameras per bin of T_H
    seen_by = bin_counts.sum(axis=1)
    in_hist_ok = seen_by >= 2
    reconstructable = np.diff(h.tri_ptr) >= 1 if count_all else in_hist_ok
    n_wide = np.zeros(n_tris, dtype=np.int64)
    history: list[int] = []
    # matchable views (departure, module docstring): a triangle also needs `min_views` selected
    # cameras in its first `close_bins` bins, or one per such bin it has, if it has fewer
    need_close = np.minimum(min_views, np.count_nonzero(bin_counts[:, :close_bins], axis=1))
    n_close = np.zeros(n_tris, dtype=np.int64)
    n_counted = max(int(reconstructable.sum()), 1)
    one = np.zeros(n_tris, dtype=np.int64)
    buildings = _Buildings(one if group is None else group, reconstructable, target)
    multi_bin = np.array([bin(m).count("1") >= 2 for m in range(1 << h.n_bins)])[h.bins_mask]

    histograms = _Support(h)
    support = histograms.support  # updated in place by histograms.clear
    covered = np.zeros(n_tris, dtype=np.int64)
    info = np.zeros((n_tris, 3, 3))
    n_seen = np.zeros(n_tris, dtype=np.int64)
    done = np.zeros(n_tris, dtype=np.int8)
    chosen = np.zeros(n_cams, dtype=bool)
    best_overlap = np.zeros(n_cams)
    best_match = np.zeros(n_cams)  # overlap with a selected camera within the match angle
    axis = R[:, :, 2]
    match_cos = -2.0 if match_angle_deg is None else float(np.cos(np.radians(match_angle_deg)))

    open_pairs = _OpenPairs(h)
    cells_seen = np.maximum(h.cells_seen, 1)
    n_done = 0  # reconstructed triangles among the counted ones

    selected: list[int] = []
    overlaps: list[float] = []
    blocks: list[int] = []
    stop = "no camera with support left"
    forced = [] if preselected is None else [int(i) for i in np.asarray(preselected)[::-1]]
    while True:
        eligible = ~chosen & (support > 0) & (best_match > overlap_threshold)
        if not eligible.any():  # no matchable neighbour: the paper's overlap rule alone
            eligible = ~chosen & (support > 0) & (best_overlap > overlap_threshold)
        if forced:  # the skeleton first, one block (an orbit: not held to the overlap rule)
            c = forced.pop()
            overlaps.append(float("nan"))
            blocks.append(0)
        elif selected and eligible.any() and not (new_blocks and buildings.reached_one):
            c = int(np.argmax(np.where(eligible, support, -1)))
            overlaps.append(float(best_overlap[c]))
            blocks.append(blocks[-1])
        else:
            open_support = np.where(chosen, 0, support)
            if open_support.max() <= 0:
                break
            if selected and not new_blocks:
                stop = "no camera meets the overlap constraint"
                break
            # First camera, or no candidate overlaps the selected set although some still have
            # support (e.g. a second building): start a new image block at the best of them.
            c = int(np.argmax(open_support))
            overlaps.append(float("nan"))
            blocks.append(blocks[-1] + 1 if blocks else 0)
        selected.append(c)
        chosen[c] = True
        own_all = h.cam_pairs(c)
        t_all, b_all = h.tri_bin_of(own_all)
        in_hist = b_all < h.n_bins
        own, t_own, b_own = own_all[in_hist], t_all[in_hist], b_all[in_hist]
        # Histogram update: in every T_H containing c, remove all cameras of c's bin.
        open_ = done[t_own] == 0
        histograms.clear((t_own * (h.n_bins + 1) + b_own)[open_])
        covered[t_own] |= 1 << b_own
        a0, a1 = _jacobian_rows(h, own, t_own, R, camera)
        info[t_own] += information_sum(a0, a1, np.arange(len(own)), len(own), sigma_px)
        n_seen[t_own] += 1
        n_close[t_own[b_own < close_bins]] += 1
        # Reconstructed triangles support no camera any more.
        t_open = t_own[open_]
        matchable = n_close[t_open] >= need_close[t_open]
        cond1 = (covered[t_open] == h.bins_mask[t_open]) & multi_bin[t_open] & (n_seen[t_open] >= 2)
        phi_now = e_optimality(info[t_open])
        cond2 = np.isfinite(phi_now) & (phi_now <= phi[t_open]) & matchable
        cond1 &= matchable
        done[t_open[cond2]] = 2
        done[t_open[cond1]] = 1
        newly = t_open[cond1 | cond2]
        if len(newly):
            histograms.clear((newly[:, None] * (h.n_bins + 1) + np.arange(h.n_bins)).ravel())
        support[c] = 0
        n_done += int(np.count_nonzero(reconstructable[newly]))
        buildings.count(newly, reconstructable)
        # Overlap of every other candidate with c, over the triangle centres both see.
        # Only cameras that could still be chosen and do not yet overlap enough matter.
        open_cam = ~chosen & (support > 0) & (best_match <= overlap_threshold)
        cams, ov = _overlap_with_new(
            open_pairs, t_all, open_cam, h.cells(own_all), cells_seen, c, min_shared
        )
        best_overlap[cams] = np.maximum(best_overlap[cams], ov)
        near = (axis @ axis[c])[cams] >= match_cos
        best_match[cams] = np.maximum(best_match[cams], np.where(near, ov, 0.0))
        if count_all:  # condition 3: seen by two selected cameras (no histogram to judge by)
            n_wide[t_all] += 1
            w = t_all[~in_hist_ok[t_all] & (done[t_all] == 0) & (n_wide[t_all] >= 2)]
            done[w] = 3
            n_done += int(np.count_nonzero(reconstructable[w]))
            buildings.count(w, reconstructable)
        history.append(n_done)
        if progress:
            progress(len(selected), n_done / n_counted)
        if forced:
            continue
        if buildings.all_reached():
            stop = f"{target:.0%} of the counted surface reached"
            break
        buildings.close_reached(histograms, done)
        if max_views is not None and len(selected) >= max_views:
            stop = "view limit reached"
            break
        if min_gain > 0 and len(history) > patience:
            if history[-1] - history[-1 - patience] < min_gain * n_counted:
                stop = f"last {patience} views added < {min_gain:.1%} of the surface"
                break
    log.info("selected %d views: %s", len(selected), stop)
    return Selection(
        selected=np.array(selected, dtype=np.int64),
        reconstructed=done,
        reconstructable=reconstructable,
        phi=phi,
        overlap_with_earlier=np.array(overlaps),
        block=np.array(blocks, dtype=np.int64),
        stop_reason=stop,
    )


def summary(sel: Selection, n_tris: int) -> dict[str, Any]:
    """The selection's figures for the plan summary."""
    rec = sel.reconstructed
    n_recable = int(sel.reconstructable.sum())
    return {
        "reconstructable_triangles": n_recable,
        "selected": len(sel.selected),
        "reconstructed_pct": round(
            100.0 * np.count_nonzero(rec[sel.reconstructable]) / max(n_recable, 1), 2
        ),
        "reconstructed_all_pct": round(100.0 * np.count_nonzero(rec) / n_tris, 2),
        "reconstructed_by_condition1_pct": round(
            100.0 * np.count_nonzero(rec == 1) / max(n_recable, 1), 2
        ),
        "reconstructed_by_condition2_pct": round(
            100.0 * np.count_nonzero(rec == 2) / max(n_recable, 1), 2
        ),
        "reconstructed_by_condition3_pct": round(
            100.0 * np.count_nonzero(rec == 3) / max(n_recable, 1), 2
        ),
        "min_overlap_with_earlier": round(
            float(np.nanmin(sel.overlap_with_earlier, initial=1.0)), 4
        ),
        "image_blocks": int(sel.block.max(initial=0)) + 1,
        "stop_reason": sel.stop_reason,
    }
