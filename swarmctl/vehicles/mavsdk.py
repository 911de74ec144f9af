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
- :class:`MavsdkVehicle` implements :class:`~swarmctl.vehicles.base.Vehicle`: one pump task per telemetry stream
  keeping the latest value; :attr:`MavsdkVehicle.telemetry` assembles a snapshot without awaiting.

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
the first vehicle of the list, whichever connects first (``MavsdkSwarm.origin``). Velocities come from LOCAL_POSITION_NED
(``position_velocity_ned``): every PX4 local frame is aligned with true north, so velocities need no transform.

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

Every MAVSDK error is mapped into :mod:`swarmctl.errors` in one place (:func:`map_mavsdk_error`, used through
:func:`mavsdk_errors`), keeping MAVSDK's result name in the message (e.g. ``uav2: arm refused: COMMAND_DENIED``).
MAVSDK's own log lines are forwarded to the ``swarmctl.mavsdk`` logger at DEBUG instead of stdout.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import dataclasses
import errno
import logging
import math
import socket
import threading
from collections.abc import AsyncIterator, Awaitable, Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar
from urllib.parse import urlsplit

import mavsdk
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, MavsdkConnectionError, MavsdkError, System
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode as MavsdkFlightMode
from mavsdk.asyncio.plugins.telemetry import LandedState as MavsdkLandedState
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from swarmctl.errors import (
    BackendError,
    CommandRefused,
    CommandTimeout,
    ConfigError,
    ConnectError,
    NoAnswer,
    SwarmError,
)
from swarmctl.frames import GeoPoint, geodetic_to_ned
from swarmctl.vehicles.base import EMPTY_TELEMETRY, FlightMode, LandedState, Telemetry

if TYPE_CHECKING:
    from typing import Self

__all__ = [
    "MavsdkSwarm",
    "MavsdkTimeouts",
    "MavsdkVehicle",
    "map_mavsdk_error",
    "mavsdk_errors",
    "parse_connection_url",
    "px4_sitl_urls",
]

log = logging.getLogger(__name__)
mavsdk_log = logging.getLogger("swarmctl.mavsdk")

T = TypeVar("T")

PX4_SITL_BASE_PORT = 14540
"""PX4 SITL instance K sends its API (onboard) link to 127.0.0.1:14540+K."""

_NAN3 = (math.nan, math.nan, math.nan)


MAX_ORIGIN_DISTANCE_M = 5000.0
MAX_ORIGIN_HEIGHT_M = 50.0
"""A vehicle farther than this from a mission's origin (horizontally / vertically) means a wrong origin: flying
there would send every vehicle towards a frame that is not where it stands."""

def px4_sitl_urls(count: int, base_port: int = PX4_SITL_BASE_PORT) -> list[str]:
    """Connection URLs for ``count`` local PX4 SITL (or simulated) vehicles: ``udpin://0.0.0.0:base_port+K``."""
    if count < 1:
        raise ConfigError(f"the number of PX4 vehicles must be >= 1, got {count}")
    if not 1 <= base_port <= 65535 - (count - 1):
        raise ConfigError(f"base port must leave room for {count} ports below 65536, got {base_port}")
    return [f"udpin://0.0.0.0:{base_port + k}" for k in range(count)]


# --------------------------------------------------------------------------------------------------------------
# Connection URLs


@dataclass(frozen=True)
class ConnectionEndpoint:
    """What a MAVSDK connection URL occupies: two URLs with the same endpoint are the same connection."""

    kind: str
    """``udp-listen``, ``tcp-listen``, ``udp-send``, ``tcp-connect`` or ``serial``."""
    host: str
    port: int
    """0 for serial."""

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial device {self.host}"
        if self.kind.endswith("listen"):
            return f"{self.kind.split('-')[0].upper()} port {self.port}"
        return f"{self.kind.split('-')[0].upper()} {self.host}:{self.port}"


_LISTEN_SCHEMES = {"udpin": "udp-listen", "udp": "udp-listen", "tcpin": "tcp-listen"}
_CONNECT_SCHEMES = {"udpout": "udp-send", "tcpout": "tcp-connect", "tcp": "tcp-connect"}


