"""The swarm as the shell commands it: the mission run and its fleet, the shell's own idea of the flight (on the
ground, taking off, flying, landing, held) and of the formation, the checks a command makes against them before
anything is sent, and the carrying out of one step through the mission replay (one code path with missions)."""

from __future__ import annotations

import asyncio
import dataclasses
from collections.abc import Callable, Sequence

from swarmctl.clock import now
from swarmctl.control.formation import formation_offsets
from swarmctl.errors import ConfigError
from swarmctl.mission import (
    PLANNED_SPACING_MARGIN_M,
    AltitudeStep,
    FormationStep,
    LandStep,
    Step,
    TakeoffStep,
    default_timeouts,
    planned_spacing_error,
)
from swarmctl.mission.replay import MissionRun
from swarmctl.shell.commands import CommandError
from swarmctl.vehicles.base import LandedState, Vehicle

__all__ = ["Flight"]


class Flight:
    """The flight a shell session commands. ``write`` prints one message; ``background`` True: a terminal."""

    def __init__(self, run: MissionRun, write: Callable[[str], None], *, background: bool) -> None:
        self.run = run
        self.fleet = run.fleet
        self.write = write
        self.background = background
        self.state = "ground"
        """ground, taking off, flying, landing, holding (being secured in Hold after a fault), or held (the safety
        policy stopped the loop; vehicles hold)."""
        self.formation: FormationStep | None = None
        self.failed: str | None = None
        """The last flight error (the swarm was landed because of it)."""
        self.secured = asyncio.Event()
        """Set while the swarm is not being secured (a fault, abort): a script reads its next line only then."""
        self.secured.set()

    def log_command(self, text: str) -> None:
        self.fleet.log.event(now(), "command", text)

    # -- checks -----------------------------------------------------------------------------------------

    def require_flying(self, name: str) -> None:
        if self.state == "ground":
            raise CommandError(f"{name}: not flying: takeoff first")
        if self.state == "taking off":
            raise CommandError(f"{name}: busy: the takeoff is still in progress (abort lands now)")
        if self.state == "landing":
            raise CommandError(f"{name}: busy: the swarm is landing")
        self.require_not_holding(name)
        if self.state == "held" and name != "land":
            raise CommandError(f"{name}: the swarm was stopped and holds (formation loop off): land, abort or quit")

    def require_not_holding(self, name: str) -> None:
        """Refuse ``name`` while the swarm is being secured in hold: it would fight that securing over the
        vehicles still in offboard (a new station, or a second securing)."""
        if self.state == "holding":
            raise CommandError(f"{name}: busy: every vehicle is being told to hold (one that will not is landed); "
                               "land or abort once it holds")

    def require_formation(self, name: str) -> FormationStep:
        self.require_flying(name)
        if self.formation is None:
            raise CommandError(f"{name}: no formation yet: give one first (formation SHAPE)")
        return self.formation

    def airborne(self) -> list[Vehicle]:
        """Vehicles that telemetry shows in the air (unknown is not in the air: no sample yet, or a dead link)."""
        flying = (LandedState.TAKING_OFF, LandedState.IN_AIR, LandedState.LANDING)
        return [v for v in self.fleet.vehicles if v.telemetry.in_air or v.telemetry.landed_state in flying]

    def all_landed(self) -> bool:
        return not self.airborne()

    def airborne_text(self) -> str:
        up = self.airborne()
        modes = sorted({v.telemetry.flight_mode.value for v in up})
        return f"{len(up)} of {len(self.fleet.vehicles)} vehicles still airborne (PX4 flies them, {', '.join(modes)})"

    @property
    def shown_state(self) -> str:
        """The state for the operator: the shell's own, except that "ground" is only said when every vehicle has
        landed (after a failed flight PX4 may still be bringing them down)."""
        if self.state == "ground" and not self.all_landed():
            return f"ground expected, but {self.airborne_text()}"
        return self.state

    def check_planned(self, name: str, step: FormationStep | None, doing: str, allowed: str) -> None:
        """Refuse ``doing`` when it would hold ``step`` under ``avoidance planned`` closer than it can."""
        if step is None or len(self.fleet.vehicles) < 2:
            return
        collision = self.run.mission.collision_distance_m
        why = planned_spacing_error(step.spacing_m, collision)
        if why is not None:
            raise CommandError(
                f"{name}: cannot {doing}: {why}; allowed: {allowed} "
                f"(at least {collision + PLANNED_SPACING_MARGIN_M:g} m), or avoidance paper"
            )

    def check_planned_steps(
        self, name: str, steps: Sequence[Step], doing: Callable[[int], str], allowed: str
    ) -> None:
        """:meth:`check_planned` for every formation step of ``steps``; ``doing`` is said of a step's line."""
        for step in steps:
            if isinstance(step, FormationStep):
                self.check_planned(name, step, doing(step.line), allowed)

    def check_spacing(self, name: str, shape: str, spacing: float) -> None:
        limit = self.run.mission.collision_distance_m
        if spacing <= limit:
            raise CommandError(
                f"{name}: spacing {spacing:g} m puts neighbouring slots within the collision distance "
                f"({limit:g} m); allowed: > {limit:g} m"
            )
        tight = planned_spacing_error(spacing, limit)
        if tight is not None and self.fleet.avoidance == "planned" and len(self.fleet.vehicles) >= 2:
            raise CommandError(
                f"{name}: spacing {spacing:g} m: {tight}; allowed: >= {limit + PLANNED_SPACING_MARGIN_M:g} m "
                "under avoidance planned, or avoidance paper first"
            )
        try:
            formation_offsets(shape, len(self.fleet.vehicles), spacing)
        except ConfigError as exc:
            raise CommandError(f"{name}: {exc}") from None

    # -- steps ------------------------------------------------------------------------------------------

    async def carry_out(self, step: Step, index: int | None) -> None:
        """Begin the step's metrics and execute it through the mission replay (one code path with missions).

        ``index`` None: a command's step, appended to the run's steps; else the index of a step of the run's own
        mission."""
        run = self.run
        if index is None:
            run.mission = dataclasses.replace(run.mission, steps=(*run.mission.steps, step))
            index = len(run.mission.steps) - 1
        run.begin_step(index, step)
        if isinstance(step, (TakeoffStep, AltitudeStep)):
            # Typed altitudes go up to the ceiling: the timeouts must let PX4 climb there and land from there.
            takeoff_s, land_s = default_timeouts(step.altitude_m)
            m = run.mission
            if takeoff_s > m.takeoff_timeout_s or land_s > m.land_timeout_s:
                run.mission = dataclasses.replace(
                    m, takeoff_timeout_s=max(takeoff_s, m.takeoff_timeout_s), land_timeout_s=max(land_s, m.land_timeout_s)
                )
        await run.execute(step)
        if isinstance(step, TakeoffStep):
            self.state = "flying"
            self.formation = None
            self.write(f"airborne: every vehicle holds at {step.altitude_m:g} m in offboard; give a formation")
        elif isinstance(step, LandStep):
            self.state = "ground"
            self.formation = None
            self.write("landed")
        elif isinstance(step, FormationStep):
            self.formation = step
