"""End to end on the mock swarm: every shipped mission flies, with the verdicts the paper shows."""

from __future__ import annotations

import asyncio
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from swarmctl.cli import main
from swarmctl.mission.landing import LANDING_ALTITUDE_M

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = sorted((ROOT / "missions").glob("*.yaml"))
COLLIDING = {"fig11-wedge-to-column.yaml"}


NO_PREFLIGHT = "--no-preflight"
"""Tests about something else than the pre-flight check skip it, explicitly (tests/mission/test_preflight.py
tests it); the shipped missions are flown with it, as users fly them."""


def fly(tmp_path: Path, mission: Path, *extra: str) -> tuple[int, dict]:
    summary = tmp_path / "summary.json"
    code = main(["fly", str(mission), "--speed", "max", "--quiet", "--summary", str(summary), *extra])
    return code, json.loads(summary.read_text())


def test_there_are_missions():
    assert len(MISSIONS) >= 5


@pytest.mark.parametrize("mission", MISSIONS, ids=lambda p: p.stem)
def test_every_mission_flies_on_the_mock_swarm(tmp_path, mission):
    code, summary = fly(tmp_path, mission, "--log", str(tmp_path / "log"))
    assert code == 0, summary.get("error")
    assert summary["outcome"] == "completed"
    assert summary["all_landed"] is True
    formation_steps = [s for s in summary["steps"] if s["kind"] == "formation"]
    assert formation_steps, "a mission without a formation step tests nothing"
    for step in formation_steps:
        assert step["t_settled_s"] is not None, f"{step['name']} never settled"
    if mission.name in COLLIDING:
        assert summary["collisions"] >= 1  # the paper's Fig. 11 crash
        assert summary["min_separation_m"] < summary["collision_distance_m"]
    else:
        assert summary["collisions"] == 0
        assert summary["min_separation_m"] >= summary["collision_distance_m"]
    loop = summary["loop"]
    assert loop["ticks"] > 100 and loop["overruns"] == 0
    assert loop["period_p50_ms"] == pytest.approx(1000.0 / loop["rate_hz"], rel=1e-6)
    # the log has a row per vehicle per tick, with the columns the README promises
    with open(tmp_path / "log" / "ticks.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == loop["ticks"] * summary["vehicles"]
    assert {"t_s", "vehicle", "x", "xd", "cmd_x", "dist_x", "rep_x"} <= set(rows[0])


def test_fig12_repulsion_prevents_the_fig11_collision(tmp_path):
    _, without = fly(tmp_path, ROOT / "missions" / "fig11-wedge-to-column.yaml")
    _, with_rep = fly(tmp_path, ROOT / "missions" / "fig12-wedge-to-column-repulsion.yaml")
    assert without["collisions"] >= 1 and with_rep["collisions"] == 0
    assert with_rep["min_separation_m"] > without["min_separation_m"]


def test_invalid_mission_exits_2_with_one_line_and_never_flies(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nvehicles: 4\nsteps:\n  - takeoff\n  - formation: {shape: wege}\n  - land\n")
    code = main(["fly", str(bad), "--speed", "max", "--summary", str(tmp_path / "s.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and "bad.yaml:5" in err[0] and "wedge" in err[0]
    assert not (tmp_path / "s.json").exists()


def test_bad_speed_is_a_clear_error(capsys):
    code = main(["fly", str(MISSIONS[0]), "--speed", "slow"])
    assert code == 2
    assert "--speed" in capsys.readouterr().err


def test_vehicle_that_never_comes_up_aborts_before_takeoff(tmp_path, monkeypatch):
    from swarmctl.vehicles import mock

    original = mock.mock_swarm_for

    def failing(mission, settings=None):
        swarm = original(mission, settings)
        swarm.vehicles[2].inject("never_connect")
        return swarm

    monkeypatch.setattr(mock, "mock_swarm_for", failing)
    code, summary = fly(tmp_path, ROOT / "missions" / "fig09-row-keeping.yaml", NO_PREFLIGHT)
    assert code == 1
    assert "uav3" in summary["error"]
    assert all(not v["armed"] for v in summary["final"].values())
    assert summary["loop"]["ticks"] == 0  # nothing took off
    # the three heard are on the ground; the one never heard is named, not taken for one left flying
    assert summary["all_landed"] is True and summary["never_heard"] == ["uav3"]


def test_offboard_refused_leaves_every_vehicle_landed(tmp_path, monkeypatch):
    from swarmctl.vehicles import mock

    original = mock.mock_swarm_for

    def refusing(mission, settings=None):
        swarm = original(mission, settings)
        swarm.vehicles[1].inject("refuse", command="start_offboard")
        return swarm

    monkeypatch.setattr(mock, "mock_swarm_for", refusing)
    code, summary = fly(tmp_path, ROOT / "missions" / "fig09-row-keeping.yaml", NO_PREFLIGHT)
    assert code == 1
    assert "uav2" in summary["error"] and "offboard" in summary["error"]
    assert summary["all_landed"] is True


@pytest.mark.parametrize("sig, expected", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_in_flight_lands_the_swarm_and_keeps_the_log(tmp_path, sig, expected):
    log = tmp_path / "log"
    summary = tmp_path / "summary.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarmctl", "fly", str(ROOT / "missions" / "tour.yaml"), "--speed", "4",
         "--log", str(log), "--summary", str(summary), NO_PREFLIGHT],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    # wait until the swarm is flying in formation (the event log says so), then interrupt
    deadline = time.monotonic() + 60
    events = log / "events.csv"
    while time.monotonic() < deadline:
        if events.exists() and "offboard" in events.read_text():
            break
        time.sleep(0.2)
    else:
        proc.kill()
        pytest.fail("the mission never reached offboard")
    time.sleep(1.0)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == expected, err
    data = json.loads(summary.read_text())
    assert data["outcome"] == "interrupted"
    assert data["all_landed"] is True
    text = (log / "ticks.csv").read_text()
    assert text.endswith("\n")
    rows = text.strip().splitlines()
    assert len(rows) - 1 == data["loop"]["ticks"] * data["vehicles"]
    assert "abort" in events.read_text()
    # The operator is told at once what is being done, long before touchdown; then the result.
    rows = list(csv.DictReader(events.open()))
    said = [float(r["t_s"]) for r in rows if r["kind"] == "interrupt"]
    done = [float(r["t_s"]) for r in rows if r["kind"] == "abort"]
    assert said and done and said[0] < done[0] - 3.0, rows[-3:]
    name = sig.name
    lines = err.splitlines()
    told = next(i for i, line in enumerate(lines) if f"interrupted by {name}: landing every vehicle" in line)
    result = next(i for i, line in enumerate(lines) if line.startswith("tour: interrupted"))
    assert told < result


def test_a_mission_at_the_altitude_ceiling_flies_within_its_derived_timeouts(tmp_path):
    mission = tmp_path / "high.yaml"
    mission.write_text(
        "name: high\nvehicles: 2\naltitude_m: 120\nsteps:\n  - takeoff\n  - formation: {shape: row}\n"
        "  - hold: {duration_s: 2}\n  - land\n"
    )
    code, summary = fly(tmp_path, mission, NO_PREFLIGHT)
    assert code == 0, summary["error"]
    assert summary["outcome"] == "completed" and summary["all_landed"] is True


def test_ticks_csv_leaves_unknown_values_empty_as_documented(tmp_path):
    log = tmp_path / "log"
    code, _ = fly(tmp_path, ROOT / "missions" / "fig09-row-keeping.yaml", "--log", str(log), NO_PREFLIGHT)
    assert code == 0
    text = (log / "ticks.csv").read_text()
    assert "nan" not in text.lower()
    rows = list(csv.DictReader(text.splitlines()))
    landing = [r for r in rows if r["xd"] == ""]
    assert landing, "the rows after land have no desired position"
    assert all(r["dist_x"] == "" and float(r["x"]) == float(r["x"]) for r in landing)


def test_bad_input_found_at_connect_stays_bad_input_exit_2(tmp_path, monkeypatch, capsys):
    from swarmctl.errors import ConfigError
    from swarmctl.vehicles import mock

    original = mock.mock_swarm_for

    def busy(mission, settings=None):
        swarm = original(mission, settings)

        async def connect(timeout_s: float) -> None:
            raise ConfigError("cannot listen on udpin://0.0.0.0:14542: UDP port 14542 is already in use")

        swarm.vehicles[2].connect = connect
        return swarm

    monkeypatch.setattr(mock, "mock_swarm_for", busy)
    code, summary = fly(tmp_path, ROOT / "missions" / "fig09-row-keeping.yaml", NO_PREFLIGHT)
    assert code == 2
    assert summary["error"].startswith("connect failed for uav3: cannot listen on")  # the name once
    assert summary["loop"]["ticks"] == 0


def test_mock_and_fleet_settings_errors_are_in_the_exception_tree():
    from swarmctl.errors import ConfigError
    from swarmctl.fleet import Fleet, FleetSettings
    from swarmctl.vehicles.mock import MockSettings, MockSwarm, spawn_positions

    with pytest.raises(ConfigError):
        MockSwarm(0)
    with pytest.raises(ConfigError):
        Fleet([], law=None)  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        FleetSettings(rate_hz=500.0)
    with pytest.raises(ConfigError):
        MockSettings(offboard_loss_action="RTL")  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        spawn_positions(3, "ring", 3.0)


def test_incidents_are_console_lines_as_they_happen(tmp_path, capsys):
    mission = tmp_path / "faulty.yaml"
    mission.write_text(
        "name: faulty\nvehicles: 4\nsafety: {on_vehicle_lost: continue}\nsteps:\n  - takeoff\n"
        "  - formation: {shape: row}\n  - hold: {duration_s: 20}\n  - land\n"
        "faults:\n  - {at_s: 8, vehicle: uav3, kind: drop_link, duration_s: 4}\n"
    )
    summary = tmp_path / "s.json"
    code = main(["fly", str(mission), "--speed", "max", "--summary", str(summary), NO_PREFLIGHT])
    assert code == 0
    lines = capsys.readouterr().err.splitlines()
    stale = next(i for i, line in enumerate(lines) if "uav3: telemetry stale: vehicle holds" in line)
    land = next(i for i, line in enumerate(lines) if "step 4/4 land" in line)
    assert stale < land  # shown when it happened, between the step lines
    shown = {line.split("] ", 1)[1] for line in lines if line.startswith("[")}
    for incident in json.loads(summary.read_text())["incidents"]:
        vehicles = " ".join(incident["vehicles"])
        assert f"{vehicles}: {incident['kind'].replace('_', ' ')}: {incident['action']}" in shown


def test_a_connect_still_waiting_says_which_vehicles_it_waits_for(tmp_path, monkeypatch, capsys):
    from swarmctl.vehicles import mock

    original = mock.mock_swarm_for

    def failing(mission, settings=None):
        swarm = original(mission, settings)
        swarm.vehicles[2].inject("never_connect")
        return swarm

    monkeypatch.setattr(mock, "mock_swarm_for", failing)
    code = main(["fly", str(ROOT / "missions" / "fig09-row-keeping.yaml"), "--speed", "max", NO_PREFLIGHT])
    assert code == 1
    lines = capsys.readouterr().err.splitlines()
    waiting = [line for line in lines if line == "3/4 connected; waiting for uav3"]
    assert len(waiting) >= 5  # every 3 s of the 30 s connect timeout


def test_connect_progress_names_the_port_of_each_vehicle_awaited():
    from swarmctl.outputs import connect_reporter

    out: list[str] = []
    urls = ["udpin://0.0.0.0:14540", "udpin://0.0.0.0:14541", "udpin://0.0.0.0:14542", "udpin://0.0.0.0:14543"]
    connect_reporter(out.append, "mavsdk", urls)(["uav1", "uav2"], ["uav3", "uav4"])
    assert out == ["2/4 connected; waiting for uav3 on udp 14542, uav4 on udp 14543"]


def _fly_recording_yaw(tmp_path, monkeypatch, yaw: str) -> list[float]:
    from swarmctl.vehicles import mock

    yaws: list[float] = []
    original = mock.MockVehicle.set_velocity_ned

    async def recording(self, velocity_ned, yaw_deg):
        yaws.append(yaw_deg)
        await original(self, velocity_ned, yaw_deg)

    monkeypatch.setattr(mock.MockVehicle, "set_velocity_ned", recording)
    mission = tmp_path / "heading.yaml"
    mission.write_text(
        f"name: heading\nvehicles: 3\n{yaw}steps:\n  - takeoff\n  - formation: {{shape: row, heading_deg: 90}}\n"
        "  - hold: {duration_s: 3}\n  - formation: {shape: row, heading_deg: -45}\n  - hold: {duration_s: 3}\n"
        "  - land\n"
    )
    code, _ = fly(tmp_path, mission, NO_PREFLIGHT)  # the prediction's vehicles would be recorded too
    assert code == 0
    assert len(yaws) > 100
    return yaws


def test_setpoints_face_north_by_default_whatever_the_formation_heading(tmp_path, monkeypatch):
    assert set(_fly_recording_yaw(tmp_path, monkeypatch, "")) == {0.0}


def test_a_missions_yaw_is_asked_for_by_every_setpoint(tmp_path, monkeypatch):
    assert set(_fly_recording_yaw(tmp_path, monkeypatch, "yaw: -120\n")) == {-120.0}


def test_yaw_heading_turns_to_the_formation_heading_at_px4s_auto_yaw_rate(tmp_path, monkeypatch):
    from swarmctl.fleet.state import YAW_RATE_DEG_S

    yaws = _fly_recording_yaw(tmp_path, monkeypatch, "yaw: heading\n")
    assert 90.0 in yaws and -45.0 in yaws
    assert yaws.index(-45.0) > yaws.index(90.0)
    assert yaws[-1] == -45.0  # landing keeps the last heading
    # A ramp, never a step: at most 45 deg/s x one 20 Hz period between setpoints, and 90 -> -45 the shorter
    # way round (through 0, never past 90 or below -45).
    steps = np.abs(np.diff(yaws))
    assert steps.max() <= YAW_RATE_DEG_S / 20.0 + 1e-9 and steps.max() > 0
    after = yaws[yaws.index(90.0):]
    assert max(after) == 90.0 and min(after) == -45.0


def test_a_landing_descends_in_formation_before_px4_lands(tmp_path):
    import csv

    code, summary = fly(
        tmp_path, ROOT / "missions" / "fig10-triangle-to-wedge.yaml", "--log", str(tmp_path / "log"), NO_PREFLIGHT
    )
    assert code == 0
    kinds = [e["kind"] for e in summary["events"]]
    assert kinds.index("descend") < kinds.index("land")
    t_land = next(e["t_s"] for e in summary["events"] if e["kind"] == "land")
    rows = list(csv.DictReader((tmp_path / "log" / "ticks.csv").open()))
    before = [r for r in rows if t_land - 0.2 <= float(r["t_s"]) <= t_land]
    assert {r["vehicle"] for r in before} == {"uav1", "uav2", "uav3", "uav4"}
    # every vehicle is at about LANDING_ALTITUDE_M (0.7 m), in its slot, when PX4 is told to land
    assert all(abs(-float(r["z"]) - LANDING_ALTITUDE_M) < 0.3 for r in before)
    assert all(r["xd"] != "" and abs(float(r["x"]) - float(r["xd"])) < 0.3 for r in before)


def test_a_landing_right_after_takeoff_descends_where_the_vehicles_hold(tmp_path):
    import csv
    import textwrap

    mission = tmp_path / "m.yaml"
    mission.write_text(textwrap.dedent("""\
        name: takeoff-land
        vehicles: 3
        altitude_m: 6
        steps: [takeoff, {hold: {duration_s: 2}}, land]
        """))
    code, summary = fly(tmp_path, mission, "--log", str(tmp_path / "log"), NO_PREFLIGHT)
    assert code == 0
    t_land = next(e["t_s"] for e in summary["events"] if e["kind"] == "land")
    rows = [r for r in csv.DictReader((tmp_path / "log" / "ticks.csv").open()) if t_land - 0.2 <= float(r["t_s"]) <= t_land]
    assert rows and all(abs(-float(r["z"]) - LANDING_ALTITUDE_M) < 0.3 for r in rows)


@pytest.mark.parametrize("seed", [43, 46])
def test_landing_in_wind_with_px4s_estimator_drift_keeps_the_collision_distance(tmp_path, seed):
    """wind-gusts with real PX4 SITL's estimator drift (0.2 m/s): with PX4's Land flying the last 1.5 m these
    seeds brought a pair to 0.98 and 0.91 m (gusts and drift push each vehicle its own way, and Land holds each
    on its own estimate); from LANDING_ALTITUDE_M they keep well clear."""
    import yaml

    doc = yaml.safe_load((ROOT / "missions" / "wind-gusts.yaml").read_text())
    doc["noise"]["estimator_drift_mps"] = 0.2
    doc["seed"] = seed
    mission = tmp_path / "wind-drift.yaml"
    mission.write_text(yaml.safe_dump(doc))
    code, summary = fly(tmp_path, mission, NO_PREFLIGHT)
    assert code == 0, summary["error"]
    assert summary["all_landed"] and summary["collisions"] == 0
    assert summary["min_separation_m"] >= doc["collision_distance_m"] + 0.4


def test_the_landing_brake_is_a_console_line_between_the_descent_and_the_end(tmp_path, capsys):
    code = main(["fly", str(ROOT / "missions" / "fig09-row-keeping.yaml"), "--speed", "max", NO_PREFLIGHT])
    assert code == 0
    lines = capsys.readouterr().err.splitlines()
    descend = next(i for i, line in enumerate(lines) if "descending in formation" in line)
    brake = next(i for i, line in enumerate(lines) if "zero velocity for 0.5 s before PX4 lands" in line)
    assert descend < brake < len(lines) - 1
    assert lines[brake].endswith("] uav1-uav4: zero velocity for 0.5 s before PX4 lands")


MOVE_MISSION = """\
name: move-{avoidance}
vehicles: 4
rate_hz: 20
altitude_m: 5.0
leader: [0.0, 0.0]
controller: {{kind: adrc}}
avoidance: {avoidance}
seed: 5
spawn: {{layout: row, spacing_m: 2.5}}  # in slot order: the paper's unplanned step into the row crosses no path
steps:
  - takeoff
  - formation: {{shape: row, spacing_m: 2.5, heading_deg: 0}}
  - hold: {{until: settled, timeout_s: 30}}
  - move: {{waypoints: [[12.0, 0.0], [12.0, 8.0]], speed_mps: 1.0}}
  - hold: {{duration_s: 3}}
  - land
"""


@pytest.mark.parametrize("avoidance", ["planned", "paper"])
def test_a_moving_formation_keeps_its_slots_with_the_defaults_and_trails_them_with_the_papers_td(
    tmp_path, avoidance
):
    """With every default the controller is given the leader's velocity: the slots are followed on the move.
    The paper's TD knows only where the slots are, so it trails them by about v**2/(2r) + h0*v = 0.43 m."""
    mission = tmp_path / f"move-{avoidance}.yaml"
    mission.write_text(MOVE_MISSION.format(avoidance=avoidance))
    code, summary = fly(tmp_path, mission, NO_PREFLIGHT)
    assert code == 0, summary.get("error")
    move = next(s for s in summary["steps"] if s["kind"] == "move")
    after = summary["steps"][summary["steps"].index(move) + 1]
    if avoidance == "planned":
        assert move["max_error_m"] < 0.15 and move["rms_error_m"] < 0.08
    else:
        assert 0.35 < move["rms_error_m"] < 0.5
    # Both come to rest on the last waypoint (the leader braked into the 90-degree corner and at the end).
    assert after["rms_error_m"] < 0.05
    assert summary["collisions"] == 0


@pytest.mark.parametrize(
    "all_landed, never_heard, expected",
    [
        (True, [], "yes"),
        (False, [], "NO"),
        (True, ["uav3"], "yes (uav3 never heard)"),
        (False, ["uav1", "uav2", "uav3"], "NO (uav1-uav3 never heard)"),
        (None, ["uav1", "uav2"], "n/a (no vehicle heard)"),
    ],
)
def test_the_result_line_says_landed_only_of_the_vehicles_heard(all_landed, never_heard, expected):
    from swarmctl.outputs import landed_text

    assert landed_text({"all_landed": all_landed, "never_heard": never_heard}) == expected


def test_a_hold_until_settled_that_times_out_is_reported_unsettled(tmp_path):
    text = (ROOT / "missions" / "fig09-row-keeping.yaml").read_text()
    short = tmp_path / "short.yaml"
    short.write_text(text.replace("timeout_s: 30}", "timeout_s: 0.5}"))
    assert "timeout_s: 0.5}" in short.read_text()
    code, summary = fly(tmp_path, short, NO_PREFLIGHT)
    assert code == 0
    formation, hold = summary["steps"][1], summary["steps"][2]
    assert hold["kind"] == "hold" and hold["t_settled_s"] is None  # as its line said: not settled within 0.5 s
    assert formation["t_settled_s"] is not None  # the formation itself settled later, as measured through it


def test_vehicles_standing_closer_than_the_collision_distance_are_not_armed(tmp_path, monkeypatch):
    from swarmctl.vehicles import mock

    def too_close(mission, settings=None):
        spawn = mock.spawn_positions(mission.vehicles, mission.spawn_layout, mission.spawn_spacing_m)
        spawn[2] = spawn[1] + np.array([0.6, 0.0, 0.0])  # as real vehicles may be put down: no check sees it
        return mock.MockSwarm(mission.vehicles, spawn=spawn, seed=mission.seed)

    monkeypatch.setattr(mock, "mock_swarm_for", too_close)
    code, summary = fly(tmp_path, ROOT / "missions" / "fig09-row-keeping.yaml", NO_PREFLIGHT)
    assert code == 1
    assert summary["error"] == ("uav2 and uav3 stand 0.60 m apart, closer than collision_distance_m 1: not taking "
                                "off; place them farther apart")
    assert not any(v["armed"] for v in summary["final"].values())
    assert not any(e["kind"] in ("secure", "secured") for e in summary["events"]), summary["events"]  # nothing sent


def _spawn_uav3_beside_uav2(monkeypatch, east_m: float) -> None:
    """uav3 put down ``east_m`` from uav2 (farther than the collision distance: allowed to take off)."""
    from swarmctl.vehicles import mock

    def beside(mission, settings=None):
        spawn = mock.spawn_positions(mission.vehicles, mission.spawn_layout, mission.spawn_spacing_m)
        spawn[2] = spawn[1] + np.array([0.0, east_m, 0.0])
        return mock.MockSwarm(mission.vehicles, spawn=spawn, seed=mission.seed)

    monkeypatch.setattr(mock, "mock_swarm_for", beside)


def test_the_climb_is_watched_for_separation_as_one_record_with_the_formation_flight(tmp_path, monkeypatch):
    _spawn_uav3_beside_uav2(monkeypatch, 1.2)  # within the near-miss distance (1.5 m) all the way up
    code, summary = fly(tmp_path, ROOT / "missions" / "fig09-row-keeping.yaml", NO_PREFLIGHT)
    assert code == 0 and summary["collisions"] == 0
    near = [e for e in summary["events"] if e["kind"] == "near_miss"]
    takeoff = next(e["t_s"] for e in summary["events"] if e["kind"] == "takeoff")
    # One episode from the climb into the formation flight, not one more when the formation loop starts.
    assert len(near) == 1 and near[0]["vehicles"] == ["uav2", "uav3"], near
    assert near[0]["t_s"] < takeoff and near[0]["text"].endswith("while climbing")
    assert summary["min_separation_m"] == pytest.approx(1.2, abs=0.05)


def _climb_pushed_together(tmp_path: Path, safety: str = "") -> Path:
    text = (ROOT / "missions" / "fig09-row-keeping.yaml").read_text()
    mission = tmp_path / "pushed.yaml"
    # Two seconds into the mission (the climb takes five), a gust pushes uav3 west into uav2.
    mission.write_text(text + "faults:\n  - {at_s: 2, vehicle: 3, kind: gust, velocity: [0, -2, 0], duration_s: 1}\n"
                       + safety)
    return mission


def test_a_collision_in_the_climb_is_counted_and_fails_the_flight(tmp_path, monkeypatch):
    from swarmctl.report.flight_data import collision_markers, read_log

    _spawn_uav3_beside_uav2(monkeypatch, 1.2)
    code, summary = fly(tmp_path, _climb_pushed_together(tmp_path), NO_PREFLIGHT, "--log", str(tmp_path / "log"))
    assert code == 3 and summary["outcome"] == "completed"  # logged, as in formation flight: the mission goes on
    takeoff = next(e["t_s"] for e in summary["events"] if e["kind"] == "takeoff")
    collisions = [e for e in summary["events"] if e["kind"] == "collision"]
    assert summary["collisions"] == 1 and len(collisions) == 1 and collisions[0]["t_s"] < takeoff
    assert collisions[0]["text"].startswith("uav2 and uav3 ") and collisions[0]["text"].endswith("while climbing")
    assert summary["min_separation_m"] < 1.0
    assert [i["action"] for i in summary["incidents"] if i["kind"] == "separation_breach"] == ["logged"]
    # The plots draw no marker for it: no positions were logged in the climb (the formation loop starts at the top).
    data = read_log(tmp_path / "log")
    assert data.t[0] > collisions[0]["t_s"] and collision_markers(data, 1.0) == []


def test_a_collision_in_the_climb_under_on_separation_hold_holds_every_vehicle_at_the_top(tmp_path, monkeypatch):
    _spawn_uav3_beside_uav2(monkeypatch, 1.2)
    code, summary = fly(tmp_path, _climb_pushed_together(tmp_path, "safety: {on_separation: hold}\n"), NO_PREFLIGHT)
    assert code == 3 and summary["outcome"] == "aborted"
    assert summary["error"].startswith("uav2 and uav3 came ") and "apart while climbing: holding" in summary["error"]
    assert [i["action"] for i in summary["incidents"] if i["kind"] == "separation_breach"] == [
        "hold every vehicle after the climb"]
    kinds = [e["kind"] for e in summary["events"]]
    assert kinds.index("takeoff") < kinds.index("secure"), kinds  # at the top: PX4's climb was done first
    assert "offboard" not in kinds  # no formation was flown
    assert {v["mode"] for v in summary["final"].values()} == {"HOLD"}


def test_a_climb_watch_that_dies_fails_the_flight_and_says_so_at_once(tmp_path, monkeypatch):
    from swarmctl.fleet.fleet import Fleet

    async def dies(self) -> None:
        await asyncio.sleep(1.0)
        raise RuntimeError("watch wiring fault")

    monkeypatch.setattr(Fleet, "_watch_climb", dies)
    code, summary = fly(tmp_path, ROOT / "missions" / "fig09-row-keeping.yaml", NO_PREFLIGHT)
    assert code == 1 and summary["outcome"] == "aborted"
    assert summary["error"] == "climb watch failed: RuntimeError: watch wiring fault", summary["error"]
    errors = [e for e in summary["events"] if e["kind"] == "error"]
    takeoff = next(e["t_s"] for e in summary["events"] if e["kind"] == "takeoff")
    # Said when it died (a second into the climb), not only when the takeoff raised it at the top.
    assert errors[0]["text"] == "climb watch failed: RuntimeError: watch wiring fault" and errors[0]["t_s"] < takeoff
    assert not any(e["kind"] == "offboard" for e in summary["events"])
