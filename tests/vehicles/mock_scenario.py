"""A seeded mock-swarm flight that exercises every mode and fault of the mock, recorded as a trace.

``tests/vehicles/mock_reference.json`` holds this trace as flown by the per-vehicle mock (before the swarm was
stepped as arrays), re-recorded once when a vehicle's waits stopped polling (the trace to the last digit and every
change the same; only the order of two events at one instant and one change seen 10 ms sooner differ);
``test_mock_vectorised.py`` flies it again and compares. Regenerate (only on purpose, when
the mock's behaviour is meant to change) with ``python -m tests.vehicles.mock_scenario``.
"""

from __future__ import annotations

import asyncio
import json
import math
from pathlib import Path
from typing import Any

from swarmctl import clock
from swarmctl.clock import now
from swarmctl.control.dynamics import DynamicsParams, WindParams
from swarmctl.errors import SwarmError
from swarmctl.vehicles.base import FlightMode
from swarmctl.vehicles.mock import MockSettings, MockSwarm

REFERENCE = Path(__file__).with_name("mock_reference.json")
RECORD_EVERY_S = 1.0
"""The trace: every vehicle's telemetry and true state this often (floats to 9 decimals)..."""
WATCH_EVERY_S = 0.01
"""... and every change of a vehicle's flags and modes (true and in telemetry), looked at this often."""


def _settings(variant: str) -> MockSettings:
    dynamics = DynamicsParams(position_noise_std_m=0.02, velocity_noise_std_mps=0.01, estimator_drift_std_mps=0.05)
    if variant == "latency-hold":
        return MockSettings(latency_s=0.03, dynamics=dynamics, wind=WindParams((0.3, -0.2, 0.0), 0.4, 1.5))
    return MockSettings(offboard_loss_action=FlightMode.LAND, dynamics=dynamics, wind=WindParams(gust_std=0.3))


def _rounded(values: Any) -> list[float]:
    return [round(float(x), 9) for x in values]


def _row(swarm: MockSwarm) -> dict[str, Any]:
    vehicles = []
    for v in swarm.vehicles:
        tel = v.telemetry
        vehicles.append([tel.timestamp_s, _rounded(tel.position_ned), _rounded(tel.velocity_ned), tel.battery_pct])
    return {"t": round(now(), 6), "true_p": [_rounded(p) for p in swarm.dynamics.position], "vehicles": vehicles}


def _flags(swarm: MockSwarm) -> list[str]:
    return [
        f"{v.state.mode.value} {v.state.armed} | {v.telemetry.flight_mode.value} {v.telemetry.armed} "
        f"{v.telemetry.landed_state.value} {v.telemetry.in_air} {v.telemetry.connected}"
        for v in swarm.vehicles
    ]


async def _stream(vehicle: Any, velocity: tuple[float, float, float], seconds: float) -> None:
    for _ in range(round(seconds * 20)):
        await vehicle.set_velocity_ned(velocity, 0.0)
        await asyncio.sleep(0.05)


async def _try(outcomes: list[str], what: str, call: Any) -> None:
    try:
        await call
        outcomes.append(f"{now():.2f} {what}: ok")
    except SwarmError as exc:
        outcomes.append(f"{now():.2f} {what}: {type(exc).__name__}: {exc}")


async def fly(variant: str) -> dict[str, Any]:
    """Five vehicles: boot refusal, takeoff, offboard refused then flown, a link drop (offboard loss and back),
    frozen and NaN telemetry, a gust, refusals, a hold, a kill, and a landing with disarm."""
    trace: list[dict[str, Any]] = []
    changes: list[str] = []
    outcomes: list[str] = []
    async with MockSwarm(5, settings=_settings(variant), seed=11) as swarm:

        async def record() -> None:
            while True:
                trace.append(_row(swarm))
                await asyncio.sleep(RECORD_EVERY_S)

        async def watch() -> None:
            last = [""] * len(swarm.vehicles)
            while True:
                for k, flags in enumerate(_flags(swarm)):
                    if flags != last[k]:
                        changes.append(f"{now():.2f} {swarm.vehicles[k].name} {flags}")
                        last[k] = flags
                await asyncio.sleep(WATCH_EVERY_S)

        recorder = asyncio.create_task(record())
        watcher = asyncio.create_task(watch())
        a, b, c, d, e = swarm.vehicles
        e.inject("never_connect")
        connecting = [asyncio.create_task(v.connect(5.0)) for v in (a, b, c, d)]
        await asyncio.sleep(0.3)
        await _try(outcomes, "a arm early", a.arm())
        await asyncio.gather(*connecting)
        await _try(outcomes, "e connect", e.connect(1.0))
        b.inject("refuse", command="arm", times=1)
        for v in (a, b, c, d):
            await _try(outcomes, f"{v.name} arm", v.arm())
        await _try(outcomes, "b arm again", b.arm())
        await asyncio.gather(a.takeoff(3.0), b.takeoff(4.0), c.takeoff(2.5), d.takeoff(3.5))
        await _try(outcomes, "a offboard without stream", a.start_offboard())
        await a.set_velocity_ned((0.0, 0.0, 0.0), 0.0)
        await b.set_velocity_ned((0.0, 0.0, 0.0), 0.0)
        await a.set_velocity_ned((math.nan, 0.0, 0.0), 0.0)  # never integrated
        await a.start_offboard()
        await b.start_offboard()
        streams = [
            asyncio.create_task(_stream(a, (1.0, 0.5, 0.0), 8.0)),
            asyncio.create_task(_stream(b, (-0.5, 1.0, -0.3), 3.0)),
        ]
        await asyncio.sleep(1.0)
        a.inject("drop_link")
        c.inject("freeze_telemetry")
        d.inject("gust", velocity=(0.0, 2.0, 0.0), duration_s=1.5)
        await asyncio.sleep(2.5)
        a.inject("restore_link")
        c.inject("unfreeze_telemetry")
        b.inject("nan_telemetry")
        await asyncio.sleep(0.6)
        b.inject("clear", fault="nan_telemetry")
        await _try(outcomes, "c hold", c.hold())
        d.inject("refuse", command="land", times=1)
        await _try(outcomes, "d land", d.land())
        await _try(outcomes, "d land again", d.land())
        await asyncio.sleep(2.0)  # b's stream has ended: offboard loss (hold, or land in the other variant)
        await _try(outcomes, "b stop offboard", b.stop_offboard())
        await streams[0]
        c.inject("kill")
        await asyncio.sleep(3.0)
        await asyncio.gather(*(_try(outcomes, f"{v.name} land", v.land()) for v in (a, b)))
        deadline = now() + 30.0
        while any(v.telemetry.armed for v in (a, b, d)) and now() < deadline:
            await asyncio.sleep(0.1)
        await asyncio.sleep(1.0)
        trace.append(_row(swarm))
        recorder.cancel()
        watcher.cancel()
        nonfinite = [v.nonfinite_setpoints for v in swarm.vehicles]
    return {"outcomes": outcomes, "nonfinite_setpoints": nonfinite, "changes": changes, "trace": trace}


def run(variant: str) -> dict[str, Any]:
    return clock.run(fly(variant), math.inf)


VARIANTS = ("latency-hold", "land-on-loss")


if __name__ == "__main__":
    REFERENCE.write_text(json.dumps({variant: run(variant) for variant in VARIANTS}, indent=0) + "\n")
    print(f"wrote {REFERENCE}")
