"""One vehicle's MAVSDK telemetry: the latest value of each stream, the link watcher, and the snapshot
(:class:`~swarmctl.vehicles.base.Telemetry`) assembled from them without awaiting.

Each stream is a callback on MAVSDK's own callback thread that keeps the latest value and its arrival time, and
nothing more: the fleet reads the latest sample each tick, so no sample needs to wake the event loop. MAVSDK's
asyncio generators cost a loop wake-up, a queue and a generator step per sample (at 100 vehicles, 8,000 a second
for the two motion streams alone). The status texts, each of which is kept, still come through a pump task.

Positions come only from the GLOBAL position stream, projected into the swarm's common NED frame about its origin;
velocities from the same message, GLOBAL_POSITION_INT (MAVSDK's ``velocity_ned``: PX4 fills it from the local
position estimate's velocity, north-east-down, in cm/s), so LOCAL_POSITION_NED need not come at all: at 100
vehicles it was 2,000 messages and callbacks a second, 9 % of a core for MAVSDK's threads (measured idle).
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import logging
import math
import threading
from collections import deque
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Any

from mavsdk.asyncio import System
from mavsdk.asyncio.plugins.telemetry import FlightMode as MavsdkFlightMode
from mavsdk.asyncio.plugins.telemetry import LandedState as MavsdkLandedState
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import Telemetry as NativeTelemetry

from swarmctl.errors import BackendError
from swarmctl.frames import GeoPoint, geodetic_to_ned
from swarmctl.vehicles.base import (
    SEVERITIES,
    AutopilotMessage,
    FlightMode,
    LandedState,
    Telemetry,
    latest_warning,
)

__all__ = ["LINK_RECHECK_S", "REASON_WINDOW_S", "TelemetryStreams", "flight_mode", "keep_thread_state", "native_plugin", "stream_rates"]

log = logging.getLogger(__name__)

_NAN3 = (math.nan, math.nan, math.nan)

_FLIGHT_MODES = {mode.name: mode for mode in FlightMode}
_LANDED_STATES = {state.name: state for state in LandedState}
_KEPT_MESSAGES = 50
"""How many of the autopilot's status texts are kept (the most recent ones)."""
REASON_WINDOW_S = 10.0
"""An error quotes PX4's most recent warning from this long before it (PX4's reason for what it did)."""
LATEST_STREAMS = (
    "position", "velocity_ned", "flight_mode", "armed", "in_air", "landed_state", "battery", "health",
)
"""The streams of which only the latest value matters (each kept by a callback on MAVSDK's thread)."""

LINK_RECHECK_S = 1.0
"""The link watcher reads MAVSDK's connection state at least this often, whether a change event came or not."""

_FOREIGN_THREAD = threading.local()
"""Per thread: whether :func:`keep_thread_state` made this thread's Python thread state permanent."""


def keep_thread_state() -> bool:
    """Make the calling foreign thread's Python thread state permanent; True on the call that did.

    MAVSDK calls back from its own C++ thread, through ctypes: for a thread Python did not start, every callback
    creates a Python thread state and deletes it on return (``PyGILState_Ensure``/``Release``). At 100 vehicles
    that was about 4,000 thread states a second, and keeping one per thread saves about 5 % of a core (measured
    on `swarmctl sim`). One ``PyGILState_Ensure`` never released keeps it: later callbacks only take and drop
    the GIL. A thread-local flag can only persist on a kept state, so the flag is the proof as well."""
    if getattr(_FOREIGN_THREAD, "kept", False):
        return False
    ensure = ctypes.pythonapi.PyGILState_Ensure
    ensure.restype = ctypes.c_int
    ensure()
    _FOREIGN_THREAD.kept = True
    return True


LEAN_ABOVE_VEHICLES = 10
"""A swarm of more vehicles than this on one core asks each vehicle for lean stream rates by default."""
LEAN_MOTION_HZ = 20.0
"""The lean rate of the motion stream, GLOBAL_POSITION_INT (PX4: 50 Hz): position and velocity, in one message."""
UNREAD_STREAM_HZ = 1.0
"""The lean rate of the streams swarmctl does not read: LOCAL_POSITION_NED (PX4: 30 Hz), attitude (ATTITUDE 100 Hz,
ATTITUDE_QUATERNION 50), ALTITUDE and VFR_HUD (10 Hz each), GPS_RAW_INT (8 Hz)."""


