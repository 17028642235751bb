"""`Georef`: where the mesh's `local` frame (metres, z up) is on Earth, and every conversion
between `local` and `wgs84` (EPSG:4979: lat_deg, lon_deg, h_ellipsoid_m).

Two kinds, one file format ("pnd-fly-georef", docs/formats/georef.md):

* "origin": the local frame is the ENU (east-north-up, topocentric) frame at a WGS84 origin,
  rotated about the vertical so that local +x points to the compass heading `heading_deg`
  (clockwise from true north; 90 = local +x is east = plain ENU). Scale 1.
* "similarity": `p_crs = scale * R_crs_from_local @ p_local + t_crs_m` into a metric CRS named
  by EPSG code: a projected CRS (x = easting, y = northing, z = ellipsoidal height of the CRS's
  datum) or geocentric ECEF (EPSG:4978). Ground-control fits (georef/gcp.py) produce this kind.

pyproj does all the geodesy: a "+proj=topocentric" pipeline for the origin kind, a
CRS -> EPSG:4979 transformer for the similarity kind, `Geod.inv` for compass azimuths.
All methods are vectorised over points and never modify their inputs.
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pyproj import CRS, Geod, Transformer
from pyproj.enums import TransformDirection
from pyproj.exceptions import CRSError, ProjError

from pnd_fly.errors import GeorefError, InputError
from pnd_fly.georef import heights
from pnd_fly.jsonfile import check_versioned, read_versioned, require_keys, write_json_atomic

log = logging.getLogger(__name__)

FORMAT = "pnd-fly-georef"
VERSION = 1
KINDS = ("origin", "similarity")

_COMMON = ("format", "version", "kind")
_ORIGIN_KEYS = ("lat_deg", "lon_deg", "h_ellipsoid_m", "heading_deg", "amsl_m")
_SIMILARITY_KEYS = ("crs", "scale", "R_crs_from_local", "t_crs_m", "geoid_undulation_m")
_OPTIONAL = ("fit", "comment")
_FIT_KEYS = ("source", "crs", "n_points", "rms_m", "max_residual_m", "residuals")
_RESIDUAL_KEYS = ("id", "d_east_m", "d_north_m", "d_up_m", "norm_m")

_GEOD = Geod(ellps="WGS84")
_WGS84_3D = "EPSG:4979"
#: Heights outside this range (m) are not plausible for a site a multicopter flies at.
H_LIMIT_M = 10_000.0


# --------------------------------------------------------------------------------------------
# Records


@dataclass(frozen=True)
class GcpResidual:
    """Residual of one ground control point after a fit, measured minus fitted, in the ENU
    frame at the GCPs' median position (m)."""

    id: str
    d_east_m: float
    d_north_m: float
    d_up_m: float

    @property
    def norm_m(self) -> float:
        return math.sqrt(self.d_east_m**2 + self.d_north_m**2 + self.d_up_m**2)

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "d_east_m": round(self.d_east_m, 5),
            "d_north_m": round(self.d_north_m, 5),
            "d_up_m": round(self.d_up_m, 5),
            "norm_m": round(self.norm_m, 5),
        }


@dataclass(frozen=True)
class FitSummary:
    """How a similarity georef was fitted from ground control points (informational)."""

    source: str
    crs: str
    rms_m: float
    max_residual_m: float
    residuals: tuple[GcpResidual, ...]

    @property
    def n_points(self) -> int:
        return len(self.residuals)

    def to_json(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "crs": self.crs,
            "n_points": self.n_points,
            "rms_m": round(self.rms_m, 5),
            "max_residual_m": round(self.max_residual_m, 5),
            "residuals": [r.to_json() for r in self.residuals],
        }

    @classmethod
    def from_json(cls, data: Any, path: str | Path | None = None) -> FitSummary:
        if not isinstance(data, dict):
            raise InputError("georef: 'fit' must be an object", path)
        require_keys(data, _FIT_KEYS, (), "georef fit", path)
        if not isinstance(data["residuals"], list):
            raise InputError("georef fit: 'residuals' must be a list", path)
        residuals = []
        for i, r in enumerate(data["residuals"]):
            if not isinstance(r, dict):
                raise InputError(f"georef fit: residual #{i} must be an object", path)
            require_keys(r, _RESIDUAL_KEYS, (), f"georef fit residual #{i}", path)
            residuals.append(
                GcpResidual(
                    id=str(r["id"]),
                    d_east_m=_number(r, "d_east_m", path),
                    d_north_m=_number(r, "d_north_m", path),
                    d_up_m=_number(r, "d_up_m", path),
                )
            )
        if data["n_points"] != len(residuals):
            raise InputError("georef fit: n_points does not match the residuals", path)
        return cls(
            source=str(data["source"]),
            crs=str(data["crs"]),
            rms_m=_number(data, "rms_m", path),
            max_residual_m=_number(data, "max_residual_m", path),
            residuals=tuple(residuals),
        )


