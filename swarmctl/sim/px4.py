"""PX4 facts the simulator reproduces, in one place: mode numbers, HEARTBEAT flags, SYS_STATUS bits, parameters,
stream rates and the AUTOPILOT_VERSION a ground station sees.

Every number here was read from real PX4 SITL (main, v1.18-dev, SIH quadrotor) talking to MAVSDK; see the
recordings in ``shared/px4`` (trace sections 0-2) and PX4's own parameter defaults.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import development as mavlink

__all__ = [
    "DEFAULT_STREAM_RATES_HZ",
    "PARAM_SPECS",
    "ParamSpec",
    "Px4Mode",
    "base_mode_for",
    "custom_mode_for",
    "decode_param_value",
    "encode_param_value",
    "mode_from_custom",
]

MAV = mavlink


class Px4Mode(enum.Enum):
    """PX4 navigation modes as (main_mode, sub_mode) of the custom mode; names as MAVSDK shows them."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    MISSION = (4, 4)
    HOLD = (4, 3)  # AUTO.LOITER
    TAKEOFF = (4, 2)
    LAND = (4, 6)
    RETURN_TO_LAUNCH = (4, 5)  # AUTO.RTL
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def main_mode(self) -> int:
        return self.value[0]

    @property
    def sub_mode(self) -> int:
        return self.value[1]

    @property
    def is_auto(self) -> bool:
        return self.main_mode == 4


# CURRENT_MODE.standard_mode as PX4 reports it (trace section 4); 0 = no standard mode.
STANDARD_MODE = {
    Px4Mode.TAKEOFF: 8,
    Px4Mode.LAND: 7,
    Px4Mode.RETURN_TO_LAUNCH: 5,
}

_MODES_BY_CUSTOM = {(m.main_mode, m.sub_mode): m for m in Px4Mode}


def custom_mode_for(mode: Px4Mode) -> int:
    """HEARTBEAT.custom_mode: sub_mode << 24 | main_mode << 16 (AUTO.LOITER = 50593792)."""
    return (mode.sub_mode << 24) | (mode.main_mode << 16)


def mode_from_custom(main_mode: int, sub_mode: int) -> Px4Mode | None:
    """The mode a DO_SET_MODE(main, sub) asks for; PX4 reads POSCTL/OFFBOARD/... ignoring their sub mode."""
    if main_mode == 4:
        return _MODES_BY_CUSTOM.get((4, sub_mode if sub_mode > 0 else 4))
    return _MODES_BY_CUSTOM.get((main_mode, 0))


def base_mode_for(mode: Px4Mode, armed: bool) -> int:
    """HEARTBEAT.base_mode as PX4 fills it: 29 (AUTO disarmed), 157 (AUTO armed), 145 (OFFBOARD armed)."""
    flags: int = MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MAV.MAV_MODE_FLAG_STABILIZE_ENABLED
    if mode.is_auto:
        flags |= MAV.MAV_MODE_FLAG_GUIDED_ENABLED | MAV.MAV_MODE_FLAG_AUTO_ENABLED
    elif mode in (Px4Mode.MANUAL, Px4Mode.ALTCTL, Px4Mode.POSCTL, Px4Mode.STABILIZED):
        flags |= MAV.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if armed:
        flags |= MAV.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


# SYS_STATUS sensor words as PX4 SITL sends them (trace, SYS_STATUS transitions).
SENSORS_PRESENT_BOOT = 50348047  # no GPS yet: MAVSDK's global/local position health stays false
SENSORS_ENABLED_BOOT = 50413583
SENSORS_HEALTH_BOOT = 52463679  # no PREARM_CHECK bit: not armable
SENSORS_PRESENT_READY = 50348079
SENSORS_ENABLED_READY = 50413615
SENSORS_HEALTH_READY = 320915519  # includes MAV_SYS_STATUS_PREARM_CHECK: MAVSDK's is_armable
assert SENSORS_HEALTH_READY & MAV.MAV_SYS_STATUS_PREARM_CHECK
assert not SENSORS_HEALTH_BOOT & MAV.MAV_SYS_STATUS_PREARM_CHECK

# AUTOPILOT_VERSION of the recorded PX4 (1.18.0 dev) except the FTP bit: we do not serve MAVLink FTP, and a
# ground station that sees the bit may try it (component metadata, parameter download).
PX4_CAPABILITIES = 59647 & ~MAV.MAV_PROTOCOL_CAPABILITY_FTP
assert PX4_CAPABILITIES & MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2
assert PX4_CAPABILITIES & MAV.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
PX4_FLIGHT_SW_VERSION = 17956864
PX4_OS_SW_VERSION = 101854463
PX4_CUSTOM_VERSION = [0, 0, 0, 111, 59, 62, 231, 2]
PX4_UID_BASE = 5283920058631409231


@dataclass(frozen=True)
class ParamSpec:
    """One PX4 parameter: MAV_PARAM_TYPE and PX4's default."""

    name: str
    param_type: int
    default: float


_F = MAV.MAV_PARAM_TYPE_REAL32
_I = MAV.MAV_PARAM_TYPE_INT32

