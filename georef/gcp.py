"""Ground control points: reading GCP CSV files and fitting a similarity georef to them.

A GCP pairs a point of the local frame (x_m, y_m, z_m) with the same point measured on Earth,
either as WGS84 geodetic coordinates (lat_deg, lon_deg, h_ellipsoid_m) or in a CRS named by an
EPSG code (crs, crs_x_m, crs_y_m, crs_z_m; x/y in easting/northing order, i.e. longitude/
latitude order for a geographic CRS). The file format is in docs/formats/georef.md.

`fit_georef` finds scale s, rotation R and translation t minimising
sum |q_i - (s R p_i + t)|^2 in a metric CRS (default geocentric ECEF EPSG:4978, where a
similarity is exact; or a projected CRS such as a UTM zone), with Umeyama's closed form
(the SVD solution of Horn/Umeyama, reflection excluded). Degenerate input is refused.
"""

from __future__ import annotations

import csv
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pyproj import CRS, Transformer
from pyproj.exceptions import ProjError

from pnd_fly.errors import GeorefError, InputError
from pnd_fly.georef.transform import (
    FitSummary,
    GcpResidual,
    Georef,
    check_height,
    check_lat_lon,
    metric_crs_3d,
    parse_crs,
)
from pnd_fly.jsonfile import read_text

log = logging.getLogger(__name__)

LOCAL_COLUMNS = ("x_m", "y_m", "z_m")
GEODETIC_COLUMNS = ("lat_deg", "lon_deg", "h_ellipsoid_m")
CRS_COLUMNS = ("crs", "crs_x_m", "crs_y_m", "crs_z_m")
OPTIONAL_COLUMNS = ("id", "alt_amsl_m")
WGS84_3D = "EPSG:4979"
ECEF = "EPSG:4978"

#: Outlier test (leave-one-out, repeated): a GCP is suspicious when the fit of the other
#: points misses it by more than max(SUSPICIOUS_FACTOR * median miss, SUSPICIOUS_MIN_M).
SUSPICIOUS_FACTOR = 3.0
SUSPICIOUS_MIN_M = 0.05
#: With too few points for that test, a residual above this (m) is suspicious.
SUSPICIOUS_ABS_M = 0.5
#: An RMS above this (m) gets a warning of its own.
LARGE_RMS_M = 0.25
#: Points closer than this (m) count as duplicates.
DUPLICATE_M = 1e-3
#: Smallest/largest spread ratio below which points count as collinear.
COLLINEAR_RATIO = 1e-3


@dataclass(frozen=True, eq=False)
class GcpSet:
    """Ground control points read from a file. `local_m` (n, 3) local frame m; `coords` (n, 3)
    x, y, z in `crs` in easting/northing (= lon/lat) order, so lat/lon/h columns give
    crs "EPSG:4979" and coords lon_deg, lat_deg, h_ellipsoid_m; `alt_amsl_m` (n,) or None;
    `lines` the file line of each point."""

    ids: tuple[str, ...]
    local_m: np.ndarray
    crs: str
    coords: np.ndarray
    alt_amsl_m: np.ndarray | None = None
    lines: tuple[int, ...] = ()
    path: Path | None = None

    def __len__(self) -> int:
        return len(self.ids)

    def label(self, i: int) -> str:
        line = f" (line {self.lines[i]})" if self.lines else ""
        return f"GCP '{self.ids[i]}'{line}"

    def wgs84(self) -> np.ndarray:
        """(n, 3) lat_deg, lon_deg, h_ellipsoid_m of the measured points."""
        _, crs = parse_crs(self.crs, self.path)
        t = Transformer.from_crs(crs.to_3d(), CRS(WGS84_3D), always_xy=True)
        try:
            lon, lat, h = t.transform(
                self.coords[:, 0], self.coords[:, 1], self.coords[:, 2], errcheck=True
            )
        except ProjError as exc:
            raise GeorefError(
                f"GCP coordinates outside the domain of {self.crs} ({exc})", self.path
            ) from None
        return np.column_stack([lat, lon, h])


@dataclass(frozen=True)
class GcpFit:
    """Result of `fit_georef`: the georef (its `fit` holds residuals and RMS) and the warnings
    the fit raised (also logged)."""

    georef: Georef
    warnings: tuple[str, ...]
    suspicious: tuple[str, ...]


# --------------------------------------------------------------------------------------------
# Reading


def _cell_number(row: dict[str, str], key: str, line: int, path: Path) -> float:
    text = (row.get(key) or "").strip()
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"line {line}: column {key}: {text!r} is not a number", path) from None
    if not math.isfinite(value):
        raise InputError(f"line {line}: column {key}: {text!r} is not a finite number", path)
    return value


