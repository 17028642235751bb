"""No file over ~600 lines and no function over ~80 lines (tools/sizes.py lists them), except
the ones named here with the reason; those may not grow past their allowance."""

from __future__ import annotations

from pathlib import Path

from sizes import long_files, long_functions

MAX_FILE = 620  # "about 600"
MAX_FUNCTION = 85  # "about 80"

# path -> (allowed lines, why)
FILES = {
    "mission/report/analysis.py": (
        660,
        "the flight-log analysis and its report model; being reworked by issue 16 (report)",
    ),
    "georef/transform.py": (
        720,
        "the Georef record: two kinds (origin, similarity), its file format and every frame "
        "conversion, one concept",
    ),
}
# path:function -> (allowed lines, why)
FUNCTIONS = {
    "mission/report/analysis.py:analyze_flight_log": (220, "issue 16 reworks the report"),
    "planner/pipeline.py:plan_viewpoints": (170, "stage sequence of the planner, timed stages"),
    "planner/selection.py:select_views": (
        170,
        "the paper's greedy selection loop with the measured departures (issue 12); to split",
    ),
    "planner/evaluation/evaluate.py:evaluate_views": (125, "batched evaluation kernel"),
    "planner/visibility.py:visible_pairs": (120, "ray-casting kernel; issue of `scale` (raycast)"),
    "pnd_fly/commands/mission_args.py:add_arguments": (120, "argparse declarations only"),
    "pnd_fly/commands/plan.py:add_arguments": (
        160,
        "argparse declarations only, one per option (each departure of issue 12 has one)",
    ),
    "planner/evaluation/sfm.py:run_sfm_check": (
        130,
        "pycolmap pipeline steps in order, with the completeness figures; to split",
    ),
    "planner/pipeline.py:_plan_hoppe": (
        95,
        "the paper's stages in order with the departures' options; to split",
    ),
    "planner/candidates.py:place_candidates": (110, "candidate placement kernel"),
    "georef/gcp.py:fit_georef": (105, "the GCP fit with its residual report"),
    "georef/gcp.py:read_gcps": (90, "one CSV parser with its per-field errors"),
    "planner/evaluation/sfm.py:_colmap": (95, "pycolmap calls in order"),
    "planner/orbit.py:plan_orbit_layout": (95, "the orbit baseline's layout"),
    "pnd_fly/actions/evaluate.py:evaluate_dirs": (95, "load, evaluate, save per folder"),
    "sim/vehicle.py:SimVehicle._command": (90, "one COMMAND_LONG dispatch table"),
    "tests/test_sim_mavsdk.py:test_mavsdk_flies_survey_mission": (90, "one end-to-end flight"),
}


def test_no_file_over_600_lines_but_the_named_ones() -> None:
    bad = [
        f"{name}: {n} lines"
        for name, n in long_files(MAX_FILE)
        if name not in FILES or n > FILES[name][0]
    ]
    assert not bad, (
        "files over ~600 lines (split them, or name them here with a reason):\n" + "\n".join(bad)
    )


def test_no_function_over_80_lines_but_the_named_ones() -> None:
    bad = [
        f"{name}: {n} lines"
        for name, n in long_functions(MAX_FUNCTION)
        if name not in FUNCTIONS or n > FUNCTIONS[name][0]
    ]
    assert not bad, "functions over ~80 lines (split them, or name them here):\n" + "\n".join(bad)


def test_the_check_sees_a_long_function(tmp_path: Path) -> None:
    (tmp_path / "sim").mkdir()
    body = "\n".join(f"    x{k} = {k}" for k in range(90))
    (tmp_path / "sim" / "zz.py").write_text(f"def f():\n{body}\n")
    assert long_functions(80, tmp_path) == [("sim/zz.py:f", 91)]
    assert long_files(80, tmp_path) == [("sim/zz.py", 91)]
