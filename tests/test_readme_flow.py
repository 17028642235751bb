"""The README's user flow, run line by line as written, in an empty folder (a fresh clone's
view): with the built-in simulator, and with PX4 SITL (`--px4 DIR` added to the `pnd-fly sim`
line) when PND_FLY_PX4_DIR is set. The only changes: the UDP port 14540 becomes a free one (other
work on this machine may hold 14540), `<time>` and `LOG` become the flight log just written,
and `kill %1` signals the background simulator. Every line must succeed."""

from __future__ import annotations

import json
import os
import random
import shlex
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from pnd_fly.commands.sim import EXAMPLE_HOME
from pnd_fly.mission.fly.connection import free_udp_port
from pnd_fly.mission.fly.preflight import distance_m
from pnd_fly.sim.px4 import px4_dir_from_env, running_px4

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def readme_flow() -> list[str]:
    """The command lines of the code block under '## The user's flow' (comments removed)."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## The user's flow", 1)[1]
    block = section.split("```", 2)[1]
    lines = []
    for raw in block.strip().splitlines():
        line = raw.split("  #", 1)[0].strip()
        if line:
            lines.append(line)
    return lines


def test_readme_flow_block_is_the_flow() -> None:
    lines = readme_flow()
    assert lines[0].startswith("pnd-fly examples") and lines[-1] == "kill %1"
    assert sum(line.endswith("&") for line in lines) == 1
    assert all(line.startswith("pnd-fly ") for line in lines[:-1])


def test_default_home_is_the_example_launch_point() -> None:
    """`pnd-fly sim` without --home/--mission fits the shipped example house plan."""
    m = json.loads((ROOT / "missions" / "house" / "mission.json").read_text())
    offset = distance_m(EXAMPLE_HOME[0], EXAMPLE_HOME[1], m["launch_lat_deg"], m["launch_lon_deg"])
    assert offset < 5.0, f"EXAMPLE_HOME is {offset:.1f} m from missions/house's launch point"


def started(sim: subprocess.Popen[str]) -> str:
    """Output of a background `pnd-fly sim` up to its line saying where it is and how."""
    assert sim.stdout is not None
    seen = []
    while len(seen) < 100:
        line = sim.stdout.readline()
        if not line:
            break
        seen.append(line)
        if line.startswith("pnd-fly sim: "):
            return "".join(seen)
    raise AssertionError("the simulator did not start:\n" + "".join(seen))


def run_flow(tmp_path: Path, port: int, px4_dir: Path | None) -> list[str]:
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}
    background: subprocess.Popen[str] | None = None
    outputs: list[str] = []
    log: Path | None = None
    try:
        for line in readme_flow():
            if line == "kill %1":
                assert background is not None and background.poll() is None, "simulator died"
                background.send_signal(signal.SIGTERM)
                out, _ = background.communicate(timeout=60)
                outputs.append(out)
                assert background.returncode == 128 + signal.SIGTERM, out
                continue
            words = shlex.split(line.replace("14540", str(port)))
            if "<time>" in line or "LOG" in words:
                logs = sorted((tmp_path / "missions" / "house" / "logs").glob("sortie_01_*Z.jsonl"))
                assert logs, "no flight log written"
                log = logs[-1]
                words = [
                    str(log.relative_to(tmp_path)) if "<time>" in w or w == "LOG" else w
                    for w in words
                ]
            if words[-1] == "&":
                words = words[:-1]
                if px4_dir is not None:
                    words[2:2] = ["--px4", str(px4_dir)]
                background = subprocess.Popen(
                    words, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT, text=True,
                )  # fmt: skip
                outputs.append(started(background))
                continue
            res = subprocess.run(
                words, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900
            )
            outputs.append(res.stdout + res.stderr)
            # `execute` exits 1 when viewpoints remain and prints the --resume command: the
            # flow's next `--resume LOG` line is for exactly that (checked by the caller)
            partial = "--all" in words and res.returncode == 1 and "remain: " in res.stdout
            if not partial:
                assert res.returncode == 0, f"`{line}` exited {res.returncode}:\n{outputs[-1]}"
    finally:
        if background is not None and background.poll() is None:
            background.kill()
            background.wait(10)
    return outputs


def assert_all_captured(tmp_path: Path, outputs: list[str]) -> None:
    """After `--all` and `--resume LOG`, the flight log holds a photo of every viewpoint."""
    from pnd_fly.mission.fly.flightlog import read_flight_log
    from pnd_fly.mission.missionfile import Mission

    mission = Mission.load(tmp_path / "missions" / "house" / "mission.json")
    planned = {i for s in mission.sorties for i in s.viewpoint_ids}
    logs = sorted((tmp_path / "missions" / "house" / "logs").glob("sortie_01_*Z.jsonl"))
    captured = read_flight_log(logs[-1]).captured_ids()
    assert captured == planned, (sorted(planned - captured), outputs[4], outputs[6])


def assert_plan_is_the_shipped_one(tmp_path: Path) -> None:
    """The flow's `pnd-fly examples` + `pnd-fly plan` give the shipped missions/house: same
    mesh, same items, same launch point and georef (mission.json's integrity digests)."""
    flown = json.loads((tmp_path / "missions" / "house" / "mission.json").read_text())
    shipped = json.loads((ROOT / "missions" / "house" / "mission.json").read_text())
    assert flown["integrity"] == shipped["integrity"]


@pytest.mark.slow
def test_readme_flow_with_the_builtin_simulator(tmp_path: Path) -> None:
    outputs = run_flow(tmp_path, free_udp_port(), None)
    assert_plan_is_the_shipped_one(tmp_path)
    assert "launch point of missions/house" in outputs[2]
    dry = outputs[3]
    assert "dry_run" in dry and "preflight home: ok" in dry, dry
    assert "report:" in outputs[5]
    assert_all_captured(tmp_path, outputs)


@pytest.mark.px4
@pytest.mark.slow
def test_readme_flow_with_px4_sitl(tmp_path: Path) -> None:
    px4_dir = px4_dir_from_env()
    if px4_dir is None:
        pytest.skip("PND_FLY_PX4_DIR not set")
    instance = random.choice([i for i in range(1, 10) if running_px4(i) is None])
    outputs = run_flow(tmp_path, 14540 + instance, px4_dir)
    assert "PX4 SITL" in outputs[2] and "launch point of missions/house" in outputs[2]
    assert "preflight home: ok" in outputs[3], outputs[3]
    assert_all_captured(tmp_path, outputs)
    assert running_px4(instance) is None, "PX4 still running after `kill %1`"


def test_home_refusal_names_the_command_that_fixes_it(tmp_path: Path) -> None:
    """A vehicle 60 m from the plan's launch point: `execute` refuses, and says how to start
    the simulator where the plan starts; that command then passes the check."""
    import shutil

    shutil.copytree(ROOT / "missions" / "house", tmp_path / "house")
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}"}
    port = free_udp_port()
    far = f"{EXAMPLE_HOME[0] + 0.0005:.7f},{EXAMPLE_HOME[1]:.7f},353"
    execute = ["pnd-fly", "execute", "house", "--udp", f":{port}", "--dry-run", "--no-progress"]
    for home_args, want_rc in ((["--home", far], 3), (["--mission", "house"], 0)):
        sim = subprocess.Popen(
            ["pnd-fly", "sim", "--udp", str(port), *home_args], cwd=tmp_path, env=env,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        try:
            started(sim)
            res = subprocess.run(
                execute, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
            )
        finally:
            sim.send_signal(signal.SIGTERM)
            sim.communicate(timeout=30)
        assert res.returncode == want_rc, res
        if want_rc:
            assert "m from the planned launch point" in res.stderr
            assert "`pnd-fly sim --mission house`" in res.stderr, res.stderr
