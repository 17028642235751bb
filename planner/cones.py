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
casting a ray. A neighbouring building within reach narrows the cones of the walls facing it,
yet only segments that reach it can meet it: the near cone (`FreeCones`) is the free cone
against the faces within `NEAR_FRACTION` of the reach, and it holds for segments shorter than
the distance of the nearest farther face that enters it (no point of the segment from the
lifted centre to a camera is farther from the centre than the camera, lift aside).

The exact test of a face G against K(T): clip G to the half-space above the cap, project it
from the apex onto the plane at unit height along Tn (a central projection maps segments to
segments), where K becomes the disk of radius tan(angle): G meets K when the axis meets the
clipped G, or one of the clipped polygon's edges comes within that radius of the centre; the
least angle at which G meets the cone is the arctangent of that polygon's distance from the
centre.
Frames: local metres, like the mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from scipy.spatial import cKDTree

NEAR_FRACTION = 0.5  # faces nearer than this fraction of the reach make the near cone
NEAR_MARGIN_M = 0.05  # the near cone's reach is shortened by this (float32 ray lengths)
MARGIN_RAD = 0.01  # the cone is widened by this (float32 cheap tests admit slightly wider rays)
PATCH_M = 2.0  # triangles of one face are grouped in cells of this size for the coarse test


@numba.njit(cache=True, nogil=True)
def _segment_dist2(ax: float, ay: float, bx: float, by: float) -> float:
    """Squared distance of the 2-D segment (ax, ay) -> (bx, by) from the origin."""
    ex, ey = bx - ax, by - ay
    ee = ex * ex + ey * ey
    s = -(ax * ex + ay * ey) / ee if ee > 0 else 0.0
    s = min(max(s, 0.0), 1.0)
    px, py = ax + s * ex, ay + s * ey
    return px * px + py * py


@numba.njit(cache=True, nogil=True)
def _entry_tan2(apex: np.ndarray, axis: np.ndarray, tri: np.ndarray, cap_m: float) -> float:
    """`cone_entry_tan2` of one cone (apex (3,), unit axis (3,)) and triangle (3, 3)."""
    hx, hy = (1.0, 0.0) if abs(axis[0]) < 0.9 else (0.0, 1.0)
    # u = axis x helper (helper (hx, hy, 0)), normalised; v = axis x u
    ux, uy, uz = -axis[2] * hy, axis[2] * hx, axis[0] * hy - axis[1] * hx
    un = np.sqrt(ux * ux + uy * uy + uz * uz)
    ux, uy, uz = ux / un, uy / un, uz / un
    vx, vy, vz = (
        axis[1] * uz - axis[2] * uy,
        axis[2] * ux - axis[0] * uz,
        axis[0] * uy - axis[1] * ux,
    )
    x, y, z = np.empty(3), np.empty(3), np.empty(3)
    for q in range(3):
        rx, ry, rz = tri[q, 0] - apex[0], tri[q, 1] - apex[1], tri[q, 2] - apex[2]
        x[q] = rx * ux + ry * uy + rz * uz
        y[q] = rx * vx + ry * vy + rz * vz
        z[q] = rx * axis[0] + ry * axis[1] + rz * axis[2]
    # The axis meets G above the cap: origin inside the orthographic (x, y) triangle.
    d0, d1, d2 = x[1] * y[0] - y[1] * x[0], x[2] * y[1] - y[2] * x[1], x[0] * y[2] - y[0] * x[2]
    area = d0 + d1 + d2
    inside = (d0 >= 0 and d1 >= 0 and d2 >= 0) or (d0 <= 0 and d1 <= 0 and d2 <= 0)
    if inside and area != 0:
        if (d1 * z[0] + d2 * z[1] + d0 * z[2]) / area >= cap_m:  # barycentric height
            return 0.0
    elif inside and (z[0] >= cap_m or z[1] >= cap_m or z[2] >= cap_m):
        return 0.0  # degenerate: conservative
    r2 = np.inf
    n_cut, cx, cy = 0, np.empty(2), np.empty(2)  # where edges cross the cap (for its edge)
    for i in range(3):
        j = (i + 1) % 3
        za, zb = z[i], z[j]
        above_i, above_j = za >= cap_m, zb >= cap_m
        if not (above_i or above_j):
            continue
        s = (cap_m - za) / (zb - za) if za != zb else 0.0
        s = min(max(s, 0.0), 1.0)
        sa = 0.0 if above_i else s  # the part of the edge above the cap: [sa, sb]
        sb = 1.0 if above_j else s
        pza = max(za + sa * (zb - za), cap_m)
        pzb = max(za + sb * (zb - za), cap_m)
        ax_, ay_ = (x[i] + sa * (x[j] - x[i])) / pza, (y[i] + sa * (y[j] - y[i])) / pza
        bx_, by_ = (x[i] + sb * (x[j] - x[i])) / pzb, (y[i] + sb * (y[j] - y[i])) / pzb
        r2 = min(r2, _segment_dist2(ax_, ay_, bx_, by_))
        if above_i != above_j and n_cut < 2:
            cx[n_cut], cy[n_cut] = (bx_, by_) if above_i else (ax_, ay_)
            n_cut += 1
    if n_cut == 2:  # the cap's edge joins the two crossing points
        r2 = min(r2, _segment_dist2(cx[0], cy[0], cx[1], cy[1]))
    return r2


