"""One PX4 vehicle on the swarm's shared MAVSDK core: connection, discovery and commands.

:class:`MavsdkVehicle` implements :class:`~swarmctl.vehicles.base.Vehicle`; its telemetry streams
(:class:`~swarmctl.vehicles.mavsdk.telemetry.TelemetryStreams`) and its offboard setpoints
(:class:`~swarmctl.vehicles.mavsdk.offboard.OffboardSetpoints`) are its collaborators. Every request goes through
:meth:`MavsdkVehicle._request`: commands wait for one of the swarm's request slots; a setpoint is handed to the
core at once (:meth:`MavsdkVehicle.put_velocity_ned`, also what the swarm's batch calls for every vehicle).

Takeoff returns only once AUTO.TAKEOFF has ended in HOLD at altitude: PX4 acknowledged an offboard request sent
during the end of the climb and then left the vehicle in HOLD.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import functools
import logging
import math
import os
from collections.abc import AsyncIterator, Awaitable, Callable, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

from mavsdk.asyncio import Mavsdk, MavsdkError, System
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from swarmctl.errors import BackendError, CommandTimeout, ConfigError, ConnectError
from swarmctl.forwarding import forwarded
from swarmctl.frames import GeoPoint
from swarmctl.vehicles.base import (
    EMPTY_TELEMETRY,
    AutopilotMessage,
    FlightMode,
    Telemetry,
    own_methods,
    unreplaced,
)
from swarmctl.vehicles.mavsdk.errors import map_mavsdk_error, mavsdk_errors
from swarmctl.vehicles.mavsdk.offboard import OffboardSetpoints
from swarmctl.vehicles.mavsdk.telemetry import REASON_WINDOW_S, TelemetryStreams, _Sample, flight_mode
from swarmctl.vehicles.mavsdk.urls import local_port_hint, parse_connection_url, udp_port_in_use

if TYPE_CHECKING:
    from swarmctl.vehicles.mavsdk.swarm import MavsdkSwarm

__all__ = ["MavsdkVehicle"]

log = logging.getLogger(__name__)

T = TypeVar("T")

REASON_WAIT_S = 0.25
"""How long a refused command waits for PX4's status text when it has not arrived with the answer."""


