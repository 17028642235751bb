"""The viewpoints file (DIR/viewpoints.json): the planner's output and the input of every later
stage. Format "pnd-fly-viewpoints", version 1; documented in docs/formats/viewpoints.md.

Positions are in the `local` frame of the mesh (metres, z up). `R_world_from_cam` maps camera
axes (OpenCV: x right, y down, z forward) to the local frame; its columns are those axes.
`yaw_deg` is the heading of the optical axis projected on the local xy plane, counter-clockwise
from local +x; `gimbal_pitch_deg` is 0 for a horizontal view and -90 for nadir. With a georef
each viewpoint also carries lat_deg, lon_deg (WGS84), alt_rel_m (above the launch point),
alt_amsl_m (None if no vertical datum is known) and heading_deg (compass, clockwise from north).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from pnd_fly.errors import InputError
from pnd_fly.georef import Georef
from pnd_fly.jsonfile import read_versioned, require_keys, write_json_atomic
from pnd_fly.planner.camera import Camera
from pnd_fly.planner.orientation import yaw_pitch_from_R

FORMAT = "pnd-fly-viewpoints"
VERSION = 1
_TOP_REQUIRED = (
    "format",
    "version",
    "created_utc",
    "pnd_fly_version",
    "frame",
    "mesh_file",
    "parameters",
    "camera",
    "summary",
    "viewpoints",
)
_TOP_OPTIONAL = ("georef", "launch_local_m", "method")
_VP_REQUIRED = (
    "id",
    "position_local_m",
    "R_world_from_cam",
    "yaw_deg",
    "gimbal_pitch_deg",
    "triangle",
)
_VP_GEO = ("lat_deg", "lon_deg", "alt_rel_m", "alt_amsl_m", "heading_deg")
_VP_OPTIONAL = ("support", "distance_m", *_VP_GEO)


@dataclass(frozen=True)
class Viewpoint:
    """One planned photo: where the camera is and how it looks."""

    id: int
    position_local_m: tuple[float, float, float]
    R_world_from_cam: tuple[tuple[float, float, float], ...]
    yaw_deg: float
    gimbal_pitch_deg: float
    triangle: int
    support: int | None = None
    distance_m: float | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_rel_m: float | None = None
    alt_amsl_m: float | None = None
    heading_deg: float | None = None

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "id": self.id,
            "position_local_m": [round(v, 4) for v in self.position_local_m],
            "R_world_from_cam": [[round(v, 7) for v in row] for row in self.R_world_from_cam],
            "yaw_deg": round(self.yaw_deg, 4),
            "gimbal_pitch_deg": round(self.gimbal_pitch_deg, 4),
            "triangle": self.triangle,
        }
        for key in ("support", "distance_m", *_VP_GEO):
            value = getattr(self, key)
            if value is not None or (key == "alt_amsl_m" and self.lat_deg is not None):
                out[key] = value
        return out

    @classmethod
    def from_json(cls, data: Any, path: Path | None, index: int) -> Viewpoint:
        what = f"viewpoint #{index}"
        if not isinstance(data, dict):
            raise InputError(f"{what} must be an object", path)
        require_keys(data, _VP_REQUIRED, _VP_OPTIONAL, what, path)
        try:
            pos = np.asarray(data["position_local_m"], dtype=float)
            rot = np.asarray(data["R_world_from_cam"], dtype=float)
            kwargs = {k: data.get(k) for k in ("support", "distance_m", *_VP_GEO)}
            for k, v in kwargs.items():
                if v is not None and not isinstance(v, int | float):
                    raise ValueError(k)
            vp = cls(
                id=int(data["id"]),
                position_local_m=(float(pos[0]), float(pos[1]), float(pos[2])),
                R_world_from_cam=tuple(tuple(float(v) for v in row) for row in rot),  # type: ignore[misc]
                yaw_deg=float(data["yaw_deg"]),
                gimbal_pitch_deg=float(data["gimbal_pitch_deg"]),
                triangle=int(data["triangle"]),
                **kwargs,
            )
        except (TypeError, ValueError, IndexError) as exc:
            raise InputError(f"{what}: invalid value ({exc})", path) from None
        if pos.shape != (3,) or rot.shape != (3, 3) or not np.all(np.isfinite(pos)):
            raise InputError(f"{what}: position must be 3 finite numbers and R 3x3", path)
        if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-4):
            raise InputError(f"{what}: R_world_from_cam is not a rotation", path)
        return vp


def viewpoints_from_poses(pos: np.ndarray, R: np.ndarray, first_id: int) -> list[Viewpoint]:
    """Views of no triangle (-1: an orbit's) at positions (n, 3) with R_world_from_cam
    (n, 3, 3) as viewpoints, ids from `first_id`."""
    yaw, pitch = yaw_pitch_from_R(R)
    return [
        Viewpoint(
            first_id + i,
            (float(pos[i, 0]), float(pos[i, 1]), float(pos[i, 2])),
            tuple(map(tuple, R[i])),
            float(np.degrees(yaw[i])),
            float(np.degrees(pitch[i])),
            -1,
        )
        for i in range(len(pos))
    ]


@dataclass(frozen=True)
class ViewpointSet:
    """The content of a viewpoints file."""

    camera: Camera
    parameters: dict[str, Any]
    summary: dict[str, Any]
    mesh_file: Path
    viewpoints: tuple[Viewpoint, ...]
    georef: Georef | None = None
    launch_local_m: tuple[float, float, float] | None = None
    method: str = "hoppe2012"
    created_utc: str = ""
    pnd_fly_version: str = ""
    path: Path | None = field(default=None, compare=False)

    def positions_local_m(self) -> np.ndarray:
        """(n, 3) camera centres in the local frame (m)."""
        return np.array([v.position_local_m for v in self.viewpoints], dtype=float).reshape(-1, 3)

    def R_world_from_cam(self) -> np.ndarray:
        """(n, 3, 3) camera-to-local rotations (columns: x right, y down, z forward)."""
        return np.array([v.R_world_from_cam for v in self.viewpoints], dtype=float).reshape(
            -1, 3, 3
        )

    def by_id(self) -> dict[int, Viewpoint]:
        return {v.id: v for v in self.viewpoints}

    def with_georef(
        self, georef: Georef, launch_local_m: tuple[float, float, float]
    ) -> ViewpointSet:
        """A copy with lat/lon/heights/heading filled in from `georef` (relative to the launch)."""
        pos = self.positions_local_m()
        launch = np.asarray(launch_local_m, dtype=float)
        llh = georef.wgs84_from_local(pos)
        alt_rel = georef.alt_rel_from_local(pos, launch)
        amsl = georef.amsl_from_local(pos)
        yaw = np.radians([v.yaw_deg for v in self.viewpoints])
        heading = georef.heading_deg_from_local_yaw(yaw, pos)
        vps = tuple(
            replace(
                v,
                lat_deg=float(llh[i, 0]),
                lon_deg=float(llh[i, 1]),
                alt_rel_m=round(float(alt_rel[i]), 4),
                alt_amsl_m=None if amsl is None else round(float(amsl[i]), 4),
                heading_deg=round(float(heading[i]), 4) % 360.0,
            )
            for i, v in enumerate(self.viewpoints)
        )
        return replace(
            self,
            viewpoints=vps,
            georef=georef,
            launch_local_m=(float(launch[0]), float(launch[1]), float(launch[2])),
        )

    def to_json(self, directory: Path) -> dict[str, Any]:
        try:
            mesh_file = str(self.mesh_file.resolve().relative_to(directory.resolve()))
        except ValueError:
            mesh_file = str(self.mesh_file.resolve())
        out: dict[str, Any] = {
            "format": FORMAT,
            "version": VERSION,
            "created_utc": self.created_utc,
            "pnd_fly_version": self.pnd_fly_version,
            "method": self.method,
            "frame": "local",
            "mesh_file": mesh_file,
            "parameters": self.parameters,
            "camera": self.camera.to_json(),
            "summary": self.summary,
            "georef": None if self.georef is None else self.georef.to_json(),
            "launch_local_m": None if self.launch_local_m is None else list(self.launch_local_m),
            "viewpoints": [v.to_json() for v in self.viewpoints],
        }
        return out

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        return write_json_atomic(path, self.to_json(path.parent))

    @classmethod
    def load(cls, path: str | Path) -> ViewpointSet:
        path = Path(path)
        data = read_versioned(path, FORMAT, (VERSION,))
        require_keys(data, _TOP_REQUIRED, _TOP_OPTIONAL, "viewpoints file", path)
        if data["frame"] != "local":
            raise InputError(f"frame must be 'local', got {data['frame']!r}", path)
        if not isinstance(data["viewpoints"], list):
            raise InputError("viewpoints must be a list", path)
        georef = None
        if data.get("georef") is not None:
            georef = Georef.from_json(data["georef"], path)
        launch = data.get("launch_local_m")
        vps = tuple(Viewpoint.from_json(v, path, i) for i, v in enumerate(data["viewpoints"]))
        ids = [v.id for v in vps]
        if len(set(ids)) != len(ids):
            raise InputError("viewpoint ids are not unique", path)
        return cls(
            camera=Camera.from_json(data["camera"], path),
            parameters=dict(data["parameters"]),
            summary=dict(data["summary"]),
            mesh_file=(path.parent / data["mesh_file"]),
            viewpoints=vps,
            georef=georef,
            launch_local_m=None if launch is None else tuple(float(v) for v in launch),  # type: ignore[arg-type]
            method=str(data.get("method", "hoppe2012")),
            created_utc=str(data["created_utc"]),
            pnd_fly_version=str(data["pnd_fly_version"]),
            path=path,
        )
