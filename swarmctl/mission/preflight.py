"""The pre-flight conflict check: fly the mission's plan on the PX4-like model first, and find where it comes close.

:func:`predict` flies a mission on the in-process mock swarm in simulated time as fast as the CPU allows, through
the same fleet, mission replay, controller, avoidance and safety policy as a real flight (``build_fleet`` and
:class:`~swarmctl.mission.replay.MissionRun`), so whatever the fleet does in flight is what is predicted. It is
a prediction of the plan, not of luck: the mission's spawn, controller, repulsion, avoidance and mean wind, but no
gusts, no measurement noise, no estimator drift and no injected faults, and PX4's default parameters. Nothing is
printed; a log is written only when asked for (``log_dir``, for the preview figures).

The separations are the fleet's own (:class:`~swarmctl.report.SeparationTracker`, fed on every tick, landing
included), also kept per mission step. A step's closest approach is over the time from its start to the start
of the next step that changes the target (formation, move, altitude, land), the window in which the per-step
metrics (:class:`~swarmctl.report.StepMetrics`) measure it: a formation step returns at once and its transition
is flown during the holds after it, so the transition counts for the formation step (and a hold's window lies
within it).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarmctl.fleet import Fleet
from swarmctl.mission.model import FormationStep, HoldStep, Mission, Step
from swarmctl.mission.replay import TARGET_CHANGING, MissionRun, build_fleet, fly_mission
from swarmctl.report import SeparationTracker

__all__ = ["Approach", "Prediction", "StepPrediction", "planned_mission", "predict", "step_label"]

@dataclass(frozen=True)
class Approach:
    """The closest two vehicles came: the distance (inf if no two were ever seen), the pair and the time."""

    distance_m: float = math.inf
    pair: tuple[str, str] | None = None
    t_s: float | None = None
    """Seconds from the mission's start."""

    @property
    def known(self) -> bool:
        return self.pair is not None and math.isfinite(self.distance_m)

    def text(self) -> str:
        """``2.12 m (uav1, uav3) at 14.2 s``, or ``n/a`` when no two vehicles were seen in flight."""
        if not self.known:
            return "n/a"
        assert self.pair is not None and self.t_s is not None
        return f"{self.distance_m:.2f} m ({self.pair[0]}, {self.pair[1]}) at {self.t_s:.1f} s"


@dataclass(frozen=True)
class StepPrediction:
    """One mission step as predicted: its window (from its start to the next target-changing step's start) and
    the closest approach in it. ``flown`` is False for steps the prediction never reached (it aborted)."""

    number: int
    """1-based, as the step lines of a flight count them."""
    step: Step
    flown: bool
    t_start_s: float | None
    t_end_s: float | None
    closest: Approach

    @property
    def label(self) -> str:
        return f"step {self.number} ({step_label(self.step)})"


