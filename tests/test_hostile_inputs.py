"""A hostile-input corpus (issue 14): bad arguments, bad and hand-edited files, bad output
places, for every command. Each case runs in-process through `pnd_fly.cli.main` and must end
with exit code 2 and exactly one line on stderr naming the problem, change nothing on disk
(no half-written or stray file), and come back fast (the figure per case is printed by
bench/bench_hostile.py; here a generous bound, as the machine may be loaded).

Execute cases never reach a vehicle: they are refused before connecting (so before any
upload or arming); the flights that need a vehicle are in test_integrity.py."""

from __future__ import annotations

import json
import shutil
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from pnd_fly.cli import main

ROOT = Path(__file__).resolve().parents[1]
HOUSE = ROOT / "missions" / "house"
TOWER = ROOT / "missions" / "tower"
BOUND_S = 5.0  # per case, on a loaded 2-core machine (about 0.1 s warm on a quiet one)


@dataclass(frozen=True)
class Case:
    name: str
    argv: Callable[[Path], list[str]]  # tmp folder -> arguments
    expect: str  # a regex the stderr line must match
    setup: Callable[[Path], Any] | None = None


def _write(rel: str, text: str) -> Callable[[Path], None]:
    def setup(tmp: Path) -> None:
        p = tmp / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)

    return setup


def _house(
    edit: Callable[[dict[str, Any]], None] | None = None, plan: bool = False
) -> Callable[[Path], None]:
    """Copy missions/house to tmp/m and edit mission.json (and drop the .plan unless `plan`,
    as a user editing mission.json alone would leave it stale)."""

    def setup(tmp: Path) -> None:
        shutil.copytree(HOUSE, tmp / "m", ignore=shutil.ignore_patterns("logs"))
        if edit is not None:
            data = json.loads((tmp / "m" / "mission.json").read_text())
            edit(data)
            (tmp / "m" / "mission.json").write_text(json.dumps(data))
            if not plan:
                (tmp / "m" / "sortie_01.plan").unlink()

    return setup


def _wp(data: dict[str, Any], k: int = 5) -> list[Any]:
    return [it for it in data["sorties"][0]["items"] if it["command"] == 16][k]["params"]


def _set(
    params_of: Callable[[dict[str, Any]], list[Any]], **kv: Any
) -> Callable[[dict[str, Any]], None]:
    index = {"p1": 0, "p4": 3, "lat": 4, "lon": 5, "alt": 6}

    def edit(data: dict[str, Any]) -> None:
        params = params_of(data)
        for k, v in kv.items():
            params[index[k]] = v(params[index[k]]) if callable(v) else v

    return edit


def _inside_house(data: dict[str, Any]) -> None:
    import numpy as np

    from pnd_fly.mission.missionfile import Mission

    g = Mission.from_json(data).georef
    assert g is not None
    lat, lon, _ = g.wgs84_from_local(np.array([[0.0, 0.0, 3.0]]))[0]
    p = _wp(data)
    p[4], p[5], p[6] = float(lat), float(lon), 3.0


def _house_log(tmp: Path) -> None:
    """A log of the tower's sortie 1 (its header as the executor writes it)."""
    from pnd_fly.mission.fly.flightlog import FlightLogWriter
    from pnd_fly.mission.fly.flightplan import load_flight_plan

    _house()(tmp)
    plan = load_flight_plan(TOWER, 1)
    header = {
        "mission_dir": str(TOWER), "sortie": 1, "launch_local_m": list(plan.launch_local_m),
        "launch_lat_deg": plan.launch_lat_deg, "launch_lon_deg": plan.launch_lon_deg,
        "viewpoints": [v.to_json() for v in plan.viewpoints],
    }  # fmt: skip
    with FlightLogWriter(tmp / "tower.jsonl", header, fsync=False) as w:
        w.write("end", status="battery_rtl", captured=[], remaining=list(plan.ids))


