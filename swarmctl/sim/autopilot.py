"""The PX4-like flight logic of one simulated vehicle: modes, arming, failsafes, parameters; no I/O.

:class:`SimAutopilot` is stepped by the swarm with the vehicle's true local NED state and answers commands with
MAV_RESULT codes, the way PX4's commander and navigator do (facts from the recorded PX4 session):

- Boot: not ready (HEARTBEAT system_status UNINIT, SYS_STATUS without GPS and PREARM bits) for ``boot_delay_s``;
  then ready (STANDBY) with HOME set at the spawn point. Mode is HOLD (AUTO.LOITER) from the start.
- Arming is refused (TEMPORARILY_REJECTED) until ready and outside HOLD/TAKEOFF/OFFBOARD; arming resets HOME. An
  armed vehicle that has not taken off after COM_DISARM_PRFLT disarms; one that landed disarms after
  COM_DISARM_LAND, and HOME moves to where it landed. Disarming in the air needs the force magic 21196.
- TAKEOFF climbs at MPC_TKO_SPEED to MIS_TAKEOFF_ALT above HOME (or the AMSL altitude in param7) and then switches
  to HOLD. An OFFBOARD request in the last 0.25 m of the climb is acknowledged but lost to that switch, as PX4 did.
- OFFBOARD is refused unless a setpoint arrived within COM_OF_LOSS_T. Losing the stream for longer than
  COM_OF_LOSS_T is a failsafe (system_status CRITICAL): RTL (COM_OBL_RC_ACT 0-3: without RC PX4 falls back to
  Return), LAND (4, 6, 7) or HOLD (5). When setpoints resume for 0.5 s the vehicle re-enters OFFBOARD by itself.
- LAND descends at PX4's altitude-dependent land speed; RTL climbs to the cone-limited return altitude, returns at
  MPC_XY_CRUISE and lands at HOME. NAV_DLL_ACT acts on the loss of the ground station's heartbeat.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from swarmctl.errors import ConfigError
from swarmctl.sim.px4 import MAV, PARAM_SPECS, PARAMS_BY_NAME, Px4Mode

__all__ = ["Guidance", "OffboardSetpoint", "SimAutopilot", "validate_params"]

ACCEPTED = MAV.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = MAV.MAV_RESULT_TEMPORARILY_REJECTED

LIFTOFF_HEIGHT_M = 0.3
"""Height above the ground at which the land detector reports the vehicle in the air ("Takeoff detected")."""
LAND_DETECT_S = 0.5
"""How long a vehicle must rest on the ground before "Landing detected"."""
TAKEOFF_ACCEPT_M = 0.1
"""Takeoff is complete when the vehicle is this close below the takeoff altitude."""
TAKEOFF_RACE_M = 0.25
"""An OFFBOARD request this close to the end of takeoff is overridden by the switch to HOLD (trace section 8)."""
OFFBOARD_RESUME_S = 0.5
"""Setpoints must stream again for this long before PX4 re-enters OFFBOARD after an offboard-loss failsafe."""
RTL_ARRIVED_M = 1.0
POSITION_GAIN = np.array([0.95, 0.95, 1.0])  # MPC_XY_P, MPC_Z_P
FORCE_DISARM_MAGIC = 21196
BATTERY_CAPACITY_MAH = 5000.0


def validate_params(params: Mapping[str, float]) -> dict[str, float]:
    """Check names against the simulated parameter set; return them as floats. Raises ConfigError."""
    out: dict[str, float] = {}
    for name, value in params.items():
        if name not in PARAMS_BY_NAME:
            allowed = ", ".join(spec.name for spec in PARAM_SPECS)
            raise ConfigError(f"--param {name}: unknown parameter; the simulator knows {allowed}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"--param {name}: value must be a finite number, got {value!r}")
        out[name] = value
    return out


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


class SimAutopilot:
    """PX4-like commander + navigator of one vehicle. Times are simulated seconds since boot."""

    def __init__(
        self, sysid: int, params: Mapping[str, float], boot_delay_s: float, origin_altitude_m: float
    ) -> None:
        self.sysid = sysid
        self._origin_alt = float(origin_altitude_m)
        """AMSL altitude of the local origin (the spawn point): the local frame's z = 0."""
        self.params: dict[str, float] = {spec.name: float(spec.default) for spec in PARAM_SPECS}
        self.params["MAV_SYS_ID"] = float(sysid)
        self.params.update(validate_params(params))
        self.boot_delay_s = boot_delay_s
        self.ready = False
        self.armed = False
        self.mode = Px4Mode.HOLD
        self.user_mode = Px4Mode.HOLD
        """PX4's user intention: the mode to return to when a failsafe clears."""
        self.failsafe = False
        self.in_air = False
        self.killed = False
        self.home_ned: np.ndarray | None = None
        self.home_updates = 0
        self.yaw_rad = 0.0
        self.yaw_rate_rad_s = 0.0
        self.battery_remaining = 1.0
        self.consumed_mah = 0.0
        self.statustexts: list[tuple[int, str]] = []
        """Outbox of (MAV_SEVERITY, text); the link sends and clears it."""
        self.setpoint: OffboardSetpoint | None = None
        self.last_setpoint_s = -math.inf
        self.setpoint_stream_since_s = -math.inf
        self.last_gcs_heartbeat_s = -math.inf
        self._pos = np.zeros(3)
        self._vel = np.zeros(3)
        self._armed_at_s = 0.0
        self._has_flown = False
        self._ground_since_s: float | None = None
        self._landed_at_s: float | None = None
        self._hold_target = np.zeros(3)
        self._takeoff_target: np.ndarray | None = None
        self._takeoff_altitude_amsl = math.nan
        self._land_xy = np.zeros(2)
        self._rtl_phase = "climb"
        self._rtl_altitude_z = 0.0
        self._failsafe_cause = ""
        self._yaw_target = 0.0

    # ----------------------------------------------------------------- state a ground station sees
    def param(self, name: str) -> float:
        return self.params[name]

    @property
    def system_status(self) -> int:
        if not self.ready:
            return MAV.MAV_STATE_UNINIT
        if self.failsafe:
            return MAV.MAV_STATE_CRITICAL
        return MAV.MAV_STATE_ACTIVE if self.armed else MAV.MAV_STATE_STANDBY

    @property
    def landed_state(self) -> int:
        if not self.in_air:
            return MAV.MAV_LANDED_STATE_ON_GROUND
        if self.mode is Px4Mode.TAKEOFF:
            return MAV.MAV_LANDED_STATE_TAKEOFF
        if self.mode is Px4Mode.LAND or (self.mode is Px4Mode.RETURN_TO_LAUNCH and self._rtl_phase == "land"):
            return MAV.MAV_LANDED_STATE_LANDING
        return MAV.MAV_LANDED_STATE_IN_AIR

    def offboard_signal(self, now: float) -> bool:
        """PX4's offboard check: a setpoint newer than COM_OF_LOSS_T."""
        return now - self.last_setpoint_s <= self.params["COM_OF_LOSS_T"]

    def _text(self, severity: int, text: str) -> None:
        self.statustexts.append((severity, text))

    # ----------------------------------------------------------------- inputs
    def on_setpoint(self, now: float, setpoint: OffboardSetpoint) -> None:
        if not self.offboard_signal(now):
            self.setpoint_stream_since_s = now
        self.setpoint = setpoint
        self.last_setpoint_s = now

    def on_gcs_heartbeat(self, now: float) -> None:
        self.last_gcs_heartbeat_s = now
        if self.failsafe and self._failsafe_cause == "datalink":
            self.failsafe = False

    def set_param(self, name: str, value: float) -> bool:
        if name not in self.params:
            return False
        spec = PARAMS_BY_NAME[name]
        self.params[name] = (
            float(round(value)) if spec.param_type == MAV.MAV_PARAM_TYPE_INT32 else float(value)
        )
        return True

    # ----------------------------------------------------------------- commands (MAV_RESULT)
    def command_arm(self, now: float, arm: bool, force: bool) -> int:
        if arm:
            if self.armed:
                return ACCEPTED
            if not self.ready:
                self._text(MAV.MAV_SEVERITY_CRITICAL, "Arming denied: Resolve system health failures first")
                return TEMPORARILY_REJECTED
            if self.mode not in (Px4Mode.HOLD, Px4Mode.TAKEOFF, Px4Mode.OFFBOARD):
                self._text(MAV.MAV_SEVERITY_CRITICAL, "Arming denied: not in an armable mode")
                return TEMPORARILY_REJECTED
            if self.mode is Px4Mode.OFFBOARD and not self.offboard_signal(now):
                return TEMPORARILY_REJECTED
            self.armed = True
            self._armed_at_s = now
            self._has_flown = False
            self._landed_at_s = None
            self._set_home(self._pos)
            self._text(MAV.MAV_SEVERITY_INFO, "Armed by external command")
            if self.mode is Px4Mode.TAKEOFF:
                self._start_takeoff()
            elif self.mode is Px4Mode.HOLD:
                self._hold_target = self._pos.copy()
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if self.in_air and not force:
            self._text(MAV.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return TEMPORARILY_REJECTED
        self._disarm("external command")
        return ACCEPTED

    def command_takeoff(self, now: float, altitude_amsl: float) -> int:
        self._takeoff_altitude_amsl = altitude_amsl
        return self.request_mode(now, Px4Mode.TAKEOFF)

    def command_land(self, now: float) -> int:
        result = self.request_mode(now, Px4Mode.LAND)
        if result == ACCEPTED:
            self._text(MAV.MAV_SEVERITY_INFO, "Landing at current position")
        return result

    def command_rtl(self, now: float) -> int:
        result = self.request_mode(now, Px4Mode.RETURN_TO_LAUNCH)
        if result == ACCEPTED:
            self._text(MAV.MAV_SEVERITY_INFO, "Returning to launch")
        return result

    def request_mode(self, now: float, mode: Px4Mode) -> int:
        """A user mode change (DO_SET_MODE, NAV_TAKEOFF, NAV_LAND, ...), with PX4's mode requirements."""
        if mode in (Px4Mode.MANUAL, Px4Mode.ALTCTL, Px4Mode.POSCTL, Px4Mode.STABILIZED):
            self._text(
                MAV.MAV_SEVERITY_CRITICAL, "Switching to mode is currently not possible: no manual control"
            )
            return TEMPORARILY_REJECTED
        if mode is Px4Mode.MISSION:
            self._text(
                MAV.MAV_SEVERITY_CRITICAL, "Switching to Mission is currently not possible: no mission"
            )
            return TEMPORARILY_REJECTED
        if not self.ready and mode is not Px4Mode.HOLD:
            self._text(
                MAV.MAV_SEVERITY_CRITICAL, "Switching mode is currently not possible: no position estimate"
            )
            return TEMPORARILY_REJECTED
        if mode is Px4Mode.OFFBOARD:
            if not self.offboard_signal(now):
                self._text(MAV.MAV_SEVERITY_CRITICAL, "Switching to Offboard is currently not possible")
                return TEMPORARILY_REJECTED
            if self.mode is Px4Mode.TAKEOFF and self._takeoff_target is not None and self.armed:
                remaining = self._pos[2] - self._takeoff_target[2]
                if remaining < TAKEOFF_RACE_M:
                    # PX4 acknowledges, then the takeoff-complete transition overrides the intention.
                    return ACCEPTED
        self.failsafe = False
        self.user_mode = mode
        self._switch(mode)
        return ACCEPTED

    # ----------------------------------------------------------------- mode machinery
    def _switch(self, mode: Px4Mode) -> None:
        previous = self.mode
        self.mode = mode
        if mode is Px4Mode.HOLD and previous is not Px4Mode.HOLD:
            self._hold_target = self._pos.copy()
        elif mode is Px4Mode.TAKEOFF:
            self._takeoff_target = None
            if self.armed:
                self._start_takeoff()
        elif mode is Px4Mode.LAND:
            self._land_xy = self._pos[:2].copy()
        elif mode is Px4Mode.RETURN_TO_LAUNCH:
            self._start_rtl()

    def _start_takeoff(self) -> None:
        home = self.home_ned if self.home_ned is not None else np.zeros(3)
        if math.isfinite(self._takeoff_altitude_amsl):
            # param7 is AMSL; the local frame's z = 0 is the origin altitude, i.e. the spawn point.
            target_z = -(self._takeoff_altitude_amsl - self._origin_alt)
        else:
            altitude = self.params["MIS_TAKEOFF_ALT"]
            target_z = home[2] - altitude
            self._text(MAV.MAV_SEVERITY_INFO, f"Using default takeoff altitude: {altitude:.1f} m")
        target = np.array([self._pos[0], self._pos[1], target_z])
        if self._pos[2] <= target_z + TAKEOFF_ACCEPT_M:
            self._text(MAV.MAV_SEVERITY_INFO, "Already higher than takeoff altitude")
            self.user_mode = Px4Mode.HOLD
            self.mode = Px4Mode.HOLD
            self._hold_target = self._pos.copy()
            return
        self._takeoff_target = target

    def _start_rtl(self) -> None:
        home = self.home_ned if self.home_ned is not None else np.zeros(3)
        height = home[2] - self._pos[2]
        distance = float(np.hypot(*(self._pos[:2] - home[:2])))
        cone_deg = self.params["RTL_CONE_ANG"]
        return_alt = self.params["RTL_RETURN_ALT"]
        if cone_deg > 0:
            # PX4's return cone: close to home the return altitude shrinks, but never below where we are.
            return_alt = min(return_alt, distance * math.tan(math.radians(cone_deg)))
        return_alt = max(height, return_alt)
        self._rtl_altitude_z = home[2] - return_alt
        self._rtl_phase = "climb"
        self._hold_target = self._pos.copy()
        amsl = self._origin_alt - self._rtl_altitude_z
        self._text(
            MAV.MAV_SEVERITY_INFO,
            f"RTL: start return at {amsl:.0f} m ({return_alt:.0f} m above destination)",
        )

    def _enter_failsafe(self, cause: str, action: Px4Mode) -> None:
        self.failsafe = True
        self._failsafe_cause = cause
        self._text(MAV.MAV_SEVERITY_CRITICAL, "Failsafe activated")
        self._switch(action)

    def _offboard_loss_action(self) -> Px4Mode:
        action = int(self.params["COM_OBL_RC_ACT"])
        if action == 5:
            return Px4Mode.HOLD
        if action in (4, 6, 7):
            return Px4Mode.LAND
        return Px4Mode.RETURN_TO_LAUNCH  # 0-2 need RC, which the simulator has not: PX4 falls back to Return

    def _datalink_loss_action(self) -> Px4Mode | None:
        action = int(self.params["NAV_DLL_ACT"])
        return {0: None, 1: Px4Mode.HOLD, 2: Px4Mode.RETURN_TO_LAUNCH}.get(action, Px4Mode.LAND)

    def _set_home(self, position: np.ndarray) -> None:
        self.home_ned = position.copy()
        self.home_updates += 1

    def _disarm(self, reason: str) -> None:
        self.armed = False
        self.failsafe = False
        self._takeoff_target = None
        if self._has_flown and not self.in_air:
            self._set_home(self._pos)  # PX4 moves home to where the vehicle landed
        self.user_mode = Px4Mode.HOLD
        self.mode = Px4Mode.HOLD
        self._hold_target = self._pos.copy()
        self._text(MAV.MAV_SEVERITY_INFO, f"Disarmed by {reason}")

    def kill(self) -> None:
        self.killed = True
        self.armed = False

    # ----------------------------------------------------------------- the step
    def update(
        self, now: float, dt: float, position: np.ndarray, velocity: np.ndarray, on_ground: bool
    ) -> Guidance:
        """Advance the logic to ``now`` given the true local state; return the position-controller guidance."""
        self._pos = np.asarray(position, dtype=float)
        self._vel = np.asarray(velocity, dtype=float)
        if self.killed:
            return Guidance(_NAN3, (0.0, 0.0, 10.0), 0.0, 0.0, 10.0)
        if not self.ready and now >= self.boot_delay_s:
            self.ready = True
            self._set_home(self._pos)
        self._failsafes(now)
        self._land_detector(now, on_ground)
        self._battery(dt)
        guidance = self._guidance(now)
        self._yaw(dt)
        return guidance

    def _failsafes(self, now: float) -> None:
        signal = self.offboard_signal(now)
        if self.mode is Px4Mode.OFFBOARD and not signal:
            if self.armed:
                self._enter_failsafe("offboard", self._offboard_loss_action())
            else:
                self._switch(Px4Mode.HOLD)
        elif (
            self.failsafe
            and self._failsafe_cause == "offboard"
            and self.user_mode is Px4Mode.OFFBOARD
            and signal
            and now - self.setpoint_stream_since_s >= OFFBOARD_RESUME_S
        ):
            self.failsafe = False
            self._switch(Px4Mode.OFFBOARD)
        action = self._datalink_loss_action()
        if (
            action is not None
            and self.armed
            and not self.failsafe
            and math.isfinite(self.last_gcs_heartbeat_s)
            and now - self.last_gcs_heartbeat_s > self.params["COM_DL_LOSS_T"]
        ):
            self._enter_failsafe("datalink", action)

    def _land_detector(self, now: float, on_ground: bool) -> None:
        height = -self._pos[2]
        if self.armed and not self.in_air and height > LIFTOFF_HEIGHT_M:
            self.in_air = True
            self._has_flown = True
            self._ground_since_s = None
            self._text(MAV.MAV_SEVERITY_INFO, "Takeoff detected")
        elif self.in_air:
            if on_ground and abs(self._vel[2]) < 0.2:
                if self._ground_since_s is None:
                    self._ground_since_s = now
                elif now - self._ground_since_s >= LAND_DETECT_S:
                    self.in_air = False
                    self._landed_at_s = now
                    self._text(MAV.MAV_SEVERITY_INFO, "Landing detected")
            else:
                self._ground_since_s = None
        if not self.armed or self.in_air:
            return
        if self._has_flown:
            timeout = self.params["COM_DISARM_LAND"]
            if timeout > 0 and self._landed_at_s is not None and now - self._landed_at_s >= timeout:
                self._disarm("landing")
        else:
            timeout = self.params["COM_DISARM_PRFLT"]
            if timeout > 0 and now - self._armed_at_s >= timeout:
                self._disarm("auto preflight disarming")

    def _battery(self, dt: float) -> None:
        # A 5000 mAh pack: about 20 minutes of hover at 15 A; a trickle when disarmed.
        self.consumed_mah += self.current_a * dt / 3.6
        self.battery_remaining = max(0.0, 1.0 - self.consumed_mah / BATTERY_CAPACITY_MAH)

    @property
    def current_a(self) -> float:
        return 15.0 if self.armed else 0.3

    def _land_speed(self) -> float:
        height = -self._pos[2]
        p = self.params
        fast, slow = p["MPC_Z_V_AUTO_DN"], p["MPC_LAND_SPEED"]
        alt1, alt2 = p["MPC_LAND_ALT1"], p["MPC_LAND_ALT2"]
        if height >= alt1:
            return fast
        if height <= alt2 or alt1 <= alt2:
            return slow
        return slow + (fast - slow) * (height - alt2) / (alt1 - alt2)

    def _guidance(self, now: float) -> Guidance:
        p = self.params
        auto = (p["MPC_XY_CRUISE"], p["MPC_Z_V_AUTO_UP"], p["MPC_Z_V_AUTO_DN"])
        if not self.armed:
            if self.in_air:  # forced disarm in the air: motors off, it comes down
                return Guidance(_NAN3, (0.0, 0.0, 10.0), 0.0, 0.0, 10.0)
            return Guidance(_NAN3, _ZERO3, 0.0, 0.0, 0.0)
        mode = self.mode
        if mode is Px4Mode.TAKEOFF:
            target = self._takeoff_target
            if target is None:
                return Guidance(_NAN3, _ZERO3, 0.0, 0.0, 0.0)
            if self._pos[2] <= target[2] + TAKEOFF_ACCEPT_M:
                self.user_mode = Px4Mode.HOLD
                self.mode = Px4Mode.HOLD
                self._hold_target = target.copy()
                return Guidance(tuple(target), _NAN3, *auto)
            return Guidance(tuple(target), _NAN3, auto[0], p["MPC_TKO_SPEED"], auto[2])
        if mode is Px4Mode.OFFBOARD and self.setpoint is not None:
            sp = self.setpoint
            return Guidance(
                sp.position, sp.velocity, p["MPC_XY_VEL_MAX"], p["MPC_Z_VEL_MAX_UP"], p["MPC_Z_VEL_MAX_DN"]
            )
        if mode is Px4Mode.LAND:
            return self._land_guidance(self._land_xy, auto)
        if mode is Px4Mode.RETURN_TO_LAUNCH:
            return self._rtl_guidance(auto)
        hold = self._hold_target
        return Guidance((hold[0], hold[1], hold[2]), _NAN3, *auto)

    def _land_guidance(self, xy: np.ndarray, auto: tuple[float, float, float]) -> Guidance:
        speed = self._land_speed()
        return Guidance(
            (float(xy[0]), float(xy[1]), math.nan), (math.nan, math.nan, speed), auto[0], auto[1], speed
        )

    def _rtl_guidance(self, auto: tuple[float, float, float]) -> Guidance:
        home = self.home_ned if self.home_ned is not None else np.zeros(3)
        if self._rtl_phase == "climb":
            if self._pos[2] <= self._rtl_altitude_z + 0.3:
                self._rtl_phase = "return"
            else:
                xy = self._hold_target
                return Guidance((float(xy[0]), float(xy[1]), self._rtl_altitude_z), _NAN3, *auto)
        if self._rtl_phase == "return":
            if float(np.hypot(*(self._pos[:2] - home[:2]))) <= RTL_ARRIVED_M:
                self._rtl_phase = "land"
                self._text(MAV.MAV_SEVERITY_INFO, "RTL: land at destination")
            else:
                return Guidance((float(home[0]), float(home[1]), self._rtl_altitude_z), _NAN3, *auto)
        return self._land_guidance(home[:2], auto)

    def _yaw(self, dt: float) -> None:
        sp = self.setpoint
        if self.mode is Px4Mode.OFFBOARD and sp is not None:
            if math.isfinite(sp.yaw_rad):
                self._yaw_target = sp.yaw_rad
            elif math.isfinite(sp.yaw_rate_rad_s):
                self._yaw_target = self.yaw_rad + sp.yaw_rate_rad_s * dt
        if not self.armed:
            self.yaw_rate_rad_s = 0.0
            return
        max_step = math.radians(self.params["MPC_YAWRAUTO_MAX"]) * dt
        error = math.remainder(self._yaw_target - self.yaw_rad, math.tau)
        step = max(-max_step, min(max_step, error))
        self.yaw_rad = math.remainder(self.yaw_rad + step, math.tau)
        self.yaw_rate_rad_s = step / dt if dt > 0 else 0.0
