"""The pre-flight conflict check: the plan predicted on the PX4-like model, `validate` and `fly` refusing a plan
that collides (exit 2, one line, nothing flies) unless the mission expects it, and the preview figures."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from swarmctl.mission import load_mission, parse_mission
from swarmctl.preflight import planned_mission, predict

# Fig. 11 of the paper without its expect_collisions: wedge -> column, fixed slots, no repulsion.
CONFLICT = textwrap.dedent("""\
    name: wedge-to-column-conflict
    vehicles: 4
    avoidance: paper
    repulsion: {enabled: false}
    collision_distance_m: 1.0
    spawn: {layout: row, spacing_m: 3.0}
    steps:
      - takeoff
      - formation: {shape: wedge, spacing_m: 2.5, assignment: fixed}
      - hold: {until: settled, timeout_s: 30}
      - hold: {duration_s: 3}
      - formation: {shape: column, spacing_m: 2.5, assignment: fixed}
      - hold: {until: settled, timeout_s: 30}
      - hold: {duration_s: 5}
      - land
    """)


@pytest.fixture(scope="module")
def conflict_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("preflight") / "conflict.yaml"
    path.write_text(CONFLICT)
    return path


@pytest.fixture(scope="module")
def conflict_prediction(conflict_path: Path):
    return predict(load_mission(conflict_path))


def test_the_prediction_finds_the_wedge_to_column_conflict_in_the_column_step(conflict_prediction):
    p = conflict_prediction
    assert p.outcome == "completed" and p.error is None
    assert p.conflicts and p.refused
    assert p.closest.distance_m < 1.0 and p.closest.pair == ("uav1", "uav2")
    step = p.first_conflict
    assert step is not None and step.number == 5 and step.step.kind == "formation"
    assert step.closest == p.closest
    # The transition is flown during the holds after the formation step: its window reaches the next change.
    assert step.t_start_s < p.closest.t_s < step.t_end_s
    assert p.closest.t_s > p.steps[5].t_start_s  # in the hold after it
    assert step.t_end_s == p.steps[7].t_start_s  # until the landing
    # Before the column step nothing comes close (the wedge from a row in slot order crosses no paths).
    assert all(s.closest.distance_m > 1.5 for s in p.steps[:4])


def test_the_plan_has_no_gusts_noise_drift_or_faults_but_keeps_the_mean_wind():
    mission = parse_mission(textwrap.dedent("""\
        name: windy
        vehicles: 2
        wind: {mean: [1.0, 0.5, 0.0], gust_std: 0.8}
        noise: {position_std_m: 0.1, estimator_drift_mps: 0.2}
        steps: [takeoff, {formation: {shape: row}}, land]
        faults:
          - {at_s: 5, vehicle: uav2, kind: kill}
        """))
    assert mission.faults and mission.wind.gust_std > 0 and mission.position_noise_std_m > 0
    plan = planned_mission(mission)
    assert plan.faults == () and plan.wind.gust_std == 0.0
    assert plan.position_noise_std_m == 0.0 and plan.estimator_drift_mps == 0.0
    assert plan.wind.mean == mission.wind.mean
    assert (plan.steps, plan.controller_params, plan.repulsion, plan.avoidance) == (
        mission.steps, mission.controller_params, mission.repulsion, mission.avoidance
    )
