"""Where a capture's orientation comes from: a camera's own quaternion is the camera's (gimbal
included); PX4's own CAMERA_IMAGE_CAPTURED (component 1, TRIG_MODE > 0, no gimbal) carries the
vehicle's attitude, which must never show as a gimbal pitch error."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from test_report import PLANNED, capture, planned_header

from pnd_fly.mission.fly.flightlog import FlightLogWriter, read_flight_log
from pnd_fly.mission.fly.telemetry import capture_orientation
from pnd_fly.mission.report.analysis import analyze_flight_log
from pnd_fly.sim.camera import q_from_euler


def q_pitch(pitch_deg: float, yaw_deg: float = 90.0) -> list[float]:
    return list(q_from_euler(0.0, math.radians(pitch_deg), math.radians(yaw_deg)))


def test_capture_orientation_by_reporting_component() -> None:
    pitch, src, extra = capture_orientation(q_pitch(-30.0), 100, math.nan)
    assert src == "camera" and pitch == pytest.approx(-30.0)
    assert extra["camera_heading_deg"] == pytest.approx(90.0)
    pitch, src, extra = capture_orientation(q_pitch(4.0), 1, math.nan)  # PX4's own feedback
    assert src == "vehicle_attitude" and math.isnan(pitch)
    assert extra["attitude_pitch_deg"] == pytest.approx(4.0)
    pitch, src, _ = capture_orientation(q_pitch(4.0), 1, -45.0)  # a gimbal also reports
    assert (src, pitch) == ("gimbal_status", -45.0)
    assert capture_orientation(None, 100, -20.0)[:2] == (-20.0, "gimbal_status")
    assert capture_orientation([0, 0, 0, 0], 100, math.nan)[1] == ""


def test_report_says_where_orientation_comes_from(tmp_path: Path) -> None:
    """Viewpoints 10, 11 from a camera, 12, 14 from PX4's attitude-only feedback: the gimbal
    pitch error covers only 10 and 11, the report names the sources and warns."""
    log = tmp_path / "f.jsonl"
    with FlightLogWriter(log, planned_header(tmp_path / "m"), fsync=False) as w:
        for k, vid in enumerate((10, 11, 12, 14)):
            pos, _heading, pitch = PLANNED[vid]
            if vid in (10, 11):
                fields = {"gimbal_pitch_deg": pitch - 1.0, "orientation_source": "camera"}
            else:  # the vehicle pitched 5 deg nose down: not the gimbal
                fields = {
                    "gimbal_pitch_deg": None,
                    "attitude_pitch_deg": -5.0,
                    "orientation_source": "vehicle_attitude",
                }
            capture(w, vid, pos, 10.0 * (k + 1), index=k, **fields)
        w.write("end", status="completed", captured=[10, 11, 12, 14], remaining=[13])
    a = analyze_flight_log(read_flight_log(log))
    s = a.summary_json()
    assert s["orientation_sources"] == {"camera": 2, "vehicle_attitude": 2}
    assert s["errors"]["gimbal_pitch_deg"]["n"] == 2
    assert s["errors"]["gimbal_pitch_deg"]["max"] == pytest.approx(1.0)
    assert any("vehicle's attitude, not a gimbal's" in x for x in s["warnings"])
    rows = a.csv_text().splitlines()
    header = rows[0].split(",")
    col = header.index("orientation_source")
    assert [r.split(",")[col] for r in rows[1:]] == [
        "camera", "camera", "vehicle_attitude", "", "vehicle_attitude"
    ]  # fmt: skip
    err = a.table.gimbal_pitch_error_deg
    assert np.isnan(err[[2, 4]]).all()


def test_plots_use_vehicle_time_and_name_the_speed_factor(tmp_path: Path) -> None:
    """A simulator at 20x: the log's wall-clock seconds are plotted as 20x the flight time."""
    from pnd_fly.mission.report import plots

    for speed, factor, label in ((20.0, 20.0, "simulator at 20x"), (None, 1.0, "")):
        log = tmp_path / f"f{speed}.jsonl"
        header = {**planned_header(tmp_path / "m"), "sim_speed": speed}
        with FlightLogWriter(log, header, fsync=False) as w:
            pos, _heading, pitch = PLANNED[10]
            capture(w, 10, pos, 3.0, gimbal_pitch_deg=pitch)
            w.write("end", status="completed", captured=[10], remaining=[])
        report = analyze_flight_log(read_flight_log(log))
        t = plots._flight_time_s(report, np.array([0.0, 3.0]))
        assert t.tolist() == [0.0, 3.0 * factor]
        assert label in plots._time_label(report, "flight time")
        assert ("wall clock x 20" in plots._time_label(report, "t")) == (speed is not None)
        assert plots.altitude_png(report)[:4] == b"\x89PNG"


def test_speed_factor_from_the_camera_clock(tmp_path: Path) -> None:
    """No sim_speed in the header (a `pnd-fly sim` started on its own): the captures' vehicle
    clock runs 20x the log's, so the report's time axis is scaled by 20 and says so."""
    from pnd_fly.mission.report import plots

    log = tmp_path / "f.jsonl"
    with FlightLogWriter(log, planned_header(tmp_path / "m"), fsync=False) as w:
        for k, vid in enumerate((10, 11, 12, 14)):
            pos, _heading, pitch = PLANNED[vid]
            t = 2.0 + 1.5 * k
            capture(w, vid, pos, t, index=k, gimbal_pitch_deg=pitch, vehicle_time_s=20.0 * t + 7)
        w.write("end", status="completed", captured=[10, 11, 12, 14], remaining=[13])
    report = analyze_flight_log(read_flight_log(log))
    assert (report.speed_factor, report.speed_factor_source) == (20.0, "camera clock")
    assert report.summary_json()["speed_factor"] == 20.0
    assert "log wall clock x 20" in plots._time_label(report, "flight time")
