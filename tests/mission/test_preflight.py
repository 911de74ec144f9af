"""The pre-flight conflict check: the plan predicted on the PX4-like model, `validate` and `fly` refusing a plan
that collides (exit 2, one line, nothing flies) unless the mission expects it, and the preview figures."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import pytest

from swarmctl.cli import main
from swarmctl.mission import load_mission, parse_mission
from swarmctl.mission.preflight import planned_mission, predict

ROOT = Path(__file__).resolve().parents[2]
FIG09 = ROOT / "missions" / "fig09-row-keeping.yaml"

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


def expected_path(tmp_path: Path) -> Path:
    path = tmp_path / "expected.yaml"
    path.write_text(CONFLICT.replace("avoidance: paper\n", "avoidance: paper\nexpect_collisions: true\n"))
    return path


def refuse_connecting(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Record (and stop) any attempt to open a backend: a refused flight must never get there."""
    import swarmctl.cli

    opened: list[str] = []

    def opening(backend, urls, mission):
        opened.append(backend)
        raise AssertionError("a backend was opened")

    monkeypatch.setattr(swarmctl.cli, "open_backend", opening)
    return opened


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


def test_the_prediction_is_the_fleet_s_own_separation_in_a_flight_without_randomness(
    tmp_path, conflict_path, conflict_prediction, monkeypatch
):
    """The mission has no noise, gusts or faults, so flying it on the mock swarm is the prediction itself:
    the flight's measured minimum separation is the predicted closest approach (and --no-preflight flies)."""
    summary = tmp_path / "s.json"
    code = main(["fly", str(conflict_path), "--speed", "max", "--quiet", "--no-preflight", "--summary", str(summary)])
    flown = json.loads(summary.read_text())
    assert code == 3 and flown["outcome"] == "completed"  # flew, and collided unexpectedly: exit 3
    assert flown["collisions"] >= 1
    assert flown["min_separation_m"] == pytest.approx(conflict_prediction.closest.distance_m, abs=1e-4)
    assert flown["collision_events"][0]["vehicles"] == list(conflict_prediction.closest.pair)


def test_validate_refuses_the_conflicting_mission_with_one_line_and_exit_2(conflict_path, capsys):
    code = main(["validate", str(conflict_path)])
    out, err = capsys.readouterr()
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith(f"{conflict_path}: step 5 (formation column): uav1 and uav2 predicted 0.")
    assert "closer than collision_distance_m 1" in line and "expect_collisions: true" in line
    assert "Traceback" not in err
    # stdout: the syntax line (not "ok": the plan is refused), a line per step, the verdict
    assert out.splitlines()[0].startswith(f"{conflict_path}: syntax and limits ok (wedge-to-column-conflict, 4 vehicles, 8 steps)")
    assert sum(1 for s in out.splitlines() if s.startswith("  step ")) == 8
    assert "  step 5 formation column: closest 0." in out and "conflict: step 5" in out


def test_validate_passes_the_same_conflict_when_the_mission_expects_it(tmp_path, capsys):
    code = main(["validate", str(expected_path(tmp_path))])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert err == ""
    assert "conflict: step 5 (formation column): uav1 and uav2" in out and "expected (expect_collisions: true)" in out


def test_validate_of_fig09_passes_with_a_line_per_step(capsys):
    code = main(["validate", str(FIG09)])
    out, err = capsys.readouterr()
    assert code == 0, err
    lines = out.splitlines()
    assert lines[0].startswith(f"{FIG09}: syntax and limits ok (fig09-row-keeping, 4 vehicles, 5 steps)")
    steps = load_mission(FIG09).steps
    assert len(lines) == 1 + len(steps) + 1
    for k, line in enumerate(lines[1:-1]):
        assert line.startswith(f"  step {k + 1} ") and ": closest " in line and " m (uav" in line
    assert lines[2].startswith("  step 2 formation row: closest ")
    assert lines[-1].startswith("  no conflict: closest approach ")


def test_validate_no_predict_checks_the_syntax_only(conflict_path, capsys):
    code = main(["validate", "--no-predict", str(conflict_path)])
    out, err = capsys.readouterr()
    assert code == 0 and err == ""
    assert out.strip().splitlines() == [f"{conflict_path}: ok (wedge-to-column-conflict, 4 vehicles, 8 steps)"]


def test_fly_refuses_the_conflicting_mission_before_anything_connects(tmp_path, conflict_path, monkeypatch, capsys):
    opened = refuse_connecting(monkeypatch)
    summary, log = tmp_path / "s.json", tmp_path / "log"
    code = main(["fly", str(conflict_path), "--speed", "max", "--summary", str(summary), "--log", str(log)])
    out, err = capsys.readouterr()
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{conflict_path}: step 5 (formation column): uav1 and uav2")
    assert "takeoff" not in (out + err).lower() and "connected" not in err
    assert opened == []
    assert not summary.exists() and not (log / "ticks.csv").exists()


