"""The fleet's fixed-rate formation loop: :class:`FormationLoop`.

It ticks on absolute deadlines (:class:`~swarmctl.clock.Ticker`). Each tick takes the latest telemetry snapshot
of every vehicle (never awaiting a vehicle), computes desired slot positions from the
:class:`~swarmctl.fleet.target.FormationTarget`, runs the pure :class:`~swarmctl.control.law.FormationLaw`
(ADRC + repulsion + limit), and hands each command to that vehicle's sender task, so a slow link delays only its
own vehicle. A tick that starts more than two periods late sends zero velocity instead (MAVSDK would otherwise
keep resending a stale command), and the stall is counted. A non-finite number never reaches a vehicle.

A backend that reaches all of the fleet's vehicles at once (a :class:`~swarmctl.vehicles.base.SwarmBatch`) is
driven through one sender task that hands every command over in one call per tick, with the same rules
(nothing to a vehicle released to Hold, nothing non-finite). Backends without one keep a sender per vehicle.

Once every vehicle has left offboard (landing or holding), the loop is a monitor: it logs and watches, and
commands nothing.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable

import numpy as np

from swarmctl.clock import Ticker, now
from swarmctl.control.law import LawOutput
from swarmctl.errors import BackendError, SafetyAbort, describe_error
from swarmctl.fleet.recovery import Recovery
from swarmctl.fleet.state import FleetState
from swarmctl.tasks import cancel_and_wait
from swarmctl.vehicles.base import SwarmBatch, TelemetryArrays

__all__ = ["FormationLoop"]

logger = logging.getLogger(__name__)

Tick = Callable[[float, float, bool], None]


class FormationLoop:
    """The control loop and the setpoint senders of one fleet, and what the last tick saw and sent."""

    def __init__(self, state: FleetState, recovery: Recovery, on_tick: Callable[[], None]) -> None:
        self.state = state
        self.recovery = recovery
        self._on_tick = on_tick
        n = len(state.vehicles)
        self.errors = np.full(n, np.nan)
        self.positions = np.full((n, 3), np.nan)
        self.last_command = np.zeros((n, 3))
        self.nonfinite_blocked = 0
        self.observers: list[Callable[[float, np.ndarray, np.ndarray], None]] = []
        self._commands = np.zeros((n, 3))
        self._command_ready = [asyncio.Event() for _ in range(1 if state.batch is not None else n)]
        self.tasks: list[asyncio.Task[None]] = []
        """The loop and the senders while they run; their owner is :meth:`stop`."""
        self._streaming = asyncio.Event()
        self._last_tick_t: float | None = None
        self._sample_times = np.full(len(state.vehicles), np.nan)
        self._counted_times = np.full(len(state.vehicles), np.nan)

    def reset(self) -> None:
        """A new flight: no setpoint sent yet, no previous tick."""
        self._streaming.clear()
        self.state.stats.restart()
        self._last_tick_t = None

    # -- the tasks --------------------------------------------------------------------------------------

    def start(self, tick: Tick) -> None:
        """Start the loop (calling ``tick`` every period) and the senders."""
        self.tasks = [asyncio.create_task(self._control_loop(tick), name="control-loop")]
        if self.state.batch is not None:
            self.tasks.append(asyncio.create_task(self._batch_sender(*self.state.batch), name="setpoints"))
        else:
            self.tasks += [
                asyncio.create_task(self._sender(k), name=f"setpoints-{v.name}")
                for k, v in enumerate(self.state.vehicles)
            ]
        for task in self.tasks:
            task.add_done_callback(self.task_done)

    async def wait_streaming(self, timeout_s: float) -> bool:
        """Wait until a few setpoints have gone out, the loop or a sender died, or ``timeout_s``; True if
        setpoints stream."""
        streaming = asyncio.create_task(self._streaming.wait(), name="streaming")
        try:
            await asyncio.wait([streaming, *self.tasks], timeout=timeout_s, return_when=asyncio.FIRST_COMPLETED)
        finally:
            await cancel_and_wait([streaming])
        return self._streaming.is_set()

    def take_tasks(self) -> list[asyncio.Task[None]]:
        """The loop and the senders, handed over to be ended (the loop no longer runs)."""
        tasks, self.tasks = self.tasks, []
        return tasks

    def task_done(self, task: asyncio.Task[None]) -> None:
        """The supervisor of the loop, the senders and the climb's watch: one that dies (not cancelled) fails the
        flight, and any but the loop (which reports its own end) is said at once, by its task's name."""
        if task.cancelled():
            return
        exc = task.exception()
        if exc is None:
            return
        control_loop = task.get_name() == "control-loop"
        if self.state.fail(exc, None if control_loop else task.get_name()) and not control_loop:
            logger.error("%s failed: %r", task.get_name(), exc)
            self.state.log.event(now(), "error", f"{task.get_name()} failed: {describe_error(exc)}")

    async def _control_loop(self, tick: Tick) -> None:
        state = self.state
        period = 1.0 / state.settings.rate_hz
        ticker = Ticker(period)
        missed_seen = 0  # the ticker's count of missed deadlines at the last tick (each flight has its own ticker)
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
                    state.safety.note_blind(last_tick + period, t)
                last_tick = t
                missed, missed_seen = ticker.overruns - missed_seen, ticker.overruns
                started, started_cpu = time.perf_counter(), time.thread_time()
                tick(t, period, stalled)
                state.stats.record(t, time.perf_counter() - started, time.thread_time() - started_cpu, now(), missed)
                self._streaming.set()
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # the watchdog: whatever killed the loop, stop the vehicles (and re-raise)
            state.fail(exc, "control loop")  # unless a sender or a safety action failed first: that is the cause
            logger.exception("control loop failed")
            self._commands[:] = 0.0
            self._sample_times[:] = np.nan  # the zero velocity is computed from nothing
            for event in self._command_ready:
                event.set()
            raise

    async def _sender(self, k: int) -> None:
        state = self.state
        vehicle = state.vehicles[k]
        ready = self._command_ready[k]
        while True:
            await ready.wait()
            ready.clear()
            if not state.safety.active[k]:
                continue  # released to Hold: a setpoint would pull it back into offboard
            v = self._commands[k]
            state.stats.record_latency(self._fresh_latency(np.array([k])))
            try:
                async with asyncio.timeout(state.settings.send_timeout_s):
                    await vehicle.set_velocity_ned((float(v[0]), float(v[1]), float(v[2])), state.setpoint_yaw_deg)
            except (TimeoutError, BackendError) as exc:
                logger.debug("%s: setpoint not sent: %r", vehicle.name, exc)

    async def _batch_sender(self, batch: SwarmBatch, rows: np.ndarray) -> None:
        """Every tick's commands in one call to the backend's batch, with :meth:`_sender`'s rules: nothing to a
        vehicle released to Hold, nothing non-finite (the tick already made each command finite)."""
        state = self.state
        ready = self._command_ready[0]
        while True:
            await ready.wait()
            ready.clear()
            commands = self._commands
            send = state.safety.active & np.isfinite(commands).all(axis=1)
            if not send.any():
                continue
            state.stats.record_latency(self._fresh_latency(np.nonzero(send)[0]))
            try:
                async with asyncio.timeout(state.settings.send_timeout_s):
                    await batch.set_velocities_ned(rows[send], commands[send], state.setpoint_yaw_deg)
            except (TimeoutError, BackendError) as exc:
                logger.debug("setpoints not sent: %r", exc)

    # -- one tick ---------------------------------------------------------------------------------------

    def tick(self, t: float, dt: float, stalled: bool) -> None:
        state = self.state
        assert state.target is not None
        tel = state.telemetry()
        state.messages.maybe_collect(t)
        if state.monitoring:
            self._monitor_tick(t, tel)
            return
        self.recovery.assess(t, tel)
        target = state.target  # the safety policy may have rebuilt it
        assert target is not None
        # after skipped deadlines the leader still moves at its speed: advance by the time really elapsed
        elapsed = dt if self._last_tick_t is None else max(0.0, t - self._last_tick_t)
        self._last_tick_t = t
        target = state.target = target.advanced(elapsed)
        state.turn_to_heading(elapsed)
        desired = target.desired()
        goal = target.goal() if target.plan is not None else desired
        measured = state.safety.obstacle_positions(t, tel.position_ned)
        measured = np.where(np.isfinite(measured), measured, desired)
        rate = target.desired_rate(state.follow_leader)
        out = state.law.compute(desired, measured, state.safety.active, tel.velocity_ned, rate, target.plan is not None)
        command = self._command(t, out.command, measured, stalled)
        self._send(command, np.full(len(command), np.nan) if stalled else tel.timestamp_s)
        watched = self._judge(t, tel.position_ned, goal, measured)
        for observer in self.observers:
            observer(t, watched, goal)
        self._log_tick(t, tel, desired, command, out)

    def _command(self, t: float, command: np.ndarray, measured: np.ndarray, stalled: bool) -> np.ndarray:
        """What is really sent: the law's command inside the geofence, finite, and zero after a stall."""
        state = self.state
        fence = state.safety.policy.geofence
        if fence is not None:
            command = self.recovery.apply_geofence(t, fence, measured, command, state.safety.active)
        finite = np.isfinite(command).all(axis=1)
        if not finite.all():
            bad = np.nonzero(~finite)[0]
            self.nonfinite_blocked += len(bad)
            command = np.where(finite[:, None], command, 0.0)
            state.incident(t, "bad_command", list(bad), "zero velocity sent instead")
        if stalled:
            state.stats.stalls += 1
            command = np.zeros_like(command)
            state.incident(t, "loop_stall", list(range(len(state.names))), "zero velocity sent")
        if state.braking:
            command = np.zeros_like(command)
        return command

    def _fresh_latency(self, rows: np.ndarray) -> np.ndarray:
        """For the setpoints of ``rows`` handed over now, the time since their sample arrived, for the first
        setpoint computed from each sample only (NaN for the others): a sample reused by later ticks is not a
        longer latency, it is no new sample."""
        times = self._sample_times[rows]
        fresh = times != self._counted_times[rows]
        self._counted_times[rows] = times
        return np.where(fresh, now() - times, np.nan)

    def _send(self, command: np.ndarray, sample_times: np.ndarray) -> None:
        """Hand ``command`` to the senders; ``sample_times``: when the telemetry it was computed from arrived
        (NaN where it was not computed from telemetry: a stall's zero velocity)."""
        # The observer learns what is really sent (after the fence, the zeroing of bad commands and stalls):
        # fed the law's own command, it would take every clamp for a disturbance and wind up to the limit.
        self.state.law.commit(command)
        self._commands = command
        self._sample_times = np.where(np.isfinite(sample_times), sample_times, np.nan)
        self.last_command = command
        for event in self._command_ready:
            event.set()

    def _judge(self, t: float, positions: np.ndarray, goal: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """The formation's error, settling and separation this tick; the positions judged (NaN: not in it)."""
        state = self.state
        self.positions = positions
        # A vehicle out of the formation has no slot to be judged by: it counts neither for settling nor error.
        watched = np.where(state.safety.active[:, None], positions, np.nan)
        # Judged against the slots, not the plan's moving points: a formation settles once it is there.
        off = goal - watched
        self.errors = np.sqrt((off * off).sum(axis=1))
        state.settle.update(t, self.errors)
        for pair in state.separation.update(t - state.t0, measured):
            a, b = state.names[pair[0]], state.names[pair[1]]
            dist = float(np.linalg.norm(measured[pair[0]] - measured[pair[1]]))
            state.log.event(t, "collision", f"{a} and {b} {dist:.2f} m apart", [a, b])
            hold = state.safety.policy.on_separation == "hold"
            state.incident(t, "separation_breach", list(pair), "hold every vehicle" if hold else "logged")
            if hold and state.abort is None:
                state.abort = SafetyAbort(f"{a} and {b} came {dist:.2f} m apart: holding every vehicle", "hold")
        self._report_near_misses(t, measured)
        return watched

    def _log_tick(
        self, t: float, tel: TelemetryArrays, desired: np.ndarray, command: np.ndarray, out: LawOutput
    ) -> None:
        state = self.state
        state.log.tick(t, state.step_index, tel.position_ned, tel.velocity_ned, desired, command,
                       out.disturbance, out.repulsion)
        self._on_tick()

    def _report_near_misses(self, t: float, positions: np.ndarray, where: str = "") -> None:
        """One event per near miss that began at this tick, with the pair's distance now."""
        state = self.state
        for i, j in state.separation.new_near_misses:
            a, b = state.names[i], state.names[j]
            dist = float(np.linalg.norm(positions[i] - positions[j]))
            state.log.event(t, "near_miss", f"{a} and {b} {dist:.2f} m apart{where}", [a, b])

    def watch_separation(self, t: float, seen: np.ndarray, where: str, stop_after: str | None = None) -> None:
        """Separation while PX4 flies the vehicles (the climb, the landing): collisions and near misses of the
        positions ``seen`` (NaN: not watched) are logged and counted, as in formation flight. Nothing is
        commanded then; with ``stop_after`` (the climb), a breach under ``on_separation: hold`` stops the
        mission once PX4 has flown that part (``climb_abort``, raised by the takeoff), holding every vehicle."""
        state = self.state
        hold = stop_after is not None and state.safety.policy.on_separation == "hold"
        for pair in state.separation.update(t - state.t0, seen):
            a, b = state.names[pair[0]], state.names[pair[1]]
            dist = float(np.linalg.norm(seen[pair[0]] - seen[pair[1]]))
            state.log.event(t, "collision", f"{a} and {b} {dist:.2f} m apart{where}", [a, b])
            state.incident(t, "separation_breach", list(pair), f"hold every vehicle {stop_after}" if hold else "logged")
            if hold and state.climb_abort is None:
                state.climb_abort = SafetyAbort(f"{a} and {b} came {dist:.2f} m apart{where}: holding every vehicle",
                                                "hold")
        self._report_near_misses(t, seen, where)

    def _monitor_tick(self, t: float, tel: TelemetryArrays) -> None:
        """Every vehicle has left offboard (landing or holding): keep logging and watching, command nothing."""
        state = self.state
        positions, velocities = tel.position_ned, tel.velocity_ned
        none = np.full_like(positions, np.nan)
        zeros = np.zeros_like(positions)
        self.positions = positions
        self.errors = np.full(len(state.vehicles), np.nan)
        airborne = ~tel.landed
        self.recovery.watch_links(t, tel)
        known = state.safety.obstacle_positions(t, positions)  # the same estimates as in formation flight
        self.watch_separation(t, np.where(airborne[:, None], known, np.nan), " while leaving the formation")
        state.log.tick(t, state.step_index, positions, velocities, none, zeros, none, zeros)
        self._on_tick()

