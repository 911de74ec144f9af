"""A benchmark of seeded random missions: how often formation transitions collide, and how long they take.

``python -m swarmctl.random_missions [--count 40] [--vehicles 2..50] [--seed 1] [--jobs 2]
[--configs planned,paper] [--json FILE] [--worst K] [--only INDEX] [--write-mission FILE] [--mavsdk K]``

Mission ``INDEX`` of seed ``S`` is drawn by :func:`generate` from ``numpy.random.default_rng((S, INDEX))``
alone, so any one of them can be flown again without the others (``--only INDEX``) or written out as YAML
(``--write-mission FILE``) and flown with ``swarmctl fly``. Every mission is YAML text read by
:func:`swarmctl.mission.parse_mission`, so it passes the same validation as a mission file. A mission draws:

- N vehicles from the range given (the generator allows 2 ... 100);
- a spawn layout (grid, row or column) with a spacing from 2 m (:data:`SPAWN_FLOOR_M`: the takeoff is PX4's
  own, before any formation control) to 5 m;
- 2 to 4 formation steps: any named shape (:data:`swarmctl.control.formation.SHAPES`) or custom slots
  (``slots`` or ``polar``: a jittered grid, no two slots closer than the spacing), a spacing from the collision
  distance + 0.5 m (:data:`SPACING_FLOOR_M`, the closest ``avoidance: planned`` allows) to 5 m, a heading (a multiple of 45 degrees or any whole degree), and the assignment
  left to the default (half the steps), ``fixed`` or ``optimal``; each followed by ``hold: {until: settled}`` with a timeout from the distance to fly, and
  sometimes by a short move of the leader (below the controller's command limit) and another settled hold;
- on some missions a steady wind, on some of those gusts too;
- then ``land``.

Each mission flies on the mock backend at ``--speed max`` (simulated time) under each configuration asked for:

``planned``
    the mission as drawn, every default kept (``avoidance`` defaults to ``planned``);
``paper``
    the baseline, today's unplanned optimal assignment: ``avoidance: paper`` and ``assignment: optimal`` on
    every formation step, repulsion at its default.

The table (:data:`TABLE_ROWS`) gives, per configuration: missions flown and aborted; collisions (missions with
any, the summary's events, and the distinct pairs that collided: a pair hovering about the collision distance
makes an event each time it comes back in); near misses (missions with any, and the distinct pairs that came
closer than the collision distance plus :data:`NEAR_MISS_MARGIN_M`, collided or not; the flight summary's
``near_misses`` when it has one, else counted here on the positions the fleet sees in formation flight, so
neighbours in a formation tighter than that count too); the minimum separation of the missions (min, p1, p5,
p50); the settle time of the formation steps (median, p90 over those that settled), the steps that never
settled, and how many of those were tighter than the repulsion's safe distance (the default repulsion pushes
such neighbours off their slots); and the ratio of the median settle times, planned / paper. ``--worst K``
lists the K worst flights with the command that flies each again. ``--mavsdk K`` flies missions 0 .. K-1 drawn
with 4 to 10 vehicles over MAVSDK against ``swarmctl sim`` in real time, and the same missions on the mock.

A benchmark, not a test: nothing here fails because a number is bad.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarmctl import clock
from swarmctl.backends import open_backend
from swarmctl.bench import stop_sim
from swarmctl.control.repulsion import RepulsionParams
from swarmctl.errors import ConfigError
from swarmctl.mission import AVOIDANCE_MODES, PLANNED_SPACING_MARGIN_M, SPAWN_LAYOUTS, Mission, parse_mission

__all__ = [
    "CONFIGS",
    "NEAR_MISS_MARGIN_M",
    "TABLE_ROWS",
    "MissionResult",
    "fly_mission_text",
    "format_table",
    "format_worst",
    "generate",
    "main",
    "mission_text",
    "run_benchmark",
]

CONFIGS = AVOIDANCE_MODES
"""``planned`` (the mission as drawn) and ``paper`` (the baseline: every step optimal, eq. 17-19 only)."""
COLLISION_DISTANCE_M = 1.0
NEAR_MISS_MARGIN_M = 0.5
MAX_VEHICLES = 100
MAX_SPACING_M = 5.0
SPACING_FLOOR_M = COLLISION_DISTANCE_M + PLANNED_SPACING_MARGIN_M
"""The closest formation spacing drawn: the parser refuses closer slots under ``avoidance: planned``."""
U_MAX_XY = 3.0
"""The default horizontal command limit (AdrcParams.u_max_xy): leader moves stay below it."""
CUSTOM = ("slots", "polar")
ORIGIN = (47.397742, 8.545594, 488.0)
"""Every mission's ``origin`` (PX4 SITL's default home), so that the same text flies over MAVSDK too."""
MAVSDK_VEHICLES = (4, 10)
TIGHT_SPACING_M = RepulsionParams().safe_distance_m
"""The default repulsion's safe distance: neighbours in slots closer than this are pushed apart by the
repulsion (eq. 17-19), so a formation that tight may never settle within the tolerance under it."""


# --------------------------------------------------------------------------------------------------- generator


@dataclass(frozen=True)
class FormationDraw:
    """One drawn formation step, and what follows it until the next one."""

    kind: str
    """A shape of SHAPES, or ``slots`` / ``polar`` (custom)."""
    spacing_m: float
    """The distance between the nearest two slots (for a shape, its ``spacing_m``)."""
    heading_deg: float
    assignment: str
    offsets: tuple[tuple[float, float], ...] | None
    """For custom slots: (north, east) offsets in the formation frame."""
    timeout_s: float
    move_to: tuple[float, float] | None = None
    move_speed_mps: float = 0.0
    move_timeout_s: float = 0.0


@dataclass(frozen=True)
class MissionDraw:
    """Everything drawn for mission ``index`` of ``seed``; :func:`mission_text` writes it as YAML."""

    seed: int
    index: int
    vehicles: int
    spawn_layout: str
    spawn_spacing_m: float
    flight_seed: int
    wind_mean: tuple[float, float, float] | None
    gust_std: float
    formations: tuple[FormationDraw, ...]

    @property
    def name(self) -> str:
        return f"random-{self.seed}-{self.index}"


def _round(x: float, digits: int = 3) -> float:
    return float(round(float(x), digits))


def _custom_offsets(rng: np.random.Generator, n: int, spacing: float) -> np.ndarray:
    """N slots on a randomly filled grid of pitch 1.25 s, each jittered by up to 0.09 pitch per axis: no two
    closer than 0.82 pitch, a little over s (so that rounding to millimetres stays above it). Centred on the
    leader."""
    pitch = 1.25 * spacing
    side = math.ceil(math.sqrt(1.5 * n))
    cells = rng.choice(side * side, size=n, replace=False)
    points = np.column_stack([cells // side, cells % side]).astype(float) * pitch
    points += rng.uniform(-0.09 * pitch, 0.09 * pitch, size=points.shape)
    return points - points.mean(axis=0)


def _nearest_pair(points: np.ndarray) -> float:
    i, j = np.triu_indices(len(points), 1)
    return float(np.min(np.hypot(*(points[i] - points[j]).T)))


def _extent(offsets: np.ndarray) -> float:
    """The largest distance of a slot from the leader."""
    return float(np.max(np.hypot(offsets[:, 0], offsets[:, 1])))


SPAWN_FLOOR_M = 2.0
"""The closest spawn spacing drawn (metres): the takeoff is flown by PX4 alone, see :func:`generate`."""


def generate(seed: int, index: int, vehicles: tuple[int, int] = (2, 50)) -> MissionDraw:
    """Draw mission ``index`` of ``seed`` (from ``default_rng((seed, index))`` alone), N in ``vehicles``."""
    from swarmctl.control.formation import SHAPES, formation_offsets
    from swarmctl.vehicles.mock import spawn_positions

    low, high = vehicles
    if not 2 <= low <= high <= MAX_VEHICLES:
        raise ConfigError(f"vehicles {low}..{high}: allowed: 2 <= low <= high <= {MAX_VEHICLES}")
    rng = np.random.default_rng((seed, index))
    lowest = SPACING_FLOOR_M
    n = int(rng.integers(low, high + 1))
    layout = str(rng.choice(SPAWN_LAYOUTS))
    # The takeoff is PX4's own (AUTO.TAKEOFF, then Hold), before any formation control: vehicles standing just
    # outside the collision distance can touch in it when gusts push each one its own way (the mock's gusts
    # are independent per vehicle). Spawn spacing starts at SPAWN_FLOOR_M instead.
    spawn_spacing = _round(rng.uniform(max(lowest, SPAWN_FLOOR_M), MAX_SPACING_M), 2)
    flight_seed = int(rng.integers(0, 2**32))
    wind_mean: tuple[float, float, float] | None = None
    gust_std = 0.0
    if rng.random() < 0.3:
        speed, direction = rng.uniform(0.2, 1.5), rng.uniform(0.0, 2.0 * math.pi)
        wind_mean = (_round(speed * math.cos(direction), 2), _round(speed * math.sin(direction), 2), 0.0)
        if rng.random() < 0.5:
            gust_std = _round(rng.uniform(0.05, 0.2), 2)
    # The farthest a vehicle may have to fly to a slot: from its place (at most `before` from the leader) to
    # a slot (at most the new extent from the leader).
    before = _extent(spawn_positions(n, layout, spawn_spacing))
    kinds = (*SHAPES, *CUSTOM)
    formations = []
    for _ in range(int(rng.integers(2, 5))):
        kind = str(rng.choice(kinds, p=[0.11] * len(SHAPES) + [0.17, 0.17]))
        spacing = _round(rng.uniform(lowest, MAX_SPACING_M), 2)
        if rng.random() < 0.5:
            heading = float(45 * rng.integers(0, 8))
        else:
            heading = float(rng.integers(-180, 181))
        # "default": no assignment written, so the mission flies its mode's default (optimal when planned).
        assignment = str(rng.choice(["default", "fixed", "optimal"], p=[0.5, 0.25, 0.25]))
        if kind in CUSTOM:
            offsets = np.round(_custom_offsets(rng, n, spacing), 3)
            custom: tuple[tuple[float, float], ...] | None = tuple((float(a), float(b)) for a, b in offsets)
            spacing = _round(_nearest_pair(offsets), 3)
        else:
            offsets, custom = formation_offsets(kind, n, spacing)[:, :2], None
        after = _extent(offsets)
        # 15 s to settle, plus the distance to fly at 2 m/s (the limit is 3 m/s; the repulsion slows down).
        timeout = float(math.ceil(15.0 + (before + after) / 2.0))
        before = after
        move_to = None
        speed = move_timeout = 0.0
        if rng.random() < 0.5:
            length, direction = rng.uniform(2.0, 8.0), rng.uniform(0.0, 2.0 * math.pi)
            move_to = (_round(length * math.cos(direction), 2), _round(length * math.sin(direction), 2))
            speed = _round(rng.uniform(0.5, 0.8 * U_MAX_XY), 2)
            move_timeout = 15.0
        formations.append(
            FormationDraw(kind, spacing, heading, assignment, custom, timeout, move_to, speed, move_timeout)
        )
    return MissionDraw(
        seed, index, n, layout, spawn_spacing, flight_seed, wind_mean, gust_std, tuple(formations)
    )


def _point(p: Sequence[float]) -> str:
    return "[" + ", ".join(f"{v:g}" for v in p) + "]"


def _formation_line(f: FormationDraw, assignment: str) -> str:
    frame = f"heading_deg: {f.heading_deg:g}" + ("" if assignment == "default" else f", assignment: {assignment}")
    if f.kind == "slots":
        assert f.offsets is not None
        return f"  - formation: {{slots: [{', '.join(_point(o) for o in f.offsets)}], {frame}}}"
    if f.kind == "polar":
        assert f.offsets is not None
        polar = [(math.hypot(a, b), math.degrees(math.atan2(b, a))) for a, b in f.offsets]
        points = ", ".join(_point((round(r, 4), round(p, 4))) for r, p in polar)
        return f"  - formation: {{polar: [{points}], {frame}}}"
    return f"  - formation: {{shape: {f.kind}, spacing_m: {f.spacing_m:g}, {frame}}}"


def mission_text(draw: MissionDraw, config: str = "planned") -> str:
    """The drawn mission as YAML for ``config``: ``planned`` as drawn, ``paper`` the baseline (see above)."""
    if config not in CONFIGS:
        raise ConfigError(f"configuration {config!r} is not known; allowed: {', '.join(CONFIGS)}")
    lines = [
        f"name: {draw.name}{'' if config == 'planned' else '-' + config}",
        f"description: random mission {draw.index} of seed {draw.seed} ({config})",
        f"vehicles: {draw.vehicles}",
        f"origin: {{lat: {ORIGIN[0]}, lon: {ORIGIN[1]}, alt: {ORIGIN[2]}}}",
        f"collision_distance_m: {COLLISION_DISTANCE_M:g}",
        f"spawn: {{layout: {draw.spawn_layout}, spacing_m: {draw.spawn_spacing_m:g}}}",
        f"seed: {draw.flight_seed}",
    ]
    if config == "paper":
        lines.append("avoidance: paper")
    if draw.wind_mean is not None:
        gusts = f", gust_std: {draw.gust_std:g}, gust_tau_s: 2" if draw.gust_std > 0 else ""
        lines.append(f"wind: {{mean: {_point(draw.wind_mean)}{gusts}}}")
    lines += ["steps:", "  - takeoff"]
    for f in draw.formations:
        lines.append(_formation_line(f, "optimal" if config == "paper" else f.assignment))
        lines.append(f"  - hold: {{until: settled, timeout_s: {f.timeout_s:g}}}")
        if f.move_to is not None:
            lines.append(f"  - move: {{to: {_point(f.move_to)}, speed_mps: {f.move_speed_mps:g}}}")
            lines.append(f"  - hold: {{until: settled, timeout_s: {f.move_timeout_s:g}}}")
    lines.append("  - land")
    return "\n".join(lines) + "\n"


def random_mission(
    seed: int, index: int, vehicles: tuple[int, int] = (2, 50), config: str = "planned"
) -> Mission:
    """Mission ``index`` of ``seed`` for ``config``, parsed and validated."""
    draw = generate(seed, index, vehicles)
    return parse_mission(mission_text(draw, config), source=f"<{draw.name} {config}>")


# --------------------------------------------------------------------------------------------------- flying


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
            f"python -m swarmctl.random_missions --seed {self.seed} --vehicles {low}..{high}"
            f" --only {self.index}"
            f" --configs {self.config}"
        )
        # With --mavsdk, --only names a mission of the MAVSDK sample (N 4..10) and flies it on both backends.
        return command + (" --mavsdk 1" if self.backend == "mavsdk" else "")


@dataclass
class _NearMisses:
    """Fleet observer: a SeparationTracker at the near-miss distance on the positions the fleet sees."""

    tracker: Any
    run: Any

    def __call__(self, t: float, positions: np.ndarray, _desired: np.ndarray) -> None:
        self.tracker.update(t - self.run.t0, positions)


def _pairs(events: Sequence[Any]) -> int:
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
    from swarmctl.replay import MissionRun, build_fleet, fly_mission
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
        summary = asyncio.run(_fly(mission, swarm, "mavsdk"))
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
    configs: Sequence[str] = CONFIGS,
    jobs: int = 2,
    indices: Sequence[int] | None = None,
    progress: Any = None,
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


def _report(progress: Any, done: int, total: int) -> None:
    if progress is not None and (done == total or done % max(1, total // 20) == 0):
        progress(f"{done}/{total} flights")


# --------------------------------------------------------------------------------------------------- MAVSDK


def _start_sim(draw: MissionDraw) -> tuple[subprocess.Popen[bytes], int]:
    """``swarmctl sim`` with the vehicles where the mission's spawn puts them about :data:`ORIGIN`, and its
    wind."""
    from swarmctl.fidelity import PROJECT
    from swarmctl.frames import GeoPoint, ned_to_geodetic
    from swarmctl.sim.swarm import free_udp_port_block
    from swarmctl.vehicles.mock import spawn_positions

    n = draw.vehicles
    first = ned_to_geodetic(spawn_positions(n, draw.spawn_layout, draw.spawn_spacing_m)[0], GeoPoint(*ORIGIN))
    base = free_udp_port_block(n, host="0.0.0.0")
    wind = draw.wind_mean or (0.0, 0.0, 0.0)
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, [str(PROJECT), os.environ.get("PYTHONPATH")])),
    }
    command = [
        sys.executable, "-m", "swarmctl.sim", "--vehicles", str(n), "--base-port", str(base),
        "--local-base-port", "0", "--layout", {"grid": "rows"}.get(draw.spawn_layout, draw.spawn_layout),
        "--spacing", f"{draw.spawn_spacing_m:g}", "--home", ",".join(f"{v:.9f}" for v in first),
        "--wind", ",".join(f"{v:g}" for v in wind), "--gust-std", f"{draw.gust_std:g}",
        "--seed", str(draw.flight_seed), "--param", "COM_OBL_RC_ACT=5",
    ]  # fmt: skip
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    return proc, base


def fly_mavsdk(
    indices: Sequence[int], seed: int = 1, configs: Sequence[str] = CONFIGS, progress: Any = None
) -> list[MissionResult]:
    """Missions ``indices`` of ``seed`` with 4 to 10 vehicles, each flown in real time over MAVSDK against a
    fresh ``swarmctl sim`` under every configuration."""
    from swarmctl.errors import SwarmError
    from swarmctl.vehicles.mavsdk import px4_sitl_urls

    results = []
    for index in indices:
        draw = generate(seed, index, MAVSDK_VEHICLES)
        for config in configs:
            proc, base = _start_sim(draw)
            try:
                time.sleep(0.5)
                urls = px4_sitl_urls(draw.vehicles, base)
                summary, wall, cpu = fly_mission_text(mission_text(draw, config), "mavsdk", urls)
            except SwarmError as exc:  # the flight could not even start: one aborted mission, not a crash
                summary, wall, cpu = _failed_summary(str(exc)), 0.0, 0.0
            finally:
                stop_sim(proc, timeout_s=30.0)
            results.append(_result(draw, MAVSDK_VEHICLES, config, "mavsdk", summary, wall, cpu))
            _report(progress, len(results), len(indices) * len(configs))
    return results


def _failed_summary(error: str) -> dict[str, Any]:
    return {"outcome": "aborted", "error": error, "steps": [], "min_separation_m": None, "collisions": 0,
            "duration_s": 0.0}  # fmt: skip


# --------------------------------------------------------------------------------------------------- the table


TABLE_ROWS = (
    "missions flown",
    "aborted missions",
    "missions with collisions",
    "collision events",
    "colliding pairs",
    "missions with near misses",
    "near-miss pairs",
    "min separation: min (m)",
    "min separation: p1 (m)",
    "min separation: p5 (m)",
    "min separation: p50 (m)",
    "settle time per formation step: median (s)",
    "settle time per formation step: p90 (s)",
    "unsettled formation steps",
    "of which at a spacing below the repulsion's safe distance",
)
"""The rows of :func:`format_table`, one column per configuration and backend."""


def _number(value: float | None, digits: int) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _percentile(values: Sequence[float], q: float) -> float | None:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.percentile(finite, q)) if finite else None


def summarise(results: Sequence[MissionResult]) -> dict[str, Any]:
    """The table's figures for one group of flights (one configuration on one backend)."""
    seps = [r.min_separation_m for r in results]
    settled = [s for r in results for s in r.settle_s if s is not None]
    return {
        "missions": len(results),
        "aborted": sum(r.aborted for r in results),
        "missions_with_collisions": sum(r.collision_events > 0 for r in results),
        "collision_events": sum(r.collision_events for r in results),
        "collision_pairs": sum(r.collision_pairs for r in results),
        "missions_with_near_misses": sum(r.near_misses > 0 for r in results),
        "near_miss_pairs": sum(r.near_misses for r in results),
        "min_separation_m": {f"p{q}" if q else "min": _percentile(seps, q) for q in (0, 1, 5, 50)},
        "settle_median_s": _percentile(settled, 50),
        "settle_p90_s": _percentile(settled, 90),
        "settled_steps": len(settled),
        "unsettled_steps": sum(r.unsettled for r in results),
        "unsettled_tight_steps": sum(
            s is None and d < TIGHT_SPACING_M for r in results for s, d in zip(r.settle_s, r.spacing_m)
        ),
    }


