"""Synthetic images of a mesh: Embree ray casting with a procedural, world-fixed texture.

The texture needs no UVs: the albedo of a surface point is multi-octave value noise evaluated
at the point's 3D coordinates in the `local` frame, so every view of the same point sees the
same pattern (which is what structure-from-motion needs). Shading is Lambertian with one fixed
light direction plus ambient light; rays that hit nothing show a uniform sky (`SKY_VALUE`).
Images are 8-bit grayscale, row-major (v, u), OpenCV pixel convention (pixel centres at
integer + 0.5 of the continuous coordinates in which (cx, cy) is given). Rendering is pure
numpy on top of Embree and therefore deterministic: the same inputs give the same bytes.
"""

from __future__ import annotations

import logging

import numpy as np
import trimesh

from pnd_fly.errors import InputError
from pnd_fly.planner.camera import Camera
from pnd_fly.planner.raycast import RayCaster

log = logging.getLogger(__name__)

SKY_VALUE = 235
"""Gray value (0-255) of pixels whose ray hits no surface."""

LIGHT_DIR_LOCAL = np.array([0.35, 0.25, 0.90]) / np.linalg.norm([0.35, 0.25, 0.90])
"""(3,) unit vector towards the light, local frame."""

_OCTAVES = 5
_AMBIENT = 0.5


def with_ground_plane(
    mesh: trimesh.Trimesh, ground_z_m: float | None = None, half_extent_m: float = 60.0
) -> trimesh.Trimesh:
    """`mesh` plus a square ground plane at `ground_z_m` (default: the lowest vertex), centred
    on the mesh's bounding box, `half_extent_m` beyond it on every side; normal up (local
    frame). The ground takes the same world-fixed texture as the building when rendered, as
    the real ground around a building gives features too. Returns a new mesh."""
    z = float(mesh.vertices[:, 2].min()) if ground_z_m is None else float(ground_z_m)
    lo = mesh.bounds[0, :2] - half_extent_m
    hi = mesh.bounds[1, :2] + half_extent_m
    quad = np.array([[lo[0], lo[1], z], [hi[0], lo[1], z], [hi[0], hi[1], z], [lo[0], hi[1], z]])
    n = len(mesh.vertices)
    faces = np.array([[n, n + 1, n + 2], [n, n + 2, n + 3]])
    return trimesh.Trimesh(
        np.concatenate([mesh.vertices, quad]),
        np.concatenate([mesh.faces, faces]),
        process=False,
    )


_SALT = np.uint64(0xD6E8FEB86659FD93)
_PRIMES = (
    np.uint64(0x9E3779B97F4A7C15),
    np.uint64(0xC2B2AE3D27D4EB4F),
    np.uint64(0x165667B19E3779F9),
)


