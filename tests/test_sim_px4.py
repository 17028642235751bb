"""The PX4 SITL side: the stand-alone camera (no PX4 needed), the CLI, and the launcher
against a real PX4 build (marked px4, skipped unless PND_FLY_PX4_DIR is set)."""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from pnd_fly.errors import InputError
from pnd_fly.sim.camera import Px4Camera
from pnd_fly.sim.px4 import Px4Config, Px4Sitl, check_px4_dir

HOME = (47.0707, 15.4395, 353.0)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def test_px4_camera_answers_capture_with_px4_position() -> None:
    port = free_udp_port()
    cam = Px4Camera(port)
    await cam.start()
    try:
        loop = asyncio.get_running_loop()
        got: asyncio.Queue[object] = asyncio.Queue()
        parser = mavlink.MAVLink(None)

        class P(asyncio.DatagramProtocol):
            def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
                for m in parser.parse_buffer(data) or []:
                    got.put_nowait(m)

        transport, _ = await loop.create_datagram_endpoint(P, remote_addr=("127.0.0.1", port))
        px4 = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        gpi = px4.global_position_int_encode(
            1000, 470708000, 154396000, 373000, 20000, 0, 0, 0, 9000
        )
        transport.sendto(gpi.pack(px4))
        cmd = px4.command_long_encode(
            1, 100, mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 0, 1, 1, 0, 0, 0
        )
        await asyncio.sleep(0.05)
        transport.sendto(cmd.pack(px4))

        async def first(kind: str) -> object:
            while True:
                m = await got.get()
                if m.get_type() == kind:  # type: ignore[attr-defined]
                    return m

        ack = await asyncio.wait_for(first("COMMAND_ACK"), 3.0)
        assert ack.result == 0  # type: ignore[attr-defined]
        cap = await asyncio.wait_for(first("CAMERA_IMAGE_CAPTURED"), 3.0)
        assert cap.lat == 470708000 and cap.relative_alt == 20000  # type: ignore[attr-defined]
        assert cap.get_srcComponent() == 100  # type: ignore[attr-defined]
        transport.close()
    finally:
        await cam.stop()


def test_check_px4_dir_rejects_non_build(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="no PX4 SITL build"):
        check_px4_dir(tmp_path)


def test_px4_environment() -> None:
    env = Px4Sitl(
        Px4Config(Path("/nonexistent"), HOME, speed=5, params={"NAV_ACC_RAD": 2})
    ).environment()
    assert env["PX4_HOME_LAT"].startswith("47.0707") and env["PX4_SIM_SPEED_FACTOR"] == "5"
    assert env["PX4_PARAM_TRIG_MODE"] == "4" and env["PX4_PARAM_NAV_ACC_RAD"] == "2"
    assert env["PX4_SIM_MODEL"] == "sihsim_quadx"


def test_cli_runs_and_rejects_bad_input() -> None:
    from pnd_fly.commands import sim as cmd

    parser = argparse.ArgumentParser()
    cmd.add_arguments(parser)
    port = free_udp_port()
    args = parser.parse_args(
        ["--udp", str(port), "--duration", "0.3", "--speed", "30", "--seed", "2"]
    )
    assert cmd.run(args) == 0
    for bad in (
        ["--home", "1,2"],
        ["--faults", "bogus@1"],
        ["--param", "FOO=1"],
        ["--wind", "x,1"],
    ):
        with pytest.raises(InputError):
            cmd.run(parser.parse_args(["--udp", str(port), "--duration", "0.1", *bad]))


@pytest.mark.px4
async def test_px4_sitl_boots_and_mavsdk_connects() -> None:
    px4_dir = os.environ.get("PND_FLY_PX4_DIR")
    if not px4_dir:
        pytest.skip("PND_FLY_PX4_DIR not set")
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    sitl = Px4Sitl(Px4Config(Path(px4_dir), HOME, speed=5))
    sitl.start()
    try:
        await asyncio.to_thread(sitl.wait_ready, 90.0)
        drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        await drone.add_any_connection("udpin://0.0.0.0:14540")
        assert await drone.first_autopilot(timeout_s=20.0) is not None
    finally:
        sitl.stop()
