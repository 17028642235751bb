"""Plan quality suite: the planner against a pilot's orbit, measured by synthetic SfM.

For every building of bench/buildings.py (LX3, 8 mm GSD, 3 m margin, 2 m minimum height; the
paper's settings, as missions/): the plan (`hoppe2012`), the orbit with the plan's image count,
the 89-image orbit (3 rings + 3 x 3 nadir), and, when the same-count orbit falls short of the
plan's completeness @0.25 m, orbits with more images until one reaches it (the count an orbit
needs). Each network goes through `run_sfm_check` (renders with a textured ground plane,
COLMAP SIFT + incremental mapping) and the completeness of the observable surface.

    nice -n 10 .venv/bin/python bench/bench_quality.py [--buildings house,eaves] [--downscale 6]
        [--variants no-skeleton,spacing-0.25]   # plan variants (VARIANTS) measured next to the plan

Results per building go to WORK/<building>.json (a rerun skips finished networks); the tables
are written to bench/bench_quality.md from every result in WORK.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from buildings import BUILDINGS

from pnd_fly.jsonfile import write_bytes_atomic, write_json_atomic
from pnd_fly.planner.camera import load_camera
from pnd_fly.planner.evaluation.completeness import surface_samples
from pnd_fly.planner.evaluation.sfm import run_sfm_check
from pnd_fly.planner.mesh import load_mesh
from pnd_fly.planner.orbit import plan_orbit
from pnd_fly.planner.pipeline import PlanParams, plan_viewpoints

ORBIT_REFERENCE = 89

VARIANTS: dict[str, dict[str, Any]] = {
    # plan variants measured next to the default plan (`--variants`): PlanParams fields
    # the paper's selection conditions alone (no seeded selection, no matchable-views rule)
    "paper": {"min_views": 0, "skeleton_overlap": None},
    "no-skeleton": {"skeleton_overlap": None},  # no seeded selection (the default before)
    "target-0.99": {"target": 0.99},
    "target-0.995": {"target": 0.995},
    "target-1": {"target": 1.0},
    # the paper's selection with a higher target: the 89-image orbit's completeness in fewer
    "no-skeleton-target-0.995": {"skeleton_overlap": None, "target": 0.995},
    "no-skeleton-target-1": {"skeleton_overlap": None, "target": 1.0},
    "no-skeleton-target-1-views-62": {"skeleton_overlap": None, "target": 1.0, "views": 62},
    "no-skeleton-match-angle-30-views-62": {
        "skeleton_overlap": None,
        "match_angle_deg": 30.0,
        "views": 62,
    },
    "views-62": {"views": 62},  # at most 0.7x the 89-image orbit's count
    "target-1-views-62": {"target": 1.0, "views": 62},  # 0.7x the 89-image orbit, filled
    "skeleton-0.5-target-1-views-62": {"skeleton_overlap": 0.5, "target": 1.0, "views": 62},
    "oblique-target-1-views-62": {"oblique_deg": (20.0, 40.0, 60.0), "target": 1.0, "views": 62},
    # track fill (planner.tracks): the selection's first 62 - N views, then up to N orbit views
    "fill-6": {"fill_views": 6},  # no cap: the default plan and up to 6 fill views
    "fill-4-views-62": {"fill_views": 4, "views": 62},
    "fill-6-views-62": {"fill_views": 6, "views": 62},
    "fill-11-views-62": {"fill_views": 11, "views": 62},
    "fill-16-views-62": {"fill_views": 16, "views": 62},
    "fill-20-views-62": {"fill_views": 20, "views": 62},
    "oblique-fill-11-views-62": {"oblique_deg": (20.0, 40.0, 60.0), "fill_views": 11, "views": 62},
    # roof rim (orbit.rim_layout): a tall building's roof from just outside its edge
    "rim": {"roof_rim": True},
    "rim-target-1-views-62": {"roof_rim": True, "target": 1.0, "views": 62},
    "seeded-paper": {"skeleton_overlap": 0.1, "min_views": 0},
    "seeded-paper-target-0.99": {"skeleton_overlap": 0.1, "min_views": 0, "target": 0.99},
    "paper-max-angle-60": {"max_angle_deg": 60.0, "min_views": 0, "skeleton_overlap": None},
    "spacing-0.25": {"candidate_spacing": 0.25},
    "no-join": {"join_parts": False},  # the plan's views alone, before the joined network
    "quality-options": {
        "match_angle_deg": 30.0,
        "oblique_deg": (15.0, 30.0),
        "max_pitch_deg": 0.0,
        "count_all": True,
        "min_gain": 0.002,
    },
    "no-far-ground": {"far_ground_m": None},  # the default before near ground (README)
}
# every variant as measured before near ground was the default (on low buildings)
VARIANTS |= {
    f"{k}-no-far-ground": {**v, "far_ground_m": None}
    for k, v in list(VARIANTS.items())
    if k != "no-far-ground"
}


def _sfm(name: str, pos, R, camera, mesh, samples, work: Path, args) -> dict[str, Any]:
    t0 = time.perf_counter()
    res = run_sfm_check(
        pos,
        R,
        camera,
        mesh,
        work / "sfm",
        downscale=args.downscale,
        max_features=args.features,
        first_octave=args.octave,
        samples=samples,
        keep_files=False,
    )
    rec = res.to_json()
    rec["sfm_seconds"] = round(time.perf_counter() - t0, 1)
    c = rec["completeness"]
    print(
        f"  {name}: {res.registered}/{res.images} registered, {res.models} models, "
        f"completeness@0.25 {c.get('at_0.25_m_pct')} %, <5cm {res.points_within_5cm_pct:.1f} % "
        f"(building {res.building_points_within_5cm_pct:.1f} %), "
        f"{rec['sfm_seconds']} s",
        flush=True,
    )
    return rec


def run_building(building: str, args, camera, work: Path) -> dict[str, Any]:
    out_file = work / f"{building}.json"
    done: dict[str, Any] = json.loads(out_file.read_text()) if out_file.exists() else {}
    done.setdefault("building", building)
    done.setdefault("networks", {})
    bdir = work / building
    bdir.mkdir(parents=True, exist_ok=True)
    mesh_path = bdir / "mesh.ply"
    write_bytes_atomic(mesh_path, BUILDINGS[building]().export(file_type="ply"))
    mesh, _ = load_mesh(mesh_path)
    params = PlanParams()
    samples = surface_samples(mesh, params.margin_m, params.min_height_m)
    done["faces"] = len(mesh.faces)
    done["extent_m"] = [round(float(x), 1) for x in mesh.extents]
    done["observable_pct"] = round(100.0 * float(samples.observable.mean()), 1)
    print(f"{building}: {len(mesh.faces)} faces, extent {done['extent_m']} m", flush=True)

    def save() -> None:
        write_json_atomic(out_file, done)

    nets = done["networks"]
    for key, variant in [("plan", {})] + [(f"plan:{v}", VARIANTS[v]) for v in args.variants]:
        if key in nets and not args.replan:
            continue
        t0 = time.perf_counter()
        vps, summary = plan_viewpoints(mesh, camera, replace(params, **variant))
        seconds = time.perf_counter() - t0
        pos = np.array([v.position_local_m for v in vps])
        R = np.array([v.R_world_from_cam for v in vps])
        rec = _sfm(key, pos, R, camera, mesh, samples, bdir, args)
        rec["plan_seconds"] = round(seconds, 1)
        rec["plan_summary"] = {
            k: summary.get(k)
            for k in ("selected", "reconstructed_pct", "reconstructed_all_pct", "image_blocks")
        }
        nets[key] = rec
        save()
    n_plan = nets["plan"]["images"]
    goal = nets["plan"]["completeness"].get("at_0.25_m_pct") or 0.0

    def orbit(views: int) -> dict[str, Any]:
        key = f"orbit-{views}"
        if key not in nets:
            pos, R = plan_orbit(
                mesh, camera, params.gsd_m, params.margin_m, params.min_height_m, views=views
            )
            nets[key] = _sfm(key, pos, R, camera, mesh, samples, bdir, args)
            save()
        return nets[key]

    wanted = set(args.networks.split(","))
    if "same" in wanted:
        orbit(n_plan)
    if "reference" in wanted:
        orbit(ORBIT_REFERENCE)

    def c25(rec: dict[str, Any]) -> float:
        return rec["completeness"].get("at_0.25_m_pct") or 0.0

    same, ref = nets.get(f"orbit-{n_plan}"), nets.get(f"orbit-{ORBIT_REFERENCE}")
    if "bracket" in wanted and same and ref and c25(same) < goal:
        # one more orbit between the two measured counts (or beyond the reference), so the
        # count an orbit needs to reach the plan's completeness is bracketed
        views = round(1.5 * n_plan) if c25(ref) >= goal else round(2.0 * max(n_plan, 45))
        if views not in (n_plan, ORBIT_REFERENCE):
            orbit(views)
    return done


def _row(label: str, r: dict[str, Any]) -> str:
    c = r["completeness"]
    cls = c.get("by_class", {})

    def f(v: Any) -> str:
        return "-" if v is None else f"{v:.1f}" if isinstance(v, float) else str(v)

    def part(name: str) -> str:
        return f((cls.get(name) or {}).get("at_0.25_m_pct"))

    err = r.get("camera_error_mean_m")
    return (
        f"| {label} | {r['images']} | {r['registered']}/{r['images']} "
        f"| {r.get('cameras_within_50cm', '-')} | {r['models']} "
        f"| {f(c.get('at_0.10_m_pct'))} | {f(c.get('at_0.25_m_pct'))} "
        f"| {part('wall')} | {part('roof')} | {part('underside')} "
        f"| {f(r['points_within_5cm_pct'])} | {f(r.get('building_points_within_5cm_pct'))} "
        f"| {f(r['points_within_50cm_pct'])} "
        f"| {'-' if err is None else f'{100 * err:.1f}'} | {r['points']} |"
    )


def _reach(plan: dict[str, Any], nets: dict[str, Any], orbits: list[str]) -> str:
    """The smallest measured orbit count reaching the plan's completeness @0.25 m."""
    goal = plan["completeness"].get("at_0.25_m_pct") or 0.0
    if not plan.get("cameras_within_50cm"):
        return "no goal: the plan's model placed no camera right (see the other runs)"
    got = {
        int(k.split("-")[1]): nets[k]["completeness"].get("at_0.25_m_pct") or 0.0 for k in orbits
    }
    reach = sorted(n for n, c in got.items() if c >= goal)
    if not got:
        return "no orbit measured yet"
    if not reach:
        return f"none of the measured orbits (up to {max(got)} images)"
    below = [n for n in got if n < reach[0]]
    return f"{reach[0]} images" + (f" ({max(below)} do not)" if below else "")


