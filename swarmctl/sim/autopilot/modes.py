"""The PX4-like commander of one simulated vehicle: modes, arming, commands and failsafe transitions; no I/O.

:class:`SimAutopilot` is stepped by the swarm with the vehicle's true local NED state and answers commands with
MAV_RESULT codes, the way PX4's commander does. Where the auto modes fly is its
:class:`~swarmctl.sim.autopilot.guidance.Navigator`; the land detector and the failsafe choices are in
:mod:`swarmctl.sim.autopilot.failsafes`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from swarmctl.errors import ConfigError
from swarmctl.forwarding import forwarded
from swarmctl.sim.autopilot.failsafes import (
    OFFBOARD_RESUME_S,
    LandDetector,
    datalink_loss_action,
    offboard_loss_action,
)
from swarmctl.sim.autopilot.guidance import FALLING, RESTING, Guidance, Navigator, OffboardSetpoint
from swarmctl.sim.px4 import MAV, PARAM_SPECS, PARAMS_BY_NAME, Px4Mode

__all__ = ["SimAutopilot", "validate_params"]

ACCEPTED: int = MAV.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED: int = MAV.MAV_RESULT_TEMPORARILY_REJECTED

TAKEOFF_RACE_M = 0.25
"""An OFFBOARD request this close to the end of takeoff is overridden by the switch to HOLD (trace section 8)."""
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



class SimAutopilot:
    """PX4-like commander + navigator of one vehicle. Times are simulated seconds since boot."""

    def __init__(
        self, sysid: int, params: Mapping[str, float], boot_delay_s: float, origin_altitude_m: float
    ) -> None:
        self.sysid = sysid
        origin_alt = float(origin_altitude_m)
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
        self.killed = False
        self.home_ned: np.ndarray | None = None
        self.home_updates = 0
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
        self._failsafe_cause = ""
        self._landing = LandDetector()
        self._nav = Navigator(self.params, origin_alt, self._text)

    # ----------------------------------------------------------------- state a ground station sees
    def param(self, name: str) -> float:
        return self.params[name]

    in_air = forwarded[bool]("_landing.in_air")
    yaw_rad = forwarded[float]("_nav.yaw_rad")
    yaw_rate_rad_s = forwarded[float]("_nav.yaw_rate_rad_s")

    @property
    def system_status(self) -> int:
        if not self.ready:
            return int(MAV.MAV_STATE_UNINIT)
        if self.failsafe:
            return int(MAV.MAV_STATE_CRITICAL)
        return int(MAV.MAV_STATE_ACTIVE) if self.armed else int(MAV.MAV_STATE_STANDBY)

    @property
    def landed_state(self) -> int:
        if not self.in_air:
            return int(MAV.MAV_LANDED_STATE_ON_GROUND)
        if self.mode is Px4Mode.TAKEOFF:
            return int(MAV.MAV_LANDED_STATE_TAKEOFF)
        if self.mode is Px4Mode.LAND or (self.mode is Px4Mode.RETURN_TO_LAUNCH and self._nav.rtl_phase == "land"):
            return int(MAV.MAV_LANDED_STATE_LANDING)
        return int(MAV.MAV_LANDED_STATE_IN_AIR)

    def offboard_signal(self, now: float) -> bool:
        """PX4's offboard check: a setpoint newer than COM_OF_LOSS_T."""
        return now - self.last_setpoint_s <= self.params["COM_OF_LOSS_T"]

    def _text(self, severity: int, text: str) -> None:
        self.statustexts.append((severity, text))

    def _reject(self, text: str) -> int:
        """PX4's commander refusing a request: a critical status text, TEMPORARILY_REJECTED."""
        self._text(MAV.MAV_SEVERITY_CRITICAL, text)
        return TEMPORARILY_REJECTED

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
                return self._reject("Arming denied: Resolve system health failures first")
            if self.mode not in (Px4Mode.HOLD, Px4Mode.TAKEOFF, Px4Mode.OFFBOARD):
                return self._reject("Arming denied: not in an armable mode")
            if self.mode is Px4Mode.OFFBOARD and not self.offboard_signal(now):
                return TEMPORARILY_REJECTED
            self.armed = True
            self._armed_at_s = now
            self._landing.armed()
            self._set_home(self._pos)
            self._text(MAV.MAV_SEVERITY_INFO, "Armed by external command")
            if self.mode is Px4Mode.TAKEOFF:
                self._start_takeoff()
            elif self.mode is Px4Mode.HOLD:
                self._nav.hold_target = self._pos.copy()
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if self.in_air and not force:
            return self._reject("Disarming denied: not landed")
        self._disarm("external command")
        return ACCEPTED

    def command_takeoff(self, now: float, altitude_amsl: float) -> int:
        self._nav.takeoff_altitude_amsl = altitude_amsl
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
            return self._reject("Switching to mode is currently not possible: no manual control")
        if mode is Px4Mode.MISSION:
            return self._reject("Switching to Mission is currently not possible: no mission")
        if not self.ready and mode is not Px4Mode.HOLD:
            return self._reject("Switching mode is currently not possible: no position estimate")
        if mode is Px4Mode.OFFBOARD:
            if not self.offboard_signal(now):
                return self._reject("Switching to Offboard is currently not possible")
            target = self._nav.takeoff_target
            if self.mode is Px4Mode.TAKEOFF and target is not None and self.armed:
                remaining = self._pos[2] - target[2]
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
            self._nav.hold_target = self._pos.copy()
        elif mode is Px4Mode.TAKEOFF:
            self._nav.takeoff_target = None
            if self.armed:
                self._start_takeoff()
        elif mode is Px4Mode.LAND:
            self._nav.land_xy = self._pos[:2].copy()
        elif mode is Px4Mode.RETURN_TO_LAUNCH:
            self._nav.start_rtl(self._pos, self.home_ned)

    def _start_takeoff(self) -> None:
        if not self._nav.start_takeoff(self._pos, self.home_ned):  # already higher: it holds there
            self.user_mode = Px4Mode.HOLD
            self.mode = Px4Mode.HOLD

    def _enter_failsafe(self, cause: str, action: Px4Mode) -> None:
        self.failsafe = True
        self._failsafe_cause = cause
        self._text(MAV.MAV_SEVERITY_CRITICAL, "Failsafe activated")
        self._switch(action)

    def _set_home(self, position: np.ndarray) -> None:
        self.home_ned = position.copy()
        self.home_updates += 1

    def _disarm(self, reason: str) -> None:
        self.armed = False
        self.failsafe = False
        self._nav.takeoff_target = None
        if self._landing.has_flown and not self.in_air:
            self._set_home(self._pos)  # PX4 moves home to where the vehicle landed
        self.user_mode = Px4Mode.HOLD
        self.mode = Px4Mode.HOLD
        self._nav.hold_target = self._pos.copy()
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
            return FALLING
        if not self.ready and now >= self.boot_delay_s:
            self.ready = True
            self._set_home(self._pos)
        self._failsafes(now)
        self._land_detector(now, on_ground)
        self._battery(dt)
        guidance = self._guidance()
        self._nav.yaw(dt, self.setpoint if self.mode is Px4Mode.OFFBOARD else None, self.armed)
        return guidance

    def _failsafes(self, now: float) -> None:
        signal = self.offboard_signal(now)
        if self.mode is Px4Mode.OFFBOARD and not signal:
            if self.armed:
                self._enter_failsafe("offboard", offboard_loss_action(self.params))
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
        action = datalink_loss_action(self.params)
        if (
            action is not None
            and self.armed
            and not self.failsafe
            and math.isfinite(self.last_gcs_heartbeat_s)
            and now - self.last_gcs_heartbeat_s > self.params["COM_DL_LOSS_T"]
        ):
            self._enter_failsafe("datalink", action)

    def _land_detector(self, now: float, on_ground: bool) -> None:
        detected = self._landing.update(now, self.armed, -self._pos[2], self._vel[2], on_ground)
        if detected is not None:
            self._text(MAV.MAV_SEVERITY_INFO, detected)
        if not self.armed or self.in_air:
            return
        landed_at_s = self._landing.landed_at_s
        if self._landing.has_flown:
            timeout = self.params["COM_DISARM_LAND"]
            if timeout > 0 and landed_at_s is not None and now - landed_at_s >= timeout:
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

    def _guidance(self) -> Guidance:
        if not self.armed:
            return FALLING if self.in_air else RESTING  # a forced disarm in the air: motors off, it comes down
        guidance, took_off = self._nav.guidance(self.mode, self._pos, self.home_ned, self.setpoint)
        if took_off:
            self.user_mode = Px4Mode.HOLD
            self.mode = Px4Mode.HOLD
        return guidance
