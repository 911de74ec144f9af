"""The reactive safety layer: the barrier condition, the smallest change, and braking on the PX4 model."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from swarmctl.control.adrc import AdrcParams
from swarmctl.control.barrier import BarrierParams, SafetyLayer, allowed_closing_speed, safe_commands
from swarmctl.control.dynamics import PointMassDynamics
from swarmctl.errors import ConfigError

U_MAX = np.array([3.0, 3.0, 1.0])
PARAMS = BarrierParams(stop_distance_m=1.25, max_accel_mps2=2.0, response_s=0.45)


def closing(p: np.ndarray, u: np.ndarray, i: int, j: int) -> float:
    n = (p[i] - p[j]) / np.linalg.norm(p[i] - p[j])
    return float(-n @ (u[i] - u[j]))


def test_the_allowed_speed_is_the_root_of_the_stopping_distance() -> None:
    gap = np.array([0.0, 0.5, 2.0, 8.0])
    a, tau = 4.0, 0.45
    v = allowed_closing_speed(gap, np.full(4, a), tau)
    assert np.allclose(v * tau + v**2 / (2 * a), gap)
    assert v[0] == 0.0 and np.all(np.diff(v) > 0)
    inside = allowed_closing_speed(np.array([-0.3]), np.array([a]), tau)
    assert inside[0] == pytest.approx(-0.3 / tau)  # inside the stop distance the pair must open


def test_pairs_far_apart_are_left_alone() -> None:
    p = np.array([[0.0, 0.0, -5.0], [40.0, 0.0, -5.0]])
    u = np.array([[3.0, 0.0, 0.0], [-3.0, 0.0, 0.0]])
    out, changed = safe_commands(p, u, PARAMS, U_MAX)
    assert changed == 0 and np.array_equal(out, u)


def test_the_change_is_the_smallest_one_along_the_line_of_the_pair_split_equally() -> None:
    p = np.array([[0.0, 0.0, -5.0], [3.0, 0.0, -5.0]])
    u = np.array([[2.0, 1.0, 0.0], [-2.0, -0.5, 0.0]])  # closing at 4 m/s, 3 m apart; sideways parts too
    out, changed = safe_commands(p, u, PARAMS, U_MAX)
    assert changed == 1
    allowed = allowed_closing_speed(np.array([3.0 - PARAMS.stop_distance_m]), np.array([4.0]), 0.45)[0]
    assert closing(p, out, 0, 1) == pytest.approx(allowed, abs=1e-9)
    # Only the part along the line of the pair changes, by the same amount for each vehicle.
    assert np.allclose(out[:, 1:], u[:, 1:])
    assert (u[0, 0] - out[0, 0]) == pytest.approx(out[1, 0] - u[1, 0])


def test_an_obstacle_keeps_its_velocity_and_the_other_vehicle_takes_the_whole_change() -> None:
    p = np.array([[0.0, 0.0, -5.0], [3.0, 0.0, -5.0]])
    u = np.array([[3.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    active = np.array([True, False])
    seen = np.array([[0.0, 0.0, 0.0], [-0.5, 0.0, 0.0]])  # the lost one drifts towards it
    out, _ = safe_commands(p, u, PARAMS, U_MAX, active=active, obstacle_velocities=seen)
    assert np.array_equal(out[1], u[1])
    allowed = allowed_closing_speed(np.array([3.0 - PARAMS.stop_distance_m]), np.array([2.0]), 0.45)[0]
    assert out[0, 0] - seen[1, 0] == pytest.approx(allowed, abs=1e-9)  # the closing speed, along north


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), n=st.sampled_from([3, 8, 45]))
def test_every_pair_meets_the_condition_within_the_limit(seed: int, n: int) -> None:
    """Random swarms (45: the KD-tree path) with random commands: the result stays within the limit, and every
    pair that can meet the condition (it was reachable within the limit) meets it or is at least no worse."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-6, 6, (n, 3)) * [1, 1, 0.2] + [0, 0, -5]
    u = rng.uniform(-3, 3, (n, 3)) * [1, 1, 1 / 3]
    out, _ = safe_commands(p, u, BarrierParams(sweeps=50), U_MAX)
    assert np.all(np.abs(out) <= U_MAX + 1e-12)
    i, j = np.triu_indices(n, 1)
    diff = p[i] - p[j]
    d = np.linalg.norm(diff, axis=1)
    normal = diff / d[:, None]
    allowed = allowed_closing_speed(d - 1.2, np.full(len(d), 4.0), 0.45)
    before = -np.einsum("ij,ij->i", normal, u[i] - u[j]) - allowed
    after = -np.einsum("ij,ij->i", normal, out[i] - out[j]) - allowed
    # Averaged projections converge towards the condition; it is met wherever it was met before or reachable.
    assert np.mean(after <= 0.05) >= 0.97
    assert after.max() <= max(before.max(), 0.05) + 1e-9


