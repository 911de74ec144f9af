"""Planned avoidance, the default, end to end on the mock swarm: the cases that collided with the paper's method
fly clean, the paper's method stays exactly available, and a planned step settles only once it has arrived."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from swarmctl.cli import main

ROOT = Path(__file__).resolve().parents[2]


def mission_text(name: str, vehicles: int, formations: list[str], header: str = "") -> str:
    steps = ["takeoff"]
    for formation in formations:
        steps += [f"formation: {formation}", "hold: {until: settled, timeout_s: 40}"]
    steps.append("land")
    body = "".join(f"  - {s}\n" for s in steps)
    return f"name: {name}\nvehicles: {vehicles}\n{header}steps:\n{body}"


def fly(tmp_path: Path, text: str) -> tuple[int, dict]:
    path = tmp_path / "m.yaml"
    path.write_text(text)
    summary = tmp_path / "s.json"
    code = main(["fly", str(path), "--speed", "max", "--quiet", "--summary", str(summary), "--no-preflight"])
    return code, json.loads(summary.read_text())


# The cases where the paper's method (eq. 17-19 on unplanned steps) brings vehicles closer than the collision
# distance with every other setting at its default.
CASES = {
    "grid4": (4, ["{shape: grid}", "{shape: row}"]),
    "circle-grid-wedge8": (8, ["{shape: circle}", "{shape: grid}", "{shape: wedge, heading_deg: 90}"]),
    "circle-grid-wedge12": (12, ["{shape: circle}", "{shape: grid}", "{shape: wedge, heading_deg: 90}"]),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_every_default_flies_clean_where_the_paper_method_collides(tmp_path: Path, case: str) -> None:
    vehicles, formations = CASES[case]
    code, planned = fly(tmp_path, mission_text(case, vehicles, formations))
    assert code == 0, planned.get("error")
    assert planned["collisions"] == 0
    assert planned["min_separation_m"] >= 1.5  # well outside the collision distance, not just outside it
    steps = [s for s in planned["steps"] if s["kind"] == "formation"]
    assert all(s["t_settled_s"] is not None for s in steps)

    _, paper = fly(tmp_path, mission_text(case, vehicles, formations, header="avoidance: paper\n"))
    assert paper["collisions"] >= 1  # what the paper's method does not guarantee
    assert paper["min_separation_m"] < planned["min_separation_m"]


def test_a_row_with_the_optimal_assignment_flies_clean(tmp_path: Path) -> None:
    code, summary = fly(tmp_path, mission_text("row6", 6, ["{shape: row, assignment: optimal}", "{shape: column}"]))
    assert code == 0 and summary["collisions"] == 0 and summary["min_separation_m"] >= 1.5


def test_the_paper_missions_keep_the_paper_verdicts(tmp_path: Path) -> None:
    """avoidance: paper is the paper's method exactly: fig11 still collides, between the same pair, fig12 not."""
    summary = tmp_path / "s.json"
    main(["fly", str(ROOT / "missions" / "fig11-wedge-to-column.yaml"), "--speed", "max", "--quiet",
          "--summary", str(summary), "--no-preflight"])
    fig11 = json.loads(summary.read_text())
    assert [e["vehicles"] for e in fig11["collision_events"]] == [["uav1", "uav2"]]
    assert not any(e["kind"] == "plan" for e in fig11["events"])
    main(["fly", str(ROOT / "missions" / "fig12-wedge-to-column-repulsion.yaml"), "--speed", "max", "--quiet",
          "--summary", str(summary), "--no-preflight"])
    assert json.loads(summary.read_text())["collisions"] == 0


def test_a_planned_step_settles_only_after_it_has_arrived(tmp_path: Path) -> None:
    """The slot error is judged against the slots, not the plan's moving points: a formation 12 m away cannot
    be called settled while its vehicles are still on their way."""
    code, summary = fly(tmp_path, mission_text("far", 4, ["{shape: row}", "{shape: column, heading_deg: 0}"])
                        .replace("steps:\n", "leader: [0, 0]\nsteps:\n"))
    assert code == 0
    plans = [e for e in summary["events"] if e["kind"] == "plan"]
    assert len(plans) == 2, plans
    durations = [float(e["text"].split(": ")[1].split(" s")[0]) for e in plans]
    steps = [s for s in summary["steps"] if s["kind"] == "formation"]
    for step, duration in zip(steps, durations):
        assert step["settle_time_s"] >= duration - 1.0  # within the settle tolerance of the end, at the earliest


