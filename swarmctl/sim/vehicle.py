"""One simulated PX4 vehicle on the wire: its UDP socket, the MAVLink it sends and answers, and fault hooks.

The flight logic lives in :class:`~swarmctl.sim.autopilot.SimAutopilot`; this module turns it into MAVLink 2 the
way PX4's onboard link does (streams at PX4's rates, COMMAND_ACK to the sender, parameter protocol, requested
messages) and offers the fault injection used by tests and the ``--fault`` option.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarmctl.sim.autopilot import OffboardSetpoint, SimAutopilot
from swarmctl.sim.geo import geodetic_to_ned, ned_to_geodetic
from swarmctl.sim.px4 import (
    DEFAULT_STREAM_RATES_HZ,
    MAV,
    MOTION_MESSAGES,
    PARAM_INDEX,
    PARAM_SPECS,
    PARAMS_BY_NAME,
    PX4_CAPABILITIES,
    PX4_CUSTOM_VERSION,
    PX4_FLIGHT_SW_VERSION,
    PX4_OS_SW_VERSION,
    PX4_UID_BASE,
    SENSORS_ENABLED_BOOT,
    SENSORS_ENABLED_READY,
    SENSORS_HEALTH_BOOT,
    SENSORS_HEALTH_READY,
    SENSORS_PRESENT_BOOT,
    SENSORS_PRESENT_READY,
    STANDARD_MODE,
    Px4Mode,
    base_mode_for,
    custom_mode_for,
    decode_param_value,
    encode_param_value,
    mode_from_custom,
)

__all__ = ["Faults", "SimVehicle"]

GRAVITY = 9.81
_UNSUPPORTED = MAV.MAV_RESULT_UNSUPPORTED


@dataclass
class Faults:
    """Active faults of one vehicle; ``*_until`` are simulated times (inf = until cleared)."""

    link_down_until: float = -math.inf
    freeze_until: float = -math.inf
    freeze_repeat: bool = False
    frozen: frozenset[int] = MOTION_MESSAGES
    """The message ids a freeze stops (all motion messages unless one stream is singled out)."""
    nan_until: float = -math.inf
    refuse: dict[int, list[int]] = field(default_factory=dict)
    """MAV_CMD -> [remaining count, MAV_RESULT]."""
    gust_until: float = -math.inf


class _Writer:
    """The file pymavlink's MAVLink.send() writes to: one datagram per message to the ground station's port."""

    def __init__(self, vehicle: SimVehicle) -> None:
        self._vehicle = vehicle

    def write(self, buf: bytes) -> None:
        self._vehicle._write(buf)


class SimVehicle(asyncio.DatagramProtocol):
    """Vehicle K of the swarm: sysid K+1, compid 1, sending to ``target`` from its own socket.

    State for tests: :attr:`autopilot` (mode, armed, params, ...), :attr:`position_ned` / :attr:`velocity_ned`
    (its own local NED frame, origin = :attr:`origin`), :attr:`global_position`. Fault hooks: :meth:`drop_link`,
    :meth:`restore_link`, :meth:`freeze_telemetry`, :meth:`refuse_command`, :meth:`kill`,
    :meth:`nan_telemetry`, :meth:`gust`.
    """

    def __init__(
        self,
        index: int,
        origin: tuple[float, float, float],
        target: tuple[str, int],
        autopilot: SimAutopilot,
        clock: Callable[[], float],
        on_gust: Callable[[int, np.ndarray], None],
    ) -> None:
        self.index = index
        self.sysid = index + 1
        self.compid = MAV.MAV_COMP_ID_AUTOPILOT1
        self.origin = origin
        self.target = target
        self.autopilot = autopilot
        self.faults = Faults()
        self._clock = clock
        self._on_gust = on_gust
        self._transport: asyncio.DatagramTransport | None = None
        self.mav = MAV.MAVLink(_Writer(self), srcSystem=self.sysid, srcComponent=self.compid)
        self.mav.robust_parsing = True
        self._parser = MAV.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
        self._parser.robust_parsing = True
        self.position_ned = np.zeros(3)
        self.velocity_ned = np.zeros(3)
        self.acceleration_ned = np.zeros(3)
        self._intervals: dict[int, float | None] = {
            mid: 1.0 / hz for mid, hz in DEFAULT_STREAM_RATES_HZ.items()
        }
        self._next_due: dict[int, float] = {mid: 0.0 for mid in self._intervals}
        self._last_sent: dict[int, Any] = {}
        self._origin_sent = False
        self._gcs: tuple[int, int] = (0, 0)
        self.sent_counts: dict[str, int] = {}
        self.received_counts: dict[str, int] = {}
        self.ignored_for_other_sysid = 0
        self.unhandled: dict[str, int] = {}
        self._listeners: list[Callable[[Any], None]] = []
        self._builders: dict[int, Callable[[float], Any]] = {
            MAV.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            MAV.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            MAV.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            MAV.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position,
            MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position,
            MAV.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw,
            MAV.MAVLINK_MSG_ID_ALTITUDE: self._altitude,
            MAV.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            MAV.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            MAV.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            MAV.MAVLINK_MSG_ID_CURRENT_MODE: self._current_mode,
            MAV.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            MAV.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self._gps_global_origin,
            MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
        }
        self._handlers: dict[str, Callable[[Any, float], None]] = {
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

    # ----------------------------------------------------------------- convenience state for tests
    @property
    def name(self) -> str:
        return f"sim{self.sysid}"

    @property
    def mode(self) -> Px4Mode:
        return self.autopilot.mode

    @property
    def armed(self) -> bool:
        return self.autopilot.armed

    @property
    def params(self) -> dict[str, float]:
        return dict(self.autopilot.params)

    @property
    def global_position(self) -> tuple[float, float, float]:
        lat, lon, alt = ned_to_geodetic(self.origin, self.position_ned)
        return float(lat), float(lon), float(alt)

    @property
    def link_up(self) -> bool:
        return self._clock() >= self.faults.link_down_until and not self.autopilot.killed

    # ----------------------------------------------------------------- faults
    def drop_link(self, duration_s: float | None = None) -> None:
        """Stop sending and receiving (a dead radio) for ``duration_s`` simulated seconds, or until restored."""
        self.faults.link_down_until = math.inf if duration_s is None else self._clock() + duration_s

    def restore_link(self) -> None:
        self.faults.link_down_until = -math.inf

    def freeze_telemetry(
        self, duration_s: float | None = None, repeat: bool = False, messages: frozenset[int] | None = None
    ) -> None:
        """Motion messages stop (or repeat their last sample when ``repeat``); HEARTBEAT and status go on.
        ``messages``: only these motion message ids (one stream stalling while the others flow)."""
        self.faults.freeze_until = math.inf if duration_s is None else self._clock() + duration_s
        self.faults.freeze_repeat = repeat
        self.faults.frozen = MOTION_MESSAGES if messages is None else frozenset(messages) & MOTION_MESSAGES

    def nan_telemetry(self, duration_s: float | None = None) -> None:
        """Float motion fields become NaN; integer position messages (GLOBAL_POSITION_INT, GPS_RAW_INT) stop."""
        self.faults.nan_until = math.inf if duration_s is None else self._clock() + duration_s

    def refuse_command(
        self, command: int, times: int = 1, result: int = MAV.MAV_RESULT_TEMPORARILY_REJECTED
    ) -> None:
        """The next ``times`` COMMAND_LONG/INT with this MAV_CMD are answered with ``result`` and not executed."""
        self.faults.refuse[int(command)] = [int(times), int(result)]

    def kill(self) -> None:
        """The vehicle's autopilot dies: silence for good; in the air it comes down."""
        self.autopilot.kill()

    def gust(self, velocity_ned: tuple[float, float, float], duration_s: float) -> None:
        """An extra drift velocity (NED, m/s) for ``duration_s`` simulated seconds."""
        self.faults.gust_until = self._clock() + duration_s
        self._on_gust(self.index, np.asarray(velocity_ned, dtype=float))

    def clear_faults(self) -> None:
        if self.faults.gust_until > -math.inf:
            self._on_gust(self.index, np.zeros(3))
        self.faults = Faults()

    def _expire_faults(self, now: float) -> None:
        if math.isfinite(self.faults.gust_until) and now >= self.faults.gust_until:
            self.faults.gust_until = -math.inf
            self._on_gust(self.index, np.zeros(3))

    # ----------------------------------------------------------------- transport
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self._transport = transport  # type: ignore[assignment]

    def error_received(self, exc: Exception) -> None:
        # Nobody listening on the ground-station port yet: PX4 keeps sending too.
        pass

    def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def _write(self, buf: bytes) -> None:
        if self._transport is not None:
            self._transport.sendto(buf, self.target)

    def add_listener(self, callback: Callable[[Any], None]) -> None:
        """Call ``callback(message)`` with every MAVLink message this vehicle sends (tests, logging)."""
        self._listeners.append(callback)

    def _send(self, msg: Any) -> None:
        self.mav.send(msg)
        kind = msg.get_type()
        self.sent_counts[kind] = self.sent_counts.get(kind, 0) + 1
        for listener in self._listeners:
            listener(msg)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        if not self.link_up:
            return
        now = self._clock()
        try:
            messages = self._parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 -- pymavlink raises assorted errors on malformed input even when robust
            return
        for msg in messages:
            self.handle(msg, now)

    def handle(self, msg: Any, now: float) -> None:
        """Dispatch one decoded MAVLink message (also callable directly from tests)."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        target = getattr(msg, "target_system", None)
        if target is not None and target not in (0, self.sysid):
            self.ignored_for_other_sysid += 1
            return
        self.received_counts[kind] = self.received_counts.get(kind, 0) + 1
        handler = self._handlers.get(kind)
        if handler is None:
            self.unhandled[kind] = self.unhandled.get(kind, 0) + 1
            return
        handler(msg, now)

    # ----------------------------------------------------------------- the swarm's tick
    def set_motion(self, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray) -> None:
        self.position_ned = position
        self.velocity_ned = velocity
        self.acceleration_ned = acceleration

    def send_due(self, now: float) -> None:
        """Send status texts and every stream whose time has come (at most one of each per tick)."""
        self._expire_faults(now)
        if not self.link_up:
            self.autopilot.statustexts.clear()
            return
        for severity, text in self.autopilot.statustexts:
            self._send(self.mav.statustext_encode(severity, text.encode()[:50], 0, 0))
        self.autopilot.statustexts.clear()
        if self.autopilot.ready and not self._origin_sent:
            self._origin_sent = True
            self._send(self._gps_global_origin(now))
        for mid, interval in self._intervals.items():
            if interval is None or now < self._next_due[mid]:
                continue
            due = self._next_due[mid] + interval
            self._next_due[mid] = due if due > now else now + interval
            self._send_stream(mid, now)

    def _send_stream(self, mid: int, now: float) -> None:
        if mid in MOTION_MESSAGES:
            if now < self.faults.freeze_until and mid in self.faults.frozen:
                last = self._last_sent.get(mid)
                if self.faults.freeze_repeat and last is not None:
                    self._send(last)
                return
            if now < self.faults.nan_until and mid in (
                MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                MAV.MAVLINK_MSG_ID_GPS_RAW_INT,
            ):
                return
        msg = self._builders[mid](now)
        self._last_sent[mid] = msg
        self._send(msg)

    # ----------------------------------------------------------------- message builders
    def _boot_ms(self, now: float) -> int:
        return int(now * 1000) & 0xFFFFFFFF

    def _motion(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        if now < self.faults.nan_until:
            return np.full(3, math.nan), np.full(3, math.nan)
        return self.position_ned, self.velocity_ned

    def _heartbeat(self, now: float) -> Any:
        ap = self.autopilot
        return self.mav.heartbeat_encode(
            MAV.MAV_TYPE_QUADROTOR,
            MAV.MAV_AUTOPILOT_PX4,
            base_mode_for(ap.mode, ap.armed),
            custom_mode_for(ap.mode),
            ap.system_status,
            3,
        )

    def _sys_status(self, now: float) -> Any:
        ap = self.autopilot
        if ap.ready:
            present, enabled, health = SENSORS_PRESENT_READY, SENSORS_ENABLED_READY, SENSORS_HEALTH_READY
            if ap.failsafe:
                health &= ~MAV.MAV_SYS_STATUS_PREARM_CHECK  # as PX4 did during the offboard-loss failsafe
        else:
            present, enabled, health = SENSORS_PRESENT_BOOT, SENSORS_ENABLED_BOOT, SENSORS_HEALTH_BOOT
        return self.mav.sys_status_encode(
            present,
            enabled,
            health,
            129,
            self._voltage_mv(),
            int(ap.current_a * 100),
            round(ap.battery_remaining * 100),
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            0,
            1,
        )

    def _voltage_mv(self) -> int:
        # 4S pack: 16.2 V full (as the recorded SITL), 14.0 V empty.
        return int(14000 + 2200 * self.autopilot.battery_remaining)

    def _extended_sys_state(self, now: float) -> Any:
        return self.mav.extended_sys_state_encode(MAV.MAV_VTOL_STATE_UNDEFINED, self.autopilot.landed_state)

    def _euler(self) -> tuple[float, float, float]:
        """Roll and pitch that produce the current horizontal acceleration; yaw from the autopilot."""
        yaw = self.autopilot.yaw_rad
        acc = self.acceleration_ned
        forward = acc[0] * math.cos(yaw) + acc[1] * math.sin(yaw)
        right = -acc[0] * math.sin(yaw) + acc[1] * math.cos(yaw)
        return math.atan2(right, GRAVITY), -math.atan2(forward, GRAVITY), yaw

    def _attitude(self, now: float) -> Any:
        roll, pitch, yaw = self._euler()
        if now < self.faults.nan_until:
            roll = pitch = yaw = math.nan
        return self.mav.attitude_encode(
            self._boot_ms(now), roll, pitch, yaw, 0.0, 0.0, self.autopilot.yaw_rate_rad_s
        )

    def _attitude_quaternion(self, now: float) -> Any:
        roll, pitch, yaw = self._euler()
        cr, sr = math.cos(roll / 2), math.sin(roll / 2)
        cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
        cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
        q = [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
        if now < self.faults.nan_until:
            q = [math.nan] * 4
        return self.mav.attitude_quaternion_encode(
            self._boot_ms(now), *q, 0.0, 0.0, self.autopilot.yaw_rate_rad_s, [0.0, 0.0, 0.0, 0.0]
        )

    def _local_position(self, now: float) -> Any:
        pos, vel = self._motion(now)
        return self.mav.local_position_ned_encode(self._boot_ms(now), *map(float, pos), *map(float, vel))

    def _home_alt(self) -> float:
        home = self.autopilot.home_ned
        return self.origin[2] - (float(home[2]) if home is not None else 0.0)

    def _global_position(self, now: float) -> Any:
        lat, lon, alt = ned_to_geodetic(self.origin, self.position_ned)
        vel = self.velocity_ned
        heading = round(math.degrees(self.autopilot.yaw_rad) * 100) % 36000
        return self.mav.global_position_int_encode(
            self._boot_ms(now),
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            round((alt - self._home_alt()) * 1000),
            round(vel[0] * 100),
            round(vel[1] * 100),
            round(vel[2] * 100),
            heading,
        )

    def _gps_raw(self, now: float) -> Any:
        lat, lon, alt = ned_to_geodetic(self.origin, self.position_ned)
        vel = self.velocity_ned
        speed = math.hypot(vel[0], vel[1])
        cog = round(math.degrees(math.atan2(vel[1], vel[0])) * 100) % 36000 if speed > 0.1 else 0
        alt_mm = round(alt * 1000)
        return self.mav.gps_raw_int_encode(
            int(now * 1e6),
            MAV.GPS_FIX_TYPE_3D_FIX,
            round(lat * 1e7),
            round(lon * 1e7),
            alt_mm,
            70,
            110,
            round(speed * 100),
            cog,
            10,
            alt_mm,
            900,
            1780,
            400,
            0,
            0,
        )

    def _altitude(self, now: float) -> Any:
        pos, _ = self._motion(now)
        amsl = self.origin[2] - float(pos[2])
        height = -float(pos[2])
        return self.mav.altitude_encode(
            int(now * 1e6), amsl, amsl, height, amsl - self._home_alt(), math.nan, height
        )

    def _vfr_hud(self, now: float) -> Any:
        pos, vel = self._motion(now)
        heading = round(math.degrees(self.autopilot.yaw_rad)) % 360
        throttle = 50 if self.autopilot.in_air else 0
        return self.mav.vfr_hud_encode(
            math.nan,
            float(math.hypot(vel[0], vel[1])),
            heading,
            throttle,
            self.origin[2] - float(pos[2]),
            -float(vel[2]),
        )

    def _home_position(self, now: float) -> Any:
        home = self.autopilot.home_ned
        local = home if home is not None else np.zeros(3)
        lat, lon, alt = ned_to_geodetic(self.origin, local)
        return self.mav.home_position_encode(
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            float(local[0]),
            float(local[1]),
            float(local[2]),
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            int(now * 1e6),
        )

    def _gps_global_origin(self, now: float) -> Any:
        lat, lon, alt = self.origin
        return self.mav.gps_global_origin_encode(
            round(lat * 1e7), round(lon * 1e7), round(alt * 1000), int(now * 1e6)
        )

    def _battery_status(self, now: float) -> Any:
        ap = self.autopilot
        voltages = [self._voltage_mv()] + [65535] * 9
        return self.mav.battery_status_encode(
            0,
            MAV.MAV_BATTERY_FUNCTION_ALL,
            MAV.MAV_BATTERY_TYPE_LIPO,
            32767,
            voltages,
            int(ap.current_a * 100),
            int(ap.consumed_mah),
            -1,
            round(ap.battery_remaining * 100),
            0,
            MAV.MAV_BATTERY_CHARGE_STATE_OK,
            [0, 0, 0, 0],
            0,
            0,
        )

    def _current_mode(self, now: float) -> Any:
        ap = self.autopilot
        return self.mav.current_mode_encode(
            STANDARD_MODE.get(ap.mode, 0), custom_mode_for(ap.mode), custom_mode_for(ap.user_mode)
        )

    def _system_time(self, now: float) -> Any:
        return self.mav.system_time_encode(int(time.time() * 1e6), self._boot_ms(now))

    def _autopilot_version(self, now: float) -> Any:
        return self.mav.autopilot_version_encode(
            PX4_CAPABILITIES,
            PX4_FLIGHT_SW_VERSION,
            PX4_FLIGHT_SW_VERSION,
            PX4_OS_SW_VERSION,
            1,
            PX4_CUSTOM_VERSION,
            PX4_CUSTOM_VERSION,
            [0] * 8,
            0,
            0,
            PX4_UID_BASE + self.sysid,
            [0] * 18,
        )

    # ----------------------------------------------------------------- handlers
    def _on_heartbeat(self, msg: Any, now: float) -> None:
        if msg.type == MAV.MAV_TYPE_GCS or msg.autopilot == MAV.MAV_AUTOPILOT_INVALID:
            self.autopilot.on_gcs_heartbeat(now)

    def _ack(self, msg: Any, command: int, result: int) -> None:
        self._send(
            self.mav.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        )

    def _on_command_long(self, msg: Any, now: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(msg, now, msg.command, params)

    def _on_command_int(self, msg: Any, now: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(msg, now, msg.command, params)

    def _command(self, msg: Any, now: float, command: int, p: tuple[float, ...]) -> None:
        if getattr(msg, "target_component", 0) not in (0, self.compid):
            return
        refusal = self.faults.refuse.get(command)
        if refusal is not None and refusal[0] > 0:
            refusal[0] -= 1
            self._ack(msg, command, refusal[1])
            return
        ap = self.autopilot
        if command == MAV.MAV_CMD_REQUEST_MESSAGE:
            builder = self._builders.get(int(p[0])) if math.isfinite(p[0]) else None
            if builder is None:
                self._ack(msg, command, MAV.MAV_RESULT_DENIED)
                return
            self._ack(msg, command, MAV.MAV_RESULT_ACCEPTED)
            self._send(builder(now))
        elif command == MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(msg, command, MAV.MAV_RESULT_ACCEPTED)
            self._send(self._autopilot_version(now))
        elif command == MAV.MAV_CMD_SET_MESSAGE_INTERVAL:
            self._ack(msg, command, self._set_interval(int(p[0]), p[1], now))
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

    def _set_interval(self, message_id: int, interval_us: float, now: float) -> int:
        if message_id not in self._builders:
            return MAV.MAV_RESULT_DENIED
        if not math.isfinite(interval_us) or interval_us == 0:
            hz = DEFAULT_STREAM_RATES_HZ.get(message_id)
            interval = 1.0 / hz if hz else None
        elif interval_us < 0:
            interval = None
        else:
            interval = interval_us / 1e6
        self._intervals[message_id] = interval
        self._next_due.setdefault(message_id, now)
        return MAV.MAV_RESULT_ACCEPTED

    def _param_value(self, name: str) -> Any:
        spec = PARAMS_BY_NAME[name]
        value = encode_param_value(self.autopilot.params[name], spec.param_type)
        return self.mav.param_value_encode(
            name.encode(), value, spec.param_type, len(PARAM_SPECS), PARAM_INDEX[name]
        )

    @staticmethod
    def _param_name(raw: Any) -> str:
        name = raw.decode(errors="replace") if isinstance(raw, bytes) else str(raw)
        return name.rstrip("\x00")

    def _on_param_request_read(self, msg: Any, now: float) -> None:
        if msg.param_index >= 0:
            if msg.param_index < len(PARAM_SPECS):
                self._send(self._param_value(PARAM_SPECS[msg.param_index].name))
            return
        name = self._param_name(msg.param_id)
        if name in PARAMS_BY_NAME:
            self._send(self._param_value(name))
        # An unknown name gets no answer, as from PX4: the ground station times out.

    def _on_param_request_list(self, msg: Any, now: float) -> None:
        for spec in PARAM_SPECS:
            self._send(self._param_value(spec.name))

    def _on_param_set(self, msg: Any, now: float) -> None:
        name = self._param_name(msg.param_id)
        spec = PARAMS_BY_NAME.get(name)
        if spec is None:
            return
        value = decode_param_value(msg.param_value, spec.param_type)
        if math.isfinite(value):
            self.autopilot.set_param(name, value)
        self._send(self._param_value(name))

    def _on_set_position_target_local_ned(self, msg: Any, now: float) -> None:
        mask = msg.type_mask
        if msg.coordinate_frame not in (MAV.MAV_FRAME_LOCAL_NED, MAV.MAV_FRAME_BODY_NED):
            return
        position = (msg.x, msg.y, msg.z)
        velocity = (msg.vx, msg.vy, msg.vz)
        if msg.coordinate_frame == MAV.MAV_FRAME_BODY_NED:
            yaw = self.autopilot.yaw_rad
            c, s = math.cos(yaw), math.sin(yaw)
            velocity = (c * msg.vx - s * msg.vy, s * msg.vx + c * msg.vy, msg.vz)
            position = (math.nan, math.nan, math.nan)
        self._setpoint(now, mask, position, velocity, msg.yaw, msg.yaw_rate)

    def _on_set_position_target_global_int(self, msg: Any, now: float) -> None:
        frame = msg.coordinate_frame
        if frame in (MAV.MAV_FRAME_GLOBAL_INT, MAV.MAV_FRAME_GLOBAL):
            alt_amsl = msg.alt
        elif frame in (MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            alt_amsl = msg.alt + self._home_alt()
        else:
            return
        local = geodetic_to_ned(self.origin, np.array([msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt_amsl]))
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
        self.autopilot.on_setpoint(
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
            self._send(
                self.mav.ping_encode(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent())
            )

    def _on_timesync(self, msg: Any, now: float) -> None:
        if msg.tc1 == 0:
            self._send(
                self.mav.timesync_encode(int(now * 1e9), msg.ts1, msg.get_srcSystem(), msg.get_srcComponent())
            )

    def _on_mission_request_list(self, msg: Any, now: float) -> None:
        self._send(
            self.mav.mission_count_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, getattr(msg, "mission_type", 0), 0
            )
        )

    def _on_mission_upload(self, msg: Any, now: float) -> None:
        self._send(
            self.mav.mission_ack_encode(
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                MAV.MAV_MISSION_UNSUPPORTED,
                getattr(msg, "mission_type", 0),
                0,
            )
        )

    def _on_mission_clear_all(self, msg: Any, now: float) -> None:
        self._send(
            self.mav.mission_ack_encode(
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                MAV.MAV_MISSION_ACCEPTED,
                getattr(msg, "mission_type", 0),
                0,
            )
        )
