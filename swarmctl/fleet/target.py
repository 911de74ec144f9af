"""Where the swarm should be: :class:`FormationTarget`, an immutable value.

A change makes a new target (:func:`dataclasses.replace` or one of the methods below, each returning a new one);
the fleet owns the target flown now and replaces it (:meth:`swarmctl.fleet.Fleet.set_target`). Its arrays are
read-only copies, so nothing holding one sees it change under it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from swarmctl.control.formation import desired_positions, rotation_about_down
from swarmctl.control.planner import TransitionPlan

__all__ = ["FormationTarget"]


def _frozen(values: np.ndarray) -> np.ndarray:
    """A read-only array nobody else can write to (a copy unless it already is one)."""
    if isinstance(values, np.ndarray) and not values.flags.writeable and values.base is None:
        return values
    frozen = np.array(values)
    frozen.flags.writeable = False
    return frozen


@dataclass(frozen=True)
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
    path: Sequence[np.ndarray] = field(default_factory=tuple)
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

    def __post_init__(self) -> None:
        for name in ("leader", "offsets", "assignment", "fixed_positions", "stations"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _frozen(value))
        object.__setattr__(self, "path", tuple(_frozen(p) for p in self.path))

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

    def advanced(self, dt: float) -> FormationTarget:
        """This target ``dt`` later: the leader along its path and the planned transition; a finished plan is
        dropped."""
        target = self.leader_advanced(dt)
        if self.plan is None:
            return target
        elapsed = self.plan_elapsed_s + dt
        if elapsed >= self.plan.duration_s:
            return dataclasses.replace(target, plan=None, plan_elapsed_s=elapsed)
        return dataclasses.replace(target, plan_elapsed_s=elapsed)

    def leader_advanced(self, dt: float) -> FormationTarget:
        """This target with the leader moved ``dt`` along its path at its speed."""
        travel = self.speed_mps * dt
        if not self.path or travel <= 0:
            return self
        leader = self.leader.copy()
        path = list(self.path)
        while path and travel > 0:
            to_go = path[0][:2] - leader[:2]
            dist = float(np.hypot(*to_go))
            if dist <= travel:
                leader[:2] = path[0][:2]
                path.pop(0)
                travel -= dist
            else:
                leader[:2] += to_go / dist * travel
                travel = 0.0
        return dataclasses.replace(self, leader=leader, path=path)

    def moving_along(self, waypoints: Sequence[Sequence[float]], speed_mps: float) -> FormationTarget:
        """This target with the leader sent along ``waypoints`` (north, east) at ``speed_mps``."""
        path = [np.array([p[0], p[1]], dtype=float) for p in waypoints]
        return dataclasses.replace(self, path=path, speed_mps=speed_mps)

    def stopped(self) -> FormationTarget:
        """This target with the leader stopping where it is (its path dropped)."""
        return dataclasses.replace(self, path=())

    def at_altitude(self, altitude_m: float) -> FormationTarget:
        """This target with the formation (and its leader) at ``altitude_m``."""
        leader = self.leader.copy()
        leader[2] = -altitude_m
        return dataclasses.replace(self, altitude_m=altitude_m, leader=leader)

    def spread(self, factor: float) -> FormationTarget:
        """This formation widened ``factor`` times about its leader (its spacing too)."""
        spacing = self.spacing_m * factor if self.spacing_m is not None else None
        return dataclasses.replace(self, offsets=self.offsets * factor, spacing_m=spacing)

    @property
    def moving(self) -> bool:
        return bool(self.path)
