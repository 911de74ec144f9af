"""The PX4-like point-mass model: lag, limits, wind, ground, gusts and noise against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from swarmctl.control.dynamics import DynamicsParams, PointMassDynamics, WindParams
from swarmctl.errors import ConfigError

AIR = np.array([[0.0, 0.0, -10.0]])


def test_first_order_lag_exact_below_the_acceleration_limit() -> None:
    dyn = PointMassDynamics(AIR)
    dyn.step(np.array([[0.5, 0.0, 0.0]]), 0.05)
    v = 0.5 * (1.0 - math.exp(-0.05 / 0.3))  # 0.0768 m/s, below 3 m/s^2 * 0.05 s = 0.15 m/s
    assert_allclose(dyn.velocity, [[v, 0.0, 0.0]], rtol=1e-12)
    assert_allclose(dyn.position, [[v * 0.05, 0.0, -10.0]], rtol=1e-12)
    for _ in range(200):
        dyn.step(np.array([[0.5, 0.0, 0.0]]), 0.05)
    assert_allclose(dyn.velocity, [[0.5, 0.0, 0.0]], rtol=1e-9)


def test_acceleration_limits_horizontal_norm_up_and_down() -> None:
    dyn = PointMassDynamics(np.repeat(AIR, 2, axis=0))
    dyn.step(np.array([[6.0, 8.0, -3.0], [0.0, 0.0, 1.5]]), 0.05)
    # horizontal: |dv| limited to 3 m/s^2 * 0.05 = 0.15 along (0.6, 0.8); up 4*0.05 = 0.2; down 3*0.05 = 0.15
    assert_allclose(dyn.velocity[0], [0.09, 0.12, -0.2], rtol=1e-12)
    assert_allclose(dyn.velocity[1], [0.0, 0.0, 0.15], rtol=1e-12)


def test_setpoint_limits_like_px4() -> None:
    dyn = PointMassDynamics(np.repeat(AIR, 3, axis=0))
    sp = dyn.limit_setpoint(np.array([[30.0, 40.0, -10.0], [1.0, 1.0, 10.0], [np.nan, 1.0, np.inf]]))
    assert_allclose(sp[0], [7.2, 9.6, -3.0])  # horizontal norm to 12, up to 3
    assert_allclose(sp[1], [1.0, 1.0, 1.5])  # down to 1.5
    assert_array_equal(sp[2], [0.0, 1.0, 0.0])  # non-finite fields ignored


def test_constant_wind_drifts_airborne_vehicles_only() -> None:
    dyn = PointMassDynamics(
        np.array([[0.0, 0.0, -10.0], [5.0, 0.0, 0.0]]), wind=WindParams(mean=(1.0, -0.5, 0.0))
    )
    for _ in range(20):
        dyn.step(np.zeros((2, 3)), 0.05)
    assert_allclose(dyn.position[0], [1.0, -0.5, -10.0], rtol=1e-12)
    assert_array_equal(dyn.position[1], [5.0, 0.0, 0.0])
    assert_allclose(dyn.disturbance()[0], [1.0, -0.5, 0.0])


def test_ground_stops_a_descent() -> None:
    dyn = PointMassDynamics(np.array([[0.0, 0.0, -0.1]]))
    for _ in range(40):
        dyn.step(np.array([[0.0, 0.0, 1.0]]), 0.05)
    assert dyn.position[0, 2] == 0.0
    assert_array_equal(dyn.velocity, 0.0)
    assert dyn.on_ground[0]


def test_gusts_are_seeded_and_have_the_stationary_std() -> None:
    wind = WindParams(gust_std=0.5, gust_tau_s=1.0)
    a = PointMassDynamics(np.repeat(AIR, 4000, axis=0), wind=wind, rng=np.random.default_rng(1))
    b = PointMassDynamics(np.repeat(AIR, 4000, axis=0), wind=wind, rng=np.random.default_rng(1))
    for _ in range(100):  # 5 correlation times
        a.step(np.zeros((4000, 3)), 0.05)
        b.step(np.zeros((4000, 3)), 0.05)
    assert_array_equal(a.gust, b.gust)
    std = a.gust.std(axis=0)
    assert_allclose(std, [0.5, 0.5, 0.125], rtol=0.05)  # vertical gusts a quarter


def test_measurement_noise_is_seeded_and_scaled() -> None:
    params = DynamicsParams(position_noise_std_m=0.2)
    dyn = PointMassDynamics(np.zeros((5000, 3)) - [0, 0, 10], params=params, rng=np.random.default_rng(2))
    pos, vel = dyn.measure()
    assert pos.std(axis=0) == pytest.approx([0.2, 0.2, 0.2], rel=0.05)
    assert_array_equal(vel, 0.0)
    assert_array_equal(dyn.position[:, 2], -10.0)  # the truth is untouched


@pytest.mark.parametrize(
    ("factory", "match"),
    [
        (lambda: DynamicsParams(velocity_tau_s=0.0), "velocity_tau_s"),
        (lambda: DynamicsParams(position_noise_std_m=-1.0), "position_noise_std_m"),
        (lambda: WindParams(mean=(1.0, 0.0)), "mean"),
        (lambda: WindParams(gust_tau_s=0.0), "gust_tau_s"),
        (lambda: PointMassDynamics(np.zeros((2, 2))), "position"),
        (lambda: PointMassDynamics(AIR).step(np.zeros((1, 3)), 0.0), "dt"),
        (lambda: PointMassDynamics(AIR).step(np.zeros(3), 0.05), "velocity_setpoint"),
    ],
)
def test_bad_arguments_raise_config_error(factory: object, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        factory()  # type: ignore[operator]
