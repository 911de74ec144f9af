"""Planned transitions: synchronised straight lines (CAPT), altitude layers for conflicts, the speed profile."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarmctl.control.assignment import assign_slots
from swarmctl.control.formation import SHAPES, formation_offsets
from swarmctl.control.planner import (
    PlannerParams,
    TransitionPlan,
    closest_approach,
    plan_transition,
    trapezoid_progress,
)
from swarmctl.errors import ConfigError


def sampled(plan: TransitionPlan, samples: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Times and (T, N, 3) positions of a plan, sampled densely."""
    t = np.linspace(0.0, plan.duration_s, samples)
    return t, np.array([plan.offsets_at(float(x)) for x in t])


def min_pair_distance(track: np.ndarray) -> float:
    n = track.shape[1]
    i, j = np.triu_indices(n, 1)
    return float(np.linalg.norm(track[:, i] - track[:, j], axis=2).min())


def test_the_profile_starts_and_ends_at_rest_and_is_symmetric() -> None:
    duration = 4.0
    t = np.linspace(0.0, duration, 2001)
    s = np.array([trapezoid_progress(float(x), duration) for x in t])
    assert s[0] == 0.0 and s[-1] == 1.0
    assert np.all(np.diff(s) >= -1e-15)
    assert np.allclose(s + s[::-1], 1.0, atol=1e-12)
    speed = np.diff(s) / np.diff(t)
    # Peak speed 4/(3T) (a quarter of the time accelerating, a quarter braking), at rest at both ends.
    assert speed.max() == pytest.approx(4.0 / (3.0 * duration), rel=1e-3)
    assert speed[0] < 0.01 and speed[-1] < 0.01
    assert trapezoid_progress(-1.0, duration) == 0.0 and trapezoid_progress(9.0, duration) == 1.0
    assert trapezoid_progress(0.0, 0.0) == 1.0


def test_everyone_starts_and_arrives_together_on_straight_lines() -> None:
    start = formation_offsets("row", 5, 3.0)
    goal = formation_offsets("column", 5, 3.0)[assign_slots(start, formation_offsets("column", 5, 3.0), "optimal")]
    plan = plan_transition(start, goal, PlannerParams())
    assert plan.layers == 0 and plan.climb_s == 0.0
    assert np.allclose(plan.offsets_at(0.0), start) and np.allclose(plan.offsets_at(plan.duration_s), goal)
    half = plan.offsets_at(plan.duration_s / 2)
    assert np.allclose(half, (start + goal) / 2, atol=1e-12)  # synchronised: everyone half way at half time


def test_no_vehicle_exceeds_the_planned_speed_or_acceleration() -> None:
    params = PlannerParams(speed_mps=2.0, accel_mps2=1.0)
    rng = np.random.default_rng(3)
    start = rng.uniform(-10, 10, (6, 3)) * [1, 1, 0]
    goal = rng.uniform(-10, 10, (6, 3)) * [1, 1, 0]
    plan = plan_transition(start, goal, params)
    t, track = sampled(plan, 4001)
    dt = t[1] - t[0]
    velocity = np.diff(track, axis=0) / dt
    speed = np.linalg.norm(velocity, axis=2)
    accel = np.linalg.norm(np.diff(velocity, axis=0) / dt, axis=2)
    assert speed.max() <= params.speed_mps * 1.001
    assert accel.max() <= params.accel_mps2 * 1.01
    # The longest line sets the time: one of the two limits is reached.
    assert speed.max() >= params.speed_mps * 0.99 or accel.max() >= params.accel_mps2 * 0.99


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(2, 12),
    spacing=st.floats(1.0, 5.0),
)
def test_capt_keeps_every_pair_delta_over_sqrt2_apart(seed: int, n: int, spacing: float) -> None:
    """Turpin et al.'s bound: with the sum-of-squares assignment, synchronised lines keep every pair at least
    delta/sqrt(2) apart, delta the smallest distance between two starts or two goals."""
    rng = np.random.default_rng(seed)
    shapes = rng.choice(SHAPES, 2)
    start = formation_offsets(str(shapes[0]), n, spacing) @ np.array([[0, 1, 0], [-1, 0, 0], [0, 0, 1]]) * 1.0
    start = start + rng.uniform(-3, 3, 3) * [1, 1, 0]
    slots = formation_offsets(str(shapes[1]), n, spacing)
    goal = slots[assign_slots(start, slots, "optimal")]
    i, j, closest = closest_approach(start, goal)
    delta = min(np.linalg.norm(start[i] - start[j], axis=1).min(), np.linalg.norm(goal[i] - goal[j], axis=1).min())
    assert closest.min() >= delta / math.sqrt(2) - 1e-9


