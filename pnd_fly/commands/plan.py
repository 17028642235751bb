"""`pnd-fly plan MESH -o DIR`: camera network design, then the collision-checked mission."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from typing import TYPE_CHECKING

from pnd_fly.commands import mission_args

if TYPE_CHECKING:
    from pnd_fly.planner.pipeline import PlanParams

HELP = "plan viewpoints (Hoppe et al. 2012) and the mission for a building mesh"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from pnd_fly.planner.mesh import UP_AXES
    from pnd_fly.planner.pipeline import METHODS, PlanParams

    d = PlanParams()
    parser.add_argument(
        "mesh", help="building mesh (any format trimesh reads), metres, z up (glTF: y up)"
    )
    parser.add_argument("-o", "--out", required=True, help="output mission directory")
    parser.add_argument(
        "--camera", default="lx3", help="camera JSON file or preset: lx3 (paper), p4rtk, p1-35"
    )
    parser.add_argument(
        "--method",
        choices=METHODS,
        default="hoppe2012",
        help="planner (orbit: ground-station structure scan baseline)",
    )
    parser.add_argument(
        "--gsd",
        type=float,
        default=d.gsd_m,
        help="target ground sampling distance, m/px (default %(default)s)",
    )
    parser.add_argument(
        "--r",
        type=float,
        default=d.r,
        help="subdivision factor: max edge = r * gsd (default %(default)s)",
    )
    parser.add_argument(
        "--margin",
        type=float,
        default=d.margin_m,
        help="safety margin to the mesh, m (default %(default)s)",
    )
    parser.add_argument(
        "--min-height",
        type=float,
        default=d.min_height_m,
        help="minimum camera height above ground, m (default %(default)s)",
    )
    parser.add_argument(
        "--ground-z",
        type=float,
        default=None,
        help="ground height in the local frame (default: the mesh's lowest point)",
    )
    parser.add_argument(
        "--max-angle",
        type=float,
        default=d.max_angle_deg,
        help="max viewing angle to the normal, deg (default %(default)s)",
    )
    parser.add_argument(
        "--bin",
        type=float,
        default=d.bin_deg,
        help="histogram bin width, deg (default %(default)s)",
    )
    parser.add_argument(
        "--overlap",
        type=float,
        default=d.overlap,
        help="image overlap threshold in [0, 1] (default %(default)s)",
    )
    parser.add_argument(
        "--overlap-angle",
        type=float,
        default=d.overlap_angle_deg,
        help="max angle for shared points in the overlap test, deg (default %(default)s)",
    )
    parser.add_argument(
        "--target",
        type=float,
        default=d.target,
        help="fraction of the surface to reconstruct (default %(default)s)",
    )
    parser.add_argument(
        "--mc-trials",
        type=int,
        default=d.mc_trials,
        help="Monte Carlo draws per triangle (default %(default)s)",
    )
    parser.add_argument(
        "--seed", type=int, default=d.seed, help="random seed (default %(default)s)"
    )
    parser.add_argument(
        "--scale",
        type=float,
        default=d.scale,
        help="multiply mesh coordinates (0.001 for millimetres)",
    )
    parser.add_argument(
        "--up",
        choices=UP_AXES,
        default="auto",
        help="the mesh file's up axis (default auto: y for glTF .gltf/.glb, as its "
        "specification says, z for other formats; many OBJ exports are y up: --up y)",
    )
    parser.add_argument(
        "--candidate-spacing",
        type=float,
        default=d.candidate_spacing,
        help="thin candidates closer than this fraction of the camera distance (0: keep all; default %(default)s)",
    )
    parser.add_argument(
        "--views",
        type=int,
        default=None,
        metavar="N",
        help="--method orbit: take exactly N images (rings + nadir grid); hoppe2012: at most N "
        "(the first N selections: on a tower add --match-angle 30 to keep them one network)",
    )
    _add_quality_arguments(parser)
    parser.add_argument(
        "--single-block",
        action="store_true",
        help="stop when the overlap chain breaks instead of starting a new image block (paper)",
    )
    parser.add_argument(
        "--georef", default=None, help="georef JSON (default: the example georef, Graz)"
    )
    parser.add_argument("--no-path", action="store_true", help="write viewpoints.json only")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    mission_args.add_arguments(parser)


def _add_quality_arguments(parser: argparse.ArgumentParser) -> None:
    """The departures measured against a pilot's orbit (README, "Quality options")."""
    from pnd_fly.planner.pipeline import PlanParams

    d = PlanParams()
    parser.add_argument(
        "--match-angle",
        type=float,
        default=None,
        metavar="DEG",
        help="matchability: prefer cameras within DEG of an overlapping selected one (default off)",
    )
    parser.add_argument(
        "--oblique",
        action="store_true",
        help="tilted-up candidates where the fronto-parallel one is infeasible, none looking up",
    )
    parser.add_argument(
        "--count-all",
        action="store_true",
        help="every triangle a candidate sees counts toward the target (condition 3)",
    )
    parser.add_argument(
        "--min-gain",
        type=float,
        default=0.0,
        metavar="F",
        help="stop when the last 5 images added less than this share of the surface (default off)",
    )
    parser.add_argument(
        "--min-views",
        type=int,
        default=d.min_views,
        metavar="K",
        help="a triangle also needs K selected views within 30 deg of its normal (or one per "
        "such histogram bin it has; default %(default)s; 0: the paper's conditions alone)",
    )
    seeded = parser.add_mutually_exclusive_group()
    seeded.add_argument(
        "--skeleton",
        type=float,
        default=d.skeleton_overlap,
        metavar="OVERLAP",
        help="seeded selection: each building's orbit at this front overlap first, then the "
        "paper's greedy choice for what it leaves (default %(default)s)",
    )
    seeded.add_argument(
        "--no-skeleton",
        action="store_true",
        help="no seeded selection: the paper's greedy choice alone (default: seeded)",
    )
    _add_ground_arguments(parser, d)
    parser.add_argument(
        "--fill-views",
        type=int,
        default=d.fill_views,
        metavar="N",
        help="track fill: up to N views of a dense orbit where the predicted feature tracks "
        "are short (parapets, recesses seen only obliquely; within --views; default off)",
    )
    parser.add_argument(
        "--no-join",
        action="store_true",
        help="do not add the orbit views that join the parts of the plan's predicted match "
        "graph (images SIFT would not match across; default: join them)",
    )


