"""The PX4-like point-mass model: lag, limits, wind, ground, gusts and noise against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from swarmctl.control.dynamics import DynamicsParams, PointMassDynamics, WindParams
from swarmctl.errors import ConfigError

AIR = np.array([[0.0, 0.0, -10.0]])


def _step_response(params: DynamicsParams, setpoint: tuple[float, float, float], seconds: float) -> np.ndarray:
    dyn = PointMassDynamics(AIR, params=params)
    out = []
    for _ in range(round(seconds / 0.01)):
        dyn.step(np.array([setpoint]), 0.01)
        out.append(dyn.velocity[0].copy())
    return np.array(out)


def test_proportional_part_alone_holds_p_over_p_plus_drag_of_the_setpoint() -> None:
    # Without PX4's integral the velocity loop settles where P*(sp - v) = drag*v.
    params = DynamicsParams(vel_i_xy=0.0, vel_i_z=0.0, setpoint_delay_s=0.0)
    v = _step_response(params, (1.0, 0.0, -1.0), 20.0)[-1]
    assert v[0] == pytest.approx(1.8 / (1.8 + 0.91), rel=1e-3)
    assert v[2] == pytest.approx(-4.0 / (4.0 + 1.3), rel=1e-3)


def test_step_response_like_px4s_recording() -> None:
    # PX4 SITL (recorded): 3 m/s north gives 1.96 m/s after 1 s and 2.49 m/s after 3.9 s; 1 m/s up reaches
    # 63 % in 0.33 s. The integral closes the rest: after 30 s the setpoint is reached.
    v = _step_response(DynamicsParams(), (3.0, 0.0, -1.0), 30.0)
    t = np.arange(1, len(v) + 1) * 0.01
    assert v[99, 0] == pytest.approx(1.96, abs=0.1)
    assert v[389, 0] == pytest.approx(2.49, abs=0.1)
    assert t[np.argmax(-v[:, 2] >= 0.63)] == pytest.approx(0.33, abs=0.1)
    assert_allclose(v[-1], [3.0, 0.0, -1.0], atol=0.03)


def test_setpoint_acts_only_after_the_delay() -> None:
    dyn = PointMassDynamics(AIR, params=DynamicsParams(setpoint_delay_s=0.06))
    dyn.step(np.array([[2.0, 0.0, 0.0]]), 0.05)
    assert_array_equal(dyn.velocity, 0.0)
    dyn.step(np.array([[2.0, 0.0, 0.0]]), 0.05)
    assert dyn.velocity[0, 0] > 0.0


def test_tilt_limits_the_horizontal_acceleration() -> None:
    params = DynamicsParams(setpoint_delay_s=0.0, max_speed_xy=50.0)
    dyn = PointMassDynamics(AIR, params=params)
    for _ in range(100):
        dyn.step(np.array([[40.0, 30.0, 0.0]]), 0.01)
        assert np.hypot(*dyn.acceleration[0, :2]) <= 9.80665 * math.tan(math.radians(45.0)) + 1e-9


def test_px4_parameter_names_set_the_model() -> None:
    params = DynamicsParams().with_px4_params({"MPC_XY_VEL_P_ACC": 2.5, "MPC_TILTMAX_AIR": 30, "NAV_DLL_ACT": 0})
    assert params.vel_p_xy == 2.5 and params.tilt_max_deg == 30.0
    assert params.vel_i_xy == DynamicsParams().vel_i_xy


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
        (lambda: DynamicsParams(attitude_tau_s=0.0), "attitude_tau_s"),
        (lambda: DynamicsParams(tilt_max_deg=90.0), "tilt_max_deg"),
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


def test_compiled_velocity_loop_computes_what_its_python_source_does() -> None:
    # The loop runs compiled; its Python source (what NUMBA_DISABLE_JIT=1 runs) must give the same numbers,
    # through the tilt limit, the anti-windup, the ground and a vehicle resting on it.
    from swarmctl.control import dynamics

    rng = np.random.default_rng(3)
    n = 6
    position = rng.normal(0.0, 3.0, (n, 3))
    position[:, 2] = [-5.0, -0.01, 0.0, -2.0, 0.0, -0.2]
    ground = np.zeros(n)
    targets = rng.normal(0.0, 4.0, (3, n, 3))
    targets[:, 4, 2] = 0.5  # resting on the ground, asked down
    drift = rng.normal(0.0, 0.5, (n, 3))
    loop = dynamics._LoopConstants.of(DynamicsParams(), WindParams(), 0.005)
    states = [[position.copy(), *(rng.normal(0.0, 1.0, (n, 3)) for _ in range(4))] for _ in range(2)]
    states[1] = [a.copy() for a in states[0]]
    for velocity_loop, state in zip((dynamics._velocity_loop, dynamics._velocity_loop_python), states, strict=True):
        velocity_loop(*state, ground, targets, drift, loop.p, loop.i, loop.d, loop.drag, loop.lag, loop.a_max,
                      loop.d_lag, loop.h)
    for compiled, python in zip(*states, strict=True):
        assert_allclose(compiled, python, rtol=0, atol=1e-12)
    assert not np.allclose(states[0][0], position)


def test_the_model_fields_are_set_by_name_and_nothing_else_is() -> None:
    # The airframe's and the link's fields, as the fidelity study fits them: PX4's own parameters are not among
    # them (those go by PX4's names, with_px4_params).
    from swarmctl.control.dynamics import MODEL_FIELDS

    changed = DynamicsParams().with_model({"drag_xy": 1.2, "attitude_tau_s": 0.25})
    assert (changed.drag_xy, changed.attitude_tau_s) == (1.2, 0.25)
    assert changed.with_model({}) == changed
    assert set(MODEL_FIELDS) <= {f for f in DynamicsParams.__dataclass_fields__}
    with pytest.raises(ConfigError, match=r"unknown model field 'vel_p_xy' \(allowed: drag_xy, drag_z,"):
        DynamicsParams().with_model({"vel_p_xy": 2.0})
    with pytest.raises(ConfigError, match=r"DynamicsParams.thrust_tau_s must be a finite number > 0, got 0.0"):
        DynamicsParams().with_model({"thrust_tau_s": 0.0})

