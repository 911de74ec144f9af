"""The fleet: the swarm's lifecycle and its fixed-rate formation loop, over any vehicle backend.

Lifecycle (all or nothing): connect every vehicle concurrently with a timeout (if one does not come up, the error
names it and nothing takes off); arm and take off together; start the control loop, which streams setpoints,
and only then start offboard (with bounded retries, confirmed from telemetry); fly; land together. Whatever
happens (an error, a refused command, cancellation by Ctrl-C or SIGTERM), :meth:`Fleet.secure` ends with every
vehicle holding or landing, and the setpoint stream keeps running until each vehicle has left offboard.

The loop ticks on absolute deadlines (:class:`~swarmctl.clock.Ticker`). Each tick takes the latest telemetry
snapshot of every vehicle (never awaiting a vehicle), computes desired slot positions from the
:class:`FormationTarget`, runs the pure :class:`~swarmctl.control.law.FormationLaw` (ADRC + repulsion + limit),
and hands each command to that vehicle's sender task, so a slow link delays only its own vehicle. A tick that
starts more than two periods late sends zero velocity instead (MAVSDK would otherwise keep resending a stale
command), and the stall is counted. A non-finite number never reaches a vehicle.

A backend that reaches all of the fleet's vehicles at once (a :class:`~swarmctl.vehicles.base.SwarmBatch`, found
once when the fleet is built: the mock swarm has one) is driven through it instead: telemetry is read as arrays
and one sender task hands every command over in one call per tick, with the same rules (nothing to a vehicle
released to Hold, nothing non-finite). Backends without one (MAVSDK) keep a sender task per vehicle.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import time
from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.distance import pdist

from swarmctl.clock import Ticker, now
from swarmctl.control.assignment import assign_slots
from swarmctl.control.clearance import clearance, clearing_shift
from swarmctl.control.formation import SHAPES, desired_positions, formation_offsets, rotation_about_down
from swarmctl.control.law import FormationLaw
from swarmctl.control.planner import PlannerParams, TransitionPlan, plan_transition
from swarmctl.errors import (
    BackendError,
    CommandRefused,
    CommandTimeout,
    ConfigError,
    ConnectError,
    SafetyAbort,
    SwarmError,
    describe_error,
)
from swarmctl.fleet.plural import (
    DEFAULT_COMMAND_CONCURRENCY,
    VehicleResult,
    failure_text,
    names_text,
    reasons_text,
    retryable,
    run_each,
    secure_text,
)
from swarmctl.log import FlightLog
from swarmctl.report import LoopStats, SeparationTracker, SettleTracker
from swarmctl.safety import SafetyMonitor, SafetyPolicy
from swarmctl.tasks import cancel_and_wait
from swarmctl.vehicles.base import (
    FlightMode,
    SwarmBatch,
    TelemetryArrays,
    Vehicle,
    find_batch,
    telemetry_arrays,
)

__all__ = ["Fleet", "FleetSettings", "FormationTarget", "VehicleResult", "secure_text"]

logger = logging.getLogger(__name__)


@dataclass
class FormationTarget:
    """Where the swarm should be: the virtual leader, slot offsets, heading, altitude and slot assignment.

    Desired position of vehicle i = leader + R(heading) * offsets[assignment[i]] (eq. 2), at ``-altitude_m``.
    A moving leader follows ``path`` (NED points) at ``speed_mps``; the loop advances it every tick.
    """

    leader: np.ndarray
    offsets: np.ndarray
    assignment: np.ndarray
    heading_deg: float = 0.0
    altitude_m: float = 5.0
    shape: str = "hold"
    path: list[np.ndarray] = field(default_factory=list)
    speed_mps: float = 0.0
    fixed_positions: np.ndarray | None = None
    """When set, each vehicle keeps this position instead of a slot (station keeping before a formation)."""
    spacing_m: float | None = None
    """The spacing of a named shape (to rebuild it for fewer vehicles when one is lost)."""
    stations: np.ndarray | None = None
    """(N, 3), NaN where unused: a vehicle with a finite row keeps that point instead of a slot (a lost one)."""
    plan: TransitionPlan | None = None
    """The planned transition into these slots (``avoidance: planned``), flown in the leader's frame."""
    plan_elapsed_s: float = 0.0

    def goal(self) -> np.ndarray:
        """Where every vehicle's slot is now (eq. 2): what the formation is judged against."""
        if self.fixed_positions is not None:
            return self.fixed_positions
        slots = self.offsets[self.assignment]
        desired = desired_positions(self.leader, slots, self.heading_deg, self.altitude_m)
        if self.stations is not None:
            desired = np.where(np.isfinite(self.stations), self.stations, desired)
        return desired

    def desired(self) -> np.ndarray:
        """Where every vehicle should be now: its slot, or its point on the planned transition into it."""
        plan = self.plan
        if plan is None or self.fixed_positions is not None:
            return self.goal()
        along = plan.offsets_at(self.plan_elapsed_s)
        desired = desired_positions(self.leader, along, self.heading_deg)
        desired[:, 2] = -self.altitude_m + along[:, 2]
        if self.stations is not None:
            desired = np.where(np.isfinite(self.stations), self.stations, desired)
        return desired

    def desired_rate(self) -> np.ndarray | None:
        """The velocity of :meth:`desired` while a planned transition is flown (its rate plus the leader's);
        None otherwise (the slots step, and the controller arranges its own transition)."""
        plan = self.plan
        if plan is None or self.fixed_positions is not None:
            return None
        rate = plan.rates_at(self.plan_elapsed_s) @ rotation_about_down(self.heading_deg).T
        if self.path and self.speed_mps > 0:
            to_go = self.path[0][:2] - self.leader[:2]
            dist = float(np.hypot(*to_go))
            if dist > 0:
                rate[:, :2] += to_go / dist * self.speed_mps
        if self.stations is not None:
            rate = np.where(np.isfinite(self.stations), 0.0, rate)
        return np.asarray(rate)

    def advance(self, dt: float) -> None:
        """The leader along its path and the planned transition by ``dt``; a finished plan is dropped."""
        self.advance_leader(dt)
        if self.plan is not None:
            self.plan_elapsed_s += dt
            if self.plan_elapsed_s >= self.plan.duration_s:
                self.plan = None

    def advance_leader(self, dt: float) -> None:
        travel = self.speed_mps * dt
        while self.path and travel > 0:
            to_go = self.path[0][:2] - self.leader[:2]
            dist = float(np.hypot(*to_go))
            if dist <= travel:
                self.leader[:2] = self.path[0][:2]
                self.path.pop(0)
                travel -= dist
            else:
                self.leader[:2] += to_go / dist * travel
                travel = 0.0

    @property
    def moving(self) -> bool:
        return bool(self.path)


