"""Fly a mission: replay its steps on a fleet, measure each step, always end safe, and build the summary.

The backend is chosen by the caller (the CLI) and handed in as a list of vehicles; nothing here can tell a mock
vehicle from a PX4. Step semantics:

- ``takeoff``: arm and take off together, start the formation loop holding every vehicle where it is, then
  offboard;
- ``formation``: new slots (shape or custom), heading, spacing, assignment (``fixed``: slot k to vehicle k as in
  the paper; ``optimal``: minimum total squared travel); returns at once, the next steps watch it settle;
- ``hold``: a duration, or until settled (with a timeout: on timeout the mission goes on and the step is
  reported unsettled);
- ``move``: the virtual leader travels the waypoints at the given speed, the formation follows; returns on
  arrival;
- ``altitude``: change the common altitude;
- ``land``: descend in formation to a low height (:mod:`~swarmctl.mission.landing`), then land together and
  wait for touchdown and disarm.

A mission's ``faults:`` are injected alongside the steps, at their times (:mod:`~swarmctl.mission.faults`).

Each step is measured from its start until the next step that changes the target (``formation``, ``move``,
``altitude``, ``land``), so a formation step's settling is seen through the holds that follow it.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import itertools
import logging
import math
import signal
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarmctl.clock import now
from swarmctl.control import formation as formations
from swarmctl.control.adrc import AdrcParams
from swarmctl.control.assignment import assign_slots
from swarmctl.control.barrier import BarrierParams, SafetyLayer
from swarmctl.control.law import FormationLaw, make_controller
from swarmctl.control.planner import PlannerParams, TransitionPlan
from swarmctl.errors import CommandRefused, ConfigError, SafetyAbort, SwarmError, describe_error
from swarmctl.fleet import Fleet, FleetSettings, FormationTarget, VehicleResult, secure_text
from swarmctl.mission.faults import FaultTimeline
from swarmctl.mission.landing import descend_in_formation
from swarmctl.mission.model import (
    AltitudeStep,
    FormationStep,
    HoldStep,
    LandStep,
    Mission,
    MoveStep,
    Step,
    TakeoffStep,
)
from swarmctl.report import StepMetrics
from swarmctl.report.log import FlightLog
from swarmctl.safety import SafetyPolicy
from swarmctl.tasks import cancel_and_wait, task_error
from swarmctl.vehicles.base import Telemetry, Vehicle

__all__ = ["EXIT_CODES", "TARGET_CHANGING", "MissionRun", "build_fleet", "exit_code", "fly_mission"]

logger = logging.getLogger(__name__)

TARGET_CHANGING = (FormationStep, MoveStep, AltitudeStep, LandStep)
"""The steps that change the formation target: each ends the measurement window of the steps before it."""


def build_fleet(mission: Mission, vehicles: Sequence[Vehicle], log: FlightLog | None = None) -> Fleet:
    dt = 1.0 / mission.rate_hz
    n = len(vehicles)
    controller = make_controller(mission.controller_kind, mission.controller_params, dt, n)
    u_max = np.asarray(mission.controller_params.u_max, dtype=float)
    # Both parts of planned avoidance are built whatever the mission says, so a shell can switch it in flight.
    loop = mission.controller_params if isinstance(mission.controller_params, AdrcParams) else AdrcParams()
    collision = mission.collision_distance_m
    safety_layer = SafetyLayer(BarrierParams(stop_distance_m=collision + Fleet.STOP_MARGIN_M), loop, dt, n)
    planner = PlannerParams(
        speed_mps=0.9 * float(u_max[0]),
        climb_speed_mps=min(1.0, 0.8 * float(u_max[2])),
        clearance_m=collision + 0.5,
        layer_spacing_m=max(2.0, 2.0 * collision),
    )
    law = FormationLaw(controller, mission.repulsion, u_max, safety_layer)
    settings = FleetSettings(
        rate_hz=mission.rate_hz,
        collision_distance_m=mission.collision_distance_m,
        near_miss_m=mission.near_miss_m,
        settle_tolerance_m=mission.settle_tolerance_m,
        settle_dwell_s=mission.settle_dwell_s,
        yaw_deg=mission.yaw_deg,
    )
    return Fleet(vehicles, law, settings, log, safety=mission.safety, planner=planner,
                 avoidance=mission.avoidance)


@dataclass
class MissionRun:
    """The state of one flight of a mission; ``summary()`` is the JSON the CLI writes."""

    mission: Mission
    fleet: Fleet
    backend: str
    on_event: Callable[[str], None] | None = None
    steps: list[StepMetrics] = field(default_factory=list)
    current: str = "connecting"
    outcome: str = "not started"
    error: str | None = None
    t0: float = 0.0
    t_end: float = 0.0
    final_telemetry: list[Telemetry] | None = None
    faults_injected: list[dict[str, object]] = field(default_factory=list)
    expected_collisions: int = 0
    """Collisions while the shell flew (``run``) a mission that expects them: they do not fail the session."""
    exit_code: int | None = None
    """Set by :func:`exit_code` when the flight (or session) has ended."""
    _open: list[StepMetrics] = field(default_factory=list)
    _step_metrics: list[tuple[Step, StepMetrics]] = field(default_factory=list)
    """Each step begun, with its metrics (kept by the step object itself: two holds alike are two steps)."""

    def __post_init__(self) -> None:
        self.fleet.observers.append(self._observe)

    def _observe(self, t: float, positions: np.ndarray, desired: np.ndarray) -> None:
        for metrics in self._open:
            metrics.update(t - self.t0, positions, desired)

    def event(self, kind: str, text: str) -> None:
        """Log and show an event. Never raises: a broken terminal or a full disk must not stop a landing."""
        try:
            self.fleet.log.event(now(), kind, text)
            if self.on_event is not None:
                self.on_event(f"[{now() - self.t0:7.2f} s] {text}")
        except Exception as exc:  # noqa: BLE001 - reporting is best effort; flying safely is not
            logger.warning("could not report %s event: %r", kind, exc)

    @property
    def unexpected_collisions(self) -> int:
        """Collisions the mission did not ask for (none when it sets ``expect_collisions``)."""
        if self.mission.expect_collisions:
            return 0
        return max(0, len(self.fleet.separation.events) - self.expected_collisions)

    def close_steps(self) -> None:
        """No step is measured any more (securing the swarm changes the target, not the step's)."""
        self._open.clear()

    def begin_step(self, index: int, step: Step) -> None:
        """Open the metrics of a step (and close those of the steps before it whose target it changes)."""
        if isinstance(step, TARGET_CHANGING):
            self._open.clear()
        shape = step.shape if isinstance(step, FormationStep) else self._formation_name()
        metrics = StepMetrics(
            name=f"{index + 1}:{step.describe()}",
            kind=step.kind,
            formation=shape,
            t_start_s=now() - self.t0,
            tolerance_m=self.mission.settle_tolerance_m,
            dwell_s=self.mission.settle_dwell_s,
            measure=not isinstance(step, (TakeoffStep, LandStep)),
        )
        self.steps.append(metrics)
        self._open.append(metrics)
        self._step_metrics.append((step, metrics))
        self.fleet.step_index = index + 1
        self.current = f"step {index + 1}/{len(self.mission.steps)} {step.describe()}"
        self.event("step", self.current)

    def _metrics_of(self, step: Step) -> StepMetrics | None:
        """The metrics ``begin_step`` opened for this very step (the shell may have begun others since)."""
        return next((m for s, m in reversed(self._step_metrics) if s is step), None)

    def _formation_name(self) -> str | None:
        target = self.fleet.target
        return None if target is None or target.shape == "hold" else target.shape

    async def start(self) -> None:
        """Mark the start of the flight and connect every vehicle (all or nothing)."""
        self.t0 = now()
        self.fleet.mark_start(self.t0)
        await self.fleet.connect(self.mission.connect_timeout_s)

    async def run(self) -> None:
        await self.start()
        if not self.mission.faults:
            await self._fly_steps()
        else:
            await self._fly_with_faults()
        self._open.clear()

    async def _fly_steps(self) -> None:
        for index, step in enumerate(self.mission.steps):
            self.begin_step(index, step)
            await self.execute(step)

    async def _fly_with_faults(self) -> None:
        """The steps and the fault timeline side by side. A fault that cannot be injected ends the flight at
        that moment (an incident, then the abort), not at the end of the mission under its own outcome."""
        faults = asyncio.create_task(self._inject_faults(), name="faults")
        steps = asyncio.create_task(self._fly_steps(), name="steps")
        try:
            await asyncio.wait([faults, steps], return_when=asyncio.FIRST_COMPLETED)
            failure = task_error(faults)
            if failure is not None and not steps.done():
                self.fleet.safety.record(now() - self.t0, "fault_injection", [], "mission aborted")
                self.event("fault", f"fault injection failed: {describe_error(failure)}")
                await cancel_and_wait([steps])
                raise SwarmError(f"fault injection failed: {describe_error(failure)}") from failure
            await asyncio.wait([steps])
            steps.result()  # the mission's own error, if it had one
        finally:
            await cancel_and_wait([faults, steps])

    async def _inject_faults(self) -> None:
        """Replay the mission's ``faults:`` on the simulated vehicles at their times (from mission start)."""
        timeline = FaultTimeline(self.mission.faults)
        await timeline.replay(self.t0, self.fleet.vehicles, self.event, self.faults_injected)

    async def execute(self, step: Step) -> None:
        """Carry out one step (a mission's, or a command typed in the shell) on the fleet."""
        mission, fleet = self.mission, self.fleet
        match step:
            case TakeoffStep():
                await self._take_off(step)
            case FormationStep():
                self._apply_formation(step)
            case HoldStep():
                await self._hold(step)
            case MoveStep():
                await self._move(step)
            case AltitudeStep():
                fleet.set_target(self._require_target().at_altitude(step.altitude_m))
            case LandStep():
                await descend_in_formation(fleet, mission, self.event)
                await fleet.land(mission.land_timeout_s)
            case _:  # pragma: no cover - the mission loader admits only the kinds above
                raise SwarmError(f"unknown step kind {step.kind!r}")

    async def _take_off(self, step: TakeoffStep) -> None:
        """Take off together, then hold every vehicle where the takeoff left it under formation control."""
        mission, fleet = self.mission, self.fleet
        await fleet.takeoff(step.altitude_m, mission.takeoff_timeout_s)
        positions, _ = fleet._snapshot()
        n = len(fleet.vehicles)
        leader = np.array([mission.leader[0], mission.leader[1], -step.altitude_m])
        # A vehicle without a position (its estimate lost in the climb) is taken out of the formation by the
        # safety policy at the first tick; until then its station is the leader's, a finite placeholder.
        target = FormationTarget(
            leader=leader, offsets=np.zeros((n, 3)), assignment=np.arange(n), altitude_m=step.altitude_m,
            fixed_positions=np.where(np.isfinite(positions), positions, leader),
        )
        await fleet.start_formation_control(target)

    async def _hold(self, step: HoldStep) -> None:
        fleet = self.fleet
        if step.until_settled:
            timeout = step.timeout_s if step.timeout_s is not None else 60.0
            if await fleet.wait_settled(timeout):
                self.event("settled", f"settled ({self.mission.settle_tolerance_m:g} m)")
            else:
                self.event("unsettled", f"not settled within {timeout:g} s; going on")
                # This step is over unsettled; its formation step goes on being measured through what follows.
                this = self._metrics_of(step)
                if this is not None and this in self._open:
                    self._open.remove(this)
        else:
            assert step.duration_s is not None  # a hold has a duration or waits until settled
            await fleet.sleep(step.duration_s)

    async def _move(self, step: MoveStep) -> None:
        """The virtual leader travels the waypoints at the step's speed; returns on arrival."""
        fleet = self.fleet
        target = self._require_target().moving_along(step.waypoints, step.speed_mps)
        fleet.set_target(target)
        length = _path_length(target.leader[:2], target.path)
        timeout = length / step.speed_mps * 1.5 + 10.0
        if not await fleet.wait_leader_arrived(timeout):
            raise SwarmError(f"the virtual leader did not arrive within {timeout:.0f} s")

    def _require_target(self) -> FormationTarget:
        if self.fleet.target is None:
            raise SwarmError("no formation target: the mission has not taken off")
        return self.fleet.target

    def _apply_formation(self, step: FormationStep) -> None:
        fleet = self.fleet
        target = self._require_target()
        n = len(fleet.vehicles)
        if step.offsets is not None:
            offsets = np.array([[o[0], o[1], 0.0] for o in step.offsets], dtype=float)
        else:
            offsets = formations.formation_offsets(step.shape, n, step.spacing_m)
        new = FormationTarget(
            leader=target.leader.copy(),
            offsets=offsets,
            assignment=np.arange(n),
            heading_deg=step.heading_deg,
            altitude_m=target.altitude_m,
            shape=step.shape,
            spacing_m=step.spacing_m,
            path=list(target.path),
            speed_mps=target.speed_mps,
            leader_speed_mps=target.leader_speed_mps,
        )
        if step.assignment == "optimal":
            positions, _ = fleet._snapshot()
            slots = formations.desired_positions(new.leader, offsets, new.heading_deg, new.altitude_m)
            here = np.where(np.isfinite(positions), positions, slots)
            new = dataclasses.replace(new, assignment=assign_slots(here, slots, "optimal"))
        fleet.set_target(new)
        if not fleet.safety.active.all():
            fleet.reassign()  # a vehicle was lost earlier: the new formation has one slot fewer
        plan = fleet.plan_transition()
        if plan is not None:
            self.event("plan", _plan_text(plan))

    def summary(self) -> dict[str, object]:
        fleet = self.fleet
        tel = self.final_telemetry or [v.telemetry for v in fleet.vehicles]
        min_sep = fleet.min_separation_m
        # a vehicle never heard (a connect that failed) has no landed state to judge: it is named instead
        heard = [t for t in tel if math.isfinite(t.timestamp_s)]
        never_heard = [v.name for v, t in zip(fleet.vehicles, tel) if not math.isfinite(t.timestamp_s)]
        return {
            "mission": self.mission.name,
            "source": self.mission.source,
            "backend": self.backend,
            "vehicles": len(fleet.vehicles),
            "controller": self.mission.controller_kind,
            "repulsion": bool(self.mission.repulsion.enabled),
            "wind": {"mean": list(self.mission.wind.mean), "gust_std": self.mission.wind.gust_std},
            "outcome": self.outcome,
            "error": self.error,
            "duration_s": round(self.t_end - self.t0, 3),
            "loop": fleet.stats.as_dict(),
            "min_separation_m": None if math.isinf(min_sep) else round(min_sep, 4),
            "collision_distance_m": self.mission.collision_distance_m,
            "collisions": len(fleet.separation.events),
            "collision_events": fleet.separation.events,
            "expect_collisions": self.mission.expect_collisions,
            "unexpected_collisions": self.unexpected_collisions,
            "near_miss_m": fleet.separation.near_miss_m,
            "near_misses": len(fleet.separation.near_miss_events),
            "near_miss_events": fleet.separation.near_miss_events,
            "exit_code": self.exit_code,
            "nonfinite_commands_blocked": fleet.nonfinite_blocked,
            "geofence_clamps": fleet.geofence_clamps,
            "autopilot_warnings": fleet.autopilot_warnings,
            "incidents": [i.as_dict() for i in fleet.safety.incidents],
            "faults_injected": self.faults_injected,
            "commands": fleet.command_records,
            "steps": [m.as_dict() for m in self.steps],
            "all_landed": all(t.landed and not t.armed for t in heard) if heard else None,
            "never_heard": never_heard,
            "final": {
                v.name: {"mode": t.flight_mode.value, "armed": t.armed, "landed": t.landed}
                for v, t in zip(fleet.vehicles, tel)
            },
            "log_error": fleet.log.error,
            # the per-vehicle command records are under "commands": at N = 100 they would push everything else out
            "events": [e for e in fleet.log.events if e["kind"] != "command"][-200:],
        }


def _plan_text(plan: TransitionPlan) -> str:
    text = f"planned transition: {plan.duration_s:.1f} s"
    if not math.isinf(plan.closest_m):
        text += f", closest {plan.closest_m:.2f} m"
    if plan.layers:
        text += f"; {int((plan.layer > 0).sum())} vehicles cross higher, on {plan.layers} layer(s)"
    return text


def _path_length(start: np.ndarray, path: Sequence[np.ndarray]) -> float:
    points = [start[:2], *[p[:2] for p in path]]
    return float(sum(np.hypot(*(b - a)) for a, b in itertools.pairwise(points)))


def safe_action(exc: BaseException, policy: SafetyPolicy) -> str:
    """What every vehicle is told to do after ``exc`` ended the mission: the policy's choice, else land."""
    if isinstance(exc, SafetyAbort):
        return exc.action
    if isinstance(exc, CommandRefused):
        return policy.on_command_refused
    return "land"


@contextlib.contextmanager
def cancel_on_signals(
    task: asyncio.Task[Any], enabled: bool = True, on_repeat: Callable[[str], None] | None = None
) -> Iterator[list[str]]:
    """While inside, SIGINT and SIGTERM cancel ``task``; the list yielded names the first signal that did. A
    signal after that (or after ``task`` ended: the swarm is being secured) is passed to ``on_repeat``."""
    loop = asyncio.get_running_loop()
    interrupted: list[str] = []

    def interrupt(name: str) -> None:
        if not interrupted and not task.done():
            interrupted.append(name)
            task.cancel()
        elif on_repeat is not None:
            on_repeat(name)

    installed = []
    if enabled:
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.add_signal_handler(sig, interrupt, sig.name)
                installed.append(sig)
    try:
        yield interrupted
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)


