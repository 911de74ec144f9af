"""Where PX4's auto modes fly one simulated vehicle: hold, takeoff, land and return targets, offboard setpoints
passed on, and the yaw; the result is the position controller's :class:`Guidance` for one step.

- TAKEOFF climbs at MPC_TKO_SPEED to MIS_TAKEOFF_ALT above HOME (or the AMSL altitude in param7) and then holds.
- LAND descends at PX4's altitude-dependent land speed; RTL climbs to the cone-limited return altitude, returns at
  MPC_XY_CRUISE and lands at HOME.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from swarmctl.sim.px4 import MAV, Px4Mode

__all__ = ["POSITION_GAIN", "TAKEOFF_ACCEPT_M", "Guidance", "Navigator", "OffboardSetpoint"]

TAKEOFF_ACCEPT_M = 0.1
"""Takeoff is complete when the vehicle is this close below the takeoff altitude."""
RTL_ARRIVED_M = 1.0
POSITION_GAIN = np.array([0.95, 0.95, 1.0])  # MPC_XY_P, MPC_Z_P


@dataclass(frozen=True)
class OffboardSetpoint:
    """A decoded SET_POSITION_TARGET_*: NaN marks a field the type_mask ignores. Local NED of the vehicle."""

    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    yaw_rad: float
    yaw_rate_rad_s: float


@dataclass(frozen=True)
class Guidance:
    """What the position controller should do for one vehicle this step.

    ``position`` axes that are NaN are not position-controlled; ``velocity`` is feed-forward (NaN = 0);
    the speed limits bound the resulting velocity setpoint.
    """

    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    max_speed_xy: float
    max_speed_up: float
    max_speed_down: float


_NAN3 = (math.nan, math.nan, math.nan)
_ZERO3 = (0.0, 0.0, 0.0)
FALLING = Guidance(_NAN3, (0.0, 0.0, 10.0), 0.0, 0.0, 10.0)
"""Motors off in the air: it comes down."""
RESTING = Guidance(_NAN3, _ZERO3, 0.0, 0.0, 0.0)


class Navigator:
    """The targets of the auto modes and the yaw of one vehicle. ``params`` is the autopilot's parameter table
    (read at every use), ``text(severity, text)`` its status text outbox."""

    def __init__(self, params: Mapping[str, float], origin_alt: float, text: Callable[[int, str], None]) -> None:
        self._params = params
        self._origin_alt = origin_alt
        self._text = text
        self.hold_target = np.zeros(3)
        self.takeoff_target: np.ndarray | None = None
        self.takeoff_altitude_amsl = math.nan
        self.land_xy = np.zeros(2)
        self.rtl_phase = "climb"
        self._rtl_altitude_z = 0.0
        self.yaw_rad = 0.0
        self.yaw_rate_rad_s = 0.0
        self._yaw_target = 0.0

    # ----------------------------------------------------------------- entering a mode
    def start_takeoff(self, pos: np.ndarray, home_ned: np.ndarray | None) -> bool:
        """Aim for the takeoff altitude; False when the vehicle is already higher (it holds where it is)."""
        home = home_ned if home_ned is not None else np.zeros(3)
        if math.isfinite(self.takeoff_altitude_amsl):
            # param7 is AMSL; the local frame's z = 0 is the origin altitude, i.e. the spawn point.
            target_z = -(self.takeoff_altitude_amsl - self._origin_alt)
        else:
            altitude = self._params["MIS_TAKEOFF_ALT"]
            target_z = home[2] - altitude
            self._text(MAV.MAV_SEVERITY_INFO, f"Using default takeoff altitude: {altitude:.1f} m")
        target = np.array([pos[0], pos[1], target_z])
        if pos[2] <= target_z + TAKEOFF_ACCEPT_M:
            self._text(MAV.MAV_SEVERITY_INFO, "Already higher than takeoff altitude")
            self.hold_target = pos.copy()
            return False
        self.takeoff_target = target
        return True

    def start_rtl(self, pos: np.ndarray, home_ned: np.ndarray | None) -> None:
        home = home_ned if home_ned is not None else np.zeros(3)
        height = home[2] - pos[2]
        distance = float(np.hypot(*(pos[:2] - home[:2])))
        cone_deg = self._params["RTL_CONE_ANG"]
        return_alt = self._params["RTL_RETURN_ALT"]
        if cone_deg > 0:
            # PX4's return cone: close to home the return altitude shrinks, but never below where we are.
            return_alt = min(return_alt, distance * math.tan(math.radians(cone_deg)))
        return_alt = max(height, return_alt)
        self._rtl_altitude_z = home[2] - return_alt
        self.rtl_phase = "climb"
        self.hold_target = pos.copy()
        amsl = self._origin_alt - self._rtl_altitude_z
        self._text(
            MAV.MAV_SEVERITY_INFO,
            f"RTL: start return at {amsl:.0f} m ({return_alt:.0f} m above destination)",
        )

    # ----------------------------------------------------------------- the step
    def guidance(
        self, mode: Px4Mode, pos: np.ndarray, home_ned: np.ndarray | None, setpoint: OffboardSetpoint | None
    ) -> tuple[Guidance, bool]:
        """The guidance of an armed vehicle in ``mode``, and whether its takeoff has just completed (it holds)."""
        p = self._params
        auto = (p["MPC_XY_CRUISE"], p["MPC_Z_V_AUTO_UP"], p["MPC_Z_V_AUTO_DN"])
        if mode is Px4Mode.TAKEOFF:
            target = self.takeoff_target
            if target is None:
                return RESTING, False
            if pos[2] <= target[2] + TAKEOFF_ACCEPT_M:
                self.hold_target = target.copy()
                return Guidance(tuple(target), _NAN3, *auto), True
            return Guidance(tuple(target), _NAN3, auto[0], p["MPC_TKO_SPEED"], auto[2]), False
        if mode is Px4Mode.OFFBOARD and setpoint is not None:
            return Guidance(
                setpoint.position, setpoint.velocity, p["MPC_XY_VEL_MAX"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"]
            ), False
        if mode is Px4Mode.LAND:
            return self._land_guidance(pos, self.land_xy, auto), False
        if mode is Px4Mode.RETURN_TO_LAUNCH:
            return self._rtl_guidance(pos, home_ned, auto), False
        hold = self.hold_target
        return Guidance((hold[0], hold[1], hold[2]), _NAN3, *auto), False

    def _land_speed(self, pos: np.ndarray) -> float:
        height: float = -pos[2]
        p = self._params
        fast, slow = p["MPC_Z_V_AUTO_DN"], p["MPC_LAND_SPEED"]
        alt1, alt2 = p["MPC_LAND_ALT1"], p["MPC_LAND_ALT2"]
        if height >= alt1:
            return fast
        if height <= alt2 or alt1 <= alt2:
            return slow
        return slow + (fast - slow) * (height - alt2) / (alt1 - alt2)

    def _land_guidance(self, pos: np.ndarray, xy: np.ndarray, auto: tuple[float, float, float]) -> Guidance:
        speed = self._land_speed(pos)
        return Guidance(
            (float(xy[0]), float(xy[1]), math.nan), (math.nan, math.nan, speed), auto[0], auto[1], speed
        )

    def _rtl_guidance(
        self, pos: np.ndarray, home_ned: np.ndarray | None, auto: tuple[float, float, float]
    ) -> Guidance:
        home = home_ned if home_ned is not None else np.zeros(3)
        if self.rtl_phase == "climb":
            if pos[2] <= self._rtl_altitude_z + 0.3:
                self.rtl_phase = "return"
            else:
                xy = self.hold_target
                return Guidance((float(xy[0]), float(xy[1]), self._rtl_altitude_z), _NAN3, *auto)
        if self.rtl_phase == "return":
            if float(np.hypot(*(pos[:2] - home[:2]))) <= RTL_ARRIVED_M:
                self.rtl_phase = "land"
                self._text(MAV.MAV_SEVERITY_INFO, "RTL: land at destination")
            else:
                return Guidance((float(home[0]), float(home[1]), self._rtl_altitude_z), _NAN3, *auto)
        return self._land_guidance(pos, home[:2], auto)

    def yaw(self, dt: float, setpoint: OffboardSetpoint | None, armed: bool) -> None:
        """Turn towards the yaw asked for (``setpoint``: the offboard one while in OFFBOARD) at MPC_YAWRAUTO_MAX."""
        sp = setpoint
        if sp is not None:
            if math.isfinite(sp.yaw_rad):
                self._yaw_target = sp.yaw_rad
            elif math.isfinite(sp.yaw_rate_rad_s):
                self._yaw_target = self.yaw_rad + sp.yaw_rate_rad_s * dt
        if not armed:
            self.yaw_rate_rad_s = 0.0
            return
        max_step = math.radians(self._params["MPC_YAWRAUTO_MAX"]) * dt
        error = math.remainder(self._yaw_target - self.yaw_rad, math.tau)
        step = max(-max_step, min(max_step, error))
        self.yaw_rad = math.remainder(self.yaw_rad + step, math.tau)
        self.yaw_rate_rad_s = step / dt if dt > 0 else 0.0
