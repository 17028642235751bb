"""Planner benchmark: wall and CPU time per stage, the ray casts alone, peak RSS, per scene.

Scenes (LX3, s = 8 mm, r = 50, 3 m margin, default settings unless `--r` or
`--candidate-spacing` is given):
- house: the example house; eaves: the quality suite's 12 x 14.6 m house (bench/buildings.py,
  ~38k triangles: the class of the issue's unseen house); house38k: the example house scaled
  x1.82 (40.6k triangles); tower: the example tower;
- bigben: `request/meshes/BigBen.stl` of the public repository ethz-asl/StructuralInspectionPlanner
  ("distributed for research use", so not shipped here: pass its path with `--bigben`);
- grid1 / grid4 / grid16: the house repeated on a 40 m grid (one job: closer than 2x the viewing
  distance), for the growth with surface;
- campus20: 20 houses 90 m apart, planned as 20 independent jobs on a process pool;
- toofine: a 1.3M-face sphere (finer than the subdivision): the time to refuse it.

Each scene runs in its own process (so that peak RSS is its own) and prints wall and CPU
seconds (all threads) per stage and a fingerprint of the selected viewpoints (their triangles,
positions and orientations), so that a speed change can show it plans the same. Where the
visible pairs are estimated (the bound does not fit the memory, e.g. with PND_FLY_MEMORY_GB=4),
"decision_s" / "decision_cpu_s" are the seconds from before the mesh is read to the memory fit
decision (the candidates kept, coarsened or refused). The ray casts
alone are the
same number of rays as the segments the plan tests for occlusion (`segments_tested`: random
candidate-triangle segments of the same scene; the plan itself casts only `rays_cast` of them,
the others' triangles having free viewing cones), cast on the same threads; "plan / rays" is
the ratio of the plan's wall time to that. Prints
one line per scene and asserts nothing.

    .venv/bin/python bench/bench_planner.py [--scenes house,house38k,...] [--bigben PATH]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import resource
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import trimesh

from pnd_fly import examples
from pnd_fly.errors import PlanningError
from pnd_fly.planner import budget, visibility
from pnd_fly.planner import mesh as meshmod
from pnd_fly.planner.camera import load_camera
from pnd_fly.planner.pipeline import PlanParams, StageTimer, plan_viewpoints
from pnd_fly.planner.raycast import RayCaster

SCENES = "house,eaves,house38k,tower,bigben,grid1,grid4,grid16,campus20,toofine"


def grid_of_houses(copies: int, spacing_m: float) -> trimesh.Trimesh:
    house = examples.house()
    side = int(np.ceil(np.sqrt(copies)))
    parts = []
    for k in range(copies):
        m = house.copy()
        m.apply_translation((spacing_m * (k % side), spacing_m * (k // side), 0))
        parts.append(m)
    return trimesh.util.concatenate(parts)


def scene_mesh(name: str, bigben: str | None) -> trimesh.Trimesh:
    if name == "house":
        return examples.house()
    if name == "eaves":
        sys.path.insert(0, str(Path(__file__).parent))
        from buildings import BUILDINGS

        return BUILDINGS["eaves"]()
    if name == "house38k":
        return examples.house().apply_scale(1.82)
    if name == "tower":
        return examples.tower()
    if name == "bigben":
        if not bigben:
            raise SystemExit("bigben: pass --bigben PATH/BigBen.stl")
        m, _ = meshmod.load_mesh(bigben)
        return m
    if name.startswith("grid"):
        return grid_of_houses(int(name[4:]), 40.0)
    if name == "campus20":
        return grid_of_houses(20, 90.0)
    if name == "toofine":
        sphere = trimesh.creation.icosphere(subdivisions=8, radius=10.0)
        return sphere.apply_translation((0, 0, 12.0))
    raise SystemExit(f"unknown scene {name}")


def rays_alone(mesh: trimesh.Trimesh, n_rays: int, r: float) -> tuple[float, float]:
    """Wall and CPU seconds to cast `n_rays` random candidate-like segments (18-30 m, to
    surface points) on the visibility threads, in chunks of 1M."""
    sub, _ = meshmod.subdivide(mesh, r * 0.008)
    caster = RayCaster(mesh)
    rng = np.random.default_rng(0)
    centres, normals = sub.triangles_center, sub.face_normals
    batches = []
    for start in range(0, n_rays, 1_000_000):
        k = min(1_000_000, n_rays - start)
        ti = rng.integers(0, len(centres), k)
        tilt = normals[ti] + rng.normal(0, 0.4, (k, 3))
        tilt /= np.linalg.norm(tilt, axis=1, keepdims=True)
        targets = centres[ti] + rng.uniform(18, 30, (k, 1)) * tilt
        batches.append((ti, targets))
    t0, c0 = time.perf_counter(), time.process_time()
    with ThreadPoolExecutor(visibility.default_workers()) as pool:
        list(
            pool.map(
                lambda b: visibility.segment_clear(caster, centres[b[0]], normals[b[0]], b[1]),
                batches,
            )
        )
    return time.perf_counter() - t0, time.process_time() - c0


def fingerprint(vps: list) -> str:
    """Hash of the selected viewpoints (triangle, position, orientation; 1 um / 1e-9 rounding)."""
    rows = [(v.triangle, np.round(v.position_local_m, 6).tolist()) for v in vps]
    rows += [np.round(np.asarray(v.R_world_from_cam), 9).tolist() for v in vps]
    return hashlib.sha256(json.dumps(rows).encode()).hexdigest()[:12]


def _record_decision(out: dict, t_load: float, c_load: float) -> None:
    """Record in `out` the wall and CPU seconds from before the mesh was read to the memory
    fit decision (`budget.fit_candidates` returning or refusing): "decision_s", "decision_cpu_s"."""
    fit = budget.fit_candidates

    def timed(*args, **kwargs):  # type: ignore[no-untyped-def]
        try:
            return fit(*args, **kwargs)
        finally:
            out["decision_s"] = round(time.perf_counter() - t_load, 2)
            out["decision_cpu_s"] = round(time.process_time() - c_load, 2)

    budget.fit_candidates = timed  # type: ignore[assignment]


def run_one(name: str, bigben: str | None, r: float, spacing: float) -> dict:
    cam = load_camera("lx3")
    out: dict = {"scene": name}
    _record_decision(out, time.perf_counter(), time.process_time())
    mesh, _ = meshmod.validate_mesh(scene_mesh(name, bigben))
    timer = StageTimer()
    t0, c0 = time.perf_counter(), time.process_time()
    out["faces"] = len(mesh.faces)
    try:
        vps, s = plan_viewpoints(mesh, cam, PlanParams(r=r, candidate_spacing=spacing), timer=timer)
    except PlanningError as exc:
        out.update(refused=str(exc), wall_s=round(time.perf_counter() - t0, 2))
        out["cpu_s"] = round(time.process_time() - c0, 2)
        out["peak_rss_mib"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
        return out
    out.update(
        wall_s=round(time.perf_counter() - t0, 2),
        cpu_s=round(time.process_time() - c0, 2),
        peak_rss_mib=round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
        stages=timer.seconds,
        stages_cpu=timer.cpu_seconds,
        fingerprint=fingerprint(vps),
    )
    for key in (
        "triangles",
        "candidates_kept",
        "visibility_pairs",
        "visibility_pairs_estimated",
        "segments_tested",
        "rays_cast",
        "selected",
        "reconstructed_pct",
        "image_blocks",
        "independent_jobs",
    ):
        out[key] = s.get(key)
    if name != "campus20":
        wall, cpu = rays_alone(mesh, int(s["segments_tested"]), r)
        out.update(rays_alone_s=round(wall, 2), rays_alone_cpu_s=round(cpu, 2))
        out["plan_over_rays"] = round(out["wall_s"] / max(wall, 1e-9), 2)
        out["plan_over_rays_cpu"] = round(out["cpu_s"] / max(cpu, 1e-9), 2)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", default=SCENES)
    ap.add_argument("--bigben", default=None, help="path of BigBen.stl")
    ap.add_argument("--r", type=float, default=50.0)
    ap.add_argument("--candidate-spacing", type=float, default=PlanParams().candidate_spacing)
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(run_one(args.one, args.bigben, args.r, args.candidate_spacing)))
        return
    print(
        f"LX3, gsd 0.008 m, r {args.r}, l = {args.r * 0.008:.2f} m, "
        f"candidate spacing {args.candidate_spacing} d"
    )
    for name in args.scenes.split(","):
        if name == "bigben" and not args.bigben:
            print("bigben: skipped (pass --bigben PATH)")
            continue
        cmd = [sys.executable, __file__, "--one", name, "--r", str(args.r)]
        cmd += ["--candidate-spacing", str(args.candidate_spacing)]
        if args.bigben:
            cmd += ["--bigben", args.bigben]
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if res.returncode != 0:
            print(f"{name}: failed: {res.stderr.strip().splitlines()[-1:]}")
            continue
        print(res.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    main()
