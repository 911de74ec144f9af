"""The paper's experiments in closed loop: the verdicts of Fig. 7, 9, 10, 11 and 12."""

from __future__ import annotations

import numpy as np
import pytest

from swarmctl.control.repulsion import COLLISION_DISTANCE_M
from swarmctl.errors import ConfigError
from swarmctl.study.experiments import SCENARIOS, main, run_scenario


@pytest.mark.parametrize("rate", [20.0, 50.0])
def test_fig10_triangle_to_wedge_without_repulsion_does_not_collide(rate: float) -> None:
    r = run_scenario("fig10_triangle_to_wedge", rate_hz=rate)
    assert r.collisions == 0 and r.min_separation_m >= COLLISION_DISTANCE_M
    assert r.reached


@pytest.mark.parametrize("rate", [20.0, 50.0])
def test_fig11_wedge_to_column_fixed_without_repulsion_collides(rate: float) -> None:
    r = run_scenario("fig11_wedge_to_column", rate_hz=rate)
    assert r.collided_pairs == ((0, 1),)  # the rear-left UAV flies through the front-left one
    assert r.min_separation_m < COLLISION_DISTANCE_M


@pytest.mark.parametrize("kind", ["adrc", "p"])
@pytest.mark.parametrize("rate", [20.0, 50.0])
def test_fig12_same_with_repulsion_no_collision_and_everyone_reaches_its_slot(kind: str, rate: float) -> None:
    r = run_scenario("fig12_wedge_to_column_repulsion", controller_kind=kind, rate_hz=rate)
    assert r.collisions == 0 and r.min_separation_m >= COLLISION_DISTANCE_M
    assert r.reached and r.final_error_m <= 0.1


def test_fig7_step_response_small_overshoot_and_settles() -> None:
    r = run_scenario("fig7_step")
    assert r.overshoot < 0.05
    assert r.settling_time_s < 6.0
    assert r.final_error_m < 0.01


def test_fig9_wind_adrc_keeps_the_row_p_does_not() -> None:
    adrc = run_scenario("fig9_row_wind", "adrc")
    p = run_scenario("fig9_row_wind", "p")
    assert adrc.final_error_m < 0.01
    assert p.final_error_m == pytest.approx(1.0, rel=0.05)  # d/kp with kp = 1
    calm = run_scenario("fig9_row", seed=3)
    assert calm.reached and calm.collisions == 0


def test_result_series_shapes_and_determinism() -> None:
    a = run_scenario("fig9_row_wind", seed=5)
    b = run_scenario("fig9_row_wind", seed=5)
    c = run_scenario("fig9_row_wind", seed=6)
    steps = len(a.t)
    assert a.positions.shape == a.desired.shape == a.commands.shape == (steps, 4, 3)
    assert np.array_equal(a.positions, b.positions)
    assert not np.array_equal(a.positions[0], c.positions[0])
    assert (np.abs(a.commands[:, :, :2]) <= 3.0 + 1e-12).all()


def test_unknown_scenario_and_bad_rate() -> None:
    with pytest.raises(ConfigError, match="scenario"):
        run_scenario("fig99")
    with pytest.raises(ConfigError, match="rate_hz"):
        run_scenario("fig7_step", rate_hz=0.0)


def test_main_prints_the_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--controller", "p", "--scenario", "fig11_wedge_to_column", "--scenario", "fig7_step"]) == 0
    out = capsys.readouterr().out
    assert "fig11_wedge_to_column" in out and "fig7_step" in out and "1 (0-1)" in out
    assert set(SCENARIOS) >= {"fig10_triangle_to_wedge", "fig12_wedge_to_column_repulsion"}
