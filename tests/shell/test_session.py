"""Shell sessions against the mock swarm in simulated time: scripts, errors, end of input, abort, missions."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import math
import re
import subprocess
import sys
from collections.abc import Awaitable, Callable
from pathlib import Path

import numpy as np
import pytest

from swarmctl.cli import main
from swarmctl.clock import now
from swarmctl.control.formation import formation_offsets
from swarmctl.errors import SwarmError
from swarmctl.fleet.target import LEADER_ACCEL_MPS2
from swarmctl.mission.replay import MissionRun, build_fleet
from swarmctl.shell import ListSource, Shell, run_session, shell_mission
from swarmctl.vehicles.base import FlightMode
from swarmctl.vehicles.mock import mock_swarm_for

ROOT = Path(__file__).resolve().parents[2]
FIG12 = ROOT / "missions" / "fig12-wedge-to-column-repulsion.yaml"

SCRIPT = (
    "takeoff\nformation wedge\nwait settled\nformation column assign optimal\nwait settled\n"
    "move 10 0 speed 2\nwait settled\nstatus\nland\n"
)


def session(run_sim, lines: list[str], n: int = 4) -> tuple[int, list[str], MissionRun]:
    """Run a scripted session in simulated time; returns the exit code, the output lines and the run."""
    out: list[str] = []
    holder: list[MissionRun] = []

    async def go() -> int:
        mission = shell_mission(n)
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            holder.append(run)
            return await run_session(run, ListSource(lines), out.append, handle_signals=False)

    code = run_sim(go())
    return code, out, holder[0]


async def until(condition: Callable[[], bool], timeout_s: float = 120.0) -> None:
    deadline = now() + timeout_s
    while not condition():
        assert now() < deadline, "condition not met in simulated time"
        await asyncio.sleep(0.05)


def with_shell(run_sim, body: Callable[[Shell, list[str]], Awaitable[None]], background: bool = True) -> MissionRun:
    """Run ``body`` with a connected shell on 4 mock vehicles; the swarm is secured afterwards."""
    holder: list[MissionRun] = []

    async def go() -> None:
        mission = shell_mission(4)
        async with mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            holder.append(run)
            out: list[str] = []
            shell = Shell(run, out.append, background=background)
            await run.start()
            try:
                await body(shell, out)
            finally:
                await shell.close()
                await run.fleet.secure("land")
                run.final_telemetry = [v.telemetry for v in run.fleet.vehicles]

    run_sim(go())
    return holder[0]


# --------------------------------------------------------------------------------------------------- through a pipe


def test_scripted_session_through_a_pipe(tmp_path):
    summary_path = tmp_path / "summary.json"
    log = tmp_path / "log"
    proc = subprocess.run(
        [sys.executable, "-m", "swarmctl", "shell", "--backend", "mock", "--vehicles", "4", "--speed", "max",
         "--summary", str(summary_path), "--log", str(log)],
        input=SCRIPT, capture_output=True, text=True, cwd=ROOT, timeout=120, check=False,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    out = proc.stdout
    # every command echoed with its line number, in order
    echoed = [m.group(1) for m in re.finditer(r"^swarm:\d+> (.*)$", out, re.MULTILINE)]
    assert echoed == SCRIPT.strip().splitlines()
    assert "uav4" in out and "settled yes" in out  # the status table after the move
    summary = json.loads(summary_path.read_text())
    assert summary["outcome"] == "completed" and summary["error"] is None
    assert summary["all_landed"] is True and summary["collisions"] == 0
    assert summary["min_separation_m"] > summary["collision_distance_m"]
    formations = [s for s in summary["steps"] if s["kind"] == "formation"]
    assert [s["formation"] for s in formations] == ["wedge", "column"]
    assert all(s["t_settled_s"] is not None for s in formations)
    # each `wait settled` is a hold step named after its script line, and each one settled
    holds = [s for s in summary["steps"] if s["kind"] == "hold"]
    assert [s["name"].split(":")[0] for s in holds] == ["3", "5", "7"]
    assert all(s["t_settled_s"] is not None for s in holds)
    assert [s["kind"] for s in summary["steps"]] == [
        "takeoff", "formation", "hold", "formation", "hold", "move", "hold", "land"
    ]
    # the formation-changing commands are in the flight log with their times, in order
    events = (log / "events.csv").read_text().splitlines()
    commands = [line for line in events if ",command," in line]
    assert [c.split(",", 3)[3] for c in commands][:4] == [
        "takeoff 5", "formation wedge spacing 3 heading 0 assign optimal",
        "formation column spacing 3 heading 0 assign optimal", "move 10 0 speed 2",
    ]
    times = [float(c.split(",")[0]) for c in commands]
    assert times == sorted(times) and times[1] > times[0]
    ticks = (log / "ticks.csv").read_text().count("\n") - 1
    assert ticks == summary["loop"]["ticks"] * 4


def test_bad_lines_report_their_number_and_the_session_goes_on(run_sim):
    lines = [
        "takeof", "move 5 0", "takeoff", "formation wege", "formation row spacing -2", "# a comment",
        "formation wedge", "spacing 0.5", "wait settled", "land",
    ]
    code, out, run = session(run_sim, lines)
    assert code == 0
    errors = [line for line in out if line.startswith("line ")]
    assert errors == [
        "line 1: 'takeof' is not a command (did you mean 'takeoff'?); type help for the list",
        "line 2: move: not flying: takeoff first",
        ("line 4: formation: 'wege' is not a formation (did you mean 'wedge'?); shapes: row, column, triangle, "
        "wedge, circle, grid"),
        "line 5: formation: spacing -2 is not allowed; allowed: > 0 m and <= 100 m",
        ("line 8: spacing: spacing 0.5 m puts neighbouring slots within the collision distance (1 m); "
        "allowed: > 1 m"),
    ]
    summary = run.summary()
    assert summary["all_landed"] is True
    wedge = [s for s in summary["steps"] if s["kind"] == "formation"]
    assert len(wedge) == 1 and wedge[0]["t_settled_s"] is not None


def test_planned_avoidance_refuses_a_formation_it_cannot_hold_and_paper_flies_it(run_sim):
    lines = [
        "takeoff", "formation row spacing 1.2", "formation row spacing 2", "spacing 1.4", "avoidance paper",
        "spacing 1.2", "wait settled", "avoidance planned", "spacing 2", "avoidance planned", "wait settled", "land",
    ]
    code, out, run = session(run_sim, lines)
    assert code == 0
    errors = [line for line in out if line.startswith("line ")]
    tight = "within 0.5 m of the collision distance (1 m): avoidance planned does not hold a formation that tight"
    assert [e.split(":")[0] for e in errors] == ["line 2", "line 4", "line 8"]
    assert all(tight in e for e in errors)
    assert errors[0].startswith("line 2: formation: spacing 1.2 m: closest slots 1.2 m apart")
    assert errors[0].endswith("allowed: >= 1.5 m under avoidance planned, or avoidance paper first")
    assert errors[2].startswith("line 8: avoidance: cannot switch to avoidance planned: closest slots 1.2 m apart")
    summary = run.summary()
    assert summary["all_landed"] is True and summary["collisions"] == 0
    commands = [e["text"] for e in run.fleet.log.events if e["kind"] == "command"]
    # the refused lines changed nothing
    assert [c.split(" heading")[0] for c in commands if c.startswith(("formation", "avoidance"))] == [
        "formation row spacing 2", "avoidance paper", "formation row spacing 1.2", "formation row spacing 2",
        "avoidance planned",
    ]
    assert run.fleet.avoidance == "planned"


def test_end_of_input_while_flying_lands_and_exits_0(run_sim):
    code, out, run = session(run_sim, ["takeoff", "formation row"])
    assert code == 0
    assert "end of input: landing every vehicle" in out
    summary = run.summary()
    assert summary["outcome"] == "completed" and summary["all_landed"] is True
    assert all(not t.armed and t.landed for t in run.final_telemetry)
    kinds = [e["kind"] for e in run.fleet.log.events]
    assert kinds.index("end") < kinds.index("secure")


def test_move_before_formation_and_takeoff_twice_are_refused(run_sim):
    code, out, _run = session(run_sim, ["takeoff", "move 3 0", "altitude 8", "takeoff", "wait settled", "land"])
    assert code == 0
    assert "line 2: move: no formation yet: give one first (formation SHAPE)" in out
    assert "line 3: altitude: no formation yet: give one first (formation SHAPE)" in out
    assert "line 4: takeoff: already flying" in out
    assert "line 5: wait: no formation yet: give one first (formation SHAPE)" in out


def test_spacing_heading_and_repulsion_reissue_with_the_rest_kept(run_sim):
    async def body(shell: Shell, out: list[str]) -> None:
        for line in ("takeoff 4", "formation wedge spacing 3.5 assign optimal", "spacing 4", "heading 90"):
            await shell.handle_line(line, "line")
        target = shell.fleet.target
        assert target.shape == "wedge" and target.heading_deg == 90.0 and target.altitude_m == 4.0
        np.testing.assert_allclose(target.offsets, formation_offsets("wedge", 4, 4.0))
        assert shell.formation.assignment == "optimal"
        before = shell.fleet.law.repulsion
        await shell.handle_line("repulsion off", "line")
        await shell.handle_line("repulsion gain 2", "line")
        after = shell.fleet.law.repulsion
        assert (after.enabled, after.gain, after.safe_distance_m) == (False, 2.0, before.safe_distance_m)
        await shell.handle_line("log off", "line")
        assert shell.fleet.log.enabled is False

    run = with_shell(run_sim, body, background=False)
    commands = [e["text"] for e in run.fleet.log.events if e["kind"] == "command"]
    assert commands == [
        "takeoff 4", "formation wedge spacing 3.5 heading 0 assign optimal",
        "formation wedge spacing 4 heading 0 assign optimal", "formation wedge spacing 4 heading 90 assign optimal",
        "repulsion off", "repulsion gain 2", "log off",
    ]


def test_hold_brakes_the_leader_to_rest_and_the_prompt_stays_free(run_sim):
    async def body(shell: Shell, out: list[str]) -> None:
        await shell.handle_line("takeoff", "error")
        await until(lambda: shell.state == "flying")
        await shell.handle_line("formation row", "error")
        await shell.handle_line("move 40 0 speed 2", "error")
        await asyncio.sleep(0.1)
        assert shell.fleet.target.moving  # the move runs as a task: handle_line returned at once
        await asyncio.sleep(6.0)
        assert shell.fleet.target.leader_speed_mps == pytest.approx(2.0)
        at_hold = shell.fleet.target.leader.copy()
        await shell.handle_line("hold", "error")
        # From 2 m/s the leader brakes to rest within v**2 / (2*a) = 4 m, straight on along its path.
        rest = shell.fleet.target.rest_point()
        assert rest[0] - at_hold[0] == pytest.approx(2.0**2 / (2 * LEADER_ACCEL_MPS2), abs=0.15)
        assert rest[1] == at_hold[1] == 0.0
        assert any("the leader stops at" in line for line in out)
        await asyncio.sleep(4.5)
        assert not shell.fleet.target.moving and shell.fleet.target.leader_speed_mps == 0.0
        stopped = shell.fleet.target.leader.copy()
        np.testing.assert_allclose(stopped[:2], rest, atol=1e-9)
        await asyncio.sleep(3.0)
        np.testing.assert_array_equal(shell.fleet.target.leader, stopped)
        await shell.handle_line("quit --leave-flying", "error")
        assert shell.quit_request is not None

    with_shell(run_sim, body)


def test_abort_lands_every_vehicle_at_once(run_sim):
    code, out, run = session(run_sim, ["takeoff", "formation wedge", "sleep 2", "abort", "status", "formation row"])
    assert code == 0
    assert "abort: every vehicle lands now" in out and "landed" in out
    assert "line 6: formation: not flying: takeoff first" in out
    assert run.summary()["all_landed"] is True
    kinds = [e["kind"] for e in run.fleet.log.events]
    assert "secure" in kinds and kinds.index("abort") < kinds.index("secure")


def test_quit_leave_flying_leaves_a_holding_swarm_in_hold(run_sim):
    code, out, run = session(run_sim, ["takeoff", "formation wedge", "wait settled", "quit --leave-flying"])
    assert code == 0
    assert any(line.startswith("warning: leaving 4 vehicles flying in HOLD") for line in out)
    assert all(t.armed and not t.landed and t.flight_mode is FlightMode.HOLD for t in run.final_telemetry)


def test_quit_lands_first(run_sim):
    code, out, run = session(run_sim, ["takeoff", "quit", "status"])
    assert code == 0 and run.summary()["all_landed"] is True
    assert not any(line.startswith("swarm:3>") for line in out)  # nothing is read after quit


def test_the_overruns_of_every_flight_of_a_session_are_counted(run_sim, monkeypatch):
    from swarmctl.clock import Ticker
    from swarmctl.fleet import loop

    class MissingEveryTenth(Ticker):  # as a loaded machine would: each flight's ticker counts from 0
        async def tick(self) -> float:
            deadline = await super().tick()
            if self.ticks % 10 == 0:
                self.overruns += 1
            return deadline

    monkeypatch.setattr(loop, "Ticker", MissingEveryTenth)
    flight = ["takeoff", "formation row", "sleep 5", "land"]
    _code, _out, run = session(run_sim, [*flight, *flight])
    stats = run.fleet.stats
    assert stats.late == stats.overruns > 0 and stats.overruns >= stats.ticks // 10 - 2  # both flights' count
    assert run.summary()["loop"]["overruns"] == stats.overruns


def test_a_second_takeoff_after_landing_flies_again(run_sim):
    code, _out, run = session(run_sim, ["takeoff", "land", "takeoff", "formation row", "wait settled", "land"])
    assert code == 0
    summary = run.summary()
    assert [s["kind"] for s in summary["steps"]].count("takeoff") == 2
    assert summary["all_landed"] is True and summary["steps"][-2]["t_settled_s"] is not None


# --------------------------------------------------------------------------------------------------- missions


def test_run_mission_from_the_shell_skips_its_takeoff_when_flying(run_sim):
    code, out, run = session(run_sim, ["takeoff", f"run {FIG12}", "status"])
    assert code == 0
    assert "mission fig12-wedge-to-column-repulsion: already flying, step 1 (takeoff) skipped" in out
    assert "mission fig12-wedge-to-column-repulsion: completed (8 steps)" in out
    summary = run.summary()
    formations = [s for s in summary["steps"] if s["kind"] == "formation"]
    assert [s["formation"] for s in formations] == ["wedge", "column"]
    assert all(s["t_settled_s"] is not None for s in formations)
    assert summary["collisions"] == 0 and summary["all_landed"] is True
    assert summary["outcome"] == "completed"


def test_run_refuses_a_mission_for_another_swarm_size(run_sim, tmp_path):
    other = tmp_path / "six.yaml"
    other.write_text("name: six\nvehicles: 6\nsteps:\n  - takeoff\n  - land\n")
    _code, out, _run = session(run_sim, [f"run {other}", f"run {tmp_path / 'missing.yaml'}"])
    assert f"line 1: run: {other} flies 6 vehicles; this swarm has 4" in out
    assert any(line.startswith("line 2: run: ") and "cannot read mission file" in line for line in out)


def test_pause_stops_the_mission_after_its_step_and_resume_goes_on(run_sim):
    async def body(shell: Shell, out: list[str]) -> None:
        await shell.handle_line("pause", "error")
        assert out[-1] == "error: pause: no mission is running (run MISSION starts one)"
        await shell.handle_line(f"run {FIG12}", "error")
        await until(lambda: shell.formation is not None)  # the mission's first formation step has begun
        await shell.handle_line("pause", "error")
        await until(lambda: "paused before step" in out[-1], timeout_s=60)
        steps = len(shell.run.steps)
        await asyncio.sleep(20.0)
        assert len(shell.run.steps) == steps and shell.mission_running  # no step begun while paused
        await shell.handle_line("wait settled timeout 30", "error")  # allowed while paused
        await shell.handle_line("resume", "error")
        await until(lambda: not shell.mission_running, timeout_s=200)
        assert shell.state == "ground"

    run = with_shell(run_sim, body)
    assert [s.kind for s in run.steps].count("formation") == 2
    assert run.steps[-1].kind == "land"
    assert run.summary()["all_landed"] is True


def test_a_script_pauses_a_mission_it_runs_without_waiting(run_sim):
    code, out, run = session(run_sim, ["takeoff", f"run {FIG12} --no-wait", "sleep 2", "pause",
                                       "wait mission timeout 10", "status", "resume", "wait mission timeout 120"])
    assert code == 0
    text = "\n".join(out)
    # the script went on while the mission flew: the pause reached it mid-flight, and it ended after resume
    assert "pausing mission fig12-wedge-to-column-repulsion after step" in text
    assert "still flying after 10 s" in text and "paused" in text.split("swarm:6> status")[1]
    assert text.index("swarm:7> resume") < text.index("mission fig12-wedge-to-column-repulsion: completed (8 steps)")
    formations = [s for s in run.summary()["steps"] if s["kind"] == "formation"]
    assert [s["formation"] for s in formations] == ["wedge", "column"]
    assert run.summary()["all_landed"] is True


def test_the_end_of_a_script_says_it_stopped_the_mission_it_ran_without_waiting(run_sim):
    code, _out, run = session(run_sim, ["takeoff", f"run {FIG12} --no-wait", "sleep 3"])
    assert code == 0 and run.summary()["all_landed"] is True
    stopped = [e["text"] for e in run.fleet.log.events if "stopped at step" in e["text"]]
    assert stopped == ["mission fig12-wedge-to-column-repulsion stopped at step 3/8 (end of input)"], stopped


def test_a_flying_command_takes_over_from_the_mission(run_sim):
    async def body(shell: Shell, out: list[str]) -> None:
        await shell.handle_line(f"run {FIG12}", "error")
        await until(lambda: shell.formation is not None and shell.formation.shape == "wedge")
        await shell.handle_line("formation row spacing 4", "error")
        await until(lambda: not shell.mission_running)
        await asyncio.sleep(1.0)
        assert any(line.startswith("taking over: mission fig12-wedge-to-column-repulsion stopped") for line in out)
        assert shell.fleet.target.shape == "row" and shell.state == "flying"
        await asyncio.sleep(20.0)
        assert shell.fleet.target.shape == "row"  # the mission did not come back

    run = with_shell(run_sim, body)
    assert [s.formation for s in run.steps if s.kind == "formation"] == ["wedge", "row"]


def test_commands_during_takeoff_are_busy_not_queued(run_sim):
    async def body(shell: Shell, out: list[str]) -> None:
        await shell.handle_line("takeoff", "error")
        await shell.handle_line("formation wedge", "error")
        await shell.handle_line("land", "error")
        assert out[-2:] == [
            "error: formation: busy: the takeoff is still in progress (abort lands now)",
            "error: land: busy: the takeoff is still in progress (abort lands now)",
        ]
        await shell.handle_line("abort", "error")
        await until(lambda: shell.state == "ground")
        assert all(not v.telemetry.armed for v in shell.fleet.vehicles)

    with_shell(run_sim, body)


def test_fly_interactive_flies_the_mission_and_takes_commands(tmp_path, monkeypatch, capsys):
    script = tmp_path / "script.txt"
    script.write_text("wait mission timeout 300\nstatus\n")
    summary_path = tmp_path / "s.json"
    with open(script) as stdin:
        monkeypatch.setattr(sys, "stdin", stdin)
        code = main(["fly", str(FIG12), "--interactive", "--speed", "max", "--summary", str(summary_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "mission fig12-wedge-to-column-repulsion: completed (8 steps)" in out
    summary = json.loads(summary_path.read_text())
    assert summary["mission"] == "fig12-wedge-to-column-repulsion" and len(summary["steps"]) == 8
    assert summary["collisions"] == 0 and summary["all_landed"] is True
    assert summary["outcome"] == "completed"


def test_shell_refuses_more_vehicles_than_connections(capsys):
    code = main(["shell", "--connect", "udpin://0.0.0.0:14540", "--vehicles", "3"])
    assert code == 2
    assert "--vehicles 3: only 1 connection given" in capsys.readouterr().err


def test_status_names_a_formation_only_while_one_is_flown(run_sim):
    _code, out, _run = session(run_sim, ["status", "takeoff", "status", "formation row", "wait settled", "status",
                                         "land", "status"])
    swarm = [line for line in "\n".join(out).splitlines() if line.startswith("swarm: ")]
    assert swarm[0] == "swarm: ground; formation none; settled no"
    assert swarm[1] == "swarm: flying; formation station keeping (no formation yet); settled no"  # no leader yet
    assert swarm[2].startswith("swarm: flying; formation row 3 m, heading 0 deg, optimal, leader (0.0, 0.0);")
    assert swarm[3] == "swarm: ground; formation none; settled no"  # landed: no formation, no leader


@pytest.mark.parametrize(
    "state, fixed, expected",
    [
        ("flying", False, "wedge 3 m, heading 0 deg, optimal"),
        ("flying", True, "station keeping (last wedge 3 m, heading 0 deg, optimal)"),
        ("landing", True, "station keeping (last wedge 3 m, heading 0 deg, optimal)"),
        # nothing flown: a landing that failed with vehicles still up, being secured in Hold, held there
        ("ground expected, but 2 of 4 vehicles still airborne (PX4 flies them, LAND)", False,
         "none (last wedge 3 m, heading 0 deg, optimal)"),
        ("holding", False, "none (last wedge 3 m, heading 0 deg, optimal)"),
        ("held", True, "none (last wedge 3 m, heading 0 deg, optimal)"),
    ],
)
def test_status_names_the_formation_only_in_the_states_the_loop_flies_it(state, fixed, expected):
    from types import SimpleNamespace

    from swarmctl.mission import FormationStep
    from swarmctl.shell.status import _formation_text

    wedge = FormationStep(0, "wedge", 3.0, 0.0, "optimal", None)
    target = SimpleNamespace(fixed_positions=np.zeros((4, 3)) if fixed else None)
    assert _formation_text(wedge, target, state) == expected  # type: ignore[arg-type]


def test_status_table_has_a_row_per_vehicle_and_the_swarm_lines(run_sim):
    _code, out, _run = session(run_sim, ["takeoff", "formation wedge", "wait settled", "status", "land"])
    out = "\n".join(out).splitlines()
    start = next(i for i, line in enumerate(out) if line.startswith("vehicle"))
    header = out[start].split()
    assert header == ["vehicle", "mode", "armed", "north", "east", "alt", "slot", "err", "battery", "link", "age"]
    table = "\n".join(out[start:start + 8]).splitlines()
    rows = table[1:5]
    assert [r.split()[0] for r in rows] == ["uav1", "uav2", "uav3", "uav4"]
    for row in rows:
        cells = row.split()
        assert cells[1] == "OFFBOARD" and cells[2] == "yes"
        assert math.isclose(float(cells[5]), 5.0, abs_tol=0.3)  # altitude, positive up
        assert float(cells[6]) <= 0.3  # settled: every slot error within the tolerance
    assert table[5].startswith("swarm: flying; formation wedge 3 m, heading 0 deg, optimal") and "settled yes" in table[5]
    assert table[6].startswith("separation: now ")
    assert table[7].startswith("loop: ") and "20.0 Hz" in table[7]


def test_repulsion_safe_distance_at_or_below_the_collision_distance_is_refused(run_sim):
    async def body(shell: Shell, out: list[str]) -> None:
        await shell.handle_line("repulsion safe 0.1", "error")
        assert out[-1] == (
            "error: repulsion: safe 0.1 m is not above the collision distance (1 m): vehicles would touch before "
            "they repel; allowed: > 1 m"
        )
        assert shell.fleet.law.repulsion.safe_distance_m == 2.2
        await shell.handle_line("repulsion safe 1.5", "error")
        assert shell.fleet.law.repulsion.safe_distance_m == 1.5

    with_shell(run_sim, body)


def test_land_on_the_ground_says_so_and_a_move_faster_than_the_limit_is_refused(run_sim):
    async def body(shell: Shell, out: list[str]) -> None:
        await shell.handle_line("land", "error")
        assert out[-1] == "land: already on the ground; nothing to do"
        await shell.handle_line("takeoff", "error")
        await shell.handle_line("formation row", "error")
        await shell.handle_line("move 50 0 speed 10", "error")
        assert out[-1].startswith("error: move: speed 10 m/s is faster than the command limit u_max_xy (3 m/s)")

    with_shell(run_sim, body, background=False)


def test_after_a_failed_flight_status_shows_the_vehicles_still_coming_down(run_sim):
    async def body(shell: Shell, out: list[str]) -> None:
        await shell.handle_line("takeoff 30", "error")
        assert shell.state == "flying"
        # The flight fails and the landing outlasts its timeout: PX4 is still bringing the vehicles down.
        shell.run.mission = dataclasses.replace(shell.run.mission, land_timeout_s=3.0)
        await shell._flight_error(SwarmError("the test failed the flight"), "error")
        await shell.handle_line("status", "error")
        assert "swarm: ground expected, but 4 of 4 vehicles still airborne (PX4 flies them, LAND)" in out[-1]
        await shell.handle_line("takeoff", "error")
        assert out[-1].startswith("error: takeoff: 4 of 4 vehicles still airborne")
        await until(lambda: all(v.telemetry.landed for v in shell.fleet.vehicles))
        await shell.handle_line("status", "error")
        assert "swarm: ground" in out[-1] and "expected" not in out[-1]

    with_shell(run_sim, body, background=False)


def test_a_shell_takeoff_to_the_ceiling_gets_timeouts_long_enough_to_come_back(run_sim):
    async def body(shell: Shell, out: list[str]) -> None:
        await shell.handle_line("takeoff 120", "error")
        assert shell.state == "flying", out
        await shell.handle_line("land", "error")
        assert out[-1] == "landed", out

    with_shell(run_sim, body, background=False)


def test_messages_go_to_the_stdout_of_the_moment(monkeypatch, capsys):
    """prompt_toolkit's patch_stdout replaces sys.stdout while the prompt is open: messages must follow it."""
    import io

    from swarmctl.console import ConsoleWriter

    write = ConsoleWriter()
    patched = io.StringIO()
    monkeypatch.setattr(sys, "stdout", patched)
    write("airborne: every vehicle holds")
    write.close()
    assert patched.getvalue() == "airborne: every vehicle holds\n"