class MavsdkVehicle:
    """One PX4 vehicle on the swarm's shared MAVSDK core. Made by :class:`MavsdkSwarm`, not directly."""

    def __init__(self, swarm: MavsdkSwarm, url: str, name: str, sysid: int | None) -> None:
        self._swarm = swarm
        self._url = url
        self._name = name
        self._expected_sysid = sysid
        self._sysid: int | None = None
        self._handle: Any = None
        self._system: System | None = None
        self._last_seen = EMPTY_TELEMETRY
        """What the vehicle last said before its connection was removed (the summary's final state of a vehicle
        disconnected after a failed connect), with ``connected`` False."""
        self._telemetry_plugin: TelemetryAsync | None = None
        self._action: ActionAsync | None = None
        self._offboard: OffboardAsync | None = None
        self._streams = TelemetryStreams(
            name, lambda: swarm.origin, lambda: swarm.timeouts.poll_s, self._on_link_lost
        )
        self._setpoints = OffboardSetpoints(name, lambda: swarm.timeouts, self._streams, self._request)
        self.stream_rates_refused: list[str] = []
        """The streams whose rate (:attr:`MavsdkSwarm.stream_rates`) the vehicle did not grant at connect."""

    # -- identity -------------------------------------------------------------------------------------------

    @property
    def name(self) -> str:
        return self._name

    @property
    def url(self) -> str:
        return self._url

    @property
    def sysid(self) -> int | None:
        """The MAVLink system id flown: the expected one, or the one found when connecting with ``sysid=None``."""
        return self._sysid if self._sysid is not None else self._expected_sysid

    def __repr__(self) -> str:
        return f"MavsdkVehicle({self._name!r}, {self._url!r}, sysid={self.sysid})"

    command_concurrency = forwarded[int](
        "_swarm.command_concurrency",
        "Commands the whole swarm lets into its core at once (the fleet sizes its plural operations by it).",
    )

    @property
    def command_timeout_s(self) -> float:
        """The bound on one request once it is let into the core (sized for the swarm)."""
        return self._swarm.timeouts.command_s

    # -- telemetry ------------------------------------------------------------------------------------------

    @property
    def telemetry(self) -> Telemetry:
        return self._snapshot()

    def _snapshot(self, project: bool = True) -> Telemetry:
        if self._system is None:
            return self._last_seen
        return self._streams.snapshot(project)

    def _geodetic(self) -> tuple[float, float, float]:
        """The latest (lat, lon, alt AMSL), NaN when not connected (for the swarm's batch)."""
        if self._system is None:
            return (math.nan, math.nan, math.nan)
        return self._streams.geodetic()

    global_position = forwarded[GeoPoint | None](
        "_streams.global_position", "The latest global position (None before the first valid sample)."
    )
    relative_altitude_m = forwarded[float](
        "_streams.relative_altitude_m", "Height above home (PX4 resets home at arming), NaN before the first sample."
    )
    stream_restarts = forwarded[dict[str, int]](
        "_streams.stream_restarts", "How many times each telemetry stream failed or ended and was subscribed again."
    )
    _samples = forwarded[dict[str, _Sample]]("_streams.samples")

    def take_messages(self) -> list[AutopilotMessage]:
        """PX4's status texts received since the last call, oldest first (each with its arrival time)."""
        return self._streams.take_messages()

    @property
    def messages(self) -> list[AutopilotMessage]:
        """PX4's most recent status texts (the last 50), oldest first, whether taken or not."""
        return list(self._streams.messages)

    async def _with_reason(self, exc: BaseException, since_s: float, wait_s: float = 0.0) -> None:
        """Append PX4's most recent warning since ``since_s`` to the error's message (waiting up to ``wait_s``
        for one that may still be on its way, as PX4 sends its reason beside the command's answer)."""
        loop = asyncio.get_running_loop()
        deadline = loop.time() + wait_s
        reason = self._streams.reason(since_s)
        while not reason and loop.time() < deadline and self._system is not None:
            await asyncio.sleep(min(0.05, max(0.0, deadline - loop.time())))
            reason = self._streams.reason(since_s)
        if reason and exc.args and isinstance(exc.args[0], str):
            exc.args = (exc.args[0] + reason, *exc.args[1:])

    def _sample(self, stream: str) -> _Sample:
        return self._streams.sample(stream)

    async def _pump(self, stream: str, subscribe: Callable[[], AsyncIterator[Any]]) -> None:
        await self._streams.pump(stream, subscribe)

    async def _on_link_lost(self) -> None:
        await self._setpoints.zero_resent(self._offboard)

    # -- lifecycle ------------------------------------------------------------------------------------------

    async def connect(self, timeout_s: float) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ConfigError(f"connect timeout_s must be a finite number > 0, got {timeout_s!r}")
        if self._system is not None:
            return
        core = self._swarm._core_or_raise()
        loop = asyncio.get_running_loop()
        # What it waits for, the same words for every vehicle (a plural line groups them), and where.
        waiting_for, where = "the connection to open", self._url
        try:
            async with asyncio.timeout(timeout_s):
                # MAVSDK binds UDP with address reuse: a second listener on a port in use is accepted silently
                # (and the datagrams split between the two). So look first, just before binding.
                endpoint = parse_connection_url(self._url)
                if endpoint.kind == "udp-listen" and udp_port_in_use(endpoint.host, endpoint.port):
                    raise ConfigError(
                        f"{self._name}: cannot listen on {self._url}: UDP port {endpoint.port} is already in use"
                        f"{local_port_hint(endpoint.port, self._swarm._endpoints)}"
                    )
                if endpoint.kind == "serial" and not os.path.exists(endpoint.host):
                    raise ConfigError(
                        f"{self._name}: {self._url}: no such device {endpoint.host}; allowed: a connected serial "
                        "port (e.g. /dev/ttyUSB0)"
                    )
                try:
                    self._handle = await self._add_connection(core)
                except MavsdkError as exc:
                    if endpoint.kind == "serial":  # MAVSDK says only CONNECTION_ERROR (its log says why)
                        raise ConnectError(
                            f"cannot open serial device {endpoint.host}: {str(exc).rpartition(': ')[2]} (not a "
                            "serial port, a bad baud rate, or no permission)",
                            self._name, self._url,
                        ) from exc
                    raise map_mavsdk_error(exc, self._name, f"connection {self._url}") from exc
                wanted = (
                    f"sysid {self._expected_sysid}" if self._expected_sysid is not None else "any autopilot"
                )
                waiting_for, where = "a heartbeat", f"from {wanted} on {self._url}"
                system = await self._discover(core)
                self._system = system
                self._telemetry_plugin = TelemetryAsync(system)
                self._action = ActionAsync(system)
                self._offboard = OffboardAsync(system)
                self._streams.start(self._telemetry_plugin, system)
                where = f"sysid {self._sysid} on {self._url}"
                waiting_for = "the answers to its stream-rate requests"
                await self._ask_stream_rates(self._telemetry_plugin)
                waiting_for = "it to be ready to arm"
                while True:
                    missing = self._streams.not_ready()
                    if not missing:
                        break
                    waiting_for = f"it to be ready to arm (missing: {', '.join(missing)})"
                    await asyncio.sleep(self._swarm.timeouts.poll_s)
        except TimeoutError:
            await self._teardown()
            raise ConnectError(
                f"not ready within {timeout_s:g} s: waited for {waiting_for}", self._name, where
            ) from None
        except BaseException:
            await self._teardown()
            raise
        self._swarm._vehicle_ready(self)
        log.info("%s: connected to sysid %s on %s at %.1f s", self._name, self._sysid, self._url, loop.time())

    async def _ask_stream_rates(self, telemetry: TelemetryAsync) -> None:
        """Ask for the swarm's stream rates. One not granted is a warning, not a failure: the vehicle still flies,
        at PX4's own rate for that stream."""
        for stream, hz in self._swarm.stream_rates.items():
            set_rate = getattr(telemetry, f"set_rate_{stream}")
            try:
                await self._request(f"set {stream} rate to {hz:g} Hz", functools.partial(set_rate, hz))
            except BackendError as exc:
                self.stream_rates_refused.append(stream)
                log.warning("%s: %s; it keeps PX4's own rate", self._name, exc)

    async def _discover(self, core: Mavsdk) -> System:
        while True:
            autopilots = await self._swarm._autopilots(core)
            if self._expected_sysid is not None:
                candidates = [self._expected_sysid] if self._expected_sysid in autopilots else []
            else:
                candidates = [sysid for sysid in autopilots if self._swarm._may_adopt(sysid)]
            if candidates:
                sysid = candidates[0]
                self._swarm._claim(sysid, self)
                self._sysid = sysid
                return autopilots[sysid]
            await asyncio.sleep(self._swarm.timeouts.poll_s)

    async def _add_connection(self, core: Mavsdk) -> Any:
        """The core's new connection for our URL. MAVSDK opens it on a thread, which a cancellation does not
        stop: the handle is still taken when it comes, so that the teardown after the cancellation removes it
        (else the port or device stays open until the core goes)."""
        adding = asyncio.ensure_future(core.add_any_connection(self._url))
        try:
            return await asyncio.shield(adding)
        except asyncio.CancelledError:
            with contextlib.suppress(Exception):
                self._handle = await adding
            raise

    async def _teardown(self) -> None:
        if self._system is not None:
            self._last_seen = dataclasses.replace(self._snapshot(), connected=False)
        await self._streams.stop()
        handle, self._handle = self._handle, None
        core = self._swarm._core
        if handle is not None and core is not None:
            try:
                async with asyncio.timeout(self._swarm.timeouts.disconnect_s):
                    await core.remove_connection(handle)
            except (TimeoutError, MavsdkError) as exc:
                log.warning("%s: removing connection %s failed: %r", self._name, self._url, exc)
        self._swarm._release(self)
        self._system = self._telemetry_plugin = self._action = self._offboard = None
        self._streams.reset()
        self._setpoint_streamed = False

    async def disconnect(self) -> None:
        """Stop the pumps and remove the connection. Idempotent; never raises for a dead link."""
        await self._teardown()

    # -- commands -------------------------------------------------------------------------------------------

    def _plugins(self) -> tuple[ActionAsync, OffboardAsync]:
        if self._action is None or self._offboard is None:
            raise BackendError("not connected (call connect first)", self._name)
        return self._action, self._offboard

    async def _request(
        self, what: str, call: Callable[[], Awaitable[T]], timeout_s: float | None = None, *, queued: bool = True
    ) -> T:
        """One request to the core, bounded by ``timeout_s`` (default: the swarm's ``command_s``) from the moment
        it is let in. ``queued`` (commands): wait for one of the swarm's request slots first; a setpoint (a send
        without an answer, ``queued=False``) never waits behind commands."""
        timeout = self._swarm.timeouts.command_s if timeout_s is None else timeout_s
        if not queued:
            async with mavsdk_errors(self._name, what, timeout):
                return await call()
            raise AssertionError("unreachable")  # pragma: no cover  (mypy: the context manager may swallow)
        try:
            async with self._swarm._request_slots, mavsdk_errors(self._name, what, timeout):
                return await call()
        except BackendError as exc:
            await self._with_reason(exc, asyncio.get_running_loop().time() - REASON_WINDOW_S, REASON_WAIT_S)
            raise
        raise AssertionError("unreachable")  # pragma: no cover

    @property
    def _setpoint_streamed(self) -> bool:
        return self._setpoints.streamed

    @_setpoint_streamed.setter
    def _setpoint_streamed(self, streamed: bool) -> None:
        self._setpoints.streamed = streamed

    async def arm(self) -> None:
        action, _ = self._plugins()
        await self._request("arm", action.arm)

    async def takeoff(self, altitude_m: float) -> None:
        if not (math.isfinite(altitude_m) and altitude_m > 0):
            raise ConfigError(f"takeoff altitude_m must be a finite number > 0, got {altitude_m!r}")
        action, _ = self._plugins()
        loop = asyncio.get_running_loop()
        await self._request("set takeoff altitude", lambda: action.set_takeoff_altitude(float(altitude_m)))
        commanded_s = loop.time()
        # The climb is measured from the AMSL altitude now, not against HOME: PX4 moves HOME during the climb
        # (recorded: 2.3 m within 2 s), so relative_altitude_m can read short or long of the real climb.
        start = self.global_position
        start_alt_m = start.alt_m if start is not None else math.nan
        await self._request("takeoff", action.takeoff)
        await self._wait_takeoff_ended(altitude_m, commanded_s, start_alt_m)

    async def _wait_takeoff_ended(self, altitude_m: float, commanded_s: float, start_alt_m: float) -> None:
        """Until AUTO.TAKEOFF has ended in HOLD at ``altitude_m`` (climbed from ``start_alt_m``)."""
        timeouts = self._swarm.timeouts
        loop = asyncio.get_running_loop()
        streams = self._streams
        bound_s = timeouts.takeoff_margin_s + altitude_m / timeouts.takeoff_climb_mps
        target_m = altitude_m - timeouts.takeoff_altitude_tolerance_m
        reached_s: float | None = None
        climbing_seen_s: float | None = None
        try:
            async with asyncio.timeout(bound_s):
                while True:
                    if not streams.connected:
                        raise CommandTimeout("link lost during takeoff (heartbeat timeout)", self._name)
                    armed = streams.sample("armed")
                    if armed.value is not None and armed.time_s > commanded_s and not armed.value:
                        # PX4 gave the takeoff up (a failsafe landed it, a preflight check failed): say so now.
                        error = CommandTimeout(
                            f"disarmed during takeoff to {altitude_m:g} m "
                            f"(height {self.relative_altitude_m:.2f} m, mode {self.telemetry.flight_mode.name})",
                            self._name,
                        )
                        await self._with_reason(error, loop.time() - REASON_WINDOW_S, REASON_WAIT_S)
                        raise error
                    if reached_s is None and streams.climbed_m(start_alt_m) >= target_m:
                        reached_s = loop.time()
                    mode = streams.sample("flight_mode")
                    reported = (
                        None if mode.value is None or mode.time_s <= commanded_s else flight_mode(mode.value)
                    )
                    if reported is FlightMode.TAKEOFF:
                        climbing_seen_s = mode.time_s
                    # AUTO.TAKEOFF has ended when HOLD is reported after the altitude was reached, or after TAKEOFF
                    # was seen. The HOLD from before (on the ground) does not count: offboard may not stick then.
                    ended = reported is FlightMode.HOLD and (
                        (reached_s is not None and mode.time_s > reached_s)
                        or (climbing_seen_s is not None and mode.time_s > climbing_seen_s)
                    )
                    if ended and reached_s is not None:
                        return
                    await asyncio.sleep(timeouts.poll_s)
        except TimeoutError:
            error = CommandTimeout(
                f"takeoff to {altitude_m:g} m did not end in HOLD within {bound_s:g} s "
                f"(height {self.relative_altitude_m:.2f} m, mode {self.telemetry.flight_mode.name})",
                self._name,
            )
            await self._with_reason(error, loop.time() - REASON_WINDOW_S)
            raise error from None

    async def set_velocity_ned(self, velocity_ned: tuple[float, float, float], yaw_deg: float) -> None:
        self.put_velocity_ned(velocity_ned, yaw_deg)

    def put_velocity_ned(self, velocity_ned: Sequence[float], yaw_deg: float) -> None:
        """:meth:`set_velocity_ned` without awaiting: the core queues the setpoint, nothing answers it."""
        north, east, down = (float(v) for v in velocity_ned)
        if not all(math.isfinite(v) for v in (north, east, down, float(yaw_deg))):
            raise ConfigError(f"velocity_ned and yaw_deg must be finite, got {velocity_ned!r}, {yaw_deg!r}")
        _, offboard = self._plugins()
        self._setpoints.send(offboard, VelocityNedYaw(north, east, down, float(yaw_deg)))

    def batch(self) -> tuple[MavsdkSwarm, int] | None:
        """The swarm and this vehicle's row, for the fleet's plural path (:class:`~swarmctl.vehicles.base.SwarmBatch`):
        one setpoint task for the swarm instead of one per vehicle. None when this vehicle's ``set_velocity_ned``
        or ``telemetry`` is not its own (replaced, as a test does to watch or break it): the fleet then drives it
        per vehicle, through exactly what was put there."""
        return (self._swarm, self._swarm.vehicles.index(self)) if unreplaced(self, _OWN) else None

    async def start_offboard(self) -> None:
        _, offboard = self._plugins()
        await self._setpoints.start(offboard)

    async def stop_offboard(self) -> None:
        _, offboard = self._plugins()
        await self._setpoints.stop(offboard)

    async def hold(self) -> None:
        action, _ = self._plugins()
        await self._request("hold", action.hold)
        # MAVSDK stops resending setpoints at the first non-OFFBOARD heartbeat; a new start needs a new setpoint.
        self._setpoint_streamed = False

    async def land(self) -> None:
        action, _ = self._plugins()
        await self._request("land", action.land)
        self._setpoint_streamed = False

    async def disarm(self) -> None:
        """Not part of the vehicle interface (PX4 disarms by itself after landing); for tests and tools."""
        action, _ = self._plugins()
        await self._request("disarm", action.disarm)


_OWN = own_methods(MavsdkVehicle)
