"""What one simulated PX4 vehicle does with the MAVLink it receives (:class:`MessageHandler`): commands answered
with COMMAND_ACK to the sender as PX4's commander does, the parameter protocol (PX4 names, types, int parameters
encoded bytewise), offboard setpoints (SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT), ping, timesync and the empty
mission protocol."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from swarmctl.sim.autopilot import OffboardSetpoint
from swarmctl.sim.geo import geodetic_to_ned
from swarmctl.sim.messages import MessageBuilder
from swarmctl.sim.px4 import (
    MAV,
    PARAM_INDEX,
    PARAM_SPECS,
    PARAMS_BY_NAME,
    decode_param_value,
    encode_param_value,
    mode_from_custom,
)

if TYPE_CHECKING:
    from swarmctl.sim.vehicle import SimVehicle

__all__ = ["MessageHandler"]

_UNSUPPORTED = MAV.MAV_RESULT_UNSUPPORTED


class MessageHandler:
    """What vehicle ``v`` does with each message it receives: :attr:`handlers` by message type."""

    def __init__(self, v: SimVehicle, messages: MessageBuilder) -> None:
        self._v = v
        self._messages = messages
        self.handlers: dict[str, Callable[[Any, float], None]] = {
            "HEARTBEAT": self._on_heartbeat,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_SET": self._on_param_set,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_set_position_target_local_ned,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_set_position_target_global_int,
            "PING": self._on_ping,
            "TIMESYNC": self._on_timesync,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_COUNT": self._on_mission_upload,
            "MISSION_CLEAR_ALL": self._on_mission_clear_all,
        }

    def _on_heartbeat(self, msg: Any, now: float) -> None:
        if msg.type == MAV.MAV_TYPE_GCS or msg.autopilot == MAV.MAV_AUTOPILOT_INVALID:
            self._v.autopilot.on_gcs_heartbeat(now)

    def _ack(self, msg: Any, command: int, result: int) -> None:
        self._v.send(
            self._v.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        )

    def _on_command_long(self, msg: Any, now: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, now, msg.command, params)

    def _on_command_int(self, msg: Any, now: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(msg, now, msg.command, params)

    def _command(self, msg: Any, now: float, command: int, p: tuple[float, ...]) -> None:
        if getattr(msg, "target_component", 0) not in (0, self._v.compid):
            return
        refusal = self._v.faults.refuse.get(command)
        if refusal is not None and refusal[0] > 0:
            refusal[0] -= 1
            self._ack(msg, command, refusal[1])
            return
        ap = self._v.autopilot
        if command == MAV.MAV_CMD_REQUEST_MESSAGE:
            builder = self._messages.builders.get(int(p[0])) if math.isfinite(p[0]) else None
            if builder is None:
                self._ack(msg, command, MAV.MAV_RESULT_DENIED)
                return
            self._ack(msg, command, MAV.MAV_RESULT_ACCEPTED)
            self._v.send(builder(now))
        elif command == MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(msg, command, MAV.MAV_RESULT_ACCEPTED)
            self._v.send(self._messages.autopilot_version(now))
        elif command == MAV.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(msg, command, self._v.set_interval(int(p[0]), p[1], now))
        elif command == MAV.MAV_CMD_COMPONENT_ARM_DISARM:
            force = math.isfinite(p[1]) and round(p[1]) == 21196
            arm = math.isfinite(p[0]) and round(p[0]) == 1
            if not math.isfinite(p[0]) or round(p[0]) not in (0, 1):
                self._ack(msg, command, _UNSUPPORTED)
                return
            self._ack(msg, command, ap.command_arm(now, arm, force))
        elif command == MAV.MAV_CMD_NAV_TAKEOFF:
            self._ack(msg, command, ap.command_takeoff(now, p[6]))
        elif command == MAV.MAV_CMD_NAV_LAND:
            self._ack(msg, command, ap.command_land(now))
        elif command == MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._ack(msg, command, ap.command_rtl(now))
        elif command == MAV.MAV_CMD_DO_SET_MODE:
            mode = None
            if int(p[0]) & MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                mode = mode_from_custom(int(p[1]), int(p[2]) if math.isfinite(p[2]) else 0)
            result = ap.request_mode(now, mode) if mode is not None else MAV.MAV_RESULT_TEMPORARILY_REJECTED
            # PX4 acknowledges DO_SET_MODE twice (trace section 3); MAVSDK ignores the second.
            self._ack(msg, command, result)
            self._ack(msg, command, result)
        else:
            self._ack(msg, command, _UNSUPPORTED)

    def _param_value(self, name: str) -> Any:
        spec = PARAMS_BY_NAME[name]
        value = encode_param_value(self._v.autopilot.params[name], spec.param_type)
        return self._v.mav.param_value_encode(
            name.encode(), value, spec.param_type, len(PARAM_SPECS), PARAM_INDEX[name]
        )

    @staticmethod
    def _param_name(raw: Any) -> str:
        name = raw.decode(errors="replace") if isinstance(raw, bytes) else str(raw)
        return name.rstrip("\x00")

    def _on_param_request_read(self, msg: Any, now: float) -> None:
        if msg.param_index >= 0:
            if msg.param_index < len(PARAM_SPECS):
                self._v.send(self._param_value(PARAM_SPECS[msg.param_index].name))
            return
        name = self._param_name(msg.param_id)
        if name in PARAMS_BY_NAME:
            self._v.send(self._param_value(name))
        # An unknown name gets no answer, as from PX4: the ground station times out.

    def _on_param_request_list(self, msg: Any, now: float) -> None:
        for spec in PARAM_SPECS:
            self._v.send(self._param_value(spec.name))

    def _on_param_set(self, msg: Any, now: float) -> None:
        name = self._param_name(msg.param_id)
        spec = PARAMS_BY_NAME.get(name)
        if spec is None:
            return
        value = decode_param_value(msg.param_value, spec.param_type)
        if math.isfinite(value):
            self._v.autopilot.set_param(name, value)
        self._v.send(self._param_value(name))

    def _on_set_position_target_local_ned(self, msg: Any, now: float) -> None:
        mask = msg.type_mask
        if msg.coordinate_frame not in (MAV.MAV_FRAME_LOCAL_NED, MAV.MAV_FRAME_BODY_NED):
            return
        position = (msg.x, msg.y, msg.z)
        velocity = (msg.vx, msg.vy, msg.vz)
        if msg.coordinate_frame == MAV.MAV_FRAME_BODY_NED:
            yaw = self._v.autopilot.yaw_rad
            c, s = math.cos(yaw), math.sin(yaw)
            velocity = (c * msg.vx - s * msg.vy, s * msg.vx + c * msg.vy, msg.vz)
            position = (math.nan, math.nan, math.nan)
        self._setpoint(now, mask, position, velocity, msg.yaw, msg.yaw_rate)

    def _on_set_position_target_global_int(self, msg: Any, now: float) -> None:
        frame = msg.coordinate_frame
        if frame in (MAV.MAV_FRAME_GLOBAL_INT, MAV.MAV_FRAME_GLOBAL):
            alt_amsl = msg.alt
        elif frame in (MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            alt_amsl = msg.alt + self._messages.home_alt()
        else:
            return
        local = geodetic_to_ned(self._v.origin, np.array([msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt_amsl]))
        self._setpoint(
            now,
            msg.type_mask,
            (float(local[0]), float(local[1]), float(local[2])),
            (msg.vx, msg.vy, msg.vz),
            msg.yaw,
            msg.yaw_rate,
        )

    def _setpoint(
        self,
        now: float,
        mask: int,
        position: tuple[float, float, float],
        velocity: tuple[float, float, float],
        yaw: float,
        yaw_rate: float,
    ) -> None:
        nan3 = (math.nan, math.nan, math.nan)
        use_position = mask & 0b111 == 0
        use_velocity = mask & 0b111000 == 0
        if not use_position and not use_velocity:
            velocity = (0.0, 0.0, 0.0)  # acceleration/force setpoints: not simulated, the vehicle stops
            use_velocity = True
        self._v.autopilot.on_setpoint(
            now,
            OffboardSetpoint(
                position=tuple(map(float, position)) if use_position else nan3,  # type: ignore[arg-type]
                velocity=tuple(map(float, velocity)) if use_velocity else nan3,  # type: ignore[arg-type]
                yaw_rad=float(yaw) if not mask & MAV.POSITION_TARGET_TYPEMASK_YAW_IGNORE else math.nan,
                yaw_rate_rad_s=(
                    float(yaw_rate) if not mask & MAV.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else math.nan
                ),
            ),
        )

    def _on_ping(self, msg: Any, now: float) -> None:
        if msg.target_system == 0:
            self._v.send(
                self._v.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())
            )

    def _on_timesync(self, msg: Any, now: float) -> None:
        if msg.tc1 == 0:
            self._v.send(
                self._v.mav.timesync_encode(int(now * 1e9), msg.ts1, msg.get_srcSystem(), msg.get_srcComponent())
            )

    def _on_mission_request_list(self, msg: Any, now: float) -> None:
        self._v.send(
            self._v.mav.mission_count_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, getattr(msg, "mission_type", 0), 0
            )
        )

    def _on_mission_upload(self, msg: Any, now: float) -> None:
        self._mission_ack(msg, MAV.MAV_MISSION_UNSUPPORTED)

    def _on_mission_clear_all(self, msg: Any, now: float) -> None:
        self._mission_ack(msg, MAV.MAV_MISSION_ACCEPTED)

    def _mission_ack(self, msg: Any, result: int) -> None:
        self._v.send(
            self._v.mav.mission_ack_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), result, getattr(msg, "mission_type", 0), 0
            )
        )