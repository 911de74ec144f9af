"""Where the swarm should be: :class:`FormationTarget`, an immutable value.

A change makes a new target (:func:`dataclasses.replace` or one of the methods below, each returning a new one);
the fleet owns the target flown now and replaces it (:meth:`swarmctl.fleet.Fleet.set_target`). Its arrays are
read-only copies, so nothing holding one sees it change under it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from swarmctl.control.formation import desired_positions, rotation_about_down
from swarmctl.control.planner import TransitionPlan

__all__ = ["CORNER_STOP_DEG", "LEADER_ACCEL_MPS2", "FormationTarget"]

LEADER_ACCEL_MPS2 = 0.5
"""How fast a moving leader gains and sheds speed: it starts, stops and takes sharp corners smoothly, so the
slots it drags along have a finite acceleration (0.5 m/s^2: 1 m/s is reached in 2 s and over 1 m)."""

CORNER_STOP_DEG = 20.0
"""A waypoint where the path turns by more than this is a stop: the leader slows to rest there and then takes
the new direction. A gentler bend is flown at speed."""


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
    A moving leader follows ``path`` (NED points) at up to ``speed_mps``, accelerating and braking at
    :data:`LEADER_ACCEL_MPS2` (``leader_speed_mps`` is its speed now); the loop advances it every tick. It comes
    to rest on the last waypoint and on every corner sharper than :data:`CORNER_STOP_DEG`.
    """

    leader: np.ndarray
    offsets: np.ndarray
    assignment: np.ndarray
    heading_deg: float = 0.0
    altitude_m: float = 5.0
    shape: str = "hold"
    path: Sequence[np.ndarray] = field(default_factory=tuple)
    speed_mps: float = 0.0
    leader_speed_mps: float = 0.0
    """The leader's speed along its path now (m/s): ``speed_mps`` once it has accelerated, 0 at rest."""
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
        """Where every vehicle's slot is now (eq. 2): what the formation is judged against. Read-only, computed
        once per target: a formation that holds is the same target tick after tick."""
        cached: np.ndarray | None = self.__dict__.get("_goal")
        if cached is None:
            cached = _frozen(self._slots_now())
            object.__setattr__(self, "_goal", cached)  # not a field: a changed copy computes its own
        return cached

    def _slots_now(self) -> np.ndarray:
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

    def desired_rate(self, follow_leader: bool = False) -> np.ndarray | None:
        """The velocity of :meth:`desired` while a planned transition is flown (its rate plus the leader's), or,
        with ``follow_leader``, while the leader moves (every slot moves with it); None otherwise (the slots
        step or stand, and the controller arranges its own transition: the paper's TD then trails a moving
        leader by about ``v**2/(2*r) + h0*v``, 0.43 m at 1 m/s with the defaults)."""
        plan = self.plan
        if self.fixed_positions is not None:
            return None
        if plan is not None:
            rate = plan.rates_at(self.plan_elapsed_s) @ rotation_about_down(self.heading_deg).T + self.leader_velocity()
        elif follow_leader and self.moving:
            rate = np.broadcast_to(self.leader_velocity(), self.offsets.shape).copy()
        else:
            return None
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

    def leader_velocity(self) -> np.ndarray:
        """(3,) the leader's velocity now (NED, m/s): along its path at ``leader_speed_mps``; zero at rest."""
        velocity = np.zeros(3)
        if self.path and self.leader_speed_mps > 0:
            to_go = self.path[0][:2] - self.leader[:2]
            dist = float(np.hypot(*to_go))
            if dist > 0:
                velocity[:2] = to_go / dist * self.leader_speed_mps
        return velocity

    def _to_stop_m(self) -> float:
        """Along the path, how far the leader is from where it must be at rest: the last waypoint, or the first
        corner sharper than :data:`CORNER_STOP_DEG`."""
        here = self.leader[:2]
        total = 0.0
        points = [p[:2] for p in self.path]
        for k, point in enumerate(points):
            leg = point - here
            total += float(np.hypot(*leg))
            if k + 1 < len(points):
                onward = points[k + 1] - point
                norms = float(np.hypot(*leg)) * float(np.hypot(*onward))
                if norms > 0 and float(leg @ onward) < norms * math.cos(math.radians(CORNER_STOP_DEG)):
                    return total
            here = point
        return total

    def _along(self, distance: float) -> tuple[np.ndarray, list[np.ndarray]]:
        """Where the leader is ``distance`` further along its path (3,), and the waypoints still ahead of it:
        the waypoints within reach are passed (one where the leader already is, too)."""
        leader = self.leader.copy()
        path = list(self.path)
        while path:
            to_go = path[0][:2] - leader[:2]
            dist = float(np.hypot(*to_go))
            if dist > distance + 1e-9:
                leader[:2] += to_go / dist * distance
                break
            leader[:2] = path[0][:2]
            path.pop(0)
            distance = max(distance - dist, 0.0)
        return leader, path

    def leader_advanced(self, dt: float) -> FormationTarget:
        """This target with the leader moved ``dt`` along its path: speeding up to ``speed_mps`` and braking
        into its stops at :data:`LEADER_ACCEL_MPS2`; on the last waypoint it is at rest and the path is done."""
        if not self.path or dt <= 0:
            return self
        to_stop = self._to_stop_m()
        # Braking as late as the acceleration allows: flying v*dt per tick and shedding a*dt per tick, the leader
        # covers v**2/(2a) + v*dt/2 before it is at rest, so the fastest speed that still stops at the stop is
        # the root of that.
        step = LEADER_ACCEL_MPS2 * dt
        braking_speed = step * (math.sqrt(0.25 + 2.0 * to_stop / (step * dt)) - 0.5)
        speed = min(self.speed_mps, self.leader_speed_mps + step, braking_speed)
        arrives = speed * dt >= to_stop - 1e-9
        travel = to_stop if arrives else speed * dt
        leader, path = self._along(travel)
        # At a stop the leader is at rest: what remains of the path starts from there, from rest.
        return dataclasses.replace(self, leader=leader, path=path, leader_speed_mps=0.0 if arrives else speed)

    def moving_along(self, waypoints: Sequence[Sequence[float]], speed_mps: float) -> FormationTarget:
        """This target with the leader sent along ``waypoints`` (north, east) at ``speed_mps``."""
        path = [np.array([p[0], p[1]], dtype=float) for p in waypoints]
        return dataclasses.replace(self, path=path, speed_mps=speed_mps)

    def stopped(self) -> FormationTarget:
        """This target with the leader stopping as soon as it can: at rest where it is, or, if it is moving,
        braking along its path at :data:`LEADER_ACCEL_MPS2` (within ``v**2 / (2*a)``, 1 m from 1 m/s)."""
        if not self.path or self.leader_speed_mps <= 0:
            return dataclasses.replace(self, path=(), leader_speed_mps=0.0)
        braking = min(self.leader_speed_mps**2 / (2.0 * LEADER_ACCEL_MPS2), self._to_stop_m())
        stop, _ = self._along(braking)
        return dataclasses.replace(self, path=(stop[:2].copy(),))

    def rest_point(self) -> np.ndarray:
        """(2,) where the leader will be at rest: the end of its path (north, east)."""
        return (self.path[-1][:2] if self.path else self.leader[:2]).copy()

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