# --------------------------------------------------------------------------------------------
# Validation helpers


def _number(data: Mapping[str, Any], key: str, path: str | Path | None) -> float:
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise GeorefError(f"georef: '{key}' must be a finite number, got {value!r}", path)
    return float(value)


def _optional_number(data: Mapping[str, Any], key: str, path: str | Path | None) -> float | None:
    return None if data.get(key) is None else _number(data, key, path)


def check_lat_lon(lat_deg: float, lon_deg: float, what: str, path: str | Path | None) -> None:
    """Raise GeorefError unless -90 <= lat <= 90 and -180 <= lon <= 180 (finite)."""
    if not (math.isfinite(lat_deg) and -90.0 <= lat_deg <= 90.0):
        raise GeorefError(f"{what}: latitude {lat_deg!r} is outside -90..90 degrees", path)
    if not (math.isfinite(lon_deg) and -180.0 <= lon_deg <= 180.0):
        raise GeorefError(f"{what}: longitude {lon_deg!r} is outside -180..180 degrees", path)


def check_height(h_m: float, what: str, path: str | Path | None) -> None:
    if not (math.isfinite(h_m) and abs(h_m) <= H_LIMIT_M):
        raise GeorefError(
            f"{what}: height {h_m!r} m is not plausible (|h| <= {H_LIMIT_M:.0f} m; metres, not feet?)",
            path,
        )


def parse_crs(code: Any, path: str | Path | None = None) -> tuple[str, CRS]:
    """Resolve an EPSG code ("EPSG:32633", "epsg:32633", "32633" or 32633) to its normalized
    name "EPSG:nnnn" and the pyproj CRS. Unknown codes raise GeorefError."""
    text = str(code).strip()
    digits = text[5:] if text.upper().startswith("EPSG:") else text
    if not digits.isdigit():
        raise GeorefError(f"CRS must be an EPSG code like EPSG:32633, got {text!r}", path)
    name = f"EPSG:{int(digits)}"
    try:
        crs = CRS.from_user_input(name)
    except CRSError:
        raise GeorefError(f"unknown CRS {name} (not in PROJ's EPSG database)", path) from None
    return name, crs


def metric_crs_3d(code: Any, path: str | Path | None = None) -> tuple[str, CRS]:
    """A projected or geocentric CRS in metres, promoted to 3D (ellipsoidal height as z)."""
    name, crs = parse_crs(code, path)
    if not (crs.is_projected or crs.is_geocentric) or crs.is_compound:
        kind = "geographic (degrees)" if crs.is_geographic else crs.type_name
        raise GeorefError(
            f"{name} ({crs.name}) is {kind}: a similarity georef needs a projected CRS "
            "(e.g. a UTM zone) or geocentric ECEF EPSG:4978",
            path,
        )
    crs3 = crs if crs.is_geocentric else crs.to_3d()
    units = {a.unit_name for a in crs3.axis_info}
    if units != {"metre"}:
        raise GeorefError(f"{name} ({crs.name}) has axis units {sorted(units)}, not metres", path)
    return name, crs3


def _rotation(value: Any, path: str | Path | None) -> np.ndarray:
    try:
        R = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise GeorefError("georef: R_crs_from_local must be a 3x3 array of numbers", path) from None
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise GeorefError("georef: R_crs_from_local must be a 3x3 array of finite numbers", path)
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise GeorefError("georef: R_crs_from_local is not a rotation (orthonormal, det +1)", path)
    return R


def _rows(R: np.ndarray) -> tuple[tuple[float, float, float], ...]:
    return tuple((float(r[0]), float(r[1]), float(r[2])) for r in np.asarray(R, dtype=float))


