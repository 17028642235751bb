"""The predicted match graph of a set of views, and the orbit views that join its parts
(departure from the paper, README "Joined image network").

Which image pairs will SIFT match? Not simply the ones that see common surface: on a box, the
fronto-parallel views of one wall and of the next see the corner between them, yet match with
0-200 inliers (measured from COLMAP's database), and the plan falls apart into one model per
wall. What decides is the local *affine distortion* between the two images of the shared
surface. For each view and surface triangle, J (2 x 2) maps the triangle's in-plane
coordinates to image pixels (the pinhole's derivative at the triangle centre); between views
a and b the surface is mapped by J_b J_a^-1, and its *transition tilt* (the ratio of its
singular values; 1 for two fronto-parallel views wherever they stand) measures the distortion
that SIFT, invariant to rotation and scale only, has to survive.

A pair is predicted to match when the surface the two views share at a transition tilt of at
most `MAX_TILT` covers at least `MIN_SHARE` of both images (pixel area). The surface is the
mesh subdivided to `SURFACE_EDGE_M` plus the ground around it out to `GROUND_EXTENT_M`: the
ground gives features too (the near-ground rule relies on it). Calibrated on the COLMAP
databases of two SfM checks (bench/bench_quality.py renders, SIFT): `block` (157 matched
pairs of 703) and `eaves` (254 of 741): no pair with < 30 inliers reaches a share of 0.012 at
a tilt of 1.5; of the pairs with >= 300 inliers 96 % and 99 % reach 0.05 (all reach 0.04), and
no pair with < 100 inliers does; the parts predicted at (1.5, 0.05) are the five groups COLMAP
matched on `block` (one per wall, with its corner views, and the roof) and one on `eaves`.

`bridge` then adds, where the graph of the plan's views has several parts (connected
components), the orbit views (`planner.orbit`: a matched chain by construction, neighbours on
a ring a few degrees apart) that join them: shortest paths counted in orbit views from the
largest part, with a second orbit view for each step that no view on the joined side matches
at both ends. Measured by SfM on `block` (16 x 16 x 15 m, flat roof): the plan's 38 views
alone register 10 (2 models, 19 % complete); with 9 joining views 47 of 47 (97.9 %).

`join` does this building by building (connected components of the mesh closer than the
viewing distance are one building): each building's views, on its own surface and ground,
joined by its own orbit. So the cost grows with the buildings, not with their square, and a
building's parts are joined and counted as when it is planned alone (as an independent job).
"""

from __future__ import annotations

import itertools
import math
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from pnd_fly.errors import InputError, PlanningError
from pnd_fly.planner import jobs, visibility
from pnd_fly.planner.camera import Camera
from pnd_fly.planner.orbit import pool_layout
from pnd_fly.planner.orientation import new_poses
from pnd_fly.planner.raycast import RayCaster

MAX_TILT = 1.5  # transition tilt SIFT is trusted to survive
MIN_SHARE = 0.05  # share of both images the matchable shared surface must cover
SURFACE_EDGE_M = 1.0  # the surface samples: the mesh subdivided to this edge length
GROUND_EXTENT_M = 40.0  # the ground beyond the mesh's bounds on every side
GROUND_CELL_M = 2.0
MAX_ANGLE_DEG = 80.0  # surface seen more obliquely than this from a view gives no features
MAX_DEPTH_FACTOR = 4.0  # surface farther than this many viewing distances is ignored
REGISTER_SHARE = 0.04  # share of an image matched with triangulated surface to register it
_SCENE_LOCK = threading.Lock()


