"""No silent collision: collisions and near misses are console lines as they happen, the result line counts
them, and a collision the mission did not expect makes the flight exit 3 (``fly``, ``fly --interactive``,
``shell``)."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

from swarmctl.cli import main

ROOT = Path(__file__).resolve().parents[2]
FIG11 = ROOT / "missions" / "fig11-wedge-to-column.yaml"

# Four vehicles, fixed slots, the paper's unplanned steps and no repulsion: wedge -> column sends the rear-left
# vehicle through the front-left one's path (the paper's Fig. 11), with every other default.
CROSSING = """\
name: crossing
vehicles: 4
avoidance: paper
repulsion: {enabled: false}
spawn: {layout: row, spacing_m: 3.0}
steps:
  - takeoff
  - formation: {shape: wedge, spacing_m: 2.5}
  - hold: {until: settled, timeout_s: 30}
  - formation: {shape: column, spacing_m: 2.5}
  - hold: {until: settled, timeout_s: 30}
  - land
"""
LINE = re.compile(r"^\[ *(\d+\.\d\d) s\] (collision|near miss): (uav\d) and (uav\d) (\d+\.\d\d) m apart$")


def fly(tmp_path: Path, text: str, *extra: str) -> tuple[int, dict]:
    mission = tmp_path / "mission.yaml"
    mission.write_text(text)
    summary = tmp_path / "summary.json"
    # The pre-flight check would refuse these colliding missions before takeoff; these tests are about flight.
    code = main(["fly", str(mission), "--backend", "mock", "--speed", "max", "--no-preflight", "--summary", str(summary), *extra])
    return code, json.loads(summary.read_text())


def shown(lines: list[str], kind: str) -> list[tuple[float, str, str, float]]:
    """The console lines of one kind: (time, vehicle, vehicle, distance)."""
    found = [LINE.match(line) for line in lines]
    return [(float(m[1]), m[3], m[4], float(m[5])) for m in found if m and m[2] == kind]


def test_an_unexpected_collision_is_shown_as_it_happens_and_exits_3(tmp_path, capsys):
    code, summary = fly(tmp_path, CROSSING)
    lines = capsys.readouterr().err.splitlines()
    assert code == 3
    assert summary["outcome"] == "completed" and summary["all_landed"] is True  # it flew: only the vehicles met
    assert summary["exit_code"] == 3 and summary["unexpected_collisions"] == summary["collisions"] >= 1
    collisions = shown(lines, "collision")
    assert [(t, a, b) for t, a, b, _ in collisions] == [
        (e["t_s"], *e["vehicles"]) for e in summary["collision_events"]
    ]
    # shown during the flight, between the step lines, not at its end
    first = next(i for i, line in enumerate(lines) if LINE.match(line) and "collision:" in line)
    column = next(i for i, line in enumerate(lines) if "step 4/6 column formation" in line)
    land = next(i for i, line in enumerate(lines) if "step 6/6 land" in line)
    assert column < first < land
    # the distance shown is the one at that tick; the summary has the closest while it lasted
    for (_, _, _, distance), event in zip(collisions, summary["collision_events"]):
        assert event["distance_m"] <= distance < summary["collision_distance_m"]
    result = lines[-1]
    assert result.startswith("crossing: completed") and f"collisions {summary['collisions']} (unexpected: exit 3)" in result
    assert f"near misses {summary['near_misses']}" in result


def test_near_misses_are_shown_and_summarised(tmp_path, capsys):
    code, summary = fly(tmp_path, CROSSING)
    lines = capsys.readouterr().err.splitlines()
    assert code == 3
    assert summary["near_miss_m"] == 1.5
    near = shown(lines, "near miss")
    assert near, "the vehicles crossing the column pass near one another"
    assert all(summary["collision_distance_m"] <= d <= summary["near_miss_m"] for *_, d in near)  # d rounded
    # every near miss of the summary was shown when it began; a near miss that went on to collide was shown
    # then, and is counted as the collision only
    assert {(e["t_s"], *e["vehicles"]) for e in summary["near_miss_events"]} <= {(t, a, b) for t, a, b, _ in near}
    collided = {tuple(e["vehicles"]) for e in summary["collision_events"]}
    assert all(tuple(e["vehicles"]) not in collided for e in summary["near_miss_events"])
    assert summary["near_misses"] == len(summary["near_miss_events"]) >= 1
    for event in summary["near_miss_events"]:
        assert summary["collision_distance_m"] <= event["distance_m"] < summary["near_miss_m"]


def test_expected_collisions_do_not_fail_the_flight(tmp_path, capsys):
    code, summary = fly(tmp_path, CROSSING.replace("avoidance: paper\n", "avoidance: paper\nexpect_collisions: true\n"))
    lines = capsys.readouterr().err.splitlines()
    assert code == 0
    assert summary["collisions"] >= 1 and summary["unexpected_collisions"] == 0 and summary["exit_code"] == 0
    assert shown(lines, "collision")
    assert f"collisions {summary['collisions']} (expected)" in lines[-1]


def test_the_shipped_fig11_collides_as_expected_and_says_so(tmp_path, capsys):
    summary_path = tmp_path / "s.json"
    code = main(["fly", str(FIG11), "--backend", "mock", "--speed", "max", "--summary", str(summary_path)])
    lines = capsys.readouterr().err.splitlines()
    summary = json.loads(summary_path.read_text())
    assert code == 0
    assert [(a, b) for _, a, b, _ in shown(lines, "collision")] == [tuple(e["vehicles"]) for e in summary["collision_events"]]
    assert summary["collisions"] >= 1
    assert "(expected)" in lines[-1]


def test_quiet_shows_no_line_but_still_exits_3(tmp_path, capsys):
    code, summary = fly(tmp_path, CROSSING, "--quiet")
    captured = capsys.readouterr()
    assert code == 3 and summary["collisions"] >= 1
    assert captured.err == "" and captured.out == ""


def test_a_collision_that_aborts_the_flight_exits_3_not_1(tmp_path, capsys):
    code, summary = fly(tmp_path, CROSSING.replace("steps:", "safety: {on_separation: hold}\nsteps:", 1))
    lines = capsys.readouterr().err.splitlines()
    assert code == 3
    assert summary["outcome"] == "aborted" and summary["exit_code"] == 3
    assert "(unexpected: exit 3)" in next(line for line in lines if line.startswith("crossing: aborted"))


def test_bad_input_keeps_exit_2(tmp_path, capsys):
    mission = tmp_path / "bad.yaml"
    mission.write_text(CROSSING.replace("steps:", "safety: {near_miss_m: 0.5}\nsteps:", 1))
    code = main(["fly", str(mission), "--backend", "mock", "--speed", "max", "--no-preflight"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err == [(f"swarmctl: {mission}:6: safety.near_miss_m: 0.5 m is not above the collision distance (1 m); "
                    "allowed: a distance > collision_distance_m (1 m) and <= 100")]


@pytest.mark.parametrize("expect, code", [(False, 3), (True, 0)])
def test_fly_interactive_exits_3_on_an_unexpected_collision(tmp_path, monkeypatch, capsys, expect, code):
    mission = tmp_path / "crossing.yaml"
    mission.write_text(CROSSING + ("expect_collisions: true\n" if expect else ""))
    script = tmp_path / "script.txt"
    script.write_text("wait mission timeout 300\n")
    with open(script) as stdin:
        monkeypatch.setattr(sys, "stdin", stdin)
        got = main(["fly", str(mission), "--interactive", "--backend", "mock", "--speed", "max", "--no-preflight"])
    lines = capsys.readouterr().out.splitlines()
    assert got == code
    collisions = shown(lines, "collision")
    assert collisions
    done = next(i for i, line in enumerate(lines) if "mission crossing: completed" in line)
    assert lines.index(next(line for line in lines if LINE.match(line) and "collision:" in line)) < done
    assert ("(unexpected: exit 3)" if not expect else "(expected)") in lines[-1]


BY_HAND = (
    "avoidance paper\nrepulsion off\ntakeoff\nformation wedge spacing 2.5\nwait settled\n"
    "formation column spacing 2.5\nwait settled\nland\n"
)


def test_a_shell_session_whose_vehicles_collide_exits_3(tmp_path, monkeypatch, capsys):
    script = tmp_path / "script.txt"
    script.write_text(BY_HAND)
    summary_path = tmp_path / "s.json"
    with open(script) as stdin:
        monkeypatch.setattr(sys, "stdin", stdin)
        code = main(["shell", "--backend", "mock", "--vehicles", "4", "--speed", "max", "--summary", str(summary_path)])
    lines = capsys.readouterr().out.splitlines()
    summary = json.loads(summary_path.read_text())
    assert code == 3
    assert summary["outcome"] == "completed" and summary["collisions"] >= 1 and summary["exit_code"] == 3
    assert [(t, a, b) for t, a, b, _ in shown(lines, "collision")] == [
        (e["t_s"], *e["vehicles"]) for e in summary["collision_events"]
    ]
    assert "(unexpected: exit 3)" in lines[-1]


def test_a_shell_run_of_a_mission_that_expects_its_collision_does_not_fail_the_session(tmp_path, monkeypatch, capsys):
    mission = tmp_path / "crossing.yaml"
    mission.write_text(CROSSING + "expect_collisions: true\n")
    script = tmp_path / "script.txt"
    script.write_text(f"avoidance paper\nrepulsion off\nrun {mission}\n")
    with open(script) as stdin:
        monkeypatch.setattr(sys, "stdin", stdin)
        code = main(["shell", "--backend", "mock", "--vehicles", "4", "--speed", "max"])
    lines = capsys.readouterr().out.splitlines()
    assert shown(lines, "collision")
    assert code == 0
    assert "(expected)" in lines[-1]


def test_fleet_settings_refuse_a_near_miss_distance_within_the_collision_distance():
    from swarmctl.errors import ConfigError
    from swarmctl.fleet import FleetSettings

    with pytest.raises(ConfigError, match="near_miss_m must be above the collision distance"):
        FleetSettings(collision_distance_m=1.0, near_miss_m=1.0)
    assert FleetSettings(collision_distance_m=1.0, near_miss_m=1.2).near_miss_m == 1.2


def test_the_same_session_with_planned_avoidance_does_not_collide(tmp_path, monkeypatch, capsys):
    """The shell flies planned avoidance unless told otherwise: the crossing typed by hand is planned clear."""
    script = tmp_path / "script.txt"
    script.write_text(BY_HAND.replace("avoidance paper\n", "") + "status\n")
    summary_path = tmp_path / "s.json"
    with open(script) as stdin:
        monkeypatch.setattr(sys, "stdin", stdin)
        code = main(["shell", "--backend", "mock", "--vehicles", "4", "--speed", "max", "--summary", str(summary_path)])
    out = capsys.readouterr().out
    summary = json.loads(summary_path.read_text())
    assert code == 0 and summary["collisions"] == 0 and summary["min_separation_m"] >= 1.5
    assert "planned transition" in out and "avoidance planned" in out
