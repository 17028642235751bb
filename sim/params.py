"""The PX4 parameters the simulated vehicle knows, with PX4's names, types and defaults.

Values travel in PARAM_VALUE.param_value as PX4 sends them: REAL32 as the float, INT32
"bytewise" (the int's four bytes reinterpreted as a float, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_
BYTEWISE), which is what MAVSDK expects from a PX4 autopilot.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

from pnd_fly.errors import InputError

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    is_int: bool
    doc: str


# Defaults are PX4's, except where the simulator needs a different one (marked "sim").
PARAM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("NAV_ACC_RAD", 10.0, False, "default waypoint acceptance radius (m)"),
    ParamSpec("NAV_MC_ALT_RAD", 0.8, False, "vertical acceptance radius (m)"),
    ParamSpec("NAV_DLL_ACT", 0, True, "data-link-loss action: 0 off, 1 hold, 2 RTL, 3 land"),
    ParamSpec("COM_DL_LOSS_T", 10.0, False, "data-link-loss timeout (s)"),
    ParamSpec("MIS_TAKEOFF_ALT", 2.5, False, "takeoff altitude when none is given (m)"),
    ParamSpec("MIS_YAW_ERR", 12.0, False, "yaw acceptance for waypoints with yaw (deg)"),
    ParamSpec("MIS_YAW_TMT", -1.0, False, "yaw acceptance timeout (s), -1 wait forever"),
    ParamSpec("RTL_RETURN_ALT", 30.0, False, "RTL return altitude above home (m), PX4 MC default"),
    ParamSpec("RTL_DESCEND_ALT", 10.0, False, "RTL loiter/descend altitude (m), PX4 MC default"),
    ParamSpec("RTL_LAND_DELAY", 0.0, False, "RTL delay before landing (s)"),
    ParamSpec("RTL_CONE_ANG", 45, True, "RTL cone half angle (deg), 0 = always climb"),
    ParamSpec("GF_ACTION", 2, True, "geofence action: 0 none, 1 warn, 2 hold, 3 RTL, 5 land"),
    ParamSpec("GF_MAX_HOR_DIST", 0.0, False, "geofence max horizontal distance (m), 0 off"),
    ParamSpec("GF_MAX_VER_DIST", 0.0, False, "geofence max height (m), 0 off"),
    ParamSpec("MPC_XY_CRUISE", 5.0, False, "mission cruise speed (m/s)"),
    ParamSpec("MPC_XY_VEL_MAX", 12.0, False, "max horizontal speed (m/s)"),
    ParamSpec("MPC_Z_V_AUTO_UP", 3.0, False, "auto climb speed (m/s)"),
    ParamSpec("MPC_Z_V_AUTO_DN", 1.5, False, "auto descent speed (m/s)"),
    ParamSpec("MPC_TKO_SPEED", 1.5, False, "takeoff climb speed (m/s)"),
    ParamSpec("MPC_LAND_SPEED", 0.7, False, "landing speed below MPC_LAND_ALT2 (m/s)"),
    ParamSpec("MPC_LAND_ALT2", 5.0, False, "height below which landing is slow (m)"),
    ParamSpec("MPC_ACC_HOR", 3.0, False, "max horizontal acceleration (m/s^2)"),
    ParamSpec("MPC_ACC_UP_MAX", 4.0, False, "max upward acceleration (m/s^2)"),
    ParamSpec("MPC_YAWRAUTO_MAX", 45.0, False, "auto yaw rate (deg/s)"),
    ParamSpec("COM_DISARM_LAND", 2.0, False, "disarm after landing (s)"),
    ParamSpec("COM_DISARM_PRFLT", 10.0, False, "disarm when armed but not taking off (s)"),
    ParamSpec("COM_LOW_BAT_ACT", 3, True, "sim: 3 = RTL at critical, land at emergency"),
    ParamSpec("BAT_LOW_THR", 0.15, False, "low battery warning level (fraction)"),
    ParamSpec("BAT_CRIT_THR", 0.07, False, "critical battery level (fraction)"),
    ParamSpec("BAT_EMERGEN_THR", 0.05, False, "emergency battery level (fraction)"),
    ParamSpec("BAT1_N_CELLS", 4, True, "battery cells"),
    ParamSpec("BAT1_CAPACITY", 5000.0, False, "sim: battery capacity (mAh)"),
    ParamSpec("BAT1_V_CHARGED", 4.05, False, "cell voltage when full (V)"),
    ParamSpec("BAT1_V_EMPTY", 3.6, False, "cell voltage when empty (V)"),
    ParamSpec("SIM_HOVER_CUR", 15.0, False, "sim: hover current (A); 5000 mAh / 15 A = 20 min"),
    ParamSpec("TRIG_MODE", 4, True, "sim: camera trigger mode (>0: captures are reported)"),
    ParamSpec("TRIG_INTERFACE", 3, True, "camera trigger interface (3 = MAVLink)"),
    ParamSpec("MAV_SYS_ID", 1, True, "system id"),
    ParamSpec("SYS_AUTOSTART", 10040, True, "airframe (SIH quadrotor)"),
    ParamSpec("COM_RC_IN_MODE", 1, True, "RC input: 1 = joystick only (no RC)"),
    ParamSpec("COM_ARM_WO_GPS", 0, True, "allow arming without GPS"),
    ParamSpec("LNDMC_ALT_MAX", -1.0, False, "max flight altitude (m), -1 off (not enforced)"),
    ParamSpec("RTL_TYPE", 0, True, "RTL type (only 0, return to home, is simulated)"),
    ParamSpec("NAV_RCL_ACT", 2, True, "RC-loss action (no RC in the sim: unused)"),
    ParamSpec("MPC_Z_VEL_MAX_UP", 3.0, False, "max climb speed (m/s, not enforced)"),
    ParamSpec("MPC_Z_VEL_MAX_DN", 1.5, False, "max descent speed (m/s, not enforced)"),
    ParamSpec("MNT_MODE_IN", 4, True, "gimbal input: 4 = MAVLink gimbal protocol v2"),
    ParamSpec("MIS_MNT_YAW_CTL", 0, True, "mission gimbal yaw control"),
    ParamSpec("CAM_CAP_FBACK", 0, True, "camera capture feedback"),
)

_SPECS_BY_NAME = {p.name: p for p in PARAM_SPECS}


def encode_value(value: float, is_int: bool) -> float:
    """Value -> PARAM_VALUE.param_value as PX4 sends it (INT32 bytewise)."""
    if is_int:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


def decode_value(raw: float, param_type: int, is_int: bool) -> float:
    """PARAM_SET.param_value -> value (INT32 types are bytewise-encoded)."""
    if is_int or param_type in (1, 2, 3, 4, 5, 6):
        return float(struct.unpack("<i", struct.pack("<f", raw))[0])
    return float(raw)


class ParamStore:
    """Current parameter values, in PARAM_SPECS order (index = PARAM_VALUE.param_index)."""

    def __init__(self, overrides: Mapping[str, float] | None = None) -> None:
        self._values = {p.name: float(p.default) for p in PARAM_SPECS}
        for name, value in (overrides or {}).items():
            if name not in self._values:
                raise InputError(f"unknown simulator parameter {name!r}")
            self._values[name] = float(value)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __contains__(self, name: object) -> bool:
        return name in self._values

    def __len__(self) -> int:
        return len(self._values)

    def set(self, name: str, value: float) -> bool:
        """Set a known parameter; False for an unknown name."""
        if name not in self._values:
            return False
        spec = _SPECS_BY_NAME[name]
        self._values[name] = float(round(value)) if spec.is_int else float(value)
        return True

    def index(self, name: str) -> int:
        return list(self._values).index(name)

    def name_at(self, index: int) -> str | None:
        names = list(self._values)
        return names[index] if 0 <= index < len(names) else None

    def spec(self, name: str) -> ParamSpec:
        return _SPECS_BY_NAME[name]

    def items(self) -> Iterator[tuple[str, float]]:
        return iter(self._values.items())