def _groups(results: Sequence[MissionResult]) -> dict[tuple[str, str], list[MissionResult]]:
    groups: dict[tuple[str, str], list[MissionResult]] = {}
    for r in results:
        groups.setdefault((r.config, r.backend), []).append(r)
    return groups


def _column(f: dict[str, Any]) -> list[str]:
    sep = f["min_separation_m"]
    return [
        str(f["missions"]), str(f["aborted"]), str(f["missions_with_collisions"]), str(f["collision_events"]),
        str(f["collision_pairs"]), str(f["missions_with_near_misses"]), str(f["near_miss_pairs"]),
        *(_number(sep[q], 3) for q in ("min", "p1", "p5", "p50")),
        _number(f["settle_median_s"], 2), _number(f["settle_p90_s"], 2),
        f"{f['unsettled_steps']} of {f['unsettled_steps'] + f['settled_steps']}",
        str(f["unsettled_tight_steps"]),
    ]  # fmt: skip


def format_table(results: Sequence[MissionResult]) -> str:
    """A markdown table: :data:`TABLE_ROWS`, one column per configuration and backend (as first flown),
    and per backend flown under both configurations the ratio of the median settle times, planned / paper."""
    figures = {key: summarise(rows) for key, rows in _groups(results).items()}
    columns = {key: _column(f) for key, f in figures.items()}
    lines = [
        "| | " + " | ".join(f"{config} ({backend})" for config, backend in figures) + " |",
        "|---|" + "---:|" * len(figures),
    ]
    lines += [
        f"| {row} | " + " | ".join(column[k] for column in columns.values()) + " |"
        for k, row in enumerate(TABLE_ROWS)
    ]
    for backend in dict.fromkeys(b for _, b in figures):
        planned, paper = figures.get(("planned", backend)), figures.get(("paper", backend))
        if planned is None or paper is None:
            continue
        a, b = planned["settle_median_s"], paper["settle_median_s"]
        ratio = "-" if a is None or not b else f"{a / b:.2f}"
        lines.append(
            f"| median settle time, planned / paper ({backend}) | {ratio} |" + " |" * (len(figures) - 1)
        )
    return "\n".join(lines)


