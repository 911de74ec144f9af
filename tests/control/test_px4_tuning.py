"""The default ADRC on the PX4 model with real PX4 SITL's estimator drift: the figures the defaults were tuned
for, and the old defaults failing them (so the checks can fail)."""

from __future__ import annotations

import numpy as np
import pytest

from swarmctl.control.adrc import AdrcController, AdrcParams
from swarmctl.control.dynamics import PX4_SITL_ESTIMATOR, DynamicsParams, PointMassDynamics

OLD_DEFAULTS = AdrcParams(r=2.0, w0=5.0, m=1.0, velocity_lag_s=0.3, px4_model=False)
"""The controller as it was tuned on a 0.3 s first-order lag: on real PX4 it overshot 0.7 m."""


def _fly_step(params: AdrcParams, seed: int, drift: float) -> tuple[float, float]:
    """A 4 m north step of one vehicle at 20 Hz for 20 s: (overshoot m, RMS error over the last 10 s m)."""
    dyn = PointMassDynamics(
        np.array([[0.0, 0.0, -5.0]]),
        params=DynamicsParams(**{**PX4_SITL_ESTIMATOR, "estimator_drift_std_mps": drift}),
        rng=np.random.default_rng(seed),
    )
    ctl = AdrcController(params, dt=0.05, n=1)
    target = np.array([[4.0, 0.0, -5.0]])
    ctl.reset(dyn.position)
    north, errors = [], []
    for k in range(400):
        measured = dyn.position.copy()
        command = ctl.step(target, measured)
        dyn.step(command, 0.05)
        north.append(dyn.position[0, 0])
        if k >= 200:
            errors.append(np.linalg.norm(dyn.position[0] - target[0]))
    return max(north) - 4.0, float(np.sqrt(np.mean(np.square(errors))))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_defaults_step_and_hold_on_the_px4_model(seed: int) -> None:
    overshoot, rms = _fly_step(AdrcParams(), seed, drift=0.2)
    assert overshoot < 0.3
    assert rms < 0.08


def test_old_defaults_overshoot_on_the_px4_model() -> None:
    overshoot, _ = _fly_step(OLD_DEFAULTS, 0, drift=0.0)
    assert overshoot > 0.3
    assert _fly_step(AdrcParams(), 0, drift=0.0)[0] < 0.15