def test_a_head_on_swap_is_resolved_with_an_altitude_layer() -> None:
    """A fixed assignment that swaps two vehicles head-on: their lines meet; one crosses a layer higher."""
    start = np.array([[0.0, 0.0, 0.0], [0.0, 6.0, 0.0], [10.0, 0.0, 0.0]])
    goal = np.array([[0.0, 6.0, 0.0], [0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    params = PlannerParams(clearance_m=1.5, layer_spacing_m=2.0)
    plan = plan_transition(start, goal, params)
    assert plan.layers == 1 and sorted(plan.layer.tolist()) == [0.0, 0.0, 2.0]
    assert plan.layer[2] == 0.0  # the bystander is not in conflict with anyone
    t, track = sampled(plan)
    assert min_pair_distance(track) >= 2.0 - 1e-6
    # Climbing and descending are vertical only: the climber leaves and reaches its points straight up/down.
    climber = int(np.argmax(plan.layer))
    climbing = track[t <= plan.climb_s, climber]
    assert np.allclose(climbing[:, :2], start[climber, :2])
    assert np.allclose(plan.offsets_at(plan.duration_s), goal)
    assert np.allclose(plan.offsets_at(plan.climb_s + plan.cross_s / 2)[climber, 2], -2.0)  # z down: up is -


def test_conflicts_only_count_when_the_lines_come_closer_than_the_ends() -> None:
    """A formation tighter than the clearance is the user's choice: holding it is no conflict."""
    start = formation_offsets("row", 4, 1.1)
    goal = start + [3.0, 0.0, 0.0]  # the whole row moves forward together
    plan = plan_transition(start, goal, PlannerParams(clearance_m=1.5))
    assert plan.layers == 0
    assert plan.closest_m == pytest.approx(1.1)


def test_a_line_through_a_lost_vehicle_goes_over_it() -> None:
    start = np.array([[0.0, 0.0, 0.0], [0.0, 20.0, 0.0]])
    goal = np.array([[10.0, 0.0, 0.0], [0.0, 30.0, 0.0]])
    obstacle = np.array([[5.0, 0.2, 0.0]])
    plan = plan_transition(start, goal, PlannerParams(clearance_m=1.5, layer_spacing_m=2.0), obstacles=obstacle)
    assert plan.layer.tolist() == [2.0, 0.0]
    _, track = sampled(plan)
    assert np.linalg.norm(track[:, 0] - obstacle[0], axis=1).min() >= 1.5


def test_many_conflicts_need_several_layers_and_still_keep_clear() -> None:
    """Eight vehicles on a circle all crossing to the opposite point (a fixed assignment): every line meets in
    the centre, so the plan needs a layer for all but one, and the sampled plan keeps the clearance."""
    angles = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    start = np.stack([4 * np.cos(angles), 4 * np.sin(angles), np.zeros(8)], axis=1)
    goal = -start
    params = PlannerParams(clearance_m=1.5, layer_spacing_m=2.0)
    plan = plan_transition(start, goal, params)
    assert plan.layers == 7
    _, track = sampled(plan, 1200)
    assert min_pair_distance(track) >= 1.5


def test_bad_input_is_refused() -> None:
    with pytest.raises(ConfigError, match="shape"):
        plan_transition(np.zeros((2, 3)), np.zeros((3, 3)), PlannerParams())
    with pytest.raises(ConfigError, match="finite"):
        plan_transition(np.full((2, 3), np.nan), np.zeros((2, 3)), PlannerParams())
    with pytest.raises(ConfigError, match="speed_mps"):
        PlannerParams(speed_mps=0.0)


def test_one_vehicle_has_nobody_to_meet() -> None:
    plan = plan_transition(np.zeros((1, 3)), np.array([[3.0, 4.0, 0.0]]), PlannerParams())
    assert math.isinf(plan.closest_m) and plan.layers == 0 and plan.cross_s > 0


def test_the_plan_rates_are_the_derivative_of_its_positions() -> None:
    start = np.array([[0.0, 0.0, 0.0], [0.0, 6.0, 0.0], [10.0, 0.0, 0.0]])
    goal = np.array([[0.0, 6.0, 0.0], [0.0, 0.0, 0.0], [4.0, 3.0, 0.0]])
    plan = plan_transition(start, goal, PlannerParams())  # a swap: one layer, so every phase is there
    assert plan.layers == 1
    h = 1e-5
    for t in np.linspace(0.01, plan.duration_s - 0.01, 97):
        numeric = (plan.offsets_at(t + h) - plan.offsets_at(t - h)) / (2 * h)
        np.testing.assert_allclose(plan.rates_at(float(t)), numeric, atol=1e-4)
    assert np.all(plan.rates_at(0.0) == 0.0) and np.all(plan.rates_at(plan.duration_s + 1) == 0.0)
