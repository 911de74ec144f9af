"""The MAVLink one simulated PX4 vehicle sends (:class:`MessageBuilder`): every stream of PX4's onboard link and
the requested messages, built from the vehicle's state the way PX4 fills them (HEARTBEAT modes and status,
SYS_STATUS sensor words, attitude from the simulated acceleration, positions through PX4's projection)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from swarmctl.sim.geo import ned_to_geodetic
from swarmctl.sim.px4 import (
    MAV,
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
    base_mode_for,
    custom_mode_for,
)

if TYPE_CHECKING:
    from swarmctl.sim.vehicle import SimVehicle

__all__ = ["MessageBuilder"]

GRAVITY = 9.81


class MessageBuilder:
    """Every message vehicle ``v`` sends, built from its state now: :attr:`builders` by message id."""

    def __init__(self, v: SimVehicle) -> None:
        self._v = v
        self.builders: dict[int, Callable[[float], Any]] = {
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
            MAV.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self.gps_global_origin,
            MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
        }

    def _boot_ms(self, now: float) -> int:
        return int(now * 1000) & 0xFFFFFFFF

    def _motion(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        if now < self._v.faults.nan_until:
            return np.full(3, math.nan), np.full(3, math.nan)
        return self._v.position_ned, self._v.velocity_ned

    def _heartbeat(self, now: float) -> Any:
        ap = self._v.autopilot
        return self._v.mav.heartbeat_encode(
            MAV.MAV_TYPE_QUADROTOR,
            MAV.MAV_AUTOPILOT_PX4,
            base_mode_for(ap.mode, ap.armed),
            custom_mode_for(ap.mode),
            ap.system_status,
            3,
        )

    def _sys_status(self, now: float) -> Any:
        ap = self._v.autopilot
        if ap.ready:
            present, enabled, health = SENSORS_PRESENT_READY, SENSORS_ENABLED_READY, SENSORS_HEALTH_READY
            if ap.failsafe:
                health &= ~MAV.MAV_SYS_STATUS_PREARM_CHECK  # as PX4 did during the offboard-loss failsafe
        else:
            present, enabled, health = SENSORS_PRESENT_BOOT, SENSORS_ENABLED_BOOT, SENSORS_HEALTH_BOOT
        return self._v.mav.sys_status_encode(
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
        return int(14000 + 2200 * self._v.autopilot.battery_remaining)

    def _extended_sys_state(self, now: float) -> Any:
        return self._v.mav.extended_sys_state_encode(MAV.MAV_VTOL_STATE_UNDEFINED, self._v.autopilot.landed_state)

    def _euler(self) -> tuple[float, float, float]:
        """Roll and pitch that produce the current horizontal acceleration; yaw from the autopilot."""
        yaw = self._v.autopilot.yaw_rad
        acc = self._v.acceleration_ned
        forward = acc[0] * math.cos(yaw) + acc[1] * math.sin(yaw)
        right = -acc[0] * math.sin(yaw) + acc[1] * math.cos(yaw)
        return math.atan2(right, GRAVITY), -math.atan2(forward, GRAVITY), yaw

    def _attitude(self, now: float) -> Any:
        roll, pitch, yaw = self._euler()
        if now < self._v.faults.nan_until:
            roll = pitch = yaw = math.nan
        return self._v.mav.attitude_encode(
            self._boot_ms(now), roll, pitch, yaw, 0.0, 0.0, self._v.autopilot.yaw_rate_rad_s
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
        if now < self._v.faults.nan_until:
            q = [math.nan] * 4
        return self._v.mav.attitude_quaternion_encode(
            self._boot_ms(now), *q, 0.0, 0.0, self._v.autopilot.yaw_rate_rad_s, [0.0, 0.0, 0.0, 0.0]
        )

    def _local_position(self, now: float) -> Any:
        pos, vel = self._motion(now)
        return self._v.mav.local_position_ned_encode(self._boot_ms(now), *map(float, pos), *map(float, vel))

    def home_alt(self) -> float:
        home = self._v.autopilot.home_ned
        return self._v.origin[2] - (float(home[2]) if home is not None else 0.0)

    def _global_position(self, now: float) -> Any:
        lat, lon, alt = self._v.geodetic
        vel = self._v.velocity_ned
        heading = round(math.degrees(self._v.autopilot.yaw_rad) * 100) % 36000
        return self._v.mav.global_position_int_encode(
            self._boot_ms(now),
            round(lat * 1e7),
            round(lon * 1e7),
            round(alt * 1000),
            round((alt - self.home_alt()) * 1000),
            round(vel[0] * 100),
            round(vel[1] * 100),
            round(vel[2] * 100),
            heading,
        )

    def _gps_raw(self, now: float) -> Any:
        lat, lon, alt = self._v.geodetic
        vel = self._v.velocity_ned
        speed = math.hypot(vel[0], vel[1])
        cog = round(math.degrees(math.atan2(vel[1], vel[0])) * 100) % 36000 if speed > 0.1 else 0
        alt_mm = round(alt * 1000)
        return self._v.mav.gps_raw_int_encode(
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
        amsl = self._v.origin[2] - float(pos[2])
        height = -float(pos[2])
        return self._v.mav.altitude_encode(
            int(now * 1e6), amsl, amsl, height, amsl - self.home_alt(), math.nan, height
        )

    def _vfr_hud(self, now: float) -> Any:
        pos, vel = self._motion(now)
        heading = round(math.degrees(self._v.autopilot.yaw_rad)) % 360
        throttle = 50 if self._v.autopilot.in_air else 0
        return self._v.mav.vfr_hud_encode(
            math.nan,
            float(math.hypot(vel[0], vel[1])),
            heading,
            throttle,
            self._v.origin[2] - float(pos[2]),
            -float(vel[2]),
        )

    def _home_position(self, now: float) -> Any:
        home = self._v.autopilot.home_ned
        local = home if home is not None else np.zeros(3)
        lat, lon, alt = ned_to_geodetic(self._v.origin, local)
        return self._v.mav.home_position_encode(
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

    def gps_global_origin(self, now: float) -> Any:
        lat, lon, alt = self._v.origin
        return self._v.mav.gps_global_origin_encode(
            round(lat * 1e7), round(lon * 1e7), round(alt * 1000), int(now * 1e6)
        )

    def _battery_status(self, now: float) -> Any:
        ap = self._v.autopilot
        voltages = [self._voltage_mv()] + [65535] * 9
        return self._v.mav.battery_status_encode(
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
        ap = self._v.autopilot
        return self._v.mav.current_mode_encode(
            STANDARD_MODE.get(ap.mode, 0), custom_mode_for(ap.mode), custom_mode_for(ap.user_mode)
        )

    def _system_time(self, now: float) -> Any:
        return self._v.mav.system_time_encode(int(time.time() * 1e6), self._boot_ms(now))

    def autopilot_version(self, now: float) -> Any:
        return self._v.mav.autopilot_version_encode(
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
            PX4_UID_BASE + self._v.sysid,
            [0] * 18,
        )

