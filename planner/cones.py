"""Viewing cones that no part of the mesh enters: surface points whose rays need no ray cast.

Visibility casts one occlusion ray per (camera, triangle) pair that passes the cheap tests, from
the triangle centre Tc (lifted `lift_m` along the normal Tn) to the camera, and only for cameras
within the maximum angle of Tn and within reach. Every such segment lies inside the cone K(T)
with apex Tc, axis Tn and that half-angle, at heights (Tn . (p - Tc)) of at least `lift_m`,
within the reach of Tc. When no face of the mesh meets that region, no segment from T can be
occluded, so its pairs are clear without asking Embree (the answer is the same: a face the ray
cannot reach is not hit). When faces meet it, the narrower cone below the least angle at which
they do is still free: the segment to a camera within that angle of Tn lies in it (projected
from Tc, the segment is the radius of the disk below towards the camera). `free_angles` gives
each triangle that free angle, exactly up to its margins (the cone is widened, the free angle
narrowed by `MARGIN_RAD`, the lower cap lowered to half the lift), so it errs only towards
casting a ray.

The exact test of a face G against K(T): clip G to the half-space above the cap, project it
from the apex onto the plane at unit height along Tn (a central projection maps segments to
segments), where K becomes the disk of radius tan(angle): G meets K when the axis meets the
clipped G, or one of the clipped polygon's edges comes within that radius of the centre; the
least angle at which G meets the cone is the arctangent of that polygon's distance from the
centre.
Frames: local metres, like the mesh.
"""

from __future__ import annotations

import numpy as np

MARGIN_RAD = 0.01  # the cone is widened by this (float32 cheap tests admit slightly wider rays)
PATCH_M = 2.0  # triangles of one face are grouped in cells of this size for the coarse test
CHUNK = 1 << 16  # exact (triangle, face) tests per vectorised batch


