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
        "--sfm-features",
        type=int,
        default=4096,
        metavar="N",
        help="SIFT features per image for --sfm (default 4096)",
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
    from pnd_fly.actions.evaluate import evaluate_dirs

    dirs = [args.mission_dir, *args.more_dirs]
    if args.downscale < 1:
        raise InputError(f"--downscale must be >= 1, got {args.downscale}")
    if args.sfm_features < 64:
        raise InputError(f"--sfm-features must be >= 64, got {args.sfm_features}")
    if args.gsd_mm is not None and args.gsd_mm <= 0:
        raise InputError(f"--gsd-mm must be > 0, got {args.gsd_mm}")
    if args.max_edge <= 0:
        raise InputError(f"--max-edge must be > 0, got {args.max_edge}")
    if not 1 <= args.min_bins <= 4:
        raise InputError(f"--min-bins must be 1-4, got {args.min_bins}")
    if args.sfm:
        from pnd_fly.planner.evaluation.sfm import pycolmap_available

        if not pycolmap_available():
            raise InputError("--sfm needs pycolmap: pip install 'pnd-fly[sfm]'")
    results = evaluate_dirs(
        dirs,
        args.output,
        gsd_m=None if args.gsd_mm is None else args.gsd_mm / 1000.0,
        max_edge_m=args.max_edge,
        min_bins=args.min_bins,
        sfm=args.sfm,
        downscale=args.downscale,
        max_features=args.sfm_features,
        sfm_progress=_sfm_progress,
    )
    several = len(dirs) > 1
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


def _completeness(r: dict[str, Any]) -> dict[str, Any]:
    return (r["sfm"] or {}).get("completeness") or {}


def _breakdown_rows(results: list[dict[str, Any]]) -> list[tuple[str, Any]]:
    """Completeness @0.25 m rows per surface class and height band present in any plan."""
    rows: list[tuple[str, Any]] = []
    for group, title in (("by_class", "class"), ("by_height", "height")):
        names: list[str] = []
        for r in results:
            names += [k for k in _completeness(r).get(group, {}) if k not in names]
        for name in names:

            def get(r: dict[str, Any], group: str = group, name: str = name) -> str:
                cell = _completeness(r).get(group, {}).get(name) or {}
                return _fmt(cell.get("at_0.25_m_pct"))

            rows.append((f"  @0.25 m, {title} {name} (%)", get))
    return rows


def _sfm_rows(*specs: tuple[str, str, int]) -> list[tuple[str, Any]]:
    """Table rows (label, getter) of SfM result fields: (label, key, digits) each."""
    return [
        (label, lambda r, key=key, digits=digits: _fmt((r["sfm"] or {}).get(key), digits))
        for label, key, digits in specs
    ]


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
            *_sfm_rows(
                ("SfM points", "points", 1),
                ("SfM points < 5 cm (%)", "points_within_5cm_pct", 1),
                ("SfM building points < 5 cm (%)", "building_points_within_5cm_pct", 1),
                ("SfM points < 50 cm (%)", "points_within_50cm_pct", 1),
                ("SfM models", "models", 1),
            ),
            (
                "SfM completeness @0.10 m (%)",
                lambda r: _fmt(_completeness(r).get("at_0.10_m_pct")),
            ),
            (
                "SfM completeness @0.25 m (%)",
                lambda r: _fmt(_completeness(r).get("at_0.25_m_pct")),
            ),
            *_breakdown_rows(results),
            *_sfm_rows(
                ("SfM camera error mean (m)", "camera_error_mean_m", 3),
                ("SfM cameras within 0.5 m", "cameras_within_50cm", 1),
                ("SfM camera error max (m)", "camera_error_max_m", 3),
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