EXIT_CODES = {"completed": 0, "aborted": 1, "bad input": 2, "collided": 3, "SIGINT": 130, "SIGTERM": 143}


def exit_code(run: MissionRun, code: int) -> int:
    """The one place that decides the exit code of a flight or a shell session, from ``code`` (how it ended:
    0 completed, 1 aborted, 2 bad input, 130/143 interrupted): a flight that ended 0 or 1 with a collision its
    mission did not expect exits 3 instead. Recorded on the run (the summary's ``exit_code``)."""
    if code in (EXIT_CODES["completed"], EXIT_CODES["aborted"]) and run.unexpected_collisions:
        code = EXIT_CODES["collided"]
    run.exit_code = code
    return code


async def secure_through(run: MissionRun, action: str) -> list[VehicleResult]:
    """``run.fleet.secure(action)`` seen through to the end, however often the caller is cancelled meanwhile (a
    second Ctrl-C): stopped half-way, it would leave the vehicles not yet commanded in offboard with their stream
    ending. A cancellation that came meanwhile is raised once the swarm is secured."""
    securing = asyncio.create_task(run.fleet.secure(action, run.mission.land_timeout_s), name="secure")
    cancelled = False
    while not securing.done():
        try:
            await asyncio.shield(securing)
        except asyncio.CancelledError:
            if securing.cancelled():  # everything is being torn down (asyncio.run's second Ctrl-C): say so
                run.event("error", f"securing ({action}) cancelled before it ended: a vehicle not yet commanded "
                                   "is left to PX4's offboard-loss failsafe")
                raise
            if not cancelled:
                run.event("interrupt", f"cancelled while securing: the {action} is seen through first")
            cancelled = True
    results = securing.result()
    if cancelled:
        raise asyncio.CancelledError
    return results