def test_a_conflicting_fixed_assignment_is_planned_over_an_altitude_layer(tmp_path: Path) -> None:
    """The fig11 transformation (a fixed assignment whose lines cross) with planned avoidance: the plan sends
    one of the crossing vehicles over on a layer, and nobody comes close."""
    text = mission_text(
        "fixed-cross", 4,
        ["{shape: wedge, spacing_m: 2.5, assignment: fixed}", "{shape: column, spacing_m: 2.5, assignment: fixed}"],
        header="repulsion: {enabled: false}\nspawn: {layout: row, spacing_m: 3.0}\n",
    )
    code, summary = fly(tmp_path, text)
    assert code == 0 and summary["collisions"] == 0
    assert summary["min_separation_m"] >= 1.5
    assert any("cross higher" in e["text"] for e in summary["events"] if e["kind"] == "plan")


def test_the_pre_flight_check_passes_the_planned_case_and_refuses_the_paper_one(tmp_path: Path, capsys) -> None:
    vehicles, formations = CASES["grid4"]
    planned, paper = tmp_path / "planned.yaml", tmp_path / "paper.yaml"
    planned.write_text(mission_text("grid4", vehicles, formations))
    paper.write_text(mission_text("grid4", vehicles, formations, header="avoidance: paper\n"))
    assert main(["validate", str(planned)]) == 0
    assert main(["validate", str(paper)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"{paper}: step ") and "closer than collision_distance_m" in err[0]


def test_a_transition_past_a_lost_vehicle_keeps_clear_of_it(tmp_path: Path) -> None:
    """uav3's link drops while a column holds; the row for the three left is planned around where uav3 was last
    seen (the formation is shifted clear of it, a line through it would go over it), and nobody comes near."""
    text = (
        "name: lost-in-the-way\nvehicles: 4\nspawn: {layout: column, spacing_m: 3.0}\n"
        "safety: {on_vehicle_lost: continue}\n"
        "faults:\n  - {at_s: 12, vehicle: 3, kind: drop_link}\n"
        "steps:\n  - takeoff\n  - formation: {shape: column}\n  - hold: {duration_s: 10}\n"
        "  - formation: {shape: row}\n  - hold: {until: settled, timeout_s: 40}\n  - land\n"
    )
    _code, summary = fly(tmp_path, text)
    assert summary["collisions"] == 0, summary["collision_events"]
    assert summary["min_separation_m"] >= 1.5  # the lost vehicle counts, where it is dead-reckoned to be
    assert any(i["kind"] in ("link_lost", "telemetry_stale") and i["vehicles"] == ["uav3"] for i in summary["incidents"])
    assert len([e for e in summary["events"] if e["kind"] == "plan"]) == 2
    row = [s for s in summary["steps"] if s["kind"] == "formation"][1]
    assert row["t_settled_s"] is not None


def test_a_tight_formation_is_spread_before_px4_lands_it(tmp_path: Path) -> None:
    """PX4's Land mode flies the last metres, each vehicle on its own: a formation 1.5 m apart (the closest avoidance planned
    holds) is widened to
    the collision distance + 1 m first, in gusts, and nobody touches on the way down."""
    text = mission_text("tight-landing", 6, ["{shape: row, spacing_m: 1.5}"],
                        header="wind: {mean: [0.3, -0.3, 0], gust_std: 0.2, gust_tau_s: 2}\nseed: 5\n")
    code, summary = fly(tmp_path, text)
    assert code == 0 and summary["collisions"] == 0
    spread = [e["text"] for e in summary["events"] if e["kind"] == "spread"]
    assert spread and "to 2 m or more" in spread[0]
    assert summary["all_landed"] is True


def test_a_formation_with_room_to_land_is_not_spread(tmp_path: Path) -> None:
    code, summary = fly(tmp_path, mission_text("roomy", 4, ["{shape: row, spacing_m: 2.5}"]))
    assert code == 0 and not [e for e in summary["events"] if e["kind"] == "spread"]
