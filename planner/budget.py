"""Size estimates before the heavy planner stages: refuse in seconds what cannot fit.

Peak memory of a plan grows with three counts, each estimated before the stage that pays for it:

- triangles after subdivision (candidates take ~`BYTES_PER_TRIANGLE` each): from the face areas
  and the edge bound, before subdividing;
- neighbour pairs of the normal smoothing (16 bytes each): counted exactly around a sample of
  triangle centres with a KD-tree;
- visible camera-triangle pairs (`BYTES_PER_PAIR` each, from visibility to selection): the
  exact visibility of an evenly spread sample of the candidates, scaled to all of them.

`check` raises `PlanningError` (exit 2) naming the count, the memory it needs, what is available
and the parameters that would fit (`--r` for triangles, pairs grow as 1 / r^2). Visible pairs
that would not fit are first met by thinning the candidates at a coarser spacing
(`fit_candidates`), which the plan summary reports; only when none fits is the plan refused.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from pnd_fly.errors import PlanningError
from pnd_fly.planner import candidates as cand

log = logging.getLogger(__name__)

# Peak of visibility + histograms + selection per pair: measured 48 (Big Ben) until the 9-byte
# histograms; now about 14 (Big Ben: 3.0 GiB at 194M pairs, 0.6 GiB before visibility). Kept
# at 48 so that which spacing a scene is coarsened to (its plan) does not change (issue 13).
BYTES_PER_PAIR = 48
BYTES_PER_TRIANGLE = 1800  # measured peak of subdivision + candidates per triangle (Big Ben)
BYTES_PER_NEIGHBOUR = 24  # KD-tree pair list of the normal smoothing, per pair
TRIANGLE_AREA_FRACTION = 0.18  # mean subdivided triangle area / max_edge^2 (measured, Rivara)
BASE_BYTES = 400 * 2**20  # interpreter, libraries, visibility chunks in flight (measured)


def available_bytes() -> int | None:
    """Memory this process may still use (Linux: available physical pages), None if unknown."""
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not Linux
        return None


def memory_limit_bytes(fraction: float = 0.7) -> int | None:
    """What the planner allows itself: `fraction` of the available memory, or the value of
    the environment variable PND_FLY_MEMORY_GB when set (a cluster job's limit)."""
    env = os.environ.get("PND_FLY_MEMORY_GB")
    if env:
        return int(float(env) * 2**30)
    avail = available_bytes()
    return None if avail is None else int(fraction * avail)


def estimate_triangles(face_areas_m2: np.ndarray, max_edge_m: float) -> int:
    """Triangles of `mesh.subdivide(mesh, max_edge_m)` from the (f,) face areas: at least one
    per face, about area / (0.3 l^2) for faces much larger than l^2."""
    a = np.asarray(face_areas_m2, dtype=float)
    return int(np.maximum(1.0, a / (TRIANGLE_AREA_FRACTION * max_edge_m**2)).sum())


def estimate_neighbours(centres: np.ndarray, radius_m: float, sample: int = 2000) -> int:
    """Pairs of (n, 3) centres closer than `radius_m`, from exact counts around `sample` of them."""
    n = len(centres)
    if radius_m <= 0 or n < 2:
        return 0
    idx = np.linspace(0, n - 1, min(sample, n)).astype(np.int64)
    counts = cKDTree(centres).query_ball_point(centres[idx], radius_m, return_length=True)
    return int(0.5 * n * (float(np.mean(counts)) - 1.0))


@dataclass(frozen=True)
class Need:
    """One estimated count and the memory it needs."""

    what: str  # e.g. "visible camera-triangle pairs"
    count: int
    bytes: int


def fits(need_bytes: int, limit_bytes: int | None) -> bool:
    """True when `need_bytes` (plus the base) fits in `limit_bytes` (None: no limit)."""
    return limit_bytes is None or need_bytes + BASE_BYTES <= limit_bytes


def check(need: Need, r: float, limit_bytes: int | None, fix: str | None = None) -> None:
    """Raise `PlanningError` when `need` does not fit in `limit_bytes` (None: no limit), with
    `fix`, by default the subdivision factor r that would fit (counts grow as 1 / r^2)."""
    if limit_bytes is None or fits(need.bytes, limit_bytes):
        return
    room = max(limit_bytes - BASE_BYTES, 1)
    r_fit = math.ceil(r * math.sqrt(need.bytes / room) * 1.1)
    fix = fix or f"use --r {r_fit} or more (coarser subdivision), or a larger --gsd"
    raise PlanningError(
        f"about {need.count:,} {need.what} would need ~{need.bytes / 2**30:.1f} GB, more than "
        f"the {limit_bytes / 2**30:.1f} GB this machine allows the planner: {fix}"
    )


def check_mesh_size(
    face_areas_m2: np.ndarray,
    max_edge_m: float,
    r: float,
    smoothing_m: float,
    limit_bytes: int | None,
) -> None:
    """Refuse, from the (f,) face areas alone (before validation, subdivision or any ray),
    a mesh whose subdivided triangles or normal-smoothing neighbours would not fit."""
    a = np.asarray(face_areas_m2, dtype=float)
    n_est = estimate_triangles(a, max_edge_m)
    fix = None
    if len(a) > 0.5 * n_est:  # the mesh itself is finer than the subdivision
        edge = float(np.sqrt(a.mean() / TRIANGLE_AREA_FRACTION))
        fix = (
            f"the mesh has {len(a):,} faces of ~{edge:.2g} m, finer than the "
            f"{max_edge_m:.2g} m subdivision: simplify it (e.g. quadric decimation to "
            f"{int(a.sum() / (TRIANGLE_AREA_FRACTION * max_edge_m**2)):,} faces)"
        )
    check(
        Need("triangles after subdivision", n_est, n_est * BYTES_PER_TRIANGLE), r, limit_bytes, fix
    )
    if smoothing_m > 0 and n_est:
        # surface within the smoothing radius of a centre / mean triangle area, per triangle
        per = math.pi * smoothing_m**2 / max(float(a.sum()) / n_est, 1e-12)
        n_nb = int(0.5 * n_est * min(per, n_est))
        fix = fix or "simplify the mesh (fewer, larger faces) or use a coarser --r"
        check(
            Need("neighbour pairs for the normal smoothing", n_nb, n_nb * BYTES_PER_NEIGHBOUR),
            r,
            limit_bytes,
            fix,
        )


def sample_cameras(n_cams: int, sample: int = 192) -> np.ndarray:
    """Indices of an even spread of `sample` of `n_cams` candidates (candidates are in spatial
    order, so an even stride samples every part of the scene)."""
    return np.unique(np.linspace(0, max(n_cams - 1, 0), min(sample, n_cams)).astype(np.int64))


# Candidate spacings (fractions of the viewing distance d) tried, in order, when the visible
# pairs of the requested spacing would not fit: multiples of 0.05 d, so that the thinning cells
# of a coarser spacing are unions of the finer ones (`thinned`).
COARSER_SPACINGS = (0.1, 0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.75, 1.0)


def thinned(c: cand.Candidates, spacing_m: float, distance_m: float) -> cand.Candidates:
    """The candidates `c` thinned again at a coarser `spacing_m` (m), keeping their order.
    The thinning keeps the candidate closest to d in each cell; when `spacing_m` is a whole
    multiple of the spacing `c` was thinned at, every coarse cell is a union of fine cells, so
    its winner survived the fine thinning and the result equals placing the candidates with
    `spacing_m` directly."""
    if len(c) == 0:
        return c
    n = int(c.triangle.max()) + 1
    pos, yaw, pitch = np.zeros((n, 3)), np.zeros(n), np.zeros(n)
    pos[c.triangle], yaw[c.triangle], pitch[c.triangle] = c.positions, c.yaw_rad, c.pitch_rad
    # placement direction 0: _thin's position centre + t * dir is then the position itself
    kept, _ = cand._thin(
        pos, np.zeros((n, 3)), yaw, pitch, c.triangle, c.distance_m, spacing_m, distance_m
    )
    where = np.zeros(n, dtype=np.int64)
    where[c.triangle] = np.arange(len(c))
    idx = where[kept]  # ascending: the order of `c` is kept
    t = c.distance_m[idx]
    return dataclasses.replace(c.take(idx), n_moved=int(np.sum(np.abs(t - distance_m) > 1e-9)))


@dataclass(frozen=True)
class Fit:
    """The candidates that fit, their estimated visible pairs (None when nothing was estimated:
    the bound fits), and the spacing (fraction of d) they were thinned at; `coarsened` is set
    when that is coarser than the one asked for."""

    candidates: cand.Candidates
    pairs_estimated: int | None
    spacing: float
    coarsened: bool


def fit_candidates(
    c: cand.Candidates,
    estimate_pairs: Callable[[cand.Candidates], int],
    spacing: float,
    distance_m: float,
    r: float,
    limit_bytes: int | None,
) -> Fit:
    """Candidates whose visible pairs fit in `limit_bytes`: `c` (thinned at `spacing` d) when
    they fit, else `c` thinned at the first of `COARSER_SPACINGS` whose estimated pairs
    (`estimate_pairs`, from a sample of the cameras) fit; raises `PlanningError` when none does
    (naming the --r that would fit)."""
    est = estimate_pairs(c)
    need = Need("visible camera-triangle pairs", est, est * BYTES_PER_PAIR)
    if fits(need.bytes, limit_bytes):
        return Fit(c, est, spacing, False)
    for coarser in COARSER_SPACINGS:
        if coarser <= spacing:
            continue
        c2 = thinned(c, coarser * distance_m, distance_m)
        if not fits(int(est * len(c2) / max(len(c), 1)) * BYTES_PER_PAIR, limit_bytes):
            continue  # scaled by the candidate count: not even close, do not sample it
        est2 = estimate_pairs(c2)
        if fits(est2 * BYTES_PER_PAIR, limit_bytes):
            log.warning(
                "about %d visible pairs at candidate spacing %.2g d would not fit: "
                "coarsened to %.2g d (%d of %d candidates, about %d pairs)",
                est,
                spacing,
                coarser,
                len(c2),
                len(c),
                est2,
            )
            return Fit(c2, est2, coarser, True)
    check(need, r, limit_bytes)  # raises: not even the coarsest spacing fits
    raise AssertionError("unreachable")  # pragma: no cover
