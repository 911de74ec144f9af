"""The mock swarm steps every vehicle as one set of arrays: it flies exactly as the per-vehicle mock did (a
recorded trace), builds telemetry objects only when read, and its plural calls do what the per-vehicle ones do."""

from __future__ import annotations

import asyncio
import json
import math

import numpy as np
import pytest

from swarmctl.vehicles.base import EMPTY_TELEMETRY, FlightMode, find_batch, telemetry_arrays
from swarmctl.vehicles.mock import MockSwarm
from tests.vehicles import mock_scenario


@pytest.fixture(scope="module")
def reference():
    return json.loads(mock_scenario.REFERENCE.read_text())


@pytest.mark.parametrize("variant", mock_scenario.VARIANTS)
def test_the_seeded_scenario_flies_as_the_per_vehicle_mock_did(reference, variant):
    flown = json.loads(json.dumps(mock_scenario.run(variant)))  # the same float and NaN text as recorded
    recorded = reference[variant]
    assert flown["outcomes"] == recorded["outcomes"]
    assert flown["nonfinite_setpoints"] == recorded["nonfinite_setpoints"]
    assert flown["changes"] == recorded["changes"]  # every mode, arming and link change, to the physics step
    assert len(flown["trace"]) == len(recorded["trace"])
    for now, then in zip(flown["trace"], recorded["trace"]):
        assert now["t"] == then["t"]
        np.testing.assert_allclose(now["true_p"], then["true_p"], rtol=0, atol=1e-9)
        for mine, theirs in zip(now["vehicles"], then["vehicles"]):
            assert mine[0] == theirs[0] and mine[3] == pytest.approx(theirs[3], nan_ok=True)
            np.testing.assert_allclose(mine[1] + mine[2], theirs[1] + theirs[2], rtol=0, atol=1e-9)


def test_the_scenario_covers_what_the_mock_does(reference):
    changes = "\n".join(reference["latency-hold"]["changes"])
    for seen in ("TAKEOFF True", "OFFBOARD True", "LAND True", "HOLD False", "TAKING_OFF", "LANDING", "ON_GROUND",
                 "IN_AIR True False"):
        assert seen in changes
    assert "LAND True | OFFBOARD" in "\n".join(reference["land-on-loss"]["changes"])  # the LAND loss action


def test_telemetry_objects_are_built_when_read_and_kept_until_a_new_sample(run_sim):
    async def main():
        async with MockSwarm(3) as swarm:
            v = swarm.vehicles[0]
            before = v.telemetry
            await v.connect(5.0)
            first = v.telemetry
            same = v.telemetry
            await asyncio.sleep(0.06)  # past the next sample at 20 Hz (which may fall on this very instant)
            return before, first, same, v.telemetry

    before, first, same, later = run_sim(main())
    assert before is EMPTY_TELEMETRY
    assert first is same and first.connected
    assert later is not first and later.timestamp_s > first.timestamp_s


def test_the_plural_calls_match_the_per_vehicle_ones(run_sim):
    async def main():
        async with MockSwarm(4) as swarm:
            await asyncio.gather(*(v.connect(5.0) for v in swarm.vehicles))
            batch, rows = find_batch(swarm.vehicles)
            arrays = batch.telemetry_arrays(rows)
            objects = telemetry_arrays([v.telemetry for v in swarm.vehicles])
            swarm.vehicles[3].inject("drop_link")
            velocities = np.array([[1.0, 0.0, 0.0], [math.nan, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 3.0]])
            await batch.set_velocities_ned(rows[[0, 1, 3]], velocities[[0, 1, 3]], 0.0)
            await swarm.vehicles[2].set_velocity_ned((0.0, 2.0, 0.0), 0.0)
            return swarm, arrays, objects

    swarm, arrays, objects = run_sim(main())
    for field in ("timestamp_s", "position_ned", "velocity_ned", "connected", "armed", "landed", "flight_mode"):
        assert np.array_equal(getattr(arrays, field), getattr(objects, field)), field
    assert list(arrays.flight_mode) == [FlightMode.HOLD] * 4
    assert [v.nonfinite_setpoints for v in swarm.vehicles] == [1 if k == 1 else 0 for k in range(4)]
    assert np.array_equal(swarm.setpoint, [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
    sent = np.isfinite(swarm.last_setpoint_at)
    assert list(sent) == [True, False, True, False]  # NaN refused; a dead link loses its setpoint


def test_a_vehicle_whose_setpoint_call_was_replaced_is_not_batched():
    swarm = MockSwarm(2)
    assert find_batch(swarm.vehicles) is not None

    async def replaced(velocity_ned, yaw_deg):
        return None

    swarm.vehicles[1].set_velocity_ned = replaced  # type: ignore[method-assign]
    assert swarm.vehicles[1].batch() is None and find_batch(swarm.vehicles) is None
    assert find_batch(swarm.vehicles[:1]) is not None
    assert find_batch([swarm.vehicles[0], MockSwarm(1).vehicles[0]]) is None  # two swarms: no one batch