def _gcps(tmp: Path) -> None:
    rows = ["id,x,y,z,lat,lon,h"] + [
        f"p{i},{x},{y},0,{47.07 + y * 9e-6},{15.43 + x * 1.3e-5},400"
        for i, (x, y) in enumerate([(0, 0), (10, 0), (0, 10), (10, 10)])
    ]
    (tmp / "gcps.csv").write_text("\n".join(rows) + "\n")


def _vp_mesh_outside(data_dir: str) -> Callable[[Path], None]:
    def setup(tmp: Path) -> None:
        _house()(tmp)
        vp = json.loads((tmp / "m" / "viewpoints.json").read_text())
        vp["mesh_file"] = data_dir
        (tmp / "m" / "viewpoints.json").write_text(json.dumps(vp))

    return setup


def _swap_mesh(tmp: Path) -> None:
    import trimesh

    _house()(tmp)
    (tmp / "m" / "mesh.ply").write_bytes(trimesh.creation.box((1, 1, 1)).export(file_type="ply"))


def _busy_port(tmp: Path) -> socket.socket:
    from pnd_fly.mission.fly.connection import free_udp_port

    while True:
        port = free_udp_port()
        if port + 40 <= 65535:
            break
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(("127.0.0.1", port + 40))
    except OSError:
        sock.close()
        return _busy_port(tmp)
    (tmp / "port").write_text(str(port))
    return sock


def _house_file(name: str) -> Callable[[Path], list[str]]:
    return lambda t: [
        "execute",
        str(t / "m"),
        "--udp",
        ":1",
        "--connect-timeout",
        "0.5",
        *name.split(),
    ]