def test_fly_interactive_reports_a_taken_over_mission_as_taken_over(tmp_path, monkeypatch, capsys):
    script = tmp_path / "script.txt"
    script.write_text("sleep 8\nformation row\nwait settled\n")
    summary_path = tmp_path / "s.json"
    with open(script) as stdin:
        monkeypatch.setattr(sys, "stdin", stdin)
        code = main(["fly", str(FIG12), "--interactive", "--speed", "max", "--summary", str(summary_path)])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "taking over: mission fig12-wedge-to-column-repulsion stopped at step" in out
    assert json.loads(summary_path.read_text())["outcome"] == "taken over"
    assert "fig12-wedge-to-column-repulsion: taken over in" in out


def test_avoidance_planned_is_refused_while_a_mission_with_a_tight_formation_runs(run_sim, tmp_path):
    tight = tmp_path / "tight.yaml"
    tight.write_text("name: tight\nvehicles: 4\navoidance: paper\nsteps:\n  - takeoff\n"
                     "  - formation: {shape: row, spacing_m: 3}\n  - hold: {duration_s: 20}\n"
                     "  - formation: {shape: row, spacing_m: 1.2}\n  - hold: {duration_s: 5}\n  - land\n")

    async def body(shell: Shell, out: list[str]) -> None:
        await shell.handle_line("avoidance paper", "error")
        await shell.handle_line(f"run {tight}", "error")
        await asyncio.sleep(5.0)
        assert shell.mission_running
        out.clear()
        await shell.handle_line("avoidance planned", "error")  # its 1.2 m row is still to come
        assert shell.fleet.avoidance == "paper"
        assert any("cannot switch to avoidance planned while tight runs (its formation at line 8)" in line
                   and "closest slots 1.2 m apart" in line for line in out), out
        await shell.handle_line("quit --leave-flying", "error")

    with_shell(run_sim, body)


def test_a_script_from_dev_null_is_an_empty_one(monkeypatch, capsys):
    """cron, nohup and CI give /dev/null as stdin: the selector cannot watch it, and it never blocks."""
    import os

    with open(os.devnull) as stdin:
        monkeypatch.setattr(sys, "stdin", stdin)
        code = main(["shell", "--speed", "max"])
    out = capsys.readouterr().out
    assert code == 0 and "session ended (end of input)" in out, out