@numba.njit(cache=True, nogil=True)
def _entries_tan2(apex: np.ndarray, axis: np.ndarray, tri: np.ndarray, cap_m: float) -> np.ndarray:
    out = np.empty(len(apex))
    for k in range(len(apex)):
        out[k] = _entry_tan2(apex[k], axis[k], tri[k], cap_m)
    return out


def cone_entry_tan2(
    apex: np.ndarray, axis: np.ndarray, tri: np.ndarray, cap_m: float
) -> np.ndarray:
    """(k,) squared tangent of the least half-angle at which the cone with apex (k, 3) and unit axis
    (k, 3), above height `cap_m` along the axis (m), meets triangle `tri` (k, 3, 3): 0 where the
    axis meets the part above the cap, inf where no part is above it. The part above the cap,
    projected from the apex onto the plane at unit height, is a convex polygon; the cone of
    half-angle atan(r) is the disk of radius r there, so the least r is 0 when the polygon holds
    the origin and otherwise the distance from the origin of its nearest edge. Compiled (numba),
    one triangle at a time."""
    as_f = [np.ascontiguousarray(a, dtype=float) for a in (apex, axis, tri)]
    return _entries_tan2(
        as_f[0].reshape(-1, 3), as_f[1].reshape(-1, 3), as_f[2].reshape(-1, 3, 3), float(cap_m)
    )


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
    from the patch's bounding sphere (the union of its triangles' cones); by patch, then by
    distance."""
    n_p = len(patch_face)
    count = np.bincount(patch, minlength=n_p)[:, None]
    pc = np.stack([np.bincount(patch, centres[:, k], n_p) for k in range(3)], 1) / count
    pr = np.zeros(n_p)
    np.maximum.at(pr, patch, np.linalg.norm(centres - pc[patch], axis=1))
    fc = tri.mean(axis=1)
    fr = np.linalg.norm(tri - fc[:, None, :], axis=2).max(axis=1)
    # the faces whose bounding spheres come within reach of each patch's (a superset of the
    # reach test below), from a k-d tree of the face centres: work bounded by the neighbourhood;
    # sorted, so the pairs come by patch, then by face
    near = cKDTree(fc).query_ball_point(
        pc, reach_m + pr + fr.max(initial=0.0) + 1e-6, return_sorted=True
    )
    pi = np.repeat(np.arange(n_p), [len(q) for q in near])
    gi = np.concatenate([np.asarray(q, dtype=np.int64) for q in near] + [np.zeros(0, np.int64)])
    keep, dist2 = _front_and_near(
        pi, gi, patch_face, tri, face_normals, pc, pr, fc, fr,
        np.array([np.cos(angle_rad), np.sin(angle_rad), reach_m, cap_m]),
    )  # fmt: skip
    pi, gi, dist2 = pi[keep], gi[keep], dist2[keep]
    # every patch's nearest face first, so that a triangle whose cone a near face meets is
    # settled by its first tests
    by_patch = np.lexsort((dist2, pi))
    return pi[by_patch], gi[by_patch]


@numba.njit(cache=True, nogil=True)
def _front_and_near(
    pi: np.ndarray,
    gi: np.ndarray,
    patch_face: np.ndarray,
    tri: np.ndarray,
    fn: np.ndarray,
    pc: np.ndarray,
    pr: np.ndarray,
    fc: np.ndarray,
    fr: np.ndarray,
    limits: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """`_candidate_faces`' tests of its (patch pi, face gi) pairs (k,): (k,) bool, face G
    (vertices tri (f, 3, 3), unit normals fn (f, 3), bounding spheres fc (f, 3), fr (f,)) is
    not the patch's face F = patch_face[p], a vertex of G lies above F's plane by at least half
    the cap, and G's bounding sphere may meet the cone from the patch's (pc (p, 3), pr (p,)),
    axis F's normal, within reach (`limits`: cosine and sine of the half-angle, reach, cap):
    the sphere holds the apex, or its centre is within the half-angle + asin(rho / distance)
    of the axis (in cosines: along >= cos(half) sqrt(dist2 - rho^2) - sin(half) rho); and (k,)
    the squared distance of the sphere centres. Compiled: one pass, no (k, 3, 3) gathers
    (grid16: 2M pairs, 1 s in numpy), the same float64 sums in the same order as its einsums."""
    cos_half, sin_half, reach_m, cap_m = limits[0], limits[1], limits[2], limits[3]
    keep = np.zeros(len(pi), dtype=np.bool_)
    dist2 = np.zeros(len(pi))
    for k in range(len(pi)):
        p, g = pi[k], gi[k]
        f = patch_face[p]
        if g == f:
            continue
        n0, n1, n2 = fn[f, 0], fn[f, 1], fn[f, 2]
        base = 0.0
        base += tri[f, 0, 0] * n0
        base += tri[f, 0, 1] * n1
        base += tri[f, 0, 2] * n2
        top = -np.inf
        for v in range(3):
            h = 0.0
            h += tri[g, v, 0] * n0
            h += tri[g, v, 1] * n1
            h += tri[g, v, 2] * n2
            top = max(top, h - base)
        if not top >= 0.5 * cap_m:
            continue
        r0, r1, r2 = fc[g, 0] - pc[p, 0], fc[g, 1] - pc[p, 1], fc[g, 2] - pc[p, 2]
        d2 = 0.0
        d2 += r0 * r0
        d2 += r1 * r1
        d2 += r2 * r2
        rho = fr[g] + pr[p]
        along = 0.0
        along += r0 * n0
        along += r1 * n1
        along += r2 * n2
        slack = np.sqrt(max(d2 - rho * rho, 0.0))
        cone = along >= cos_half * slack - sin_half * rho
        dist2[k] = d2
        keep[k] = d2 <= (reach_m + rho) ** 2 and (d2 <= rho * rho or cone)
    return keep, dist2


@numba.njit(cache=True, nogil=True)
def outside_near_cones(
    flat: np.ndarray,
    ci: np.ndarray,
    ti: np.ndarray,
    C: np.ndarray,
    start: np.ndarray,
    near_m: np.ndarray,
    near_cos2: np.ndarray,
    along: np.ndarray,
    dist2: np.ndarray,
    lift_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pairs (p,) `flat`, `ci`, `ti` (new arrays) whose segment is not within its triangle's
    near cone. The segment of pair i (camera ci[i] of centres C (c, 3), triangle ti[i] with
    lifted centre start[ti[i]] (n, 3), m; along-normal and squared distances along[flat[i]],
    dist2[flat[i]] (float32, flattened)) is not within it when near_m[t] (n,)
    m is 0 (none), or the segment is at least near_m[t] - `lift_m` long, or
    along^2 < near_cos2[t] (n,) float32 * dist2. Compiled: one pass, no temporaries (numpy's
    gathers of the pairs of triangles with a near cone cost 32 ns per pair on grid16)."""
    out_flat, out_ci, out_ti = np.empty_like(flat), np.empty_like(ci), np.empty_like(ti)
    k = 0
    for i in range(len(flat)):
        t, c = ti[i], ci[i]
        reach = near_m[t]
        if reach > 0:
            dx, dy, dz = C[c, 0] - start[t, 0], C[c, 1] - start[t, 1], C[c, 2] - start[t, 2]
            if np.sqrt(dx * dx + dy * dy + dz * dz) + lift_m < reach:
                a, r2 = along[flat[i]], dist2[flat[i]]
                if a * a >= near_cos2[t] * r2:
                    continue  # within the near cone: clear
        out_flat[k], out_ci[k], out_ti[k] = flat[i], c, t
        k += 1
    return out_flat[:k], out_ci[:k], out_ti[:k]


