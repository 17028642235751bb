"""Camera clustering per triangle (paper, sec. 3.2): viewing-angle histograms.

For triangle T, its histogram T_H holds the cameras that see Tc, binned by the angle lambda
between Tn and the ray from Tc to the camera: bins [0, w), [w, 2w), ... up to the maximum angle
(lambda = max falls in the last bin). Stored as one flat array of camera-triangle pairs with a
bin per pair and CSR indices by camera, by triangle and by (triangle, bin) key.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numba
import numpy as np

from pnd_fly.errors import PlanningError
from pnd_fly.planner import memory
from pnd_fly.planner.camera import Camera
from pnd_fly.planner.visibility import Pairs


def bin_index(angle_rad: np.ndarray, bin_width_rad: float, max_angle_rad: float) -> np.ndarray:
    """(p,) angles -> (p,) bin numbers; the maximum angle itself belongs to the last bin."""
    n_bins = int(np.ceil(max_angle_rad / bin_width_rad - 1e-9))
    a = np.asarray(angle_rad)
    b = np.floor(a * a.dtype.type(1.0 / bin_width_rad) + a.dtype.type(1e-6)).astype(np.int8)
    return np.clip(b, 0, n_bins - 1, out=b)


@functools.lru_cache(maxsize=None, typed=True)  # typed: float and np.float64 compare apart
def _cos_thresholds(bin_width_rad: float, max_angle_rad: float) -> tuple[np.float32, ...]:
    """For k = 1 .. n_bins, the least float32 cosine whose bin is below k. The bin of a pair,
    `bin_index` of its float32 `np.arccos` (n_bins beyond the maximum angle + 1e-6: in no
    histogram), is a non-increasing step function of the cosine, so `_reduce_pairs` takes it as
    the number of these thresholds above the cosine, without an arccos per pair. Found
    by bisection over the float32 values of [-1, 1] in order, with this numpy's float32
    `np.arccos`: exact because that is monotone on [-1, 1] (checked on all 2,130,706,434 float32
    values there, bench_planner.md; `tests/test_scale.py` checks the thresholds' neighbours)."""
    n_bins = int(np.ceil(max_angle_rad / bin_width_rad - 1e-9))

    def f32(key: int) -> np.ndarray:  # (1,) the key-th float32 from 0 (negative: below 0)
        return np.array([key if key >= 0 else (-key) | 0x80000000], dtype=np.uint32).view(
            np.float32
        )

    def bin_at(key: int) -> int:
        a = np.arccos(f32(key))
        b = bin_index(a, bin_width_rad, max_angle_rad)
        b[a > max_angle_rad + 1e-6] = n_bins
        return int(b[0])

    out = []
    for k in range(1, n_bins + 1):
        lo, hi = -0x3F800000, 0x3F800000  # -1.0, 1.0: bin(lo) >= k unless every bin is < k
        if bin_at(lo) < k:
            out.append(np.float32(-1.0))
            continue
        while hi - lo > 1:  # bin(lo) >= k > bin(hi)
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if bin_at(mid) >= k else (lo, mid)
        out.append(f32(hi)[0])
    return tuple(out)


def csr(keys: np.ndarray, n_keys: int) -> tuple[np.ndarray, np.ndarray]:
    """Group indices by integer key: returns (ptr (n_keys + 1,), order (p,)) so that the
    members of key k are order[ptr[k]:ptr[k + 1]]."""
    if n_keys < 2**31 and keys.dtype != np.int32:
        keys = keys.astype(np.int32)
    order = np.argsort(keys, kind="stable")
    ptr = np.zeros(n_keys + 1, dtype=np.int64)
    np.cumsum(np.bincount(keys, minlength=n_keys), out=ptr[1:])
    return ptr, order


def ranges(ptr: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Concatenated positions ptr[i]:ptr[i + 1] for every i in `ids` (positions in the order)."""
    ids = np.asarray(ids, dtype=np.int64)
    return runs(ptr[ids], ptr[ids + 1])


def runs(starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Concatenated starts[i]:ends[i] (int64). One cumulative sum over unit steps, with a jump
    at the head of every run."""
    keep = ends > starts
    starts, ends = starts[keep], ends[keep]
    if len(starts) == 0:
        return np.zeros(0, dtype=np.int64)
    counts = ends - starts
    step = np.ones(int(counts.sum()), dtype=np.int64)
    step[0] = starts[0]
    step[np.cumsum(counts[:-1])] = starts[1:] - ends[:-1] + 1
    return np.cumsum(step, out=step)


def gather(ptr: np.ndarray, order: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Concatenated members of the groups `ids` of a CSR index."""
    return order[ranges(ptr, ids)]


@dataclass(frozen=True)
class Histograms:
    """Per-triangle viewing-angle histograms over the visibility pairs.

    The pairs are stored sorted by (triangle, bin), with the pairs seen at more than the
    maximum angle (kept for the overlap test only) in an extra slot after the last bin. So the
    pairs of a triangle, and of one bin of one triangle, are contiguous runs; `cam_order` lists
    the pairs of each camera. Per pair only what selection needs is kept (8 bytes with
    `cam_order`): camera and the overlap-grid cell of the triangle centre in the image, as one
    key (`cams`, `cells`); the triangle and bin follow from the run holding the pair
    (`slot_of`), projection Jacobians are recomputed from `centres` and `positions` when needed.
    """

    # (p,) uint32 (uint64 beyond 2^32 keys) camera << cell_bits | overlap-grid cell of the
    # centre in the camera's image, of each pair, sorted by slot = tri * (n_bins + 1) + bin
    key: np.ndarray
    cell_bits: int  # bits of the cell in `key` (`cell_bits`)
    n_bins: int
    n_cams: int
    n_tris: int
    grid: tuple[int, int]  # overlap grid (columns, rows)
    centres: np.ndarray  # (n_tris, 3) triangle centres (local m)
    positions: np.ndarray  # (n_cams, 3) camera centres (local m)
    cam_ptr: np.ndarray
    cam_order: np.ndarray
    tri_ptr: np.ndarray  # (n_tris + 1,) pairs of triangle t: tri_ptr[t]:tri_ptr[t + 1]
    slot_ptr: np.ndarray  # (n_tris * (n_bins + 1) + 1,)
    bins_mask: np.ndarray  # (n_tris,) bit b set when bin b of T_H is non-empty
    cam_hist_count: np.ndarray  # (n_cams,) pairs of each camera in some T_H (its support)
    cells_seen: np.ndarray  # (n_cams,) distinct overlap-grid cells each camera's centres occupy
    # room for one copy of `key` (the selection's `_OpenPairs`), faulted in in the background
    key_room: memory.Prefaulted | None = field(default=None, compare=False, repr=False)

    def __len__(self) -> int:
        return len(self.key)

    def cams(self, pair_idx: np.ndarray) -> np.ndarray:
        """(k,) cameras (unsigned ints) of the pairs at positions `pair_idx` (k,)."""
        return self.key[pair_idx] >> self.key.dtype.type(self.cell_bits)

    def cells(self, pair_idx: np.ndarray) -> np.ndarray:
        """(k,) overlap-grid cells (unsigned ints) of the triangle centres in the cameras' images,
        of the pairs at positions `pair_idx` (k,)."""
        return self.key[pair_idx] & self.key.dtype.type((1 << self.cell_bits) - 1)

    @classmethod
    def build(
        cls,
        pairs: Pairs,
        centres: np.ndarray,
        positions: np.ndarray,
        camera: Camera,
        bin_width_rad: float,
        max_angle_rad: float,
        grid: tuple[int, int] = (16, 12),
    ) -> Histograms:
        """Histograms of the pairs (sorted by camera) with angle <= `max_angle_rad`; pairs seen
        at larger angles stay in the pair list (for the image-overlap test) but in no histogram.

        centres: (n_tris, 3) triangle centres; positions: (n_cams, 3) camera centres (local).
        """
        if np.any(pairs.cam[1:] < pairs.cam[:-1]):
            o = np.argsort(pairs.cam, kind="stable")
            pairs = Pairs(
                *(
                    f[o]
                    for f in (
                        pairs.cam,
                        pairs.tri,
                        pairs.cos_angle,
                        pairs.u_px,
                        pairs.v_px,
                        pairs.depth_m,
                    )
                )
            )
        return cls.from_chunks(
            [(0, pairs)], centres, positions, camera, bin_width_rad, max_angle_rad, grid
        )

    @classmethod
    def from_chunks(
        cls,
        chunks: Iterable[tuple[int, Pairs]],
        centres: np.ndarray,
        positions: np.ndarray,
        camera: Camera,
        bin_width_rad: float,
        max_angle_rad: float,
        grid: tuple[int, int] = (16, 12),
        max_pairs: int | None = None,
    ) -> Histograms:
        """`build` from a stream of camera chunks (see `reduce_chunks`)."""
        reduced = reduce_chunks(
            chunks,
            len(centres),
            len(positions),
            camera,
            bin_width_rad,
            max_angle_rad,
            grid,
            max_pairs,
        )
        return cls.from_reduced(reduced, centres, positions)

    @classmethod
    def from_reduced(
        cls, reduced: ReducedPairs, centres: np.ndarray, positions: np.ndarray
    ) -> Histograms:
        """Scatter the reduced pairs into slot order by a counting sort, stable (camera order
        within a slot), and index the pairs by camera: each pair's destination overwrites its
        slot in `reduced.slot` (camera order), which becomes `cam_order` (no fresh array: on
        this VM fresh memory is the cost, bench_planner.md); count the distinct cells of each
        camera on the way (`_scatter_pairs`). Empties `reduced`."""
        n_tris, n_cams, n_bins, n_pairs = (
            len(centres),
            len(positions),
            reduced.n_bins,
            len(reduced),
        )
        slot_ptr = np.zeros(len(reduced.slot_count) + 1, dtype=np.int64)
        np.cumsum(reduced.slot_count, out=slot_ptr[1:])
        bits = cell_bits(reduced.grid)
        # written at random (the scatter), in small pages faulted in as written: in numpy's
        # huge pages grid16's 0.8 GB of fresh memory cost 2.3-2.9 s of system time here
        # (0.4 in small pages), populated first the scatter was slower (bench_planner.md)
        key = memory.empty(n_pairs, key_dtype(n_cams, reduced.grid), fault_in=False)
        room = memory.Prefaulted(n_pairs, key.dtype)  # while the scatter runs
        cells_seen = np.zeros(n_cams, dtype=np.int64)
        cam_order = reduced.slot
        # two threads (numba releases the GIL): the cameras before m fill each slot from its
        # start, those from m on from its end (last camera first): the same destinations
        per_cam = reduced.cam_count
        m = int(np.searchsorted(np.cumsum(per_cam), n_pairs // 2))
        qm = int(per_cam[:m].sum())
        up, down = slot_ptr[:-1].copy(), slot_ptr[1:].copy()
        parts = (
            (per_cam[:m], cam_order[:qm], reduced.cell[:qm], up, cells_seen[:m], 0, False),
            (per_cam[m:], cam_order[qm:], reduced.cell[qm:], down, cells_seen[m:], m, True),
        )

        def scatter(part: tuple) -> None:
            per, slots, cells, fill, seen, cam0, from_end = part
            _scatter_pairs(per, slots, cells, fill, key, bits, seen, cam0, from_end)

        with ThreadPoolExecutor(2) as pool:
            list(pool.map(scatter, parts))
        reduced.slot = reduced.cell = np.zeros(0, dtype=cam_order.dtype)  # the cells freed
        if not np.array_equal(up, down):  # a camera listed a triangle twice
            raise ValueError("duplicate camera-triangle pairs in the visibility chunks")
        cam_ptr = np.zeros(n_cams + 1, dtype=np.int64)
        np.cumsum(reduced.cam_count, out=cam_ptr[1:])
        counts = np.diff(slot_ptr).reshape(n_tris, n_bins + 1)[:, :n_bins]
        bins_mask = ((counts > 0) * (1 << np.arange(n_bins))).sum(axis=1)
        return cls(
            key=key,
            cell_bits=bits,
            n_bins=n_bins,
            n_cams=n_cams,
            n_tris=n_tris,
            grid=reduced.grid,
            centres=np.asarray(centres, dtype=float),
            positions=np.asarray(positions, dtype=float),
            cam_ptr=cam_ptr,
            cam_order=cam_order,
            tri_ptr=np.ascontiguousarray(slot_ptr[:: n_bins + 1]),
            slot_ptr=slot_ptr,
            bins_mask=bins_mask,
            cam_hist_count=reduced.cam_hist_count,
            cells_seen=cells_seen,
            key_room=room,
        )

    def slot_of(self, pair_idx: np.ndarray) -> np.ndarray:
        """(k,) int64 (triangle, bin) slot tri * (n_bins + 1) + bin of the pairs at positions
        `pair_idx` (k,): the run of `slot_ptr` holding each (no stored array): the triangle's
        by a binary search of `tri_ptr` (grid16: 1.7 MB, 5x fewer runs than `slot_ptr`), then
        the bin by its n_bins slot ends (np.searchsorted(slot_ptr, pair_idx, "right") - 1)."""
        idx = np.asarray(pair_idx)
        slot = (np.searchsorted(self.tri_ptr, idx, side="right") - 1) * (self.n_bins + 1)
        ends = slot + 1
        for _ in range(self.n_bins):
            slot += self.slot_ptr[ends] <= idx
            ends += 1
        return slot

    def tri_bin_of(self, pair_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(k,) int64 triangle and (k,) int64 bin (n_bins beyond the maximum angle) of pairs."""
        return np.divmod(self.slot_of(pair_idx), self.n_bins + 1)

    def in_hist(self) -> np.ndarray:
        """(p,) bool, a new array: the pair's angle is at most the maximum angle (in T_H)."""
        in_bins = np.arange(self.n_bins + 1) < self.n_bins
        return np.repeat(np.tile(in_bins, self.n_tris), np.diff(self.slot_ptr))

    def bin_counts(self) -> np.ndarray:
        """(n_tris, n_bins) cameras per bin."""
        return np.diff(self.slot_ptr).reshape(self.n_tris, self.n_bins + 1)[:, : self.n_bins]

    def cam_pairs(self, c: int) -> np.ndarray:
        """Positions of the pairs of camera c."""
        return self.cam_order[self.cam_ptr[c] : self.cam_ptr[c + 1]]


@numba.njit(cache=True, nogil=True)
def _scatter_pairs(
    per_cam: np.ndarray,
    slot: np.ndarray,
    cell: np.ndarray,
    fill: np.ndarray,
    key: np.ndarray,
    bits: int,
    cells_seen: np.ndarray,
    cam0: int,
    down: bool,
) -> None:
    """`Histograms.from_reduced`'s pass over the reduced pairs of cameras cam0 + j (camera
    cam0 + j has per_cam[j] of them, their `slot` and `cell` camera-major): each pair's
    destination in slot order is the next free position `fill` of its slot (a counting sort,
    stable: camera order within a slot), where its key camera << bits | cell goes, and
    overwrites its slot (`slot` becomes the camera index: the destinations in camera order);
    each camera's distinct cells go to `cells_seen` (per_cam's cameras). `down`: `fill` holds
    the slots' ends and each slot fills from its end, the cameras last to first (the same
    positions as from the front). A camera's reads of `fill` all precede its writes, so a
    triangle listed twice by one camera leaves `fill` short of where the other side's ends
    (the caller's check), as numpy's gather then scatter did. Compiled: one pass, no
    temporaries per camera (numpy's gathers per camera cost grid16 1.2 s of Python calls)."""
    seen = np.zeros(1 << bits, dtype=np.bool_)
    dest = np.empty(max(np.int64(per_cam.max()) if len(per_cam) else 0, 1), dtype=np.int64)
    q0 = np.int64(len(slot)) if down else np.int64(0)
    for jj in range(len(per_cam)):
        j = len(per_cam) - 1 - jj if down else jj
        n = per_cam[j]
        if down:
            q0 -= n
        cam_key = np.int64(cam0 + j) << bits
        for i in range(n):
            dest[i] = fill[slot[q0 + i]] - (1 if down else 0)
        distinct = 0
        for i in range(n):
            q, d = q0 + i, dest[i]
            fill[slot[q]] = d + (0 if down else 1)
            slot[q] = d
            cl = np.int64(cell[q])
            key[d] = cam_key | cl
            if not seen[cl]:
                seen[cl] = True
                distinct += 1
        for i in range(n):
            seen[np.int64(cell[q0 + i])] = False
        cells_seen[j] = distinct
        if not down:
            q0 += n


def cell_dtype(grid: tuple[int, int]) -> type[np.unsignedinteger] | type[np.signedinteger]:
    """The narrowest integer type of the cells of an overlap grid (columns, rows)."""
    return np.uint8 if grid[0] * grid[1] <= 256 else np.int16


def cell_bits(grid: tuple[int, int]) -> int:
    """Bits of an overlap grid's (columns, rows) cell in a pair's key (`Histograms.key`)."""
    return max(1, (grid[0] * grid[1] - 1).bit_length())


def key_dtype(n_cams: int, grid: tuple[int, int]) -> type[np.unsignedinteger]:
    """The type of the pairs' keys camera << `cell_bits` | cell: uint32 while they fit."""
    return np.uint32 if n_cams << cell_bits(grid) <= 2**32 else np.uint64


FIRST_PAIRS = 1 << 25
"""Room for this many reduced pairs at first; doubled whenever a chunk does not fit."""


class _PairBuffer:
    """The slot and cell arrays of `ReducedPairs`, written chunk by chunk (views of the free
    room for the caller to write: no copy later), in small pages faulted in as written (written
    and read in order: numpy's huge pages cost 6x more to fault in on this VM, bench_planner.md),
    grown in place (`memory.resized`: remapped, not copied)."""

    def __init__(self, n_slots: int, cell_type: type[np.integer]) -> None:
        self.n_slots = n_slots
        self.slot = memory.empty(FIRST_PAIRS, self._slot_type(FIRST_PAIRS), fault_in=False)
        self.cell = memory.empty(FIRST_PAIRS, cell_type, fault_in=False)
        self.n = 0

    def _slot_type(self, capacity: int) -> type[np.signedinteger]:
        """int32 while slots and positions (the slots become `cam_order`) fit, else int64."""
        return np.int32 if max(self.n_slots, capacity) < 2**31 else np.int64

    def reserve(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Room for k more pairs: their (k,) slot and cell views, for the caller to write before
        the next call (which may move the arrays)."""
        if self.n + k > len(self.slot):
            capacity = max(2 * len(self.slot), self.n + k)
            if self._slot_type(capacity) != self.slot.dtype:  # beyond 2^31 pairs: int64
                self.slot = self.slot[: self.n].astype(self._slot_type(capacity))
            self.slot = memory.resized(self.slot, capacity)
            self.cell = memory.resized(self.cell, capacity)
        views = self.slot[self.n : self.n + k], self.cell[self.n : self.n + k]
        self.n += k
        return views

    def close(self) -> tuple[np.ndarray, np.ndarray]:
        """The (n,) slot and cell arrays of the pairs written (the room beyond released)."""
        return memory.resized(self.slot, self.n), memory.resized(self.cell, self.n)


@dataclass
class ReducedPairs:
    """Visibility chunks reduced to 5 bytes per pair (9 beyond 2^31 slots or pairs), in camera
    order, with the counts a counting sort needs: `slot` tri * (n_bins + 1) + bin (int32, or
    int64 beyond 2^31 slots or pairs) and `cell` (`cell_dtype`) of each pair, camera by camera
    (camera j's pairs follow those of the cameras before it, `cam_count[j]` of them); emptied by
    `Histograms.from_reduced` (`slot` becomes its `cam_order`)."""

    slot: np.ndarray  # (p,)
    cell: np.ndarray  # (p,)
    slot_count: np.ndarray  # (n_tris * (n_bins + 1),) pairs per (triangle, bin) slot
    cam_count: np.ndarray  # (n_cams,) pairs per camera
    cam_hist_count: np.ndarray  # (n_cams,) of them, pairs at up to the maximum angle
    n_bins: int
    grid: tuple[int, int]
    n_rays: int  # segments tested (visibility's `Pairs.n_tested`, summed)
    n_cast: int = 0  # of them, rays cast (`Pairs.n_cast`, summed)

    def __len__(self) -> int:
        return int(self.cam_count.sum())


def reduce_chunks(
    chunks: Iterable[tuple[int, Pairs]],
    n_tris: int,
    n_cams: int,
    camera: Camera,
    bin_width_rad: float,
    max_angle_rad: float,
    grid: tuple[int, int] = (16, 12),
    max_pairs: int | None = None,
    on_chunk: Callable[[int, int], None] | None = None,
) -> ReducedPairs:
    """Reduce a stream of camera chunks (first camera, pairs with `cam` counted from it, in
    camera order, as `visibility.iter_visible_pairs` yields them) at once to what the histograms
    keep: the (triangle, bin) slot (bin n_bins beyond the maximum angle) and overlap-grid cell.
    `Histograms.from_reduced` turns these 5 bytes into the 8-byte form (its camera index in
    place of the slots, 4 new bytes of key; the full pair list of `visibility.Pairs` takes 24
    alone). More than `max_pairs` pairs raise `PlanningError` (memory guard, before the chunk
    that exceeds them is written). `on_chunk(cameras, pairs)` is called per chunk."""
    n_bins = int(np.ceil(max_angle_rad / bin_width_rad - 1e-9))
    gx, gy = grid
    slot_count = np.zeros(n_tris * (n_bins + 1), dtype=np.int64)
    cam_count = np.zeros(n_cams, dtype=np.int64)
    cam_hist_count = np.zeros(n_cams, dtype=np.int64)
    buffer = _PairBuffer(len(slot_count), cell_dtype((gx, gy)))
    n_pairs = n_rays = n_cast = 0
    thresholds = np.array(_cos_thresholds(bin_width_rad, max_angle_rad), dtype=np.float32)
    scale = np.float32(gx / camera.width_px), np.float32(gy / camera.height_px)
    for start, p in chunks:
        # pairs per camera of the chunk (p.cam is sorted): as bincount, without a pass over p
        n_c = int(p.cam[-1]) + 1 if len(p) else 0
        cams = np.diff(np.searchsorted(p.cam, np.arange(n_c + 1, dtype=p.cam.dtype)))
        cam_count[start : start + len(cams)] += cams
        n_pairs += len(p)
        if max_pairs is not None and n_pairs > max_pairs:
            raise PlanningError(
                f"more than {max_pairs:,} camera-triangle pairs after {start + len(cams)} of "
                f"{n_cams} cameras: too large for this machine's memory; "
                "raise --r (coarser subdivision) or --gsd"
            )
        slot, cell = buffer.reserve(len(p))
        _reduce_pairs(
            p.cos_angle, p.u_px, p.v_px, p.tri, p.cam, thresholds, gx, gy, *scale, slot, cell,
            slot_count, cam_hist_count[start : start + len(cams)],
        )  # fmt: skip
        del slot, cell  # no view into the buffer while it grows
        n_rays += p.n_tested
        n_cast += p.n_cast
        if on_chunk:
            on_chunk(start, len(p))
    return ReducedPairs(
        *buffer.close(), slot_count, cam_count, cam_hist_count, n_bins, (gx, gy), n_rays, n_cast
    )


@numba.njit(cache=True, nogil=True)
def _reduce_pairs(
    cos: np.ndarray,
    u_px: np.ndarray,
    v_px: np.ndarray,
    tri: np.ndarray,
    cam: np.ndarray,
    thresholds: np.ndarray,
    gx: int,
    gy: int,
    sx: np.float32,
    sy: np.float32,
    slot: np.ndarray,
    cell: np.ndarray,
    slot_count: np.ndarray,
    hist_count: np.ndarray,
) -> None:
    """`reduce_chunks`' pass over one chunk's pairs (p,): the bin (the number of the float32
    `thresholds`, `_cos_thresholds`, above the float32 cosine; n_bins beyond the maximum
    angle), the slot tri * (n_bins + 1) + bin into `slot` (p,), the overlap-grid cell
    col + gx row into `cell` (p,), col = int(u * sx) clipped to [0, gx - 1] (float32 product,
    sx = float32(gx / width); row the same of v), counts slot_count[slot] += 1 and, for the
    pairs in a histogram, hist_count[cam] += 1 (cam: the chunk's cameras). Compiled: one pass
    (numpy's eight over each chunk, and its scatter of the slot counts, cost grid16's main
    thread ~3 s, bench_planner.md), the same integers."""
    n_bins = len(thresholds)
    for i in range(len(cos)):
        c = cos[i]
        b = 0
        for k in range(n_bins):
            b += c < thresholds[k]
        s = tri[i] * (n_bins + 1) + b
        slot[i] = s
        slot_count[s] += 1
        if b < n_bins:
            hist_count[cam[i]] += 1
        col = min(max(int(u_px[i] * sx), 0), gx - 1)  # int(): truncation, as astype
        row = min(max(int(v_px[i] * sy), 0), gy - 1)
        cell[i] = col + row * gx