def parse_connection_url(url: str) -> ConnectionEndpoint:
    """Check a MAVSDK connection URL and say what it occupies; ConfigError naming the allowed forms otherwise."""
    allowed = (
        "udpin://HOST:PORT (e.g. udpin://0.0.0.0:14540), udpout://HOST:PORT, tcpin://HOST:PORT, tcpout://HOST:PORT, "
        "serial:///dev/ttyUSB0[:BAUD]"
    )
    scheme, sep, rest = url.partition("://")
    if not sep:
        raise ConfigError(f"connection URL {url!r} has no scheme; allowed: {allowed}")
    scheme = scheme.lower()
    if scheme in ("serial", "serial_flowcontrol"):
        device = rest.rsplit(":", 1)[0] if rest.count(":") else rest
        if not device:
            raise ConfigError(f"connection URL {url!r} names no serial device; allowed: {allowed}")
        return ConnectionEndpoint("serial", device, 0)
    kind = _LISTEN_SCHEMES.get(scheme) or _CONNECT_SCHEMES.get(scheme)
    if kind is None:
        raise ConfigError(f"connection URL {url!r} has unknown scheme {scheme!r}; allowed: {allowed}")
    try:
        parts = urlsplit(f"{scheme}://{rest}")
        port = parts.port
    except ValueError:
        port = None
    if port is None or not 1 <= port <= 65535:
        raise ConfigError(f"connection URL {url!r} needs a port in 1..65535; allowed: {allowed}")
    host = parts.hostname or "0.0.0.0"
    if kind in ("udp-send", "tcp-connect") and not parts.hostname:
        raise ConfigError(f"connection URL {url!r} needs a host to send to; allowed: {allowed}")
    return ConnectionEndpoint(kind, host, port)


PX4_LOCAL_PORT_OFFSET = 40
"""PX4 SITL instance K (and ``swarmctl sim`` by default) binds its own end of the API link on 14580+K: the API
port plus 40."""


def _local_port_hint(port: int, endpoints: Sequence[ConnectionEndpoint]) -> str:
    """Why a listen port of ours may be taken: it is the local port of the vehicle that sends to port - 40."""
    ours = {e.port for e in endpoints if e.kind == "udp-listen"}
    if port - PX4_LOCAL_PORT_OFFSET not in ours:
        return ""
    return (
        f" (probably as the simulator's or PX4's own local port of the vehicle that sends to "
        f"{port - PX4_LOCAL_PORT_OFFSET}: they bind API port + {PX4_LOCAL_PORT_OFFSET}, so more than "
        f"{PX4_LOCAL_PORT_OFFSET} vehicles collide; start `swarmctl sim` with --local-base-port 0)"
    )


