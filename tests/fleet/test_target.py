"""The virtual leader's motion (FormationTarget): accelerating, cruising and braking into its stops."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swarmctl.fleet.target import CORNER_STOP_DEG, LEADER_ACCEL_MPS2, FormationTarget

DT = 0.05


def _target(waypoints: list[list[float]], speed: float = 1.0) -> FormationTarget:
    offsets = np.array([[0.0, -1.25, 0.0], [0.0, 1.25, 0.0]])
    start = FormationTarget(leader=np.array([0.0, 0.0, -5.0]), offsets=offsets, assignment=np.arange(2))
    return start.moving_along(waypoints, speed)


def _fly(target: FormationTarget, limit_s: float = 120.0) -> tuple[FormationTarget, np.ndarray, np.ndarray]:
    """Advance until the path is done: the target then, and the leader's positions and speeds on the way."""
    points, speeds = [target.leader[:2].copy()], [target.leader_speed_mps]
    for _ in range(int(limit_s / DT)):
        if not target.moving:
            break
        target = target.advanced(DT)
        points.append(target.leader[:2].copy())
        speeds.append(target.leader_speed_mps)
    return target, np.array(points), np.array(speeds)


def _assert_bounded_acceleration(speeds: np.ndarray) -> None:
    changes = np.abs(np.diff(speeds))
    assert changes[:-1].max() <= LEADER_ACCEL_MPS2 * DT + 1e-9
    assert changes[-1] <= 2 * LEADER_ACCEL_MPS2 * DT + 1e-9 and speeds[-1] == 0.0


def test_a_move_speeds_up_cruises_and_stops_on_its_waypoint_at_the_leaders_acceleration():
    end, points, speeds = _fly(_target([[12.0, 0.0]], speed=1.0))
    np.testing.assert_allclose(end.leader[:2], [12.0, 0.0], atol=1e-9)
    assert end.leader_speed_mps == 0.0 and not end.moving
    assert speeds.max() == pytest.approx(1.0)
    # Speed changes by at most a*dt per tick, up and down (the slots it drags have a bounded acceleration); the
    # arrival tick ends on the waypoint from under 2*a*dt.
    _assert_bounded_acceleration(speeds)
    # Moving forward only, along the straight line, never past the waypoint.
    assert (np.diff(points[:, 0]) >= -1e-12).all() and np.abs(points[:, 1]).max() == 0.0
    assert points[:, 0].max() <= 12.0 + 1e-9
    # 12 m at 1 m/s plus the time lost speeding up and braking (v / a).
    duration = (len(points) - 1) * DT
    assert duration == pytest.approx(12.0 / 1.0 + 1.0 / LEADER_ACCEL_MPS2, abs=0.15)


def test_the_leader_comes_to_rest_on_a_sharp_corner_and_flies_a_gentle_one_at_speed():
    _, points, speeds = _fly(_target([[6.0, 0.0], [6.0, 6.0]], speed=1.0))  # 90 degrees: a stop
    corner = np.nonzero(np.all(np.abs(points - [6.0, 0.0]) < 1e-9, axis=1))[0]
    assert len(corner) == 1 and speeds[corner[0]] == 0.0
    gentle = 0.5 * CORNER_STOP_DEG  # a bend well under the threshold
    bend = [6.0 + 6.0 * math.cos(math.radians(gentle)), 6.0 * math.sin(math.radians(gentle))]
    _, points, speeds = _fly(_target([[6.0, 0.0], bend], speed=1.0))
    near = np.linalg.norm(points - [6.0, 0.0], axis=1) < 0.1
    assert speeds[near].min() == pytest.approx(1.0)
    # Collinear waypoints are one straight leg: no stop half way.
    _, _, speeds = _fly(_target([[6.0, 0.0], [12.0, 0.0]], speed=1.0))
    assert (speeds[1:-1] > 0).all()


def test_stopping_brakes_along_the_path_within_the_leaders_braking_distance():
    target = _target([[40.0, 0.0]], speed=2.0)
    for _ in range(int(8.0 / DT)):
        target = target.advanced(DT)
    assert target.leader_speed_mps == pytest.approx(2.0)
    here = target.leader[0]
    stopping = target.stopped()
    np.testing.assert_allclose(stopping.rest_point(), [here + 2.0**2 / (2 * LEADER_ACCEL_MPS2), 0.0])
    end, _, speeds = _fly(stopping)
    np.testing.assert_allclose(end.leader[:2], stopping.rest_point(), atol=1e-9)
    _assert_bounded_acceleration(speeds)
    # Near the end of its path it stops at the end; at rest it stops where it is.
    near_end = dataclasses.replace(_target([[1.0, 0.0]], speed=2.0), leader_speed_mps=2.0)
    np.testing.assert_allclose(near_end.stopped().rest_point(), [1.0, 0.0])
    at_rest = _target([[10.0, 0.0]]).stopped()
    assert not at_rest.moving and at_rest.leader_speed_mps == 0.0


def test_the_slots_rate_is_the_leaders_velocity_only_when_the_leader_is_followed():
    target = _target([[0.0, 10.0]], speed=1.0)
    for _ in range(int(4.0 / DT)):
        target = target.advanced(DT)
    assert target.desired_rate() is None  # the paper's TD arranges the slots' motion itself
    rate = target.desired_rate(follow_leader=True)
    assert rate is not None
    np.testing.assert_allclose(rate, [[0.0, 1.0, 0.0]] * 2)
    stations = np.full((2, 3), np.nan)
    stations[0] = [1.0, 2.0, -5.0]
    held = dataclasses.replace(target, stations=stations)
    rate = held.desired_rate(follow_leader=True)
    assert rate is not None
    np.testing.assert_allclose(rate, [[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    end, _, _ = _fly(target)
    assert end.desired_rate(follow_leader=True) is None  # at rest: nothing to follow


def test_a_move_to_where_the_leader_already_is_ends_at_once():
    target = _target([[0.0, 0.0]]).advanced(DT)
    assert not target.moving and target.leader_speed_mps == 0.0
    np.testing.assert_allclose(target.leader[:2], [0.0, 0.0])
    # A waypoint repeated on a path is no stop: the leader goes on through it.
    end, _, speeds = _fly(_target([[3.0, 0.0], [3.0, 0.0], [6.0, 0.0]]))
    np.testing.assert_allclose(end.leader[:2], [6.0, 0.0], atol=1e-9)
    assert (speeds[1:-1] > 0).all()