@dataclass(frozen=True)
class Prediction:
    """What :func:`predict` found. ``conflicts``: some pair came closer than the collision distance."""

    source: str
    collision_distance_m: float
    expect_collisions: bool
    steps: tuple[StepPrediction, ...]
    closest: Approach
    outcome: str
    """``completed``, or ``aborted`` (the plan could not be flown to its end even on the model; see ``error``)."""
    error: str | None
    duration_s: float
    """Simulated seconds of flight predicted."""
    wall_s: float
    """How long the prediction took."""
    log_dir: Path | None = None

    @property
    def conflicts(self) -> bool:
        return self.closest.known and self.closest.distance_m < self.collision_distance_m

    @property
    def refused(self) -> bool:
        """A conflict the mission does not declare (``expect_collisions: true``): the flight is refused."""
        return self.conflicts and not self.expect_collisions

    @property
    def first_conflict(self) -> StepPrediction | None:
        """The first step whose window has a pair closer than the collision distance."""
        for step in self.steps:
            if step.closest.known and step.closest.distance_m < self.collision_distance_m:
                return step
        return None

    @property
    def closest_step(self) -> StepPrediction | None:
        """The first step whose window holds the overall closest approach."""
        for step in self.steps:
            here = step.closest
            if here.known and (here.t_s, here.pair) == (self.closest.t_s, self.closest.pair):
                return step
        return None

    def _conflict_text(self) -> tuple[str, str]:
        step = self.first_conflict
        where = step.label if step is not None else "in flight"
        approach = step.closest if step is not None else self.closest
        assert approach.pair is not None and approach.t_s is not None
        a, b = approach.pair
        return where, f"{a} and {b} predicted {approach.distance_m:.2f} m apart at {approach.t_s:.1f} s"

    def refusal(self) -> str:
        """The one line that refuses the mission: file, step, pair, distance, and what is allowed."""
        where, what = self._conflict_text()
        more = sum(
            1 for s in self.steps
            if s.closest.known and s.closest.distance_m < self.collision_distance_m
            and not isinstance(s.step, HoldStep)
        ) - 1
        also = f" (and {more} more step{'s' if more > 1 else ''})" if more > 0 else ""
        return (
            f"{self.source}: {where}: {what}, closer than collision_distance_m "
            f"{self.collision_distance_m:g}{also}; "
            "allowed: a plan that keeps them apart, or expect_collisions: true if the mission is meant to collide"
        )

    def step_lines(self) -> list[str]:
        """One line per step: ``  step 3 formation wedge: closest 2.12 m (uav1, uav3) at 14.2 s``."""
        lines = []
        for s in self.steps:
            if not s.flown:
                text = "not predicted (the prediction ended before it)"
            else:
                text = f"closest {s.closest.text()}"
                if s.closest.known and s.closest.distance_m < self.collision_distance_m:
                    text += f", closer than {self.collision_distance_m:g} m"
            lines.append(f"  step {s.number} {step_label(s.step)}: {text}")
        return lines

    def verdict(self) -> str:
        """The result in one line (without the file name)."""
        took = f"{self.duration_s:.0f} s of flight predicted in {self.wall_s:.1f} s"
        if self.conflicts:
            where, what = self._conflict_text()
            tail = "expected (expect_collisions: true)" if self.expect_collisions else "refused"
            return f"conflict: {where}: {what}, closer than {self.collision_distance_m:g} m; {tail} ({took})"
        step = self.closest_step
        at = f" in {step.label}" if step is not None else ""
        return (
            f"no conflict: closest approach {self.closest.text()}{at}, collision distance "
            f"{self.collision_distance_m:g} m ({took})"
        )

    def incomplete(self) -> str | None:
        """A warning line when the prediction could not fly the whole plan, else None."""
        if self.outcome == "completed":
            return None
        reached = [s for s in self.steps if s.flown]
        at = f" in {reached[-1].label}" if reached else ""
        return (
            f"{self.source}: warning: the prediction did not complete{at} ({self.error or self.outcome}); "
            "the closest approach is over the part predicted"
        )


def step_label(step: Step) -> str:
    """A step in a few words: ``formation wedge``, ``hold 3 s``, ``move leader to (10, 0) at 1 m/s``."""
    if isinstance(step, FormationStep):
        return f"formation {step.shape}"
    return step.describe()


def planned_mission(mission: Mission) -> Mission:
    """The mission as planned: its own settings and mean wind, without gusts, noise, estimator drift or faults."""
    return dataclasses.replace(
        mission,
        wind=dataclasses.replace(mission.wind, gust_std=0.0),
        position_noise_std_m=0.0,
        estimator_drift_mps=0.0,
        faults=(),
    )