def _hash_value(h: np.ndarray) -> np.ndarray:
    """(k,) uint64 keys -> (k,) float32 in [0, 1): the splitmix64 finaliser."""
    h = (h ^ (h >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    h = (h ^ (h >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    h ^= h >> np.uint64(31)
    return (h >> np.uint64(40)).astype(np.float32) * np.float32(1.0 / (1 << 24))


def value_noise(points_local_m: np.ndarray, cell_m: float, octave: int = 0) -> np.ndarray:
    """Smooth value noise in [0, 1) at (k, 3) points with lattice spacing `cell_m` (m).

    Trilinear interpolation (smoothstep fade) of random lattice values: a hash of the integer
    lattice coordinates and the octave (fixed: the same texture in every run). It never
    repeats; the 64-cell lookup table used before did, and a wall's texture came back every
    12.8 m: SIFT matched the copies on tall walls and the models folded. Returns (k,) float32.
    """
    q = np.asarray(points_local_m, dtype=np.float64) / cell_m
    base = np.floor(q)
    f = (q - base).astype(np.float32)
    f = f * f * (3.0 - 2.0 * f)
    with np.errstate(over="ignore"):
        keys = [base[:, a].astype(np.int64).astype(np.uint64) * _PRIMES[a] for a in range(3)]
        kx, ky = keys[0] + np.uint64(octave + 1) * _SALT, keys[1]
        out = np.zeros(len(q), dtype=np.float32)
        for hx, wx in ((kx, 1.0 - f[:, 0]), (kx + _PRIMES[0], f[:, 0])):
            for hy, wy in ((ky, 1.0 - f[:, 1]), (ky + _PRIMES[1], f[:, 1])):
                v0 = _hash_value(hx + hy + keys[2])
                v1 = _hash_value(hx + hy + keys[2] + _PRIMES[2])
                out += (wx * wy) * (v0 + f[:, 2] * (v1 - v0))
    return out


def albedo(points_local_m: np.ndarray, cell_m: float) -> np.ndarray:
    """Texture albedo in [0, 1] at (k, 3) surface points: `_OCTAVES` octaves of value noise.

    The finest octave has lattice spacing `cell_m`; each coarser one doubles it (weight
    doubles too, so coarse structure dominates but fine detail stays). Contrast is stretched
    so the result spans roughly [0.05, 0.95].
    """
    total = np.zeros(len(points_local_m), dtype=np.float32)
    weight_sum = 0.0
    for octave in range(_OCTAVES):
        w = 0.6**octave
        total += w * value_noise(points_local_m, cell_m * 2.0**octave, octave)
        weight_sum += w
    a = total / weight_sum
    return np.clip(0.5 + (a - 0.5) * 2.6, 0.03, 0.97)


def render_view(
    mesh: trimesh.Trimesh,
    camera: Camera,
    position_local_m: np.ndarray,
    R_world_from_cam: np.ndarray,
    downscale: int = 1,
    texture_cell_m: float = 0.05,
    caster: RayCaster | None = None,
) -> np.ndarray:
    """Render one view. Returns a (H // downscale, W // downscale) uint8 grayscale image.

    position_local_m: (3,) camera centre, local frame (m). R_world_from_cam: (3, 3), columns are
    the camera's x right, y down, z forward axes in the local frame. `downscale` K renders at
    1/K resolution with intrinsics scaled accordingly (fx/K, cx/K...). `texture_cell_m` is the
    finest texture scale in metres (choose a few output pixels' GSD for SfM). `caster`:
    pass `RayCaster(mesh)` to reuse its acceleration structure across views.
    """
    if downscale < 1 or int(downscale) != downscale:
        raise InputError(f"downscale must be a positive integer, got {downscale!r}")
    if texture_cell_m <= 0:
        raise InputError(f"texture cell must be > 0 m, got {texture_cell_m!r}")
    k = int(downscale)
    width, height = camera.width_px // k, camera.height_px // k
    fx, fy = camera.fx_px / k, camera.fy_px / k
    cx, cy = camera.cx_px / k, camera.cy_px / k
    u = (np.arange(width) + 0.5 - cx) / fx
    v = (np.arange(height) + 0.5 - cy) / fy
    uu, vv = np.meshgrid(u, v)
    dirs_cam = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size)], axis=1)
    R = np.asarray(R_world_from_cam, dtype=float)
    dirs = dirs_cam @ R.T
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    origins = np.broadcast_to(np.asarray(position_local_m, dtype=float), dirs.shape)
    tri, loc = (caster or RayCaster(mesh)).first_hit_location(origins, dirs)
    image = np.full(width * height, float(SKY_VALUE))
    hit = tri >= 0
    if np.any(hit):
        normals = mesh.face_normals[tri[hit]]
        facing = np.einsum("ij,ij->i", normals, -dirs[hit])
        normals = np.where(facing[:, None] < 0, -normals, normals)  # light both sides
        lambert = np.clip(normals @ LIGHT_DIR_LOCAL, 0.0, 1.0)
        shade = _AMBIENT + (1.0 - _AMBIENT) * lambert
        image[hit] = 255.0 * albedo(loc[hit], texture_cell_m) * shade
    return np.clip(np.rint(image), 0, 255).astype(np.uint8).reshape(height, width)