def write_markdown(work: Path, path: Path, args) -> None:
    lines = [
        "# Plan quality suite (bench/bench_quality.py)",
        "",
        f"LX3 (3648 x 2736 px) rendered at 1/{args.downscale} "
        f"({3648 // args.downscale} x {2736 // args.downscale} px), {args.features} SIFT "
        f"features per image (first octave {args.octave}), a texture without period (hashed value "
        "noise) on the building and a ground plane; 8 mm GSD, 3 m "
        "margin, 2 m minimum "
        "height. Completeness: share of the observable building surface within 0.10 / 0.25 m "
        "of a reconstructed point (planner/evaluation/completeness.py); accuracy: points within "
        "5 / 50 cm of the rendered scene (building and ground), and of the points whose nearest "
        "surface is the building (building points); camera error after a similarity alignment. "
        "The default plan selects each building's orbit (10 % front overlap) first, then the "
        "paper's greedy choice (seeded selection, README); `no-skeleton` rows are the paper's "
        "selection alone, the default before. "
        "The default plan pitches views down to see the ground within 25 m on buildings no "
        "taller than they are wide (near ground, README); `-no-far-ground` rows are without it, "
        "as the default was before; the two `manifold4` buildings were measured before it. "
        "The default plan also adds the orbit views that join its predicted match graph's parts "
        "(joined network, README): `no-join` rows are without them; on `block`, the tower and "
        "`pair` (the buildings where it adds views) the other variant rows were measured before "
        "it, without them. "
        "On buildings taller than they are wide the default plan flies its roof views closer "
        "(near roof, README): on `tall` the rows but the plan and "
        "`no-skeleton-match-angle-30-views-62` were measured before it (on the tower it moves "
        "one view). `rim` rows: the roof rim (`--rim`, README, Quality options), a tall "
        "building's roof seen from stations just outside its edge.",
        "",
    ]
    for f in sorted(work.glob("*.json")):
        data = json.loads(f.read_text())
        nets = data["networks"]
        if "plan" not in nets:
            continue
        p = nets["plan"]
        lines += [
            f"## {data['building']} ({data['faces']} faces, {' x '.join(map(str, data['extent_m']))}"
            f" m, {data['observable_pct']} % observable)",
            "",
            f"Plan time {p.get('plan_seconds') or '-'} s; planner's summary "
            f"{p.get('plan_summary') or '-'}.",
            "",
            "| network | images | registered | placed < 0.5 m | models | compl. @0.10 m % | compl. @0.25 m % "
            "| wall @0.25 % | roof @0.25 % | underside @0.25 % | points < 5 cm % "
            "| building points < 5 cm % | points < 50 cm % | camera error cm | points |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
            _row("plan", p),
        ]
        orbits = sorted(
            (k for k in nets if k.startswith("orbit-")), key=lambda k: int(k.split("-")[1])
        )
        for key in sorted(k for k in nets if k.startswith("plan:")):
            name = key[len("plan:") :]
            lines.append(_row(f"plan, {name} {VARIANTS.get(name, '')}", nets[key]))
        lines += [_row(k, nets[k]) for k in orbits]
        lines += ["", f"Orbit reaching the plan's completeness @0.25 m: {_reach(p, nets, orbits)}."]
        lines.append("")
    path.write_text("\n".join(lines) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--buildings", default=",".join(BUILDINGS))
    ap.add_argument("--downscale", type=int, default=4)
    ap.add_argument("--features", type=int, default=4096)
    ap.add_argument(
        "--octave", type=int, default=-1, help="SIFT first octave (-1: COLMAP's, upsampled)"
    )
    ap.add_argument(
        "--networks",
        default="plan,same,reference,bracket",
        help="which networks: plan, same (orbit, plan's count), reference (89-image orbit), "
        "bracket (one more orbit when the same-count one falls short)",
    )
    ap.add_argument("--md-only", action="store_true", help="only write the tables from WORK")
    ap.add_argument("--work", type=Path, default=Path("out/bench_quality"))
    ap.add_argument("--md", type=Path, default=Path(__file__).with_name("bench_quality.md"))
    ap.add_argument("--replan", action="store_true", help="plan again even if a result exists")
    ap.add_argument(
        "--variants",
        default="",
        help=f"plan variants measured too, comma-separated: {', '.join(VARIANTS)}",
    )
    args = ap.parse_args()
    args.variants = [v for v in args.variants.split(",") if v]
    unknown = sorted(set(args.variants) - set(VARIANTS))
    if unknown:
        raise SystemExit(f"unknown variants {unknown} (have {', '.join(VARIANTS)})")
    camera = load_camera("lx3")
    args.work.mkdir(parents=True, exist_ok=True)
    if args.md_only:
        write_markdown(args.work, args.md, args)
        return
    for building in args.buildings.split(","):
        if building not in BUILDINGS:
            raise SystemExit(f"unknown building {building!r} (have {', '.join(BUILDINGS)})")
        run_building(building, args, camera, args.work)
        write_markdown(args.work, args.md, args)


if __name__ == "__main__":
    main()