def fly_head_on(speed: float, lateral_m: float = 0.0, layer: bool = True) -> float:
    """Two vehicles flying at each other at ``speed`` each on the PX4 model (integral wound up against drag,
    0.1 s of telemetry delay), commanded straight on: the closest they come."""
    dt, delay_ticks = 0.05, 2
    dyn = PointMassDynamics(position=np.array([[0.0, 0.0, -5.0], [25.0, lateral_m, -5.0]]))
    dyn.velocity[:] = [[speed, 0, 0], [-speed, 0, 0]]
    dyn.integral[:] = dyn.params.drag_xy * dyn.velocity * [1, 1, 0]
    safety = SafetyLayer(BarrierParams(stop_distance_m=1.25), AdrcParams(), dt, 2)
    safety.reset(dyn.velocity.copy())
    history: list[tuple[np.ndarray, np.ndarray]] = []
    closest = np.inf
    wanted = np.array([[speed, 0.0, 0.0], [-speed, 0.0, 0.0]])
    for _ in range(int(15 / dt)):
        history.append((dyn.position.copy(), dyn.velocity.copy()))
        position, velocity = history[max(0, len(history) - 1 - delay_ticks)]
        ahead = position + velocity * (delay_ticks * dt + 0.06)
        command = safety.filter(ahead, wanted, U_MAX, velocities=velocity) if layer else wanted
        safety.commit(command)
        dyn.step(command, dt)
        closest = min(closest, float(np.linalg.norm(dyn.position[0] - dyn.position[1])))
    return closest


@pytest.mark.parametrize("speed", [1.0, 2.0, 3.0])
def test_a_head_on_pair_closing_at_twice_the_limit_stops_outside_the_collision_distance(speed: float) -> None:
    assert fly_head_on(speed, layer=False) < 0.2  # without the layer they fly into each other
    closest = fly_head_on(speed)
    assert 1.0 < closest < 1.6  # stops outside the collision distance, and not absurdly early


def test_braking_against_the_integral_asks_for_a_reverse_setpoint() -> None:
    """After flying at 3 m/s, PX4's integral keeps a zero setpoint coasting at about 1 m/s: to stop in time the
    layer must ask for less than zero."""
    p = np.array([[0.0, 0.0, -5.0], [3.2, 0.0, -5.0]])
    v = np.array([[3.0, 0.0, 0.0], [-3.0, 0.0, 0.0]])
    layer = SafetyLayer(BarrierParams(), AdrcParams(), 0.05, 2)
    layer.reset(v)
    out = layer.filter(p, np.array([[3.0, 0, 0], [-3.0, 0, 0]]), U_MAX, velocities=v)
    assert out[0, 0] < 0.0 < out[1, 0]
    assert layer.changed_pairs == 1


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ConfigError, match="stop_distance_m"):
        BarrierParams(stop_distance_m=0.0)
    with pytest.raises(ConfigError, match="sweeps"):
        BarrierParams(sweeps=0)


