"""Synthetic test scenes shared by the test modules (metres, z up, no floor, outward normals)."""

from __future__ import annotations

import numpy as np
import trimesh


def gabled_house(
    length: float = 8.0, width: float = 6.0, eave: float = 4.0, ridge: float = 6.0
) -> trimesh.Trimesh:
    """A box house with a gabled roof (ridge along x), no floor, outward normals."""
    L, W, h, H = length, width, eave, ridge
    v = np.array(
        [
            [0, 0, 0],
            [L, 0, 0],
            [L, W, 0],
            [0, W, 0],
            [0, 0, h],
            [L, 0, h],
            [L, W, h],
            [0, W, h],
            [0, W / 2, H],
            [L, W / 2, H],
        ],
        dtype=float,
    )
    f = [
        [0, 1, 5],
        [0, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [5, 6, 9],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
        [7, 4, 8],
        [4, 5, 9],
        [4, 9, 8],
        [6, 7, 8],
        [6, 8, 9],
    ]
    return trimesh.Trimesh(v, np.array(f), process=False)
