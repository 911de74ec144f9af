"""The swarm's side of the MAVSDK backend: ONE shared ``Mavsdk`` core and one executor for every vehicle.

:class:`MavsdkSwarm` owns the core (one connection per vehicle; systems told apart by their sysid), installs its
own ThreadPoolExecutor as the running loop's default executor for its lifetime (MAVSDK's asyncio layer takes no
executor argument), lets at most ``command_concurrency`` requests into the core at once, shares one discovery poll
among the vehicles waiting to connect, and fixes the common NED origin. MAVSDK's own log lines are forwarded to
the ``swarmctl.mavsdk`` logger at DEBUG instead of stdout.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import threading
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Any

import mavsdk
import numpy as np
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, System

from swarmctl.errors import BackendError, ConfigError
from swarmctl.frames import GeoPoint, geodetic_to_ned
from swarmctl.vehicles.base import TelemetryArrays, telemetry_arrays
from swarmctl.vehicles.mavsdk.telemetry import stream_rates
from swarmctl.vehicles.mavsdk.timeouts import MAVSDK_COMMAND_CONCURRENCY, MavsdkTimeouts, set_core_timeout
from swarmctl.vehicles.mavsdk.urls import (
    ConnectionEndpoint,
    local_port_hint,
    parse_connection_url,
    udp_port_in_use,
)
from swarmctl.vehicles.mavsdk.vehicle import MavsdkVehicle

if TYPE_CHECKING:
    from typing import Self

__all__ = ["MAX_ORIGIN_DISTANCE_M", "MAX_ORIGIN_HEIGHT_M", "MavsdkSwarm"]

log = logging.getLogger(__name__)
mavsdk_log = logging.getLogger("swarmctl.mavsdk")

MAX_ORIGIN_DISTANCE_M = 5000.0
MAX_ORIGIN_HEIGHT_M = 50.0
"""A vehicle farther than this from a mission's origin (horizontally / vertically) means a wrong origin: flying
there would send every vehicle towards a frame that is not where it stands."""


# --------------------------------------------------------------------------------------------------------------
# MAVSDK's own log, into Python logging

_log_users = 0
_log_lock = threading.Lock()


def _forward_mavsdk_log(level: mavsdk.LogLevel, message: str, file: str | None, line: int) -> bool:
    # Runs on MAVSDK's threads; logging is thread-safe. True suppresses MAVSDK's coloured stdout line.
    # Everything at DEBUG, MAVSDK's own level in the text: its errors (e.g. a bind error) reach the user as ours.
    mavsdk_log.debug("[%s] %s (%s:%d)", level.name, message, file, line)
    return True


def _quiet_mavsdk_log(enable: bool) -> None:
    global _log_users
    with _log_lock:
        if enable:
            if _log_users == 0:
                mavsdk.log_subscribe(_forward_mavsdk_log)
            _log_users += 1
        else:
            _log_users -= 1
            if _log_users == 0:
                mavsdk.log_unsubscribe()


# --------------------------------------------------------------------------------------------------------------
# The swarm: one core, one executor


class MavsdkSwarm:
    """One shared MAVSDK core and one connection per vehicle; ``async with MavsdkSwarm(urls) as swarm``.

    ``urls[K]`` is vehicle K, named ``names[K]`` (default ``uav1..uavN``), expected to be MAVLink system
    ``sysids[K]`` (default K+1, as PX4 SITL instance K and ``swarmctl sim`` vehicle K are; ``None`` adopts the
    first autopilot not claimed by another vehicle of this swarm: one core cannot tell which connection a system
    came in on, so with several vehicles give explicit sysids; vehicles on separate links must have distinct
    sysids anyway, a shared core keys systems by sysid).

    ``origin``: the swarm's common NED origin (the mission origin); ``None`` takes the global position of the
    first vehicle of the list when it connects (not whichever connects first: the frame must not depend on
    timing).

    ``command_concurrency``: requests let into the core at once (the others wait their turn); ``timeouts``:
    None sizes them for the number of vehicles (see the module's docstring).
    """

    def __init__(
        self,
        urls: Sequence[str],
        origin: GeoPoint | None = None,
        names: Sequence[str] | None = None,
        executor_workers: int | None = None,
        *,
        sysids: Sequence[int | None] | None = None,
        timeouts: MavsdkTimeouts | None = None,
        quiet_mavsdk: bool = True,
        command_concurrency: int = MAVSDK_COMMAND_CONCURRENCY,
        telemetry_rate_hz: float | None = None,
    ) -> None:
        urls = list(urls)
        if not urls:
            raise ConfigError("MavsdkSwarm needs at least one connection URL")
        endpoints: dict[ConnectionEndpoint, str] = {}
        occupied: dict[tuple[str, str, int], str] = {}
        for url in urls:
            endpoint = parse_connection_url(url)
            if endpoint.occupies in occupied:
                raise ConfigError(
                    f"connection URLs {occupied[endpoint.occupies]!r} and {url!r} both use {endpoint}: one per vehicle"
                )
            occupied[endpoint.occupies] = url
            endpoints[endpoint] = url
        self._endpoints = list(endpoints)

        names = [f"uav{k + 1}" for k in range(len(urls))] if names is None else list(names)
        if len(names) != len(urls):
            raise ConfigError(f"names must give one name per URL ({len(urls)}), got {len(names)}")
        if len(set(names)) != len(names) or not all(names):
            raise ConfigError(f"vehicle names must be distinct and non-empty, got {names}")

        sysid_list: list[int | None] = list(range(1, len(urls) + 1)) if sysids is None else list(sysids)
        if len(sysid_list) != len(urls):
            raise ConfigError(
                f"sysids must give one sysid (or None) per URL ({len(urls)}), got {len(sysid_list)}"
            )
        given = [s for s in sysid_list if s is not None]
        if any(not 1 <= s <= 255 for s in given) or len(set(given)) != len(given):
            raise ConfigError(f"sysids must be distinct integers in 1..255 (or None), got {sysid_list}")

        workers = 4 * len(urls) + 4 if executor_workers is None else executor_workers
        if workers < 1:
            raise ConfigError(f"executor_workers must be >= 1, got {executor_workers}")
        if not (isinstance(command_concurrency, int) and command_concurrency >= 1):
            raise ConfigError(f"command_concurrency must be an integer >= 1, got {command_concurrency!r}")
        if telemetry_rate_hz is not None and not (
            telemetry_rate_hz == 0 or (math.isfinite(telemetry_rate_hz) and 1 <= telemetry_rate_hz <= 250)
        ):
            raise ConfigError(
                f"telemetry_rate_hz must be 0 (PX4's own rates) or from 1 to 250 Hz, got {telemetry_rate_hz!r}"
            )

        self._urls = urls
        self._origin = origin
        self._workers = workers
        self.timeouts = timeouts or MavsdkTimeouts().for_swarm(len(urls))
        """Given, or sized for this many vehicles on one core (:meth:`MavsdkTimeouts.for_swarm`)."""
        self.command_concurrency = command_concurrency
        self.stream_rates = stream_rates(len(urls), telemetry_rate_hz)
        """The stream rates each vehicle is asked for at connect (empty: PX4's own), see :func:`stream_rates`."""
        self._request_slots = asyncio.Semaphore(command_concurrency)  # made again at open, on the running loop
        self._quiet = quiet_mavsdk
        self._core: Mavsdk | None = None
        self._executor: ThreadPoolExecutor | None = None
        self._previous_executor: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._claimed: dict[int, MavsdkVehicle] = {}
        self._discovery: asyncio.Future[dict[int, System]] | None = None
        self._discovered_at = -math.inf
        self._waiting_for_origin: list[MavsdkVehicle] = []
        self._expected = set(given)
        self.vehicles: list[MavsdkVehicle] = [
            MavsdkVehicle(self, url, name, sysid) for url, name, sysid in zip(urls, names, sysid_list)
        ]

    @property
    def origin(self) -> GeoPoint | None:
        """The common NED frame's origin: given, or the first vehicle's position at connect; None until then."""
        return self._origin

    @property
    def executor_workers(self) -> int:
        return self._workers

    # -- the plural path (SwarmBatch) -----------------------------------------------------------------------

    def telemetry_arrays(self, rows: np.ndarray) -> TelemetryArrays:
        """What each row's ``telemetry`` says now, as arrays, with every position projected in one call (one
        ``geodetic_to_ned`` a vehicle was most of a tick's time at 100 vehicles)."""
        chosen = [self.vehicles[row] for row in rows.tolist()]
        arrays = telemetry_arrays([v._snapshot(project=False) for v in chosen])
        ned = np.full((len(chosen), 3), np.nan)
        if self._origin is not None and chosen:
            geodetic = np.array([v._geodetic() for v in chosen], dtype=float)
            fixed = np.isfinite(geodetic[:, :2]).all(axis=1)  # as global_position: no fix without lat and lon
            ned[fixed] = geodetic_to_ned(geodetic[fixed], self._origin)
        return dataclasses.replace(arrays, position_ned=ned)

    async def set_velocities_ned(self, rows: np.ndarray, velocities_ned: np.ndarray, yaw_deg: float) -> None:
        """``set_velocity_ned`` for every row, here on the loop's thread: each is queued into the core, none waits.
        A vehicle whose setpoint is not taken (not connected, the core gone) is logged; the others still get theirs."""
        vehicles = self.vehicles
        for row, velocity in zip(rows.tolist(), velocities_ned.tolist()):
            try:
                vehicles[row].put_velocity_ned(velocity, yaw_deg)
            except BackendError as exc:
                log.debug("%s: setpoint not sent: %r", vehicles[row].name, exc)

    # -- used by the vehicles -------------------------------------------------------------------------------

    def _core_or_raise(self) -> Mavsdk:
        if self._core is None:
            raise BackendError("the MAVSDK swarm is not open (use `async with MavsdkSwarm(...)`)")
        return self._core

    async def _autopilots(self, core: Mavsdk) -> dict[int, System]:
        """The autopilots the core knows, by sysid, in the order it found them. One poll of the core serves every
        vehicle still waiting (each polling on its own was N x N calls into the core every poll_s at N = 100);
        a poll older than ``poll_s``, or one that failed, is made again."""
        loop = asyncio.get_running_loop()
        poll = self._discovery
        stale = poll is None or (
            poll.done() and (poll.cancelled() or poll.exception() is not None
                             or loop.time() - self._discovered_at >= self.timeouts.poll_s)
        )
        if stale:
            self._discovered_at = loop.time()
            poll = self._discovery = asyncio.ensure_future(self._poll_autopilots(core))
        assert poll is not None
        return await asyncio.shield(poll)  # a waiter's timeout must not cancel the poll the others share

    @staticmethod
    async def _poll_autopilots(core: Mavsdk) -> dict[int, System]:
        found: dict[int, System] = {}
        for system in await core.get_systems():
            if await system.has_autopilot():
                found.setdefault(await system.get_system_id(), system)
        return found

    def _may_adopt(self, sysid: int) -> bool:
        return sysid not in self._claimed and sysid not in self._expected

    def _claim(self, sysid: int, vehicle: MavsdkVehicle) -> None:
        self._claimed[sysid] = vehicle

    def _release(self, vehicle: MavsdkVehicle) -> None:
        for sysid in [s for s, v in self._claimed.items() if v is vehicle]:
            del self._claimed[sysid]

    def _vehicle_ready(self, vehicle: MavsdkVehicle) -> None:
        if self._origin is None:
            # Always the first vehicle of the list, whichever connects first: the frame is the same every run.
            if vehicle is not self.vehicles[0]:
                self._waiting_for_origin.append(vehicle)  # checked as soon as the origin is known
                return
            self._origin = vehicle.global_position
            log.info("common NED origin: %s's position at connect, %s", vehicle.name, self._origin)
            earlier, self._waiting_for_origin = self._waiting_for_origin, []
            for other in earlier:
                self._check_origin_distance(other)
            return
        self._check_origin_distance(vehicle)

    def _check_origin_distance(self, vehicle: MavsdkVehicle) -> None:
        here = vehicle.global_position
        if here is None or self._origin is None:
            return
        north, east, down = (float(x) for x in geodetic_to_ned(here, self._origin))
        if abs(down) > MAX_ORIGIN_HEIGHT_M or math.hypot(north, east) > MAX_ORIGIN_DISTANCE_M:
            # Short enough for the plural line's reason (120 characters), the hint on a wrong altitude included.
            raise ConfigError(
                f"{vehicle.name}: {math.hypot(north, east):.0f} m from the mission origin and {-down:.1f} m above it "
                f"(origin.alt is metres above sea level); allowed: within {MAX_ORIGIN_DISTANCE_M:g} m and "
                f"{MAX_ORIGIN_HEIGHT_M:g} m"
            )

    # -- lifecycle ------------------------------------------------------------------------------------------

    async def __aenter__(self) -> Self:
        for endpoint, url in zip(self._endpoints, self._urls):
            if endpoint.kind == "udp-listen" and udp_port_in_use(endpoint.host, endpoint.port):
                raise ConfigError(
                    f"cannot listen on {url}: UDP port {endpoint.port} is already in use by another program"
                    f"{local_port_hint(endpoint.port, self._endpoints)}"
                )
        loop = asyncio.get_running_loop()
        self._loop = loop
        self._request_slots = asyncio.Semaphore(self.command_concurrency)
        self._executor = ThreadPoolExecutor(max_workers=self._workers, thread_name_prefix="swarmctl-mavsdk")
        # mavsdk.asyncio takes no executor: it uses the loop's default one, so ours becomes that for our lifetime.
        self._previous_executor = getattr(loop, "_default_executor", None)
        loop.set_default_executor(self._executor)
        if self._quiet:
            _quiet_mavsdk_log(True)
        try:
            self._core = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            set_core_timeout(self._core, self.timeouts.command_attempt_s)
        except BaseException:
            # Nothing of ours may outlive a failed open: the loop's executor, our threads, the log forwarding.
            executor, self._executor = self._executor, None
            await self._restore_executor_of(executor)
            if executor is not None:
                executor.shutdown(wait=False, cancel_futures=True)
            if self._quiet:
                _quiet_mavsdk_log(False)
            raise
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.close()

    async def close(self) -> None:
        """Disconnect every vehicle, release the core, restore the loop's executor. Idempotent."""
        if self._core is None:
            return
        try:
            await asyncio.gather(*(vehicle.disconnect() for vehicle in self.vehicles), return_exceptions=True)
            if self._discovery is not None and not self._discovery.done():
                self._discovery.cancel()  # nobody waits for it any more (the vehicles' connects have ended)
            # Requests still blocked on a dead link must finish before the core goes away (MAVSDK gives up ~2 s).
            executor = self._executor
            await self._restore_executor()
            still_running = False
            if executor is not None:
                waiter = threading.Thread(
                    target=executor.shutdown, kwargs={"wait": True, "cancel_futures": True}, daemon=True
                )
                waiter.start()
                deadline = asyncio.get_running_loop().time() + self.timeouts.disconnect_s
                while waiter.is_alive() and asyncio.get_running_loop().time() < deadline:
                    await asyncio.sleep(0.05)
                still_running = waiter.is_alive()
            core, self._core = self._core, None
            if still_running:
                # Destroying the core under a running C call could crash the process: leave it to exit.
                log.warning("MAVSDK requests still running after %.1f s at close: core left to the process exit",
                            self.timeouts.disconnect_s)
            else:
                core.destroy()
        finally:
            if self._quiet:
                _quiet_mavsdk_log(False)

    async def _restore_executor(self) -> None:
        await self._restore_executor_of(self._executor)

    async def _restore_executor_of(self, executor: ThreadPoolExecutor | None) -> None:
        loop = self._loop
        ours = loop is not None and getattr(loop, "_default_executor", None) is executor
        if loop is not None and executor is not None and ours:
            if self._previous_executor is not None:
                loop.set_default_executor(self._previous_executor)
            else:
                # Back to "no default yet": the loop makes a fresh one on demand, as before we came.
                loop._default_executor = None  # type: ignore[attr-defined]
        self._previous_executor = None
