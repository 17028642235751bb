"""Track fill (departure from the paper, README "Track fill"): orbit views added where the
plan's predicted feature tracks are too short (`pnd-fly plan --fill-views N`).

SfM keeps a surface point when a track of at least three images holds it (COLMAP keeps almost
no point of a track of two: `planner.selection`, "Matchable views"), and a track grows only
along image pairs that SIFT matches *on that surface*. The selection counts the views within
40 deg of a triangle's normal in 1-D angle bins; it does not ask whether those views match each
other. Measured on the example tower (SfM, the kept models): every network sees the inner faces
of the parapet from 40-48 deg; about as many of their projections land on a SIFT keypoint in the
62-image plan as in the 89-image orbit (26 % and 21 %), but 12 % of them are tracked in the plan
against 38 % in the orbit, whose top ring has 26 stations (14 deg apart) where the plan's
skeleton has 7 (51 deg apart): 57 % of those faces stay unreconstructed (orbit: 11 %).

Prediction, on the mesh's surface subdivided to `EDGE_M` (not the ground): two views'
observations of a surface triangle are *linked* when SIFT is predicted to match them there
(transition tilt <= `TILT`, `planner.matchgraph`) and they triangulate it at >= `MIN_ANGLE_DEG`
(closer views give the least accurate points); a triangle is *tracked* when one of its
observations is linked to two others (a track of three). `fill` adds, one at a time, the view
of `pool` (the orbit at `POOL_OVERLAP` front overlap: neighbours ~12 deg apart on a ring) that
most raises the tracked area, a triangle brought to one link counting half, until it has added
`n` or the best adds less than `MIN_GAIN` of the surface.

Calibrated on seven SfM models of the tower (orbits of 51, 62 and 89 images, the seeded plan of
51, three plans of 62): at a tilt of 1.2 the predicted tracked share (orbit-89 98.7 %, the plans
94.9-97.2 %, orbit-62 96.2 %, orbit-51 76.0 %) ranks the seven as SfM's completeness does
(98.7 ... 92.1 %) but for two 0.07 points apart; at 1.5 (the match graph's bound, which decides
whether two *images* match) it ranks the 51-image orbit first. Effect: README, "Track fill".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import trimesh

from pnd_fly.planner import matchgraph
from pnd_fly.planner.camera import Camera
from pnd_fly.planner.orientation import new_poses
from pnd_fly.planner.raycast import RayCaster

EDGE_M = 0.5  # surface samples: a 1 m parapet needs more than one
TILT = 1.2  # transition tilt of a predicted match on one triangle
MIN_ANGLE_DEG = 8.0  # triangulation angle of a link
MIN_GAIN = 0.0005  # share of the surface below which an added view is not worth it
POOL_OVERLAP = 0.8  # front overlap of the orbit the views are taken from


@dataclass(frozen=True)
class Fill:
    """The pool views `fill` adds (in order) and the tracked share of the surface."""

    added: np.ndarray  # (a,) int indices into the pool
    tracked_before: float
    tracked_after: float


class _Tracks:
    """Observations (view, surface triangle) of the plan's and the pool's views, the links
    between them (`found`: a, b), and which views are in the network (`selected`)."""

    def __init__(self, found: matchgraph.Links, n_views: int, n_tris: int) -> None:
        self.cam, self.tri, self.n_tris = found.cam, found.tri.astype(np.int64), n_tris
        self.a, self.b = found.a.astype(np.int64), found.b.astype(np.int64)
        self.selected = np.zeros(n_views, dtype=bool)

    def degrees(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p,) bool observation in the network, (p,) its links within the network, (t,) the
        most links of one observation of each triangle."""
        s = self.selected[self.cam]
        inside = s[self.a] & s[self.b]
        n = len(self.cam)
        deg = np.bincount(self.a[inside], minlength=n) + np.bincount(self.b[inside], minlength=n)
        best = np.zeros(self.n_tris, dtype=np.int64)
        np.maximum.at(best, self.tri[s], deg[s])
        return s, deg, best

    def gains(self, area: np.ndarray) -> np.ndarray:
        """(n_views,) the tracked area (`area` (t,), a triangle at one link counting half) each
        view outside the network would add."""
        s, deg, best = self.degrees()
        out_a, out_b = s[self.a] & ~s[self.b], s[self.b] & ~s[self.a]
        to, frm = np.r_[self.b[out_a], self.a[out_b]], np.r_[self.a[out_a], self.b[out_b]]
        n = len(self.cam)
        new = np.bincount(to, minlength=n)  # the new observation's own links
        np.maximum.at(new, to, deg[frm] + 1)  # or one of its partners' links, one more
        old = np.minimum(best, 2)[self.tri]
        g = np.where(s, 0.0, area[self.tri] * (np.minimum(np.maximum(new, old), 2) - old) / 2)
        return np.bincount(self.cam, weights=g, minlength=len(self.selected))

    def tracked(self, area: np.ndarray) -> float:
        """The tracked share of the area."""
        return float(area[self.degrees()[2] >= 2].sum() / max(area.sum(), 1e-12))


