"""The fleet's plural path: on a backend with a SwarmBatch (the mock swarm) one sender hands every command over
in one call per tick, with the per-vehicle senders' rules, and the flight is the same as through per-vehicle
senders. Mock, simulated time."""

from __future__ import annotations

import csv
import json
import textwrap
from dataclasses import replace

import numpy as np

from swarmctl import clock
from swarmctl.cli import main
from swarmctl.control import law as law_module
from swarmctl.mission.replay import build_fleet
from swarmctl.shell import shell_mission
from swarmctl.vehicles import mock

MISSION = """\
name: batch
vehicles: 4
spawn: {layout: row, spacing_m: 3}
safety: {on_vehicle_lost: continue, rejoin: auto, rejoin_after_s: 1.0}
wind: {mean: [0.0, 0.5, 0.0], gust_std: 0.3}
noise: {position_std_m: 0.02}
seed: 3
steps: [takeoff, {formation: {shape: wedge, spacing_m: 3}}, {hold: {duration_s: 12}}, land]
faults: [{at_s: 12, vehicle: 2, kind: drop_link, duration_s: 3}]
"""


def fly(tmp_path, name, text=MISSION):
    path = tmp_path / f"{name}.yaml"
    path.write_text(textwrap.dedent(text))
    log = tmp_path / name
    code = main(["fly", str(path), "--speed", "max", "--quiet", "--no-preflight", "--log", str(log),
                 "--summary", str(tmp_path / f"{name}.json")])
    summary = json.loads((tmp_path / f"{name}.json").read_text())
    with open(log / "ticks.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return code, summary, rows


def record_batches(monkeypatch):
    """Every call of the mock's plural send: (time, rows, velocities)."""
    calls: list[tuple[float, list[int], np.ndarray]] = []
    original = mock.MockSwarm.set_velocities_ned

    async def recording(self, rows, velocities_ned, yaw_deg):
        calls.append((clock.now(), [int(r) for r in rows], np.array(velocities_ned)))
        await original(self, rows, velocities_ned, yaw_deg)

    monkeypatch.setattr(mock.MockSwarm, "set_velocities_ned", recording)
    return calls


def test_the_mock_swarm_is_driven_through_one_sender_and_one_call_per_tick():
    async def go():
        mission = shell_mission(3)
        async with mock.mock_swarm_for(mission) as swarm:
            fleet = build_fleet(mission, swarm.vehicles)
            return fleet._batch

    batch = clock.run(go(), float("inf"))
    assert batch is not None and list(batch[1]) == [0, 1, 2]


def test_the_flight_is_the_same_through_the_batch_as_through_per_vehicle_senders(tmp_path, monkeypatch):
    calls = record_batches(monkeypatch)
    code, summary, batched = fly(tmp_path, "batched")
    assert code == 0, summary["error"]
    assert calls  # the batch was used
    monkeypatch.setattr(mock.MockVehicle, "batch", lambda self: None)
    sent = len(calls)
    code, other, per_vehicle = fly(tmp_path, "per-vehicle")
    assert code == 0 and len(calls) == sent  # ... and here it was not
    assert summary["incidents"] == other["incidents"] and summary["steps"] == other["steps"]
    # Every tick of every vehicle to the last digit until the landing. There a land command and a physics step
    # fall on the same simulated instant, and asyncio orders such timers by its heap, which the per-vehicle
    # senders' own timeouts change: a vehicle may then begin its descent one physics step (10 ms) apart.
    t_land = next(e["t_s"] for e in summary["events"] if e["kind"] == "land")
    assert len(batched) == len(per_vehicle)
    flying = [(a, b) for a, b in zip(batched, per_vehicle) if float(a["t_s"]) < t_land]
    assert len(flying) > 1000 and all(a == b for a, b in flying)
    # One physics step apart, positions differ by millimetres; so do velocities, except where one of the two has
    # just touched down (the ground stops it within that step).
    for a, b in zip(batched, per_vehicle):
        assert a["t_s"] == b["t_s"] and a["vehicle"] == b["vehicle"]
        assert np.allclose([float(a[c]) for c in "xyz"], [float(b[c]) for c in "xyz"], atol=0.05)
        if max(float(a["z"]), float(b["z"])) < -0.1:
            assert np.allclose([float(a[c]) for c in ("vx", "vy", "vz")], [float(b[c]) for c in ("vx", "vy", "vz")],
                               atol=0.05)


def test_a_vehicle_released_to_hold_gets_no_setpoint_from_the_batch(tmp_path, monkeypatch):
    calls = record_batches(monkeypatch)
    code, summary, _ = fly(tmp_path, "released")
    assert code == 0, summary["error"]
    kinds = [i["kind"] for i in summary["incidents"]]
    assert "telemetry_stale" in kinds and "rejoin" in kinds
    lost = next(i["t_s"] for i in summary["incidents"] if i["kind"] == "telemetry_stale")
    back = next(i["t_s"] for i in summary["incidents"] if i["kind"] == "rejoin")
    without = [k for k, (_, rows, _) in enumerate(calls) if 1 not in rows]  # uav2 is row 1
    assert without and without == list(range(without[0], without[-1] + 1))  # one spell, while it was out
    assert abs(len(without) - (back - lost) * 20) <= 2  # 20 Hz: every tick from its release to its rejoin
    assert 1 in calls[without[0] - 1][1] and 1 in calls[without[-1] + 1][1]
    assert all(np.isfinite(v).all() for _, _, v in calls)


def test_a_nonfinite_command_never_reaches_a_vehicle_through_the_batch(tmp_path, monkeypatch):
    calls = record_batches(monkeypatch)
    original = law_module.FormationLaw.compute
    started: dict[str, float] = {}

    def compute(self, desired, measured, *inputs):
        out = original(self, desired, measured, *inputs)
        started.setdefault("t0", clock.now())
        if 3.0 < clock.now() - started["t0"] < 4.0:
            command = out.command.copy()
            command[2] = np.nan
            return replace(out, command=command)
        return out

    monkeypatch.setattr(law_module.FormationLaw, "compute", compute)
    swarms: list[mock.MockSwarm] = []
    capture = mock.mock_swarm_for
    monkeypatch.setattr(mock, "mock_swarm_for", lambda m, s=None: swarms.append(capture(m, s)) or swarms[-1])
    code, summary, _ = fly(tmp_path, "nonfinite", MISSION.replace("faults: [", "# [").replace("rejoin: auto", "rejoin: never"))
    assert code == 0, summary["error"]
    assert summary["nonfinite_commands_blocked"] > 0
    assert all(np.isfinite(v).all() for _, _, v in calls)
    zeros = [v[rows.index(2)] for _, rows, v in calls if 2 in rows and not v[rows.index(2)].any()]
    assert zeros  # the vehicle was sent zero velocity instead
    assert all(v.nonfinite_setpoints == 0 for v in swarms[0].vehicles)


def test_a_batch_sender_that_dies_stops_the_flight_and_lands(tmp_path, monkeypatch):
    original = mock.MockSwarm.set_velocities_ned

    async def broken(self, rows, velocities_ned, yaw_deg):
        if clock.now() > 12.0:
            raise RuntimeError("encoder fault")
        await original(self, rows, velocities_ned, yaw_deg)

    monkeypatch.setattr(mock.MockSwarm, "set_velocities_ned", broken)
    code, summary, _ = fly(tmp_path, "dies", MISSION.replace("faults: [", "# ["))
    assert code == 1
    assert "setpoints failed" in summary["error"] and "encoder fault" in summary["error"], summary["error"]
    assert summary["all_landed"]


def test_telemetry_to_setpoint_latency_is_measured_on_both_sender_paths(tmp_path, monkeypatch):
    """From a sample's arrival to the setpoint computed from it being handed over: in simulated time that is
    the sample's age at the tick, so between 0 and the telemetry period (20 Hz on the mock) plus a tick."""
    figures = []
    for name in ("batched", "per-vehicle"):
        if name == "per-vehicle":
            monkeypatch.setattr(mock.MockVehicle, "batch", lambda self: None)
        code, summary, _ = fly(tmp_path, name)
        assert code == 0, summary["error"]
        loop = summary["loop"]
        figures.append((loop["latency_p50_ms"], loop["latency_p99_ms"]))
    for p50, p99 in figures:
        assert 0.0 <= p50 <= p99 <= 1e3 / 20 + 1e3 / 50
        assert p99 > 1.0  # samples do age between the telemetry's 20 Hz and the loop's 50 Hz
    assert figures[0] == figures[1]