def _add_ground_arguments(parser: argparse.ArgumentParser, d: PlanParams) -> None:
    """The departures about the ground behind the building and the roof (README)."""
    parser.add_argument(
        "--far-ground",
        type=float,
        default=d.far_ground_m,
        metavar="M",
        help="on a building no taller than it is wide, pitch views down until the image's top "
        "edge meets the ground within M m (horizontal: the far ground is the least accurate part "
        "of a model; default %(default)s; 0: off)",
    )
    parser.add_argument(
        "--near-roof",
        type=float,
        default=d.near_roof,
        metavar="F",
        help="on a building taller than it is wide, move the views looking down at it with the "
        "ground more than twice as far to F of their distance (the roof fills the image, less "
        "far ground; default %(default)s; 1: off)",
    )
    parser.add_argument(
        "--rim",
        action="store_true",
        help="roof rim: on a building taller than it is wide, replace the orbit's top ring and "
        "roof grid by stations just outside the roof's edge looking in and down (parapets, "
        "roof wells; default off)",
    )


def params_from_args(args: argparse.Namespace) -> PlanParams:
    """The planner's parameters from `pnd-fly plan`'s arguments (not yet validated)."""
    from pnd_fly.planner.pipeline import PlanParams

    params = PlanParams(
        gsd_m=args.gsd,
        r=args.r,
        margin_m=args.margin,
        min_height_m=args.min_height,
        ground_z_m=args.ground_z,
        max_angle_deg=args.max_angle,
        bin_deg=args.bin,
        overlap=args.overlap,
        overlap_angle_deg=args.overlap_angle,
        target=args.target,
        mc_trials=args.mc_trials,
        seed=args.seed,
        scale=args.scale,
        new_blocks=not args.single_block,
        candidate_spacing=args.candidate_spacing,
        views=args.views,
        match_angle_deg=args.match_angle if args.match_angle and args.match_angle > 0 else None,
        count_all=args.count_all,
        min_gain=args.min_gain,
        min_views=args.min_views,
        skeleton_overlap=None if args.no_skeleton else args.skeleton,
        far_ground_m=None if args.far_ground == 0 else args.far_ground,
        near_roof=None if args.near_roof == 1 else args.near_roof,
        join_parts=not args.no_join,
        fill_views=args.fill_views,
        roof_rim=args.rim,
    )
    if args.oblique:
        params = replace(params, oblique_deg=(15.0, 30.0), max_pitch_deg=0.0)
    return params


def run(args: argparse.Namespace) -> int:
    from pnd_fly.actions.plan import plan_to_dir
    from pnd_fly.georef import Georef
    from pnd_fly.jsonfile import check_output_dir
    from pnd_fly.planner.camera import load_camera
    from pnd_fly.progress import print_summary, progress_bar

    params = params_from_args(args)
    params.validate()
    check_output_dir(args.out, "mission folder")
    camera = load_camera(args.camera)
    georef = Georef.load(args.georef) if args.georef else None
    path_params = mission_args.params_from_args(args)
    launch_local, launch_latlon = mission_args.launch_from_args(args)
    with progress_bar(enabled=not args.json and sys.stderr.isatty()) as progress:
        vset, mission = plan_to_dir(
            args.mesh,
            args.out,
            camera,
            params,
            method=args.method,
            georef=georef,
            path_params=path_params,
            launch_local_m=launch_local,
            launch_latlon=launch_latlon,
            build_path=not args.no_path,
            progress=progress,
            up=args.up,
        )
    summary = dict(vset.summary)
    if mission is not None:
        summary["mission"] = (
            mission.summary_dict()
            if hasattr(mission, "summary_dict")
            else {"sorties": len(mission.sorties)}
        )
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        print_summary(summary, args.out)
    return 0