def read_gcps(path: str | Path) -> GcpSet:
    """Read a GCP CSV file (header row; '#' starts a comment line). Raises InputError naming
    the file and line for missing columns, non-numeric cells, mixed CRSs, bad latitudes."""
    path = Path(path)
    text = read_text(path, encoding="utf-8-sig")
    numbered = [
        (i + 1, line)
        for i, line in enumerate(text.splitlines())
        if line.strip() and not line.lstrip().startswith("#")
    ]
    if not numbered:
        raise InputError("empty GCP file (expected a header row and at least 3 points)", path)
    reader = csv.DictReader([line for _, line in numbered], skipinitialspace=True)
    header = [h.strip() for h in reader.fieldnames or ()]
    reader.fieldnames = header
    if len(set(header)) != len(header):
        raise InputError(f"header has repeated columns: {', '.join(header)}", path)
    has_geo = any(c in header for c in GEODETIC_COLUMNS)
    has_crs = any(c in header for c in CRS_COLUMNS)
    if has_geo and has_crs:
        raise InputError(
            "mixes geodetic columns (lat_deg, lon_deg, h_ellipsoid_m) and CRS columns "
            "(crs, crs_x_m, crs_y_m, crs_z_m): use one kind per file",
            path,
        )
    if not (has_geo or has_crs):
        raise InputError(
            "no measured coordinates: expected columns lat_deg, lon_deg, h_ellipsoid_m or "
            "crs, crs_x_m, crs_y_m, crs_z_m (h_ellipsoid_m is the height above the WGS84 "
            "ellipsoid; AMSL heights go in alt_amsl_m)",
            path,
        )
    measured = GEODETIC_COLUMNS if has_geo else CRS_COLUMNS
    missing = [c for c in (*LOCAL_COLUMNS, *measured) if c not in header]
    if missing:
        raise InputError(f"missing column(s) {', '.join(missing)}", path)
    unknown = [c for c in header if c not in (*LOCAL_COLUMNS, *measured, *OPTIONAL_COLUMNS)]
    if unknown:
        raise InputError(f"unknown column(s) {', '.join(unknown)}", path)

    ids: list[str] = []
    lines: list[int] = []
    local: list[list[float]] = []
    coords: list[list[float]] = []
    amsl: list[float] = []
    crs_names: list[str] = []
    rows = list(reader)
    for (line, _), row in zip(numbered[1:], rows, strict=True):
        if None in row or any(v is None for v in row.values()):
            raise InputError(f"line {line}: expected {len(header)} cells", path)
        ids.append((row.get("id") or "").strip() or str(len(ids) + 1))
        lines.append(line)
        local.append([_cell_number(row, c, line, path) for c in LOCAL_COLUMNS])
        if has_geo:
            lat, lon, h = (_cell_number(row, c, line, path) for c in GEODETIC_COLUMNS)
            check_lat_lon(lat, lon, f"line {line}", path)
            check_height(h, f"line {line}: h_ellipsoid_m", path)
            coords.append([lon, lat, h])
        else:
            crs_names.append(parse_crs(row["crs"], path)[0])
            coords.append([_cell_number(row, c, line, path) for c in CRS_COLUMNS[1:]])
        if "alt_amsl_m" in header:
            value = _cell_number(row, "alt_amsl_m", line, path)
            check_height(value, f"line {line}: alt_amsl_m", path)
            amsl.append(value)
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise InputError(f"GCP ids are not unique: {', '.join(dup)}", path)
    if has_crs:
        if len(set(crs_names)) > 1:
            where = {name: lines[crs_names.index(name)] for name in dict.fromkeys(crs_names)}
            listing = ", ".join(f"{n} (first on line {ln})" for n, ln in where.items())
            raise InputError(f"mixed CRSs in one GCP file: {listing}; convert to one CRS", path)
        crs = crs_names[0] if crs_names else WGS84_3D
    else:
        crs = WGS84_3D
    return GcpSet(
        ids=tuple(ids),
        local_m=np.array(local, dtype=float).reshape(-1, 3),
        crs=crs,
        coords=np.array(coords, dtype=float).reshape(-1, 3),
        alt_amsl_m=np.array(amsl) if amsl else None,
        lines=tuple(lines),
        path=path,
    )