def _badness(r: MissionResult) -> tuple[float, ...]:
    sep = r.min_separation_m if math.isfinite(r.min_separation_m) else math.inf
    return (-float(r.aborted), -r.collision_pairs, -r.collision_events, sep, -r.unsettled, -r.near_misses)


def format_worst(results: Sequence[MissionResult], k: int) -> str:
    """The ``k`` worst flights (aborted first, then the most colliding pairs, collision events, the closest
    approach), each with the command that flies it again."""
    worst = sorted(results, key=_badness)[:k]
    header = "seed | index | config | backend | N | outcome | min sep (m) | colliding pairs (events)"
    lines = [
        f"| {header} | near-miss pairs | unsettled | formations |",
        "|---:|---:|---|---|---:|---|---:|---:|---:|---:|---|",
    ]
    for r in worst:
        outcome = r.outcome if not r.error else f"{r.outcome}: {r.error}"
        lines.append(
            f"| {r.seed} | {r.index} | {r.config} | {r.backend} | {r.vehicles} | {outcome} "
            f"| {_number(r.min_separation_m, 3)} | {r.collision_pairs} ({r.collision_events}) "
            f"| {r.near_misses} "
            f"| {r.unsettled} of {len(r.settle_s)} | {', '.join(r.formations)} |"
        )
    lines.append("")
    lines += [f"    {command}" for command in dict.fromkeys(r.reproduce() for r in worst)]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------------- CLI


