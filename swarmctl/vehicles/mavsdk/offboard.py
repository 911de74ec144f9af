"""One vehicle's offboard control through MAVSDK: the velocity setpoint stream and the OFFBOARD mode.

PX4 rules respected here: offboard starts only after a setpoint was streamed (else
:class:`~swarmctl.errors.CommandRefused`, as PX4 and MAVSDK refuse), and the OFFBOARD mode is confirmed from
telemetry. MAVSDK resends the last setpoint at 20 Hz by itself until the vehicle leaves OFFBOARD; setpoint calls
never report a dead link (MAVSDK returns success), so they go without waiting for a request slot.

A setpoint is handed to the core on the event loop's own thread, through the native plugin under MAVSDK's asyncio
wrapper: the wrapper runs every call in a thread pool, 93 us and a wake-up of the loop per setpoint (2,000 a
second at 100 vehicles and 20 Hz), where the C call only queues the message, measured on ``swarmctl sim``:
1.6 us p50, 3.6 us p99, with the link up and with it dead.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any, Protocol

from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.plugins.offboard import Offboard

from swarmctl.errors import BackendError, CommandRefused, CommandTimeout
from swarmctl.vehicles.base import FlightMode
from swarmctl.vehicles.mavsdk.errors import mavsdk_call_errors
from swarmctl.vehicles.mavsdk.telemetry import REASON_WINDOW_S, TelemetryStreams, native_plugin

if TYPE_CHECKING:
    from swarmctl.vehicles.mavsdk.timeouts import MavsdkTimeouts

__all__ = ["OffboardSetpoints"]

log = logging.getLogger(__name__)


class Request(Protocol):
    """How a vehicle sends one request to the core (:meth:`MavsdkVehicle._request`)."""

    def __call__(
        self, what: str, call: Callable[[], Awaitable[Any]], timeout_s: float | None = None, *, queued: bool = True
    ) -> Awaitable[Any]: ...


class OffboardSetpoints:
    """The setpoint stream of one vehicle (the last setpoint, whether one was streamed) and its OFFBOARD mode."""

    def __init__(
        self, name: str, timeouts: Callable[[], MavsdkTimeouts], streams: TelemetryStreams, request: Request
    ) -> None:
        self._name = name
        self._timeouts = timeouts
        self._streams = streams
        self._request = request
        self.streamed = False
        """A setpoint went out since the vehicle last left OFFBOARD (PX4 starts offboard only then)."""
        self.last = VelocityNedYaw(0.0, 0.0, 0.0, 0.0)

    def _send(self, offboard: OffboardAsync, setpoint: VelocityNedYaw) -> None:
        native: Offboard = native_plugin(offboard)
        with mavsdk_call_errors(self._name, "velocity setpoint"):
            native.set_velocity_ned(setpoint)

    def send(self, offboard: OffboardAsync, setpoint: VelocityNedYaw) -> None:
        """Hand one setpoint to the core (it never waits: no answer comes for a setpoint)."""
        self._send(offboard, setpoint)
        self.last = setpoint
        self.streamed = True

    async def zero_resent(self, offboard: OffboardAsync | None) -> None:
        """MAVSDK keeps resending the last setpoint; when the link returns PX4 re-enters offboard by itself and
        would fly it. Make that a zero velocity (hover) until the fleet decides."""
        self.last = VelocityNedYaw(0.0, 0.0, 0.0, self.last.yaw_deg)
        if offboard is None:
            return
        try:
            self._send(offboard, self.last)
        except BackendError as exc:
            log.debug("%s: zero setpoint not taken: %r", self._name, exc)

    async def start(self, offboard: OffboardAsync) -> None:
        if not self.streamed:
            # What PX4 (and MAVSDK, NO_SETPOINT_SET) do: no offboard without a setpoint stream.
            raise CommandRefused("offboard start refused: no velocity setpoint streamed yet", self._name)
        timeouts = self._timeouts()
        loop = asyncio.get_running_loop()
        seen = FlightMode.UNKNOWN
        for attempt in range(1, timeouts.offboard_attempts + 1):
            # MAVSDK stops its own resend once the vehicle left OFFBOARD: prime it again with the last setpoint.
            self._send(offboard, self.last)
            asked_s = loop.time()
            await self._request("offboard start", offboard.start)
            deadline = asked_s + timeouts.mode_confirm_s
            while loop.time() < deadline:
                mode = self._streams.mode_since(asked_s)
                if mode is FlightMode.OFFBOARD:
                    return
                if mode is not None:
                    seen = mode
                await asyncio.sleep(timeouts.poll_s)
            log.warning(
                "%s: offboard start acknowledged but mode is %s (attempt %d)", self._name, seen.name, attempt
            )
        raise CommandRefused(
            f"offboard start acknowledged but the mode stayed {seen.name} after {timeouts.offboard_attempts} attempts"
            f"{self._streams.reason(loop.time() - REASON_WINDOW_S)}",
            self._name,
        )

    async def stop(self, offboard: OffboardAsync) -> None:
        loop = asyncio.get_running_loop()
        asked_s = loop.time()
        await self._request("offboard stop", offboard.stop)
        self.streamed = False
        await self._confirm_left_offboard(asked_s, "offboard stop")

    async def _confirm_left_offboard(self, asked_s: float, what: str) -> None:
        timeouts = self._timeouts()
        try:
            async with asyncio.timeout(timeouts.mode_confirm_s):
                while self._streams.mode_since(asked_s) in (None, FlightMode.OFFBOARD):
                    await asyncio.sleep(timeouts.poll_s)
        except TimeoutError:
            since_s = asyncio.get_running_loop().time() - REASON_WINDOW_S
            raise CommandTimeout(
                f"{what} acknowledged but the mode is still OFFBOARD after {timeouts.mode_confirm_s:g} s"
                f"{self._streams.reason(since_s)}",
                self._name,
            ) from None
