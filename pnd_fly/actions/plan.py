"""Action `plan`: mesh file -> DIR/viewpoints.json, DIR/mesh.ply and the mission files.

Loads the mesh, calls the pure stages in data-flow order (planner -> launch point -> georef
annotation -> path builder -> mission) and saves their results through the mission folder's
layout (`pnd_fly.mission.folder`). Nothing below this layer calls a later stage, and the
viewpoints are annotated once, with the launch point the mission is flown from.
"""

from __future__ import annotations

from dataclasses import asdict, replace
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import trimesh

from pnd_fly import __version__
from pnd_fly.errors import InputError, PlanningError
from pnd_fly.georef import EXAMPLE, Georef
from pnd_fly.jsonfile import check_output_dir, dumps, write_bytes_atomic, write_text_atomic
from pnd_fly.mission.build import export
from pnd_fly.mission.build.assemble import build_mission, launch_point, mission_checker
from pnd_fly.mission.folder import MissionFolder
from pnd_fly.mission.missionfile import Mission
from pnd_fly.mission.planfile import plan_json, write_plan
from pnd_fly.mission.signature import sign
from pnd_fly.path.collision import LegChecker
from pnd_fly.path.launch import check_launch, choose_launch
from pnd_fly.path.params import PathParams
from pnd_fly.path.sorties import landing_time_s, photo_time_s, takeoff_time_s
from pnd_fly.planner import mesh as meshmod
from pnd_fly.planner.camera import Camera
from pnd_fly.planner.pipeline import (
    PlanParams,
    Progress,
    StageTimer,
    plan_size_check,
    plan_viewpoints,
)
from pnd_fly.planner.viewpoints import ViewpointSet


def check_path_inputs(
    mesh: trimesh.Trimesh,
    params: PlanParams,
    path_params: PathParams,
    georef: Georef,
    launch_local_m: np.ndarray | None,
    launch_latlon: tuple[float, float] | None,
) -> None:
    """What `build_mission` would refuse after the planning, checked before it: a given launch
    point inside the building or its margin, and a battery budget (endurance minus reserve)
    shorter than one takeoff, one photo and the landing (InputError)."""
    checker = LegChecker(mesh, params.margin_m, params.min_height_m, params.ground_z_m)
    if launch_latlon is not None or launch_local_m is not None:
        no_viewpoints = np.zeros((0, 3))
        launch = choose_launch(
            no_viewpoints, mesh, checker, path_params, georef, launch_local_m, launch_latlon
        )
        top = check_launch(launch, checker, path_params)
    else:  # the default launch point is found later; bound the climb by the takeoff height
        launch = np.array([0.0, 0.0, checker.ground_z_m])
        top = launch + np.array([0.0, 0.0, path_params.takeoff_height_m])
    fixed = (
        takeoff_time_s(launch, top, path_params)
        + photo_time_s(path_params)
        + landing_time_s(top, launch, path_params)
    )
    if path_params.budget_s < fixed:
        raise InputError(
            f"a sortie may last {path_params.budget_s:.0f} s (endurance "
            f"{path_params.endurance_s / 60:g} min minus the {path_params.reserve_fraction:g} "
            f"reserve): less than one takeoff, one photo and the landing ({fixed:.0f} s)"
        )


