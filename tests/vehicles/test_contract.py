"""One contract for every vehicle backend: the same flight, the same assertions, on the mock swarm and on real
MAVSDK talking to the PX4-like MAVLink simulator.

The mock runs in simulated time; MAVSDK + simulator in real time over UDP. Every wait is bounded.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

import numpy as np
import pytest

from swarmctl import clock
from swarmctl.errors import CommandRefused
from swarmctl.vehicles.base import FlightMode, Vehicle

pytestmark = pytest.mark.timeout(120)

ALTITUDE_M = 3.0


async def wait_until(condition: Callable[[], bool], timeout_s: float, what: str) -> None:
    try:
        async with asyncio.timeout(timeout_s):
            while not condition():
                await asyncio.sleep(0.05)
    except TimeoutError:
        raise AssertionError(f"not within {timeout_s} s: {what}") from None


async def stream(vehicle: Vehicle, velocity: tuple[float, float, float], seconds: float) -> None:
    for _ in range(round(seconds * 20)):
        await vehicle.set_velocity_ned(velocity, 0.0)
        await asyncio.sleep(0.05)


@dataclass(frozen=True)
class LinkFaults:
    """Backend-specific hooks: cut and restore vehicle k's link, and read its true flight mode (not telemetry)."""

    drop: Callable[[int], None]
    restore: Callable[[int], None]
    true_mode: Callable[[int], str]


@contextlib.asynccontextmanager
async def mock_backend() -> AsyncIterator[tuple[list[Vehicle], LinkFaults]]:
    from swarmctl.vehicles.mock import MockSwarm

    async with MockSwarm(2) as swarm:
        faults = LinkFaults(
            drop=lambda k: swarm.vehicles[k].inject("drop_link"),
            restore=lambda k: swarm.vehicles[k].inject("restore_link"),
            true_mode=lambda k: swarm.vehicles[k].state.mode.value,
        )
        yield list(swarm.vehicles), faults


@contextlib.asynccontextmanager
async def mavsdk_backend() -> AsyncIterator[tuple[list[Vehicle], LinkFaults]]:
    from swarmctl.sim.swarm import SimSwarm, free_udp_port_block
    from swarmctl.vehicles.mavsdk import MavsdkSwarm, px4_sitl_urls

    base = free_udp_port_block(2, host="0.0.0.0")
    # COM_OBL_RC_ACT=5: Hold on offboard loss, the setting sitl/ and the README recommend for formation work.
    async with (
        SimSwarm(2, base_port=base, params={"COM_OBL_RC_ACT": 5}) as sim,
        MavsdkSwarm(px4_sitl_urls(2, base)) as swarm,
    ):
        faults = LinkFaults(
            drop=lambda k: sim.vehicles[k].drop_link(),
            restore=lambda k: sim.vehicles[k].restore_link(),
            true_mode=lambda k: sim.vehicles[k].mode.name,
        )
        yield list(swarm.vehicles), faults


BACKENDS = {
    "mock": (mock_backend, lambda coro: clock.run(coro, math.inf)),
    "mavsdk+sim": (mavsdk_backend, asyncio.run),
}


def position(v: Vehicle) -> np.ndarray:
    return np.array(v.telemetry.position_ned)


async def contract_flight(open_backend) -> None:
    async with open_backend() as (vehicles, faults):
        await asyncio.gather(*(v.connect(20.0) for v in vehicles))
        v, other = vehicles
        t = v.telemetry
        assert t.connected and not t.armed and t.landed
        assert np.all(np.isfinite(t.position_ned))

        with pytest.raises(CommandRefused, match=v.name):
            await v.start_offboard()  # no setpoint stream yet: PX4 refuses

        await v.arm()
        await wait_until(lambda: v.telemetry.armed, 3.0, "armed in telemetry")
        await v.takeoff(ALTITUDE_M)
        assert v.telemetry.flight_mode is FlightMode.HOLD
        assert -v.telemetry.position_ned[2] == pytest.approx(ALTITUDE_M, abs=0.5)
        assert other.telemetry.landed and not other.telemetry.armed  # commands go to one vehicle only

        await stream(v, (0.0, 0.0, 0.0), 0.5)
        await v.start_offboard()
        await wait_until(lambda: v.telemetry.flight_mode is FlightMode.OFFBOARD, 3.0, "OFFBOARD")
        start = position(v)
        await stream(v, (1.0, 0.0, 0.0), 3.0)
        moved = position(v) - start
        assert moved[0] > 1.5 and abs(moved[1]) < 0.5  # flew north under the velocity setpoint
        assert v.telemetry.velocity_ned[0] == pytest.approx(1.0, abs=0.3)

        # Offboard loss: the link drops while we keep streaming (as the fleet does); after more than
        # COM_OF_LOSS_T without setpoints the vehicle holds; when the link returns, setpoints arrive again and
        # it re-enters OFFBOARD by itself. The stream outlasts every wait: it stops once OFFBOARD is back.
        streaming = asyncio.create_task(stream(v, (0.0, 0.0, 0.0), 60.0))
        try:
            faults.drop(0)
            await wait_until(lambda: faults.true_mode(0) == "HOLD", 4.0, "Hold after offboard loss")
            faults.restore(0)
            await wait_until(lambda: v.telemetry.connected, 5.0, "link back")
            await wait_until(lambda: v.telemetry.flight_mode is FlightMode.OFFBOARD, 4.0, "OFFBOARD resumed")
        finally:
            streaming.cancel()
            await asyncio.gather(streaming, return_exceptions=True)

        await v.hold()
        await wait_until(lambda: v.telemetry.flight_mode is FlightMode.HOLD, 3.0, "HOLD")
        held = position(v)
        await asyncio.sleep(2.0)
        assert np.linalg.norm(position(v) - held) < 0.5

        await v.land()
        await wait_until(lambda: v.telemetry.landed and not v.telemetry.armed, 40.0, "landed and disarmed")
        assert abs(v.telemetry.position_ned[2]) < 0.3


@pytest.mark.parametrize("backend", list(BACKENDS))
def test_vehicle_contract(backend):
    open_backend, runner = BACKENDS[backend]
    runner(contract_flight(open_backend))
