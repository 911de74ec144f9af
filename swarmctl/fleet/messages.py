"""The autopilots' own messages in the flight log: :class:`AutopilotMessages`.

A few times a second (from the loop's ticks, and while the fleet connects, takes off, lands or secures the
swarm, from a watcher of its own) every vehicle hands over the status texts its autopilot sent since the last
time (:meth:`~swarmctl.vehicles.base.Vehicle.take_messages`). Each becomes an ``autopilot`` event at the time it
arrived, e.g. ``uav2: PX4 CRITICAL: Failsafe activated``; DEBUG texts are dropped. The console shows WARNING and
worse (see :func:`~swarmctl.report.log.console_listener`); INFO and NOTICE go only to ``events.csv``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import AsyncIterator, Sequence

from swarmctl.clock import now
from swarmctl.report.log import FlightLog
from swarmctl.tasks import cancel_and_wait
from swarmctl.vehicles.base import Vehicle

__all__ = ["COLLECT_PERIOD_S", "AutopilotMessages"]

logger = logging.getLogger(__name__)

COLLECT_PERIOD_S = 0.25
"""How often the vehicles' messages are collected."""


class AutopilotMessages:
    """Collects the vehicles' autopilot messages into the flight log; counts the warnings among them."""

    def __init__(self, vehicles: Sequence[Vehicle], log: FlightLog) -> None:
        self._vehicles = list(vehicles)
        self._log = log
        self.warnings = 0
        """WARNING-or-worse messages logged so far."""
        self.logged = 0
        """Messages logged so far (DEBUG ones are not)."""
        self._last_s = -math.inf

    def collect(self) -> None:
        """Log every message the vehicles received since the last collection (at the time each arrived)."""
        for vehicle in self._vehicles:
            try:
                messages = vehicle.take_messages()
            except Exception as exc:  # noqa: BLE001 - a backend's message buffer must never stop the flight
                logger.warning("%s: could not take its autopilot messages: %r", vehicle.name, exc)
                continue
            for message in messages:
                if message.severity == "DEBUG":
                    continue
                self.logged += 1
                if message.warning:
                    self.warnings += 1
                # INFO, not WARNING: the event itself is what shows warnings to the operator (console_listener);
                # a logging warning too would print each twice.
                logger.info("%s: PX4 %s: %s", vehicle.name, message.severity, message.text)
                self._log.event(
                    message.time_s, "autopilot", f"PX4 {message.severity}: {message.text}", [vehicle.name],
                    severity=message.severity,
                )

    def maybe_collect(self, t: float) -> None:
        """:meth:`collect` if the last collection is :data:`COLLECT_PERIOD_S` old (the loop calls it every tick)."""
        if t - self._last_s >= COLLECT_PERIOD_S:
            self._last_s = t
            self.collect()

    @contextlib.asynccontextmanager
    async def watching(self) -> AsyncIterator[None]:
        """Collect every :data:`COLLECT_PERIOD_S` while the body runs (the loop may not), and once more at its end."""

        async def watch() -> None:
            while True:
                self.maybe_collect(now())
                await asyncio.sleep(COLLECT_PERIOD_S)

        watcher = asyncio.create_task(watch(), name="autopilot-messages")
        try:
            yield
        finally:
            for exc in await cancel_and_wait([watcher]):
                logger.debug("autopilot message watcher ended with %r", exc)
            self.collect()
