"""Planned formation transitions: every vehicle flies a straight line to its slot, all start and arrive together.

This is CAPT (Turpin, Michael and Kumar, 2014) in the formation's frame. With the assignment that minimises
the sum of squared distances (:func:`~swarmctl.control.assignment.assign_slots`, ``optimal``), synchronised
straight lines keep every pair at least ``delta / sqrt(2)`` apart, where ``delta`` is the smallest distance
between two starts or two goals: collision-free whenever the vehicles start and end more than ``sqrt(2)`` times
the collision distance apart (the paper's 2.5-3 m spacings, with a 1 m collision distance). The lines are laid in
the frame that moves with the virtual leader, so a leader moving at constant velocity changes no distance
between vehicles, and a change of heading is just part of each vehicle's line.

Where the lines still come closer than ``clearance_m`` (spacing below the CAPT bound, a fixed assignment the
user asked for, a lost vehicle hovering in the way), the plan is resolved with **altitude layers**: the pairs in
conflict form a graph, a greedy colouring gives each vehicle a layer, the vehicles of layer k first climb
``k * layer_spacing_m`` at their start, all cross together, and descend at their goal. Two vehicles of one
layer never conflict (the colouring), two of different layers are at least ``layer_spacing_m`` apart
vertically while they cross, and nobody moves sideways while climbing or descending, so the distances of the
climb and descent are at least those at start and goal. A vehicle whose line passes a lost vehicle is never on
layer 0. Layers are chosen over start delays because the guarantee then holds for any speed and any
tracking lag along the lines, and costs only the climb of the vehicles in conflict (usually none).

Timing: the longest line (or climb) flies the fastest trapezoidal speed profile within ``speed_mps`` and
``accel_mps2`` (what PX4's velocity loop and ADRC's tracking differentiator follow closely), every other vehicle
the same profile scaled to its own line, so all arrive together. Pure numpy, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarmctl.errors import ConfigError
from swarmctl.settings import check_limits, positive

__all__ = [
    "PlannerParams",
    "TransitionPlan",
    "closest_approach",
    "plan_transition",
    "profile_timing",
    "trapezoid_progress",
    "trapezoid_rate",
]


@dataclass(frozen=True)
class PlannerParams:
    """How transitions are flown: speeds and acceleration along the lines, clearance, layer spacing."""

    speed_mps: float = positive(2.0)
    """Largest speed of any vehicle along its line, relative to the leader (below the command limit, so the
    controller has room to correct)."""
    accel_mps2: float = positive(1.5)
    """Acceleration of the speed profile (below the ADRC tracking differentiator's ``r``, 1.5, so it follows)."""
    climb_speed_mps: float = positive(1.0)
    """Vertical speed into and out of an altitude layer."""
    clearance_m: float = positive(1.5)
    """A pair whose lines come closer than this (and closer than at both ends) is in conflict."""
    layer_spacing_m: float = positive(2.0)
    """Height between altitude layers."""

    def __post_init__(self) -> None:
        check_limits(self, "planner ")


def trapezoid_progress(t: float, duration: float, ramp: float | None = None) -> float:
    """Fraction 0..1 of the way flown at ``t`` by a symmetric trapezoidal speed profile of ``duration`` whose
    acceleration and braking each take ``ramp`` seconds (default: a quarter of the duration; at most half)."""
    if duration <= 0.0 or t >= duration:
        return 1.0
    if t <= 0.0:
        return 0.0
    ramp = duration / 4.0 if ramp is None else min(max(ramp, 1e-9), duration / 2.0)
    peak = 1.0 / (duration - ramp)  # the area under the profile is 1
    if t < ramp:
        return 0.5 * peak / ramp * t * t
    if t <= duration - ramp:
        return 0.5 * peak * ramp + peak * (t - ramp)
    left = duration - t
    return 1.0 - 0.5 * peak / ramp * left * left


def trapezoid_rate(t: float, duration: float, ramp: float | None = None) -> float:
    """The time derivative of :func:`trapezoid_progress` (1/s)."""
    if duration <= 0.0 or t <= 0.0 or t >= duration:
        return 0.0
    ramp = duration / 4.0 if ramp is None else min(max(ramp, 1e-9), duration / 2.0)
    peak = 1.0 / (duration - ramp)
    if t < ramp:
        return peak / ramp * t
    if t <= duration - ramp:
        return peak
    return peak / ramp * (duration - t)


def profile_timing(distance: float, speed: float, accel: float) -> tuple[float, float]:
    """(duration, ramp) of the fastest rest-to-rest profile over ``distance`` within ``speed`` and ``accel``:
    a triangle (never reaching the speed) for short distances, else accelerate, cruise, brake."""
    if distance <= 0.0:
        return 0.0, 0.0
    if distance <= speed * speed / accel:
        ramp = math.sqrt(distance / accel)
        return 2.0 * ramp, ramp
    ramp = speed / accel
    return distance / speed + ramp, ramp


def closest_approach(start: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For synchronised straight lines start -> goal (N, 3): pairs ``i``, ``j`` (i < j) and each pair's closest
    distance along the way."""
    n = len(start)
    i, j = np.triu_indices(n, 1)
    r0 = start[i] - start[j]
    dr = (goal[i] - goal[j]) - r0
    dd = np.einsum("ij,ij->i", dr, dr)
    s = np.clip(-np.einsum("ij,ij->i", r0, dr) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    s = np.where(dd > 0, s, 0.0)
    closest = np.linalg.norm(r0 + s[:, None] * dr, axis=1)
    return i, j, closest


def _segment_point_distance(start: np.ndarray, goal: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(N, K) closest distance of each line start -> goal (N, 3) to each point (K, 3)."""
    d = goal - start  # (N, 3)
    dd = np.einsum("ij,ij->i", d, d)
    rel = points[None, :, :] - start[:, None, :]  # (N, K, 3)
    s = np.clip(np.einsum("nkj,nj->nk", rel, d) / np.where(dd > 0, dd, 1.0)[:, None], 0.0, 1.0)
    nearest = start[:, None, :] + s[..., None] * d[:, None, :]
    return np.asarray(np.linalg.norm(points[None, :, :] - nearest, axis=2))


@dataclass(frozen=True)
class TransitionPlan:
    """Each vehicle's line from ``start`` to ``goal`` (N, 3, formation frame: x forward, y right, z down,
    relative to the leader at the formation altitude), its altitude layer, and the timing of the three phases."""

    start: np.ndarray
    goal: np.ndarray
    layer: np.ndarray
    """(N,) metres above the formation altitude each vehicle crosses at (0 for most)."""
    climb_s: float
    cross_s: float
    closest_m: float
    """The closest two vehicles come on the plan (inf for one vehicle)."""
    climb_ramp_s: float = 0.0
    cross_ramp_s: float = 0.0

    @property
    def duration_s(self) -> float:
        return 2.0 * self.climb_s + self.cross_s

    @property
    def layers(self) -> int:
        """How many altitude layers the plan uses besides the formation's own."""
        return len(np.unique(self.layer[self.layer > 0]))

    def offsets_at(self, t: float) -> np.ndarray:
        """(N, 3) where every vehicle should be ``t`` seconds into the plan, in the formation frame."""
        up = np.zeros_like(self.start)
        up[:, 2] = -self.layer
        if t < self.climb_s:
            return self.start + trapezoid_progress(t, self.climb_s, self.climb_ramp_s) * up
        t -= self.climb_s
        if t < self.cross_s or self.climb_s == 0.0:
            s = trapezoid_progress(t, self.cross_s, self.cross_ramp_s)
            offsets: np.ndarray = self.start + up + s * (self.goal - self.start)
            return offsets
        t -= self.cross_s
        return self.goal + (1.0 - trapezoid_progress(t, self.climb_s, self.climb_ramp_s)) * up

    def rates_at(self, t: float) -> np.ndarray:
        """(N, 3) the velocity of :meth:`offsets_at` at ``t`` (formation frame, m/s)."""
        up = np.zeros_like(self.start)
        up[:, 2] = -self.layer
        if t < self.climb_s:
            return trapezoid_rate(t, self.climb_s, self.climb_ramp_s) * up
        t -= self.climb_s
        if t < self.cross_s or self.climb_s == 0.0:
            rates: np.ndarray = trapezoid_rate(t, self.cross_s, self.cross_ramp_s) * (self.goal - self.start)
            return rates
        t -= self.cross_s
        return -trapezoid_rate(t, self.climb_s, self.climb_ramp_s) * up


def _colour(n: int, edges: np.ndarray, forced: np.ndarray) -> np.ndarray:
    """A greedy colouring of the conflict graph, most conflicted vehicles first; ``forced`` ones avoid 0."""
    neighbours: list[list[int]] = [[] for _ in range(n)]
    for a, b in edges:
        neighbours[int(a)].append(int(b))
        neighbours[int(b)].append(int(a))
    colour = np.full(n, -1, dtype=int)
    for v in sorted(range(n), key=lambda k: (-len(neighbours[k]) - int(forced[k]), k)):
        if not neighbours[v] and not forced[v]:
            colour[v] = 0
            continue
        used = {int(colour[u]) for u in neighbours[v] if colour[u] >= 0}
        c = 1 if forced[v] else 0
        while c in used:
            c += 1
        colour[v] = c
    return colour


def plan_transition(
    start: np.ndarray,
    goal: np.ndarray,
    params: PlannerParams,
    obstacles: np.ndarray | None = None,
) -> TransitionPlan:
    """The plan from ``start`` to ``goal`` (N, 3, formation frame; row k of ``goal`` is vehicle k's slot).

    ``obstacles`` (K, 3): points no line may pass closer than the clearance (lost vehicles), same frame."""
    p = np.asarray(start, dtype=float)
    q = np.asarray(goal, dtype=float)
    if p.shape != q.shape or p.ndim != 2 or p.shape[1] != 3:
        raise ConfigError(f"start and goal must both have shape (N, 3), got {p.shape} and {q.shape}")
    if not (np.isfinite(p).all() and np.isfinite(q).all()):
        raise ConfigError("start and goal must be finite")
    n = len(p)
    i, j, closest = closest_approach(p, q)
    ends = np.minimum(np.linalg.norm(p[i] - p[j], axis=1), np.linalg.norm(q[i] - q[j], axis=1))
    # A conflict: the lines bring the pair closer than the clearance and closer than it already is at an end
    # (a formation tighter than the clearance is the user's choice, not something a plan could avoid).
    conflict = (closest < params.clearance_m) & (closest < ends - 1e-3)
    forced = np.zeros(n, dtype=bool)
    if obstacles is not None and len(obstacles):
        o = np.asarray(obstacles, dtype=float)
        o = o[np.all(np.isfinite(o), axis=1)]
        if len(o):
            near = _segment_point_distance(p, q, o)
            at_ends = np.minimum(np.linalg.norm(p[:, None] - o[None], axis=2), np.linalg.norm(q[:, None] - o[None], axis=2))
            forced = np.any((near < params.clearance_m) & (near < at_ends - 1e-3), axis=1)
    layer_index = _colour(n, np.stack([i[conflict], j[conflict]], axis=1), forced)
    layer = layer_index * params.layer_spacing_m
    longest = float(np.max(np.linalg.norm(q - p, axis=1), initial=0.0))
    cross_s, cross_ramp_s = profile_timing(longest, params.speed_mps, params.accel_mps2)
    highest = float(np.max(layer, initial=0.0))
    climb_s, climb_ramp_s = profile_timing(highest, params.climb_speed_mps, params.accel_mps2)
    same = layer_index[i] == layer_index[j]
    apart = np.abs(layer[i] - layer[j])
    planned = np.where(same, closest, np.minimum(np.maximum(closest, apart), ends))
    return TransitionPlan(
        start=p.copy(),
        goal=q.copy(),
        layer=layer.astype(float),
        climb_s=climb_s,
        cross_s=cross_s,
        closest_m=float(np.min(planned, initial=math.inf)),
        climb_ramp_s=climb_ramp_s,
        cross_ramp_s=cross_ramp_s,
    )