CONNECT_PROGRESS_S = 3.0
"""How often a connect still waiting says which vehicles it waits for."""


@dataclass(frozen=True)
class FleetSettings:
    rate_hz: float = 20.0
    collision_distance_m: float = 1.0
    near_miss_m: float | None = None
    """A pair closer than this is a near miss (None: the collision distance plus NEAR_MISS_MARGIN_M)."""
    settle_tolerance_m: float = 0.3
    settle_dwell_s: float = 1.0
    command_retries: int = 3
    retry_backoff_s: float = 0.5
    offboard_confirm_s: float = 3.0
    send_timeout_s: float = 0.5
    command_concurrency: int | None = None
    """Commands (arm, land, hold, offboard start ...) in flight at once; None: as the backend says, see
    :meth:`Fleet._command_limit`. The others wait their turn, and their own timeout starts when they are sent."""

    def __post_init__(self) -> None:
        if self.command_concurrency is not None and self.command_concurrency < 1:
            raise ConfigError(f"command_concurrency must be >= 1, got {self.command_concurrency!r}")
        if not 1.0 <= self.rate_hz <= 50.0:
            raise ConfigError(f"rate_hz must be within 1..50 Hz, got {self.rate_hz!r}")
        if self.near_miss_m is not None and not self.near_miss_m > self.collision_distance_m:
            raise ConfigError(
                f"near_miss_m must be above the collision distance ({self.collision_distance_m:g} m), "
                f"got {self.near_miss_m!r}"
            )


