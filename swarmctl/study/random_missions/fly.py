"""Flying the random missions: one mission text on the mock or over MAVSDK against ``swarmctl sim``, measured
from its summary, and the benchmark's grid of flights."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from swarmctl import clock
from swarmctl.backends import open_backend
from swarmctl.errors import ConfigError
from swarmctl.mission import Mission, parse_mission
from swarmctl.study.random_missions.generate import (
    CONFIGS,
    DEFAULT_CONFIGS,
    MAVSDK_VEHICLES,
    NEAR_MISS_MARGIN_M,
    ORIGIN,
    MissionDraw,
    generate,
    mission_text,
)
from swarmctl.study.sim_process import SimProcess

if TYPE_CHECKING:
    from swarmctl.mission.replay import MissionRun
    from swarmctl.report import SeparationTracker

__all__ = [
    "MissionResult",
    "fly_mavsdk",
    "fly_mission_text",
    "run_benchmark",
]


@dataclass(frozen=True)
class MissionResult:
    """One flight of one random mission under one configuration, from its summary."""

    seed: int
    index: int
    vehicles_range: tuple[int, int]
    config: str
    backend: str
    vehicles: int
    formations: tuple[str, ...]
    wind: bool
    outcome: str
    error: str | None
    min_separation_m: float
    """NaN when the summary has none (the flight ended before two vehicles flew)."""
    collision_events: int
    """Collisions as the summary counts them: a pair closer than the collision distance, once per approach."""
    collision_pairs: int
    """The distinct pairs that collided."""
    near_misses: int
    """The distinct pairs closer than the collision distance + NEAR_MISS_MARGIN_M in formation flight."""
    settle_s: tuple[float | None, ...]
    """Per formation step flown: its settle time, None where it never settled."""
    spacing_m: tuple[float, ...]
    """Per formation step flown: the distance between its nearest two slots."""
    sim_s: float
    wall_s: float
    cpu_s: float
    """CPU time of the flying process (on a shared machine a steadier figure than the wall time)."""

    @property
    def aborted(self) -> bool:
        return self.outcome != "completed"

    @property
    def unsettled(self) -> int:
        return sum(1 for s in self.settle_s if s is None)

    def reproduce(self) -> str:
        """The command that flies this mission again."""
        low, high = self.vehicles_range
        command = (
            f"python -m swarmctl.study.random_missions --seed {self.seed} --vehicles {low}..{high}"
            f" --only {self.index}"
            f" --configs {self.config}"
        )
        # With --mavsdk, --only names a mission of the MAVSDK sample (N 4..10) and flies it on both backends.
        return command + (" --mavsdk 1" if self.backend == "mavsdk" else "")


@dataclass
class _NearMisses:
    """Fleet observer: a SeparationTracker at the near-miss distance on the positions the fleet sees."""

    tracker: SeparationTracker
    run: MissionRun

    def __call__(self, t: float, positions: np.ndarray, _desired: np.ndarray) -> None:
        self.tracker.update(t - self.run.t0, positions)


def _pairs(events: Sequence[object]) -> int:
    """The distinct pairs among separation events (``{"vehicles": [a, b], ...}``): a pair that hovers about
    the threshold makes an event each time it comes back in, but it is one pair."""
    return len({tuple(sorted(e["vehicles"])) for e in events if isinstance(e, dict) and "vehicles" in e})


def _near_miss_count(summary: dict[str, Any], counted: int) -> int:
    """The summary's own near misses where it has them (a count, or a list of events: their distinct pairs),
    else ours (distinct pairs)."""
    given = summary.get("near_misses")
    if given is None:
        return counted
    return _pairs(given) if isinstance(given, list) else int(given)


async def _fly(mission: Mission, swarm_context: Any, backend: str) -> dict[str, Any]:
    from swarmctl.mission.replay import MissionRun, build_fleet, fly_mission
    from swarmctl.report import SeparationTracker

    async with swarm_context as swarm:
        fleet = build_fleet(mission, swarm.vehicles)
        run = MissionRun(mission, fleet, backend)
        near = _NearMisses(
            SeparationTracker(mission.collision_distance_m + NEAR_MISS_MARGIN_M, fleet.names), run
        )
        fleet.observers.append(near)
        await fly_mission(run, handle_signals=False)
        summary = run.summary()
        summary["_near_miss_pairs"] = _pairs(near.tracker.events)
        return summary


def fly_mission_text(
    text: str, backend: str = "mock", urls: Sequence[str] = ()
) -> tuple[dict[str, Any], float, float]:
    """Fly a mission given as YAML text; returns (its summary, wall seconds, CPU seconds of this process).
    ``mock`` flies in simulated time at maximum speed (as ``swarmctl fly --backend mock --speed max``);
    ``mavsdk`` flies in real time to ``urls``."""
    mission = parse_mission(text, source="<random mission>")
    started, cpu = time.perf_counter(), time.process_time()
    swarm = open_backend(backend, urls, mission)  # about the mission's origin, ORIGIN
    if backend == "mock":
        summary = clock.run(_fly(mission, swarm, "mock"), math.inf)
    else:
        summary = clock.run(_fly(mission, swarm, "mavsdk"), 1.0)
    return summary, time.perf_counter() - started, time.process_time() - cpu


def _result(
    draw: MissionDraw,
    vehicles: tuple[int, int],
    config: str,
    backend: str,
    summary: dict[str, Any],
    wall: float,
    cpu: float,
) -> MissionResult:
    steps = [s for s in summary["steps"] if s["kind"] == "formation"]
    sep = summary.get("min_separation_m")
    return MissionResult(
        seed=draw.seed,
        index=draw.index,
        vehicles_range=vehicles,
        config=config,
        backend=backend,
        vehicles=draw.vehicles,
        formations=tuple(f.kind for f in draw.formations),
        wind=draw.wind_mean is not None,
        outcome=str(summary["outcome"]),
        error=summary.get("error"),
        min_separation_m=math.nan if sep is None else float(sep),
        collision_events=int(summary["collisions"]),
        collision_pairs=_pairs(summary.get("collision_events") or []),
        near_misses=_near_miss_count(summary, int(summary.get("_near_miss_pairs", 0))),
        settle_s=tuple(s.get("settle_time_s") for s in steps),
        spacing_m=tuple(f.spacing_m for f in draw.formations[: len(steps)]),
        sim_s=float(summary["duration_s"]),
        wall_s=round(wall, 3),
        cpu_s=round(cpu, 3),
    )


def _fly_job(job: tuple[int, int, tuple[int, int], str]) -> MissionResult:
    seed, index, vehicles, config = job
    draw = generate(seed, index, vehicles)
    summary, wall, cpu = fly_mission_text(mission_text(draw, config))
    return _result(draw, vehicles, config, "mock", summary, wall, cpu)


def run_benchmark(
    count: int,
    vehicles: tuple[int, int] = (2, 50),
    seed: int = 1,
    configs: Sequence[str] = DEFAULT_CONFIGS,
    jobs: int = 2,
    indices: Sequence[int] | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[MissionResult]:
    """Fly missions ``0 .. count-1`` (or ``indices``) of ``seed`` on the mock under every configuration."""
    for config in configs:
        if config not in CONFIGS:
            raise ConfigError(f"configuration {config!r} is not known; allowed: {', '.join(CONFIGS)}")
    chosen = list(range(count)) if indices is None else list(indices)
    work = [(seed, index, vehicles, config) for index in chosen for config in configs]
    if jobs <= 1 or len(work) <= 1:
        results = []
        for k, job in enumerate(work):
            results.append(_fly_job(job))
            _report(progress, k + 1, len(work))
        return results
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        results = []
        for k, result in enumerate(pool.map(_fly_job, work)):
            results.append(result)
            _report(progress, k + 1, len(work))
        return results


def _report(progress: Callable[[str], None] | None, done: int, total: int) -> None:
    if progress is not None and (done == total or done % max(1, total // 20) == 0):
        progress(f"{done}/{total} flights")


# --------------------------------------------------------------------------------------------------- MAVSDK


def _start_sim(draw: MissionDraw) -> SimProcess:
    """``swarmctl sim`` with the vehicles where the mission's spawn puts them about :data:`ORIGIN`, and its
    wind."""
    from swarmctl.frames import GeoPoint, ned_to_geodetic
    from swarmctl.study.fidelity import PROJECT
    from swarmctl.vehicles.mock import spawn_positions

    n = draw.vehicles
    first = ned_to_geodetic(spawn_positions(n, draw.spawn_layout, draw.spawn_spacing_m)[0], GeoPoint(*ORIGIN))
    wind = draw.wind_mean or (0.0, 0.0, 0.0)
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, [str(PROJECT), os.environ.get("PYTHONPATH")])),
    }
    return SimProcess(n, [
        "--layout", {"grid": "rows"}.get(draw.spawn_layout, draw.spawn_layout),
        # NAME=VALUE: a value starting with '-' (a westerly wind, a western longitude) is not an option
        "--spacing", f"{draw.spawn_spacing_m:g}", "--home=" + ",".join(f"{v:.9f}" for v in first),
        "--wind=" + ",".join(f"{v:g}" for v in wind), "--gust-std", f"{draw.gust_std:g}",
        "--seed", str(draw.flight_seed), "--param", "COM_OBL_RC_ACT=5",
    ], env=env)  # fmt: skip


def fly_mavsdk(
    indices: Sequence[int], seed: int = 1, configs: Sequence[str] = DEFAULT_CONFIGS, progress: Callable[[str], None] | None = None
) -> list[MissionResult]:
    """Missions ``indices`` of ``seed`` with 4 to 10 vehicles, each flown in real time over MAVSDK against a
    fresh ``swarmctl sim`` under every configuration."""
    from swarmctl.vehicles.mavsdk import px4_sitl_urls

    results = []
    for index in indices:
        draw = generate(seed, index, MAVSDK_VEHICLES)
        for config in configs:
            summary, wall, cpu = _fly_against_sim(draw, config, px4_sitl_urls)
            results.append(_result(draw, MAVSDK_VEHICLES, config, "mavsdk", summary, wall, cpu))
            _report(progress, len(results), len(indices) * len(configs))
    return results


def _fly_against_sim(draw: MissionDraw, config: str, urls_for: Any) -> tuple[dict[str, Any], float, float]:
    """One flight against a fresh simulator; a flight that cannot even start is one aborted mission, not a
    crash, and says how the simulator ended if it did."""
    from swarmctl.errors import SwarmError

    try:
        sim = _start_sim(draw)
    except SwarmError as exc:
        return _failed_summary(str(exc)), 0.0, 0.0
    try:
        return fly_mission_text(mission_text(draw, config), "mavsdk", urls_for(draw.vehicles, sim.base_port))
    except SwarmError as exc:
        return _failed_summary("; ".join(filter(None, [str(exc), sim.exit_note()]))), 0.0, 0.0
    finally:
        sim.stop()


def _failed_summary(error: str) -> dict[str, Any]:
    return {"outcome": "aborted", "error": error, "steps": [], "min_separation_m": None, "collisions": 0,
            "duration_s": 0.0}  # fmt: skip
