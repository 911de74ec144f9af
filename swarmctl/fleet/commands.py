"""The fleet's plural commands: :class:`FleetCommands` asks every vehicle, bounded, retried where that is safe,
recorded per vehicle and told in one short line (the texts are :mod:`.plural`'s)."""

from __future__ import annotations

import asyncio
import dataclasses
from collections.abc import Awaitable, Callable, Sequence

import numpy as np

from swarmctl.clock import now
from swarmctl.errors import BackendError, CommandRefused, ConfigError, ConnectError, SwarmError
from swarmctl.fleet.plural import (
    DEFAULT_COMMAND_CONCURRENCY,
    VehicleResult,
    failure_text,
    names_text,
    reasons_text,
    retryable,
    run_each,
)
from swarmctl.fleet.state import FleetState
from swarmctl.vehicles.base import FlightMode, Vehicle

__all__ = ["FleetCommands"]


class FleetCommands:
    """One command to every vehicle of a fleet (or some of them), and the record of how each went."""

    def __init__(self, state: FleetState) -> None:
        self.state = state
        self.limit = self.limit_for(state)
        """Commands in flight at once in a plural operation (see :meth:`each`)."""
        self.records: list[dict[str, object]] = []
        """Per vehicle, every plural command that failed or needed more than one attempt (the summary's
        ``commands``): ``{t_s, command, vehicle, ok, attempts, error}``."""

    @staticmethod
    def limit_for(state: FleetState) -> int:
        """How many commands may be in flight at once: the settings', else the backend's (the smallest its
        vehicles declare as ``command_concurrency``), else DEFAULT_COMMAND_CONCURRENCY."""
        if state.settings.command_concurrency is not None:
            return state.settings.command_concurrency
        declared = [getattr(v, "command_concurrency", None) for v in state.vehicles]
        sizes = [int(d) for d in declared if isinstance(d, int) and d >= 1]
        return min(sizes) if sizes else DEFAULT_COMMAND_CONCURRENCY

    async def each(
        self,
        operation: Callable[[Vehicle], Awaitable[object]],
        vehicles: Sequence[Vehicle] | None = None,
        *,
        what: str = "",
        bounded: bool = True,
    ) -> list[VehicleResult]:
        """Run ``operation`` on every vehicle (at most :attr:`limit` at once unless not ``bounded``: a wait such
        as a climb must not hold a slot); one result per vehicle, never raising."""
        chosen = list(vehicles) if vehicles is not None else self.state.vehicles
        return await run_each(operation, chosen, self.limit if bounded else None, what)

    async def each_or_raise(
        self,
        what: str,
        operation: Callable[[Vehicle], Awaitable[object]],
        retries: int = 0,
        *,
        bounded: bool = True,
    ) -> list[VehicleResult]:
        """Run on every vehicle, asking again (with backoff) only the ones that failed, while every failure may be
        asked again (:func:`~swarmctl.fleet.plural.retryable`); raise one short line if some still failed.

        Every vehicle that needed more than one attempt or failed is in :attr:`records` (the summary's
        ``commands``) and in the log as a ``command`` event; the console sees one line per retry round."""
        state = self.state
        final: dict[str, VehicleResult] = {}
        pending = list(state.vehicles)
        by_name = {v.name: v for v in state.vehicles}
        for attempt in range(retries + 1):
            results = await self.each(operation, pending, what=what, bounded=bounded)
            for r in results:
                final[r.name] = dataclasses.replace(r, attempts=attempt + 1)
            failed = [r for r in results if not r.ok]
            if not failed or attempt == retries or not all(retryable(r, by_name[r.name]) for r in failed):
                break
            delay = state.settings.retry_backoff_s * (2**attempt)
            state.log.event(
                now(), "retry", f"{what}: {reasons_text(failed)}; asking again in {delay:g} s "
                f"(attempt {attempt + 2} of {retries + 1})", [r.name for r in failed],
            )
            pending = [by_name[r.name] for r in failed]
            await asyncio.sleep(delay)
        outcome = [final[n] for n in state.names]
        self.record(outcome)
        if all(r.ok for r in outcome):
            return outcome
        raise self._failure(what, outcome)

    def _failure(self, what: str, outcome: list[VehicleResult]) -> SwarmError:
        failed = [r for r in outcome if not r.ok]
        text = failure_text(what, outcome, self.state.names)
        if what == "connect" and any(isinstance(r.error, ConfigError) for r in failed):
            # Bad input found at connect (a port in use, an origin far from a vehicle): still bad input, exit 2.
            return ConfigError(text)
        if what == "connect":
            error_type: type[BackendError] = ConnectError
        elif all(isinstance(r.error, CommandRefused) for r in failed):
            error_type = CommandRefused
        else:
            error_type = BackendError
        return error_type(text)

    def record(self, results: Sequence[VehicleResult]) -> None:
        """The per-vehicle detail of a plural command, for every vehicle that failed or needed more than one try:
        into :attr:`records` and the log (``command`` events, not shown on the console)."""
        t = now()
        for r in results:
            if r.ok and r.attempts <= 1:
                continue
            self.records.append(r.as_record(t - self.state.t0))
            text = f"{r.command}: ok after {r.attempts} attempts" if r.ok else f"{r.command} failed: {r.reason()}"
            if not r.ok and r.attempts > 1:
                text += f" ({r.attempts} attempts)"
            self.state.log.event(t, "command", text, [r.name])

    async def until_done(
        self,
        operation: Callable[[Vehicle], Awaitable[object]],
        what: str,
        deadline: float,
        vehicles: Sequence[Vehicle] | None = None,
    ) -> list[VehicleResult]:
        """Ask every vehicle (or ``vehicles``), and again every 2 s those that refused while their link is up,
        until all obeyed or ``deadline``; never raising. Each round's failures are one ``error`` event; the detail
        is recorded. The results are in the order of the vehicles asked."""
        state = self.state
        asked = list(state.vehicles if vehicles is None else vehicles)
        outcome: dict[str, VehicleResult] = {}
        pending = list(asked)
        while pending:
            failed = []
            for r in await self.each(operation, pending, what=what):
                tries = outcome[r.name].attempts + 1 if r.name in outcome else 1
                outcome[r.name] = dataclasses.replace(r, attempts=tries)
                if not r.ok:
                    failed.append(r)
            # A refusing (or busy) vehicle is asked again (it keeps its setpoint stream meanwhile); an unreachable
            # one cannot be helped from here, and PX4's own link-loss failsafe applies to it.
            pending = [v for v in pending if not outcome[v.name].ok and v.telemetry.connected]
            again = bool(pending) and now() < deadline
            self._log_round(what, failed, {v.name for v in pending} if again else set(), again)
            if not again:
                break
            await asyncio.sleep(2.0)
        results = [outcome[v.name] for v in asked]
        self.record(results)
        return results

    def _log_round(self, what: str, failed: list[VehicleResult], asked: set[str], again: bool) -> None:
        """One line for those asked again, one for those that are not; the per-vehicle detail is recorded later."""
        for group, then in (([r for r in failed if r.name in asked], "; asking again"),
                            ([r for r in failed if r.name not in asked], "")):
            if group:
                if not then and again:
                    then = "; link down: not asked again"
                self.state.log.event(now(), "error", f"{what} failed: {reasons_text(group)}{then}",
                                     [r.name for r in group])

    async def confirm_mode(self, mode: FlightMode, timeout_s: float, command: str = "offboard start") -> None:
        """Wait until telemetry shows every vehicle in ``mode``; else one short line (the modes seen, per vehicle
        in :attr:`records`)."""
        deadline = now() + timeout_s
        while True:
            wrong = [self.state.vehicles[i] for i in np.nonzero(self.state.telemetry().flight_mode != mode)[0]]
            if not wrong:
                return
            if now() >= deadline:
                break
            await asyncio.sleep(0.05)
        results = [
            VehicleResult(v.name, BackendError(f"mode {v.telemetry.flight_mode.value}, not {mode.value} after "
                                               f"{timeout_s:g} s"), 1, command)
            for v in wrong
        ]
        self.record(results)
        seen = sorted({v.telemetry.flight_mode.value for v in wrong})
        raise BackendError(
            f"{names_text([v.name for v in wrong], self.state.names)} not in {mode.value} after {timeout_s:g} s "
            f"(seen: {', '.join(seen)})"
        )