def _segment_dist2(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """(k,) squared distance of the 2-D segments qa -> qb ((2, k) each) from the origin."""
    e = qb - qa
    ee = e[0] * e[0] + e[1] * e[1]
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(ee > 0, -(qa[0] * e[0] + qa[1] * e[1]) / ee, 0.0)
    s = np.clip(s, 0.0, 1.0)
    px, py = qa[0] + s * e[0], qa[1] + s * e[1]
    return px * px + py * py


def cone_entry_tan2(
    apex: np.ndarray, axis: np.ndarray, tri: np.ndarray, cap_m: float
) -> np.ndarray:
    """(k,) squared tangent of the least half-angle at which the cone with apex (k, 3) and unit axis
    (k, 3), above height `cap_m` along the axis (m), meets triangle `tri` (k, 3, 3): 0 where the
    axis meets the part above the cap, inf where no part is above it. The part above the cap,
    projected from the apex onto the plane at unit height, is a convex polygon; the cone of
    half-angle atan(r) is the disk of radius r there, so the least r is 0 when the polygon holds
    the origin and otherwise the distance from the origin of its nearest edge."""
    axis = np.asarray(axis, dtype=float)
    helper = np.where(np.abs(axis[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(axis, u)
    rel = tri - apex[:, None, :]  # (k, 3 vertices, 3)
    x, y, z = (np.einsum("kvi,ki->vk", rel, b) for b in (u, v, axis))  # (3, k) each
    above = z >= cap_m
    # The axis meets G above the cap: origin inside the orthographic (x, y) triangle.
    d = [x[(i + 1) % 3] * y[i] - y[(i + 1) % 3] * x[i] for i in range(3)]
    area = d[0] + d[1] + d[2]
    inside = ((d[0] >= 0) & (d[1] >= 0) & (d[2] >= 0)) | ((d[0] <= 0) & (d[1] <= 0) & (d[2] <= 0))
    with np.errstate(invalid="ignore", divide="ignore"):
        z_axis = (d[1] * z[0] + d[2] * z[1] + d[0] * z[2]) / area  # barycentric height
    hit = inside & (area != 0) & (z_axis >= cap_m)
    hit |= inside & (area == 0) & above.any(axis=0)  # degenerate: conservative
    r2 = np.full(len(apex), np.inf)
    cut = []  # points where the edges cross the cap, for the cap's own edge
    for i in range(3):
        j = (i + 1) % 3
        za, zb = z[i], z[j]
        with np.errstate(invalid="ignore", divide="ignore"):
            s = np.where(za != zb, (cap_m - za) / (zb - za), 0.0)
        s = np.clip(s, 0.0, 1.0)
        crosses = above[i] != above[j]
        sa = np.where(above[i], 0.0, s)  # the part of the edge above the cap: [sa, sb]
        sb = np.where(above[j], 1.0, s)
        live = above[i] | above[j]
        pts = []
        for t in (sa, sb):
            px, py = x[i] + t * (x[j] - x[i]), y[i] + t * (y[j] - y[i])
            pz = np.maximum(za + t * (zb - za), cap_m)
            pts.append(np.stack([px / pz, py / pz]))
        np.minimum(r2, np.where(live, _segment_dist2(pts[0], pts[1]), np.inf), out=r2)
        cut.append((crosses, np.where(above[i], pts[1], pts[0])))
    # The cap's edge joins the two crossing points (exactly two edges cross when any does).
    (c0, p0), (c1, p1), (c2, p2) = cut
    a = np.where(c0, p0, p1)
    b = np.where(c0 & c1, p1, p2)
    cap_edge = c0.astype(int) + c1 + c2 == 2
    np.minimum(r2, np.where(cap_edge, _segment_dist2(a, b), np.inf), out=r2)
    r2[hit] = 0.0
    return r2


def cone_meets_triangle(
    apex: np.ndarray, axis: np.ndarray, tri: np.ndarray, tan_half: float, cap_m: float
) -> np.ndarray:
    """(k,) bool: triangle `tri` (k, 3, 3) meets the cone with apex (k, 3), unit axis (k, 3) and
    half-angle atan(`tan_half`), above height `cap_m` along the axis (m)."""
    return cone_entry_tan2(apex, axis, tri, cap_m) <= tan_half * tan_half


def _patches(centres: np.ndarray, source: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n,) patch of each triangle (its source face and `PATCH_M` cell) and (p,) patch face."""
    cell = np.floor(centres / PATCH_M).astype(np.int64)
    cell -= cell.min(axis=0, initial=0)
    dims = cell.max(axis=0, initial=0) + 1
    key = ((source * dims[0] + cell[:, 0]) * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    uniq, patch = np.unique(key, return_inverse=True)
    face = np.zeros(len(uniq), dtype=np.int64)
    face[patch] = source
    return patch, face


def _candidate_faces(
    centres: np.ndarray,
    patch: np.ndarray,
    patch_face: np.ndarray,
    tri: np.ndarray,
    face_normals: np.ndarray,
    angle_rad: float,
    reach_m: float,
    cap_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(patch, face) pairs where the face may meet the cone of some triangle of the patch: in
    front of the patch's face plane, within reach, and its bounding sphere meeting the cone
    from the patch's bounding sphere (the union of its triangles' cones)."""
    n_p = len(patch_face)
    count = np.bincount(patch, minlength=n_p)[:, None]
    pc = np.stack([np.bincount(patch, centres[:, k], n_p) for k in range(3)], 1) / count
    pr = np.zeros(n_p)
    np.maximum.at(pr, patch, np.linalg.norm(centres - pc[patch], axis=1))
    fc = tri.mean(axis=1)
    fr = np.linalg.norm(tri - fc[:, None, :], axis=2).max(axis=1)
    fn = face_normals
    # face-level: vertices of G above the plane of F (by more than half the cap)
    height = np.einsum("gvi,fi->fgv", tri, fn) - np.einsum("fi,fi->f", tri[:, 0], fn)[:, None, None]
    front = height.max(axis=2) >= 0.5 * cap_m
    np.fill_diagonal(front, False)
    pi, gi = np.nonzero(front[patch_face])
    rel = fc[gi] - pc[pi]
    dist2 = np.einsum("ij,ij->i", rel, rel)
    rho = fr[gi] + pr[pi]
    keep = _sphere_meets_cone(
        rel, dist2, fn[patch_face[pi]], rho, np.cos(angle_rad), np.sin(angle_rad), reach_m
    )
    pi, gi, dist2 = pi[keep], gi[keep], dist2[keep]
    # rank-major order (every patch's nearest face first, then its second, ...), so that a
    # triangle whose cone a near face meets is settled by its first tests
    by_patch = np.lexsort((dist2, pi))
    first = np.searchsorted(pi[by_patch], pi[by_patch])
    rank = np.empty(len(pi), dtype=np.int64)
    rank[by_patch] = np.arange(len(pi)) - first
    order = np.argsort(rank, kind="stable")
    return pi[order], gi[order]


def _sphere_meets_cone(
    rel: np.ndarray,
    dist2: np.ndarray,
    axis: np.ndarray,
    rho: np.ndarray,
    cos_half: float | np.ndarray,
    sin_half: float | np.ndarray,
    reach_m: float,
) -> np.ndarray:
    """(k,) bool: spheres at `rel` (k, 3) from cone apices (squared distance dist2 (k,), radius
    rho (k,)) may meet the cones (unit axis (k, 3), half-angle of cosine `cos_half` and sine
    `sin_half`, scalars or (k,)) within `reach_m`: the sphere holds the apex, or its centre is
    within the half-angle + asin(rho / distance) of the axis (in cosines: along >= cos(half)
    sqrt(dist2 - rho^2) - sin(half) rho)."""
    along = np.einsum("ij,ij->i", rel, axis)
    slack = np.sqrt(np.maximum(dist2 - rho * rho, 0.0))
    cone = along >= cos_half * slack - sin_half * rho
    return (dist2 <= (reach_m + rho) ** 2) & ((dist2 <= rho * rho) | cone)


def free_angles(
    centres: np.ndarray,
    normals: np.ndarray,
    source: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    max_angle_rad: float,
    reach_m: float,
    lift_m: float,
) -> np.ndarray:
    """(n,) rad: the half-angle of the viewing cone of triangle t (centre (n, 3), unit normal
    (n, 3), on mesh face `source` (n,); apex at the centre, axis the normal, above `lift_m` / 2,
    within `reach_m`) that no face of the mesh (vertices (v, 3) m, faces (f, 3)) meets: a
    segment from the lifted centre to a camera within that angle of the normal is clear.
    `max_angle_rad` where no face meets the cone of `max_angle_rad` + `MARGIN_RAD` (the whole
    viewing cone is free); else the least angle at which a face meets it, less `MARGIN_RAD`
    (negative where a face meets the axis)."""
    n = len(centres)
    if n == 0 or len(faces) == 0:
        return np.full(n, float(max_angle_rad))
    tri = np.asarray(vertices, dtype=float)[np.asarray(faces)]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    angle = max_angle_rad + MARGIN_RAD
    cap = 0.5 * lift_m
    patch, patch_face = _patches(centres, np.asarray(source, dtype=np.int64))
    pi, gi = _candidate_faces(centres, patch, patch_face, tri, fn, angle, reach_m, cap)
    # expand (patch, face) to (triangle, face): the triangles of each patch
    order = np.argsort(patch, kind="stable")
    ptr = np.zeros(len(patch_face) + 1, dtype=np.int64)
    np.cumsum(np.bincount(patch, minlength=len(patch_face)), out=ptr[1:])
    per = ptr[pi + 1] - ptr[pi]
    first = np.repeat(ptr[pi] - np.cumsum(per) + per, per)
    ti = order[first + np.arange(int(per.sum()))]
    gi = np.repeat(gi, per)
    tan2_half = float(np.tan(angle)) ** 2
    fc = tri.mean(axis=1)
    fr = np.linalg.norm(tri - fc[:, None, :], axis=2).max(axis=1)
    # per triangle: the least squared tangent at which a face met the cone so far, and the
    # cosine and sine of the cone a face must still meet to narrow it
    entry2 = np.full(n, np.inf)
    cos_t, sin_t = np.full(n, np.cos(angle)), np.full(n, np.sin(angle))
    for s in range(0, len(ti), CHUNK):
        t, g = ti[s : s + CHUNK], gi[s : s + CHUNK]
        live = entry2[t] > 0  # a triangle whose axis a face meets needs no more tests
        t, g = t[live], g[live]
        rel = fc[g] - centres[t]
        dist2 = np.einsum("ij,ij->i", rel, rel)
        near = _sphere_meets_cone(rel, dist2, normals[t], fr[g], cos_t[t], sin_t[t], reach_m)
        t, g = t[near], g[near]
        r2 = cone_entry_tan2(centres[t], normals[t], tri[g], cap)
        met = r2 <= tan2_half
        t = t[met]
        np.minimum.at(entry2, t, r2[met])
        t = np.unique(t)
        narrowed = np.arctan(np.sqrt(entry2[t]))
        cos_t[t], sin_t[t] = np.cos(narrowed), np.sin(narrowed)
    with np.errstate(divide="ignore"):
        return np.where(
            entry2 > tan2_half, float(max_angle_rad), np.arctan(np.sqrt(entry2)) - MARGIN_RAD
        )
