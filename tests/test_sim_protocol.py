"""pymavlink-level tests of the simulated vehicle: mission protocol edge cases, commands,
modes, parameters (the vehicle runs in a background thread, the test is the ground station)."""

from __future__ import annotations

import math
import socket
import struct
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from pnd_fly.sim import SimConfig, SimThread, start_sim_thread
from pnd_fly.sim.modes import custom_mode_from_mode, mode_from_custom_mode

HOME = (47.0707, 15.4395, 353.0)


class RawGcs:
    """A minimal ground station on a UDP port, speaking pymavlink."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = int(self.sock.getsockname()[1])
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.peer: tuple[str, int] | None = None

    def recv(self, timeout_s: float = 2.0) -> Iterator[Any]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            self.peer = addr
            yield from self.parser.parse_buffer(data) or []

    def wait(
        self, mtype: str, cond: Callable[[Any], bool] = lambda m: True, timeout_s: float = 3.0
    ) -> Any:
        for m in self.recv(timeout_s):
            if m.get_type() == mtype and cond(m):
                return m
        raise AssertionError(f"no {mtype} within {timeout_s} s")

    def send(self, msg: Any) -> None:
        assert self.peer is not None
        self.sock.sendto(msg.pack(self.mav), self.peer)

    def command(self, cmd: int, *params: float, comp: int = 1) -> int:
        p = [*params] + [0.0] * (7 - len(params))
        self.send(self.mav.command_long_encode(1, comp, cmd, 0, *p))
        return int(self.wait("COMMAND_ACK", lambda m: m.command == cmd).result)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def gcs_sim() -> Iterator[tuple[RawGcs, SimThread]]:
    gcs = RawGcs()
    sim = start_sim_thread(SimConfig(gcs_port=gcs.port, speed=20, seed=5, home=HOME))
    try:
        gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1)
        yield gcs, sim
    finally:
        sim.stop()
        gcs.close()


def item(
    seq: int, command: int = 16, frame: int = 3, lat: float = 47.0708, z: float = 10.0, mt: int = 0
) -> Any:
    m = mavlink.MAVLink(None)
    return m.mission_item_int_encode(
        1, 1, seq, frame, command, 0, 1, 0.0, 1.0, 0.0, float("nan"),
        round(lat * 1e7), round(HOME[1] * 1e7), z, mt,
    )  # fmt: skip


def test_heartbeat_is_px4_quadrotor_with_custom_mode(gcs_sim: tuple[RawGcs, SimThread]) -> None:
    gcs, _ = gcs_sim
    hb = gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1)
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert mode_from_custom_mode(hb.custom_mode) == (4, 3)  # AUTO.LOITER (hold)
    cam = gcs.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 100)
    assert cam.type == mavlink.MAV_TYPE_CAMERA


def test_custom_mode_encoding() -> None:
    assert custom_mode_from_mode((4, 4)) == (4 << 16) | (4 << 24)
    assert mode_from_custom_mode(custom_mode_from_mode((3, 0))) == (3, 0)


def test_upload_out_of_order_and_duplicate_items_are_re_requested(
    gcs_sim: tuple[RawGcs, SimThread],
) -> None:
    gcs, sim = gcs_sim
    gcs.send(gcs.mav.mission_count_encode(1, 1, 3, 0))
    assert gcs.wait("MISSION_REQUEST_INT").seq == 0
    gcs.send(item(1))  # out of order: the vehicle asks for 0 again
    assert gcs.wait("MISSION_REQUEST_INT").seq == 0
    gcs.send(item(0))
    assert gcs.wait("MISSION_REQUEST_INT").seq == 1
    gcs.send(item(0))  # duplicate
    assert gcs.wait("MISSION_REQUEST_INT").seq == 1
    gcs.send(item(1))
    assert gcs.wait("MISSION_REQUEST_INT").seq == 2
    gcs.send(item(2, command=20, frame=2, lat=0, z=0))
    ack = gcs.wait("MISSION_ACK")
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    assert [it.command for it in sim.call(lambda v: v.ap.items)] == [16, 16, 20]


def test_missing_item_is_requested_again_after_timeout(gcs_sim: tuple[RawGcs, SimThread]) -> None:
    gcs, _ = gcs_sim
    gcs.send(gcs.mav.mission_count_encode(1, 1, 1, 0))
    t0 = time.monotonic()
    assert gcs.wait("MISSION_REQUEST_INT").seq == 0
    # say nothing: the request is repeated
    assert gcs.wait("MISSION_REQUEST_INT").seq == 0
    assert time.monotonic() - t0 > 0.3
    gcs.send(item(0))
    assert gcs.wait("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED


def test_download_with_float_requests_and_invalid_sequence(
    gcs_sim: tuple[RawGcs, SimThread],
) -> None:
    gcs, _ = gcs_sim
    gcs.send(gcs.mav.mission_count_encode(1, 1, 2, 0))
    gcs.wait("MISSION_REQUEST_INT")
    gcs.send(item(0, lat=47.07085))
    gcs.wait("MISSION_REQUEST_INT")
    gcs.send(item(1, command=21, z=0.0))
    gcs.wait("MISSION_ACK")
    gcs.send(gcs.mav.mission_request_list_encode(1, 1, 0))
    assert gcs.wait("MISSION_COUNT").count == 2
    gcs.send(gcs.mav.mission_request_encode(1, 1, 0, 0))
    it = gcs.wait("MISSION_ITEM")  # float request -> float item
    assert it.x == pytest.approx(47.07085, abs=1e-6)
    gcs.send(gcs.mav.mission_request_int_encode(1, 1, 1, 0))
    assert gcs.wait("MISSION_ITEM_INT").command == 21
    gcs.send(gcs.mav.mission_request_int_encode(1, 1, 5, 0))
    assert gcs.wait("MISSION_ACK").type == mavlink.MAV_MISSION_INVALID_SEQUENCE
    gcs.send(gcs.mav.mission_ack_encode(1, 1, 0, 0))


def test_unsupported_command_rejected_and_clear_all(gcs_sim: tuple[RawGcs, SimThread]) -> None:
    gcs, sim = gcs_sim
    gcs.send(gcs.mav.mission_count_encode(1, 1, 1, 0))
    gcs.wait("MISSION_REQUEST_INT")
    gcs.send(item(0, command=31000))
    assert gcs.wait("MISSION_ACK").type == mavlink.MAV_MISSION_UNSUPPORTED
    gcs.send(gcs.mav.mission_count_encode(1, 1, 1, 0))
    gcs.wait("MISSION_REQUEST_INT")
    gcs.send(item(0))
    assert gcs.wait("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    gcs.send(gcs.mav.mission_clear_all_encode(1, 1, 0))
    assert gcs.wait("MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    assert sim.call(lambda v: v.ap.items) == ()
    gcs.send(gcs.mav.mission_request_list_encode(1, 1, 0))
    assert gcs.wait("MISSION_COUNT").count == 0


def test_fence_upload_is_kept_apart(gcs_sim: tuple[RawGcs, SimThread]) -> None:
    gcs, sim = gcs_sim
    gcs.send(gcs.mav.mission_count_encode(1, 1, 1, 1))
    assert gcs.wait("MISSION_REQUEST_INT").mission_type == 1
    gcs.send(item(0, command=5003, mt=1))
    ack = gcs.wait("MISSION_ACK")
    assert (ack.type, ack.mission_type) == (0, 1)
    assert sim.call(lambda v: v.ap.items) == ()


def test_mode_commands_and_mission_current(gcs_sim: tuple[RawGcs, SimThread]) -> None:
    gcs, _ = gcs_sim
    # no mission: switching to MISSION is denied
    r = gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 4)
    assert r == mavlink.MAV_RESULT_DENIED
    gcs.send(gcs.mav.mission_count_encode(1, 1, 2, 0))
    gcs.wait("MISSION_REQUEST_INT")
    gcs.send(item(0))
    gcs.wait("MISSION_REQUEST_INT")
    gcs.send(item(1))
    gcs.wait("MISSION_ACK")
    gcs.send(gcs.mav.mission_set_current_encode(1, 1, 1))
    assert gcs.wait("MISSION_CURRENT", lambda m: m.seq == 1).total == 2
    assert gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 4) == mavlink.MAV_RESULT_ACCEPTED
    hb = gcs.wait(
        "HEARTBEAT",
        lambda m: m.get_srcComponent() == 1 and mode_from_custom_mode(m.custom_mode) == (4, 4),
    )
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3) == mavlink.MAV_RESULT_ACCEPTED
    assert gcs.command(31999) == mavlink.MAV_RESULT_UNSUPPORTED
    # request AUTOPILOT_VERSION as MAVSDK does
    gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
    av = gcs.wait("AUTOPILOT_VERSION")
    assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT


def test_parameters_bytewise_int_and_float(gcs_sim: tuple[RawGcs, SimThread]) -> None:
    gcs, sim = gcs_sim
    gcs.send(gcs.mav.param_request_read_encode(1, 1, b"NAV_ACC_RAD", -1))
    pv = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "NAV_ACC_RAD")
    assert pv.param_value == pytest.approx(10.0) and pv.param_type == 9
    gcs.send(gcs.mav.param_request_read_encode(1, 1, b"RTL_CONE_ANG", -1))
    pv = gcs.wait("PARAM_VALUE", lambda m: m.param_id == "RTL_CONE_ANG")
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 45
    raw = struct.unpack("<f", struct.pack("<i", 2))[0]
    gcs.send(gcs.mav.param_set_encode(1, 1, b"NAV_DLL_ACT", raw, 6))
    gcs.wait("PARAM_VALUE", lambda m: m.param_id == "NAV_DLL_ACT")
    assert sim.call(lambda v: v.params["NAV_DLL_ACT"]) == 2
    gcs.send(gcs.mav.param_request_list_encode(1, 1))
    names = {m.param_id for m in gcs.recv(1.0) if m.get_type() == "PARAM_VALUE"}
    assert {
        "MIS_TAKEOFF_ALT",
        "RTL_RETURN_ALT",
        "GF_MAX_HOR_DIST",
        "MPC_XY_CRUISE",
        "BAT_LOW_THR",
    } <= names


def test_telemetry_rates_wall_clock(gcs_sim: tuple[RawGcs, SimThread]) -> None:
    gcs, _ = gcs_sim
    counts: dict[str, int] = {}
    t0 = time.monotonic()
    for m in gcs.recv(1.0):
        counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    dt = time.monotonic() - t0
    assert counts.get("GLOBAL_POSITION_INT", 0) / dt >= 5
    assert counts.get("SIM_STATE", 0) / dt >= 5
    for name in (
        "SYS_STATUS",
        "BATTERY_STATUS",
        "HOME_POSITION",
        "EXTENDED_SYS_STATE",
        "GPS_RAW_INT",
        "ATTITUDE",
    ):
        assert counts.get(name, 0) >= 1, name


def test_camera_answers_requests_and_capture(gcs_sim: tuple[RawGcs, SimThread]) -> None:
    gcs, sim = gcs_sim
    assert gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 259, comp=100) == 0
    info = gcs.wait("CAMERA_INFORMATION")
    assert info.flags & 2 and info.get_srcComponent() == 100
    assert gcs.command(mavlink.MAV_CMD_IMAGE_START_CAPTURE, 0, 0, 1, 0, comp=100) == 0
    cap = gcs.wait("CAMERA_IMAGE_CAPTURED")
    assert cap.capture_result == 1 and cap.get_srcComponent() == 100
    assert math.isclose(cap.lat * 1e-7, HOME[0], abs_tol=1e-4)
    assert len(sim.captures) == 1