@dataclass(frozen=True)
class Surface:
    """Surface samples: triangle centres, unit normals, areas (m2) and an in-plane basis."""

    centres: np.ndarray  # (m, 3) local
    normals: np.ndarray  # (m, 3)
    areas: np.ndarray  # (m,)
    basis: np.ndarray  # (m, 3, 2) two unit tangents per triangle

    @classmethod
    def of(
        cls, mesh: trimesh.Trimesh, ground_z_m: float | None, edge_m: float = SURFACE_EDGE_M
    ) -> Surface:
        """The mesh subdivided to `edge_m`, plus a ground square at `ground_z_m` (None: none)."""
        v, f = trimesh.remesh.subdivide_to_size(mesh.vertices, mesh.faces, edge_m)
        gv, gf = np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
        if ground_z_m is not None:
            lo, hi = mesh.bounds[0, :2] - GROUND_EXTENT_M, mesh.bounds[1, :2] + GROUND_EXTENT_M
            n = np.maximum(np.ceil((hi - lo) / GROUND_CELL_M).astype(int), 1)
            gx, gy = np.meshgrid(
                np.linspace(lo[0], hi[0], n[0] + 1), np.linspace(lo[1], hi[1], n[1] + 1)
            )
            gv = np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, ground_z_m)])
            k = (np.arange(n[1])[:, None] * (n[0] + 1) + np.arange(n[0])[None, :]).ravel()
            quads = np.column_stack([k, k + 1, k + n[0] + 2, k + n[0] + 1])
            gf = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]) + len(v)
        both = trimesh.Trimesh(np.concatenate([v, gv]), np.concatenate([f, gf]), process=False)
        both.update_faces(both.area_faces > 1e-9)  # degenerate slivers have no normal
        normals = both.face_normals
        ref = np.where(np.abs(normals[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
        e1 = np.cross(ref, normals)
        e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
        e2 = np.cross(normals, e1)
        return cls(both.triangles_center, normals, both.area_faces, np.stack([e1, e2], axis=2))

    def part(self, mask: np.ndarray) -> Surface:
        """The triangles where `mask` (m,) bool holds."""
        return Surface(self.centres[mask], self.normals[mask], self.areas[mask], self.basis[mask])


def image_jacobians(
    pairs: visibility.Pairs, R_world_from_cam: np.ndarray, basis: np.ndarray, camera: Camera
) -> np.ndarray:
    """(p, 2, 2) pixels per metre of the surface's in-plane coordinates, per (view, triangle)
    pair: the derivative of the pinhole projection at the triangle centre."""
    z = pairs.depth_m.astype(float)
    x = (pairs.u_px - camera.cx_px) / camera.fx_px  # x / z
    y = (pairs.v_px - camera.cy_px) / camera.fy_px
    proj = np.zeros((len(z), 2, 3))
    proj[:, 0, 0] = camera.fx_px
    proj[:, 1, 1] = camera.fy_px
    proj[:, 0, 2] = -camera.fx_px * x
    proj[:, 1, 2] = -camera.fy_px * y
    proj /= z[:, None, None]
    tangents_cam = np.einsum("pji,pjk->pik", R_world_from_cam[pairs.cam], basis[pairs.tri])
    return proj @ tangents_cam


def _tilt_sum(Ja: np.ndarray, Jb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sum of the squared entries and |det| of M = Jb adj(Ja), elementwise over (q, 2, 2)
    stacks (adj(Ja) = det(Ja) Ja^-1: the same singular value ratio as Jb Ja^-1)."""
    a, b, c, d = Ja[:, 0, 0], Ja[:, 0, 1], Ja[:, 1, 0], Ja[:, 1, 1]
    m00 = Jb[:, 0, 0] * d - Jb[:, 0, 1] * c
    m01 = Jb[:, 0, 1] * a - Jb[:, 0, 0] * b
    m10 = Jb[:, 1, 0] * d - Jb[:, 1, 1] * c
    m11 = Jb[:, 1, 1] * a - Jb[:, 1, 0] * b
    return m00 * m00 + m01 * m01 + m10 * m10 + m11 * m11, np.abs(m00 * m11 - m01 * m10)


def transition_tilt(Ja: np.ndarray, Jb: np.ndarray) -> np.ndarray:
    """(q,) ratio of the singular values of Jb Ja^-1 (inf where a view sees the surface
    edge-on): 1 when the two images of the surface differ by a similarity. With
    q = |M|_F^2 / |det M| = tau + 1 / tau."""
    s, det = _tilt_sum(Ja, Jb)
    q = np.divide(s, det, out=np.full_like(s, np.inf), where=det > 0)
    return np.where(np.isfinite(q), (q + np.sqrt(np.maximum(q * q - 4.0, 0.0))) / 2.0, np.inf)


def _within_tilt(Ja: np.ndarray, Jb: np.ndarray, max_tilt: float) -> np.ndarray:
    """(q,) bool: transition_tilt(Ja, Jb) <= max_tilt, without the square root."""
    s, det = _tilt_sum(Ja, Jb)
    return (det > 0) & (s <= (max_tilt + 1.0 / max_tilt) * det)


def _pair_instances(tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (a, b), a < b, of the entries of `tri` (sorted) that share a triangle."""
    end = np.searchsorted(tri, tri, side="right")
    after = end - np.arange(len(tri)) - 1
    a = np.repeat(np.arange(len(tri)), after)
    offset = np.arange(len(a)) - np.repeat(np.cumsum(after) - after, after)
    return a, a + 1 + offset


def _chunks(tri: np.ndarray, max_instances: int) -> list[tuple[int, int]]:
    """Entry ranges of `tri` (sorted), on triangle boundaries, of at most about
    `max_instances` pair instances each (a triangle seen by more views is one range)."""
    first = np.flatnonzero(np.r_[True, tri[1:] != tri[:-1]])
    count = np.diff(np.r_[first, len(tri)])
    total = np.cumsum(count * (count - 1) // 2)
    cuts = np.searchsorted(total, np.arange(max_instances, total[-1], max_instances), "right")
    bounds = np.unique(np.r_[0, first[np.minimum(cuts, len(first) - 1)], len(tri)])
    return list(zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True))


def surface_pairs(
    caster: RayCaster,
    surface: Surface,
    positions: np.ndarray,
    R_world_from_cam: np.ndarray,
    camera: Camera,
    distance_m: float,
) -> visibility.Pairs:
    """The (view, surface triangle) pairs that can give features: in the image, unoccluded, at
    up to `MAX_ANGLE_DEG` from the normal and `MAX_DEPTH_FACTOR` viewing distances."""
    return visibility.visible_pairs(
        caster,
        surface.centres,
        surface.normals,
        positions,
        R_world_from_cam,
        camera,
        math.radians(MAX_ANGLE_DEG),
        MAX_DEPTH_FACTOR * distance_m / camera.fx_px,
    )


@dataclass(frozen=True)
class Links:
    """The (view, surface triangle) observations of a set of views and the pairs of them SIFT is
    predicted to match: two views' observations of one triangle at a tilt <= the limit (`links`)."""

    cam: np.ndarray  # (p,) the view of each observation
    px: np.ndarray  # (p,) its pixel area in that view's image
    a: np.ndarray  # (q,) int32 observation indices of the matched pairs, a < b
    b: np.ndarray
    tri: np.ndarray  # (p,) the surface triangle of each observation

    def image_areas(self, n: int) -> np.ndarray:
        """(n, n): [i, j] the pixel area in image i of the surface views i and j both see
        matchably (n views)."""
        key = self.cam[self.a] * n + self.cam[self.b]
        px = np.bincount(key, weights=self.px[self.a], minlength=n * n).reshape(n, n)
        return px + np.bincount(key, weights=self.px[self.b], minlength=n * n).reshape(n, n).T


def links(
    pairs: visibility.Pairs,
    surface: Surface,
    R_world_from_cam: np.ndarray,
    camera: Camera,
    max_tilt: float = MAX_TILT,
    max_instances: int = 2_000_000,
) -> Links:
    """The matchable observation pairs among `pairs` (`surface_pairs`). The (view, view,
    triangle) instances are taken `max_instances` at a time (memory); those whose views' own
    tilts (1 / cos of the angle to the normal) differ by more than `max_tilt` are dropped first
    (for affine cameras the transition tilt is at least their ratio; the calibration above was
    measured with this filter)."""
    order = np.argsort(pairs.tri, kind="stable")
    cam, tri = pairs.cam[order].astype(np.int64), pairs.tri[order].astype(np.int64)
    J = image_jacobians(pairs, R_world_from_cam, surface.basis, camera)[order].astype(np.float32)
    px = surface.areas[tri] * np.abs(J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0])
    log_tilt = -np.log(np.maximum(pairs.cos_angle[order], np.float32(1e-6)))
    found_a, found_b = [np.zeros(0, np.int32)], [np.zeros(0, np.int32)]
    for e0, e1 in _chunks(tri, max_instances) if len(tri) else []:
        a, b = _pair_instances(tri[e0:e1])
        a, b = a + e0, b + e0
        keep = np.abs(log_tilt[a] - log_tilt[b]) <= math.log(max_tilt)
        a, b = a[keep], b[keep]
        ok = _within_tilt(J[a], J[b], max_tilt)
        found_a.append(a[ok].astype(np.int32))
        found_b.append(b[ok].astype(np.int32))
    return Links(cam, px, np.concatenate(found_a), np.concatenate(found_b), tri)


def image_areas(
    pairs: visibility.Pairs,
    surface: Surface,
    R_world_from_cam: np.ndarray,
    camera: Camera,
    max_tilt: float = MAX_TILT,
) -> np.ndarray:
    """(n, n), n = len(R_world_from_cam): [i, j] the pixel area in image i of the surface views
    i and j both see (`pairs`, `surface_pairs`) at a transition tilt of at most `max_tilt`."""
    found = links(pairs, surface, R_world_from_cam, camera, max_tilt)
    return found.image_areas(len(R_world_from_cam))


def shares_of(image_px: np.ndarray, camera: Camera) -> np.ndarray:
    """(n, n) symmetric: the smaller share of the two images that `image_areas` covers."""
    both = np.minimum(image_px, image_px.T) / float(camera.width_px * camera.height_px)
    np.fill_diagonal(both, 0.0)
    return both


def match_shares(
    pairs: visibility.Pairs,
    surface: Surface,
    R_world_from_cam: np.ndarray,
    camera: Camera,
    max_tilt: float = MAX_TILT,
) -> np.ndarray:
    """(n, n): the smaller share of the two images covered by the surface both views see at
    a transition tilt of at most `max_tilt` (`image_areas`, `shares_of`)."""
    return shares_of(image_areas(pairs, surface, R_world_from_cam, camera, max_tilt), camera)


def parts(shares: np.ndarray, members: np.ndarray | None = None) -> np.ndarray:
    """(n,) part label of each of `members` (default all; others -1): the connected components
    of the graph `shares` >= `MIN_SHARE` among them, 0 the largest."""
    members = np.ones(len(shares), dtype=bool) if members is None else members
    edges = (shares >= MIN_SHARE) & members[:, None] & members[None, :]
    comp = np.where(members, connected_components(csr_matrix(edges), directed=False)[1], -1)
    order = np.argsort(-np.bincount(comp[members], minlength=len(shares)), kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return np.where(members, rank[np.maximum(comp, 0)], -1)


def n_parts(shares: np.ndarray, members: np.ndarray) -> int:
    """The number of parts among `members`."""
    return int(parts(shares, members).max(initial=-1)) + 1


def _path(graph: csr_matrix, net: np.ndarray, main: np.ndarray) -> list[int]:
    """The nodes of the cheapest path (`graph`: the cost of entering a node) from `main` to the
    nearest view of the network `net` outside it; [] when none is reachable."""
    dist, pred, _ = dijkstra(
        graph, indices=np.flatnonzero(main), min_only=True, return_predecessors=True
    )
    targets = np.flatnonzero(net & ~main & np.isfinite(dist))
    if len(targets) == 0:
        return []
    node, path = int(targets[np.argmin(dist[targets])]), []
    while not main[node]:
        path.append(node)
        node = int(pred[node])
    return [node, *path[::-1]]


def bridge(shares: np.ndarray, n_plan: int) -> np.ndarray:
    """Indices (>= n_plan) of the pool views (the views after the first `n_plan`) that join
    the plan's views into one part (`parts`), few first: repeatedly the shortest path, counted
    in pool views, from the main part to the nearest other one, and for each step of it that
    no view on the main side matches at both ends, the pool view that matches both ends best.
    Parts no pool path joins stay apart.

    Why the second view per step: incremental SfM adds an image through points already
    triangulated, so a lone edge joins little. Measured on `block` with the shortest paths
    alone: a wall's five views matched a registered corner view (457-912 inliers) and a joining
    roof-edge view (174-330), two views that do not match each other, and none of the five
    registered (40 of 45 images); with the second views, 47 of 47."""
    edges = shares >= MIN_SHARE
    n = len(edges)
    cost = np.where(np.arange(n) < n_plan, 1e-6, 1.0)  # entering a pool view costs one
    graph = csr_matrix(edges * cost[None, :])
    net = np.arange(n) < n_plan
    while (count := n_parts(shares, net)) > 1:
        before = net.copy()
        main = parts(shares, net) == 0
        path = _path(graph, net, main)
        for x, y in itertools.pairwise(path):
            net[y] = True
            common = edges[x] & edges[y]
            if not (common & main).any():
                best = np.where(common & ~net, np.minimum(shares[x], shares[y]), -1.0)
                if best.max() >= MIN_SHARE:
                    net[int(np.argmax(best))] = True
            main[y] = True
        if n_parts(shares, net) >= count:
            net = before  # the path joins nothing: no pool view joins what is left
            break
    return np.flatnonzero(net[n_plan:]) + n_plan


class Registration:
    """Incremental SfM's registration, simulated on `Links` (n views): a view registers once
    the observations it matches with *triangulated* observations of registered views (those
    matched with another registered view: 2D-3D correspondences) cover `REGISTER_SHARE` of its
    image. Measured against COLMAP on 15 networks: the registered counts agree on the
    24 x 12 x 10 m box (37 of 42 with every pair matched, its east wall's five fronto views
    linked to the rest by one view only), a 30 x 14 m warehouse (46 of 55, 2 models: its south
    wall linked by one view; at 0.02 the simulation registered all 55), a stepped 20 x 20 m
    building (38 of 43; at 0.03 all 43), the 10 x 10 x 30 m box unjoined (17 of 48, 4 models),
    `block` joined by shortest paths alone (40 of 45) and the fully registered suite plans but
    two: it is pessimistic on the tower's roof (42 of 49 where COLMAP registered 49) and on
    `tall` (46 of 76; 76). Pessimism costs an orbit view or two (`reinforce`), optimism a
    model that falls apart."""

    def __init__(self, found: Links, n: int) -> None:
        self.cam, self.px, self.n = found.cam, found.px, n
        src = np.concatenate([found.a, found.b])
        order = np.argsort(src, kind="stable")
        self.dst = np.concatenate([found.b, found.a])[order].astype(np.int64)
        self.ptr = np.searchsorted(src[order], np.arange(len(self.cam) + 1))
        self.obs = np.argsort(self.cam, kind="stable")
        self.cam_ptr = np.searchsorted(self.cam[self.obs], np.arange(n + 1))
        self.registered = np.zeros(n, dtype=bool)
        self.done = np.zeros(len(self.cam), dtype=bool)  # triangulated observations
        self.got = np.zeros(len(self.cam), dtype=bool)  # matched with a triangulated one
        self.score = np.zeros(n)  # share of each image matched with triangulated surface

    def _linked(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The links (source, destination observation) of the observations `obs`."""
        start, count = self.ptr[obs], self.ptr[obs + 1] - self.ptr[obs]
        first = np.repeat(np.cumsum(count) - count, count)
        return np.repeat(obs, count), self.dst[
            np.repeat(start, count) + np.arange(first.size) - first
        ]

    def add(self, view: int) -> None:
        """Register `view`: its links to registered views triangulate both ends, and whatever
        is matched with a newly triangulated observation counts for its (unregistered) view."""
        self.registered[view] = True
        src, dst = self._linked(self.obs[self.cam_ptr[view] : self.cam_ptr[view + 1]])
        hit = self.registered[self.cam[dst]]
        new = np.unique(np.concatenate([src[hit], dst[hit]]))
        new = new[~self.done[new]]
        self.done[new] = True
        _, other = self._linked(new)
        other = np.unique(other[~self.registered[self.cam[other]] & ~self.got[other]])
        self.got[other] = True
        self.score += np.bincount(self.cam[other], weights=self.px[other], minlength=self.n)

    def grow(self, members: np.ndarray, image_px: float) -> list[int]:
        """Register, best first, the `members` (bool (n,)) that reach `REGISTER_SHARE` of
        `image_px`, until none does; returns them in order."""
        order: list[int] = []
        while True:
            score = np.where(members & ~self.registered, self.score, -1.0)
            view = int(np.argmax(score))
            if score[view] < REGISTER_SHARE * image_px:
                return order
            self.add(view)
            order.append(view)


def registered(
    found: Links, shares: np.ndarray, members: np.ndarray, image_px: float
) -> Registration:
    """The simulated model grown from the best-matched pair of the largest part of `members`."""
    reg = Registration(found, len(shares))
    main = parts(shares, members) == 0
    best = np.where(main[:, None] & main[None, :], shares, -1.0)
    a, b = np.unravel_index(int(np.argmax(best)), best.shape)
    if best[a, b] >= MIN_SHARE:
        reg.add(int(a))
        reg.add(int(b))
        reg.grow(members, image_px)
    return reg


def reinforce(
    found: Links, shares: np.ndarray, n_plan: int, net: np.ndarray, image_px: float
) -> tuple[np.ndarray, int]:
    """`net` (bool over the plan's n_plan views and the pool's after them) with the pool views
    the simulated registration (`Registration`) needs for the plan's views to register: when
    it stops, the registrable pool view nearest (in pool views) to a plan view not yet
    registered is added, and so on; additions after the last that let a plan view in are
    dropped. Returns the new `net` and the number of its views in the simulated model."""
    net = net.copy()
    reg = registered(found, shares, net, image_px)
    n_registered = int(reg.registered.sum())
    is_plan = np.arange(len(net)) < n_plan
    cost = np.where(net, 1e-6, 1.0)
    graph = csr_matrix((shares >= MIN_SHARE) * cost[None, :])
    added: list[int] = []
    kept = 0
    while reg.registered.any():
        waiting = is_plan & ~reg.registered
        if not waiting.any():
            break
        ready = ~net & ~reg.registered & (reg.score >= REGISTER_SHARE * image_px)
        dist = dijkstra(graph, indices=np.flatnonzero(waiting), min_only=True)
        ready &= np.isfinite(dist)
        if not ready.any():
            break
        cand = np.flatnonzero(ready)
        view = int(cand[np.lexsort((-reg.score[cand], dist[cand]))[0]])
        net[view] = True
        added.append(view)
        reg.add(view)
        if is_plan[reg.grow(net, image_px)].any():
            kept, n_registered = len(added), int(reg.registered.sum())
    net[added[kept:]] = False
    return net, n_registered


@dataclass(frozen=True)
class Joined:
    """The orbit views `join` adds, the predicted parts before and after, and the views the
    simulated registration places in one model (`Registration`) before and after."""

    positions_local_m: np.ndarray  # (a, 3)
    R_world_from_cam: np.ndarray  # (a, 3, 3)
    parts_before: int
    parts_after: int
    registered_before: int
    registered_after: int

    @classmethod
    def none(cls, parts: int, registered: int) -> Joined:
        """No view added to a graph of `parts` parts."""
        return cls(np.zeros((0, 3)), np.zeros((0, 3, 3)), parts, parts, registered, registered)


def join(
    mesh: trimesh.Trimesh,
    caster: RayCaster,
    camera: Camera,
    positions: np.ndarray,
    R_world_from_cam: np.ndarray,
    ground_z_m: float,
    orbit: tuple[float, float, float, float, bool],
    buildings: list[np.ndarray] | None = None,
) -> Joined:
    """The orbit views that join the predicted match graph of the plan's views at `positions`
    (n, 3), `R_world_from_cam` (n, 3, 3), building by building (on all CPUs): the connected
    components of `mesh` closer than the viewing distance are one building (`buildings`: their
    face indices; None: `jobs.independent_groups` at that distance), each view belongs to the
    building it looks at (`building_of_views`), and each building's views are joined with the
    orbit of that building alone (`join_building`; `orbit` = (gsd, margin, min height, front
    overlap, rim)), clear of the margin of the others. Parts are counted per building and summed
    (as independent jobs are). `caster`: the whole `mesh` (occlusion)."""
    distance_m = camera.distance_for_gsd(orbit[0])
    groups = jobs.independent_groups(mesh, distance_m) if buildings is None else buildings
    if len(groups) == 1:
        return join_building(mesh, caster, camera, positions, R_world_from_cam, ground_z_m, orbit)
    of = building_of_views(mesh, caster, groups, positions, R_world_from_cam, distance_m)
    work = [(jobs.submesh(mesh, f), mine) for g, f in enumerate(groups) if (mine := of == g).any()]

    def one(job: tuple[trimesh.Trimesh, np.ndarray]) -> Joined:
        pose = (positions[job[1]], R_world_from_cam[job[1]])
        return join_building(job[0], caster, camera, *pose, ground_z_m, orbit, mesh)

    with ThreadPoolExecutor(visibility.default_workers()) as pool:
        each = list(pool.map(one, work))
    if not each:
        return Joined.none(0, 0)
    return Joined(
        np.concatenate([j.positions_local_m for j in each]),
        np.concatenate([j.R_world_from_cam for j in each]),
        sum(j.parts_before for j in each),
        sum(j.parts_after for j in each),
        sum(j.registered_before for j in each),
        sum(j.registered_after for j in each),
    )


def building_of_views(
    mesh: trimesh.Trimesh,
    caster: RayCaster,
    groups: list[np.ndarray],
    positions: np.ndarray,
    R_world_from_cam: np.ndarray,
    distance_m: float,
) -> np.ndarray:
    """(n,) index into `groups` (face indices of `mesh`) of the building each view looks at:
    the one its optical axis hits first (`caster`: the whole mesh), or, where it hits none,
    the one nearest the point `distance_m` along the axis."""
    axis = R_world_from_cam[:, :, 2]  # the camera's z (forward) in the local frame
    tri, _ = caster.first_hit(positions, axis)
    miss = tri < 0
    if miss.any():
        aim = positions[miss] + distance_m * axis[miss]
        tri[miss] = trimesh.proximity.closest_point(mesh, aim)[2]
    return jobs.face_labels(groups, len(mesh.faces))[tri]


def join_building(
    mesh: trimesh.Trimesh,
    caster: RayCaster,
    camera: Camera,
    positions: np.ndarray,
    R_world_from_cam: np.ndarray,
    ground_z_m: float,
    orbit: tuple[float, float, float, float, bool],
    scene: trimesh.Trimesh | None = None,
) -> Joined:
    """The views of the orbit of `mesh` (`orbit_pool` at `orbit` = (gsd, margin, min height,
    front overlap, rim); built only when the predicted match graph of the views
    at `positions` (n, 3), `R_world_from_cam` on the surface of `mesh` has several parts or the
    simulated registration leaves some of them out) that join them: first `bridge`, then
    `reinforce`. `scene`: the whole scene when `mesh` is one building of it (`orbit_pool`)."""
    distance_m = camera.distance_for_gsd(orbit[0])
    image_px = float(camera.width_px * camera.height_px)
    surface = Surface.of(mesh, ground_z_m)
    n = len(positions)
    plan = surface_pairs(caster, surface, positions, R_world_from_cam, camera, distance_m)
    found = links(plan, surface, R_world_from_cam, camera)
    shares = shares_of(found.image_areas(n), camera)
    n_before = n_parts(shares, np.ones(n, dtype=bool))
    if n < 2:  # a lone view makes no model
        return Joined.none(n_before, 0)
    alone = int(registered(found, shares, np.ones(n, dtype=bool), image_px).registered.sum())
    if n_before <= 1 and alone == n:
        return Joined.none(n_before, alone)
    orbit_views = orbit_pool(mesh, camera, orbit, scene)
    pool_pos, pool_R = new_poses(orbit_views, (positions, R_world_from_cam))  # none of the plan's
    if len(pool_pos) == 0:  # no orbit around this mesh (a flat footprint): as is
        return Joined.none(n_before, alone)
    pool = surface_pairs(caster, surface, pool_pos, pool_R, camera, distance_m)
    both = visibility.Pairs.concat([plan, pool], [0, n])
    R = np.concatenate([R_world_from_cam, pool_R])
    found = links(both, surface, R, camera)
    shares = shares_of(found.image_areas(len(R)), camera)
    start = (np.arange(len(R)) < n) | np.isin(np.arange(len(R)), bridge(shares, n))
    net, reg_after = reinforce(found, shares, n, start, image_px)
    add = np.flatnonzero(net[n:]) + n
    return Joined(
        pool_pos[add - n], pool_R[add - n], n_before, n_parts(shares, net), alone, reg_after
    )


def orbit_pool(
    mesh: trimesh.Trimesh,
    camera: Camera,
    orbit: tuple[float, float, float, float, bool],
    scene: trimesh.Trimesh | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (a, 3) and R_world_from_cam (a, 3, 3) of the orbit of `mesh`
    (`pool_layout` at `orbit` = (gsd, margin, min height, front overlap, rim); none when no
    orbit fits it, a flat footprint). With `scene` (the whole scene, `mesh` one building of it)
    the views within the margin of its surface are left out: the building's own orbit keeps the
    margin by construction, and one of a building at least ~7/8 of the viewing distance from
    the others enters their footprints by less than the margin (so none is inside another)."""
    try:
        pos, R = pool_layout(mesh, camera, *orbit)
    except (InputError, PlanningError):
        return np.zeros((0, 3)), np.zeros((0, 3, 3))
    if scene is None:
        return pos, R
    with _SCENE_LOCK:  # `join`'s threads share the scene (its lazily built trees)
        clear = trimesh.proximity.closest_point(scene, pos)[1] >= orbit[1]
    return pos[clear], R[clear]


def orbit_pools(
    mesh: trimesh.Trimesh,
    camera: Camera,
    orbit: tuple[float, float, float, float, bool],
    buildings: list[np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (a, 3) and R_world_from_cam (a, 3, 3) of each building's orbit (`buildings`:
    face indices of `mesh`; `orbit_pool` at `orbit`), clear of the others' margin."""
    if len(buildings) == 1:  # its own orbit keeps the margin: no filter by the scene
        rings = [orbit_pool(mesh, camera, orbit)]
    else:
        rings = [orbit_pool(jobs.submesh(mesh, faces), camera, orbit, mesh) for faces in buildings]
    return np.concatenate([p for p, _ in rings]), np.concatenate([r for _, r in rings])