def _udp_port_in_use(host: str, port: int) -> bool:
    """True when another socket already holds the UDP port (the bind MAVSDK would do fails)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind((host, port))
        except OSError as exc:
            if exc.errno in (errno.EADDRINUSE, errno.EACCES):
                return True
            raise ConfigError(f"cannot listen on UDP {host}:{port}: {exc.strerror}") from exc
    return False


# --------------------------------------------------------------------------------------------------------------
# Errors: the one place MAVSDK's exceptions become ours

_LINK_RESULTS = frozenset({"NO_SYSTEM", "CONNECTION_ERROR"})
_TIMEOUT_RESULTS = frozenset({"TIMEOUT"})


def map_mavsdk_error(exc: BaseException, vehicle: str, what: str) -> SwarmError:
    """Our error for a MAVSDK exception raised while doing ``what`` on ``vehicle``; keeps MAVSDK's result name.

    ``ActionError`` / ``OffboardError`` / ``TelemetryError`` (anything with a ``.result`` enum): TIMEOUT ->
    NoAnswer (a CommandTimeout: never acknowledged, safe to ask again), NO_SYSTEM / CONNECTION_ERROR -> BackendError (link), everything else (COMMAND_DENIED, BUSY,
    NO_SETPOINT_SET, FAILED, ...) -> CommandRefused. ``MavsdkConnectionError``: BIND_ERROR -> ConfigError (port in
    use), a bad URL -> ConfigError, otherwise ConnectError.
    """
    if isinstance(exc, MavsdkConnectionError):
        text = str(exc)
        if "BIND_ERROR" in text:
            return ConfigError(f"{vehicle}: cannot listen for {what}: port already in use (BIND_ERROR)")
        if "URL_INVALID" in text or "INVALID" in text:
            return ConfigError(f"{vehicle}: MAVSDK rejected {what}: {text}")
        return ConnectError(f"{what} failed: {text}", vehicle)
    result = getattr(exc, "result", None)
    name = getattr(result, "name", None)
    if name is None:
        return BackendError(f"{what} failed: {type(exc).__name__}: {exc}", vehicle)
    if name in _TIMEOUT_RESULTS:
        return NoAnswer(f"{what}: no answer ({name})", vehicle)
    if name in _LINK_RESULTS:
        return BackendError(f"{what} failed, link down: {name}", vehicle)
    return CommandRefused(f"{what} refused: {name}", vehicle)


@contextlib.asynccontextmanager
async def mavsdk_errors(vehicle: str, what: str, timeout_s: float) -> AsyncIterator[None]:
    """Bound the body by ``timeout_s`` and map every MAVSDK exception (and the timeout) into swarmctl.errors."""
    try:
        async with asyncio.timeout(timeout_s):
            yield
    except TimeoutError as exc:
        raise NoAnswer(f"{what}: no answer within {timeout_s:g} s", vehicle) from exc
    except MavsdkError as exc:
        raise map_mavsdk_error(exc, vehicle, what) from exc
    except (RuntimeError, ValueError) as exc:  # e.g. a plugin used after the core was destroyed
        raise BackendError(f"{what}: {exc}", vehicle) from exc


def _set_core_timeout(core: Mavsdk, attempt_s: float) -> None:
    """Set MAVSDK's wait per command send on the core (``mavsdk_set_timeout_s`` of the C API, which the Python
    binding does not wrap). The one place that reaches into the binding: without the handle, MAVSDK keeps its
    0.5 s, said in the log."""
    if math.isclose(attempt_s, MAVSDK_ATTEMPT_S):
        return
    raw = getattr(core, "_mavsdk", None)
    lib, handle = getattr(raw, "_lib", None), getattr(raw, "_handle", None)
    setter = getattr(lib, "mavsdk_set_timeout_s", None)
    if setter is None or not handle:
        log.warning("cannot set MAVSDK's command timeout to %.2f s (binding changed): it stays %.1f s per send",
                    attempt_s, MAVSDK_ATTEMPT_S)
        return
    setter.argtypes = [ctypes.c_void_p, ctypes.c_double]
    setter.restype = None
    setter(handle, float(attempt_s))
    log.info("MAVSDK's wait per command send: %.2f s (%d sends)", attempt_s, MAVSDK_SENDS)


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
# Timeouts


MAVSDK_SENDS = 4
"""MAVSDK sends a command this many times (3 retries), waiting ``command_attempt_s`` after each, before TIMEOUT."""
MAVSDK_ATTEMPT_S = 0.5
"""MAVSDK's own wait for a COMMAND_ACK per send (its ``DEFAULT_TIMEOUT_S``)."""
SMALL_SWARM = 10
"""Up to this many vehicles on one core, MAVSDK's own timing and our 5 s bound hold (measured on PX4 SITL)."""
ATTEMPT_PER_VEHICLE_S = 0.02
"""Beyond SMALL_SWARM, each vehicle on the core adds this to the wait per send (its streams share the core's one
I/O thread and the autopilots' or simulator's CPU with the acknowledgement): 2.3 s per send, 10.2 s per request
at N = 100. A budget, to be calibrated on a full machine at N = 100."""
MAVSDK_COMMAND_CONCURRENCY = 16
"""Requests let into one core at once (see the module's docstring); the rest wait their turn in the swarm."""