async def fly_mission(run: MissionRun, handle_signals: bool = True, interrupt_action: str = "land") -> int:
    """Fly ``run`` to the end and return the exit code (0 completed, 1 aborted, 2 bad input, 3 vehicles collided
    and the mission did not expect it, 130/143 interrupted; see :func:`exit_code`).

    Whatever ends the flight (an error, SIGINT, SIGTERM), every vehicle is landed (or held, by
    ``interrupt_action``) before this returns, and the log is flushed. Cancelling the caller still secures the
    swarm first.
    """
    task = asyncio.create_task(run.run(), name="mission")
    code = 1

    def repeated(name: str) -> None:
        run.event("interrupt", f"{name}: the swarm is being secured already, which is seen through to the end")

    try:
        with cancel_on_signals(task, handle_signals, repeated) as interrupted:
            try:
                await task
                run.outcome = "completed"
                code = 0
                if run.fleet.airborne:
                    # A mission may end holding: the vehicles are told to hold, not left to offboard loss.
                    results = await secure_through(run, "hold")
                    run.event("end", f"mission complete: {secure_text('hold', results, run.fleet.names)}")
            except asyncio.CancelledError:
                if not interrupted:
                    interrupted.append("cancelled")
                run.outcome = "interrupted"
                run.error = f"interrupted by {interrupted[0]}"
                run.close_steps()
                run.event("interrupt", f"{run.error}: {'landing' if interrupt_action == 'land' else 'holding'} every vehicle")
                results = await secure_through(run, interrupt_action)  # first; then tell
                run.event("abort", f"{run.error}: {secure_text(interrupt_action, results, run.fleet.names)}")
                code = EXIT_CODES.get(interrupted[0], 130)
                if interrupted[0] == "cancelled":
                    raise
            except Exception as exc:  # noqa: BLE001 - any failure in flight must end with the swarm secured
                run.outcome = "aborted"
                run.error = describe_error(exc)
                action = safe_action(exc, run.fleet.safety.policy)
                bad_input = isinstance(exc, ConfigError) and not run.fleet.airborne  # found at connect: nothing flew
                run.close_steps()
                results = await secure_through(run, action)  # first; then tell
                run.event("abort", f"aborted: {run.error}; {secure_text(action, results, run.fleet.names)}")
                code = 2 if bad_input else 1
    finally:
        run.t_end = now()
        await run.fleet.stop_loop()
        run.final_telemetry = [v.telemetry for v in run.fleet.vehicles]  # before disconnect forgets it
        await run.fleet.each(lambda v: v.disconnect(), bounded=False)
        run.fleet.log.flush()
    return exit_code(run, code)
