"""P and PID baselines: hand-computed steps, anti-windup closed form, disturbance rejection, validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose

from swarmctl.control.baselines import PController, PidController, PidParams, PParams
from swarmctl.control.dynamics import PointMassDynamics, WindParams
from swarmctl.errors import ConfigError


def test_p_controller_by_hand_with_per_axis_limits() -> None:
    ctl = PController(PParams(kp=2.0, u_max_xy=1.0, u_max_z=0.5), dt=0.05, n=2)
    reference = np.array([[1.0, 0.0, -10.0], [0.0, 0.0, 0.0]])
    measured = np.array([[0.8, 0.3, -9.0], [1.0, -0.2, 0.1]])
    # kp*(ref - meas) = [0.4, -0.6, -2.0], [-2.0, 0.4, -0.2]; clip x,y to 1.0 and z to 0.5
    assert_allclose(ctl.step(reference, measured), [[0.4, -0.6, -0.5], [-1.0, 0.4, -0.2]], rtol=1e-12)
    assert_allclose(ctl.disturbance, 0.0)


def test_pid_first_steps_by_hand() -> None:
    ctl = PidController(PidParams(kp=1.0, ki=0.5, kd=0.1, tracking_time_s=0.5), dt=0.1, n=1)
    ctl.reset(np.zeros((1, 3)))
    ref = np.array([[1.0, 0.0, 0.0]])
    # step 1: no integral yet, no motion: u = 1*1 = 1
    assert_allclose(ctl.step(ref, np.zeros((1, 3))), [[1.0, 0.0, 0.0]], rtol=1e-12)
    ctl.commit(np.array([[1.0, 0.0, 0.0]]))
    # step 2: I = 0 + 0.1*(0.5*1 + (1 - 1)/0.5) = 0.05; e = 0.9; dy/dt = 1; u = 0.9 + 0.05 - 0.1*1 = 0.85
    assert_allclose(ctl.step(ref, np.array([[0.1, 0.0, 0.0]])), [[0.85, 0.0, 0.0]], rtol=1e-12)
    assert_allclose(ctl.integral, [[0.05, 0.0, 0.0]], rtol=1e-12)
    assert_allclose(ctl.disturbance, [[-0.05, 0.0, 0.0]], rtol=1e-12)
    # a safety override sent 0 instead of 0.85: back-calculation bleeds the integral by (0 - 0.85)/0.5
    ctl.commit(np.zeros((1, 3)))
    ctl.step(ref, np.array([[0.1, 0.0, 0.0]]))
    assert_allclose(ctl.integral[0, 0], 0.05 + 0.1 * (0.5 * 0.9 + (0.0 - 0.85) / 0.5), rtol=1e-12)


def test_pid_back_calculation_holds_the_unlimited_command_near_the_limit() -> None:
    """Saturated with a constant error e, the integral converges to u_max + Tt*ki*e - kp*e (closed form)."""
    kp, ki, tt, u_max, e = 1.0, 0.2, 0.3, 1.0, 10.0
    ctl = PidController(PidParams(kp=kp, ki=ki, kd=0.0, tracking_time_s=tt, u_max_xy=u_max), dt=0.05, n=1)
    ref = np.array([[e, 0.0, 0.0]])
    for _ in range(400):
        u = ctl.step(ref, np.zeros((1, 3)))
        ctl.commit(u)
    assert u[0, 0] == pytest.approx(u_max)
    assert ctl.integral[0, 0] == pytest.approx(u_max + tt * ki * e - kp * e, rel=1e-6)


def _hold(controller: object, seconds: float, wind: float) -> np.ndarray:
    start = np.array([[0.0, 0.0, -10.0]])
    dyn = PointMassDynamics(start, wind=WindParams(mean=(wind, 0.0, 0.0)))
    for _ in range(int(seconds * 20)):
        y, _ = dyn.measure()
        u = controller.step(start, y)  # type: ignore[attr-defined]
        controller.commit(u)  # type: ignore[attr-defined]
        dyn.step(u, 0.05)
    return dyn.position[0] - start[0]


def test_pid_rejects_a_constant_disturbance_and_estimates_it() -> None:
    pid = PidController(PidParams(), dt=0.05, n=1)
    error = _hold(pid, 60.0, wind=1.0)
    assert np.abs(error).max() < 0.01
    assert pid.disturbance[0, 0] == pytest.approx(1.0, abs=0.01)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1e4, 1e4), min_size=6, max_size=6), st.sampled_from(["p", "pid"]))
def test_outputs_finite_and_within_limit(values: list[float], kind: str) -> None:
    ctl = PController(PParams(), 0.05, 1) if kind == "p" else PidController(PidParams(), 0.05, 1)
    for _ in range(3):
        u = ctl.step(np.array([values[:3]]), np.array([values[3:]]))
        assert np.isfinite(u).all() and (np.abs(u) <= np.array([3.0, 3.0, 1.0]) + 1e-12).all()
        ctl.commit(u)


@pytest.mark.parametrize(
    ("cls", "kw", "field"),
    [
        (PParams, {"kp": 0.0}, "kp"),
        (PParams, {"kp": (1.0, 1.0)}, "kp"),
        (PParams, {"u_max_z": -1.0}, "u_max_z"),
        (PidParams, {"ki": -0.1}, "ki"),
        (PidParams, {"kd": float("nan")}, "kd"),
        (PidParams, {"tracking_time_s": 0.0}, "tracking_time_s"),
        (PidParams, {"u_max_xy": 0.0}, "u_max_xy"),
    ],
)
def test_bad_parameters_raise(cls: type, kw: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError, match=field):
        cls(**kw)


def test_wrong_params_type_and_shapes_raise() -> None:
    with pytest.raises(ConfigError, match="PidParams"):
        PidController(PParams(), 0.05, 1)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="measured"):
        PController(PParams(), 0.05, 2).step(np.zeros((2, 3)), np.zeros((1, 3)))
