"""The report of a real flight: the executor (real mavsdk client) flies a mission built by the
path builder against the built-in simulator (20x); the report reads that log."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from pnd_fly.mission.connection import free_udp_port
from pnd_fly.mission.executor import ExecuteOptions, execute
from pnd_fly.mission.flightlog import read_flight_log
from pnd_fly.mission.report import write_report
from pnd_fly.sim import SimConfig, start_sim_thread

sys.path.insert(0, str(Path(__file__).parent))
from executor_missions import home_of
from test_report import PLANNED, mission_dir_with_viewpoints, png_size


def test_report_of_a_simulated_flight(tmp_path: Path) -> None:
    mission = mission_dir_with_viewpoints(tmp_path)
    port = free_udp_port()
    sim = start_sim_thread(SimConfig(gcs_port=port, speed=20.0, seed=3, home=home_of(mission)))
    log_path = tmp_path / "flight.jsonl"
    try:
        options = ExecuteOptions(source="builtin-sim", fsync=False, flight_timeout_s=90.0)
        results = execute(
            mission, f"udpin://127.0.0.1:{port}", [1], options, log_path=log_path,
            connect_timeout_s=10.0,
        )  # fmt: skip
    finally:
        sim.stop()
    assert results[0].status == "completed", results
    res = write_report(log_path, tmp_path / "report")
    s = res.summary
    assert s["log"]["complete"] and not s["log"]["cut_off"]
    assert s["counts"]["planned"] == s["counts"]["captured"] == len(PLANNED)
    # the simulator flies to within ~1 m (its GPS noise and acceptance radius)
    assert 0.0 < s["errors"]["3d_m"]["max"] < 2.0
    assert s["truth"] is not None and s["truth"]["gps_vs_truth_3d_m"]["n"] == len(PLANNED)
    # the report's error equals the distance between the logged capture and the plan
    log = read_flight_log(log_path)
    plan = {v["id"]: np.array(v["position_local_m"]) for v in log.header["viewpoints"]}
    caps = {c["viewpoint_id"]: np.array(c["position_local_m"]) for c in log.of_type("capture")}
    expect = [float(np.linalg.norm(caps[i] - plan[i])) for i in res.report.table.ids]
    np.testing.assert_allclose(res.report.table.error_3d_m, expect, atol=1e-9)
    for name in ("top_view", "altitude", "error_along_flight", "error_hist"):
        assert png_size(res.files[name].read_bytes()) == (800, 600)
    assert (
        json.loads((tmp_path / "report" / "report.json").read_text())["format"] == "pnd-fly-report"
    )
    assert res.refly_ids == tuple(s["out_of_tolerance_ids"])
