"""Soak run: a long mock mission under many seeded random faults; prints what happened and what was left unsafe.

``python -m swarmctl.study.soak [--faults 100] [--vehicles 6] [--seed 1] [--minutes 12]``

The mission cycles through every formation with a moving leader; faults (link drops, frozen and NaN telemetry,
gusts, refused commands) are drawn from a seeded generator and injected through the mission's ``faults:``
section, with ``on_vehicle_lost: continue`` and ``rejoin: auto`` so the flight goes on. It prints the number of
faults injected, incidents, collisions (must be 0) and vehicles left in an unsafe state at the end (must be 0:
every vehicle disarmed on the ground, holding or landing). A benchmark, not a CI test: it takes a minute or two.
"""

from __future__ import annotations

import asyncio
import math
import time
from typing import Any

import numpy as np

from swarmctl import clock
from swarmctl.argv import ArgumentParser, integer, positive_number, run_main, seed
from swarmctl.mission import parse_mission
from swarmctl.mission.replay import MissionRun, build_fleet, fly_mission
from swarmctl.report import SeparationTracker
from swarmctl.vehicles.base import FlightMode
from swarmctl.vehicles.mock import mock_swarm_for

__all__ = ["main", "run_soak", "soak_mission_text"]

_TRANSIENT = ("drop_link", "freeze_telemetry", "nan_telemetry")


def soak_mission_text(n: int, faults: int, seed: int, minutes: float) -> str:
    rng = np.random.default_rng(seed)
    shapes = ["row", "wedge", "column", "triangle", "circle", "grid"]
    steps = ["  - takeoff"]
    t_budget = minutes * 60.0
    cycle_s = 28.0  # measured: settle ~5 s, an 8 m move at 1 m/s, a 15 s hold
    cycles = max(1, int(t_budget / cycle_s))
    k = 0
    while k < cycles:
        shape = shapes[k % len(shapes)]
        steps.append(f"  - formation: {{shape: {shape}, spacing_m: 4, assignment: optimal}}")
        steps.append("  - hold: {until: settled, timeout_s: 40}")
        north, east = (8.0, 0.0) if k % 2 == 0 else (0.0, 0.0)
        steps.append(f"  - move: {{to: [{north:g}, {east:g}], speed_mps: 1.0}}")
        steps.append("  - hold: {duration_s: 15}")
        k += 1
    steps.append("  - land")
    # every fault lands in flight, the last well before the landing
    start, end = 15.0, 10.0 + cycles * cycle_s * 0.9
    times = np.sort(rng.uniform(start, end, faults))
    lines = []
    for at in times:
        vehicle = int(rng.integers(1, n + 1))
        kind = str(rng.choice(["drop_link", "freeze_telemetry", "nan_telemetry", "gust", "refuse"], p=[0.3, 0.25, 0.15, 0.2, 0.1]))
        if kind in _TRANSIENT:
            lines.append(f"  - {{at_s: {at:.2f}, vehicle: {vehicle}, kind: {kind}, duration_s: {rng.uniform(0.5, 4.0):.2f}}}")
        elif kind == "gust":
            v = rng.normal(0.0, 1.5, 2)
            lines.append(
                f"  - {{at_s: {at:.2f}, vehicle: {vehicle}, kind: gust, velocity: [{v[0]:.2f}, {v[1]:.2f}, 0],"
                f" duration_s: {rng.uniform(1.0, 3.0):.2f}}}"
            )
        else:
            lines.append(f"  - {{at_s: {at:.2f}, vehicle: {vehicle}, kind: refuse, command: start_offboard, times: 1}}")
    return "\n".join(
        [
            f"name: soak-{faults}-faults",
            f"vehicles: {n}",
            "altitude_m: 5",
            f"seed: {seed}",
            "spawn: {layout: grid, spacing_m: 4}",
            # closing at up to 2 x 3 m/s under a 3 m/s^2 limit and a 0.3 s lag needs ~2.5 m to stop: repel early
            "repulsion: {gain: 4.0, safe_distance_m: 3.2, approach_filter: true}",
            "safety: {on_vehicle_lost: continue, rejoin: auto, rejoin_after_s: 1.0}",
            "faults:",
            *lines,
            "steps:",
            *steps,
        ]
    ) + "\n"


async def _fly(text: str) -> tuple[dict[str, Any], list[str], SeparationTracker]:
    mission = parse_mission(text, source="<soak>")
    async with mock_swarm_for(mission) as swarm:
        fleet = build_fleet(mission, swarm.vehicles)
        run = MissionRun(mission, fleet, "mock")
        # Collisions are judged on the simulator's truth, not on what the ground station believes: a lost
        # vehicle's position is only an estimate there.
        truth = SeparationTracker(mission.collision_distance_m, fleet.names)

        def watch_truth(t: float, _positions: np.ndarray, _desired: np.ndarray) -> None:
            airborne = np.where(~swarm.dynamics.on_ground[:, None], swarm.dynamics.position, np.nan)
            truth.update(t - run.t0, airborne)

        fleet.observers.append(watch_truth)
        await fly_mission(run, handle_signals=False)
        await asyncio.sleep(1.0)
        unsafe = [
            v.name
            for v in swarm.vehicles
            if v.state.armed and v.state.mode not in (FlightMode.HOLD, FlightMode.LAND)
            or v.nonfinite_setpoints
        ]
        return run.summary(), unsafe, truth


def run_soak(faults: int = 100, vehicles: int = 6, seed: int = 1, minutes: float = 12.0) -> dict[str, Any]:
    text = soak_mission_text(vehicles, faults, seed, minutes)
    wall = time.perf_counter()
    summary, unsafe, truth = clock.run(_fly(text), math.inf)
    return {
        "faults": len(summary["faults_injected"]),
        "incidents": len(summary["incidents"]),
        "incident_kinds": sorted({i["kind"] for i in summary["incidents"]}),
        "collisions": len(truth.events),
        "min_separation_m": round(truth.min_separation_m, 3),
        "collision_events": truth.events,
        "believed_collisions": summary["collisions"],
        "unsafe_vehicles": len(unsafe),
        "outcome": summary["outcome"],
        "error": summary["error"],
        "all_landed": summary["all_landed"],
        "sim_s": summary["duration_s"],
        "wall_s": round(time.perf_counter() - wall, 1),
    }


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog="python -m swarmctl.study.soak", description=__doc__.splitlines()[0])
    parser.add_argument("--faults", type=integer(0), default=100, help="faults injected over the flight (default 100)")
    parser.add_argument("--vehicles", type=integer(2, 100), default=6, help="vehicles in the swarm (default 6)")
    parser.add_argument("--seed", type=seed, default=1, help="the faults' and the flight's seed (default 1)")
    parser.add_argument("--minutes", type=positive_number, default=12.0,
                        help="minutes of the mission flown (default 12)")
    args = parser.parse_args(argv)
    result = run_soak(args.faults, args.vehicles, args.seed, args.minutes)
    for key, value in result.items():
        print(f"{key:>18}: {value}")
    return 0 if result["collisions"] == 0 and result["unsafe_vehicles"] == 0 else 1


if __name__ == "__main__":
    run_main(main, "python -m swarmctl.study.soak")
