"""FormationLaw: eq. 19 then eq. 16, commit of the final command, inactive vehicles; controller factory."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from swarmctl.control.adrc import AdrcController, AdrcParams
from swarmctl.control.baselines import PController, PidParams, PParams
from swarmctl.control.law import CONTROLLER_KINDS, Controller, FormationLaw, default_params, make_controller
from swarmctl.control.repulsion import RepulsionParams
from swarmctl.errors import ConfigError


class RecordingP(PController):
    """A P controller that remembers what was committed."""

    committed: list[np.ndarray]

    def __init__(self, params: PParams, dt: float, n: int) -> None:
        super().__init__(params, dt, n)
        self.committed = []

    def commit(self, applied: np.ndarray) -> None:
        super().commit(applied)
        self.committed.append(np.array(applied))


REP = RepulsionParams(gain=1.0, safe_distance_m=2.0)


def test_sum_then_limit_then_commit_by_hand() -> None:
    ctl = RecordingP(PParams(kp=1.0), dt=0.05, n=2)
    law = FormationLaw(ctl, REP, np.array([0.8, 0.8, 0.5]))
    measured = np.array([[0.0, 0.0, -10.0], [1.0, 0.0, -10.0]])
    desired = measured + np.array([[0.0, 0.5, 0.0], [0.0, 0.0, 0.0]])
    out = law.step(desired, measured)
    # v_pos = [(0, 0.5, 0), 0]; v_rep = [(-1, 0, 0), (1, 0, 0)]; sum clipped to 0.8 on x
    assert_allclose(out.position_command, [[0.0, 0.5, 0.0], [0.0, 0.0, 0.0]])
    assert_allclose(out.repulsion, [[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert_allclose(out.command, [[-0.8, 0.5, 0.0], [0.8, 0.0, 0.0]])
    assert_array_equal(ctl.committed[-1], out.command)
    assert_allclose(out.disturbance, 0.0)


def test_inactive_vehicle_gets_zero_but_still_repels() -> None:
    ctl = RecordingP(PParams(kp=1.0), dt=0.05, n=2)
    law = FormationLaw(ctl, REP, np.array([3.0, 3.0, 1.0]))
    measured = np.array([[0.0, 0.0, -10.0], [1.0, 0.0, -10.0]])
    desired = measured + 0.3
    out = law.step(desired, measured, active=np.array([True, False]))
    assert_array_equal(out.command[1], 0.0)
    assert_allclose(out.command[0], [0.3 - 1.0, 0.3, 0.3])
    assert_array_equal(ctl.committed[-1], out.command)


def test_adrc_in_the_law_does_not_cancel_repulsion() -> None:
    """Two vehicles given the same slot: with the committed command they settle apart, held by repulsion."""
    dt = 0.05
    ctl = AdrcController(AdrcParams(velocity_lag_s=0.0), dt, 2)
    law = FormationLaw(ctl, RepulsionParams(gain=2.0, safe_distance_m=2.0), AdrcParams().u_max)
    x = np.array([[0.0, -0.5, -10.0], [0.0, 0.5, -10.0]])
    ctl.reset(x)
    desired = np.zeros((2, 3)) + np.array([0.0, 0.0, -10.0])
    for _ in range(600):
        out = law.step(desired, x)
        x = x + dt * out.command
    assert np.linalg.norm(x[1] - x[0]) > 1.0
    assert_allclose(out.disturbance, 0.0, atol=1e-3)  # the ESO saw no disturbance: repulsion is an input


@pytest.mark.parametrize("kind", CONTROLLER_KINDS)
def test_factory_builds_every_kind_behind_the_protocol(kind: str) -> None:
    ctl = make_controller(kind, None, 0.05, 3)
    assert isinstance(ctl, Controller)
    assert type(default_params(kind)).__name__.lower().startswith(kind)
    u = ctl.step(np.ones((3, 3)), np.zeros((3, 3)))
    assert u.shape == (3, 3) and ctl.disturbance.shape == (3, 3)


def test_factory_rejects_unknown_kind_and_mismatched_params() -> None:
    with pytest.raises(ConfigError, match="controller"):
        make_controller("lqr", None, 0.05, 1)
    with pytest.raises(ConfigError, match="AdrcParams"):
        make_controller("adrc", PidParams(), 0.05, 1)
    with pytest.raises(ConfigError, match="controller"):
        default_params("mpc")


def test_law_validation() -> None:
    ctl = make_controller("p", None, 0.05, 2)
    with pytest.raises(ConfigError, match="u_max"):
        FormationLaw(ctl, REP, np.array([1.0, 0.0, 1.0]))
    law = FormationLaw(ctl, REP, np.array([1.0, 1.0, 1.0]))
    with pytest.raises(ConfigError, match="active"):
        law.step(np.zeros((2, 3)), np.zeros((2, 3)) + [[0, 0, 0], [5, 0, 0]], active=np.ones(3, dtype=bool))
    with pytest.raises(ConfigError, match="measured"):
        law.step(np.zeros((2, 3)), np.zeros(3))


def test_compute_then_commit_feeds_the_observer_what_was_sent():
    # The caller may change the command (geofence, zeroing); the ESO must learn the command really sent.
    def run(sent_scale: float) -> np.ndarray:
        params = default_params("adrc")
        law = FormationLaw(make_controller("adrc", params, 0.05, 1), RepulsionParams(enabled=False), params.u_max)
        measured = np.zeros((1, 3))
        desired = np.array([[10.0, 0.0, 0.0]])
        for _ in range(100):  # the vehicle does not move, and it was sent nothing: no disturbance to see
            out = law.compute(desired, measured)
            law.commit(out.command * sent_scale)
        return out.disturbance

    assert np.abs(run(0.0)).max() < 0.05
    assert np.abs(run(1.0)).max() > 1.0  # committing the law's own command: the clamp looks like a disturbance


def test_repulsion_acts_at_the_predicted_positions_of_active_vehicles_only() -> None:
    from swarmctl.control.adrc import AdrcController, AdrcParams
    from swarmctl.control.law import FormationLaw
    from swarmctl.control.repulsion import RepulsionParams, repulsion_velocity

    class Ahead(AdrcController):
        def predict(self, measured: np.ndarray) -> np.ndarray:
            return measured + np.array([1.0, 0.0, 0.0])  # everyone 1 m further north

    params = AdrcParams()
    repulsion = RepulsionParams()
    here = np.array([[0.0, 0.0, -5.0], [2.0, 0.0, -5.0], [4.0, 0.0, -5.0]])
    law = FormationLaw(Ahead(params, 0.05, 3), repulsion, params.u_max)
    active = np.array([True, True, False])
    out = law.compute(here, here, active)
    at = here + np.where(active[:, None], [1.0, 0.0, 0.0], 0.0)
    assert np.allclose(out.repulsion, repulsion_velocity(at, repulsion, active))
    assert not np.allclose(out.repulsion, repulsion_velocity(here, repulsion, active))
