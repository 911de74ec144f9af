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
from swarmctl.forwarding import forwarded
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

    target = forwarded[FormationTarget | None](
        "state.target",
        "The target flown now (replaced, never changed: see :meth:`~swarmctl.fleet.Fleet.set_target`).",
    )
    t0 = forwarded[float]("state.t0")
    step_index = forwarded[int]("state.step_index", writable=True)
    separation = forwarded[SeparationTracker](
        "state.separation",
        "The separations seen in flight (a caller may put its own tracker in, as the pre-flight check does).",
        writable=True,
    )
    monitoring = forwarded[bool](
        "state.monitoring",
        "True once every vehicle has been told to land or hold: the loop logs, but commands nothing.",
    )
    avoidance = forwarded[str](
        "avoider.mode", "``planned`` or ``paper`` (see :meth:`~swarmctl.fleet.Fleet.set_avoidance`)."
    )
    planner = forwarded[PlannerParams | None](
        "avoider.planner",
        "How formation changes are planned (``avoidance: planned``); None: the paper's unplanned steps.",
    )
    command_limit = forwarded[int]("commands.limit", "Commands in flight at once in a plural operation.")
    command_records = forwarded[list[dict[str, object]]](
        "commands.records", "Per vehicle, every plural command that failed or needed more than one attempt."
    )

    @property
    def airborne(self) -> bool:
        """Some vehicle may be armed or flying: the fleet owes it a safe end (hold or land)."""
        return self._airborne or bool((self.state.telemetry().armed & ~self.state.landing).any())

    positions = forwarded[np.ndarray]("loop.positions")
    errors = forwarded[np.ndarray]("loop.errors")
    last_command = forwarded[np.ndarray]("loop.last_command")
    nonfinite_blocked = forwarded[int]("loop.nonfinite_blocked")
    geofence_clamps = forwarded[int]("recovery.geofence_clamps")

    @property
    def autopilot_warnings(self) -> int:
        """The autopilots' WARNING-or-worse messages logged so far."""
        return self.state.messages.warnings
    setpoint_yaw_deg = forwarded[float]("state.setpoint_yaw_deg")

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