PARAM_SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("COM_DISARM_LAND", _F, 2.0),
    ParamSpec("COM_DISARM_PRFLT", _F, 10.0),
    ParamSpec("COM_DL_LOSS_T", _I, 10),
    ParamSpec("COM_OBL_RC_ACT", _I, 0),
    ParamSpec("COM_OF_LOSS_T", _F, 1.0),
    ParamSpec("MAV_SYS_ID", _I, 1),
    ParamSpec("MIS_TAKEOFF_ALT", _F, 2.5),
    ParamSpec("MPC_ACC_DOWN_MAX", _F, 3.0),
    ParamSpec("MPC_ACC_HOR", _F, 3.0),
    ParamSpec("MPC_ACC_UP_MAX", _F, 4.0),
    ParamSpec("MPC_LAND_ALT1", _F, 10.0),
    ParamSpec("MPC_LAND_ALT2", _F, 5.0),
    ParamSpec("MPC_LAND_SPEED", _F, 0.7),
    ParamSpec("MPC_TILTMAX_AIR", _F, 45.0),
    ParamSpec("MPC_TKO_SPEED", _F, 1.5),
    ParamSpec("MPC_XY_CRUISE", _F, 5.0),
    ParamSpec("MPC_XY_VEL_D_ACC", _F, 0.2),
    ParamSpec("MPC_XY_VEL_I_ACC", _F, 0.4),
    ParamSpec("MPC_XY_VEL_MAX", _F, 12.0),
    ParamSpec("MPC_XY_VEL_P_ACC", _F, 1.8),
    ParamSpec("MPC_YAWRAUTO_MAX", _F, 45.0),
    ParamSpec("MPC_Z_VEL_D_ACC", _F, 0.0),
    ParamSpec("MPC_Z_VEL_I_ACC", _F, 2.0),
    ParamSpec("MPC_Z_VEL_MAX_DN", _F, 1.5),
    ParamSpec("MPC_Z_VEL_MAX_UP", _F, 3.0),
    ParamSpec("MPC_Z_VEL_P_ACC", _F, 4.0),
    ParamSpec("MPC_Z_V_AUTO_DN", _F, 1.5),
    ParamSpec("MPC_Z_V_AUTO_UP", _F, 3.0),
    ParamSpec("NAV_DLL_ACT", _I, 0),
    ParamSpec("RTL_CONE_ANG", _I, 45),
    ParamSpec("RTL_DESCEND_ALT", _F, 30.0),
    ParamSpec("RTL_RETURN_ALT", _F, 60.0),
)
PARAM_INDEX = {spec.name: i for i, spec in enumerate(PARAM_SPECS)}
PARAMS_BY_NAME = {spec.name: spec for spec in PARAM_SPECS}


def encode_param_value(value: float, param_type: int) -> float:
    """PARAM_VALUE.param_value: PX4 encodes integer parameters bytewise into the float (PARAM_ENCODE_BYTEWISE)."""
    if param_type == _I:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


def decode_param_value(raw: float, param_type: int) -> float:
    """The inverse of :func:`encode_param_value` for a PARAM_SET."""
    if param_type in (
        _I,
        MAV.MAV_PARAM_TYPE_UINT32,
        MAV.MAV_PARAM_TYPE_INT16,
        MAV.MAV_PARAM_TYPE_INT8,
        MAV.MAV_PARAM_TYPE_UINT16,
        MAV.MAV_PARAM_TYPE_UINT8,
    ):
        return float(struct.unpack("<i", struct.pack("<f", raw))[0])
    return float(raw)


# Message rates of PX4's onboard (API) link after MAVSDK's requests (trace section 2, nominal values; SIH ran at
# ~0.92x real time). Streams PX4 sends that no ground-station feature we support reads are left out (HIGHRES_IMU,
# ODOMETRY, SERVO_OUTPUT_RAW, TIMESYNC, DISTANCE_SENSOR, ...).
DEFAULT_STREAM_RATES_HZ: dict[int, float] = {
    MAV.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    MAV.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    MAV.MAVLINK_MSG_ID_ATTITUDE: 100.0,
    MAV.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    MAV.MAVLINK_MSG_ID_GPS_RAW_INT: 8.0,
    MAV.MAVLINK_MSG_ID_ALTITUDE: 10.0,
    MAV.MAVLINK_MSG_ID_VFR_HUD: 10.0,
    MAV.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    MAV.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    MAV.MAVLINK_MSG_ID_CURRENT_MODE: 0.5,
    MAV.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
}

# Messages that carry the vehicle's motion: what a telemetry freeze or NaN fault affects.
MOTION_MESSAGES = frozenset(
    {
        MAV.MAVLINK_MSG_ID_ATTITUDE,
        MAV.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
        MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
        MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
        MAV.MAVLINK_MSG_ID_GPS_RAW_INT,
        MAV.MAVLINK_MSG_ID_ALTITUDE,
        MAV.MAVLINK_MSG_ID_VFR_HUD,
    }
)