@dataclass(frozen=True)
class FreeCones:
    """The free viewing cones of n triangles (`free_angles`): the segment from the lifted
    centre of triangle t to a camera within `angle_rad[t]` of its normal is clear, and so is
    one shorter than `near_m[t]` (from the centre to the camera) within `near_angle_rad[t]`."""

    angle_rad: np.ndarray  # (n,) rad: free within the whole reach (negative: none)
    near_angle_rad: np.ndarray  # (n,) rad: free within `near_m` (> angle_rad where near_m > 0)
    near_m: np.ndarray  # (n,) m: 0 where the near cone is no wider

    @classmethod
    def whole(cls, n: int, angle_rad: float) -> FreeCones:
        """n triangles whose viewing cones of `angle_rad` are wholly free."""
        return cls(np.full(n, float(angle_rad)), np.full(n, float(angle_rad)), np.zeros(n))


def _angle(entry2: np.ndarray, tan2_half: float, max_angle_rad: float) -> np.ndarray:
    """(n,) rad: the free angle below the least squared entry tangents `entry2` (n,)."""
    with np.errstate(divide="ignore"):
        return np.where(
            entry2 > tan2_half, float(max_angle_rad), np.arctan(np.sqrt(entry2)) - MARGIN_RAD
        )


def free_angles(
    centres: np.ndarray,
    normals: np.ndarray,
    source: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    max_angle_rad: float,
    reach_m: float,
    lift_m: float,
) -> FreeCones:
    """The viewing cones of triangles t (centre (n, 3), unit normal (n, 3), on mesh face
    `source` (n,); apex at the centre, axis the normal, above `lift_m` / 2, within `reach_m`)
    that no face of the mesh (vertices (v, 3) m, faces (f, 3)) meets: a segment from the lifted
    centre to a camera within that angle of the normal is clear. `angle_rad`: `max_angle_rad`
    where no face meets the cone of `max_angle_rad` + `MARGIN_RAD` (the whole viewing cone is
    free); else the least angle at which a face meets it, less `MARGIN_RAD` (negative where a
    face meets the axis). The near cone: the same against the faces that come within
    `NEAR_FRACTION` of the reach of the centre (the building's own, where its neighbours are
    farther), up to `near_m`, the least distance of a farther face that enters it, less
    `NEAR_MARGIN_M` (distances of the faces' bounding spheres or planes: never more than the
    face's)."""
    n = len(centres)
    if n == 0 or len(faces) == 0:
        return FreeCones.whole(n, max_angle_rad)
    tri = np.asarray(vertices, dtype=float)[np.asarray(faces)]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    angle = max_angle_rad + MARGIN_RAD
    cap = 0.5 * lift_m
    patch, patch_face = _patches(centres, np.asarray(source, dtype=np.int64))
    pi, gi = _candidate_faces(centres, patch, patch_face, tri, fn, angle, reach_m, cap)
    tan2_half = float(np.tan(angle)) ** 2
    entry2, near2, near_m = _entries(centres, normals, tri, fn, patch, pi, gi, angle, reach_m, cap)
    far, near = _angle(entry2, tan2_half, max_angle_rad), _angle(near2, tan2_half, max_angle_rad)
    wider = (near > far) & (near > 0)
    near_m = np.where(wider, np.clip(np.minimum(near_m, reach_m) - NEAR_MARGIN_M, 0, None), 0.0)
    return FreeCones(far, np.where(near_m > 0, near, far), near_m)


