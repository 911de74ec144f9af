"""What a fleet shows while it flies: :class:`FleetStatus`, read by the shell's status, the view and the summary."""

from __future__ import annotations

import math

import numpy as np

from swarmctl.control.planner import PlannerParams
from swarmctl.fleet.avoidance import Avoidance
from swarmctl.fleet.commands import FleetCommands
from swarmctl.fleet.loop import FormationLoop
from swarmctl.fleet.recovery import Recovery
from swarmctl.fleet.state import FleetState
from swarmctl.fleet.target import FormationTarget
from swarmctl.report import SeparationTracker
from swarmctl.vehicles.base import SwarmBatch

__all__ = ["FleetStatus"]


class FleetStatus:
    """The readings of a fleet's parts, as one fleet's (the target, the formation error, the commands sent ...)."""

    state: FleetState
    commands: FleetCommands
    loop: FormationLoop
    recovery: Recovery
    avoider: Avoidance
    _airborne: bool

    @property
    def target(self) -> FormationTarget | None:
        """The target flown now (replaced, never changed: see :meth:`~swarmctl.fleet.Fleet.set_target`)."""
        return self.state.target

    @property
    def t0(self) -> float:
        return self.state.t0

    @property
    def step_index(self) -> int:
        return self.state.step_index

    @step_index.setter
    def step_index(self, index: int) -> None:
        self.state.step_index = index

    @property
    def separation(self) -> SeparationTracker:
        """The separations seen in flight (a caller may put its own tracker in, as the pre-flight check does)."""
        return self.state.separation

    @separation.setter
    def separation(self, tracker: SeparationTracker) -> None:
        self.state.separation = tracker

    @property
    def monitoring(self) -> bool:
        """True once every vehicle has been told to land or hold: the loop logs, but commands nothing."""
        return self.state.monitoring

    @property
    def avoidance(self) -> str:
        """``planned`` or ``paper`` (see :meth:`~swarmctl.fleet.Fleet.set_avoidance`)."""
        return self.avoider.mode

    @property
    def planner(self) -> PlannerParams | None:
        """How formation changes are planned (``avoidance: planned``); None: the paper's unplanned steps."""
        return self.avoider.planner

    @property
    def command_limit(self) -> int:
        """Commands in flight at once in a plural operation."""
        return self.commands.limit

    @property
    def command_records(self) -> list[dict[str, object]]:
        """Per vehicle, every plural command that failed or needed more than one attempt."""
        return self.commands.records

    @property
    def airborne(self) -> bool:
        """Some vehicle may be armed or flying: the fleet owes it a safe end (hold or land)."""
        return self._airborne or bool(self.state.telemetry().armed.any())

    @property
    def positions(self) -> np.ndarray:
        return self.loop.positions

    @property
    def errors(self) -> np.ndarray:
        return self.loop.errors

    @property
    def last_command(self) -> np.ndarray:
        return self.loop.last_command

    @property
    def nonfinite_blocked(self) -> int:
        return self.loop.nonfinite_blocked

    @property
    def geofence_clamps(self) -> int:
        return self.recovery.geofence_clamps

    @property
    def setpoint_yaw_deg(self) -> float:
        return self.state.setpoint_yaw_deg

    @property
    def min_separation_m(self) -> float:
        return self.state.separation.min_separation_m

    @property
    def formation_error_m(self) -> float:
        errors = self.loop.errors
        return float(np.nanmax(errors)) if np.isfinite(errors).any() else math.nan

    @property
    def _batch(self) -> tuple[SwarmBatch, np.ndarray] | None:
        """The backend's plural path to every vehicle (and their rows in it), or None: one sender per vehicle."""
        return self.state.batch
