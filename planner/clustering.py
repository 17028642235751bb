"""Camera clustering per triangle (paper, sec. 3.2): viewing-angle histograms.

For triangle T, its histogram T_H holds the cameras that see Tc, binned by the angle lambda
between Tn and the ray from Tc to the camera: bins [0, w), [w, 2w), ... up to the maximum angle
(lambda = max falls in the last bin). Stored as one flat array of camera-triangle pairs with a
bin per pair and CSR indices by camera, by triangle and by (triangle, bin) key.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pnd_fly.planner.visibility import Pairs


def bin_index(angle_rad: np.ndarray, bin_width_rad: float, max_angle_rad: float) -> np.ndarray:
    """(p,) angles -> (p,) bin numbers; the maximum angle itself belongs to the last bin."""
    n_bins = int(np.ceil(max_angle_rad / bin_width_rad - 1e-9))
    b = np.floor(np.asarray(angle_rad) / bin_width_rad + 1e-12).astype(np.int64)
    return np.clip(b, 0, n_bins - 1)


def csr(keys: np.ndarray, n_keys: int) -> tuple[np.ndarray, np.ndarray]:
    """Group indices by integer key: returns (ptr (n_keys + 1,), order (p,)) so that the
    members of key k are order[ptr[k]:ptr[k + 1]]."""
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
    """Per-triangle viewing-angle histograms over the visibility pairs."""

    pairs: Pairs
    bin: np.ndarray  # (p,) bin of each pair
    n_bins: int
    n_cams: int
    n_tris: int
    cam_ptr: np.ndarray
    cam_order: np.ndarray
    tri_ptr: np.ndarray
    tri_order: np.ndarray
    key_ptr: np.ndarray  # key = tri * n_bins + bin
    key_order: np.ndarray
    bins_mask: np.ndarray  # (n_tris,) bit b set when bin b of T_H is non-empty

    in_hist: np.ndarray  # (p,) bool: angle <= max angle (other pairs only count for overlap)

    @classmethod
    def build(
        cls, pairs: Pairs, n_cams: int, n_tris: int, bin_width_rad: float, max_angle_rad: float
    ) -> Histograms:
        """Histograms of the pairs with angle <= `max_angle_rad`; pairs seen at larger angles
        stay in the pair list (for the image-overlap test) but in no histogram."""
        in_hist = pairs.angle_rad <= max_angle_rad + 1e-9
        b = bin_index(pairs.angle_rad, bin_width_rad, max_angle_rad)
        n_bins = int(np.ceil(max_angle_rad / bin_width_rad - 1e-9))
        key = np.where(in_hist, pairs.tri.astype(np.int64) * n_bins + b, n_tris * n_bins)
        cam_ptr, cam_order = csr(pairs.cam, n_cams)
        tri_ptr, tri_order = csr(pairs.tri, n_tris)
        key_ptr, key_order = csr(key, n_tris * n_bins + 1)
        key_ptr = key_ptr[:-1]
        counts = np.diff(key_ptr).reshape(n_tris, n_bins)
        bins_mask = ((counts > 0) * (1 << np.arange(n_bins))).sum(axis=1)
        return cls(
            pairs,
            b,
            n_bins,
            n_cams,
            n_tris,
            cam_ptr,
            cam_order,
            tri_ptr,
            tri_order,
            key_ptr,
            key_order,
            bins_mask,
            in_hist,
        )

    def key(self, pair_idx: np.ndarray) -> np.ndarray:
        return self.pairs.tri[pair_idx].astype(np.int64) * self.n_bins + self.bin[pair_idx]

    def bin_counts(self) -> np.ndarray:
        """(n_tris, n_bins) cameras per bin."""
        return np.diff(self.key_ptr).reshape(self.n_tris, self.n_bins)
