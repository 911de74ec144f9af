"""The fleet's tasks have an owner: errors of background safety actions and of setpoint senders stop the flight
with their reason, and stopping the loop never swallows the caller's own cancellation. Mock, simulated time."""

from __future__ import annotations

import asyncio
import json
import textwrap

import pytest

from swarmctl import clock
from swarmctl.cli import main
from swarmctl.errors import SwarmError
from swarmctl.mission.replay import build_fleet
from swarmctl.shell import shell_mission
from swarmctl.vehicles import mock


def with_fleet(body):
    async def go():
        mission = shell_mission(2)
        async with mock.mock_swarm_for(mission) as swarm:
            fleet = build_fleet(mission, swarm.vehicles)
            return await body(fleet)

    return clock.run(go(), float("inf"))


def test_a_background_action_that_fails_unexpectedly_stops_the_flight_with_its_reason():
    async def body(fleet):
        async def broken() -> None:
            await asyncio.sleep(0.1)
            raise RuntimeError("release logic broke")

        fleet._spawn(broken())
        await asyncio.sleep(0.5)
        with pytest.raises(SwarmError, match="release logic broke"):
            fleet.check()
        await fleet.stop_loop()

    with_fleet(body)


def test_stopping_the_loop_does_not_swallow_the_callers_cancellation():
    async def body(fleet):
        async def slow_to_stop() -> None:
            try:
                await asyncio.sleep(100.0)
            except asyncio.CancelledError:
                await asyncio.sleep(5.0)  # e.g. a last command to a vehicle that does not answer
                raise

        fleet._spawn(slow_to_stop())
        await asyncio.sleep(0.1)
        stopping = asyncio.create_task(fleet.stop_loop())
        await asyncio.sleep(0.1)
        stopping.cancel()
        await asyncio.sleep(0.5)
        cancelled = stopping.done() and stopping.cancelled()
        await asyncio.wait([stopping])
        await asyncio.sleep(6.0)
        return cancelled

    assert with_fleet(body)


def test_a_setpoint_sender_that_dies_stops_the_flight_and_lands(tmp_path, monkeypatch):
    original = mock.MockVehicle.set_velocity_ned

    async def set_velocity_ned(self, velocity_ned, yaw_deg):
        if self.name == "uav2" and clock.now() > 12.0:
            raise RuntimeError("encoder fault")
        return await original(self, velocity_ned, yaw_deg)

    monkeypatch.setattr(mock.MockVehicle, "set_velocity_ned", set_velocity_ned)
    path = tmp_path / "m.yaml"
    path.write_text(textwrap.dedent("""\
        name: sender-dies
        vehicles: 3
        steps: [takeoff, {formation: {shape: row, spacing_m: 3}}, {hold: {duration_s: 30}}, land]
        """))
    code = main(["fly", str(path), "--speed", "max", "--quiet", "--no-preflight", "--summary", str(tmp_path / "s.json")])
    summary = json.loads((tmp_path / "s.json").read_text())
    assert code == 1
    assert "setpoints-uav2 failed" in summary["error"] and "encoder fault" in summary["error"], summary["error"]
    assert summary["all_landed"]