def _entries(
    centres: np.ndarray,
    normals: np.ndarray,
    tri: np.ndarray,
    fn: np.ndarray,
    patch: np.ndarray,
    pi: np.ndarray,
    gi: np.ndarray,
    angle_rad: float,
    reach_m: float,
    cap_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n,) each: the least squared tangent at which a face meets the cone of triangle t
    (centres (n, 3), normals (n, 3), in patches `patch` (n,); half-angle `angle_rad`, above
    `cap_m`, within `reach_m`), of the faces `tri` (f, 3, 3) (unit normals `fn` (f, 3)) tried for
    the patch's triangles in (patch, face) pairs `pi`, `gi` (by patch); the same of the near
    faces (within `NEAR_FRACTION` of the reach); and the least distance from the centre of a
    farther face that enters that near cone (m, inf: none). Each triangle tries its patch's
    faces in order against its cones narrowed so far (`_try_faces`)."""
    n, n_p = len(centres), int(patch.max(initial=-1)) + 1
    fc = tri.mean(axis=1)
    fr = np.linalg.norm(tri - fc[:, None, :], axis=2).max(axis=1)
    tri_ptr, face_ptr = np.zeros(n_p + 1, dtype=np.int64), np.zeros(n_p + 1, dtype=np.int64)
    np.cumsum(np.bincount(patch, minlength=n_p), out=tri_ptr[1:])
    np.cumsum(np.bincount(pi, minlength=n_p), out=face_ptr[1:])
    out = np.full((3, n), np.inf)  # entry2, near2, near_m
    _try_faces(
        tri_ptr,
        np.argsort(patch, kind="stable"),
        face_ptr,
        np.ascontiguousarray(gi, dtype=np.int64),
        np.ascontiguousarray(centres, dtype=float),
        np.ascontiguousarray(normals, dtype=float),
        np.ascontiguousarray(tri, dtype=float),
        fc,
        fr,
        np.ascontiguousarray(fn, dtype=float),
        np.array([angle_rad, NEAR_FRACTION * reach_m, reach_m, cap_m], dtype=float),
        out,
    )
    return out[0], out[1], out[2]


@numba.njit(cache=True, nogil=True)
def _try_faces(
    tri_ptr: np.ndarray,
    tris: np.ndarray,
    face_ptr: np.ndarray,
    faces: np.ndarray,
    centres: np.ndarray,
    normals: np.ndarray,
    tri: np.ndarray,
    fc: np.ndarray,
    fr: np.ndarray,
    fn: np.ndarray,
    limits: np.ndarray,
    out: np.ndarray,
) -> None:
    """`_entries`' pass: the triangles tris[tri_ptr[p]:tri_ptr[p + 1]] of each patch p try the
    faces faces[face_ptr[p]:face_ptr[p + 1]] of tri (f, 3, 3) (bounding spheres: centres
    fc (f, 3), radii fr (f,); unit normals fn (f, 3)) against their cones (apex centres (n, 3),
    axis normals (n, 3); `limits`: half-angle, split, reach, cap), into out (3, n): entry2,
    near2, near_m, inf on entry. The distance of a face from the apex: that of its bounding
    sphere or its plane, the larger (no point of the face is nearer). A face nearer than the
    split, or than near_m, is tried against the near cone (not once its axis is met,
    near2 = 0), a farther one against the whole cone (not once entry2 = 0): a face outside a
    cone is outside every narrower one, a face beyond the distance beyond every nearer one.
    Its exact test (`_entry_tan2`) only where its bounding sphere comes within reach and
    meets that cone (holds the apex, or its centre is within the half-angle + asin(radius /
    distance) of the axis)."""
    angle_rad, split, reach_m, cap_m = limits[0], limits[1], limits[2], limits[3]
    tan2_half = np.tan(angle_rad) ** 2
    cs = np.empty((2, 2))  # (cosine, sine) x (whole, near): the triangle's cones narrowed
    for p in range(len(tri_ptr) - 1):
        for q in range(tri_ptr[p], tri_ptr[p + 1]):
            a = tris[q]
            cs[0, :], cs[1, :] = np.cos(angle_rad), np.sin(angle_rad)
            e2, n2, nm = np.inf, np.inf, np.inf
            cx, cy, cz = centres[a, 0], centres[a, 1], centres[a, 2]
            nx, ny, nz = normals[a, 0], normals[a, 1], normals[a, 2]
            for i in range(face_ptr[p], face_ptr[p + 1]):
                b = faces[i]
                rx, ry, rz = fc[b, 0] - cx, fc[b, 1] - cy, fc[b, 2] - cz
                dist2 = rx * rx + ry * ry + rz * rz
                rho = fr[b]
                if dist2 > (reach_m + rho) * (reach_m + rho):
                    continue
                plane = abs(
                    (cx - tri[b, 0, 0]) * fn[b, 0]
                    + (cy - tri[b, 0, 1]) * fn[b, 1]
                    + (cz - tri[b, 0, 2]) * fn[b, 2]
                )
                d = max(np.sqrt(dist2) - rho, plane)
                side = 1 if (d < split or d < nm) and n2 > 0 else 0
                if side == 0 and not e2 > 0:
                    continue
                if dist2 > rho * rho:
                    along = rx * nx + ry * ny + rz * nz
                    if along < cs[0, side] * np.sqrt(dist2 - rho * rho) - cs[1, side] * rho:
                        continue
                r2 = _entry_tan2(centres[a], normals[a], tri[b], cap_m)
                if not r2 <= tan2_half:
                    continue
                if r2 < e2:
                    e2 = r2
                    cs[0, 0], cs[1, 0] = (
                        np.cos(np.arctan(np.sqrt(r2))),
                        np.sin(np.arctan(np.sqrt(r2))),
                    )
                if d < split and r2 < n2:
                    n2 = r2
                    cs[0, 1], cs[1, 1] = (
                        np.cos(np.arctan(np.sqrt(r2))),
                        np.sin(np.arctan(np.sqrt(r2))),
                    )
                elif d >= split and r2 < n2 and d < nm:
                    nm = d
            out[0, a], out[1, a], out[2, a] = e2, n2, nm