class _StepSeparation(SeparationTracker):
    """The fleet's separation tracker that also keeps, per mission step (the fleet's ``step_index``), the closest
    pair and when, and the time of the overall closest approach."""

    def __init__(self, fleet: Fleet) -> None:
        super().__init__(fleet.settings.collision_distance_m, fleet.names)
        self._fleet = fleet
        self.by_step: dict[int, tuple[SeparationTracker, list[float]]] = {}
        self.min_t_s: float | None = None

    def update(self, t: float, positions: np.ndarray) -> list[tuple[int, int]]:
        tracker, when = self.by_step.setdefault(
            self._fleet.step_index, (SeparationTracker(self.collision_distance_m, self.names), [math.nan])
        )
        before = tracker.min_separation_m
        tracker.update(t, positions)
        if tracker.min_separation_m < before:
            when[0] = t
        before = self.min_separation_m
        new = super().update(t, positions)
        if self.min_separation_m < before:
            self.min_t_s = t
        return new

    def approach(self, numbers: range) -> Approach:
        """The closest approach over the ticks of the steps ``numbers`` (1-based)."""
        best = Approach()
        for k in numbers:
            if k not in self.by_step:
                continue
            tracker, when = self.by_step[k]
            if tracker.min_pair is not None and tracker.min_separation_m < best.distance_m:
                i, j = tracker.min_pair
                best = Approach(tracker.min_separation_m, (self.names[i], self.names[j]), when[0])
        return best


def predict(mission: Mission, log_dir: str | Path | None = None) -> Prediction:
    """Predict ``mission``'s flight on the PX4-like model (see the module docstring); ``log_dir``: also write the
    predicted flight's log there (``ticks.csv``, ``events.csv``). Runs its own simulated-time event loop: call it
    from synchronous code, before the flight's own loop starts."""
    from swarmctl import clock

    started = time.perf_counter()
    prediction = clock.run(_predict(planned_mission(mission), log_dir), math.inf)
    return dataclasses.replace(
        prediction, source=mission.source, expect_collisions=mission.expect_collisions,
        wall_s=time.perf_counter() - started,
    )


async def _predict(mission: Mission, log_dir: str | Path | None) -> Prediction:
    from swarmctl.report.log import FlightLog
    from swarmctl.vehicles.mock import MockSettings, MockSwarm, spawn_positions

    # The model is built here, not taken from the backend the user flies: PX4's defaults, the mission's spawn and
    # mean wind, nothing random (the seed is passed on, but nothing draws from it).
    spawn = spawn_positions(mission.vehicles, mission.spawn_layout, mission.spawn_spacing_m)
    settings = MockSettings(wind=mission.wind)
    async with MockSwarm(mission.vehicles, spawn=spawn, settings=settings, seed=mission.seed) as swarm:
        log = FlightLog(log_dir, [v.name for v in swarm.vehicles])
        try:
            fleet = build_fleet(mission, swarm.vehicles, log)
            separation = _StepSeparation(fleet)
            fleet.separation = separation
            run = MissionRun(mission, fleet, "prediction")
            await fly_mission(run, handle_signals=False)
        finally:
            log.close()
    return Prediction(
        source=mission.source,
        collision_distance_m=mission.collision_distance_m,
        expect_collisions=mission.expect_collisions,
        steps=_steps(mission, run, separation),
        closest=_overall(separation),
        outcome=run.outcome,
        error=run.error,
        duration_s=run.t_end - run.t0,
        wall_s=0.0,
        log_dir=None if log_dir is None else Path(log_dir),
    )


def _overall(separation: _StepSeparation) -> Approach:
    if separation.min_pair is None:
        return Approach()
    i, j = separation.min_pair
    return Approach(separation.min_separation_m, (separation.names[i], separation.names[j]), separation.min_t_s)


def _steps(mission: Mission, run: MissionRun, separation: _StepSeparation) -> tuple[StepPrediction, ...]:
    starts = [m.t_start_s for m in run.steps]
    t_end = run.t_end - run.t0
    out = []
    for index, step in enumerate(mission.steps):
        number = index + 1
        if index >= len(starts):
            out.append(StepPrediction(number, step, False, None, None, Approach()))
            continue
        # The window runs until the next step that changes the target (or the end of the flight).
        last = next(
            (k for k, later in enumerate(mission.steps) if k > index and isinstance(later, TARGET_CHANGING)),
            len(mission.steps),
        )
        end = starts[last] if last < len(starts) else t_end
        closest = separation.approach(range(number, last + 1))
        out.append(StepPrediction(number, step, True, starts[index], end, closest))
    return tuple(out)