@dataclass(frozen=True)
class MavsdkTimeouts:
    """Bounds of every awaited step. PX4 acknowledges in milliseconds; MAVSDK retries a dead link for ~2 s.

    The defaults are for a small swarm; :class:`MavsdkSwarm` sizes them for its own (:meth:`for_swarm`) unless
    it is given timeouts."""

    command_s: float = 5.0
    """One MAVSDK request (arm, takeoff, land, hold, mode change, parameter set) until its answer, from the
    moment it is let into the core (not while it waits its turn)."""
    command_attempt_s: float = MAVSDK_ATTEMPT_S
    """MAVSDK's wait for an acknowledgement per send, set on the core (it sends MAVSDK_SENDS times)."""
    setpoint_s: float = 1.0
    """One ``set_velocity_ned`` (a send, no answer)."""
    mode_confirm_s: float = 3.0
    """How long a mode change may take to show in telemetry (PX4 reports the mode at ~1 Hz)."""
    offboard_attempts: int = 1
    """How many times one start_offboard call asks (and waits for OFFBOARD) before it gives up. The fleet retries
    a refused start itself, with backoff: that is the one retry layer, so this stays 1 under a fleet (more only
    for a vehicle driven without one)."""
    takeoff_margin_s: float = 20.0
    takeoff_climb_mps: float = 0.7
    """takeoff waits at most ``takeoff_margin_s + altitude / takeoff_climb_mps`` (PX4 climbs at MPC_TKO_SPEED)."""
    takeoff_altitude_tolerance_m: float = 0.5
    disconnect_s: float = 3.0
    poll_s: float = 0.1
    """Polling period while waiting for discovery, health and mode changes."""

    def __post_init__(self) -> None:
        for name in (
            "command_s",
            "command_attempt_s",
            "setpoint_s",
            "mode_confirm_s",
            "takeoff_margin_s",
            "takeoff_climb_mps",
            "takeoff_altitude_tolerance_m",
            "disconnect_s",
            "poll_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"MavsdkTimeouts.{name} must be a finite number > 0, got {value!r}")
        if self.offboard_attempts < 1:
            raise ConfigError(f"MavsdkTimeouts.offboard_attempts must be >= 1, got {self.offboard_attempts}")

    def for_swarm(self, vehicles: int) -> MavsdkTimeouts:
        """These bounds for ``vehicles`` on one core: beyond SMALL_SWARM, MAVSDK's wait per send grows by
        ATTEMPT_PER_VEHICLE_S a vehicle, and one request may take all of MAVSDK's sends plus a second (so that
        MAVSDK's own TIMEOUT, with its result name, is what a silent vehicle reports)."""
        extra = max(0, vehicles - SMALL_SWARM)
        attempt_s = self.command_attempt_s + ATTEMPT_PER_VEHICLE_S * extra
        command_s = max(self.command_s, MAVSDK_SENDS * attempt_s + 1.0)
        return dataclasses.replace(self, command_attempt_s=attempt_s, command_s=command_s)


# --------------------------------------------------------------------------------------------------------------
# One vehicle

_FLIGHT_MODES = {mode.name: mode for mode in FlightMode}
_LANDED_STATES = {state.name: state for state in LandedState}


def _flight_mode(mode: MavsdkFlightMode) -> FlightMode:
    # MAVSDK's enum is larger (MISSION, ALTCTL, ACRO ...); what we do not distinguish is UNKNOWN.
    return _FLIGHT_MODES.get(mode.name, FlightMode.UNKNOWN)


def _landed_state(state: MavsdkLandedState) -> LandedState:
    return _LANDED_STATES.get(state.name, LandedState.UNKNOWN)


@dataclass
class _Sample:
    """The latest value of one stream and when it arrived (loop time)."""

    value: Any = None
    time_s: float = -math.inf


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
        self._telemetry_plugin: TelemetryAsync | None = None
        self._action: ActionAsync | None = None
        self._offboard: OffboardAsync | None = None
        self._pumps: list[asyncio.Task[None]] = []
        self._samples: dict[str, _Sample] = {}
        self.stream_restarts: dict[str, int] = {}
        """How many times each telemetry stream failed or ended and was subscribed again."""
        self._connected = False
        self._setpoint_streamed = False
        self._last_setpoint = VelocityNedYaw(0.0, 0.0, 0.0, 0.0)
        self._ned_cache: tuple[Any, GeoPoint | None, tuple[float, float, float]] | None = None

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

    @property
    def command_concurrency(self) -> int:
        """Commands the whole swarm lets into its core at once (the fleet sizes its plural operations by it)."""
        return self._swarm.command_concurrency

    @property
    def command_timeout_s(self) -> float:
        """The bound on one request once it is let into the core (sized for the swarm)."""
        return self._swarm.timeouts.command_s

    # -- telemetry ------------------------------------------------------------------------------------------

    def _sample(self, stream: str) -> _Sample:
        return self._samples.get(stream) or _Sample()

    @property
    def global_position(self) -> GeoPoint | None:
        """The latest global position (None before the first valid sample)."""
        position = self._sample("position").value
        if position is None or not (
            math.isfinite(position.latitude_deg) and math.isfinite(position.longitude_deg)
        ):
            return None
        return GeoPoint(position.latitude_deg, position.longitude_deg, position.absolute_altitude_m)

    def _climbed_m(self, start_alt_m: float) -> float:
        """Height gained since ``start_alt_m`` (AMSL); falls back to height above home without a start."""
        if not math.isfinite(start_alt_m):
            return self.relative_altitude_m
        now_pos = self.global_position
        return math.nan if now_pos is None else now_pos.alt_m - start_alt_m

    @property
    def relative_altitude_m(self) -> float:
        """Height above home (PX4 resets home at arming), NaN before the first sample."""
        position = self._sample("position").value
        return math.nan if position is None else float(position.relative_altitude_m)

    def _position_ned(self) -> tuple[float, float, float]:
        position = self._sample("position").value
        origin = self._swarm.origin
        if position is None or origin is None:
            return _NAN3
        cache = self._ned_cache
        if cache is not None and cache[0] is position and cache[1] is origin:
            return cache[2]
        geo = self.global_position
        ned = _NAN3 if geo is None else tuple(float(x) for x in geodetic_to_ned(geo, origin))
        self._ned_cache = (position, origin, ned)  # type: ignore[assignment]
        return ned  # type: ignore[return-value]

    @property
    def telemetry(self) -> Telemetry:
        if self._system is None:
            return EMPTY_TELEMETRY
        position = self._sample("position")
        velocity_sample = self._sample("position_velocity_ned")
        velocity = velocity_sample.value
        mode = self._sample("flight_mode").value
        landed = self._sample("landed_state").value
        battery = self._sample("battery").value
        return Telemetry(
            # The older of the two motion streams: if either stalls, the vehicle's state is stale.
            timestamp_s=position.time_s if velocity is None else min(position.time_s, velocity_sample.time_s),
            position_ned=self._position_ned(),
            velocity_ned=(
                _NAN3
                if velocity is None
                else (velocity.velocity.north_m_s, velocity.velocity.east_m_s, velocity.velocity.down_m_s)
            ),
            armed=bool(self._sample("armed").value),
            in_air=bool(self._sample("in_air").value),
            landed_state=LandedState.UNKNOWN if landed is None else _landed_state(landed),
            flight_mode=FlightMode.UNKNOWN if mode is None else _flight_mode(mode),
            battery_pct=math.nan if battery is None else float(battery.remaining_percent),
            connected=self._connected,
        )

    def _mode_since(self, since_s: float) -> FlightMode | None:
        """The flight mode if it was reported after ``since_s`` (a report from before says nothing new)."""
        sample = self._sample("flight_mode")
        if sample.value is None or sample.time_s <= since_s:
            return None
        return _flight_mode(sample.value)

    # -- pumps ----------------------------------------------------------------------------------------------

    def _start_pumps(self, telemetry: TelemetryAsync, system: System) -> None:
        streams: dict[str, Callable[[], AsyncIterator[Any]]] = {
            "position": telemetry.subscribe_position,
            "position_velocity_ned": telemetry.subscribe_position_velocity_ned,
            "flight_mode": telemetry.subscribe_flight_mode,
            "armed": telemetry.subscribe_armed,
            "in_air": telemetry.subscribe_in_air,
            "landed_state": telemetry.subscribe_landed_state,
            "battery": telemetry.subscribe_battery,
            "health": telemetry.subscribe_health,
        }
        for stream, subscribe in streams.items():
            self._pumps.append(
                asyncio.create_task(self._pump(stream, subscribe), name=f"{self._name}:{stream}")
            )
        self._pumps.append(asyncio.create_task(self._watch_link(system), name=f"{self._name}:link"))

    async def _pump(self, stream: str, subscribe: Callable[[], AsyncIterator[Any]]) -> None:
        """Keep the latest value of one stream. A stream that fails (or ends) is subscribed again after a short
        pause, each time logged, so mode, armed or landed never freeze silently at their last value."""
        # One subscription per stream per vehicle (a second one on the same system would replace the first).
        loop = asyncio.get_running_loop()
        sample = self._samples.setdefault(stream, _Sample())
        pause_s = self._swarm.timeouts.poll_s
        while True:
            try:
                async for value in subscribe():
                    sample.value = value
                    sample.time_s = loop.time()
                    pause_s = self._swarm.timeouts.poll_s
                reason = "ended"
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # noqa: BLE001 - MAVSDK's stream errors are many; each is resubscribed
                reason = f"failed ({type(exc).__name__}: {exc})"
            self.stream_restarts[stream] = self.stream_restarts.get(stream, 0) + 1
            log.warning(
                "%s: telemetry stream %s %s; subscribing again in %.1f s", self._name, stream, reason, pause_s
            )
            await asyncio.sleep(pause_s)
            pause_s = min(2.0 * pause_s, 2.0)

    async def _watch_link(self, system: System) -> None:
        # is_connected_state() yields only changes: subscribe first, then read the current value.
        changes = system.is_connected_state()
        next_change = asyncio.ensure_future(anext(changes))
        try:
            await asyncio.sleep(0)  # lets the generator make its subscription before we read
            self._connected = await system.is_connected()
            while True:
                connected = await next_change
                if connected != self._connected:
                    log.info(
                        "%s: link %s", self._name, "restored" if connected else "lost (heartbeat timeout)"
                    )
                self._connected = connected
                if not connected:
                    await self._zero_resent_setpoint()
                next_change = asyncio.ensure_future(anext(changes))
        except Exception as exc:  # noqa: BLE001 - without a watcher nobody can tell the link is alive
            log.warning("%s: link watcher failed (%r): treating the link as lost", self._name, exc)
            self._connected = False
        finally:
            next_change.cancel()
            with contextlib.suppress(asyncio.CancelledError, StopAsyncIteration):
                await next_change
            await changes.aclose()

    async def _zero_resent_setpoint(self) -> None:
        """MAVSDK keeps resending the last setpoint; when the link returns PX4 re-enters offboard by itself and
        would fly it. Make that a zero velocity (hover) until the fleet decides."""
        self._last_setpoint = VelocityNedYaw(0.0, 0.0, 0.0, self._last_setpoint.yaw_deg)
        if self._offboard is None:
            return
        offboard = self._offboard
        zero = self._last_setpoint
        try:
            await self._request(
                "velocity setpoint", lambda: offboard.set_velocity_ned(zero), self._swarm.timeouts.setpoint_s,
                queued=False,
            )
        except BackendError as exc:
            log.debug("%s: zero setpoint not taken: %r", self._name, exc)

    async def _stop_pumps(self) -> None:
        pumps, self._pumps = self._pumps, []
        for task in pumps:
            task.cancel()
        await asyncio.gather(*pumps, return_exceptions=True)

    # -- lifecycle ------------------------------------------------------------------------------------------

    async def connect(self, timeout_s: float) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ConfigError(f"connect timeout_s must be a finite number > 0, got {timeout_s!r}")
        if self._system is not None:
            return
        core = self._swarm._core_or_raise()
        loop = asyncio.get_running_loop()
        waiting_for = f"listening on {self._url}"
        try:
            async with asyncio.timeout(timeout_s):
                # MAVSDK binds UDP with address reuse: a second listener on a port in use is accepted silently
                # (and the datagrams split between the two). So look first, just before binding.
                endpoint = parse_connection_url(self._url)
                if endpoint.kind == "udp-listen" and _udp_port_in_use(endpoint.host, endpoint.port):
                    raise ConfigError(
                        f"{self._name}: cannot listen on {self._url}: UDP port {endpoint.port} is already in use"
                        f"{_local_port_hint(endpoint.port, self._swarm._endpoints)}"
                    )
                try:
                    self._handle = await core.add_any_connection(self._url)
                except MavsdkError as exc:
                    raise map_mavsdk_error(exc, self._name, f"connection {self._url}") from exc
                wanted = (
                    f"sysid {self._expected_sysid}" if self._expected_sysid is not None else "any autopilot"
                )
                waiting_for = f"a heartbeat from {wanted} on {self._url}"
                system = await self._discover(core)
                self._system = system
                self._telemetry_plugin = TelemetryAsync(system)
                self._action = ActionAsync(system)
                self._offboard = OffboardAsync(system)
                self._start_pumps(self._telemetry_plugin, system)
                waiting_for = f"sysid {self._sysid} to be ready to arm"
                while True:
                    missing = self._not_ready()
                    if not missing:
                        break
                    waiting_for = f"sysid {self._sysid} to be ready to arm (missing: {', '.join(missing)})"
                    await asyncio.sleep(self._swarm.timeouts.poll_s)
        except TimeoutError:
            await self._teardown()
            raise ConnectError(
                f"not ready within {timeout_s:g} s: waited for {waiting_for}", self._name
            ) from None
        except BaseException:
            await self._teardown()
            raise
        self._swarm._vehicle_ready(self)
        log.info("%s: connected to sysid %s on %s at %.1f s", self._name, self._sysid, self._url, loop.time())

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

    def _not_ready(self) -> list[str]:
        missing = []
        if not self._connected:
            missing.append("heartbeat")
        health = self._sample("health").value
        if health is None:
            missing.append("health report")
        else:
            if not health.is_global_position_ok:
                missing.append("global position")
            if not health.is_home_position_ok:
                missing.append("home position")
            if not health.is_armable:
                missing.append("armable")
        if self.global_position is None:
            missing.append("position sample")
        return missing

    async def _teardown(self) -> None:
        await self._stop_pumps()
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
        self._connected = False
        self._setpoint_streamed = False
        self._samples = {}
        self._ned_cache = None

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
        async with self._swarm._request_slots, mavsdk_errors(self._name, what, timeout):
            return await call()
        raise AssertionError("unreachable")  # pragma: no cover

    async def arm(self) -> None:
        action, _ = self._plugins()
        await self._request("arm", action.arm)

    async def takeoff(self, altitude_m: float) -> None:
        if not (math.isfinite(altitude_m) and altitude_m > 0):
            raise ConfigError(f"takeoff altitude_m must be a finite number > 0, got {altitude_m!r}")
        action, _ = self._plugins()
        timeouts = self._swarm.timeouts
        loop = asyncio.get_running_loop()
        await self._request("set takeoff altitude", lambda: action.set_takeoff_altitude(float(altitude_m)))
        commanded_s = loop.time()
        # The climb is measured from the AMSL altitude now, not against HOME: PX4 moves HOME during the climb
        # (recorded: 2.3 m within 2 s), so relative_altitude_m can read short or long of the real climb.
        start = self.global_position
        start_alt_m = start.alt_m if start is not None else math.nan
        await self._request("takeoff", action.takeoff)
        bound_s = timeouts.takeoff_margin_s + altitude_m / timeouts.takeoff_climb_mps
        target_m = altitude_m - timeouts.takeoff_altitude_tolerance_m
        reached_s: float | None = None
        climbing_seen_s: float | None = None
        try:
            async with asyncio.timeout(bound_s):
                while True:
                    if not self._connected:
                        raise CommandTimeout("link lost during takeoff (heartbeat timeout)", self._name)
                    if reached_s is None and self._climbed_m(start_alt_m) >= target_m:
                        reached_s = loop.time()
                    mode = self._sample("flight_mode")
                    reported = (
                        None if mode.value is None or mode.time_s <= commanded_s else _flight_mode(mode.value)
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
            raise CommandTimeout(
                f"takeoff to {altitude_m:g} m did not end in HOLD within {bound_s:g} s "
                f"(height {self.relative_altitude_m:.2f} m, mode {self.telemetry.flight_mode.name})",
                self._name,
            ) from None

    async def set_velocity_ned(self, velocity_ned: tuple[float, float, float], yaw_deg: float) -> None:
        north, east, down = (float(v) for v in velocity_ned)
        if not all(math.isfinite(v) for v in (north, east, down, float(yaw_deg))):
            raise ConfigError(f"velocity_ned and yaw_deg must be finite, got {velocity_ned!r}, {yaw_deg!r}")
        _, offboard = self._plugins()
        setpoint = VelocityNedYaw(north, east, down, float(yaw_deg))
        await self._request(
            "velocity setpoint", lambda: offboard.set_velocity_ned(setpoint), self._swarm.timeouts.setpoint_s,
            queued=False,
        )
        self._last_setpoint = setpoint
        self._setpoint_streamed = True

    async def start_offboard(self) -> None:
        _, offboard = self._plugins()
        if not self._setpoint_streamed:
            # What PX4 (and MAVSDK, NO_SETPOINT_SET) do: no offboard without a setpoint stream.
            raise CommandRefused("offboard start refused: no velocity setpoint streamed yet", self._name)
        timeouts = self._swarm.timeouts
        loop = asyncio.get_running_loop()
        seen = FlightMode.UNKNOWN
        for attempt in range(1, timeouts.offboard_attempts + 1):
            # MAVSDK stops its own resend once the vehicle left OFFBOARD: prime it again with the last setpoint.
            await self._request(
                "velocity setpoint",
                lambda last=self._last_setpoint: offboard.set_velocity_ned(last),  # type: ignore[misc]
                timeouts.setpoint_s,
                queued=False,
            )
            asked_s = loop.time()
            await self._request("offboard start", offboard.start)
            deadline = asked_s + timeouts.mode_confirm_s
            while loop.time() < deadline:
                mode = self._mode_since(asked_s)
                if mode is FlightMode.OFFBOARD:
                    return
                if mode is not None:
                    seen = mode
                await asyncio.sleep(timeouts.poll_s)
            log.warning(
                "%s: offboard start acknowledged but mode is %s (attempt %d)", self._name, seen.name, attempt
            )
        raise CommandRefused(
            f"offboard start acknowledged but the mode stayed {seen.name} after {timeouts.offboard_attempts} attempts",
            self._name,
        )

    async def stop_offboard(self) -> None:
        _, offboard = self._plugins()
        loop = asyncio.get_running_loop()
        asked_s = loop.time()
        await self._request("offboard stop", offboard.stop)
        self._setpoint_streamed = False
        await self._confirm_left_offboard(asked_s, "offboard stop")

    async def _confirm_left_offboard(self, asked_s: float, what: str) -> None:
        timeouts = self._swarm.timeouts
        try:
            async with asyncio.timeout(timeouts.mode_confirm_s):
                while self._mode_since(asked_s) in (None, FlightMode.OFFBOARD):
                    await asyncio.sleep(timeouts.poll_s)
        except TimeoutError:
            raise CommandTimeout(
                f"{what} acknowledged but the mode is still OFFBOARD after {timeouts.mode_confirm_s:g} s",
                self._name,
            ) from None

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
    ) -> None:
        urls = list(urls)
        if not urls:
            raise ConfigError("MavsdkSwarm needs at least one connection URL")
        endpoints: dict[ConnectionEndpoint, str] = {}
        for url in urls:
            endpoint = parse_connection_url(url)
            if endpoint in endpoints:
                raise ConfigError(
                    f"connection URLs {endpoints[endpoint]!r} and {url!r} both use {endpoint}: one per vehicle"
                )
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

        self._urls = urls
        self._origin = origin
        self._workers = workers
        self.timeouts = timeouts or MavsdkTimeouts().for_swarm(len(urls))
        """Given, or sized for this many vehicles on one core (:meth:`MavsdkTimeouts.for_swarm`)."""
        self.command_concurrency = command_concurrency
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
            raise ConfigError(
                f"{vehicle.name} is {math.hypot(north, east):.0f} m away and {-down:.1f} m above the mission "
                f"origin {self._origin}; allowed: within {MAX_ORIGIN_DISTANCE_M:g} m and "
                f"{MAX_ORIGIN_HEIGHT_M:g} m of it (check origin.alt: it is metres above mean sea level)"
            )

    # -- lifecycle ------------------------------------------------------------------------------------------

    async def __aenter__(self) -> Self:
        for endpoint, url in zip(self._endpoints, self._urls):
            if endpoint.kind == "udp-listen" and _udp_port_in_use(endpoint.host, endpoint.port):
                raise ConfigError(
                    f"cannot listen on {url}: UDP port {endpoint.port} is already in use by another program"
                    f"{_local_port_hint(endpoint.port, self._endpoints)}"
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
            _set_core_timeout(self._core, self.timeouts.command_attempt_s)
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