def _vehicles(text: str) -> tuple[int, int]:
    try:
        low, _, high = text.partition("..")
        pair = (int(low), int(high or low))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: N or LOW..HIGH") from None
    if not 2 <= pair[0] <= pair[1] <= MAX_VEHICLES:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: 2 <= LOW <= HIGH <= {MAX_VEHICLES}")
    return pair


def _configs(text: str) -> tuple[str, ...]:
    chosen = tuple(c.strip() for c in text.split(",") if c.strip())
    unknown = [c for c in chosen if c not in CONFIGS]
    if unknown or not chosen:
        raise argparse.ArgumentTypeError(f"{text!r}: allowed: a comma-separated list of {', '.join(CONFIGS)}")
    return tuple(dict.fromkeys(chosen))


def _load_results(paths: Sequence[str]) -> list[MissionResult]:
    """Flights saved by ``--json``, one list per file, as :class:`MissionResult`."""
    out: list[MissionResult] = []
    for path in paths:
        try:
            rows = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"--from {path}: cannot read it ({exc}); allowed: a file written by --json") from None
        for row in rows:
            for key in ("vehicles_range", "formations", "settle_s", "spacing_m"):
                row[key] = tuple(row[key])
            out.append(MissionResult(**row))
    return out


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m swarmctl.random_missions", description=(__doc__ or "").splitlines()[0]
    )
    parser.add_argument("--count", type=int, default=40, help="missions to fly, indices FIRST..FIRST+COUNT-1 (40)")
    parser.add_argument("--first", type=int, default=0, help="index of the first mission (0): runs in chunks")
    parser.add_argument(
        "--from", dest="saved", nargs="+", metavar="JSON",
        help="print the table of flights saved with --json (several chunks together) instead of flying",
    )
    parser.add_argument(
        "--vehicles", type=_vehicles, default=(2, 50), metavar="LOW..HIGH", help="N per mission (2..50)"
    )
    parser.add_argument("--seed", type=int, default=1, help="(1)")
    parser.add_argument(
        "--jobs", type=int, default=min(2, os.cpu_count() or 1), help="flights in parallel (2)"
    )
    parser.add_argument("--configs", type=_configs, default=CONFIGS, help="comma-separated (planned,paper)")
    parser.add_argument("--json", metavar="FILE", help="write every flight's result as JSON")
    parser.add_argument("--worst", type=int, default=0, metavar="K", help="list the K worst flights")
    parser.add_argument(
        "--only",
        type=int,
        metavar="INDEX",
        help="fly only mission INDEX (with --mavsdk: of the MAVSDK sample)",
    )
    parser.add_argument(
        "--write-mission", metavar="FILE", help="with --only: write its YAML (one file per config) and exit"
    )
    parser.add_argument(
        "--mavsdk", type=int, default=0, metavar="K",
        help="also fly K missions of 4-10 vehicles over MAVSDK against `swarmctl sim`, in real time",
    )  # fmt: skip
    return parser