def stream_rates(vehicles: int, motion_hz: float | None) -> dict[str, float]:
    """The rates (Hz, by MAVSDK's ``set_rate_...`` name) to ask each vehicle for; empty: PX4's own.

    ``motion_hz`` None sizes them for the swarm: PX4's own up to :data:`LEAN_ABOVE_VEHICLES` vehicles, lean
    beyond: about 39 messages a second from each vehicle instead of 270, which MAVSDK's one I/O thread parses and
    a simulator on the same machine must make (at 100 vehicles neither kept up). 0 keeps PX4's own at any size."""
    if motion_hz is None:
        if vehicles <= LEAN_ABOVE_VEHICLES:
            return {}
        motion_hz = LEAN_MOTION_HZ
    if motion_hz == 0:
        return {}
    return {
        "position": motion_hz,  # GLOBAL_POSITION_INT: MAVSDK's position and velocity_ned streams both
        "position_velocity_ned": UNREAD_STREAM_HZ,  # LOCAL_POSITION_NED
        "attitude_euler": UNREAD_STREAM_HZ,
        "attitude_quaternion": UNREAD_STREAM_HZ,
        "altitude": UNREAD_STREAM_HZ,
        "fixedwing_metrics": UNREAD_STREAM_HZ,
        "gps_info": UNREAD_STREAM_HZ,  # GPS_RAW_INT
    }


def flight_mode(mode: MavsdkFlightMode) -> FlightMode:
    # MAVSDK's enum is larger (MISSION, ALTCTL, ACRO ...); what we do not distinguish is UNKNOWN.
    return _FLIGHT_MODES.get(mode.name, FlightMode.UNKNOWN)


def _landed_state(state: MavsdkLandedState) -> LandedState:
    return _LANDED_STATES.get(state.name, LandedState.UNKNOWN)


@dataclass(slots=True)
class _Sample:
    """The latest value of one stream and when it arrived (loop time)."""

    value: Any = None
    time_s: float = -math.inf


def native_plugin(wrapper: Any) -> Any:
    """The native plugin under one of MAVSDK's asyncio wrappers (``TelemetryAsync``, ``OffboardAsync``): the one
    instance for the system (a second offboard plugin would resend setpoints on its own). Its calls do not go
    through the wrapper's thread pool, and its subscriptions call back on MAVSDK's thread."""
    plugin = getattr(wrapper, "_plugin", None)
    if plugin is None:
        raise BackendError(f"this mavsdk ({type(wrapper).__module__}) has no native plugin under {type(wrapper).__name__}")
    return plugin


