"""The mock backend behaves like PX4 where a ground station can tell."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from swarmctl.clock import now
from swarmctl.control.dynamics import WindParams
from swarmctl.errors import CommandRefused, CommandTimeout, ConnectError
from swarmctl.vehicles.base import FlightMode, LandedState, Vehicle
from swarmctl.vehicles.mock import MockSettings, MockSwarm, spawn_positions


def test_mock_vehicle_implements_the_interface():
    swarm = MockSwarm(2)
    assert all(isinstance(v, Vehicle) for v in swarm.vehicles)
    assert [v.name for v in swarm.vehicles] == ["uav1", "uav2"]


def test_spawn_grid_is_centred_and_spaced():
    p = spawn_positions(4, "grid", 3.0)
    assert np.allclose(p.mean(axis=0), 0.0)
    d = np.linalg.norm(p[:, None] - p[None], axis=2) + np.eye(4) * 99
    assert d.min() == pytest.approx(3.0)
    with pytest.raises(ValueError, match="grid, row or column"):
        spawn_positions(3, "spiral")


def test_arming_refused_until_ready_then_takeoff_climbs_and_holds(run_sim):
    async def main():
        async with MockSwarm(1, settings=MockSettings(boot_s=2.0)) as swarm:
            v = swarm.vehicles[0]
            connecting = asyncio.create_task(v.connect(10.0))
            await asyncio.sleep(0.5)
            with pytest.raises(CommandRefused, match="not ready"):
                await v.arm()
            await connecting
            await v.arm()
            await asyncio.sleep(0.1)  # telemetry arrives at 20 Hz
            assert v.telemetry.armed
            t0 = now()
            await v.takeoff(5.0)
            climb_time = now() - t0
            await asyncio.sleep(3.0)
            tel = v.telemetry
            return climb_time, tel

    climb_time, tel = run_sim(main())
    assert 2.0 < climb_time < 15.0  # climbs at MPC_TKO_SPEED, does not teleport
    assert tel.flight_mode is FlightMode.HOLD
    assert tel.position_ned[2] == pytest.approx(-5.0, abs=0.25)
    assert tel.in_air and tel.landed_state is LandedState.IN_AIR


def test_offboard_refused_without_stream_then_loss_falls_back_to_hold_and_resumes(run_sim):
    async def main():
        async with MockSwarm(1) as swarm:
            v = swarm.vehicles[0]
            await v.connect(10.0)
            await v.arm()
            await v.takeoff(3.0)
            with pytest.raises(CommandRefused, match="no setpoint stream"):
                await v.start_offboard()
            await v.set_velocity_ned((1.0, 0.0, 0.0), 0.0)
            await v.start_offboard()
            modes = []
            for _ in range(20):  # 2 s of streaming at 10 Hz
                await v.set_velocity_ned((1.0, 0.0, 0.0), 0.0)
                await asyncio.sleep(0.1)
            modes.append(v.telemetry.flight_mode)
            moved = v.telemetry.position_ned[0]
            await asyncio.sleep(1.6)  # the stream stops: more than COM_OF_LOSS_T
            modes.append(v.telemetry.flight_mode)
            await v.set_velocity_ned((0.0, 0.0, 0.0), 0.0)
            await asyncio.sleep(0.2)
            modes.append(v.telemetry.flight_mode)
            return modes, moved

    modes, moved = run_sim(main())
    assert modes == [FlightMode.OFFBOARD, FlightMode.HOLD, FlightMode.OFFBOARD]
    assert moved > 0.8  # it flew north under the velocity setpoint


def test_px4s_texts_for_a_refused_offboard_switch_and_the_offboard_loss_failsafe(run_sim):
    async def main():
        async with MockSwarm(2) as swarm:
            v, other = swarm.vehicles
            await asyncio.gather(v.connect(10.0), other.connect(10.0))
            await v.arm()
            await v.takeoff(2.0)
            assert v.take_messages() == []  # nothing said yet
            with pytest.raises(CommandRefused):
                await v.start_offboard()
            refused = v.take_messages()
            last_setpoint = now()
            await v.set_velocity_ned((0.0, 0.0, 0.0), 0.0)
            await v.start_offboard()
            await asyncio.sleep(1.6)  # the stream stops: more than COM_OF_LOSS_T
            failsafe = v.take_messages()
            return refused, failsafe, last_setpoint, v.take_messages(), other.take_messages(), v.telemetry

    refused, failsafe, last_setpoint, again, other, tel = run_sim(main())
    assert [(m.severity, m.text) for m in refused] == [
        ("CRITICAL", "Switching to Offboard is currently not possible")
    ]
    assert [(m.severity, m.text) for m in failsafe] == [("CRITICAL", "Failsafe activated")]  # PX4's words
    assert failsafe[0].warning
    # said when PX4's COM_OF_LOSS_T (1 s) ran out, not when it was taken
    assert last_setpoint + 1.0 < failsafe[0].time_s < last_setpoint + 1.1
    assert again == [] and other == []  # taken once; the other vehicle said nothing
    assert tel.flight_mode is FlightMode.HOLD


def test_a_failsafe_over_a_dropped_link_is_not_heard(run_sim):
    async def main():
        async with MockSwarm(1) as swarm:
            v = swarm.vehicles[0]
            await v.connect(10.0)
            await v.arm()
            await v.takeoff(2.0)
            await v.set_velocity_ned((0.0, 0.0, 0.0), 0.0)
            await v.start_offboard()
            v.inject("drop_link")
            await asyncio.sleep(1.6)
            lost = bool(swarm.offboard_failsafe[0]), v.take_messages()
            v.inject("restore_link")
            return lost

    failsafe, messages = run_sim(main())
    assert failsafe  # PX4 did fall back ...
    assert messages == []  # ... but its text went into the dead link


def test_land_descends_and_disarms(run_sim):
    async def main():
        async with MockSwarm(1) as swarm:
            v = swarm.vehicles[0]
            await v.connect(10.0)
            await v.arm()
            await v.takeoff(2.0)
            t0 = now()
            await v.land()
            while v.telemetry.armed:
                await asyncio.sleep(0.1)
                assert now() - t0 < 30
            return now() - t0, v.telemetry

    duration, tel = run_sim(main())
    assert duration > 2.0 / 0.7 * 0.8  # MPC_LAND_SPEED 0.7 m/s
    assert tel.landed and not tel.armed
    assert tel.position_ned[2] == pytest.approx(0.0, abs=0.05)


def test_faults_never_connect_drop_link_and_refuse(run_sim):
    async def main():
        async with MockSwarm(3) as swarm:
            a, b, c = swarm.vehicles
            a.inject("never_connect")
            with pytest.raises(ConnectError, match="uav1"):
                await a.connect(2.0)
            await b.connect(5.0)
            b.inject("refuse", command="arm", times=1)
            with pytest.raises(CommandRefused, match="arm refused"):
                await b.arm()
            await b.arm()  # the second try is accepted
            await c.connect(5.0)
            c.inject("drop_link")
            with pytest.raises(CommandTimeout):
                await c.arm()
            await asyncio.sleep(2.0)
            return c.telemetry.connected

    assert run_sim(main()) is False


def test_same_seed_same_flight_and_order_independent(run_sim):
    async def fly(seed):
        settings = MockSettings(wind=WindParams(gust_std=0.5))
        async with MockSwarm(3, settings=settings, seed=seed) as swarm:
            await asyncio.gather(*(v.connect(5.0) for v in swarm.vehicles))
            await asyncio.gather(*(v.arm() for v in swarm.vehicles))
            await asyncio.gather(*(v.takeoff(3.0) for v in swarm.vehicles))
            await asyncio.sleep(5.0)
            return swarm.dynamics.position.copy()

    p1 = run_sim(fly(7))
    p2 = run_sim(fly(7))
    p3 = run_sim(fly(8))
    assert np.array_equal(p1, p2)
    assert not np.array_equal(p1, p3)