MAVSDK = [a for k in range(4) for a in ("--connect", f"udpin://0.0.0.0:{14601 + k}")]


@pytest.mark.parametrize("extra", [["--speed", "max", "--interactive"], MAVSDK], ids=["interactive", "mavsdk"])
def test_fly_refuses_it_interactively_and_on_mavsdk_too(conflict_path, monkeypatch, capsys, extra):
    opened = refuse_connecting(monkeypatch)
    code = main(["fly", str(conflict_path), *extra])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and opened == []
    assert len(lines) == 1 and lines[0].startswith(f"{conflict_path}: step 5 (formation column): uav1 and uav2")


def test_fly_says_the_prediction_in_one_line_before_the_flight_and_predicts_once(tmp_path, monkeypatch, capsys):
    import swarmctl.mission.preflight

    calls: list[str] = []
    original = swarmctl.mission.preflight.predict

    def counting(mission, log_dir=None):
        calls.append(mission.name)
        return original(mission, log_dir)

    monkeypatch.setattr(swarmctl.mission.preflight, "predict", counting)
    log = tmp_path / "log"
    code = main(["fly", str(FIG09), "--speed", "max", "--log", str(log), "--plot"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert calls == ["fig09-row-keeping"]
    lines = err.splitlines()
    said = [k for k, line in enumerate(lines) if line.startswith("pre-flight: no conflict: closest approach ")]
    first_step = next(k for k, line in enumerate(lines) if "step 1/5 takeoff" in line)
    assert len(said) == 1 and said[0] < first_step
    assert "(uav" in lines[said[0]]


def test_fly_with_an_expected_conflict_flies(tmp_path, capsys):
    summary = tmp_path / "s.json"
    code = main(["fly", str(expected_path(tmp_path)), "--speed", "max", "--summary", str(summary)])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "pre-flight: conflict: step 5 (formation column)" in err and "expected (expect_collisions: true)" in err
    assert json.loads(summary.read_text())["collisions"] >= 1


def test_validate_plot_draws_the_predicted_flight(tmp_path, conflict_path, capsys):
    out_dir = tmp_path / "preview"
    code = main(["validate", str(conflict_path), "--plot", str(out_dir)])
    out = capsys.readouterr().out
    assert code == 2  # still refused; the figures show why
    for name in ("transitions", "trajectories", "formation"):
        png = out_dir / f"{name}.png"
        assert png.is_file() and png.stat().st_size > 1000, name
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert str(png) in out
    assert (out_dir / "ticks.csv").is_file()  # the predicted flight's log: `swarmctl plot` draws it again
    info = json.loads((out_dir / "mission.json").read_text())
    assert info["collision_distance_m"] == 1.0 and info["wind_gust_std"] == 0.0


def test_validate_plot_of_several_files_draws_each_into_its_own_directory(tmp_path, conflict_path, capsys):
    out_dir = tmp_path / "preview"
    assert main(["validate", str(FIG09), str(conflict_path), "--plot", str(out_dir)]) == 2  # the worst code
    capsys.readouterr()
    for name in ("fig09-row-keeping", "conflict"):
        assert (out_dir / name / "transitions.png").stat().st_size > 1000
        assert (out_dir / name / "ticks.csv").is_file()


def test_validate_plot_refuses_no_predict_and_bad_directories(tmp_path, capsys):
    assert main(["validate", str(FIG09), "--plot", str(tmp_path), "--no-predict"]) == 2
    assert "--plot" in capsys.readouterr().err
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["validate", str(FIG09), "--plot", str(blocker)]) == 2
    assert "is not a directory" in capsys.readouterr().err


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


def test_a_prediction_cut_short_by_its_own_conflict_is_still_refused_in_one_line(tmp_path, monkeypatch, capsys):
    """With on_separation: hold the safety policy stops the predicted flight at the conflict: still refused,
    with the one line, and the steps after it are said not to be predicted."""
    opened = refuse_connecting(monkeypatch)
    path = tmp_path / "hold.yaml"
    path.write_text(CONFLICT.replace("avoidance: paper\n", "avoidance: paper\nsafety: {on_separation: hold}\n"))
    assert main(["validate", str(path)]) == 2
    out, err = capsys.readouterr()
    assert len(err.strip().splitlines()) == 1 and "step 5 (formation column): uav1 and uav2" in err
    assert "  step 8 land: not predicted" in out
    assert main(["fly", str(path), "--speed", "max"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "step 5 (formation column)" in err and opened == []
