"""PX4's own messages reach the flight log and the operator: every vehicle's status texts become ``autopilot``
events (at the time they arrived), WARNING and worse are shown, and the summary counts them."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import textwrap

from swarmctl import clock
from swarmctl.cli import main
from swarmctl.mission.replay import build_fleet
from swarmctl.report.log import FlightLog, console_listener
from swarmctl.shell import shell_mission
from swarmctl.vehicles import mock
from swarmctl.vehicles.mock import MockSwarm


def test_messages_from_before_the_loop_are_logged_at_their_own_time_and_warnings_shown(run_sim):
    shown: list[str] = []

    async def body():
        async with MockSwarm(2) as swarm:
            log = FlightLog(None, [v.name for v in swarm.vehicles])
            log.listener = console_listener(shown.append, log.names)
            fleet = build_fleet(shell_mission(2), swarm.vehicles, log)
            fleet.mark_start(clock.now())
            said_s = clock.now() + 0.1
            swarm.messages.say(1, "WARNING", "Preflight Fail: No valid data from Baro 0", said_s)
            swarm.messages.say(0, "INFO", "Armed by external command", said_s)
            swarm.messages.say(0, "DEBUG", "a debug line", said_s)
            await fleet.connect(10.0)  # the loop does not run yet
            await fleet.takeoff(2.0, 30.0)
            logged = [e for e in log.events if e["kind"] == "autopilot"]
            return logged, fleet.autopilot_warnings, said_s - fleet.t0

    logged, warnings, said_t = run_sim(body())
    assert [(e["vehicles"], e["text"]) for e in logged] == [
        (["uav1"], "PX4 INFO: Armed by external command"),
        (["uav2"], "PX4 WARNING: Preflight Fail: No valid data from Baro 0"),
    ]  # the DEBUG line is dropped
    assert all(e["t_s"] == round(said_t, 3) for e in logged)  # when PX4 said it, not when it was collected
    assert warnings == 1
    assert [line for line in shown if "PX4" in line] == [
        f"[{said_t:7.2f} s] uav2: PX4 WARNING: Preflight Fail: No valid data from Baro 0"
    ]  # INFO goes to the log only


def test_a_vehicle_that_loses_offboard_in_flight_has_px4s_failsafe_in_the_log_summary_and_console(
    tmp_path, monkeypatch, capsys
):
    original = mock.MockSwarm._set_velocities

    def set_velocities(self, rows, velocities):  # uav2's setpoints stop arriving after 12 s
        if clock.now() > 12.0:
            keep = rows != 1
            rows, velocities = rows[keep], velocities[keep]
        return original(self, rows, velocities)

    monkeypatch.setattr(mock.MockSwarm, "_set_velocities", set_velocities)
    path = tmp_path / "m.yaml"
    path.write_text(textwrap.dedent("""\
        name: offboard-lost
        vehicles: 3
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 15}}, land]
        """))
    main(["fly", str(path), "--speed", "max", "--no-preflight", "--log", str(tmp_path / "log"),
          "--summary", str(tmp_path / "s.json")])
    summary = json.loads((tmp_path / "s.json").read_text())
    failsafes = [e for e in summary["events"] if e["kind"] == "autopilot" and "Failsafe activated" in e["text"]]
    assert failsafes and all(e["vehicles"] == ["uav2"] for e in failsafes), summary["events"]
    assert failsafes[0]["text"] == "PX4 CRITICAL: Failsafe activated"
    # the mission starts at 0 s on the fresh simulated clock: the failsafe is COM_OF_LOSS_T after the last setpoint
    assert 12.9 < float(failsafes[0]["t_s"]) < 13.5, failsafes
    assert summary["autopilot_warnings"] >= 1
    with open(tmp_path / "log" / "events.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert any(
        r["kind"] == "autopilot" and r["vehicles"] == "uav2" and r["text"] == "PX4 CRITICAL: Failsafe activated"
        for r in rows
    )
    shown = capsys.readouterr().err
    assert shown.count("uav2: PX4 CRITICAL: Failsafe activated") == 1, shown  # shown once, as an incident is


def test_a_failsafe_is_printed_once_by_the_real_cli_not_again_by_logging(tmp_path):
    # pytest captures logging itself, so only a process of its own sees what a terminal would.
    mission = tmp_path / "m.yaml"
    mission.write_text("name: offboard-lost\nvehicles: 3\n"
                       "steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 15}}, land]\n")
    script = textwrap.dedent(f"""\
        import sys
        from swarmctl import clock
        from swarmctl.cli import main
        from swarmctl.vehicles import mock
        original = mock.MockSwarm._set_velocities
        def set_velocities(self, rows, velocities):  # uav2's setpoints stop arriving after 12 s
            if clock.now() > 12.0:
                rows, velocities = rows[rows != 1], velocities[rows != 1]
            return original(self, rows, velocities)
        mock.MockSwarm._set_velocities = set_velocities
        sys.exit(main(["fly", {str(mission)!r}, "--speed", "max", "--no-preflight"]))
        """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False)
    output = done.stdout + done.stderr
    assert output.count("PX4 CRITICAL: Failsafe activated") == 1, output
