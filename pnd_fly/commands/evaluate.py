"""`pnd-fly evaluate`: predicted coverage and accuracy of one or several plans, side by side,
and optionally a synthetic structure-from-motion check (--sfm)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from pnd_fly.errors import InputError

HELP = "predict coverage and accuracy of plans (optionally check them with synthetic SfM)"

FORMAT = "pnd-fly-evaluation"
COMPARISON_FORMAT = "pnd-fly-evaluation-comparison"
VERSION = 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "mission_dir", type=Path, help="folder with viewpoints.json (and mission.json)"
    )
    parser.add_argument(
        "more_dirs", type=Path, nargs="*", metavar="MORE_DIRS", help="more plans to compare"
    )
    parser.add_argument(
        "--sfm", action="store_true", help="render the views and run COLMAP (needs pycolmap)"
    )
    parser.add_argument(
        "--downscale", type=int, default=4, metavar="K", help="render at 1/K resolution (default 4)"
    )
    parser.add_argument(
        "-o",
        "--output",
        type=Path,
        default=None,
        metavar="DIR",
        help="output folder (default MISSION_DIR/evaluation; with several plans, one sub-folder each)",
    )
    parser.add_argument("--json", action="store_true", help="print the results as JSON on stdout")
    parser.add_argument(
        "--gsd-mm",
        type=float,
        default=None,
        help="target GSD for the expected accuracy (default: the plan's)",
    )
    parser.add_argument(
        "--max-edge",
        type=float,
        default=1.0,
        metavar="M",
        help="evaluate on faces subdivided to this edge length (m, default 1)",
    )
    parser.add_argument(
        "--min-bins",
        type=int,
        default=3,
        help="condition 1: views in at least this many 10-deg bins (default 3)",
    )


def _flight(directory: Path) -> dict[str, Any] | None:
    """Sorties, total path length and flight time from DIR/mission.json, None without one."""
    path = directory / "mission.json"
    if not path.exists():
        return None
    from pnd_fly.mission.missionfile import Mission

    mission = Mission.load(path)
    lengths = [float(s.length_m) for s in mission.sorties]
    times = [float(s.time_s) for s in mission.sorties]
    return {
        "sorties": len(lengths),
        "length_m": round(sum(lengths), 1),
        "time_s": round(sum(times), 1),
    }


def _labels(dirs: list[Path]) -> list[str]:
    labels: list[str] = []
    for d in dirs:
        base = d.resolve().name or "plan"
        label, k = base, 2
        while label in labels:
            label, k = f"{base}-{k}", k + 1
        labels.append(label)
    return labels


def _sfm_progress(label: str) -> Any:
    state: dict[str, Any] = {"stage": None, "shown": -1}

    def progress(stage: str, done: int, total: int) -> None:
        step = max(1, total // 10)
        if stage != state["stage"] or done == total or done // step != state["shown"]:
            state["stage"], state["shown"] = stage, done // step
            print(
                f"pnd-fly evaluate: {label}: sfm {stage} {done}/{total}",
                file=sys.stderr,
                flush=True,
            )

    return progress


def run(args: argparse.Namespace) -> int:
    from datetime import UTC, datetime

    from pnd_fly import __version__
    from pnd_fly.jsonfile import write_json_atomic
    from pnd_fly.planner import evaluate as ev_mod
    from pnd_fly.planner.mesh import load_mesh
    from pnd_fly.planner.viewpoints import ViewpointSet

    dirs = [args.mission_dir, *args.more_dirs]
    if args.downscale < 1:
        raise InputError(f"--downscale must be >= 1, got {args.downscale}")
    if args.gsd_mm is not None and args.gsd_mm <= 0:
        raise InputError(f"--gsd-mm must be > 0, got {args.gsd_mm}")
    if args.max_edge <= 0:
        raise InputError(f"--max-edge must be > 0, got {args.max_edge}")
    if not 1 <= args.min_bins <= 4:
        raise InputError(f"--min-bins must be 1-4, got {args.min_bins}")
    if args.sfm:
        from pnd_fly.planner.sfm import pycolmap_available

        if not pycolmap_available():
            raise InputError("--sfm needs pycolmap: pip install 'pnd-fly[sfm]'")
    for d in dirs:
        if not (d / "viewpoints.json").exists():
            raise InputError("no viewpoints.json in this folder", d)
    labels = _labels(dirs)
    several = len(dirs) > 1
    results: list[dict[str, Any]] = []
    evaluations = []
    for d, label in zip(dirs, labels, strict=True):
        vs = ViewpointSet.load(d / "viewpoints.json")
        mesh, _ = load_mesh(vs.mesh_file)
        if args.output is None:
            out = d / "evaluation"
        else:
            out = args.output / label if several else args.output
        evaluation = ev_mod.evaluate_plan(
            vs,
            mesh,
            gsd_m=None if args.gsd_mm is None else args.gsd_mm / 1000.0,
            max_edge_m=args.max_edge,
            min_bins=args.min_bins,
        )
        evaluations.append(evaluation)
        ev_mod.write_colored_ply(evaluation, out / "uncertainty.ply", "uncertainty")
        ev_mod.write_colored_ply(evaluation, out / "views.ply", "views")
        ev_mod.plot_evaluations([evaluation], [label], out / "evaluation.png")
        sfm = None
        if args.sfm:
            from pnd_fly.planner.sfm import run_sfm_check

            sfm = run_sfm_check(
                vs.positions_local_m(),
                vs.R_world_from_cam(),
                vs.camera,
                mesh,
                out / "sfm",
                downscale=args.downscale,
                progress=_sfm_progress(label),
            ).to_json()
        record = {
            "format": FORMAT,
            "version": VERSION,
            "created_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "pnd_fly_version": __version__,
            "label": label,
            "viewpoints_file": str((d / "viewpoints.json").resolve()),
            "method": vs.method,
            "parameters": evaluation.parameters,
            "summary": evaluation.summary(),
            "flight": _flight(d),
            "sfm": sfm,
            "outputs": {
                "plot": "evaluation.png",
                "uncertainty_ply": "uncertainty.ply",
                "views_ply": "views.ply",
            },
        }
        write_json_atomic(out / "evaluation.json", record)
        results.append(record)
    if several:
        comp_dir = args.output if args.output is not None else dirs[0] / "evaluation" / "comparison"
        ev_mod.plot_evaluations(evaluations, labels, comp_dir / "comparison.png")
        write_json_atomic(
            comp_dir / "comparison.json",
            {
                "format": COMPARISON_FORMAT,
                "version": VERSION,
                "plans": [
                    {
                        k: r[k]
                        for k in ("label", "viewpoints_file", "method", "summary", "flight", "sfm")
                    }
                    for r in results
                ],
            },
        )
    if args.json:
        print(json.dumps(results if several else results[0], indent=2))
    else:
        _print_table(results)
    return 0


def _fmt(value: Any, digits: int = 1, suffix: str = "") -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}{suffix}"
    return f"{value}{suffix}"


def _print_table(results: list[dict[str, Any]]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="plan evaluation (areas weighted; uncertainty = sqrt(lambda_max), 1 px)")
    table.add_column("")
    for r in results:
        table.add_column(f"{r['label']} ({r['method']})", justify="right")
    rows: list[tuple[str, Any]] = [
        ("images", lambda r: _fmt(r["summary"]["views"])),
        ("sorties", lambda r: _fmt((r["flight"] or {}).get("sorties"))),
        ("path length (m)", lambda r: _fmt((r["flight"] or {}).get("length_m"))),
        (
            "flight time (min)",
            lambda r: _fmt(None if r["flight"] is None else r["flight"]["time_s"] / 60.0),
        ),
        ("seen by >= 2 views (%)", lambda r: _fmt(r["summary"]["seen_ge2_pct"])),
        ("seen by >= 3 views (%)", lambda r: _fmt(r["summary"]["seen_ge3_pct"])),
        ("condition 1, angle bins (%)", lambda r: _fmt(r["summary"]["condition1_pct"])),
        ("condition 2, accuracy (%)", lambda r: _fmt(r["summary"]["condition2_pct"])),
        ("reconstructed (%)", lambda r: _fmt(r["summary"]["reconstructed_pct"])),
        ("expected accuracy (mm)", lambda r: _fmt(r["summary"]["expected_accuracy_mm"])),
        ("uncertainty median (mm)", lambda r: _fmt(r["summary"]["uncertainty_median_mm"])),
        ("uncertainty p95 (mm)", lambda r: _fmt(r["summary"]["uncertainty_p95_mm"])),
        ("GSD median (mm/px)", lambda r: _fmt(r["summary"]["gsd_median_mm"], 2)),
        (
            "triangulation angle median (deg)",
            lambda r: _fmt(r["summary"]["triangulation_angle_median_deg"]),
        ),
    ]
    if any(r["sfm"] for r in results):
        rows += [
            (
                "SfM registered",
                lambda r: "-" if not r["sfm"] else f"{r['sfm']['registered']}/{r['sfm']['images']}",
            ),
            ("SfM points", lambda r: _fmt((r["sfm"] or {}).get("points"))),
            (
                "SfM points < 5 cm (%)",
                lambda r: _fmt((r["sfm"] or {}).get("points_within_5cm_pct")),
            ),
            (
                "SfM points < 50 cm (%)",
                lambda r: _fmt((r["sfm"] or {}).get("points_within_50cm_pct")),
            ),
            (
                "SfM camera error mean (m)",
                lambda r: _fmt((r["sfm"] or {}).get("camera_error_mean_m"), 3),
            ),
            (
                "SfM camera error max (m)",
                lambda r: _fmt((r["sfm"] or {}).get("camera_error_max_m"), 3),
            ),
        ]
    for name, get in rows:
        table.add_row(name, *[get(r) for r in results])
    console = Console()
    console.print(table)
    for r in results:
        worst = r["summary"]["worst_regions"][:3]
        if worst:
            text = "; ".join(
                f"{w['where']} {w['area_m2']:.1f} m2 at {w['centroid_local_m']}" for w in worst
            )
            console.print(f"[bold]{r['label']}[/bold] worst regions: {text}")
