"""Point uncertainty (paper, Eq. 1 and 2): covariance of a triangulated point and E-optimality.

For a point X seen by cameras i, P(X) = (sum_i J_i^T J_i / sigma^2)^-1 with J_i the 2x3
Jacobian of the pinhole projection of X in camera i; Phi = largest eigenvalue of P (m^2), the
squared largest semi-axis of the covariance ellipsoid. Fewer than two views (or a degenerate
geometry) give Phi = inf. sigma is the image noise in pixels.
"""

from __future__ import annotations

import numpy as np


def projection_jacobian_rows(
    R_world_from_cam: np.ndarray,
    x_over_z: np.ndarray,
    y_over_z: np.ndarray,
    depth_m: np.ndarray,
    fx_px: float,
    fy_px: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The two rows (p, 3) each of J = d(u, v)/dX for p camera-point pairs.

    R_world_from_cam: (p, 3, 3); x_over_z, y_over_z, depth_m: (p,) normalised image coordinates
    and depth of the point in each camera. Units: px per m.
    """
    R = np.asarray(R_world_from_cam, dtype=float)
    z = np.asarray(depth_m, dtype=float)[:, None]
    rx, ry, rz = R[:, :, 0], R[:, :, 1], R[:, :, 2]
    a0 = (fx_px / z) * (rx - np.asarray(x_over_z, dtype=float)[:, None] * rz)
    a1 = (fy_px / z) * (ry - np.asarray(y_over_z, dtype=float)[:, None] * rz)
    return a0, a1


def information_sum(
    a0: np.ndarray, a1: np.ndarray, group: np.ndarray, n_groups: int, sigma_px: float = 1.0
) -> np.ndarray:
    """Sum J^T J / sigma^2 of pairs (rows a0, a1: (p, 3)) into (n_groups, 3, 3) by `group` (p,)."""
    out = np.zeros((n_groups, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            w = a0[:, i] * a0[:, j] + a1[:, i] * a1[:, j]
            out[:, i, j] = np.bincount(group, w, n_groups)
            out[:, j, i] = out[:, i, j]
    return out / sigma_px**2


def e_optimality(information: np.ndarray) -> np.ndarray:
    """(n, 3, 3) information matrices -> (n,) Phi = largest eigenvalue of the inverse (m^2);
    inf where the matrix is singular (fewer than two independent views)."""
    info = np.asarray(information, dtype=float).reshape(-1, 3, 3)
    if len(info) == 0:
        return np.zeros(0)
    ev = np.linalg.eigvalsh(info)
    lo, hi = ev[:, 0], ev[:, 2]
    with np.errstate(divide="ignore"):
        phi = 1.0 / lo
    return np.where((lo > 1e-9 * np.maximum(hi, 1e-300)) & (lo > 0), phi, np.inf)