class Fleet:
    """Drives a list of vehicles as one swarm. Create, then ``connect``, ``takeoff``, ``start_formation_control``."""

    def __init__(
        self,
        vehicles: Sequence[Vehicle],
        law: FormationLaw,
        settings: FleetSettings | None = None,
        log: FlightLog | None = None,
        on_tick: Callable[[Fleet], None] | None = None,
        safety: SafetyPolicy | None = None,
        planner: PlannerParams | None = None,
        avoidance: str | None = None,
    ) -> None:
        if not vehicles:
            raise ConfigError("a fleet needs at least one vehicle")
        self.vehicles = list(vehicles)
        self.names = [v.name for v in self.vehicles]
        self._yaw_deg = 0.0
        """The yaw every setpoint asks for: the formation's heading (kept while landing or holding)."""
        self.on_connect_progress: Callable[[list[str], list[str]], None] | None = None
        """Told, while connecting, which vehicles are up and which are still awaited (see :meth:`connect`)."""
        self.law = law
        self._planner_params = planner
        self._safety_layer = law.safety_layer
        self.planner: PlannerParams | None = None
        """How formation changes are planned (``avoidance: planned``); None: the paper's unplanned steps."""
        self.avoidance = "paper"
        self.set_avoidance(avoidance or ("planned" if planner is not None else "paper"))
        self.settings = settings or FleetSettings()
        self.command_limit = self._command_limit()
        """Commands in flight at once in a plural operation (see :meth:`each`)."""
        declared = [getattr(v, "command_timeout_s", None) for v in self.vehicles]
        own = max((float(d) for d in declared if isinstance(d, (int, float)) and math.isfinite(d)), default=0.0)
        self._one_command_s = max(5.0, own + 4.0)
        """The fleet's own bound on one vehicle's command outside a plural operation (a release, a re-admission,
        a geofence landing): above the backend's bound for a busy swarm, plus a mode confirmation."""
        self.command_records: list[dict[str, object]] = []
        """Per vehicle, every plural command that failed or needed more than one attempt (the summary's
        ``commands``): ``{t_s, command, vehicle, ok, attempts, error}``."""
        self.log = log or FlightLog(None, self.names)
        self.on_tick = on_tick
        n = len(self.vehicles)
        self.target: FormationTarget | None = None
        self.step_index = 0
        self.stats = LoopStats(self.settings.rate_hz)
        self.separation = SeparationTracker(self.settings.collision_distance_m, self.names, self.settings.near_miss_m)
        self.settle = SettleTracker(self.settings.settle_tolerance_m, self.settings.settle_dwell_s)
        self.errors = np.full(n, np.nan)
        self.positions = np.full((n, 3), np.nan)
        self.last_command = np.zeros((n, 3))
        self.nonfinite_blocked = 0
        self.t0 = 0.0
        self.observers: list[Callable[[float, np.ndarray, np.ndarray], None]] = []
        self._commands = np.zeros((n, 3))
        self._batch: tuple[SwarmBatch, np.ndarray] | None = find_batch(self.vehicles)
        """The backend's plural path to every vehicle (and their rows in it), or None: one sender per vehicle."""
        self._command_ready = [asyncio.Event() for _ in range(1 if self._batch is not None else n)]
        self._tasks: list[asyncio.Task[None]] = []
        self._streaming = asyncio.Event()
        self._airborne = False
        self._loop_error: BaseException | None = None
        self._loop_error_source = "control loop"
        self.safety = SafetyMonitor(safety or SafetyPolicy(), self.names)
        self._abort: SafetyAbort | None = None
        self._background: set[asyncio.Task[None]] = set()
        self._in_offboard = False
        self.monitoring = False
        """True once every vehicle has been told to land or hold: the loop logs, but commands nothing."""
        self._outside = np.zeros(len(self.vehicles), dtype=bool)
        self._grounded = np.zeros(len(self.vehicles), dtype=bool)
        """Vehicles sent down by the geofence: never re-admitted in this flight."""
        self._releases: dict[int, asyncio.Task[None]] = {}
        self._last_tick_t: float | None = None
        self.geofence_clamps = 0

    @property
    def airborne(self) -> bool:
        """Some vehicle may be armed or flying: the fleet owes it a safe end (hold or land)."""
        return self._airborne or bool(self._telemetry().armed.any())

    def mark_start(self, t0: float) -> None:
        """Times in the log, the events and the collision records are counted from ``t0`` (mission start)."""
        self.t0 = t0
        self.log.t0 = t0

    # -- plural operations ----------------------------------------------------------------------------

    def _command_limit(self) -> int:
        """How many commands may be in flight at once: the settings', else the backend's (the smallest its
        vehicles declare as ``command_concurrency``), else DEFAULT_COMMAND_CONCURRENCY."""
        if self.settings.command_concurrency is not None:
            return self.settings.command_concurrency
        declared = [getattr(v, "command_concurrency", None) for v in self.vehicles]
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
        """Run ``operation`` on every vehicle (at most :attr:`command_limit` at once unless not ``bounded``: a
        wait such as a climb must not hold a slot); one result per vehicle, never raising."""
        chosen = list(vehicles) if vehicles is not None else self.vehicles
        return await run_each(operation, chosen, self.command_limit if bounded else None, what)

    async def each_or_raise(
        self,
        what: str,
        operation: Callable[[Vehicle], Awaitable[object]],
        retries: int = 0,
        *,
        bounded: bool = True,
    ) -> list[VehicleResult]:
        """Run on every vehicle, asking again (with backoff) only the ones that failed, while every failure may be
        asked again (:func:`~swarmctl.plural.retryable`); raise one short line if some still failed.

        Every vehicle that needed more than one attempt or failed is in :attr:`command_records` (the summary's
        ``commands``) and in the log as a ``command`` event; the console sees one line per retry round."""
        final: dict[str, VehicleResult] = {}
        pending = list(self.vehicles)
        by_name = {v.name: v for v in self.vehicles}
        for attempt in range(retries + 1):
            results = await self.each(operation, pending, what=what, bounded=bounded)
            for r in results:
                final[r.name] = dataclasses.replace(r, attempts=attempt + 1)
            failed = [r for r in results if not r.ok]
            if not failed or attempt == retries or not all(retryable(r, by_name[r.name]) for r in failed):
                break
            delay = self.settings.retry_backoff_s * (2**attempt)
            self.log.event(
                now(), "retry", f"{what}: {reasons_text(failed)}; asking again in {delay:g} s "
                f"(attempt {attempt + 2} of {retries + 1})", [r.name for r in failed],
            )
            pending = [by_name[r.name] for r in failed]
            await asyncio.sleep(delay)
        outcome = [final[n] for n in self.names]
        self._record_commands(outcome)
        failed = [r for r in outcome if not r.ok]
        if not failed:
            return outcome
        text = failure_text(what, outcome, self.names)
        if what == "connect" and any(isinstance(r.error, ConfigError) for r in failed):
            # Bad input found at connect (a port in use, an origin far from a vehicle): still bad input, exit 2.
            raise ConfigError(text)
        if what == "connect":
            error_type: type[BackendError] = ConnectError
        elif all(isinstance(r.error, CommandRefused) for r in failed):
            error_type = CommandRefused
        else:
            error_type = BackendError
        raise error_type(text)

    def _record_commands(self, results: Sequence[VehicleResult]) -> None:
        """The per-vehicle detail of a plural command, for every vehicle that failed or needed more than one try:
        into :attr:`command_records` and the log (``command`` events, not shown on the console)."""
        t = now()
        for r in results:
            if r.ok and r.attempts <= 1:
                continue
            self.command_records.append(r.as_record(t - self.t0))
            text = f"{r.command}: ok after {r.attempts} attempts" if r.ok else f"{r.command} failed: {r.reason()}"
            if not r.ok and r.attempts > 1:
                text += f" ({r.attempts} attempts)"
            self.log.event(t, "command", text, [r.name])

    async def connect(self, timeout_s: float) -> None:
        """Connect to every vehicle; if any does not come up, disconnect all and raise (nothing flies).

        While some are still missing, ``on_connect_progress(connected, waiting)`` (names) is called every
        ``CONNECT_PROGRESS_S`` seconds."""
        connected: list[str] = []

        async def one(v: Vehicle) -> None:
            await v.connect(timeout_s)
            connected.append(v.name)

        async def report() -> None:
            while True:
                await asyncio.sleep(CONNECT_PROGRESS_S)
                if self.on_connect_progress is not None:
                    self.on_connect_progress(list(connected), [n for n in self.names if n not in connected])

        reporter = asyncio.create_task(report(), name="connect-progress")
        try:
            await self.each_or_raise("connect", one, bounded=False)  # a wait: it must not hold a command slot
        except SwarmError:
            await self.each(lambda v: v.disconnect(), bounded=False)
            raise
        finally:
            await cancel_and_wait([reporter])
        self.log.event(now(), "connected", f"{len(self.vehicles)} vehicles ready", self.names)

    async def takeoff(self, altitude_m: float, timeout_s: float) -> None:
        """Arm and take off together; returns when every vehicle holds at the altitude."""
        retries = self.settings.command_retries
        self._airborne = True  # from the first arm command on: if one fails, the others may be armed already
        await self.each_or_raise("arm", lambda v: v.arm(), retries)
        self.log.event(now(), "armed", "all vehicles armed", self.names)

        async def climb(v: Vehicle) -> None:
            try:
                async with asyncio.timeout(timeout_s):
                    await v.takeoff(altitude_m)
            except TimeoutError:
                raise CommandTimeout(
                    f"takeoff to {altitude_m:g} m not done within {timeout_s:g} s "
                    f"(height {-v.telemetry.position_ned[2]:.1f} m, mode {v.telemetry.flight_mode.value})",
                    v.name,
                ) from None

        # The climbs are waits, not commands: all together (a backend bounds its own requests, see each()).
        await self.each_or_raise("takeoff", climb, retries, bounded=False)
        self.log.event(now(), "takeoff", f"all vehicles holding at {altitude_m:g} m", self.names)

    async def start_formation_control(self, target: FormationTarget) -> None:
        """Start the loop (setpoints streaming), then switch every vehicle to offboard, confirmed."""
        self.target = target
        self.monitoring = False
        if not self._tasks:
            self._reset_for_flight()
            self.law.reset(*self._snapshot())
            self._tasks = [asyncio.create_task(self._control_loop(), name="control-loop")]
            if self._batch is not None:
                self._tasks.append(asyncio.create_task(self._batch_sender(*self._batch), name="setpoints"))
            else:
                self._tasks += [
                    asyncio.create_task(self._sender(k), name=f"setpoints-{v.name}")
                    for k, v in enumerate(self.vehicles)
                ]
            for task in self._tasks:
                task.add_done_callback(self._loop_task_done)
        # PX4 refuses offboard without a setpoint stream: wait until a few setpoints have gone out (or the loop
        # died trying: then its own error, not a timeout, is what went wrong).
        streaming = asyncio.ensure_future(self._streaming.wait())
        try:
            await asyncio.wait([streaming, *self._tasks], timeout=5.0, return_when=asyncio.FIRST_COMPLETED)
        finally:
            streaming.cancel()
        self.check()
        if not self._streaming.is_set():
            raise BackendError("the control loop sent no setpoint within 5 s")
        await asyncio.sleep(3.0 / self.settings.rate_hz)
        await self.each_or_raise("offboard start", lambda v: v.start_offboard(), self.settings.command_retries)
        await self._confirm_mode(FlightMode.OFFBOARD, self.settings.offboard_confirm_s)
        self._in_offboard = True
        self.log.event(now(), "offboard", "all vehicles in offboard", self.names)

    def _reset_for_flight(self) -> None:
        """A new flight (also after a landing in the same session) starts with nothing carried over."""
        self.safety.reset()
        self._abort = None
        self._loop_error = None
        self._loop_error_source = "control loop"
        self._streaming.clear()
        self.stats.restart()
        self.separation.restart()
        self._outside[:] = False
        self._grounded[:] = False
        self._releases.clear()
        self._last_tick_t = None

    async def _confirm_mode(self, mode: FlightMode, timeout_s: float, command: str = "offboard start") -> None:
        """Wait until telemetry shows every vehicle in ``mode``; else one short line (the modes seen, per vehicle
        in :attr:`command_records`)."""
        deadline = now() + timeout_s
        while True:
            wrong = [self.vehicles[i] for i in np.nonzero(self._telemetry().flight_mode != mode)[0]]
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
        self._record_commands(results)
        seen = sorted({v.telemetry.flight_mode.value for v in wrong})
        raise BackendError(
            f"{names_text([v.name for v in wrong], self.names)} not in {mode.value} after {timeout_s:g} s "
            f"(seen: {', '.join(seen)})"
        )

    def set_target(self, target: FormationTarget) -> None:
        self.target = target
        self.settle.reset()

    async def wait_settled(self, timeout_s: float) -> bool:
        """Wait until the formation has settled; False on timeout (the swarm keeps flying)."""
        self.settle.reset()
        deadline = now() + timeout_s
        while now() < deadline:
            self.check()
            if self.settle.settled and not (self.target and self.target.moving):
                return True
            await asyncio.sleep(1.0 / self.settings.rate_hz)
        return False

    async def wait_leader_arrived(self, timeout_s: float) -> bool:
        deadline = now() + timeout_s
        while self.target is not None and self.target.moving:
            self.check()
            if now() >= deadline:
                return False
            await asyncio.sleep(1.0 / self.settings.rate_hz)
        return True

    async def sleep(self, seconds: float) -> None:
        deadline = now() + seconds
        while now() < deadline:
            self.check()
            await asyncio.sleep(min(0.25, deadline - now()))

    async def land(self, timeout_s: float) -> None:
        """Land every vehicle (setpoints keep streaming until each left offboard) and wait for touchdown."""
        self._in_offboard = False  # no vehicle is taken out of, or put back into, offboard from here on
        await self.each_or_raise("land", lambda v: v.land(), self.settings.command_retries)
        self.monitoring = True  # PX4 flies the landing: no more setpoints, but the log goes on
        self.log.event(now(), "land", "all vehicles landing", self.names)
        await self._wait_landed(timeout_s)
        await self.stop_loop()
        self._airborne = False
        self.log.event(now(), "landed", "all vehicles landed", self.names)

    async def _wait_landed(self, timeout_s: float, check: bool = True) -> None:
        """Wait for every reachable vehicle to be down and disarmed; ``check``: fail early if the loop died or
        the safety policy stopped the mission (not while securing the swarm after exactly that)."""
        deadline = now() + timeout_s
        while True:
            # A vehicle whose link is gone cannot be watched (nor landed): its last state stays in the summary.
            tel = self._telemetry()
            flying = [self.names[i] for i in np.nonzero(tel.connected & (tel.armed | ~tel.landed))[0]]
            if not flying:
                return
            if now() >= deadline:
                raise BackendError(f"{names_text(flying, self.names)} not landed after {timeout_s:g} s")
            if check:
                self.check()
            await asyncio.sleep(0.1)

    async def secure(self, action: str = "land", timeout_s: float = 90.0) -> list[VehicleResult]:
        """Bring every vehicle to a safe state after a fault or interruption: land (or hold), never raising."""
        self._abort = None  # being handled here
        self._in_offboard = False
        if not self.airborne:
            await self.stop_loop()
            return []
        self.log.event(now(), "secure", f"{action} every vehicle", self.names)
        if self.target is not None:
            # Keep streaming, but only to stop: nothing should chase a formation while we bring them down.
            self.target = FormationTarget(
                leader=np.zeros(3), offsets=np.zeros((len(self.vehicles), 3)), assignment=np.arange(len(self.vehicles)),
                fixed_positions=self._hold_positions(),
            )
        operation = (lambda v: v.land()) if action == "land" else (lambda v: v.hold())
        deadline = now() + timeout_s
        outcome: dict[str, VehicleResult] = {}
        pending = list(self.vehicles)
        while pending:
            failed = []
            for r in await self.each(operation, pending, what=action):
                tries = outcome[r.name].attempts + 1 if r.name in outcome else 1
                outcome[r.name] = dataclasses.replace(r, attempts=tries)
                if not r.ok:
                    failed.append(r)
            # A refusing (or busy) vehicle is asked again (it keeps its setpoint stream meanwhile); an unreachable
            # one cannot be helped from here, and PX4's own link-loss failsafe applies to it.
            pending = [v for v in pending if not outcome[v.name].ok and v.telemetry.connected]
            again = bool(pending) and now() < deadline
            # One line for those asked again, one for those that are not; the per-vehicle detail is recorded below.
            asked = {v.name for v in pending} if again else set()
            for group, then in (([r for r in failed if r.name in asked], "; asking again"),
                                ([r for r in failed if r.name not in asked], "")):
                if group:
                    if not then and again:
                        then = "; link down: not asked again"
                    self.log.event(now(), "error", f"{action} failed: {reasons_text(group)}{then}", [r.name for r in group])
            if not again:
                break
            await asyncio.sleep(2.0)
        results = [outcome[v.name] for v in self.vehicles]
        self._record_commands(results)
        self.log.event(now(), "secured", secure_text(action, results, self.names), self.names)
        self.monitoring = True
        if action == "land":
            try:
                await self._wait_landed(max(1.0, deadline - now()), check=False)
                self._airborne = False
            except BackendError as exc:
                self.log.event(now(), "error", str(exc))
        else:
            await asyncio.sleep(3.0 / self.settings.rate_hz)
        await self.stop_loop()
        return results

    def _hold_positions(self) -> np.ndarray:
        positions, _ = self._snapshot()
        fallback = self.target.desired() if self.target is not None else np.zeros_like(positions)
        return np.where(np.isfinite(positions), positions, fallback)

    async def stop_loop(self) -> None:
        """Stop the loop, the senders and every background task, and wait for each (their owner is here)."""
        if self.monitoring and self._tasks:
            # A link that dropped since the last tick (the wait for touchdown may end on exactly that) is reported.
            self._watch_links(now(), self._telemetry())
        tasks, self._tasks = self._tasks + list(self._background), []
        self._background.clear()
        for exc in await cancel_and_wait(tasks):
            # The loop's and the background tasks' errors were reported when they happened (their callbacks).
            logger.debug("fleet task ended with %r", exc)

    def _loop_task_done(self, task: asyncio.Task[None]) -> None:
        """The supervisor of the loop and the senders: one that dies (not cancelled) fails the flight."""
        if task.cancelled():
            return
        exc = task.exception()
        if exc is not None and self._loop_error is None:
            self._loop_error = exc
            if task.get_name() != "control-loop":
                self._loop_error_source = task.get_name()
                logger.error("%s failed: %r", task.get_name(), exc)
                self.log.event(now(), "error", f"{task.get_name()} failed: {describe_error(exc)}")

    def check(self) -> None:
        """Raise if the loop died or the safety policy stopped the mission (waits call this)."""
        if self._loop_error is not None:
            what = self._loop_error_source
            raise SwarmError(f"{what} failed: {describe_error(self._loop_error)}") from self._loop_error
        if self._abort is not None:
            raise self._abort

    # -- the loop -------------------------------------------------------------------------------------

    def _telemetry(self) -> TelemetryArrays:
        """Every vehicle's latest telemetry as arrays (from the backend's batch where it has one)."""
        if self._batch is not None:
            batch, rows = self._batch
            return batch.telemetry_arrays(rows)
        return telemetry_arrays([v.telemetry for v in self.vehicles])

    def _snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        tel = self._telemetry()
        return tel.position_ned, tel.velocity_ned

    async def _control_loop(self) -> None:
        period = 1.0 / self.settings.rate_hz
        ticker = Ticker(period)
        last_tick = math.inf  # no previous tick: the first one cannot be late
        try:
            while True:
                await ticker.tick()
                t = now()
                # Late by more than two periods after the previous tick, whether the wait woke late or the
                # previous tick overran (the ticker then skips deadlines, so its own lateness looks small).
                stalled = t - last_tick > 3 * period
                if stalled:
                    # Nothing ran here, nor did the telemetry pumps: the vehicles were not silent, we were deaf.
                    self.safety.note_blind(last_tick + period, t)
                last_tick = t
                self.stats.overruns = ticker.overruns
                started, started_cpu = time.perf_counter(), time.thread_time()
                self._tick(t, period, stalled=stalled)
                self.stats.record(now(), time.perf_counter() - started, time.thread_time() - started_cpu)
                self._streaming.set()
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # the watchdog: whatever killed the loop, stop the vehicles (and re-raise)
            self._loop_error = exc
            logger.exception("control loop failed")
            self._commands[:] = 0.0
            for event in self._command_ready:
                event.set()
            raise

    def _tick(self, t: float, dt: float, stalled: bool) -> None:
        target = self.target
        assert target is not None
        tel = self._telemetry()
        positions, velocities = tel.position_ned, tel.velocity_ned
        if self.monitoring:
            self._monitor_tick(t, tel)
            return
        self._assess_safety(t, tel)
        target = self.target  # the safety policy may have rebuilt it
        assert target is not None
        # after skipped deadlines the leader still moves at its speed: advance by the time really elapsed
        elapsed = dt if self._last_tick_t is None else max(0.0, t - self._last_tick_t)
        self._last_tick_t = t
        target.advance(elapsed)
        desired = target.desired()
        goal = target.goal() if target.plan is not None else desired
        active = self.safety.active
        measured = self.safety.obstacle_positions(t, positions)
        measured = np.where(np.isfinite(measured), measured, desired)
        out = self.law.compute(desired, measured, active, velocities, target.desired_rate())
        command = out.command
        fence = self.safety.policy.geofence
        if fence is not None:
            command = self._apply_geofence(t, fence, measured, command, active)
        finite = np.all(np.isfinite(command), axis=1)
        if not finite.all():
            bad = np.nonzero(~finite)[0]
            self.nonfinite_blocked += len(bad)
            command = np.where(finite[:, None], command, 0.0)
            self._incident(t, "bad_command", list(bad), "zero velocity sent instead")
        if stalled:
            self.stats.stalls += 1
            command = np.zeros_like(command)
            self._incident(t, "loop_stall", list(range(len(self.names))), "zero velocity sent")
        # The observer learns what is really sent (after the fence, the zeroing of bad commands and stalls):
        # fed the law's own command, it would take every clamp for a disturbance and wind up to the limit.
        self.law.commit(command)
        self._commands = command
        self.last_command = command
        for event in self._command_ready:
            event.set()

        self.positions = positions
        # A vehicle out of the formation has no slot to be judged by: it counts neither for settling nor error.
        watched = np.where(active[:, None], positions, np.nan)
        # Judged against the slots, not the plan's moving points: a formation settles once it is there.
        self.errors = np.linalg.norm(goal - watched, axis=1)
        self.settle.update(t, self.errors)
        for pair in self.separation.update(t - self.t0, measured):
            a, b = self.names[pair[0]], self.names[pair[1]]
            dist = float(np.linalg.norm(measured[pair[0]] - measured[pair[1]]))
            self.log.event(t, "collision", f"{a} and {b} {dist:.2f} m apart", [a, b])
            hold = self.safety.policy.on_separation == "hold"
            self._incident(t, "separation_breach", list(pair), "hold every vehicle" if hold else "logged")
            if hold and self._abort is None:
                self._abort = SafetyAbort(f"{a} and {b} came {dist:.2f} m apart: holding every vehicle", "hold")
        self._report_near_misses(t, measured)
        for observer in self.observers:
            observer(t, watched, goal)
        self.log.tick(t, self.step_index, positions, velocities, desired, command, out.disturbance, out.repulsion)
        if self.on_tick is not None:
            self.on_tick(self)

    def _report_near_misses(self, t: float, positions: np.ndarray, where: str = "") -> None:
        """One event per near miss that began at this tick, with the pair's distance now."""
        for i, j in self.separation.new_near_misses:
            a, b = self.names[i], self.names[j]
            dist = float(np.linalg.norm(positions[i] - positions[j]))
            self.log.event(t, "near_miss", f"{a} and {b} {dist:.2f} m apart{where}", [a, b])

    # -- safety ----------------------------------------------------------------------------------------

    def _incident(self, t: float, kind: str, indices: list[int], action: str) -> None:
        incident = self.safety.record(t - self.t0, kind, [int(i) for i in indices], action)
        self.log.event(t, kind, f"{kind.replace('_', ' ')}: {action}", incident.vehicles)

    def _assess_links(self, t: float, tel: TelemetryArrays) -> tuple[list[int], list[int], list[tuple[int, str]]]:
        return self.safety.assess(t, tel.position_ned, tel.timestamp_s, tel.connected, tel.velocity_ned)

    def _assess_safety(self, t: float, tel: TelemetryArrays) -> None:
        lost, rejoin, reasons = self._assess_links(t, tel)
        if not reasons and not rejoin:
            return
        policy = self.safety.policy
        for i, reason in reasons:
            if i not in lost:
                self._incident(t, reason, [i], "already out of the formation")
                continue
            action = {"continue": "vehicle holds; the others fly on", "hold": "every vehicle holds",
                      "land": "every vehicle lands"}[policy.on_vehicle_lost]
            self._incident(t, reason, [i], action)
            self._releases[i] = self._spawn(self._release(i))
        if lost:
            if policy.on_vehicle_lost == "continue" and self.safety.active.any():
                self.reassign(rebuild=False)
            elif self._abort is None:
                lost_names = names_text([self.names[i] for i in lost], self.names)
                action = "land" if policy.on_vehicle_lost == "land" else "hold"
                self._abort = SafetyAbort(f"{lost_names} lost: {action} every vehicle", action)
        rejoin = [i for i in rejoin if not self._grounded[i]]
        if rejoin and self._abort is None and self._in_offboard:
            for i in rejoin:
                self._incident(t, "rejoin", [i], "vehicle re-admitted to the formation")
                self._spawn(self._readmit(i))

    def _spawn(self, coro: Awaitable[None]) -> asyncio.Task[None]:
        """A safety action in the background (release, re-admit, land one). Its owner is the fleet: stop_loop
        cancels and awaits it; an error it did not expect stops the flight (check raises it) and is logged."""
        task = asyncio.ensure_future(coro)
        self._background.add(task)
        task.add_done_callback(self._background_done)
        return task

    def _background_done(self, task: asyncio.Task[None]) -> None:
        self._background.discard(task)
        if task.cancelled():
            return
        exc = task.exception()
        if exc is None:
            return
        name = getattr(task, "get_name", lambda: "background task")()
        logger.error("%s failed: %r", name, exc)
        self.log.event(now(), "error", f"safety action failed: {describe_error(exc)}")
        if self._loop_error is None:
            self._loop_error = exc
            self._loop_error_source = "safety action"

    async def _release(self, i: int) -> None:
        """Take a lost vehicle out of offboard (MAVSDK would resend its last setpoint forever), until it obeys."""
        vehicle = self.vehicles[i]
        while not self.safety.active[i] and self._in_offboard:
            try:
                async with asyncio.timeout(self._one_command_s):
                    await vehicle.stop_offboard()
                return
            except (TimeoutError, BackendError) as exc:
                logger.debug("%s: hold not accepted yet: %r", vehicle.name, exc)
                await asyncio.sleep(1.0)

    async def _readmit(self, i: int) -> None:
        vehicle = self.vehicles[i]
        if not self._in_offboard:
            return
        release = self._releases.pop(i, None)
        if release is not None and not release.done():
            # a late stop_offboard from the release would undo this start: let it go first
            await cancel_and_wait([release])
        try:
            async with asyncio.timeout(self._one_command_s):
                await vehicle.set_velocity_ned((0.0, 0.0, 0.0), self.setpoint_yaw_deg)
                await vehicle.start_offboard()
        except (TimeoutError, BackendError) as exc:
            self.log.event(now(), "rejoin_failed", describe_error(exc), [vehicle.name])
            return
        if self._in_offboard:
            self.safety.active[i] = True
            self.reassign(rebuild=False)

    def reassign(self, rebuild: bool = True) -> None:
        """Give the formation's slots to the active vehicles (N-1 after a loss), nearest first; the lost keep
        their last known position as a station.

        ``rebuild=False`` (a loss or a rejoin in the middle of a step) keeps every slot as it is: the lost
        vehicle holds near its own slot, and nobody crosses the formation to fill a gap while it flies (that
        reshuffle is what brought vehicles together in soak runs). The next formation step rebuilds."""
        target = self.target
        if target is None:
            return
        active = self.safety.active
        positions = self.safety.obstacle_positions(now(), self._snapshot()[0])
        stations = np.where(active[:, None], np.nan, positions)
        if len(target.assignment) != len(self.vehicles) or target.offsets.shape[0] != len(self.vehicles):
            rebuild = True  # built for fewer vehicles: a rejoined one needs a slot
        if rebuild and target.fixed_positions is None and active.any():
            idx = np.nonzero(active)[0]
            if target.shape in SHAPES and target.spacing_m is not None and len(idx) >= 2:
                offsets = formation_offsets(target.shape, len(idx), target.spacing_m)
            else:
                offsets = target.offsets[np.sort(target.assignment[idx])]
            slots = desired_positions(target.leader, offsets, target.heading_deg, target.altitude_m)
            offsets, slots = self._clear_of_lost(target, offsets, slots, positions[~active])
            here = np.where(np.isfinite(positions[idx]), positions[idx], slots)
            assignment = np.zeros(len(self.vehicles), dtype=int)
            assignment[idx] = assign_slots(here, slots, "optimal")
            target.offsets = offsets
            target.assignment = assignment
        target.stations = stations if (~active).any() else None
        self.settle.reset()

    def set_avoidance(self, mode: str) -> None:
        """``planned``: plan every formation change and run the safety layer; ``paper``: eq. 17-19 only."""
        if mode not in ("planned", "paper"):
            raise ConfigError(f"avoidance must be planned or paper, got {mode!r}")
        if mode == "planned" and (self._planner_params is None or self._safety_layer is None):
            raise ConfigError("avoidance planned needs a planner and a safety layer (build the fleet with both)")
        if mode == "paper":
            self.law.repulsion_cap_m = None  # the paper's eq. 17 as configured
        if mode == "planned" and self.law.safety_layer is None and self._safety_layer is not None:
            # Switched on in flight: the layer's model of PX4's loop starts from the velocities flown now.
            self._safety_layer.reset(self._snapshot()[1] if self.vehicles else None)
        self.avoidance = mode
        self.planner = self._planner_params if mode == "planned" else None
        self.law.safety_layer = self._safety_layer if mode == "planned" else None

    def plan_transition(self) -> TransitionPlan | None:
        """Plan the way into the current target's slots from where the vehicles are (``avoidance: planned``).

        Planned in the formation's frame for the vehicles in the loop; the others are obstacles where they were
        last seen. The safety layer's stop distance is fitted to the new formation: never more than half way
        from the collision distance to its closest pair of slots, so that it does not push neighbours off them."""
        target = self.target
        if self.planner is None or target is None or target.fixed_positions is not None:
            return None
        active = self.safety.active
        idx = np.nonzero(active)[0]
        if len(idx) == 0:
            return None
        positions = self.safety.obstacle_positions(now(), self._snapshot()[0])
        goal_ned = target.goal()
        positions = np.where(np.isfinite(positions), positions, goal_ned)
        turn = rotation_about_down(target.heading_deg)
        relative = positions - target.leader
        relative[:, 2] = positions[:, 2] + target.altitude_m
        frame = relative @ turn  # NED -> formation frame (the inverse rotation)
        goal = np.zeros_like(frame)
        goal[:, :2] = target.offsets[target.assignment][:, :2]
        goal[~active] = frame[~active]
        params = self.planner
        leader_speed = float(target.speed_mps) if target.moving else 0.0
        u_max_xy = float(self.law.u_max[0])
        speed = max(0.5, min(params.speed_mps, 0.9 * u_max_xy - leader_speed))
        if speed != params.speed_mps:
            params = dataclasses.replace(params, speed_mps=speed)
        plan = plan_transition(frame[idx], goal[idx], params, obstacles=frame[~active])
        start, end = frame.copy(), goal.copy()
        start[idx], end[idx] = plan.start, plan.goal
        layer = np.zeros(len(frame))
        layer[idx] = plan.layer
        target.plan = dataclasses.replace(plan, start=start, goal=end, layer=layer)
        target.plan_elapsed_s = 0.0
        self._fit_safety_layer(goal[idx])
        return target.plan

    def _fit_safety_layer(self, slots: np.ndarray) -> None:
        """Fit the safety layer's stop distance and the repulsion's reach to the formation's closest slots."""
        layer = self.law.safety_layer
        if layer is None:
            return
        collision = self.settings.collision_distance_m
        tightest = float(np.min(pdist(slots[:, :2]), initial=math.inf)) if len(slots) > 1 else math.inf
        stop = min(collision + self.STOP_MARGIN_M, collision + 0.5 * max(tightest - collision, 0.0))
        layer.params = dataclasses.replace(layer.params, stop_distance_m=max(stop, 1e-3))
        # Eq. 17 pushes neighbours apart below the safe distance: in a formation tighter than that, it would hold
        # every vehicle off its slot for good. The safety layer keeps such pairs apart instead.
        cap = self.REPULSION_FRACTION * tightest
        self.law.repulsion_cap_m = cap if cap < self.law.repulsion.safe_distance_m else None

    REPULSION_FRACTION = 0.9
    """Under planned avoidance the repulsion acts within at most this fraction of the closest slot spacing."""

    STOP_MARGIN_M = 0.25
    """The safety layer keeps pairs able to stop this far outside the collision distance (tight formations:
    less, see :meth:`_fit_safety_layer`)."""

    def _clear_of_lost(
        self, target: FormationTarget, offsets: np.ndarray, slots: np.ndarray, lost: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Shift a new formation (as a whole: the shape and its spacing stay) so that no slot lies within the
        repulsion's safe distance (plus the settle tolerance) of a lost vehicle's last known position."""
        lost = lost[np.all(np.isfinite(lost), axis=1)]
        distance = self.law.repulsion.safe_distance_m + self.settings.settle_tolerance_m
        if not len(lost) or clearance(slots, lost) >= distance:
            return offsets, slots
        shift = clearing_shift(slots, lost, distance)
        # in the formation's own frame, so that the shift turns and moves with the leader like the slots
        offsets = offsets + shift @ rotation_about_down(target.heading_deg)
        slots = desired_positions(target.leader, offsets, target.heading_deg, target.altitude_m)
        gap = clearance(slots, lost)
        text = (f"formation shifted {float(np.linalg.norm(shift)):.1f} m to keep {gap:.1f} m from the last known "
                f"position of {names_text([self.names[i] for i in np.nonzero(~self.safety.active)[0]], self.names)}")
        self.log.event(now(), "clearance", text if gap >= distance else f"{text} (less than {distance:g} m)")
        return offsets, slots

    def _apply_geofence(self, t, fence, positions: np.ndarray, command: np.ndarray, active: np.ndarray) -> np.ndarray:
        clamped, changed = fence.clamp(positions, command)
        outside = ~fence.inside(positions) & active
        if outside.any():
            if fence.action == "land":
                for i in np.nonzero(outside & ~self._grounded)[0]:
                    self.safety.active[i] = False
                    self._grounded[i] = True
                    self._incident(t, "geofence", [int(i)], "vehicle lands")
                    self._spawn(self._land_one(int(i)))
                clamped[outside] = 0.0
            else:
                clamped[outside] = fence.inward(positions[outside]) * fence.return_speed_mps
                for i in np.nonzero(outside & ~self._outside)[0]:
                    self._incident(t, "geofence", [int(i)], "commanded back inside")
        self._outside = outside
        if changed.any():
            self.geofence_clamps += int(changed.sum())
        return clamped

    async def _land_one(self, i: int) -> None:
        try:
            async with asyncio.timeout(self._one_command_s):
                await self.vehicles[i].land()
        except (TimeoutError, BackendError) as exc:
            self.log.event(now(), "error", f"land failed: {describe_error(exc)}", [self.names[i]])

    def _watch_links(self, t: float, tel: TelemetryArrays) -> None:
        """While PX4 flies a landing or hold, a vehicle that goes quiet or whose link drops is still reported
        (and dead-reckoned as an obstacle), but nothing is commanded: every vehicle has already left offboard."""
        _, _, reasons = self._assess_links(t, tel)
        for i, reason in reasons:
            self._incident(t, reason, [i], "reported only: every vehicle has left offboard")

    def _monitor_tick(self, t: float, tel: TelemetryArrays) -> None:
        """Every vehicle has left offboard (landing or holding): keep logging and watching, command nothing."""
        positions, velocities = tel.position_ned, tel.velocity_ned
        none = np.full_like(positions, np.nan)
        zeros = np.zeros_like(positions)
        self.positions = positions
        self.errors = np.full(len(self.vehicles), np.nan)
        airborne = ~tel.landed
        self._watch_links(t, tel)
        known = self.safety.obstacle_positions(t, positions)  # the same estimates as in formation flight
        seen = np.where(airborne[:, None], known, np.nan)
        for pair in self.separation.update(t - self.t0, seen):
            a, b = self.names[pair[0]], self.names[pair[1]]
            dist = float(np.linalg.norm(seen[pair[0]] - seen[pair[1]]))
            self.log.event(t, "collision", f"{a} and {b} {dist:.2f} m apart while leaving the formation", [a, b])
            self._incident(t, "separation_breach", list(pair), "logged")
        self._report_near_misses(t, seen, " while leaving the formation")
        self.log.tick(t, self.step_index, positions, velocities, none, zeros, none, zeros)
        if self.on_tick is not None:
            self.on_tick(self)

    async def _sender(self, k: int) -> None:
        vehicle = self.vehicles[k]
        ready = self._command_ready[k]
        while True:
            await ready.wait()
            ready.clear()
            if not self.safety.active[k]:
                continue  # released to Hold: a setpoint would pull it back into offboard
            v = self._commands[k]
            try:
                async with asyncio.timeout(self.settings.send_timeout_s):
                    await vehicle.set_velocity_ned((float(v[0]), float(v[1]), float(v[2])), self.setpoint_yaw_deg)
            except (TimeoutError, BackendError) as exc:
                logger.debug("%s: setpoint not sent: %r", vehicle.name, exc)

    async def _batch_sender(self, batch: SwarmBatch, rows: np.ndarray) -> None:
        """Every tick's commands in one call to the backend's batch, with :meth:`_sender`'s rules: nothing to a
        vehicle released to Hold, nothing non-finite (the tick already made each command finite)."""
        ready = self._command_ready[0]
        while True:
            await ready.wait()
            ready.clear()
            commands = self._commands
            send = self.safety.active & np.all(np.isfinite(commands), axis=1)
            if not send.any():
                continue
            try:
                async with asyncio.timeout(self.settings.send_timeout_s):
                    await batch.set_velocities_ned(rows[send], commands[send], self.setpoint_yaw_deg)
            except (TimeoutError, BackendError) as exc:
                logger.debug("setpoints not sent: %r", exc)

    @property
    def setpoint_yaw_deg(self) -> float:
        """Every vehicle faces the formation's heading (0 north, 90 east); a station-keeping target (after
        takeoff, while securing) keeps the last one, so nothing turns on its way down."""
        target = self.target
        if target is not None and target.fixed_positions is None:
            self._yaw_deg = float(target.heading_deg)
        return self._yaw_deg

    @property
    def min_separation_m(self) -> float:
        return self.separation.min_separation_m

    @property
    def formation_error_m(self) -> float:
        return float(np.nanmax(self.errors)) if np.isfinite(self.errors).any() else math.nan