def _wide(found: matchgraph.Links, centres: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(q,) bool: the links whose views triangulate their triangle at >= `MIN_ANGLE_DEG`."""
    x = centres[found.tri[found.a]]
    u = positions[found.cam[found.a]] - x
    w = positions[found.cam[found.b]] - x
    cos = np.einsum("ij,ij->i", u, w) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
    return cos <= math.cos(math.radians(MIN_ANGLE_DEG))


def _tracks_on(
    surface: matchgraph.Surface,
    caster: RayCaster,
    camera: Camera,
    views: tuple[np.ndarray, np.ndarray],
    distance_m: float,
) -> _Tracks:
    """The observations and links of `views` (positions, R_world_from_cam) on `surface`."""
    pairs = matchgraph.surface_pairs(caster, surface, *views, camera, distance_m)
    found = matchgraph.links(pairs, surface, views[1], camera, max_tilt=TILT)
    keep = _wide(found, surface.centres, views[0])
    found = matchgraph.Links(found.cam, found.px, found.a[keep], found.b[keep], found.tri)
    return _Tracks(found, len(views[0]), len(surface.areas))


def fill(
    mesh: trimesh.Trimesh,
    caster: RayCaster,
    camera: Camera,
    views: tuple[np.ndarray, np.ndarray],
    pool: tuple[np.ndarray, np.ndarray],
    distance_m: float,
    n: int,
) -> Fill:
    """Up to `n` views of `pool` (positions (a, 3), R_world_from_cam (a, 3, 3)) added to the
    network `views` (the same, (v, ...)) where the tracks on `mesh`'s surface are short
    (module doc). `caster`: the whole scene (occlusion); `distance_m`: the viewing distance.
    The pool's views are tried only on the surface the network leaves untracked (a tracked
    triangle stays tracked): on the tower 5 % of it."""
    surface = matchgraph.Surface.of(mesh, None, EDGE_M)
    plan = _tracks_on(surface, caster, camera, views, distance_m)
    plan.selected[:] = True
    short = plan.degrees()[2] < 2
    total, done = surface.areas.sum(), surface.areas[~short].sum()
    if not short.any():  # every triangle tracked already
        return Fill(np.zeros(0, dtype=np.int64), 1.0, 1.0)
    part = surface.part(short)
    both = np.concatenate([views[0], pool[0]]), np.concatenate([views[1], pool[1]])
    tracks = _tracks_on(part, caster, camera, both, distance_m)
    tracks.selected[: len(views[0])] = True
    area, added = part.areas, list[int]()
    before = done + tracks.tracked(area) * area.sum()
    while len(added) < n:
        gain = np.where(tracks.selected, -1.0, tracks.gains(area))
        view = int(np.argmax(gain))
        if gain[view] < MIN_GAIN * total:
            break
        tracks.selected[view] = True
        added.append(view - len(views[0]))
    after = done + tracks.tracked(area) * area.sum()
    return Fill(np.array(added, dtype=np.int64), float(before / total), float(after / total))


def fill_network(
    mesh: trimesh.Trimesh,
    caster: RayCaster,
    camera: Camera,
    views: tuple[np.ndarray, np.ndarray],
    orbit: tuple[float, float, float, float, bool],
    buildings: list[np.ndarray],
    n: int,
) -> tuple[tuple[np.ndarray, np.ndarray], dict[str, float]]:
    """The views (positions, R_world_from_cam) `fill` adds to `views` from the orbits of the
    `buildings` (`matchgraph.orbit_pools` at `orbit` = (gsd, margin, min height, front
    overlap, rim)), and its summary figures."""
    pool = new_poses(matchgraph.orbit_pools(mesh, camera, orbit, buildings), views)
    d = camera.distance_for_gsd(orbit[0])
    got = fill(mesh, caster, camera, views, pool, d, n)
    return (pool[0][got.added], pool[1][got.added]), {
        "track_fill_views": len(got.added),
        "tracked_pct_before_fill": round(100 * got.tracked_before, 2),
        "tracked_pct": round(100 * got.tracked_after, 2),
    }