def _as_points(p: Any, what: str) -> tuple[np.ndarray, tuple[int, ...]]:
    arr = np.asarray(p, dtype=float)
    if arr.shape[-1:] != (3,):
        raise ValueError(f"{what} must have shape (n, 3) or (3,), got {arr.shape}")
    return arr.reshape(-1, 3), arr.shape


def _R_enu_from_local(heading_deg: float) -> np.ndarray:
    """Rotation about the vertical taking local axes to ENU: local +x -> compass heading."""
    h = math.radians(heading_deg)
    s, c = math.sin(h), math.cos(h)
    return np.array([[s, -c, 0.0], [c, s, 0.0], [0.0, 0.0, 1.0]])


# --------------------------------------------------------------------------------------------
# The georef


_WARNED: set[str] = set()


def _warn_process_once(message: str) -> None:
    """Log `message` as a warning the first time this process sees it (a georef is loaded
    again by every stage; the user needs to read it once)."""
    if message not in _WARNED:
        _WARNED.add(message)
        log.warning("%s", message)


@dataclass(frozen=True)
class Georef:
    """Placement of the local frame on Earth. Build with `from_origin`, `from_similarity`,
    `from_json`/`load` or `pnd_fly.georef.gcp.fit_georef`; fields of the other kind are None.

    Origin kind: `lat_deg`, `lon_deg`, `h_ellipsoid_m` of the local origin, `heading_deg` of
    local +x, `amsl_m` = AMSL height of the local origin (None if unknown).
    Similarity kind: `crs` ("EPSG:nnnn"), `scale`, `R_crs_from_local` (3x3 rows), `t_crs_m`,
    `geoid_undulation_m` = N = h_ellipsoid - H_amsl at the site (None if unknown).
    """

    kind: str
    lat_deg: float | None = None
    lon_deg: float | None = None
    h_ellipsoid_m: float | None = None
    heading_deg: float | None = None
    amsl_m: float | None = None
    crs: str | None = None
    scale: float | None = None
    R_crs_from_local: tuple[tuple[float, float, float], ...] | None = None
    t_crs_m: tuple[float, float, float] | None = None
    geoid_undulation_m: float | None = None
    fit: FitSummary | None = None
    comment: str | None = None
    path: Path | None = field(default=None, compare=False, repr=False)

    def __getstate__(self) -> dict[str, Any]:
        """Pickle/deepcopy without the cached pyproj objects (rebuilt on first use)."""
        return {
            k: v for k, v in self.__dict__.items() if k not in ("_pipes", "_affine", "_warn_once")
        }

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    # ---- construction ----------------------------------------------------------------------

    @classmethod
    def from_origin(
        cls,
        lat_deg: float,
        lon_deg: float,
        h_ellipsoid_m: float,
        heading_deg: float = 0.0,
        amsl_m: float | None = None,
    ) -> Georef:
        """Local frame = ENU at (lat_deg, lon_deg, h_ellipsoid_m on WGS84) rotated so that
        local +x points to compass heading `heading_deg` (deg clockwise from true north).
        `amsl_m`: AMSL height of the origin (m), used when no geoid grid is installed."""
        g = cls(
            kind="origin",
            lat_deg=float(lat_deg),
            lon_deg=float(lon_deg),
            h_ellipsoid_m=float(h_ellipsoid_m),
            heading_deg=float(heading_deg),
            amsl_m=None if amsl_m is None else float(amsl_m),
        )
        g._validate(None)
        return g

    @classmethod
    def from_similarity(
        cls,
        crs: str | int,
        scale: float,
        R_crs_from_local: Any,
        t_crs_m: Any,
        geoid_undulation_m: float | None = None,
        fit: FitSummary | None = None,
    ) -> Georef:
        """p_crs = scale * R_crs_from_local @ p_local + t_crs_m, in the metric CRS `crs`
        (projected: easting, northing, ellipsoidal height; or geocentric EPSG:4978)."""
        name, _ = metric_crs_3d(crs)
        R = np.asarray(R_crs_from_local, dtype=float)
        t = np.asarray(t_crs_m, dtype=float).reshape(3)
        g = cls(
            kind="similarity",
            crs=name,
            scale=float(scale),
            R_crs_from_local=_rows(R),
            t_crs_m=(float(t[0]), float(t[1]), float(t[2])),
            geoid_undulation_m=None if geoid_undulation_m is None else float(geoid_undulation_m),
            fit=fit,
        )
        g._validate(None)
        return g

    def _validate(self, path: str | Path | None) -> None:
        if self.kind == "origin":
            assert self.lat_deg is not None and self.lon_deg is not None
            assert self.h_ellipsoid_m is not None and self.heading_deg is not None
            check_lat_lon(self.lat_deg, self.lon_deg, "georef origin", path)
            check_height(self.h_ellipsoid_m, "georef origin h_ellipsoid_m", path)
            if not math.isfinite(self.heading_deg):
                raise GeorefError("georef: heading_deg must be finite", path)
            if self.amsl_m is not None:
                check_height(self.amsl_m, "georef origin amsl_m", path)
                if abs(self.h_ellipsoid_m - self.amsl_m) > 120.0:
                    raise GeorefError(
                        f"georef: h_ellipsoid_m - amsl_m = {self.h_ellipsoid_m - self.amsl_m:.1f} m "
                        "is not a geoid undulation (|N| < 110 m on Earth): ellipsoidal and AMSL "
                        "heights swapped or wrong?",
                        path,
                    )
        elif self.kind == "similarity":
            assert self.scale is not None and self.t_crs_m is not None
            metric_crs_3d(self.crs, path)
            _rotation(self.R_crs_from_local, path)
            if not (math.isfinite(self.scale) and self.scale > 0):
                raise GeorefError(f"georef: scale must be positive, got {self.scale!r}", path)
            if not all(math.isfinite(v) for v in self.t_crs_m):
                raise GeorefError("georef: t_crs_m must be 3 finite numbers", path)
            if self.geoid_undulation_m is not None and abs(self.geoid_undulation_m) > 120.0:
                raise GeorefError(
                    f"georef: geoid_undulation_m {self.geoid_undulation_m} is outside -120..120 m",
                    path,
                )
            # the local origin must map to somewhere (it need not be near the site)
            try:
                llh = self.wgs84_from_local(np.zeros(3))
            except GeorefError:
                llh = np.full(3, np.nan)
            if not np.all(np.isfinite(llh)):
                raise GeorefError(
                    f"georef: the local origin is outside the domain of {self.crs}", path
                )
        else:
            raise GeorefError(
                f"georef: kind must be one of {', '.join(KINDS)}, got {self.kind!r}", path
            )

    # ---- the pyproj machinery (cached per instance) ----------------------------------------

    @functools.cached_property
    def _pipes(self) -> tuple[Callable[..., Any], Callable[..., Any]]:
        """(crs_from_wgs84, wgs84_from_crs) functions on (x, y, z) arrays; wgs84 = (lon, lat, h)."""
        if self.kind == "origin":
            pipe = (
                "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
                "+step +proj=cart +ellps=WGS84 "
                f"+step +proj=topocentric +ellps=WGS84 +lat_0={self.lat_deg!r} "
                f"+lon_0={self.lon_deg!r} +h_0={self.h_ellipsoid_m!r}"
            )
            t = Transformer.from_pipeline(pipe)

            def fwd(x: Any, y: Any, z: Any) -> Any:
                return t.transform(x, y, z, errcheck=True)

            def inv(x: Any, y: Any, z: Any) -> Any:
                return t.transform(x, y, z, direction=TransformDirection.INVERSE, errcheck=True)

            return fwd, inv
        _, crs3 = metric_crs_3d(self.crs, self.path)
        to_wgs = Transformer.from_crs(crs3, CRS(_WGS84_3D), always_xy=True)
        from_wgs = Transformer.from_crs(CRS(_WGS84_3D), crs3, always_xy=True)
        if "ballpark" in to_wgs.description.lower():
            log.warning(
                "%s -> WGS84 uses a ballpark transformation (%s)", self.crs, to_wgs.description
            )

        def fwd2(x: Any, y: Any, z: Any) -> Any:
            return from_wgs.transform(x, y, z, errcheck=True)

        def inv2(x: Any, y: Any, z: Any) -> Any:
            return to_wgs.transform(x, y, z, errcheck=True)

        return fwd2, inv2

    @functools.cached_property
    def _affine(self) -> tuple[float, np.ndarray, np.ndarray]:
        """(scale, R_crs_from_local, t_crs_m); for the origin kind crs = ENU at the origin."""
        if self.kind == "origin":
            assert self.heading_deg is not None
            return 1.0, _R_enu_from_local(self.heading_deg), np.zeros(3)
        assert self.scale is not None
        return self.scale, np.array(self.R_crs_from_local, dtype=float), np.array(self.t_crs_m)

    def _crs_from_local(self, p: np.ndarray) -> np.ndarray:
        s, R, t = self._affine
        return s * p @ R.T + t

    def _local_from_crs(self, c: np.ndarray) -> np.ndarray:
        s, R, t = self._affine
        return (c - t) @ R / s

    # ---- conversions -----------------------------------------------------------------------

    def wgs84_from_local(self, p_local: Any) -> np.ndarray:
        """Points (n, 3) local m -> (n, 3) columns lat_deg, lon_deg, h_ellipsoid_m (WGS84).
        A (3,) input gives a (3,) output."""
        p, shape = _as_points(p_local, "p_local")
        c = self._crs_from_local(p)
        inv = self._pipes[1]
        try:
            lon, lat, h = inv(c[:, 0], c[:, 1], c[:, 2])
        except ProjError as exc:
            raise GeorefError(f"cannot convert local points to WGS84 ({exc})", self.path) from None
        return np.column_stack([lat, lon, h]).reshape(shape)

    def local_from_wgs84(self, llh: Any) -> np.ndarray:
        """Points (n, 3) lat_deg, lon_deg, h_ellipsoid_m -> (n, 3) local m (inverse of
        `wgs84_from_local`)."""
        q, shape = _as_points(llh, "llh")
        if np.any(np.abs(q[:, 0]) > 90.0) or np.any(np.abs(q[:, 1]) > 180.0):
            raise GeorefError("latitude outside -90..90 or longitude outside -180..180", self.path)
        fwd = self._pipes[0]
        try:
            x, y, z = fwd(q[:, 1], q[:, 0], q[:, 2])
        except ProjError as exc:
            raise GeorefError(f"cannot convert WGS84 points to local ({exc})", self.path) from None
        return self._local_from_crs(np.column_stack([x, y, z])).reshape(shape)

    def heading_deg_from_local_yaw(self, yaw_local_rad: Any, p_local: Any = None) -> np.ndarray:
        """Compass headings (n,) in [0, 360) deg, clockwise from true north, of horizontal
        directions given as yaw (n,) rad in the local frame (counter-clockwise from local +x).
        `p_local` (n, 3) or (3,): where the directions are taken (meridians converge, by
        ~0.01 deg per km east-west at mid latitudes); default the local origin. Accuracy
        ~1e-5 deg (pyproj Geod azimuth over a 1 m central difference)."""
        yaw = np.asarray(yaw_local_rad, dtype=float).reshape(-1)
        if p_local is None:
            p = np.zeros((yaw.size, 3))
        else:
            p = np.broadcast_to(np.asarray(p_local, dtype=float).reshape(-1, 3), (yaw.size, 3))
        s, _, _ = self._affine
        step = 1.0 / s  # 1 m on the ground
        d = np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)]) * (0.5 * step)
        a = self.wgs84_from_local(p - d)
        b = self.wgs84_from_local(p + d)
        # central difference: the azimuth at the midpoint p is the mean of the geodesic's
        # forward azimuth at a and at b (error O(step^2 / R^2) instead of O(step / R))
        az_a, az_ba, _ = _GEOD.inv(a[:, 1], a[:, 0], b[:, 1], b[:, 0])
        az_a = np.asarray(az_a, dtype=float)
        az_b = np.asarray(az_ba, dtype=float) + 180.0
        az = az_a + 0.5 * (np.mod(az_b - az_a + 180.0, 360.0) - 180.0)
        # the method is good to ~1e-5 deg (h / R anisotropy); round to 1e-6 deg so that a
        # due-north direction gives 0, not 359.99999998
        heading = np.mod(np.round(az, 6), 360.0)
        return np.where(heading >= 360.0, heading - 360.0, heading)

    def local_yaw_from_heading_deg(self, heading_deg: Any, p_local: Any = None) -> np.ndarray:
        """Inverse of `heading_deg_from_local_yaw`: local yaw (n,) rad in (-pi, pi]."""
        heading = np.asarray(heading_deg, dtype=float).reshape(-1)
        # heading changes one-to-one with yaw (minus sign, mirror-free): correct the guess once.
        guess = np.zeros_like(heading)
        for _ in range(3):
            err = np.radians(
                (heading - self.heading_deg_from_local_yaw(guess, p_local) + 180.0) % 360.0 - 180.0
            )
            guess = guess - err
        return np.angle(np.exp(1j * guess))

    # ---- heights ---------------------------------------------------------------------------

    @property
    def undulation_m(self) -> float | None:
        """The constant geoid undulation N = h_ellipsoid - H_amsl (m) given by the user, or None."""
        if self.kind == "origin":
            if self.amsl_m is None:
                return None
            assert self.h_ellipsoid_m is not None
            return self.h_ellipsoid_m - self.amsl_m
        return self.geoid_undulation_m

    @property
    def amsl_source(self) -> str | None:
        """Where AMSL heights come from: a geoid grid, the user's number, or None (unknown)."""
        model = heights.geoid_model()
        if model is not None:
            return f"geoid {model.name} ({model.vertical_crs}) via pyproj"
        n = self.undulation_m
        if n is None:
            return None
        what = "amsl_m of the origin" if self.kind == "origin" else "geoid_undulation_m"
        return f"no geoid grid: constant undulation N = {n:.3f} m from the georef's {what}"

    @functools.cached_property
    def _warn_once(self) -> bool:
        src = self.amsl_source
        if src is not None and src.startswith("no geoid grid"):
            _warn_process_once(f"AMSL heights: {src} (good to a few cm within a few km)")
        elif src is None:
            _warn_process_once(
                "AMSL heights unknown: no geoid grid and no AMSL height in the georef"
            )
        return True

    def amsl_from_wgs84(self, llh: Any) -> np.ndarray | None:
        """AMSL heights (n,) m of WGS84 points (n, 3), or None when no vertical datum is known."""
        q, shape = _as_points(llh, "llh")
        _ = self._warn_once
        model = heights.geoid_model()
        if model is not None:
            amsl = model.amsl_from_wgs84(q)
        else:
            n = self.undulation_m
            if n is None:
                return None
            amsl = q[:, 2] - n
        return amsl.reshape(shape[:-1])

    def amsl_from_local(self, p_local: Any) -> np.ndarray | None:
        """AMSL heights (n,) m of local points (n, 3), or None when no vertical datum is known
        (no geoid grid installed and no AMSL height given in the georef)."""
        return self.amsl_from_wgs84(self.wgs84_from_local(p_local))

    def alt_rel_from_local(self, p_local: Any, launch_local: Any) -> np.ndarray:
        """Heights (n,) m of local points (n, 3) above the launch point `launch_local` (3,),
        as MAVLink missions (MAV_FRAME_GLOBAL_RELATIVE_ALT) want them: the difference of AMSL
        heights when a geoid grid is installed, else of ellipsoidal heights (the same to a
        few cm over a few km). For an origin georef this is local z - launch z plus the
        Earth's curvature d^2 / 2R (0.8 mm at 100 m, 2 cm at 500 m from the origin)."""
        p, shape = _as_points(p_local, "p_local")
        launch = np.asarray(launch_local, dtype=float).reshape(1, 3)
        llh = self.wgs84_from_local(np.vstack([launch, p]))
        model = heights.geoid_model()
        if model is not None:
            z = model.amsl_from_wgs84(llh)
            if not np.all(np.isfinite(z)):
                z = llh[:, 2]
        else:
            z = llh[:, 2]
        return (z[1:] - z[0]).reshape(shape[:-1])

    def launch_local_from_latlon(
        self, lat_deg: float, lon_deg: float, z_local: float = 0.0
    ) -> np.ndarray:
        """The local point (3,) at (lat_deg, lon_deg) whose local z is `z_local` (by default
        the local ground z = 0): the launch point when only its latitude/longitude are known."""
        check_lat_lon(lat_deg, lon_deg, "launch point", None)
        origin_llh = self.wgs84_from_local(np.zeros(3))
        h = float(origin_llh[2]) + z_local
        for _ in range(6):  # local z is (nearly) affine in h: secant/Newton steps
            p0 = self.local_from_wgs84(np.array([lat_deg, lon_deg, h]))
            p1 = self.local_from_wgs84(np.array([lat_deg, lon_deg, h + 1.0]))
            dz = p1[2] - p0[2]
            if abs(dz) < 1e-6:
                raise GeorefError(
                    "local z does not change with height: degenerate georef", self.path
                )
            h += (z_local - p0[2]) / dz
            if abs(z_local - p0[2]) < 1e-7:
                break
        return self.local_from_wgs84(np.array([lat_deg, lon_deg, h]))

    # ---- files -----------------------------------------------------------------------------

    def describe(self) -> str:
        """One line for humans."""
        if self.kind == "origin":
            amsl = "" if self.amsl_m is None else f", AMSL {self.amsl_m:.2f} m"
            return (
                f"origin {self.lat_deg:.7f}, {self.lon_deg:.7f}, h {self.h_ellipsoid_m:.2f} m "
                f"(WGS84 ellipsoid){amsl}, local +x heading {self.heading_deg:.2f} deg"
            )
        llh = self.wgs84_from_local(np.zeros(3))
        return (
            f"similarity into {self.crs}, scale {self.scale:.7f}; local origin at "
            f"{llh[0]:.7f}, {llh[1]:.7f}, h {llh[2]:.2f} m"
        )

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"format": FORMAT, "version": VERSION, "kind": self.kind}
        if self.kind == "origin":
            out |= {
                "lat_deg": self.lat_deg,
                "lon_deg": self.lon_deg,
                "h_ellipsoid_m": self.h_ellipsoid_m,
                "heading_deg": self.heading_deg,
                "amsl_m": self.amsl_m,
            }
        else:
            out |= {
                "crs": self.crs,
                "scale": self.scale,
                "R_crs_from_local": [list(row) for row in self.R_crs_from_local or ()],
                "t_crs_m": list(self.t_crs_m or ()),
                "geoid_undulation_m": self.geoid_undulation_m,
            }
        if self.fit is not None:
            out["fit"] = self.fit.to_json()
        if self.comment is not None:
            out["comment"] = self.comment
        return out

    @classmethod
    def from_json(cls, data: Any, path: str | Path | None = None) -> Georef:
        """Strict parse of a georef JSON object (format "pnd-fly-georef", version 1)."""
        check_versioned(data, FORMAT, (VERSION,), path)
        kind = data.get("kind")
        if kind == "origin":
            require_keys(data, _COMMON + _ORIGIN_KEYS, _OPTIONAL, "georef (kind origin)", path)
        elif kind == "similarity":
            require_keys(
                data, _COMMON + _SIMILARITY_KEYS, _OPTIONAL, "georef (kind similarity)", path
            )
        else:
            raise GeorefError(f"georef: kind must be one of {', '.join(KINDS)}, got {kind!r}", path)
        fit = None if data.get("fit") is None else FitSummary.from_json(data["fit"], path)
        comment = data.get("comment")
        if comment is not None and not isinstance(comment, str):
            raise GeorefError("georef: comment must be a string", path)
        p = None if path is None else Path(path)
        if kind == "origin":
            g = cls(
                kind="origin",
                lat_deg=_number(data, "lat_deg", path),
                lon_deg=_number(data, "lon_deg", path),
                h_ellipsoid_m=_number(data, "h_ellipsoid_m", path),
                heading_deg=_number(data, "heading_deg", path),
                amsl_m=_optional_number(data, "amsl_m", path),
                fit=fit,
                comment=comment,
                path=p,
            )
        else:
            crs_name, _ = metric_crs_3d(data["crs"], path)
            R = _rotation(data["R_crs_from_local"], path)
            try:
                t = np.array(data["t_crs_m"], dtype=float)
            except (TypeError, ValueError):
                raise GeorefError("georef: t_crs_m must be 3 numbers", path) from None
            if t.shape != (3,):
                raise GeorefError("georef: t_crs_m must be 3 numbers", path)
            g = cls(
                kind="similarity",
                crs=crs_name,
                scale=_number(data, "scale", path),
                R_crs_from_local=_rows(R),
                t_crs_m=(float(t[0]), float(t[1]), float(t[2])),
                geoid_undulation_m=_optional_number(data, "geoid_undulation_m", path),
                fit=fit,
                comment=comment,
                path=p,
            )
        g._validate(path)
        return g

    @classmethod
    def load(cls, path: str | Path) -> Georef:
        """Read a georef file; errors are InputError/GeorefError naming the file."""
        return cls.from_json(read_versioned(path, FORMAT, (VERSION,)), path)

    def save(self, path: str | Path) -> Path:
        """Write the georef file atomically."""
        return write_json_atomic(path, self.to_json())


#: The example buildings' georef: Graz, plain ENU, ellipsoidal height 400 m, AMSL 353 m.
EXAMPLE = Georef.from_origin(47.0707, 15.4395, 400.0, heading_deg=90.0, amsl_m=353.0)
