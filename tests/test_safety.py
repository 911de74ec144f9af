"""The fault matrix on the mock swarm: each fault injected mid-formation, then every vehicle ends holding or
landed, no vehicle ever receives a non-finite setpoint, the log has every tick, and the incident is reported."""

from __future__ import annotations

import csv
import functools
import json
import textwrap
from pathlib import Path

import numpy as np
import pytest

from swarmctl import clock
from swarmctl.cli import main
from swarmctl.safety import Geofence, SafetyMonitor, SafetyPolicy
from swarmctl.vehicles import mock
from swarmctl.vehicles.base import FlightMode

BASE = """\
name: fault-{name}
vehicles: 4
altitude_m: 4
spawn: {{layout: row, spacing_m: 3}}
{extra}
steps:
  - takeoff
  - formation: {{shape: wedge, spacing_m: 3}}
  - hold: {{until: settled, timeout_s: 30}}
  - hold: {{duration_s: 12}}
  - formation: {{shape: row, spacing_m: 3}}
  - hold: {{until: settled, timeout_s: 30}}
  - land
"""


def fly(tmp_path: Path, monkeypatch, name: str, extra: str) -> tuple[int, dict, list, mock.MockSwarm]:
    path = tmp_path / f"{name}.yaml"
    path.write_text(BASE.format(name=name, extra=textwrap.dedent(extra).strip()))
    swarms: list[mock.MockSwarm] = []
    original = mock.mock_swarm_for

    def capture(mission, settings=None):
        swarms.append(original(mission, settings))
        return swarms[-1]

    monkeypatch.setattr(mock, "mock_swarm_for", capture)
    log = tmp_path / "log"
    code = main(["fly", str(path), "--speed", "max", "--quiet", "--no-preflight", "--log", str(log), "--summary", str(tmp_path / "s.json")])
    summary = json.loads((tmp_path / "s.json").read_text())
    with open(log / "ticks.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return code, summary, rows, swarms[0]


def assert_safe_end(summary: dict, rows: list, swarm: mock.MockSwarm) -> None:
    for v in swarm.vehicles:
        st = v.state
        assert (not st.armed) or st.mode in (FlightMode.HOLD, FlightMode.LAND), f"{v.name} left in {st.mode}"
        assert v.nonfinite_setpoints == 0, f"{v.name} received a non-finite setpoint"
    assert len(rows) == summary["loop"]["ticks"] * summary["vehicles"]  # every tick is in the log
    for row in rows[-8:]:
        assert all(np.isfinite(float(row[c])) for c in ("cmd_x", "cmd_y", "cmd_z"))


FAULTS = {
    # name: (mission extra, expected exit code, incident kind, final check)
    "link-lost-continue": (
        """
        safety: {on_vehicle_lost: continue}
        faults: [{at_s: 14, vehicle: 2, kind: drop_link, duration_s: 4}]
        """,
        0, "link_lost",
    ),
    "telemetry-stale-hold": (
        """
        safety: {on_vehicle_lost: hold}
        faults: [{at_s: 14, vehicle: 3, kind: freeze_telemetry}]
        """,
        1, "telemetry_stale",
    ),
    "killed-land": (
        """
        safety: {on_vehicle_lost: land}
        faults: [{at_s: 14, vehicle: 1, kind: kill}]
        """,
        1, "link_lost",
    ),
    "nan-telemetry": (
        """
        safety: {on_vehicle_lost: continue}
        faults: [{at_s: 14, vehicle: 4, kind: nan_telemetry, duration_s: 3}]
        """,
        0, "bad_telemetry",
    ),
    "gust": (
        """
        faults: [{at_s: 14, vehicle: 2, kind: gust, velocity: [0, 3, 0], duration_s: 2}]
        """,
        0, None,
    ),
    "refused-land-then-retry": (
        """
        faults: [{at_s: 14, vehicle: 2, kind: refuse, command: land, times: 2}]
        """,
        0, None,
    ),
    "refused-takeoff-forever": (
        """
        safety: {on_command_refused: land}
        faults: [{at_s: 0, vehicle: 3, kind: refuse, command: takeoff}]
        """,
        1, None,
    ),
}


@pytest.mark.parametrize("name", list(FAULTS))
def test_fault_matrix(tmp_path, monkeypatch, name):
    extra, expected_code, incident, = FAULTS[name]
    code, summary, rows, swarm = fly(tmp_path, monkeypatch, name, extra)
    assert code == expected_code, summary.get("error")
    assert_safe_end(summary, rows, swarm)
    assert summary["collisions"] == 0
    if "faults:" in extra:
        assert summary["faults_injected"], "the fault was never injected"
    if incident is not None:
        kinds = [i["kind"] for i in summary["incidents"]]
        assert incident in kinds, kinds
    if name == "link-lost-continue":
        # the other three took the wedge's slots for N-1 and settled; the mission completed and all landed
        assert summary["all_landed"]
        assert all(s["t_settled_s"] is not None for s in summary["steps"] if s["kind"] == "formation")
    if name == "telemetry-stale-hold":
        assert summary["outcome"] == "aborted" and "hold" in summary["error"]
        assert all(v.state.mode is FlightMode.HOLD for v in swarm.vehicles)
    if name == "killed-land":
        assert all(not v.state.armed for v in swarm.vehicles if v.name != "uav1")
    if name == "refused-takeoff-forever":
        assert "uav3" in summary["error"] and "takeoff" in summary["error"]
        assert summary["all_landed"]
    if name == "refused-land-then-retry":
        assert summary["all_landed"]


def test_geofence_keeps_a_moving_formation_inside(tmp_path, monkeypatch):
    path = tmp_path / "fence.yaml"
    path.write_text(textwrap.dedent("""\
        name: fence
        vehicles: 4
        spawn: {layout: row, spacing_m: 3}
        safety: {geofence: {radius_m: 9, ceiling_m: 10, action: return}}
        steps:
          - takeoff
          - formation: {shape: row, spacing_m: 3}
          - hold: {until: settled, timeout_s: 30}
          - move: {to: [12, 0], speed_mps: 2}
          - hold: {duration_s: 5}
          - move: {to: [0, 0], speed_mps: 2}
          - hold: {until: settled, timeout_s: 30}
          - land
        """))
    log = tmp_path / "log"
    code = main(["fly", str(path), "--speed", "max", "--quiet", "--no-preflight", "--log", str(log), "--summary", str(tmp_path / "s.json")])
    summary = json.loads((tmp_path / "s.json").read_text())
    assert code == 0 and summary["all_landed"]
    assert summary["geofence_clamps"] > 0
    with open(log / "ticks.csv", newline="") as f:
        xy = np.array([[float(r["x"]), float(r["y"])] for r in csv.DictReader(f)])
    # the leader went 12 m north, the formation's front slots would reach 12 m: the fence held them near 9 m
    assert np.hypot(xy[:, 0], xy[:, 1]).max() < 9.0 + 0.5


def test_separation_breach_can_hold_the_swarm(tmp_path, monkeypatch):
    root = Path(__file__).resolve().parents[1]
    text = (root / "missions" / "fig11-wedge-to-column.yaml").read_text()
    path = tmp_path / "fig11-hold.yaml"
    path.write_text(text.replace("steps:", "safety: {on_separation: hold}\nsteps:", 1))
    code = main(["fly", str(path), "--speed", "max", "--quiet", "--no-preflight", "--summary", str(tmp_path / "s.json")])
    summary = json.loads((tmp_path / "s.json").read_text())
    assert code == 1
    assert "separation_breach" in [i["kind"] for i in summary["incidents"]]
    assert all(v["mode"] == "HOLD" for v in summary["final"].values())


def test_a_stalled_loop_sends_zero_velocity(tmp_path):
    from swarmctl.mission import load_mission
    from swarmctl.mission.replay import MissionRun, build_fleet, fly_mission

    root = Path(__file__).resolve().parents[1]
    mission = load_mission(root / "missions" / "fig09-row-keeping.yaml")

    async def scenario():
        import asyncio

        async with mock.mock_swarm_for(mission) as swarm:
            fleet = build_fleet(mission, swarm.vehicles)
            run = MissionRun(mission, fleet, "mock")
            loop = asyncio.get_running_loop()
            stalled_commands = []
            original_tick = fleet._tick

            def tick(t, dt, stalled):
                original_tick(t, dt, stalled)
                if stalled:
                    stalled_commands.append(fleet.last_command.copy())

            fleet._tick = tick
            # the event loop is blocked for 0.3 s (six periods) in the middle of the row formation
            loop.call_later(12.0, loop.advance, 0.3)
            code = await fly_mission(run, handle_signals=False)
            return code, run.summary(), stalled_commands

    code, summary, stalled_commands = clock.run(scenario(), float("inf"))
    assert code == 0
    assert summary["loop"]["stalls"] >= 1 and stalled_commands
    assert all(np.all(c == 0.0) for c in stalled_commands)  # zero velocity, not the stale command
    assert "loop_stall" in [i["kind"] for i in summary["incidents"]]


def test_a_tick_that_overruns_is_a_stall_too(tmp_path):
    # The ticker skips the deadlines a long tick missed, so the next one is on time by its own reckoning.
    from swarmctl.mission import load_mission
    from swarmctl.mission.replay import MissionRun, build_fleet, fly_mission

    mission = load_mission(Path(__file__).resolve().parents[1] / "missions" / "fig09-row-keeping.yaml")

    async def scenario():
        import asyncio

        async with mock.mock_swarm_for(mission) as swarm:
            fleet = build_fleet(mission, swarm.vehicles)
            run = MissionRun(mission, fleet, "mock")
            loop = asyncio.get_running_loop()
            original_tick = fleet._tick
            stalled_ticks = []

            def tick(t, dt, stalled):
                original_tick(t, dt, stalled)
                stalled_ticks.append(stalled)
                if len(stalled_ticks) == 300:
                    loop.advance(0.3)  # this tick took six periods

            fleet._tick = tick
            code = await fly_mission(run, handle_signals=False)
            return code, run.summary(), stalled_ticks

    code, summary, stalled_ticks = clock.run(scenario(), float("inf"))
    assert code == 0, summary["error"]
    assert stalled_ticks[300] and not any(stalled_ticks[:300])
    assert "loop_stall" in [i["kind"] for i in summary["incidents"]]


def test_the_monitor_does_not_count_its_own_stall_but_finds_a_quiet_vehicle_after_it():
    mon = SafetyMonitor(SafetyPolicy(stale_s=0.5), ["a", "b"])
    pos = np.zeros((2, 3))
    up = np.array([True, True])
    mon.note_blind(10.1, 10.9)  # the ground station's loop was blocked for 0.8 s
    # a: its last sample came just before the stall; b: it went quiet 0.3 s before the stall
    heard = np.array([10.05, 9.8])
    np.testing.assert_allclose(mon.silence(11.0, heard), [0.15, 0.4])
    assert mon.assess(11.0, pos, heard, up)[0] == []
    # b is found stale as soon as its silence, not counting the stall, passes 0.5 s
    assert mon.assess(11.15, pos, np.array([11.1, 9.8]), up)[0] == [1]
    fresh = SafetyMonitor(SafetyPolicy(stale_s=0.5), ["a", "b"])
    assert fresh.assess(11.0, pos, heard, up)[0] == [0, 1]  # without the stall noted, both look lost


def test_monitor_marks_stale_lost_and_rejoins_only_by_rule():
    names = ["a", "b"]
    pos = np.zeros((2, 3))
    for rule, expect_rejoin in (("never", []), ("auto", [1])):
        mon = SafetyMonitor(SafetyPolicy(stale_s=0.5, rejoin=rule, rejoin_after_s=1.0), names)
        lost, rejoin, _ = mon.assess(10.0, pos, np.array([10.0, 9.0]), np.array([True, True]))
        assert lost == [1] and not mon.active[1]
        mon.assess(11.0, pos, np.array([11.0, 11.0]), np.array([True, True]))
        _, rejoin, _ = mon.assess(12.1, pos, np.array([12.1, 12.1]), np.array([True, True]))
        assert rejoin == expect_rejoin


def test_geofence_clamps_only_the_outward_part():
    fence = Geofence(radius_m=10.0, ceiling_m=20.0)
    pos = np.array([[9.5, 0.0, -5.0], [0.0, 0.0, -5.0], [0.0, 0.0, -19.8]])
    cmd = np.array([[2.0, 1.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    out, changed = fence.clamp(pos, cmd)
    assert changed.tolist() == [True, False, True]
    assert out[0, 0] <= 0.0 + 1e-9 and out[0, 1] == pytest.approx(1.0)  # tangential motion kept
    assert np.allclose(out[1], cmd[1])
    assert out[2, 2] >= 0.0  # no climbing through the ceiling
    poly = Geofence(polygon=((10, 10), (10, -10), (-10, -10), (-10, 10)))
    assert poly.inside(np.array([[0, 0, -1], [11, 0, -1]])).tolist() == [True, False]


def test_link_back_rejoins_only_with_rejoin_auto(tmp_path, monkeypatch):
    extra = """
        safety: {on_vehicle_lost: continue, rejoin: auto, rejoin_after_s: 1.0}
        faults: [{at_s: 14, vehicle: 2, kind: drop_link, duration_s: 3}]
        """
    code, summary, rows, swarm = fly(tmp_path, monkeypatch, "rejoin-auto", extra)
    assert code == 0, summary["error"]
    kinds = [i["kind"] for i in summary["incidents"]]
    assert "telemetry_stale" in kinds and "rejoin" in kinds
    assert_safe_end(summary, rows, swarm)
    # back in the formation: the last formation (row) settled with all four, uav2 at its slot
    last = [s for s in summary["steps"] if s["kind"] == "formation"][-1]
    assert last["t_settled_s"] is not None and summary["all_landed"]
    uav2 = [r for r in rows if r["vehicle"] == "uav2" and r["step"] == "6"]
    assert uav2 and abs(float(uav2[-1]["x"]) - float(uav2[-1]["xd"])) < 0.3


def run_with_law(monkeypatch, tmp_path, corrupt):
    """Fly fig09 with the control law's output corrupted by ``corrupt(t, out)`` from t = 12 s on."""
    from swarmctl.control import law as law_module

    name = "compute" if hasattr(law_module.FormationLaw, "compute") else "step"
    original_step = getattr(law_module.FormationLaw, name)
    started = {}

    def step(self, desired, measured, *inputs):
        out = original_step(self, desired, measured, *inputs)
        loop_time = clock.now()
        started.setdefault("t0", loop_time)
        return corrupt(loop_time - started["t0"], out)

    monkeypatch.setattr(law_module.FormationLaw, name, step)
    swarms: list[mock.MockSwarm] = []
    original = mock.mock_swarm_for
    monkeypatch.setattr(mock, "mock_swarm_for", lambda m, s=None: swarms.append(original(m, s)) or swarms[-1])
    root = Path(__file__).resolve().parents[1]
    log = tmp_path / "log"
    code = main(["fly", str(root / "missions" / "fig09-row-keeping.yaml"), "--speed", "max", "--quiet", "--no-preflight",
                 "--log", str(log), "--summary", str(tmp_path / "s.json")])
    summary = json.loads((tmp_path / "s.json").read_text())
    with open(log / "ticks.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return code, summary, rows, swarms[0]


def test_nonfinite_controller_output_never_reaches_a_vehicle(tmp_path, monkeypatch):
    from dataclasses import replace

    def corrupt(t, out):
        if 8.0 < t < 9.0:
            command = out.command.copy()
            command[1] = np.nan
            return replace(out, command=command)
        return out

    code, summary, rows, swarm = run_with_law(monkeypatch, tmp_path, corrupt)
    assert code == 0
    assert "bad_command" in [i["kind"] for i in summary["incidents"]]
    assert summary["nonfinite_commands_blocked"] > 0
    assert_safe_end(summary, rows, swarm)


def test_a_dying_loop_lands_the_swarm(tmp_path, monkeypatch):
    def corrupt(t, out):
        if t > 8.0:
            raise RuntimeError("numerical blow-up")
        return out

    code, summary, rows, swarm = run_with_law(monkeypatch, tmp_path, corrupt)
    assert code == 1 and "control loop failed" in summary["error"]
    assert summary["all_landed"]
    assert all(not v.state.armed for v in swarm.vehicles)
    assert_safe_end(summary, rows, swarm)


def fly_text(tmp_path, monkeypatch, text, *extra):
    path = tmp_path / "m.yaml"
    path.write_text(textwrap.dedent(text))
    swarms: list[mock.MockSwarm] = []
    original = mock.mock_swarm_for
    monkeypatch.setattr(mock, "mock_swarm_for", lambda m, s=None: swarms.append(original(m, s)) or swarms[-1])
    code = main(["fly", str(path), "--speed", "max", "--quiet", "--no-preflight", "--summary", str(tmp_path / "s.json"), *extra])
    return code, json.loads((tmp_path / "s.json").read_text()), swarms[0]


def test_a_mission_ending_in_hold_leaves_every_vehicle_holding_not_in_offboard(tmp_path, monkeypatch):
    code, summary, swarm = fly_text(tmp_path, monkeypatch, """\
        name: ends-holding
        vehicles: 3
        steps:
          - takeoff
          - formation: {shape: row, spacing_m: 3}
          - hold: {duration_s: 5}
        """)
    assert code == 0
    assert all(v.state.mode is FlightMode.HOLD and v.state.armed for v in swarm.vehicles)
    assert all(v["mode"] == "HOLD" for v in summary["final"].values())


def test_a_full_disk_stops_the_log_not_the_flight(tmp_path, monkeypatch):
    log = tmp_path / "full"
    log.mkdir()
    (log / "ticks.csv").symlink_to("/dev/full")
    code, summary, swarm = fly_text(tmp_path, monkeypatch, """\
        name: full-disk
        vehicles: 3
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 5}}, land]
        """, "--log", str(log))
    assert code == 0 and summary["all_landed"]
    assert "No space left" in summary["log_error"]
    assert all(not v.state.armed for v in swarm.vehicles)


def test_securing_asks_a_refusing_vehicle_again_until_it_lands(tmp_path, monkeypatch):
    code, summary, swarm = fly_text(tmp_path, monkeypatch, """\
        name: refuses-land
        vehicles: 3
        faults: [{at_s: 8, vehicle: 3, kind: refuse, command: land, times: 5}]
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 5}}, land]
        """)
    assert code == 1  # the land step gave up after its retries; securing went on asking
    assert summary["all_landed"] and all(not v.state.armed for v in swarm.vehicles)


def test_a_vehicle_the_geofence_landed_is_never_readmitted(tmp_path, monkeypatch):
    _code, summary, _swarm = fly_text(tmp_path, monkeypatch, """\
        name: fence-land
        vehicles: 4
        spawn: {layout: row, spacing_m: 3}
        safety: {rejoin: auto, on_vehicle_lost: continue, geofence: {radius_m: 7, ceiling_m: 10, action: land}}
        faults: [{at_s: 10, vehicle: 4, kind: gust, velocity: [0, 4, 0], duration_s: 3}]
        steps:
          - takeoff
          - formation: {shape: row, spacing_m: 3}
          - hold: {until: settled, timeout_s: 30}
          - hold: {duration_s: 15}
          - land
        """)
    kinds = [i["kind"] for i in summary["incidents"]]
    assert "geofence" in kinds and "rejoin" not in kinds
    assert not any(e["kind"] == "rejoin_failed" for e in summary["events"])
    assert summary["all_landed"]


def test_an_arm_that_fails_part_way_lands_the_others(tmp_path, monkeypatch):
    code, summary, swarm = fly_text(tmp_path, monkeypatch, """\
        name: arm-fails
        vehicles: 4
        faults: [{at_s: 0, vehicle: 4, kind: drop_link}]
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, land]
        """)
    assert code == 1 and "uav4" in summary["error"] and "arm" in summary["error"]
    assert all(not v.state.armed for v in swarm.vehicles[:3])


def test_a_link_lost_during_the_landing_is_still_reported(tmp_path, monkeypatch):
    # The mock swarm on virtual time is deterministic: a clean flight tells when the landing starts.
    (tmp_path / "clean").mkdir()
    (tmp_path / "lost").mkdir()
    _, clean, _, _ = fly(tmp_path / "clean", monkeypatch, "clean", "")
    landing = next(e["t_s"] for e in clean["events"] if e["kind"] == "land")
    extra = f"faults: [{{at_s: {landing + 1.0:.3f}, vehicle: 2, kind: drop_link}}]"
    code, summary, rows, swarm = fly(tmp_path / "lost", monkeypatch, "lost-landing", extra)
    assert summary["faults_injected"] and summary["faults_injected"][0]["t_s"] > landing
    lost = [i for i in summary["incidents"] if i["kind"] == "link_lost"]
    assert lost and lost[0]["vehicles"] == ["uav2"] and lost[0]["t_s"] > landing
    assert "reported only" in lost[0]["action"]
    assert code == 0, summary["error"]  # PX4 lands it by itself; the mission was already ending
    assert_safe_end(summary, rows, swarm)


def test_geofence_clamping_does_not_wind_up_the_disturbance_estimate(tmp_path):
    # The leader parks 6 m beyond the fence: for the whole hold the fence removes the outward command. The ESO
    # must learn the clamped command (the vehicle did what it was sent), not take the clamp for a disturbance.
    path = tmp_path / "fence-windup.yaml"
    path.write_text(textwrap.dedent("""\
        name: fence-windup
        vehicles: 2
        spawn: {layout: row, spacing_m: 3}
        safety: {geofence: {radius_m: 6, ceiling_m: 10, action: return}}
        steps:
          - takeoff
          - formation: {shape: row, spacing_m: 3}
          - hold: {until: settled, timeout_s: 30}
          - move: {to: [12, 0], speed_mps: 3}
          - hold: {duration_s: 5}
          - land
        """))
    log = tmp_path / "log"
    code = main(["fly", str(path), "--speed", "max", "--quiet", "--no-preflight", "--log", str(log), "--summary", str(tmp_path / "s.json")])
    summary = json.loads((tmp_path / "s.json").read_text())
    assert code == 0 and summary["all_landed"], summary["error"]
    with open(log / "ticks.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["step"] == "5"]  # the 5 s hold at the fence
    assert rows and summary["geofence_clamps"] > 50
    clamped = [r for r in rows if float(r["x"]) > 4.0]
    assert clamped, "the vehicles never reached the fence"
    worst = max(abs(float(r["dist_x"])) for r in clamped)
    assert worst < 0.5, f"disturbance estimate wound up to {worst:.2f} m/s while the fence clamped"


def test_a_loop_dying_on_its_first_tick_reports_its_own_error_at_once(tmp_path, monkeypatch):
    def corrupt(t, out):
        raise RuntimeError("numerical blow-up")

    code, summary, _rows, _swarm = run_with_law(monkeypatch, tmp_path, corrupt)
    assert code == 1
    assert "control loop failed" in summary["error"] and "numerical blow-up" in summary["error"], summary["error"]
    events = {e["kind"]: e["t_s"] for e in summary["events"]}
    assert events["secure"] - events["takeoff"] < 1.0  # not after a 5 s wait for setpoints that never came
    assert summary["all_landed"]


def test_a_takeoff_that_times_out_says_why_for_each_vehicle(tmp_path, monkeypatch):
    # The timeout is long enough for PX4's climb speed (shorter ones are refused); these vehicles climb slower.
    monkeypatch.setattr(mock, "MockSettings", functools.partial(mock.MockSettings, takeoff_speed_mps=0.2))
    code, summary, _swarm = fly_text(tmp_path, monkeypatch, """\
        name: slow-takeoff
        vehicles: 3
        altitude_m: 10
        timeouts: {takeoff_s: 20}
        steps: [takeoff, land]
        """)
    assert code == 1
    error = summary["error"]
    # One reason for all three (the same climb, the same height): said once, for the run of vehicles.
    assert error.startswith("takeoff failed for uav1-uav3: takeoff to 10 m not done within 20 s (height "), error
    assert "; ;" not in error and not error.endswith(": ")
    # Each vehicle's own detail is in the summary.
    records = [r for r in summary["commands"] if r["command"] == "takeoff"]
    assert [r["vehicle"] for r in records] == ["uav1", "uav2", "uav3"]
    for r in records:
        assert not r["ok"] and r["attempts"] == 1  # a climb that did not end is never asked again
        assert r["error"].startswith(f"{r['vehicle']}: takeoff to 10 m not done within 20 s"), r
    aborted = [e["text"] for e in summary["events"] if e["kind"] == "abort"]
    assert aborted and "aborted: ;" not in aborted[0] and "takeoff to 10 m" in aborted[0]
    assert summary["all_landed"]


def test_every_error_text_is_non_empty():
    from swarmctl.errors import describe_error

    assert describe_error(TimeoutError()) == "TimeoutError"
    assert describe_error(RuntimeError("boom")) == "RuntimeError: boom"
    assert describe_error(RuntimeError("  ")) == "RuntimeError"


def test_a_fault_that_cannot_be_injected_aborts_the_flight_when_it_happens(tmp_path, monkeypatch):
    original = mock.MockVehicle.inject

    def inject(self, kind, **options):
        if kind == "gust":
            raise RuntimeError("injector broke")
        return original(self, kind, **options)

    monkeypatch.setattr(mock.MockVehicle, "inject", inject)
    code, summary, swarm = fly_text(tmp_path, monkeypatch, """\
        name: broken-injector
        vehicles: 3
        faults: [{at_s: 12, vehicle: 2, kind: gust, velocity: [0, 2, 0], duration_s: 2}]
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 40}}, land]
        """)
    assert code == 1 and summary["outcome"] == "aborted"
    assert "fault injection failed" in summary["error"] and "injector broke" in summary["error"], summary["error"]
    abort = next(e for e in summary["events"] if e["kind"] == "abort")
    assert 12.0 <= abort["t_s"] < 30.0  # at the fault's time (plus the landing), not after the 40 s hold
    assert "fault_injection" in [i["kind"] for i in summary["incidents"]]
    assert summary["all_landed"] and all(not v.state.armed for v in swarm.vehicles)


def test_a_mission_that_completes_is_not_failed_by_a_fault_task_that_ends_cleanly(tmp_path, monkeypatch):
    code, summary, _swarm = fly_text(tmp_path, monkeypatch, """\
        name: clean-faults
        vehicles: 3
        faults: [{at_s: 12, vehicle: 2, kind: gust, velocity: [0, 1, 0], duration_s: 1}]
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 5}}, land]
        """)
    assert code == 0, summary["error"]


def test_the_end_says_what_securing_really_did_when_every_vehicle_is_gone(tmp_path, monkeypatch):
    faults = ", ".join(f"{{at_s: 14, vehicle: {k}, kind: kill}}" for k in (1, 2, 3, 4))
    code, summary, _rows, _swarm = fly(tmp_path, monkeypatch, "all-killed", f"""
        safety: {{on_vehicle_lost: hold}}
        faults: [{faults}]
        """)
    assert code == 1
    end = [e["text"] for e in summary["events"] if e["kind"] == "abort"][-1]
    assert "hold every vehicle; hold every vehicle" not in end
    assert end.endswith("hold failed for uav1-uav4: no answer within 2 s"), end


def test_a_new_formation_keeps_clear_of_a_lost_vehicle(tmp_path, monkeypatch):
    # uav3 is killed in a row; the next wedge, built for the three left, would put a slot next to where uav3
    # hovers: repulsion would hold that vehicle off its slot and the step would never settle.
    text = """\
        name: lost-then-wedge
        vehicles: 4
        spawn: {layout: row, spacing_m: 3}
        safety: {on_vehicle_lost: continue}
        faults: [{at_s: 10, vehicle: 3, kind: kill}]
        steps:
          - takeoff
          - formation: {shape: row, spacing_m: 3}
          - hold: {until: settled, timeout_s: 30}
          - hold: {duration_s: 8}
          - formation: {shape: wedge, spacing_m: 3}
          - hold: {until: settled, timeout_s: 30}
        """
    path = tmp_path / "m.yaml"
    path.write_text(textwrap.dedent(text))
    swarms: list[mock.MockSwarm] = []
    original = mock.mock_swarm_for
    monkeypatch.setattr(mock, "mock_swarm_for", lambda m, s=None: swarms.append(original(m, s)) or swarms[-1])
    log = tmp_path / "log"
    code = main(["fly", str(path), "--speed", "max", "--quiet", "--no-preflight", "--log", str(log), "--summary", str(tmp_path / "s.json")])
    summary = json.loads((tmp_path / "s.json").read_text())
    assert "link_lost" in [i["kind"] for i in summary["incidents"]]
    with open(log / "ticks.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["step"] == "6" and r["xd"] not in ("", "nan")]  # in the wedge
    lost = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows if r["vehicle"] == "uav3"])[-1]
    slots = {r["vehicle"]: np.array([float(r["xd"]), float(r["yd"]), float(r["zd"])]) for r in rows
             if r["vehicle"] != "uav3"}
    safe = 2.2  # the default repulsion safe distance L_safe
    for name, slot in slots.items():
        assert np.linalg.norm(slot - lost) >= safe, f"{name}'s slot {np.linalg.norm(slot - lost):.2f} m from uav3"
    wedge = [s for s in summary["steps"] if s["kind"] == "formation"][-1]
    assert wedge["t_settled_s"] is not None, "the wedge never settled"
    assert code == 0, summary["error"]  # the mission ends holding (the dead uav3 could not land)
    assert any(e["kind"] == "clearance" and "uav3" in e["text"] for e in summary["events"])


def test_a_vehicle_lost_while_the_swarm_lands_does_not_turn_the_landing_into_a_hold(tmp_path, monkeypatch):
    # uav3's telemetry freezes as the land step begins (its link up), and uav1 refuses the first land: while the
    # land is retried the loop takes uav3 for lost and the policy asks to hold every vehicle. Every vehicle has
    # accepted LAND by then: PX4 lands them, and the stop asked for is reported, not acted on.
    from swarmctl.fleet.fleet import Fleet

    original = Fleet.land

    async def land(self, timeout_s):
        self.vehicles[0].inject("refuse", command="land", times=1)
        self.vehicles[2].inject("freeze_telemetry")
        return await original(self, timeout_s)

    monkeypatch.setattr(Fleet, "land", land)
    code, summary, swarm = fly_text(tmp_path, monkeypatch, """\
        name: lost-while-landing
        vehicles: 3
        spawn: {layout: row, spacing_m: 3}
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 5}}, land]
        """)
    assert any(i["kind"] == "telemetry_stale" for i in summary["incidents"])
    assert not any(e["kind"] == "secure" for e in summary["events"]), summary["events"]
    assert any("not acted on, every vehicle is landing already" in e["text"] for e in summary["events"])
    assert code == 0, summary["error"]
    assert all(not v.state.armed for v in swarm.vehicles[:2])  # the two that were watched touched down


def test_a_vehicle_taken_out_of_the_formation_is_stopped_before_it_is_released(tmp_path, monkeypatch):
    # uav2's telemetry freezes while the formation moves at 2 m/s. The senders skip it from then on, so the last
    # setpoint it got would be the formation's command, which PX4 flies (and MAVSDK resends) until it leaves
    # offboard: it gets zero velocity first.
    released: dict[str, np.ndarray] = {}
    original = mock.MockVehicle.stop_offboard

    async def stop_offboard(self):
        released.setdefault(self.name, self._swarm.setpoint[self.index].copy())
        await original(self)

    monkeypatch.setattr(mock.MockVehicle, "stop_offboard", stop_offboard)
    _code, summary, _swarm = fly_text(tmp_path, monkeypatch, """\
        name: lost-mid-move
        vehicles: 3
        spawn: {layout: row, spacing_m: 3}
        safety: {on_vehicle_lost: continue}
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 4}},
                {move: {to: [30, 0], speed_mps: 2}}, land]
        faults: [{at_s: 16, vehicle: 2, kind: freeze_telemetry}]
        """)
    assert next(i["vehicles"] for i in summary["incidents"] if i["kind"] == "telemetry_stale") == ["uav2"]
    assert list(released) == ["uav2"] and np.all(released["uav2"] == 0.0), released


def test_a_vehicle_outside_the_geofence_is_stopped_and_asked_to_land_until_it_does(tmp_path, monkeypatch):
    landed_from: dict[str, np.ndarray] = {}
    asked: list[float] = []
    original = mock.MockVehicle.land

    async def land(self):
        landed_from.setdefault(self.name, self._swarm.setpoint[self.index].copy())
        if self.name == "uav4":
            asked.append(clock.now())
        await original(self)
        if self.name == "uav4":
            asked.append(-clock.now())  # accepted

    monkeypatch.setattr(mock.MockVehicle, "land", land)
    _code, summary, _swarm = fly_text(tmp_path, monkeypatch, """\
        name: fence-land-refused
        vehicles: 4
        spawn: {layout: row, spacing_m: 3}
        safety: {on_vehicle_lost: continue, geofence: {radius_m: 7, ceiling_m: 10, action: land}}
        faults:
          - {at_s: 9, vehicle: 4, kind: refuse, command: land, times: 2}
          - {at_s: 10, vehicle: 4, kind: gust, velocity: [0, 4, 0], duration_s: 3}
        steps:
          - takeoff
          - formation: {shape: row, spacing_m: 3}
          - hold: {until: settled, timeout_s: 30}
          - hold: {duration_s: 15}
          - land
        """)
    fenced = [i for i in summary["incidents"] if i["kind"] == "geofence"]
    assert fenced and fenced[0]["vehicles"] == ["uav4"]
    assert np.all(landed_from["uav4"] == 0.0)
    events = [e for e in summary["events"] if e["vehicles"] == ["uav4"]]
    assert any("land failed" in e["text"] and "asking again" in e["text"] for e in events)
    # refused twice, asked again each second, accepted the third time: long before the mission's own land step
    land_step = next(e["t_s"] for e in summary["events"] if e["kind"] == "land")
    by_fence = [t for t in asked if abs(t) < land_step - 2]
    assert len(by_fence) == 4 and -by_fence[3] == pytest.approx(by_fence[0] + 2.0, abs=0.1), asked
    assert summary["final"]["uav4"]["landed"]


def test_securing_lands_a_vehicle_that_will_not_hold(tmp_path, monkeypatch):
    # The mission ends holding; uav2 refuses HOLD every time. Left in offboard it would lose its setpoint stream
    # when the loop stops: it is landed instead.
    code, summary, swarm = fly_text(tmp_path, monkeypatch, """\
        name: will-not-hold
        vehicles: 3
        spawn: {layout: row, spacing_m: 3}
        faults: [{at_s: 1, vehicle: 2, kind: refuse, command: hold}]
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 3}}]
        """)
    assert code == 0
    modes = [v.state.mode for v in swarm.vehicles]
    assert modes[0] is FlightMode.HOLD and modes[2] is FlightMode.HOLD
    assert modes[1] is FlightMode.LAND or not swarm.vehicles[1].state.armed, modes
    assert any(e["text"] == "would not hold: landing instead" and e["vehicles"] == ["uav2"] for e in summary["events"])
    assert not any("still in OFFBOARD" in e["text"] for e in summary["events"])
    end = next(e["text"] for e in summary["events"] if e["kind"] == "end")
    assert end == "mission complete: hold sent to uav1, uav3; land for uav2", end


def test_securing_ends_the_stream_of_a_vehicle_that_obeys_nothing_with_zero_velocity(tmp_path, monkeypatch):
    _code, summary, swarm = fly_text(tmp_path, monkeypatch, """\
        name: obeys-nothing
        vehicles: 3
        spawn: {layout: row, spacing_m: 3}
        faults: [{at_s: 1, vehicle: 2, kind: refuse, command: hold}, {at_s: 1, vehicle: 2, kind: refuse, command: land}]
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 3}}]
        """)
    stuck = [e for e in summary["events"] if "still in OFFBOARD" in e["text"]]
    assert stuck and stuck[0]["vehicles"] == ["uav2"] and stuck[0]["kind"] == "error"
    assert np.all(swarm.setpoint[1] == 0.0)  # what MAVSDK would go on resending: a hover in place


def test_a_vehicle_without_a_position_when_formation_control_starts_is_left_to_the_safety_policy(tmp_path, monkeypatch):
    # uav2's estimate is lost in the climb: the controller cannot start from a NaN position, and the safety
    # policy (the others fly on) decides, not an internal error that lands everyone.
    code, summary, swarm = fly_text(tmp_path, monkeypatch, """\
        name: nan-at-takeoff
        vehicles: 3
        spawn: {layout: row, spacing_m: 3}
        safety: {on_vehicle_lost: continue}
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 5}}, land]
        faults: [{at_s: 4.5, vehicle: 2, kind: nan_telemetry}]
        """)
    assert code == 0, summary["error"]
    assert [i["vehicles"] for i in summary["incidents"] if i["kind"] == "bad_telemetry"] == [["uav2"]]
    # It entered offboard with the others: it is released from there, not left to PX4's offboard-loss failsafe.
    assert not [e for e in summary["events"] if e["kind"] == "autopilot" and "Failsafe" in e["text"]]
    assert all(not v.state.armed for v in swarm.vehicles)


def test_a_second_cancellation_while_securing_does_not_leave_the_landing_half_commanded(run_sim):
    # How the study tools fly (no signal handlers of their own): the runner's first Ctrl-C cancels the flight,
    # and the second cancels it again while the land commands are on their way.
    import asyncio

    from swarmctl.mission import parse_mission
    from swarmctl.mission.replay import MissionRun, build_fleet, fly_mission

    mission = parse_mission(textwrap.dedent("""\
        name: cancelled-twice
        vehicles: 3
        spawn: {layout: row, spacing_m: 3}
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 20}}, land]
        """), source="<test>")

    async def go():
        async with mock.mock_swarm_for(mission) as swarm:
            run = MissionRun(mission, build_fleet(mission, swarm.vehicles), "mock")
            flying = asyncio.create_task(fly_mission(run, handle_signals=False))
            while not run.fleet.state.in_offboard:
                await asyncio.sleep(0.05)
            await asyncio.sleep(1.0)
            flying.cancel()
            while not any(e["kind"] == "secure" for e in run.fleet.log.events):
                await asyncio.sleep(0.001)
            flying.cancel()
            await asyncio.wait([flying])
            return flying.cancelled(), [v.state for v in swarm.vehicles], run.fleet.log.events

    cancelled, states, events = run_sim(go())
    assert cancelled  # the caller's cancellation is still raised, after the swarm is secured
    assert all(st.mode is FlightMode.LAND or not st.armed for st in states), [st.mode for st in states]
    assert any("cancelled while securing: the land is seen through first" in e["text"] for e in events)


def test_vehicles_that_accepted_the_land_go_on_landing_when_another_refuses_it(tmp_path, monkeypatch):
    # With on_command_refused: hold, uav2's refusal makes the mission hold every vehicle: uav1 and uav3 had
    # accepted the land already, and holding them in the air is no safer.
    from swarmctl.mission import replay

    async def no_descent(*args):  # PX4 lands from altitude (as after a hold in the shell, the loop stopped)
        return None

    monkeypatch.setattr(replay, "descend_in_formation", no_descent)
    _code, summary, swarm = fly_text(tmp_path, monkeypatch, """\
        name: partial-land
        vehicles: 3
        altitude_m: 20
        spawn: {layout: row, spacing_m: 3}
        safety: {on_command_refused: hold}
        faults: [{at_s: 1, vehicle: 2, kind: refuse, command: land}]
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 3}}, land]
        """)
    for v in (swarm.vehicles[0], swarm.vehicles[2]):
        assert v.state.mode is FlightMode.LAND or not v.state.armed, [(v.name, v.state.mode) for v in swarm.vehicles]
    secured = next(e["text"] for e in summary["events"] if e["kind"] == "secured")
    assert "land for uav1, uav3" in secured, secured


def test_the_hold_at_the_end_says_which_vehicle_is_landing_instead(tmp_path, monkeypatch):
    _code, summary, _swarm = fly_text(tmp_path, monkeypatch, """\
        name: fence-then-hold
        vehicles: 4
        altitude_m: 10
        spawn: {layout: row, spacing_m: 3}
        safety: {on_vehicle_lost: continue, geofence: {radius_m: 7, ceiling_m: 12, action: land}}
        faults: [{at_s: 12, vehicle: 4, kind: gust, velocity: [0, 4, 0], duration_s: 3}]
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {until: settled, timeout_s: 30}},
                {hold: {duration_s: 8}}]
        """)
    end = next(e["text"] for e in summary["events"] if e["kind"] == "end")
    assert end == "mission complete: hold sent to uav1-uav3; land for uav4", end


def test_a_lost_vehicle_that_obeyed_hold_is_not_said_to_be_stuck_in_offboard(tmp_path, monkeypatch, capsys):
    # uav3's telemetry froze (its last mode OFFBOARD); it obeyed the hold. Only fresh telemetry says a mode.
    _code, summary, swarm = fly_text(tmp_path, monkeypatch, """\
        name: frozen-then-hold
        vehicles: 3
        spawn: {layout: row, spacing_m: 3}
        safety: {on_vehicle_lost: hold}
        faults: [{at_s: 12, vehicle: 3, kind: freeze_telemetry}]
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 20}}, land]
        """)
    assert swarm.vehicles[2].state.mode is FlightMode.HOLD
    assert not [e for e in summary["events"] if "OFFBOARD" in e["text"]], summary["events"]


def test_the_console_names_a_vehicle_once_in_the_securing_lines(tmp_path, capsys):
    path = tmp_path / "m.yaml"
    path.write_text(textwrap.dedent("""\
        name: will-not-hold
        vehicles: 3
        spawn: {layout: row, spacing_m: 3}
        faults: [{at_s: 1, vehicle: 2, kind: refuse, command: hold}]
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 3}}]
        """))
    main(["fly", str(path), "--speed", "max", "--no-preflight"])
    lines = [line for line in capsys.readouterr().err.splitlines() if "would not hold" in line]
    assert lines and lines[0].endswith("] uav2: would not hold: landing instead"), lines
