"""A PX4-like MAVLink vehicle simulator: N quadrotors in one asyncio process (or spread over several, one part of
the sysids each: ``--processes``, ``--sysids``), for flying swarmctl without PX4.

Run ``swarmctl sim --vehicles N`` (or ``python -m swarmctl.sim``), then connect a ground station to
``udpin://0.0.0.0:14540+K`` for vehicle K; in tests use :class:`SimSwarm` directly::

    base = free_udp_port_block(4)
    async with SimSwarm(4, base_port=base, home=(47.397742, 8.545594, 488.0), seed=0) as swarm:
        swarm.vehicles[1].drop_link(3.0)

What is simulated, from recordings of real PX4 SITL (v1.18-dev, SIH) flown by MAVSDK
------------------------------------------------------------------------------------
- Wire: vehicle K is sysid K+1, compid 1, MAVLink 2 (pymavlink's ``development`` dialect, framed as pymavlink
  frames it by :mod:`swarmctl.sim.framing`), sending from its own
  UDP socket (PX4-like local port 14580+K by default on the CLI; any free port in :class:`SimSwarm`) to
  127.0.0.1:base+K. Messages with a target_system other than 0 or its own are ignored.
- Frames: each vehicle's local NED origin is its own spawn point (GPS_GLOBAL_ORIGIN), spawn points lie on a grid
  ``--spacing`` metres apart; GLOBAL_POSITION_INT comes from local position + origin with PX4's own azimuthal
  equidistant projection (:mod:`swarmctl.sim.geo`). HOME_POSITION is set when ready, reset at arming and moved
  to the landing point at the disarm after landing.
- Streams at PX4's onboard-link rates (Hz): HEARTBEAT 1, SYS_STATUS 5, EXTENDED_SYS_STATE 5, ATTITUDE 100,
  ATTITUDE_QUATERNION 50, LOCAL_POSITION_NED 30, GLOBAL_POSITION_INT 50, GPS_RAW_INT 8, ALTITUDE 10, VFR_HUD 10,
  HOME_POSITION 0.5, BATTERY_STATUS 0.5 (draining), CURRENT_MODE 0.5, SYSTEM_TIME 1; SET_MESSAGE_INTERVAL and
  REQUEST_MESSAGE work on all of these plus GPS_GLOBAL_ORIGIN and AUTOPILOT_VERSION.
- HEARTBEAT type/autopilot/base_mode/custom_mode/system_status exactly as PX4's (UNINIT while booting, STANDBY,
  ACTIVE when armed, CRITICAL during a failsafe); SYS_STATUS sensor words as PX4's, so MAVSDK's health turns
  all-ok (and armable) after the boot delay (``--boot-delay``, 1.5 s).
- Commands (COMMAND_LONG and COMMAND_INT, COMMAND_ACK to the sender): REQUEST_MESSAGE, SET_MESSAGE_INTERVAL,
  COMPONENT_ARM_DISARM, NAV_TAKEOFF, NAV_LAND, NAV_RETURN_TO_LAUNCH, DO_SET_MODE (PX4 custom modes; ACKed twice
  like PX4), REQUEST_AUTOPILOT_CAPABILITIES; others get UNSUPPORTED. Refusals are TEMPORARILY_REJECTED, as PX4's
  commander answers. Parameter protocol (PX4 names, defaults, types, int parameters encoded bytewise) for the
  parameters in :data:`swarmctl.sim.px4.PARAM_SPECS`, settable with ``--param NAME=VALUE``.
- Offboard: SET_POSITION_TARGET_LOCAL_NED (position and/or velocity by type_mask, yaw or yaw rate; LOCAL_NED or
  BODY_NED) and SET_POSITION_TARGET_GLOBAL_INT. Mode rules of PX4: see :mod:`swarmctl.sim.autopilot`.
- Dynamics: :class:`swarmctl.control.dynamics.PointMassDynamics` for all N at once at ``physics_rate_hz``
  (100 Hz) with wind (``--wind``, ``--gust-std``), a P position controller for the auto modes.
- Faults: :meth:`SimVehicle.drop_link`, ``freeze_telemetry``, ``refuse_command``, ``kill``, ``nan_telemetry``,
  ``gust``; on the command line ``--fault AT,SYSID,KIND[,ARG...]`` (see :mod:`swarmctl.sim.cli`).

How it differs from PX4
-----------------------
- No attitude dynamics: roll/pitch are those that would produce the simulated acceleration; no IMU, no EKF
  noise or resets (home altitude does not wander), no ODOMETRY/HIGHRES_IMU/SERVO_OUTPUT_RAW/TIMESYNC streams.
- No RC, so COM_OBL_RC_ACT 0-2 fall back to Return as PX4 does without RC; Terminate/Disarm (6, 7) land instead.
- No events/arming-check protocol, no MAVLink FTP (its capability bit is cleared), no missions (an empty
  mission list, uploads NACKed), no unknown-parameter answer (a request for one times out, as on older PX4).
- Offboard acceleration/attitude setpoints count as a stream but stop the vehicle.
- ``--speed-factor`` runs the simulated clock faster than wall time (all timeouts and rates scale with it).
"""

from swarmctl.sim.autopilot import SimAutopilot
from swarmctl.sim.cli import main
from swarmctl.sim.px4 import Px4Mode
from swarmctl.sim.swarm import DEFAULT_HOME, SimConfig, SimSwarm, free_udp_port_block, spawn_offsets
from swarmctl.sim.vehicle import SimVehicle

__all__ = [
    "DEFAULT_HOME",
    "Px4Mode",
    "SimAutopilot",
    "SimConfig",
    "SimSwarm",
    "SimVehicle",
    "free_udp_port_block",
    "main",
    "spawn_offsets",
]
