"""Real MAVSDK 4.x against the simulator: the equivalent of MAVSDK's own examples, one core for the swarm."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import mavsdk
import numpy as np
import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, System
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, OffboardError, VelocityNedYaw
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

from swarmctl.sim import Px4Mode, SimSwarm, free_udp_port_block
from swarmctl.sim.geo import geodetic_to_ned

mavsdk.log_subscribe(lambda level, message, file, line: True)  # keep MAVSDK's console output out of tests


@asynccontextmanager
async def connected(n: int, **options: object) -> AsyncIterator[tuple[SimSwarm, dict[int, System]]]:
    base = free_udp_port_block(n)
    async with SimSwarm(n, base_port=base, boot_delay_s=1.0, **options) as swarm:  # type: ignore[arg-type]
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as core:
            for k in range(n):
                await core.add_any_connection(f"udpin://0.0.0.0:{base + k}")
            systems: dict[int, System] = {}
            async with asyncio.timeout(10):
                while len(systems) < n:
                    for system in await core.get_systems():
                        if await system.has_autopilot():
                            systems[await system.get_system_id()] = system
                    await asyncio.sleep(0.1)
            yield swarm, systems


async def first(stream: AsyncIterator[object], predicate, timeout: float) -> object:  # type: ignore[no-untyped-def]
    async with asyncio.timeout(timeout):
        async for value in stream:
            if predicate(value):
                return value
    raise AssertionError("stream ended")


async def arm_and_take_off(system: System, altitude_m: float) -> None:
    telemetry, action = TelemetryAsync(system), ActionAsync(system)
    await first(telemetry.subscribe_health_all_ok(), bool, 10)
    await action.set_takeoff_altitude(altitude_m)
    await action.arm()
    await action.takeoff()
    await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.TAKEOFF, 5)
    await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 20)


async def test_connect_health_and_positions_of_four_vehicles() -> None:
    async with connected(4, spacing_m=6.0) as (_swarm, systems):
        assert sorted(systems) == [1, 2, 3, 4]
        positions = {}
        for sysid, system in systems.items():
            telemetry = TelemetryAsync(system)
            assert await first(telemetry.subscribe_health_all_ok(), bool, 10)
            health = await telemetry.health()
            assert health.is_armable and health.is_home_position_ok and health.is_global_position_ok
            position = await first(
                telemetry.subscribe_position(), lambda p: p.latitude_deg == p.latitude_deg, 5
            )
            positions[sysid] = (position.latitude_deg, position.longitude_deg, position.absolute_altitude_m)
            assert await telemetry.flight_mode() == FlightMode.HOLD
        origin = positions[1]
        for sysid, expected in zip((2, 3, 4), ((6, 0), (0, 6), (6, 6))):
            ned = geodetic_to_ned(origin, np.array(positions[sysid]))
            assert np.allclose(ned[:2], expected, atol=0.05)


async def test_arm_takeoff_land_one_vehicle_of_two() -> None:
    async with connected(2) as (swarm, systems):
        await arm_and_take_off(systems[2], 3.0)
        telemetry = TelemetryAsync(systems[2])
        position = await first(telemetry.subscribe_position(), lambda p: True, 5)
        assert position.relative_altitude_m == pytest.approx(3.0, abs=0.15)
        assert swarm.vehicles[1].params["MIS_TAKEOFF_ALT"] == 3.0
        assert not swarm.vehicles[0].armed and swarm.vehicles[0].position_ned[2] == 0.0
        await ActionAsync(systems[2]).land()
        await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.LAND, 5)
        await first(telemetry.subscribe_armed(), lambda armed: not armed, 20)
        assert not await telemetry.in_air()


async def test_offboard_velocity_loss_failsafe_and_resume() -> None:
    async with connected(1, speed_factor=2.0) as (swarm, systems):
        system = systems[1]
        telemetry, offboard = TelemetryAsync(system), OffboardAsync(system)
        with pytest.raises(OffboardError):
            await offboard.start()  # MAVSDK refuses by itself: no setpoint yet
        await arm_and_take_off(system, 2.5)
        await offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 5)
        # PX4's velocity loop: two thirds at once, then its integral closes the rest over seconds.
        velocity = await first(
            telemetry.subscribe_velocity_ned(), lambda v: abs(v.north_m_s - 1.0) < 0.1, 10
        )
        assert abs(velocity.east_m_s) < 0.02
        vehicle = swarm.vehicles[0]
        # Whether RTL was a failsafe, as the vehicle stood when it reported RTL: it re-enters OFFBOARD only
        # 0.25 s (wall) after the link is back, which a late wakeup here could miss.
        rtl_failsafe: list[bool] = []

        def on_sent(msg: Any) -> None:
            if msg.get_type() == "HEARTBEAT" and vehicle.mode is Px4Mode.RETURN_TO_LAUNCH:
                rtl_failsafe.append(vehicle.autopilot.failsafe)

        vehicle.add_listener(on_sent)
        vehicle.drop_link(3.0)  # simulated seconds: MAVSDK's 20 Hz resends stop reaching the vehicle
        await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.RETURN_TO_LAUNCH, 10)
        assert rtl_failsafe and all(rtl_failsafe)

        async def resume_stream() -> None:
            # MAVSDK's own resending stops once it sees the vehicle leave offboard; a ground station's stream
            # (the fleet's sender) goes on, and that is what PX4 resumes on.
            while True:
                await offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
                await asyncio.sleep(0.1)

        streaming = asyncio.create_task(resume_stream())
        try:
            await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.OFFBOARD, 10)
        finally:
            streaming.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await streaming
        assert vehicle.mode is Px4Mode.OFFBOARD and not vehicle.autopilot.failsafe
        await offboard.stop()
        await first(telemetry.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, 5)