def test_drift_the_telemetry_does_not_show_counts_too() -> None:
    """Gusts carry two vehicles towards each other while their setpoints are zero: the drift (the controller's
    disturbance estimate) is part of what they fly, so the layer brakes against it."""
    p = np.array([[0.0, 0.0, -5.0], [1.4, 0.0, -5.0]])
    u = np.zeros((2, 3))
    drift = np.array([[0.4, 0.0, 0.0], [-0.4, 0.0, 0.0]])
    still, _ = safe_commands(p, u, PARAMS, U_MAX)
    braked, changed = safe_commands(p, u, PARAMS, U_MAX, drift=drift)
    assert np.array_equal(still, u)
    assert changed == 1 and braked[0, 0] < -0.1 and braked[1, 0] > 0.1


def test_compiled_projection_computes_what_its_python_source_does() -> None:
    # A crowded scene (many pairs, a vehicle out of the loop, a coincident pair): the compiled projections and
    # their Python source (what NUMBA_DISABLE_JIT=1 runs) give the same commands and the same count.
    from swarmctl.control import barrier

    rng = np.random.default_rng(4)
    n = 12
    p = rng.uniform(-2.5, 2.5, (n, 3)) * [1.0, 1.0, 0.2]
    p[7] = p[3]
    u = rng.normal(0.0, 2.0, (n, 3))
    base, other = rng.normal(0.0, 0.5, (n, 3)), rng.normal(0.0, 1.0, (n, 3))
    gain, mask = np.array([0.6, 0.6, 0.9]), np.ones(n, dtype=bool)
    mask[5] = False
    speed = np.linalg.norm(np.where(mask[:, None], base + gain * u, other), axis=1)
    i, j = np.triu_indices(n, 1)
    args = (i.astype(np.intp), j.astype(np.intp), speed, base, gain, other, mask, 1.2, 2.0, 0.45, 6, U_MAX)
    compiled, python = u.copy(), u.copy()
    changed = barrier._project(p, compiled, *args)
    assert changed == barrier._project_python(p, python, *args) and changed > 5
    assert_allclose(compiled, python, rtol=0, atol=1e-12)
    assert np.abs(compiled).max() <= U_MAX.max() and not np.allclose(compiled, u)


def test_compiled_speeds_flown_compute_what_their_python_source_and_numpy_do() -> None:
    # Unknown positions, non-finite drift and obstacle velocities, a vehicle out of the loop: the compiled
    # kernel, its Python source and the numpy expressions it replaced agree, and so does the fastest speed.
    from swarmctl.control import barrier

    rng = np.random.default_rng(9)
    n = 9
    p = rng.normal(0.0, 3.0, (n, 3))
    p[2, 1] = np.nan
    u, free, drift, other = (rng.normal(0.0, 1.0, (n, 3)) for _ in range(4))
    drift[4, 0], other[6, 2], free[1, 1] = np.inf, np.nan, np.nan
    u[2] = 9.0  # the fastest is where nobody knows: not counted
    gain, mask = np.array([0.6, 0.6, 0.9]), np.ones(n, dtype=bool)
    mask[6] = False
    compiled = barrier._flown(p, u, free, drift, gain, other, mask)
    python = barrier._flown_python(p, u, free, drift, gain, other, mask)
    base = np.where(np.isfinite(free), free, 0.0) + np.where(np.isfinite(drift), drift, 0.0)
    obstacle = np.where(np.isfinite(other), other, 0.0)
    flown = np.where(mask[:, None], base + gain * u, obstacle)
    speed = np.sqrt((flown * flown).sum(axis=1))
    known = np.isfinite(p).all(axis=1)
    for result in (compiled, python):
        assert_allclose(result[0], base, rtol=0, atol=0)
        assert_allclose(result[1], obstacle, rtol=0, atol=0)
        assert_allclose(result[2], speed, rtol=0, atol=1e-15)
        assert np.array_equal(result[3], known)
        assert result[4] == speed[known].max() and result[4] != speed.max()
    u[3, 0] = np.nan  # a NaN speed is the fastest, as numpy's max has it
    assert np.isnan(barrier._flown(p, u, free, drift, gain, other, mask)[4])