# --------------------------------------------------------------------------------------------
# Fitting


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity dst ~ s R src + t (Umeyama 1991, no reflection).
    src, dst (n, 3) with n >= 3 non-collinear points. Returns s, R (3, 3), t (3,)."""
    src = np.asarray(src, dtype=float)
    dst = np.asarray(dst, dtype=float)
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    cov = b.T @ a / len(src)
    U, S, Vt = np.linalg.svd(cov)
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1.0
    R = U @ D @ Vt
    var_s = float((a**2).sum() / len(src))
    s = float(np.trace(np.diag(S) @ D) / var_s)
    t = mu_d - s * R @ mu_s
    return s, R, t


def _check_geometry(points: np.ndarray, gcps: GcpSet, what: str) -> None:
    n = len(points)
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=-1)
    iu = np.triu_indices(n, 1)
    close = np.flatnonzero(d[iu] < DUPLICATE_M)
    if close.size:
        i, j = iu[0][close[0]], iu[1][close[0]]
        raise GeorefError(
            f"{gcps.label(i)} and {gcps.label(j)} are the same point ({what} coordinates "
            f"{d[i, j] * 1000:.2f} mm apart): duplicated GCP",
            gcps.path,
        )
    sv = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if sv[1] < COLLINEAR_RATIO * sv[0]:
        raise GeorefError(
            f"the GCPs are collinear in {what} coordinates (spread {sv[1]:.3g} across vs "
            f"{sv[0]:.3g} along): a similarity needs >= 3 points not on one line",
            gcps.path,
        )


def _check_far_points(llh: np.ndarray, gcps: GcpSet) -> None:
    """Refuse a point that lies far from all the others (lat/lon swapped, wrong zone...)."""
    ecef = Transformer.from_crs(CRS(WGS84_3D), CRS(ECEF), always_xy=True)
    q = np.column_stack(ecef.transform(llh[:, 1], llh[:, 0], llh[:, 2]))
    centre = np.median(q, axis=0)
    dist = np.linalg.norm(q - centre, axis=1)
    p = gcps.local_m
    extent = float(np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1).max())
    limit = max(10.0 * extent, 1000.0)
    worst = int(np.argmax(dist))
    if dist[worst] > limit:
        lat, lon = llh[worst, 0], llh[worst, 1]
        raise GeorefError(
            f"{gcps.label(worst)} at lat {lat:.6f}, lon {lon:.6f} is {dist[worst] / 1000:.1f} km "
            f"from the other GCPs, which span {extent:.0f} m in the local frame: latitude and "
            "longitude swapped, or a wrong sign/zone?",
            gcps.path,
        )


def _check_mirrored(gcps: GcpSet, q: np.ndarray, s: float, R: np.ndarray, t: np.ndarray) -> None:
    """Refuse a left-handed (mirrored) local frame: a fit with a reflection matching the GCPs
    far better than any rotation does."""
    p = gcps.local_m
    rms = float(np.sqrt(np.mean(np.sum((q - (s * p @ R.T + t)) ** 2, axis=1))))
    flip = np.diag([1.0, 1.0, -1.0])
    s_m, R_m, t_m = umeyama(p @ flip, q)  # a rotation of the mirrored points = a reflection
    rms_m = float(np.sqrt(np.mean(np.sum((q - (s_m * (p @ flip) @ R_m.T + t_m)) ** 2, axis=1))))
    if len(p) >= 4 and rms > max(10.0 * rms_m, 0.05):
        raise GeorefError(
            f"the local frame looks mirrored (left-handed): the best rotation leaves an RMS of "
            f"{rms:.3f} m, a reflection {rms_m:.3f} m. pnd-fly needs a right-handed local frame "
            "(x, y horizontal, z up); flip one axis of the mesh and the GCPs",
            gcps.path,
        )


def _leave_one_out_outliers(p: np.ndarray, q: np.ndarray) -> dict[int, float]:
    """Indices of outliers -> their leave-one-out miss (m). Repeatedly fits all active points
    but one, measures how far each left-out point is missed, and flags the worst while it
    stands out (SUSPICIOUS_FACTOR x the median miss, at least SUSPICIOUS_MIN_M); stops when
    fewer than 5 points remain (fits of 3 points extrapolate noise too much to judge)."""
    active = list(range(len(p)))
    flagged: dict[int, float] = {}
    while len(active) >= 5:
        miss = np.empty(len(active))
        for k, i in enumerate(active):
            others = [j for j in active if j != i]
            s, R, t = umeyama(p[others], q[others])
            miss[k] = float(np.linalg.norm(q[i] - (s * R @ p[i] + t)))
        worst = int(np.argmax(miss))
        rest = np.delete(miss, worst)
        if miss[worst] <= max(SUSPICIOUS_FACTOR * float(np.median(rest)), SUSPICIOUS_MIN_M):
            break
        flagged[active.pop(worst)] = float(miss[worst])
    return flagged


def fit_georef(
    gcps: GcpSet,
    crs: str | int | None = None,
    geoid_undulation_m: float | None = None,
) -> GcpFit:
    """Fit a similarity georef local -> `crs` to the GCPs (least squares, Umeyama).

    `crs`: the metric CRS to fit in (EPSG code); default the GCPs' own CRS when it is metric,
    else geocentric ECEF EPSG:4978. `geoid_undulation_m`: N = h_ellipsoid - H_amsl at the site;
    default from the GCPs' alt_amsl_m column (mean) when present. Raises GeorefError for fewer
    than 3 points, duplicated or collinear points, or a point far away from the others."""
    n = len(gcps)
    if n < 3:
        raise GeorefError(f"{n} GCP(s): a similarity fit needs at least 3", gcps.path)
    warnings: list[str] = []
    llh = gcps.wgs84()
    for i in range(n):
        check_lat_lon(float(llh[i, 0]), float(llh[i, 1]), gcps.label(i), gcps.path)
    _check_far_points(llh, gcps)

    if crs is None:
        try:
            fit_crs, crs3 = metric_crs_3d(gcps.crs, gcps.path)
        except GeorefError:
            fit_crs, crs3 = metric_crs_3d(ECEF)
    else:
        fit_crs, crs3 = metric_crs_3d(crs, gcps.path)
    to_fit = Transformer.from_crs(CRS(WGS84_3D), crs3, always_xy=True)
    try:
        q = np.column_stack(to_fit.transform(llh[:, 1], llh[:, 0], llh[:, 2], errcheck=True))
    except ProjError as exc:
        raise GeorefError(f"GCPs outside the domain of {fit_crs} ({exc})", gcps.path) from None

    _check_geometry(gcps.local_m, gcps, "local")
    _check_geometry(q, gcps, "measured")
    s, R, t = umeyama(gcps.local_m, q)
    _check_mirrored(gcps, q, s, R, t)

    if gcps.alt_amsl_m is not None and geoid_undulation_m is None:
        undulations = llh[:, 2] - gcps.alt_amsl_m
        geoid_undulation_m = float(undulations.mean())
        spread = float(undulations.max() - undulations.min())
        if spread > 0.2:
            warnings.append(
                f"h_ellipsoid_m - alt_amsl_m varies by {spread:.2f} m between GCPs "
                f"(mean N = {geoid_undulation_m:.3f} m): check the AMSL heights"
            )
        if abs(geoid_undulation_m) > 120.0:
            raise GeorefError(
                f"h_ellipsoid_m - alt_amsl_m = {geoid_undulation_m:.1f} m is not a geoid "
                "undulation: ellipsoidal and AMSL heights swapped?",
                gcps.path,
            )

    georef = Georef.from_similarity(fit_crs, s, R, t, geoid_undulation_m=geoid_undulation_m)
    # residuals (measured - fitted) in the ENU frame at the centroid, metres
    fitted_llh = georef.wgs84_from_local(gcps.local_m)
    c_llh = np.median(llh, axis=0)
    enu = Georef.from_origin(float(c_llh[0]), float(c_llh[1]), float(c_llh[2]), heading_deg=90.0)
    r = enu.local_from_wgs84(llh) - enu.local_from_wgs84(fitted_llh)
    norms = np.linalg.norm(r, axis=1)
    rms = float(np.sqrt(np.mean(norms**2)))
    residuals = tuple(
        GcpResidual(
            id=gcps.ids[i], d_east_m=float(r[i, 0]), d_north_m=float(r[i, 1]), d_up_m=float(r[i, 2])
        )
        for i in range(n)
    )
    summary = FitSummary(
        source=gcps.path.name if gcps.path else "",
        crs=fit_crs,
        rms_m=rms,
        max_residual_m=float(norms.max()),
        residuals=residuals,
    )
    georef = Georef.from_similarity(
        fit_crs, s, R, t, geoid_undulation_m=geoid_undulation_m, fit=summary
    )

    misses = _leave_one_out_outliers(gcps.local_m, q)
    for i in range(n):
        if n < 5 and norms[i] > SUSPICIOUS_ABS_M:
            misses[i] = float("nan")
    suspicious = tuple(gcps.ids[i] for i in sorted(misses))
    for i in sorted(misses):
        why = "" if np.isnan(misses[i]) else f"the other GCPs place it {misses[i]:.3f} m off; "
        warnings.append(
            f"suspicious residual {norms[i]:.3f} m at {gcps.label(i)} ({why}RMS {rms:.3f} m): "
            "mismatched point or typo?"
        )
    if rms > LARGE_RMS_M:
        warnings.append(f"large RMS {rms:.3f} m: check the GCPs")
    if n < 5:
        warnings.append(f"only {n} GCPs: too little redundancy to detect a wrong point reliably")
    if abs(s - 1.0) > 0.01:
        warnings.append(
            f"fitted scale {s:.5f}: the local frame should be in metres (is the mesh in mm, "
            "or a GCP's local coordinates wrong?)"
        )
    for w in warnings:
        log.warning("%s", w)
    return GcpFit(georef=georef, warnings=tuple(warnings), suspicious=suspicious)
