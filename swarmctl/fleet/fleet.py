"""The fleet: the swarm's lifecycle over any vehicle backend.

Lifecycle (all or nothing): connect every vehicle concurrently with a timeout (if one does not come up, the error
names it and nothing takes off); arm and take off together; start the control loop (:mod:`.loop`), which streams
setpoints, and only then start offboard (with bounded retries, confirmed from telemetry); fly; land together.
Whatever happens (an error, a refused command, cancellation by Ctrl-C or SIGTERM), :meth:`Fleet.secure` ends with
every vehicle holding or landing, and the setpoint stream keeps running until each vehicle has left offboard.

The fleet's parts: its plural commands (:mod:`.commands`), its loop (:mod:`.loop`), its recovery of lost and
fenced-out vehicles (:mod:`.recovery`) and its avoidance (:mod:`.avoidance`), sharing one :mod:`.state`.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Coroutine, Sequence
from typing import Any

import numpy as np
from scipy.spatial.distance import pdist

from swarmctl.clock import Ticker, now
from swarmctl.control.law import FormationLaw
from swarmctl.control.planner import PlannerParams, TransitionPlan
from swarmctl.errors import BackendError, CommandTimeout, NotWaitedFor, SwarmError, describe_error
from swarmctl.fleet.avoidance import Avoidance
from swarmctl.fleet.commands import FleetCommands
from swarmctl.fleet.loop import FormationLoop
from swarmctl.fleet.plural import VehicleResult, names_text, secure_text
from swarmctl.fleet.recovery import Recovery
from swarmctl.fleet.state import FleetSettings, FleetState
from swarmctl.fleet.status import FleetStatus
from swarmctl.fleet.target import FormationTarget
from swarmctl.report.log import FlightLog
from swarmctl.safety import SafetyPolicy
from swarmctl.tasks import cancel_and_wait
from swarmctl.vehicles.base import FlightMode, TelemetryArrays, Vehicle

__all__ = ["CONNECT_PROGRESS_S", "HOLD_BEFORE_LAND_S", "LAND_BRAKE_S", "Fleet"]

logger = logging.getLogger(__name__)

CONNECT_PROGRESS_S = 3.0
"""How often a connect still waiting says which vehicles it waits for."""
LAND_BRAKE_S = 0.5
"""Zero velocity this long before PX4 lands the swarm (see :meth:`Fleet.land`)."""
LANDING_SILENCE_S = 5.0
"""A vehicle not heard this long is not waited for to touch down (it cannot be seen to)."""
MODE_SEEN_S = 2.0
"""How long securing waits for telemetry to show that a vehicle that obeyed has left offboard (PX4 says its mode
in its heartbeat, once a second)."""
HOLD_BEFORE_LAND_S = 10.0
"""How long securing asks a vehicle to hold before it lands one that keeps refusing (see :meth:`Fleet.secure`)."""


class Fleet(FleetStatus):
    """Drives a list of vehicles as one swarm. Create, then ``connect``, ``takeoff``, ``start_formation_control``."""

    STOP_MARGIN_M = Avoidance.STOP_MARGIN_M
    REPULSION_FRACTION = Avoidance.REPULSION_FRACTION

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
        self.state = state = FleetState(vehicles, law, settings or FleetSettings(), log, safety)
        self.vehicles, self.names, self.law, self.settings = state.vehicles, state.names, law, state.settings
        self.log, self.safety, self.stats = state.log, state.safety, state.stats
        self.settle = state.settle
        self.on_connect_progress: Callable[[list[str], list[str]], None] | None = None
        """Told, while connecting, which vehicles are up and which are still awaited (see :meth:`connect`)."""
        self.on_tick = on_tick
        self.avoider = Avoidance(state, planner, avoidance)
        self.commands = FleetCommands(state)
        self.each = self.commands.each
        """One operation on every vehicle, one result each (see :meth:`FleetCommands.each
        <swarmctl.fleet.commands.FleetCommands.each>`)."""
        self.each_or_raise = self.commands.each_or_raise
        """... asked again where that is safe, raising if some still failed (see :meth:`FleetCommands.each_or_raise
        <swarmctl.fleet.commands.FleetCommands.each_or_raise>`)."""
        self.recovery = Recovery(state)
        self.loop = FormationLoop(state, self.recovery, self._ticked)
        self.observers = self.loop.observers
        self._airborne = False

    def mark_start(self, t0: float) -> None:
        """Times in the log, the events and the collision records are counted from ``t0`` (mission start)."""
        self.state.t0 = t0
        self.log.t0 = t0

    # -- the parts' operations, as the fleet's ----------------------------------------------------------

    def set_avoidance(self, mode: str) -> None:
        """``planned``: plan every formation change and run the safety layer; ``paper``: eq. 17-19 only."""
        self.avoider.set_mode(mode)

    def plan_transition(self) -> TransitionPlan | None:
        """Plan the way into the current target's slots (see :meth:`Avoidance.plan_transition
        <swarmctl.fleet.avoidance.Avoidance.plan_transition>`)."""
        return self.avoider.plan_transition()

    def reassign(self, rebuild: bool = True) -> None:
        """Give the formation's slots to the active vehicles (see :meth:`Recovery.reassign
        <swarmctl.fleet.recovery.Recovery.reassign>`)."""
        self.recovery.reassign(rebuild)

    def _spawn(self, coro: Coroutine[Any, Any, None]) -> asyncio.Task[None]:
        """A safety action in the background, owned by the recovery (stop_loop ends it)."""
        return self.recovery.spawn(coro)

    def _snapshot(self) -> tuple[np.ndarray, np.ndarray]:
        return self.state.snapshot()

    def _tick(self, t: float, dt: float, stalled: bool) -> None:
        """One tick of the loop (the loop calls it through the fleet, every period)."""
        self.loop.tick(t, dt, stalled)

    def _ticked(self) -> None:
        if self.on_tick is not None:
            self.on_tick(self)

    # -- the target ---------------------------------------------------------------------------------------

    def set_target(self, target: FormationTarget) -> None:
        """Fly ``target`` from the next tick on (a new target: targets are never changed in place)."""
        self.state.target = target
        self.settle.reset()

    def stop_leader(self) -> None:
        """The leader stops as soon as it can (see :meth:`FormationTarget.stopped`); the formation keeps its slots."""
        if self.state.target is not None:
            self.state.target = self.state.target.stopped()

    # -- lifecycle ----------------------------------------------------------------------------------------

    async def connect(self, timeout_s: float) -> None:
        """Connect to every vehicle; if any does not come up, disconnect all and raise (nothing flies).

        While some are still missing, ``on_connect_progress(connected, waiting)`` (names) is called every
        ``CONNECT_PROGRESS_S`` seconds."""
        connected: list[str] = []
        # Nothing flies unless every vehicle comes up: once one has failed, the others are not waited for.
        first_failure: asyncio.Future[str] = asyncio.get_running_loop().create_future()

        async def connect_one(v: Vehicle) -> None:
            try:
                await v.connect(timeout_s)
            except Exception:
                if not first_failure.done():
                    first_failure.set_result(v.name)
                raise
            connected.append(v.name)

        async def one(v: Vehicle) -> None:
            connecting = asyncio.ensure_future(connect_one(v))
            try:
                either: set[asyncio.Future[Any]] = {connecting, first_failure}
                await asyncio.wait(either, return_when=asyncio.FIRST_COMPLETED)
            finally:
                stopped_here = not connecting.done()
                await cancel_and_wait([connecting])  # also reads a failure that came with our own cancellation
            if stopped_here and connecting.cancelled():
                raise NotWaitedFor(f"not waited for once {first_failure.result()} had failed", v.name)
            connecting.result()

        async def report() -> None:
            while True:
                await asyncio.sleep(CONNECT_PROGRESS_S)
                if self.on_connect_progress is not None:
                    self.on_connect_progress(list(connected), [n for n in self.names if n not in connected])

        reporter = asyncio.create_task(report(), name="connect-progress")
        try:
            async with self.state.messages.watching():
                await self.each_or_raise("connect", one, bounded=False)  # a wait: must not hold a command slot
        except SwarmError:
            await self.each(lambda v: v.disconnect(), bounded=False)
            raise
        finally:
            for exc in await cancel_and_wait([reporter]):
                logger.warning("the connect progress lines stopped: %r", exc)
        self.log.event(now(), "connected", f"{len(self.vehicles)} vehicles ready", self.names)

    async def takeoff(self, altitude_m: float, timeout_s: float) -> None:
        """Arm and take off together; returns when every vehicle holds at the altitude. The climb is PX4's, and
        its separation is watched as formation flight's is (from here on, one record for the whole flight)."""
        state = self.state
        state.separation.restart()  # a new flight: no pair is close yet
        state.climb_abort = None
        async with state.messages.watching():  # the loop does not run yet: PX4's messages are watched here
            watch = asyncio.create_task(self._watch_climb(), name="climb watch")
            watch.add_done_callback(self.loop.task_done)  # one that dies fails the flight at once
            try:
                await self._take_off(altitude_m, timeout_s)
            finally:
                await cancel_and_wait([watch])
        if state.climb_abort is not None:
            raise state.climb_abort  # a breach in the climb under on_separation: hold, acted on at the top
        self.check()  # the climb's watch failed (its error is the flight's)

    async def _watch_climb(self) -> None:
        """Every period, the separation of every vehicle (the loop's rate, on their telemetry): those still on the
        ground too, which stood apart (checked before arming) and which a climbing neighbour may drift into."""
        ticker = Ticker(1.0 / self.settings.rate_hz)
        while True:
            await ticker.tick()
            positions = self.state.telemetry().position_ned
            self.loop.watch_separation(now(), positions, " while climbing", stop_after="after the climb")

    async def _take_off(self, altitude_m: float, timeout_s: float) -> None:
        retries = self.settings.command_retries
        self._refuse_standing_too_close()  # before anything is armed: nothing to secure then
        self._airborne = True  # from the first arm command on: if one fails, the others may be armed already
        state = self.state
        state.landing[:] = False
        # A new flight (the shell's next takeoff): the last one's failure or stop was handled when it happened.
        state.failure, state.failure_source, state.abort = None, "control loop", None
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

    def _refuse_standing_too_close(self) -> None:
        """Nothing is armed while two vehicles stand closer than the collision distance: the climb is straight up
        and PX4's (watched, but nothing is commanded until the formation loop starts at the top). Real vehicles
        stand where they were put, which no mission check can see."""
        positions, _ = self._snapshot()
        seen = np.nonzero(np.isfinite(positions).all(axis=1))[0]
        if len(seen) < 2:
            return
        # Apart on the ground, horizontally: a vertical estimate error is no closeness of two standing vehicles.
        distances = pdist(positions[seen, :2])
        k = int(np.argmin(distances))
        limit = self.state.separation.collision_distance_m
        if distances[k] < limit:
            i, j = (seen[int(side[k])] for side in np.triu_indices(len(seen), 1))
            raise SwarmError(
                f"{self.names[i]} and {self.names[j]} stand {distances[k]:.2f} m apart, closer than "
                f"collision_distance_m {limit:g}: not taking off; place them farther apart"
            )

    async def start_formation_control(self, target: FormationTarget) -> None:
        """Start the loop (setpoints streaming), then switch every vehicle to offboard, confirmed."""
        state = self.state
        state.target = target
        state.monitoring = False
        if not self.loop.tasks:
            self._reset_for_flight()
            positions, velocities = state.snapshot()
            # A vehicle not seen (NaN) starts the controller at its slot: the first tick takes it out of the
            # formation by the safety policy, which decides what the others do.
            self.law.reset(np.where(np.isfinite(positions), positions, target.desired()),
                           np.where(np.isfinite(velocities), velocities, 0.0))
            self.loop.start(lambda t, dt, stalled: self._tick(t, dt, stalled))  # _tick looked up every tick
        async with state.messages.watching():  # the loop may die before it collects them
            await self._start_offboard()

    async def _start_offboard(self) -> None:
        state = self.state
        # PX4 refuses offboard without a setpoint stream: wait until a few setpoints have gone out (or the loop
        # died trying: then its own error, not a timeout, is what went wrong).
        streaming = await self.loop.wait_streaming(5.0)
        self.check()
        if not streaming:
            raise BackendError("the control loop sent no setpoint within 5 s")
        await asyncio.sleep(3.0 / self.settings.rate_hz)
        await self.each_or_raise("offboard start", lambda v: v.start_offboard(), self.settings.command_retries)
        await self.commands.confirm_mode(FlightMode.OFFBOARD, self.settings.offboard_confirm_s)
        state.in_offboard = True
        self.recovery.release_out_of_formation()  # any taken out while offboard started
        self.log.event(now(), "offboard", "all vehicles in offboard", self.names)

    def _reset_for_flight(self) -> None:
        """A new flight (also after a landing in the same session) starts with nothing carried over."""
        state = self.state
        state.safety.reset()
        state.abort = None
        state.failure = None
        state.failure_source = "control loop"
        self.loop.reset()  # the separation record goes on from the climb (restarted at the takeoff)
        self.recovery.reset()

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
        """Land every vehicle (setpoints keep streaming until each left offboard) and wait for touchdown.

        Offboard vehicles first get zero velocity for :data:`LAND_BRAKE_S`: PX4 starts its Land trajectory from
        the last offboard setpoint (its velocity and acceleration), and from a formation command of 1 m/s it
        flew on real PX4 SITL up to 6 m sideways at 3 m/s before turning back, through a neighbour's place."""
        self.check()  # a fault or a stop by the safety policy that came first is handled as such
        self.state.in_offboard = False  # no vehicle is taken out of, or put back into, offboard from here on
        async with self.state.messages.watching():  # to the last "Disarmed", after the loop has stopped
            try:
                if self.loop.tasks and not self.state.monitoring:
                    self.state.braking = True
                    self.log.event(now(), "brake", f"zero velocity for {LAND_BRAKE_S:g} s before PX4 lands",
                                   self.names)
                    await asyncio.sleep(LAND_BRAKE_S)
                # Each is marked as it accepts: if another refuses, securing must not hold the landing ones.
                await self.each_or_raise("land", self._land_one, self.settings.command_retries)
                self.state.monitoring = True  # PX4 flies the landing: no more setpoints, but the log goes on
            finally:
                self.state.braking = False  # a later takeoff flies formations again
            self.log.event(now(), "land", "all vehicles landing", self.names)
            self._supersede_abort("every vehicle is landing already")
            unseen = await self._wait_landed(timeout_s)
            await self.stop_loop()
        self._airborne = False
        but = f" but {names_text(unseen, self.names)} (not seen)" if unseen else ""
        self.log.event(now(), "landed", f"all vehicles landed{but}", self.names)

    async def _land_one(self, vehicle: Vehicle) -> None:
        await vehicle.land()
        self.state.landing[self.vehicles.index(vehicle)] = True

    def _supersede_abort(self, why: str) -> None:
        """A stop the safety policy asked for while every vehicle was being landed or secured (a vehicle lost
        during the brake or a retried command) is not acted on: PX4 already flies each one down, or holds it, and
        holding a landing vehicle in the air is no safer. Said in the log, so that nothing is silent."""
        abort, self.state.abort = self.state.abort, None
        if abort is not None:
            self.log.event(now(), "error", f"{abort}: not acted on, {why}", self.names)

    async def _wait_landed(self, timeout_s: float, check: bool = True) -> list[str]:
        """Wait for every reachable vehicle to be down and disarmed; ``check``: fail early if the loop died or
        the safety policy stopped the mission (not while securing the swarm after exactly that). Returns the
        vehicles whose link is up but whose telemetry went silent before they were seen down."""
        deadline = now() + timeout_s
        while True:
            # A vehicle whose link is gone, or that has been silent for LANDING_SILENCE_S, cannot be watched (nor
            # landed): its last state stays in the summary.
            tel = self.state.telemetry()
            t = now()
            heard = self._heard(t, tel, LANDING_SILENCE_S)
            flying = [self.names[i] for i in np.nonzero(heard & (tel.armed | ~tel.landed))[0]]
            if not flying:
                unseen = [self.names[i] for i in np.nonzero(tel.connected & ~heard & (tel.armed | ~tel.landed))[0]]
                if unseen:
                    self.log.event(t, "error", "telemetry silent, its landing not seen (its last state is in the "
                                   "summary)", unseen)
                return unseen
            if now() >= deadline:
                raise BackendError(f"{names_text(flying, self.names)} not landed after {timeout_s:g} s")
            if check:
                self.check()
            await asyncio.sleep(0.1)

    async def secure(self, action: str = "land", timeout_s: float = 90.0) -> list[VehicleResult]:
        """Bring every vehicle to a safe state after a fault or interruption: land (or hold), never raising. A
        vehicle that refuses to hold for :data:`HOLD_BEFORE_LAND_S` is landed instead."""
        async with self.state.messages.watching():  # PX4's reasons for the fault, and its landing, are logged
            return await self._secure(action, timeout_s)

    async def _secure(self, action: str, timeout_s: float) -> list[VehicleResult]:
        state = self.state
        state.abort = None  # being handled here
        state.in_offboard = False
        if not self.airborne:
            await self.stop_loop()
            return []
        self.log.event(now(), "secure", f"{action} every vehicle", self.names)
        if state.target is not None:
            # Keep streaming, but only to stop: nothing should chase a formation while we bring them down.
            n = len(self.vehicles)
            state.target = FormationTarget(leader=np.zeros(3), offsets=np.zeros((n, 3)), assignment=np.arange(n),
                                           fixed_positions=self._hold_positions())
        deadline = now() + timeout_s
        if action == "land":
            results = await self.commands.until_done(lambda v: v.land(), "land", deadline)
            self._landing(results)
            self.log.event(now(), "secured", secure_text(action, results, self.names), self.names)
        else:
            # A vehicle that accepted a land already is left to land: holding it in the air is no safer.
            landing = [v.name for v, down in zip(self.vehicles, state.landing, strict=True) if down]
            asked = [v for v in self.vehicles if v.name not in landing]
            held = await self.commands.until_done(lambda v: v.hold(), "hold", min(deadline, now() + HOLD_BEFORE_LAND_S),
                                                  asked)  # fmt: skip
            landed = await self._land_refusers(held, deadline)
            # What each vehicle really does: held, landed instead, or landing already.
            outcome = {r.name: r for r in held} | {r.name: r for r in landed}
            outcome |= {name: VehicleResult(name, None, 0, "land") for name in landing}
            results = [outcome[name] for name in self.names]
            self.log.event(now(), "secured", secure_text(action, results, self.names), self.names)
        await self._end_stream_at_rest()
        state.monitoring = True
        if action == "land":
            try:
                await self._wait_landed(max(1.0, deadline - now()), check=False)
                self._airborne = False
            except BackendError as exc:
                self.log.event(now(), "error", str(exc))
        else:
            await asyncio.sleep(3.0 / self.settings.rate_hz)
        self._supersede_abort("the swarm is secured already")
        await self.stop_loop()
        return results

    async def _land_refusers(self, held: Sequence[VehicleResult], deadline: float) -> list[VehicleResult]:
        """Land the vehicles that would not hold while their link is up: left in offboard, each would lose its
        setpoint stream when the loop stops. Returns the land's results (only for those asked)."""
        by_name = {v.name: v for v in self.vehicles}
        up = [by_name[r.name] for r in held if not r.ok]
        # one down and disarmed is not flying (PX4 may refuse its Hold): there is nothing to land
        refused = [v for v in up if v.telemetry.connected and (v.telemetry.armed or not v.telemetry.landed)]
        if not refused:
            return []
        self.log.event(now(), "error", "would not hold: landing instead", [v.name for v in refused])
        results = await self.commands.until_done(lambda v: v.land(), "land", deadline, refused)
        self._landing(results)
        return results

    def _landing(self, results: Sequence[VehicleResult]) -> None:
        """Mark the vehicles that accepted a land command (see :attr:`FleetState.landing`)."""
        ok = {r.name for r in results if r.ok}
        self.state.landing |= np.array([name in ok for name in self.names])

    async def _end_stream_at_rest(self) -> None:
        """Before the setpoints stop, a vehicle still in offboard (it obeyed neither hold nor land) is sent zero
        velocity for a few ticks, so that what MAVSDK goes on resending is a hover in place, until PX4's own
        offboard-loss failsafe takes it; and the operator is told."""
        if not self.loop.tasks or self.state.monitoring:
            return
        deadline = now() + MODE_SEEN_S  # a command's answer comes before the telemetry that shows the new mode
        while stuck := self._seen_in_offboard():
            if now() >= deadline:
                break
            await asyncio.sleep(0.05)
        if not stuck:
            return
        self.log.event(now(), "error", "still in OFFBOARD: its setpoints end with zero velocity, and PX4's "
                       "offboard-loss failsafe takes it", stuck)
        self.state.braking = True
        try:
            await asyncio.sleep(3.0 / self.settings.rate_hz)
        finally:
            self.state.braking = False

    def _seen_in_offboard(self) -> list[str]:
        """The vehicles whose fresh telemetry shows OFFBOARD (a silent one's last mode says nothing of now: it was
        reported lost, and its release sent it zero velocity)."""
        tel = self.state.telemetry()
        heard = self._heard(now(), tel, self.state.safety.policy.stale_s)
        return [self.names[i] for i in np.nonzero(heard & (tel.flight_mode == FlightMode.OFFBOARD))[0]]

    def _heard(self, t: float, tel: TelemetryArrays, within_s: float) -> np.ndarray:
        """The vehicles on their link and heard within ``within_s`` at ``t`` (the time we were deaf not counted)."""
        return np.asarray(tel.connected & (self.state.safety.silence(t, tel.timestamp_s) <= within_s))

    def _hold_positions(self) -> np.ndarray:
        positions, _ = self.state.snapshot()
        fallback = self.target.desired() if self.target is not None else np.zeros_like(positions)
        return np.where(np.isfinite(positions), positions, fallback)

    async def stop_loop(self) -> None:
        """Stop the loop, the senders and every background task, and wait for each (their owner is here)."""
        if self.state.monitoring and self.loop.tasks:
            # A link that dropped since the last tick (the wait for touchdown may end on exactly that) is reported.
            self.recovery.watch_links(now(), self.state.telemetry())
        tasks = self.loop.take_tasks() + self.recovery.tasks.take()
        for exc in await cancel_and_wait(tasks):
            # The loop's and the background tasks' errors were reported when they happened (their callbacks).
            logger.debug("fleet task ended with %r", exc)
        self.state.messages.collect()

    def check(self) -> None:
        """Raise if the loop died or the safety policy stopped the mission (waits call this)."""
        state = self.state
        if state.failure is not None:
            raise SwarmError(f"{state.failure_source} failed: {describe_error(state.failure)}") from state.failure
        if state.abort is not None:
            raise state.abort
