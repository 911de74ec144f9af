"""Faults over real MAVSDK against the PX4-like simulator: link loss, a refused command, a killed vehicle.

After each, every vehicle that still answers ends holding or landed, the incident is in the summary, and no
non-finite setpoint was sent. Real time over UDP; every wait is bounded.
"""

from __future__ import annotations

import asyncio
import time

import numpy as np
import pytest

from swarmctl.mission import parse_mission
from swarmctl.mission.replay import MissionRun, build_fleet, fly_mission
from swarmctl.sim.px4 import MAV
from swarmctl.sim.swarm import SimSwarm, free_udp_port_block
from swarmctl.vehicles.mavsdk import MavsdkSwarm, px4_sitl_urls

pytestmark = [pytest.mark.slow, pytest.mark.timeout(180)]

MISSION = """\
name: px4-fault-{name}
vehicles: 3
altitude_m: 3
safety: {{on_vehicle_lost: {policy}}}
steps:
  - takeoff
  - formation: {{shape: row, spacing_m: 3}}
  - hold: {{until: settled, timeout_s: 30}}
  - hold: {{duration_s: 10}}
  - land
"""


async def fly(name: str, policy: str, fault) -> tuple[int, dict, SimSwarm]:
    mission = parse_mission(MISSION.format(name=name, policy=policy), source=f"<{name}>")
    base = free_udp_port_block(3, host="0.0.0.0")
    async with SimSwarm(3, base_port=base, layout="row", spacing_m=3.0, params={"COM_OBL_RC_ACT": 5}) as sim:
        async with MavsdkSwarm(px4_sitl_urls(3, base)) as swarm:
            fleet = build_fleet(mission, swarm.vehicles)
            run = MissionRun(mission, fleet, "mavsdk")
            sent: list = []
            original_tick = fleet._tick

            def tick(t, dt, stalled):
                original_tick(t, dt, stalled)
                sent.append(fleet.last_command.copy())

            fleet._tick = tick  # watch every command the loop hands to the vehicles
            injector = asyncio.create_task(fault(sim, run))
            code = await fly_mission(run, handle_signals=False)
            injector.cancel()
            summary = run.summary()
        assert all(np.isfinite(c).all() for c in sent), "a non-finite setpoint was sent"
        return code, summary, sim


async def after_formation(run: MissionRun, seconds: float) -> None:
    while run.fleet.settle.settled is False or run.fleet.target is None or run.fleet.target.shape != "row":
        await asyncio.sleep(0.1)
    await asyncio.sleep(seconds)


def safe(sim: SimSwarm, exclude: tuple[int, ...] = ()) -> None:
    for k, v in enumerate(sim.vehicles):
        if k in exclude:
            continue
        assert (not v.armed) or v.mode.name in ("HOLD", "LAND"), f"vehicle {k + 1} left in {v.mode.name}"


def test_link_loss_over_mavsdk():
    async def fault(sim, run):
        await after_formation(run, 1.0)
        sim.vehicles[1].drop_link(duration_s=5.0)

    code, summary, sim = asyncio.run(fly("link", "continue", fault))
    assert code == 0, summary["error"]
    kinds = [i["kind"] for i in summary["incidents"]]
    assert "telemetry_stale" in kinds and "link_lost" in kinds
    assert summary["all_landed"]
    safe(sim)


def test_refused_takeoff_over_mavsdk():
    async def fault(sim, run):
        sim.vehicles[2].refuse_command(MAV.MAV_CMD_NAV_TAKEOFF, times=100)

    code, summary, sim = asyncio.run(fly("refused", "hold", fault))
    assert code == 1
    assert "uav3" in summary["error"] and "takeoff" in summary["error"]
    assert summary["all_landed"]
    safe(sim)


def test_killed_vehicle_over_mavsdk():
    async def fault(sim, run):
        await after_formation(run, 1.0)
        sim.vehicles[0].kill()

    code, summary, sim = asyncio.run(fly("killed", "land", fault))
    assert code == 1 and "uav1" in summary["error"]
    assert "link_lost" in [i["kind"] for i in summary["incidents"]]
    safe(sim, exclude=(0,))
    assert all(not v.armed for v in sim.vehicles[1:])  # the others were landed


def test_a_stall_of_the_ground_station_loses_no_vehicle_over_mavsdk():
    # The event loop blocks for longer than stale_s: the telemetry waits unread, so no vehicle was silent.
    async def fault(sim, run):
        await after_formation(run, 1.0)
        asyncio.get_running_loop().call_soon(time.sleep, 0.8)

    code, summary, sim = asyncio.run(fly("stall", "hold", fault))
    kinds = [i["kind"] for i in summary["incidents"]]
    assert code == 0, summary["error"]
    assert "loop_stall" in kinds and "telemetry_stale" not in kinds, kinds
    assert summary["all_landed"]
    safe(sim)