EX = _house_file("")
NAN_OBJ = "v 0 0 0\nv 1 0 nan\nv 0 1 0\nf 1 2 3\n"
CUBE = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n"
CASES = [
    # ------------------------------------------------------------------ plan
    Case("plan-missing-mesh", lambda t: ["plan", str(t / "nope.ply"), "-o", str(t / "o")], "not found"),
    Case("plan-empty-mesh", lambda t: ["plan", str(t / "e.obj"), "-o", str(t / "o")], "e.obj", _write("e.obj", "")),
    Case("plan-nan-mesh", lambda t: ["plan", str(t / "n.obj"), "-o", str(t / "o")], "NaN|infinite|no triangle", _write("n.obj", NAN_OBJ)),
    Case("plan-out-is-file", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "f")], "not a folder", _write("f", "x")),
    Case("plan-out-under-file", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "f" / "x")], "is a file", _write("f", "x")),
    Case("plan-launch-inside", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "o"), "--launch", "0,0"], "inside the building"),
    Case("plan-endurance-tiny", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "o"), "--endurance-min", "0.1"], "less than one takeoff"),
    Case("plan-gsd-negative", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "o"), "--gsd", "-1"], "gsd"),
    Case("plan-up-unknown", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "o"), "--up", "x"], "--up.*invalid choice"),
    Case("plan-margin-negative", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "o"), "--margin", "-1"], "margin"),
    Case("plan-camera-missing", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "o"), "--camera", str(t / "c.json")], "c.json"),
    Case("plan-camera-bad-json", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "o"), "--camera", str(t / "c.json")], "invalid JSON", _write("c.json", "{")),
    Case("plan-georef-missing", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "o"), "--georef", str(t / "g.json")], "g.json"),
    Case("plan-latlon-range", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "o"), "--launch-latlon", "100,0"], "latitude"),
    Case("plan-launch-4-values", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "o"), "--launch", "1,2,3,4"], "2 or 3 values"),
    Case("plan-overlap-2", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "o"), "--overlap", "2"], "overlap"),
    Case("plan-reserve-1.5", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "o"), "--reserve", "1.5"], "reserve"),
    Case("plan-speed-0", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "o"), "--speed", "0"], "must be > 0"),
    Case("plan-scale-0", lambda t: ["plan", str(HOUSE / "mesh.ply"), "-o", str(t / "o"), "--scale", "0"], "scale"),
    Case("plan-no-args", lambda t: ["plan"], "required"),
    # ------------------------------------------------------------------ georef
    Case("georef-fit-missing", lambda t: ["georef", "fit", str(t / "g.csv"), "-o", str(t / "o.json")], "g.csv"),
    Case("georef-fit-garbage", lambda t: ["georef", "fit", str(t / "g.csv"), "-o", str(t / "o.json")], "g.csv", _write("g.csv", "\x00\x01garbage\n")),
    Case("georef-fit-out-under-file", lambda t: ["georef", "fit", str(t / "gcps.csv"), "-o", str(t / "f" / "x.json")], "is a file", lambda t: (_gcps(t), _write("f", "x")(t))),
    Case("georef-origin-lat-95", lambda t: ["georef", "origin", "--lat", "95", "--lon", "0", "--h", "0", "-o", str(t / "o.json")], "lat"),
    Case("georef-origin-out-is-dir", lambda t: ["georef", "origin", "--lat", "47", "--lon", "15", "--h", "0", "-o", str(t)], "is a folder"),
    Case("georef-show-missing", lambda t: ["georef", "show", str(t / "g.json")], "g.json"),
    Case("georef-show-wrong-format", lambda t: ["georef", "show", str(t / "g.json")], "format", _write("g.json", '{"format": "x", "version": 1}')),
    Case("georef-apply-utm-launch", lambda t: ["georef", "apply", str(t / "m" / "viewpoints.json"), str(t / "g.json"), "--launch", "533000,5213000,350", "-o", str(t / "o.json")], "not projected", lambda t: (_house()(t), (t / "g.json").write_text(json.dumps(json.loads((HOUSE / "viewpoints.json").read_text())["georef"])))),
    Case("georef-apply-missing", lambda t: ["georef", "apply", str(t / "v.json"), str(t / "g.json")], "v.json"),
    Case("georef-no-subcommand", lambda t: ["georef"], "required"),
    # ------------------------------------------------------------------ evaluate
    Case("evaluate-missing-dir", lambda t: ["evaluate", str(t / "nope")], "nope"),
    Case("evaluate-no-viewpoints", lambda t: ["evaluate", str(t / "d")], "viewpoints", lambda t: (t / "d").mkdir()),
    Case("evaluate-bad-json", lambda t: ["evaluate", str(t / "d")], "invalid JSON", _write("d/viewpoints.json", "[1,")),
    # ------------------------------------------------------------------ sim
    Case("sim-faults-dot-duration", lambda t: ["sim", "--faults", "link_loss@item5:.", "--duration", "1"], "duration must be a number"),
    Case("sim-faults-nan-trigger", lambda t: ["sim", "--faults", "link_loss@nan:5", "--duration", "1"], "trigger"),
    Case("sim-faults-unknown", lambda t: ["sim", "--faults", "bogus", "--duration", "1"], "unknown fault"),
    Case("sim-faults-no-duration", lambda t: ["sim", "--faults", "gps_degrade@10", "--duration", "1"], "needs a duration"),
    Case("sim-faults-inf-duration", lambda t: ["sim", "--faults", "gps_degrade@10:inf", "--duration", "1"], "bad fault entry"),
    Case("sim-speed-inf", lambda t: ["sim", "--speed", "inf", "--duration", "1"], "--speed"),
    Case("sim-duration-negative", lambda t: ["sim", "--duration", "-5"], "--duration"),
    Case("sim-home-lat-95", lambda t: ["sim", "--home", "95,0,0", "--duration", "1"], "home"),
    Case("sim-udp-0", lambda t: ["sim", "--udp", "0", "--duration", "1"], "--udp"),
    Case("sim-param-no-value", lambda t: ["sim", "--param", "X", "--duration", "1"], "NAME=VALUE"),
    Case("sim-busy-port", lambda t: ["sim", "--udp", (t / "port").read_text(), "--duration", "1"], "in use", _busy_port),
    Case("sim-px4-missing", lambda t: ["sim", "--px4", str(t / "px4"), "--duration", "1"], "px4"),
    # ------------------------------------------------------------------ execute (never connects)
    Case("execute-missing-dir", lambda t: ["execute", str(t / "nope"), "--connect-timeout", "0.5"], "not found|nope"),
    Case("execute-sortie-0", _house_file("--sortie 0"), "--sortie must be 1 or more", _house()),
    Case("execute-sortie-5", _house_file("--sortie 5"), "no sortie 5", _house()),
    Case("execute-waypoint-inside", EX, r"item \d+ \(NAV_WAYPOINT\) is (inside|0\.\d+ m from) the building", _house(_inside_house)),
    Case("execute-below-ground", EX, "below the ground", _house(_set(_wp, alt=-5.0))),
    Case("execute-null-latlon", EX, "is null", _house(_set(_wp, lat=None, lon=None))),
    Case("execute-5km-away", EX, r"item \d+|leg from", _house(_set(_wp, lat=lambda v: v + 0.05))),
    Case("execute-edited-hold", EX, r"differs from what `pnd-fly plan` checked", _house(_set(_wp, p1=30.0))),
    Case("execute-edited-heading", EX, r"differs from what", _house(_set(_wp, p4=lambda v: v + 90.0))),
    Case("execute-edited-rtl-to-land", EX, r"differs from what", _house(lambda d: d["sorties"][0]["items"][-1].__setitem__("command", 21))),
    Case("execute-unsigned", EX, "no integrity record", _house(lambda d: d.pop("integrity"))),
    Case("execute-edited-margin", EX, "changed since planning", _house(lambda d: d.__setitem__("margin_m", 0.5))),
    Case("execute-edited-launch", EX, "changed since planning", _house(lambda d: d.__setitem__("launch_lat_deg", d["launch_lat_deg"] + 1e-4))),
    Case("execute-mesh-swapped", EX, "not the mesh the path was checked against", _swap_mesh),
    Case("execute-mesh-outside", EX, "outside its folder", _vp_mesh_outside("../../etc/passwd")),
    Case("execute-mesh-absolute", EX, "outside its folder", _vp_mesh_outside("/etc/passwd")),
    Case("execute-mission-bad-json", EX, "invalid JSON", lambda t: (_house()(t), (t / "m" / "mission.json").write_text("{"))),
    Case("execute-mission-version", EX, "version", _house(lambda d: d.__setitem__("version", 99))),
    Case("execute-mission-extra-key", EX, "unknown key", _house(lambda d: d.__setitem__("extra", 1))),
    Case("execute-mission-seq-gap", EX, "seq", _house(lambda d: d["sorties"][0]["items"][3].__setitem__("seq", 99))),
    Case("execute-plan-file-differs", EX, "differs from mission.json", lambda t: (_house()(t), (t / "m" / "sortie_01.plan").write_text((t / "m" / "sortie_01.plan").read_text().replace('"command": 2000', '"command": 203', 1)))),
    Case("execute-frame-edited", EX, "frame 0 is not GLOBAL_RELATIVE_ALT", _house(lambda d: d["sorties"][0]["items"][0].__setitem__("frame", 0))),
    Case("execute-log-under-file", lambda t: [*EX(t), "--log", str(t / "f" / "x.jsonl")], "is a file", lambda t: (_house()(t), _write("f", "x")(t))),
    Case("execute-log-is-dir", lambda t: [*EX(t), "--log", str(t)], "is a folder", _house()),
    Case("execute-resume-missing", lambda t: [*EX(t), "--resume", str(t / "nope.jsonl")], "not found", _house()),
    Case("execute-resume-garbage", lambda t: [*EX(t), "--resume", str(t / "g.jsonl")], "not valid JSON|flight-log", lambda t: (_house()(t), _write("g.jsonl", "garbage\nmore\n")(t))),
    Case("execute-resume-other-mission", lambda t: [*EX(t), "--resume", str(t / "tower.jsonl")], "is not a log of", _house_log),
    Case("execute-bad-url", lambda t: [*EX(t)[:3], "bogus://x", "--connect-timeout", "0.5"], "unknown scheme", _house()),
    Case("execute-endurance-0", lambda t: [*EX(t), "--endurance", "0"], "must be > 0", _house()),
    Case("execute-capture-timeout-neg", lambda t: [*EX(t), "--capture-timeout", "-1"], "must be > 0", _house()),
    # ------------------------------------------------------------------ report
    Case("report-missing-log", lambda t: ["report", str(t / "nope.jsonl")], "not found"),
    Case("report-empty-log", lambda t: ["report", str(t / "e.jsonl")], "empty", _write("e.jsonl", "")),
    Case("report-wrong-format", lambda t: ["report", str(t / "e.jsonl")], "format|header", _write("e.jsonl", '{"type": "header", "format": "x", "version": 1}\n')),
    Case("report-a-folder", lambda t: ["report", str(t)], "folder"),
    Case("report-tolerance-negative", lambda t: ["report", str(t / "tower.jsonl"), "--tolerance", "-1"], "--tolerance", _house_log),
    Case("report-out-is-file", lambda t: ["report", str(t / "tower.jsonl"), "-o", str(t / "f")], "not a folder", lambda t: (_house_log(t), _write("f", "x")(t))),
    # ------------------------------------------------------------------ demo, examples
    Case("demo-faults-bogus", lambda t: ["demo", "-o", str(t / "d"), "--faults", "bogus"], "unknown fault"),
    Case("demo-speed-inf", lambda t: ["demo", "-o", str(t / "d"), "--speed", "inf"], "--speed"),
    Case("demo-out-under-file", lambda t: ["demo", "-o", str(t / "f" / "d")], "is a file", _write("f", "x")),
    Case("examples-out-is-file", lambda t: ["examples", "-o", str(t / "f")], "not a folder", _write("f", "x")),
    Case("examples-out-under-file", lambda t: ["examples", "-o", str(t / "f" / "x")], "is a file", _write("f", "x")),
    Case("geotag-no-photo-folder", lambda t: ["geotag", str(t / "nope"), str(t / "x.jsonl"), "-o", str(t / "o")], "not found"),
    Case("geotag-no-photos", lambda t: ["geotag", str(t / "p"), str(t / "x.jsonl"), "-o", str(t / "o")], "no JPEG", lambda t: (t / "p").mkdir()),
    Case("geotag-tolerance-negative", lambda t: ["geotag", str(t), str(t / "x.jsonl"), "--time-tolerance", "-1"], "--time-tolerance"),
    Case("geotag-out-and-in-place", lambda t: ["geotag", str(t), str(t / "x.jsonl"), "--in-place", "-o", str(t / "o")], "either --out or --in-place"),
    Case("unknown-command", lambda t: ["fly"], "invalid choice"),
]  # fmt: skip


