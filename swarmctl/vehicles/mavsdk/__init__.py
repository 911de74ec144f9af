"""The MAVSDK backend: PX4 vehicles (SITL, real, or ``swarmctl sim``) through the native ``mavsdk`` 4.x binding.

Shape (the facts behind it are measured on real PX4 SITL, see the project's PX4 notes):

- :class:`MavsdkSwarm` owns ONE shared ``Mavsdk`` core for the whole swarm, with one connection per vehicle
  (``udpin://0.0.0.0:14540+K`` for PX4 SITL instance K). Many separate cores in one process crash at exit; one
  core with many connections is cheap and stable. Systems are told apart by their sysid.
- MAVSDK's asyncio layer runs every request (actions, offboard calls, even cached getters) with
  ``loop.run_in_executor(None, ...)`` and takes no executor argument, and a request on a dead link blocks its
  worker thread for about 2 s. So for its lifetime the swarm installs its OWN ThreadPoolExecutor, sized for the
  swarm (default 4 workers per vehicle + 4), as the running loop's default executor, and restores the previous
  one on exit: one dead vehicle cannot starve the others of threads.
- :class:`MavsdkVehicle` implements :class:`~swarmctl.vehicles.base.Vehicle`: a callback on MAVSDK's thread per
  telemetry stream keeps the latest value (no sample wakes the event loop); :attr:`MavsdkVehicle.telemetry`
  assembles a snapshot without awaiting. Setpoints go straight to the native plugin, and the swarm is a
  :class:`~swarmctl.vehicles.base.SwarmBatch`: the fleet sends a tick's setpoints in one call, not one task per
  vehicle. Beyond 10 vehicles each vehicle is asked for lean stream rates (:func:`.telemetry.stream_rates`).

How one core queues commands (MAVSDK 4.x, read in its C++ core and measured on ``swarmctl sim``): a command
(arm, land, hold, offboard start ...) is a blocking C call on one of our executor threads; it posts the
COMMAND_LONG to the core's ONE I/O thread, which also parses every message of every vehicle. Each vehicle has
its own command queue (one command of a kind at a time per vehicle), and every command waits ``timeout_s`` for
its COMMAND_ACK (0.5 s by default), is sent again up to 3 times, and then fails as TIMEOUT: 2 s after it went
out, however busy the core and the autopilots are. Results come back through the core's ONE callback thread,
shared with every telemetry subscription. So a hundred commands sent at once all start their 2 s together, on a
core (and a simulator) already busy with a hundred vehicles' streams: at N = 100 every land timed out. The swarm
therefore (1) lets at most ``command_concurrency`` requests into the core at once (a semaphore; the others wait
here, where their time does not count against MAVSDK's timeout, and our own bound starts only once a request
is let in; setpoints never wait behind commands), and (2) sizes every bound for the swarm
(:meth:`MavsdkTimeouts.for_swarm`): MAVSDK's wait per send (set on the core) and our bound on one request grow
with the number of vehicles on the core.

Frames: each PX4 instance's local NED origin is its own spawn point and HOME_POSITION moves (reset at arming,
moved after landing), so positions come only from the GLOBAL position stream, projected into the swarm's common
NED frame about one origin (:mod:`swarmctl.frames`): the mission origin when given, else the global position of
the first vehicle of the list, whichever connects first (``MavsdkSwarm.origin``). Velocities come from the same
GLOBAL_POSITION_INT (MAVSDK's ``velocity_ned``, north-east-down), so they need no transform.

PX4 rules the backend respects:

- takeoff returns only once AUTO.TAKEOFF has ended in HOLD at altitude: PX4 acknowledged an offboard request sent
  during the end of the climb and then left the vehicle in HOLD.
- offboard starts only after a setpoint was streamed (else :class:`~swarmctl.errors.CommandRefused`, as PX4 and
  MAVSDK refuse), and the OFFBOARD mode is confirmed from telemetry, retrying with a bound.
- MAVSDK resends the last setpoint at 20 Hz by itself until the vehicle leaves OFFBOARD: a stalled control loop
  keeps flying the last command, so the fleet must send zero velocity (or hold) when its loop misses a deadline.
- Setpoint calls never report a dead link (MAVSDK returns success): the link state is watched through
  ``is_connected`` / ``is_connected_state`` and shows as ``Telemetry.connected``; ``set_velocity_ned`` does not
  raise for a dead link, the safety policy acts on ``connected``.

Every MAVSDK error is mapped into :mod:`swarmctl.errors` in one place (:mod:`.errors`: :func:`map_mavsdk_error`,
used through :func:`mavsdk_errors`), keeping MAVSDK's result name in the message (e.g. ``uav2: arm refused:
COMMAND_DENIED``).
MAVSDK's own log lines are forwarded to the ``swarmctl.mavsdk`` logger at DEBUG instead of stdout.

Modules: :mod:`.urls` (connection URLs and ports), :mod:`.errors` (MAVSDK's errors mapped into ours),
:mod:`.timeouts` (every bound, sized for the swarm), :mod:`.telemetry` (a vehicle's streams), :mod:`.offboard`
(its setpoints and OFFBOARD mode), :mod:`.vehicle` (:class:`MavsdkVehicle`: connection and commands),
:mod:`.swarm` (:class:`MavsdkSwarm`: the one core and executor).
"""

from swarmctl.vehicles.mavsdk.errors import map_mavsdk_error, mavsdk_errors
from swarmctl.vehicles.mavsdk.swarm import MavsdkSwarm
from swarmctl.vehicles.mavsdk.timeouts import MavsdkTimeouts
from swarmctl.vehicles.mavsdk.urls import parse_connection_url, px4_sitl_urls
from swarmctl.vehicles.mavsdk.vehicle import MavsdkVehicle

__all__ = [
    "MavsdkSwarm",
    "MavsdkTimeouts",
    "MavsdkVehicle",
    "map_mavsdk_error",
    "mavsdk_errors",
    "parse_connection_url",
    "px4_sitl_urls",
]
