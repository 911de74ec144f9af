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

Modules: :mod:`.modes` (:class:`SimAutopilot`, the commander), :mod:`.guidance` (where the auto modes fly: the
:class:`~.guidance.Navigator`), :mod:`.failsafes` (the failsafe choices and the land detector).
"""

from swarmctl.sim.autopilot.failsafes import LAND_DETECT_S, LIFTOFF_HEIGHT_M, OFFBOARD_RESUME_S
from swarmctl.sim.autopilot.guidance import POSITION_GAIN, TAKEOFF_ACCEPT_M, Guidance, OffboardSetpoint
from swarmctl.sim.autopilot.modes import SimAutopilot, validate_params

__all__ = [
    "LAND_DETECT_S",
    "LIFTOFF_HEIGHT_M",
    "OFFBOARD_RESUME_S",
    "POSITION_GAIN",
    "TAKEOFF_ACCEPT_M",
    "Guidance",
    "OffboardSetpoint",
    "SimAutopilot",
    "validate_params",
]
