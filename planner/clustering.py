"""Camera clustering per triangle (paper, sec. 3.2): viewing-angle histograms.

For triangle T, its histogram T_H holds the cameras that see Tc, binned by the angle lambda
between Tn and the ray from Tc to the camera: bins [0, w), [w, 2w), ... up to the maximum angle
(lambda = max falls in the last bin). Stored as one flat array of camera-triangle pairs with a
bin per pair and CSR indices by camera, by triangle and by (triangle, bin) key.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pnd_fly.planner.camera import Camera
from pnd_fly.planner.visibility import Pairs


def bin_index(angle_rad: np.ndarray, bin_width_rad: float, max_angle_rad: float) -> np.ndarray:
    """(p,) angles -> (p,) bin numbers; the maximum angle itself belongs to the last bin."""
    n_bins = int(np.ceil(max_angle_rad / bin_width_rad - 1e-9))
    a = np.asarray(angle_rad)
    b = np.floor(a * a.dtype.type(1.0 / bin_width_rad) + a.dtype.type(1e-6)).astype(np.int8)
    return np.clip(b, 0, n_bins - 1, out=b)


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
    starts, counts = ptr[ids], ptr[ids + 1] - ptr[ids]
    total = int(counts.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64)
    offsets = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts)
    return offsets + np.arange(total)


def gather(ptr: np.ndarray, order: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """Concatenated members of the groups `ids` of a CSR index."""
    return order[ranges(ptr, ids)]


@dataclass(frozen=True)
class Histograms:
    """Per-triangle viewing-angle histograms over the visibility pairs.

    The pairs are stored sorted by (triangle, bin), with the pairs seen at more than the
    maximum angle (kept for the overlap test only) in an extra slot after the last bin. So the
    pairs of a triangle, and of one bin of one triangle, are contiguous runs; `cam_order` lists
    the pairs of each camera. Per pair only what selection needs is kept (12 bytes): camera,
    triangle, bin and the overlap-grid cell of the triangle centre in the image; projection
    Jacobians are recomputed from `centres` and `positions` when needed.
    """

    cam: np.ndarray  # (p,) int32 camera of each pair, sorted by slot = tri * (n_bins + 1) + bin
    tri: np.ndarray  # (p,) int32 triangle
    bin: np.ndarray  # (p,) int8 bin (n_bins for pairs outside the histograms)
    cell: np.ndarray  # (p,) int16 cell of the overlap grid holding the centre in the image
    in_hist: np.ndarray  # (p,) bool: angle <= max angle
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

    def __len__(self) -> int:
        return len(self.cam)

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
        """Histograms of the pairs with angle <= `max_angle_rad`; pairs seen at larger angles
        stay in the pair list (for the image-overlap test) but in no histogram.

        centres: (n_tris, 3) triangle centres; positions: (n_cams, 3) camera centres (local).
        """
        n_tris, n_cams = len(centres), len(positions)
        n_bins = int(np.ceil(max_angle_rad / bin_width_rad - 1e-9))
        in_hist = pairs.angle_rad <= max_angle_rad + 1e-6
        b = bin_index(pairs.angle_rad, bin_width_rad, max_angle_rad)
        b[~in_hist] = n_bins
        slot = pairs.tri * np.int32(n_bins + 1) + b
        slot_ptr, order = csr(slot, n_tris * (n_bins + 1))
        del slot
        gx, gy = grid
        col = np.minimum((pairs.u_px * np.float32(gx / camera.width_px)).astype(np.int16), gx - 1)
        row = np.minimum((pairs.v_px * np.float32(gy / camera.height_px)).astype(np.int16), gy - 1)
        cell = np.clip(col, 0, None) + np.int16(gx) * np.clip(row, 0, None)
        del col, row
        if np.all(pairs.cam[1:] >= pairs.cam[:-1]):  # visibility emits pairs by camera
            cam_ptr = np.zeros(n_cams + 1, dtype=np.int64)
            np.cumsum(np.bincount(pairs.cam, minlength=n_cams), out=cam_ptr[1:])
            cam_order = np.empty(len(order), dtype=np.int32 if len(order) < 2**31 else np.int64)
            cam_order[order] = np.arange(len(order), dtype=cam_order.dtype)
        else:
            cam_ptr, cam_order = csr(pairs.cam[order], n_cams)
        tri_ptr = slot_ptr[:: n_bins + 1]
        counts = np.diff(slot_ptr).reshape(n_tris, n_bins + 1)[:, :n_bins]
        bins_mask = ((counts > 0) * (1 << np.arange(n_bins))).sum(axis=1)
        return cls(
            cam=np.ascontiguousarray(pairs.cam[order], dtype=np.int32),
            tri=np.ascontiguousarray(pairs.tri[order], dtype=np.int32),
            bin=b[order],
            cell=cell[order],
            in_hist=in_hist[order],
            n_bins=n_bins,
            n_cams=n_cams,
            n_tris=n_tris,
            grid=(gx, gy),
            centres=np.asarray(centres, dtype=float),
            positions=np.asarray(positions, dtype=float),
            cam_ptr=cam_ptr,
            cam_order=cam_order,
            tri_ptr=tri_ptr,
            slot_ptr=slot_ptr,
            bins_mask=bins_mask,
        )

    def slot(self, pair_idx: np.ndarray) -> np.ndarray:
        """(k,) the (triangle, bin) slot of pairs."""
        return self.tri[pair_idx].astype(np.int64) * (self.n_bins + 1) + self.bin[pair_idx]

    def bin_counts(self) -> np.ndarray:
        """(n_tris, n_bins) cameras per bin."""
        return np.diff(self.slot_ptr).reshape(self.n_tris, self.n_bins + 1)[:, : self.n_bins]

    def cam_pairs(self, c: int) -> np.ndarray:
        """Positions of the pairs of camera c."""
        return self.cam_order[self.cam_ptr[c] : self.cam_ptr[c + 1]]