class TelemetryStreams:
    """The latest value of each telemetry stream of one vehicle, and whether its link is up.

    ``origin()`` is the swarm's common NED origin (None until known), ``poll_s()`` its polling period;
    ``on_link_lost`` is awaited each time the link watcher sees the heartbeat time out."""

    def __init__(
        self,
        name: str,
        origin: Callable[[], GeoPoint | None],
        poll_s: Callable[[], float],
        on_link_lost: Callable[[], Awaitable[None]],
    ) -> None:
        self._name = name
        self._origin = origin
        self._poll_s = poll_s
        self._on_link_lost = on_link_lost
        self._pumps: list[asyncio.Task[None]] = []
        self._subscriptions: list[tuple[NativeTelemetry, str, Any]] = []
        self.samples: dict[str, _Sample] = {}
        self.stream_restarts: dict[str, int] = {}
        """How many times each telemetry stream failed or ended and was subscribed again."""
        self.connected = False
        self._ned_cache: tuple[Any, GeoPoint | None, tuple[float, float, float]] | None = None
        self.messages: deque[AutopilotMessage] = deque(maxlen=_KEPT_MESSAGES)
        """The autopilot's most recent status texts, oldest first."""
        self._unread: deque[AutopilotMessage] = deque(maxlen=_KEPT_MESSAGES)

    def sample(self, stream: str) -> _Sample:
        return self.samples.get(stream) or _Sample()

    # -- what the streams say -------------------------------------------------------------------------------

    @property
    def global_position(self) -> GeoPoint | None:
        """The latest global position (None before the first valid sample)."""
        position = self.sample("position").value
        if position is None or not (
            math.isfinite(position.latitude_deg) and math.isfinite(position.longitude_deg)
        ):
            return None
        return GeoPoint(position.latitude_deg, position.longitude_deg, position.absolute_altitude_m)

    def climbed_m(self, start_alt_m: float) -> float:
        """Height gained since ``start_alt_m`` (AMSL); falls back to height above home without a start."""
        if not math.isfinite(start_alt_m):
            return self.relative_altitude_m
        now_pos = self.global_position
        return math.nan if now_pos is None else now_pos.alt_m - start_alt_m

    @property
    def relative_altitude_m(self) -> float:
        """Height above home (PX4 resets home at arming), NaN before the first sample."""
        position = self.sample("position").value
        return math.nan if position is None else float(position.relative_altitude_m)

    def _position_ned(self) -> tuple[float, float, float]:
        position = self.sample("position").value
        origin = self._origin()
        if position is None or origin is None:
            return _NAN3
        cache = self._ned_cache
        if cache is not None and cache[0] is position and cache[1] is origin:
            return cache[2]
        geo = self.global_position
        ned = _NAN3 if geo is None else tuple(float(x) for x in geodetic_to_ned(geo, origin))
        self._ned_cache = (position, origin, ned)  # type: ignore[assignment]
        return ned  # type: ignore[return-value]

    def geodetic(self) -> tuple[float, float, float]:
        """The latest position as (latitude deg, longitude deg, altitude m AMSL), NaN before the first sample:
        what the swarm projects for every vehicle at once (:meth:`MavsdkSwarm.telemetry_arrays`)."""
        position = self.sample("position").value
        if position is None:
            return _NAN3
        return (position.latitude_deg, position.longitude_deg, position.absolute_altitude_m)

    def snapshot(self, project: bool = True) -> Telemetry:
        """The latest telemetry; without ``project`` its position is left NaN (the caller projects it)."""
        position = self.sample("position")
        velocity_sample = self.sample("velocity_ned")
        velocity = velocity_sample.value
        mode = self.sample("flight_mode").value
        landed = self.sample("landed_state").value
        battery = self.sample("battery").value
        return Telemetry(
            # The older of the two samples (MAVSDK calls back for each): if either stalls, the state is stale.
            timestamp_s=position.time_s if velocity is None else min(position.time_s, velocity_sample.time_s),
            position_ned=self._position_ned() if project else _NAN3,
            velocity_ned=(
                _NAN3
                if velocity is None
                else (velocity.north_m_s, velocity.east_m_s, velocity.down_m_s)
            ),
            armed=bool(self.sample("armed").value),
            in_air=bool(self.sample("in_air").value),
            landed_state=LandedState.UNKNOWN if landed is None else _landed_state(landed),
            flight_mode=FlightMode.UNKNOWN if mode is None else flight_mode(mode),
            battery_pct=math.nan if battery is None else float(battery.remaining_percent),
            connected=self.connected,
        )

    def mode_since(self, since_s: float) -> FlightMode | None:
        """The flight mode if it was reported after ``since_s`` (a report from before says nothing new)."""
        sample = self.sample("flight_mode")
        if sample.value is None or sample.time_s <= since_s:
            return None
        return flight_mode(sample.value)

    def not_ready(self) -> list[str]:
        """What is still missing before the vehicle may arm (empty when ready)."""
        missing = []
        if not self.connected:
            missing.append("heartbeat")
        health = self.sample("health").value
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

    def take_messages(self) -> list[AutopilotMessage]:
        """The status texts received since the last call, oldest first."""
        taken = list(self._unread)
        self._unread.clear()
        return taken

    def reason(self, since_s: float) -> str:
        """``; PX4 said: "..."`` with the autopilot's most recent WARNING-or-worse text newer than ``since_s``,
        or nothing: what an error adds to say why PX4 did what it did."""
        message = latest_warning(self.messages, since_s)
        return "" if message is None else f'; PX4 said: "{message.text}"'

    def _keep_message(self, value: Any, time_s: float) -> None:
        severity = getattr(getattr(value, "type", None), "name", None)
        if severity not in SEVERITIES:
            severity = "INFO"
        # PX4 ends some texts with a tab or newline ("Armed by external command\t"): not part of the message.
        message = AutopilotMessage(time_s, str(severity), str(getattr(value, "text", "")).strip())
        self.messages.append(message)
        self._unread.append(message)

    # -- pumps ----------------------------------------------------------------------------------------------

    def start(self, telemetry: TelemetryAsync, system: System) -> None:
        native: NativeTelemetry = native_plugin(telemetry)
        clock = asyncio.get_running_loop().time  # what every sample time is compared with
        samples = self.samples  # a callback still in flight after reset() writes to the old dict, not the new one
        loop_thread = threading.get_ident()  # a fake core may call back on the loop's own thread: nothing to keep

        def keeper(stream: str) -> Callable[[Any, Any], None]:
            def keep(value: Any, _user_data: Any) -> None:
                samples[stream] = _Sample(value, clock())  # one store: a reader sees the value with its time
                if threading.get_ident() != loop_thread:
                    keep_thread_state()

            return keep

        for stream in LATEST_STREAMS:
            subscribe = getattr(native, f"subscribe_{stream}")
            try:
                handle = subscribe(keeper(stream))
            except Exception as exc:  # without the stream the vehicle cannot be flown: say which one
                raise BackendError(f"telemetry stream {stream} could not be subscribed: {exc}", self._name) from exc
            self._subscriptions.append((native, stream, handle))
        self._pumps.append(asyncio.create_task(
            self.pump("status_text", telemetry.subscribe_status_text, self._keep_message),
            name=f"{self._name}:status_text",
        ))
        self._pumps.append(asyncio.create_task(self._watch_link(system), name=f"{self._name}:link"))

    async def pump(
        self,
        stream: str,
        subscribe: Callable[[], AsyncIterator[Any]],
        keep: Callable[[Any, float], None] | None = None,
    ) -> None:
        """Keep the latest value of one stream (and hand each value with its time to ``keep``, if given: the
        status texts keep every one). A stream that fails (or ends) is subscribed again after a short pause,
        each time logged, so mode, armed or landed never freeze silently at their last value."""
        # One subscription per stream per vehicle (a second one on the same system would replace the first).
        loop = asyncio.get_running_loop()
        sample = self.samples.setdefault(stream, _Sample())
        pause_s = self._poll_s()
        while True:
            try:
                async for value in subscribe():
                    sample.value = value
                    sample.time_s = loop.time()
                    if keep is not None:
                        keep(value, sample.time_s)
                    pause_s = self._poll_s()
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
        # MAVSDK's change events wake the watcher; what it believes is always MAVSDK's state read then. The events
        # alone lose changes: MAVSDK adds a subscription on its I/O thread some time after subscribe returns, and
        # a change it handles first reaches nobody (vehicles heard from, yet "missing: heartbeat" for good, in
        # 2 of some 40 study flights on swarmctl sim). So the state is also read every LINK_RECHECK_S.
        changes = system.is_connected_state()
        next_change = asyncio.ensure_future(anext(changes))
        try:
            await asyncio.sleep(0)  # lets the generator make its subscription before we read
            self.connected = await system.is_connected()
            while True:
                done, _ = await asyncio.wait({next_change}, timeout=LINK_RECHECK_S)
                lost_event = False
                if done:
                    lost_event = not next_change.result()
                    next_change = asyncio.ensure_future(anext(changes))
                connected = await system.is_connected()
                if connected != self.connected:
                    # A change seen only by reading is MAVSDK losing an event: said louder, so it is not silent.
                    log.log(
                        logging.INFO if done else logging.WARNING, "%s: link %s%s", self._name,
                        "restored" if connected else "lost (heartbeat timeout)",
                        "" if done else " (MAVSDK's state read; its change event never came)",
                    )
                    self.connected = connected
                    lost_event = lost_event or not connected
                if lost_event:
                    await self._on_link_lost()
        except Exception as exc:  # noqa: BLE001 - without a watcher nobody can tell the link is alive
            log.warning("%s: link watcher failed (%r): treating the link as lost", self._name, exc)
            self.connected = False
        finally:
            next_change.cancel()
            with contextlib.suppress(asyncio.CancelledError, StopAsyncIteration):
                await next_change
            await changes.aclose()

    async def stop(self) -> None:
        subscriptions, self._subscriptions = self._subscriptions, []
        for native, stream, handle in subscriptions:
            getattr(native, f"unsubscribe_{stream}")(handle)  # idempotent, and a no-op once the core is gone
        pumps, self._pumps = self._pumps, []
        for task in pumps:
            task.cancel()
        await asyncio.gather(*pumps, return_exceptions=True)

    def reset(self) -> None:
        """Forget what the streams said (after :meth:`stop`, once the connection is gone)."""
        self.connected = False
        self.samples = {}
        self._ned_cache = None
        self.messages.clear()