def _write_missions(args: argparse.Namespace) -> list[Path]:
    vehicles = MAVSDK_VEHICLES if args.mavsdk else args.vehicles
    draw = generate(args.seed, args.only, vehicles)
    target = Path(args.write_mission)
    written = []
    for config in args.configs:
        path = (
            target if len(args.configs) == 1 else target.with_name(f"{target.stem}-{config}{target.suffix}")
        )
        path.write_text(mission_text(draw, config))
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    for name in ("count", "first", "worst", "mavsdk"):
        if getattr(args, name) < 0:
            parser.error(f"--{name} {getattr(args, name)}: allowed: 0 or more")
    if args.jobs < 1:
        parser.error(f"--jobs {args.jobs}: allowed: 1 or more")
    if args.write_mission and args.only is None:
        parser.error("--write-mission needs --only INDEX (the mission to write)")
    if args.write_mission:
        for path in _write_missions(args):
            print(path)
        return 0

    def progress(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    if args.saved:
        try:
            saved = _load_results(args.saved)
        except ConfigError as exc:
            print(str(exc), file=sys.stderr)
            return 2
        print(f"{len(saved)} saved flights from {len(args.saved)} file(s)\n")
        print(format_table(saved))
        if args.worst:
            print(f"\nthe {args.worst} worst flights\n")
            print(format_worst(saved, args.worst))
        return 0
    results: list[MissionResult] = []
    # --only with --mavsdk names a mission of the MAVSDK sample (N 4..10): that one flies on both backends.
    if (args.count or args.only is not None) and not (args.mavsdk and args.only is not None):
        started = time.perf_counter()
        indices = list(range(args.first, args.first + args.count)) if args.only is None else [args.only]
        results = run_benchmark(
            args.count, args.vehicles, args.seed, args.configs, args.jobs, indices, progress
        )
        missions = len(results) // len(args.configs)
        low, high = args.vehicles
        cpu = sum(r.cpu_s for r in results)
        print(f"mock, --speed max: {len(results)} flights of {missions} missions (seed {args.seed}, "
              f"N {low}..{high}) in {time.perf_counter() - started:.0f} s of wall time on {args.jobs} "
              f"processes; CPU {cpu:.0f} s, {cpu / max(1, len(results)):.1f} s per flight\n")  # fmt: skip
        print(format_table(results))
    if args.mavsdk:
        sample = list(range(args.mavsdk)) if args.only is None else [args.only]
        started = time.perf_counter()
        flown = fly_mavsdk(sample, args.seed, args.configs, progress)
        wall = time.perf_counter() - started
        same = run_benchmark(0, MAVSDK_VEHICLES, args.seed, args.configs, args.jobs, sample)
        print(f"\nMAVSDK + swarmctl sim in real time: {len(flown)} flights of {len(sample)} missions "
              f"(N 4..10) in {wall:.0f} s, and the same missions on the mock\n")  # fmt: skip
        print(format_table([*flown, *same]))
        results += [*flown, *same]
    if args.worst:
        print(f"\nthe {args.worst} worst flights\n")
        print(format_worst(results, args.worst))
    if args.json:
        Path(args.json).write_text(json.dumps([asdict(r) for r in results], indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