def plan_to_dir(
    mesh_path: str | Path,
    out_dir: str | Path,
    camera: Camera,
    params: PlanParams | None = None,
    *,
    method: str = "hoppe2012",
    georef: Georef | None = None,
    path_params: PathParams | None = None,
    launch_local_m: np.ndarray | None = None,
    launch_latlon: tuple[float, float] | None = None,
    build_path: bool = True,
    progress: Progress | None = None,
    up: str = "auto",
) -> tuple[ViewpointSet, Mission | None]:
    """Plan `mesh_path` (its up axis `up`: see `mesh.load_mesh`) and write DIR/viewpoints.json,
    DIR/mesh.ply (z up, the local frame) and (with `build_path`) the mission files. Without a
    georef the example georef is used (and recorded)."""
    params = params or PlanParams()
    out_dir = Path(out_dir)
    timer = StageTimer()
    check_output_dir(out_dir)
    with timer.stage("load"):
        check = plan_size_check(params) if method == "hoppe2012" else None
        mesh, report = meshmod.load_mesh(mesh_path, params.scale, size_check=check, up=up)
    if build_path:  # the cheap refusals first, before minutes of planning
        check_path_inputs(
            mesh, params, path_params or PathParams(), georef or EXAMPLE, launch_local_m,
            launch_latlon,
        )  # fmt: skip
    vps, summary = plan_viewpoints(mesh, camera, params, method, progress, timer)
    if not vps:
        raise PlanningError("the planner selected no viewpoint", mesh_path)
    summary["mesh_report"] = asdict(report)
    folder = MissionFolder(out_dir)
    mesh_file = write_bytes_atomic(folder.mesh, mesh.export(file_type="ply"))
    georef = georef or EXAMPLE
    p = asdict(params)
    p["mesh"] = str(mesh_path)
    p["camera"] = camera.name
    vset = ViewpointSet(
        camera=camera,
        parameters=p,
        summary=summary,
        mesh_file=mesh_file,
        viewpoints=tuple(vps),
        method=method,
        created_utc=datetime.now(UTC).isoformat(timespec="seconds"),
        pnd_fly_version=__version__,
    )
    path_params = path_params or PathParams()
    mission = None
    if build_path:
        with timer.stage("path"):
            vset = replace(vset, georef=georef)  # the georef the launch lat/lon refers to
            checker = mission_checker(vset, mesh)
            launch = launch_point(vset, mesh, path_params, launch_local_m, launch_latlon, checker)
            vset = vset.with_georef(georef, (float(launch[0]), float(launch[1]), float(launch[2])))
            mission = build_mission(vset, mesh, path_params, launch, checker=checker)
            mission = save_mission(folder, mission, vset, path_params)
    else:
        provisional = (
            launch_local_m
            if launch_local_m is not None
            else np.array([0.0, 0.0, float(mesh.vertices[:, 2].min())])
        )
        vset = vset.with_georef(georef, tuple(np.resize(np.asarray(provisional, float), 3)))
    summary["stage_seconds"] = timer.seconds
    summary["total_seconds"] = round(sum(timer.seconds.values()), 3)
    vset = replace(vset, summary=summary)
    vset.save(folder.viewpoints)
    return vset, mission


def save_mission(
    folder: MissionFolder, mission: Mission, viewpoints: ViewpointSet, params: PathParams
) -> Mission:
    """Write `mission` into `folder` (each file atomically): sortie_NN.plan (stale ones of an
    earlier plan with more sorties removed), the exports and mission.json last, with its
    `integrity` block (`mission.signature`: digests of what was checked). Returns the mission
    with its `path` and `integrity` set."""
    mission = replace(mission, path=folder.mission)
    names = {s.plan_file for s in mission.sorties}
    for stale in folder.plans():
        if stale.name not in names:
            stale.unlink()
    amsl = mission.launch_alt_amsl_m
    for s in mission.sorties:
        plan = plan_json(
            s.items, mission.launch_lat_deg, mission.launch_lon_deg, amsl, params.cruise_speed_m_s
        )
        write_plan(folder.root / s.plan_file, plan)
    write_text_atomic(
        folder.viewpoints_geojson, dumps(export.viewpoints_geojson(mission, viewpoints))
    )
    write_text_atomic(folder.path_geojson, dumps(export.path_geojson(mission)))
    write_text_atomic(folder.mission_kml, export.mission_kml(mission))
    write_text_atomic(folder.path_csv, export.path_csv(mission))
    mesh_file = viewpoints.mesh_file if viewpoints.mesh_file.exists() else None
    mission = replace(mission, integrity=sign(mission, mesh_file))  # what was checked
    mission.save(folder.mission)
    return mission


def build_mission_dir(
    viewpoints: ViewpointSet,
    mesh: trimesh.Trimesh,
    out_dir: str | Path,
    params: PathParams,
    launch_local_m: np.ndarray | None = None,
    launch_latlon: tuple[float, float] | None = None,
) -> Mission:
    """Build the mission of (already annotated) `viewpoints` and save it into `out_dir`."""
    mission = build_mission(viewpoints, mesh, params, launch_local_m, launch_latlon)
    return save_mission(MissionFolder(Path(out_dir)), mission, viewpoints, params)
