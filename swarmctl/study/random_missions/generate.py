"""Drawing a random mission: mission ``INDEX`` of seed ``S`` from ``default_rng((S, INDEX))`` alone, and
its YAML text (see :mod:`swarmctl.study.random_missions`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from swarmctl.control.repulsion import RepulsionParams
from swarmctl.errors import ConfigError
from swarmctl.mission import AVOIDANCE_MODES, PLANNED_SPACING_MARGIN_M, SPAWN_LAYOUTS, Mission, parse_mission

__all__ = [
    "COLLISION_DISTANCE_M",
    "CONFIGS",
    "DEFAULT_CONFIGS",
    "NEAR_MISS_MARGIN_M",
    "SPACING_FLOOR_M",
    "SPAWN_FLOOR_M",
    "FormationDraw",
    "MissionDraw",
    "generate",
    "mission_text",
    "random_mission",
]

CONFIGS = (*AVOIDANCE_MODES, "unplanned")
"""``planned`` (the mission as drawn), ``paper`` (the baseline: every step optimal, eq. 17-19 only) and
``unplanned`` (the mission as drawn under ``avoidance: paper``: its own assignments, ``fixed`` by default, the
transitions as they were flown before planning)."""
DEFAULT_CONFIGS = AVOIDANCE_MODES
"""What the benchmark flies unless told: planned and the paper baseline."""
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
    centred: np.ndarray = points - points.mean(axis=0)
    return centred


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
    """The drawn mission as YAML for ``config`` (:data:`CONFIGS`)."""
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
    if config in ("paper", "unplanned"):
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