def snapshot(root: Path) -> dict[str, tuple[int, int]]:
    return {
        str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
        for p in root.rglob("*")
        if not p.is_symlink()
    }


@pytest.fixture(scope="module", autouse=True)
def _warm() -> None:
    """Import the heavy libraries once, so each case is timed as a user's second call."""
    import trimesh  # noqa: F401

    from pnd_fly.mission.fly import executor, integrity  # noqa: F401
    from pnd_fly.mission.fly.flightplan import load_flight_plan

    load_flight_plan(HOUSE, 1)


def test_corpus_is_large_and_covers_every_command() -> None:
    from pnd_fly.cli import COMMANDS

    assert len(CASES) >= 60
    assert len({c.name for c in CASES}) == len(CASES)
    assert {c.name.split("-")[0] for c in CASES} >= set(COMMANDS)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_hostile_input(case: Case, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    keep = case.setup(tmp_path) if case.setup is not None else None
    argv = case.argv(tmp_path)
    before = snapshot(tmp_path)
    capsys.readouterr()
    t0 = time.perf_counter()
    try:
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = int(exc.code or 0)
    finally:
        if isinstance(keep, socket.socket):
            keep.close()
    elapsed = time.perf_counter() - t0
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2, (code, err)
    assert len(lines) == 1, err
    assert lines[0].startswith("pnd-fly"), lines
    import re

    assert re.search(case.expect, lines[0]), lines[0]
    assert "Traceback" not in err
    assert snapshot(tmp_path) == before, "files changed or left behind"
    assert elapsed < BOUND_S, elapsed
