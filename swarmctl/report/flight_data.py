"""A flight log read back for its figures: the ticks as (T, N, 3) arrays, the events, what ``mission.json`` or
``summary.json`` says about the mission (:func:`write_mission_info` writes the former), and what the figures
derive from them (collisions, closest approaches, the mission steps' time spans)."""

from __future__ import annotations

import csv
import io
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from swarmctl.errors import ConfigError
from swarmctl.report.log import TICK_COLUMNS

if TYPE_CHECKING:
    from swarmctl.mission import Mission

__all__ = [
    "CollisionMarker",
    "FlightData",
    "LogEvent",
    "LogInfo",
    "StepSpan",
    "collision_markers",
    "collisions_from_ticks",
    "read_info",
    "read_log",
    "step_spans",
    "write_mission_info",
]

DEFAULT_COLLISION_DISTANCE_M = 1.0  # the mission format's default (swarmctl.mission)
_STEP_TEXT = re.compile(r"^step (\d+)/(\d+) (.*)$")


@dataclass(frozen=True)
class LogEvent:
    """One row of ``events.csv``."""

    t_s: float
    kind: str
    vehicles: tuple[str, ...]
    text: str


@dataclass(frozen=True)
class LogInfo:
    """What a log's tables do not say: read from ``mission.json`` or ``summary.json`` next to them."""

    mission: str | None = None
    controller: str | None = None
    collision_distance_m: float = DEFAULT_COLLISION_DISTANCE_M
    wind_mean: tuple[float, float, float] | None = None
    """The injected mean wind (NED, m/s), or None when unknown."""
    source: str | None = None
    """The file the information came from, or None (defaults)."""


@dataclass(frozen=True, eq=False)
class FlightData:
    """A flight log as arrays: ``T`` ticks of ``N`` vehicles, NED metres and m/s (NaN where a row is missing)."""

    names: tuple[str, ...]
    t: np.ndarray
    """(T,) seconds from the mission start."""
    step: np.ndarray
    """(T,) the mission step (1-based) active at each tick."""
    position: np.ndarray
    """(T, N, 3) from telemetry."""
    velocity: np.ndarray
    desired: np.ndarray
    command: np.ndarray
    disturbance: np.ndarray
    repulsion: np.ndarray
    events: tuple[LogEvent, ...]
    has_events: bool
    """Whether ``events.csv`` was there (without it, collisions are recomputed from the ticks)."""
    info: LogInfo

    @property
    def slot_error(self) -> np.ndarray:
        """(T, N) distance of each vehicle from its desired slot."""
        error: np.ndarray = np.linalg.norm(self.position - self.desired, axis=2)
        return error

    def min_separation(self) -> np.ndarray:
        """(T,) the smallest pairwise 3-D distance at each tick (NaN with fewer than two vehicles)."""
        n = len(self.names)
        if n < 2:
            return np.full(self.t.shape, np.nan)
        i, j = np.triu_indices(n, 1)
        distances = np.linalg.norm(self.position[:, i] - self.position[:, j], axis=2)
        separation: np.ndarray = np.nanmin(np.where(np.isfinite(distances), distances, np.inf), axis=1)
        return separation


@dataclass(frozen=True)
class CollisionMarker:
    """A pair that came closer than the collision distance, at its closest approach."""

    t_s: float
    vehicles: tuple[str, str]
    distance_m: float
    positions_en: tuple[tuple[float, float], tuple[float, float]]
    """(east, north) of both vehicles at that moment: the centres of the two dashed circles."""



def read_log(directory: Path | str) -> FlightData:
    """Read ``ticks.csv`` (required), ``events.csv`` and the log information of a flight log directory."""
    directory = Path(directory)
    ticks_path = directory / "ticks.csv"
    if not ticks_path.is_file():
        raise ConfigError(
            f"{directory}: no ticks.csv; allowed: a flight log directory written by `swarmctl fly --log DIR`"
        )
    with open(ticks_path, newline="") as f:
        header = next(csv.reader([f.readline()]), [])
    if header != TICK_COLUMNS:
        raise ConfigError(
            f"{ticks_path}: unexpected columns {header[:4]}...; allowed: {', '.join(TICK_COLUMNS)}"
        )
    numeric_columns = [k for k, name in enumerate(TICK_COLUMNS) if name != "vehicle"]
    vehicle_column = TICK_COLUMNS.index("vehicle")
    # An empty cell is a value not known (no slot while landing): NaN here.
    text = re.sub(r"(?<=,)(?=,|\r?$)", "nan", ticks_path.read_text(), flags=re.MULTILINE)
    try:
        numbers = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, usecols=numeric_columns, ndmin=2)
        vehicles = np.loadtxt(
            io.StringIO(text), delimiter=",", skiprows=1, usecols=[vehicle_column], dtype=str, ndmin=1
        )
    except ValueError as exc:
        raise ConfigError(
            f"{ticks_path}: not a flight log table ({exc}); allowed: rows of {len(TICK_COLUMNS)} values"
        ) from None
    if numbers.shape[0] == 0:
        raise ConfigError(
            f"{ticks_path}: the log has no ticks (the formation loop never ran); nothing to plot"
        )
    names, vehicle_index = _ordered_unique(vehicles)
    times, tick_index = np.unique(numbers[:, 0], return_inverse=True)
    n, t_count = len(names), len(times)
    # Scatter every row into its (tick, vehicle) cell: a row missing from a cut-off last tick stays NaN.
    table = np.full((t_count, n, numbers.shape[1] - 2), np.nan)
    table[tick_index, vehicle_index] = numbers[:, 2:]
    step = np.zeros(t_count, dtype=int)
    step[tick_index] = numbers[:, 1].astype(int)
    blocks = table.reshape(t_count, n, 6, 3)
    events_path = directory / "events.csv"
    events = _read_events(events_path) if events_path.is_file() else ()
    return FlightData(
        names=tuple(names),
        t=times,
        step=step,
        position=blocks[:, :, 0],
        velocity=blocks[:, :, 1],
        desired=blocks[:, :, 2],
        command=blocks[:, :, 3],
        disturbance=blocks[:, :, 4],
        repulsion=blocks[:, :, 5],
        events=events,
        has_events=events_path.is_file(),
        info=read_info(directory),
    )


def _ordered_unique(values: np.ndarray) -> tuple[list[str], np.ndarray]:
    """The distinct values in order of first appearance, and each value's index in that list."""
    unique, first, inverse = np.unique(values, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return [str(unique[k]) for k in order], rank[inverse.reshape(-1)]


def _read_events(path: Path) -> tuple[LogEvent, ...]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    events = []
    for row in rows:
        try:
            t = float(row["t_s"])
        except (KeyError, TypeError, ValueError):
            continue  # a row cut off by an abort: skip it, keep the rest
        events.append(
            LogEvent(
                t, row.get("kind") or "", tuple((row.get("vehicles") or "").split()), row.get("text") or ""
            )
        )
    return tuple(events)


def read_info(directory: Path | str) -> LogInfo:
    """The log information from ``mission.json``, else ``summary.json``, else the defaults."""
    directory = Path(directory)
    for name in ("mission.json", "summary.json"):
        path = directory / name
        if not path.is_file():
            continue
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if not isinstance(data, dict):
            continue
        wind = data.get(
            "wind_mean", data.get("wind", {}).get("mean") if isinstance(data.get("wind"), dict) else None
        )
        distance = data.get("collision_distance_m", DEFAULT_COLLISION_DISTANCE_M)
        return LogInfo(
            mission=data.get("mission"),
            controller=data.get("controller"),
            collision_distance_m=float(distance) if _is_positive(distance) else DEFAULT_COLLISION_DISTANCE_M,
            wind_mean=_wind_tuple(wind),
            source=str(path),
        )
    return LogInfo()


def _is_positive(value: object) -> bool:
    return (
        isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0
    )


def _wind_tuple(value: object) -> tuple[float, float, float] | None:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        return None
    try:
        wind = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        return None
    return wind if all(math.isfinite(v) for v in wind) else None  # type: ignore[return-value]


def write_mission_info(directory: Path | str, mission: Mission, controller_params: object | None = None) -> Path:
    """Write ``directory/mission.json``: what the plots need to know about the mission that was flown."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    params = mission.controller_params if controller_params is None else controller_params
    info = {
        "mission": mission.name,
        "source": mission.source,
        "controller": mission.controller_kind,
        "controller_params": _jsonable(params),
        "collision_distance_m": mission.collision_distance_m,
        "wind_mean": [float(v) for v in mission.wind.mean],
        "wind_gust_std": mission.wind.gust_std,
        "position_noise_std_m": mission.position_noise_std_m,
        "seed": mission.seed,
    }
    path = directory / "mission.json"
    path.write_text(json.dumps(info, indent=2) + "\n")
    return path


def _jsonable(value: object) -> object:
    import dataclasses

    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (tuple, list)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


# --------------------------------------------------------------------------------------------------- analysis


def collisions_from_ticks(data: FlightData, collision_distance_m: float) -> list[LogEvent]:
    """Collision events recomputed from the ticks: each time a pair comes closer than the distance, once."""
    n = len(data.names)
    if n < 2:
        return []
    i, j = np.triu_indices(n, 1)
    distances = np.linalg.norm(data.position[:, i] - data.position[:, j], axis=2)
    close = np.where(np.isfinite(distances), distances < collision_distance_m, False)
    entered = close & ~np.vstack([np.zeros((1, close.shape[1]), dtype=bool), close[:-1]])
    events = []
    for tick, pair in zip(*np.nonzero(entered)):
        a, b = data.names[i[pair]], data.names[j[pair]]
        events.append(
            LogEvent(
                float(data.t[tick]), "collision", (a, b), f"{a} and {b} {distances[tick, pair]:.2f} m apart"
            )
        )
    return sorted(events, key=lambda e: e.t_s)


def collision_markers(data: FlightData, collision_distance_m: float) -> list[CollisionMarker]:
    """One marker per collision event, placed at the pair's closest approach while it stayed too close."""
    if data.has_events:
        events = [e for e in data.events if e.kind == "collision" and len(e.vehicles) == 2]
    else:
        events = collisions_from_ticks(data, collision_distance_m)
    index = {name: k for k, name in enumerate(data.names)}
    period = float(np.median(np.diff(data.t))) if len(data.t) > 1 else 0.0
    markers = []
    for event in events:
        a, b = (index.get(v) for v in event.vehicles)
        if a is None or b is None:
            continue
        distance = np.linalg.norm(data.position[:, a] - data.position[:, b], axis=1)
        start = int(np.searchsorted(data.t, event.t_s - 1e-6))
        # In PX4's climb no ticks are logged: a collision there (this flight's first tick, or a shell session's
        # next flight's, comes well after it) has no positions to be drawn at.
        if start >= len(data.t) or data.t[start] - event.t_s > 2.0 * period:
            continue
        # The encounter lasts from the event until the pair is apart again.
        apart = np.flatnonzero(~(distance[start:] < collision_distance_m))
        stop = start + (int(apart[0]) if apart.size else len(distance) - start)
        stop = max(stop, start + 1)
        window = np.where(np.isfinite(distance[start:stop]), distance[start:stop], np.inf)
        k = start + int(np.argmin(window))
        pa, pb = data.position[k, a], data.position[k, b]
        markers.append(
            CollisionMarker(
                t_s=float(data.t[k]),
                vehicles=(data.names[a], data.names[b]),
                distance_m=float(distance[k]),
                positions_en=((float(pa[1]), float(pa[0])), (float(pb[1]), float(pb[0]))),
            )
        )
    return markers


@dataclass(frozen=True)
class StepSpan:
    number: int
    label: str
    t_start: float
    t_end: float


def step_spans(data: FlightData) -> list[StepSpan]:
    """The mission steps as time spans, from the ``step`` events (the last one ends with the log)."""
    starts: list[tuple[float, int, str]] = []
    for event in data.events:
        if event.kind != "step":
            continue
        match = _STEP_TEXT.match(event.text)
        number, label = (int(match.group(1)), match.group(3)) if match else (len(starts) + 1, event.text)
        starts.append((event.t_s, number, label))
    t_last = float(data.t[-1]) if data.t.size else 0.0
    spans = []
    pending: list[str] = []
    for k, (t0, number, label) in enumerate(starts):
        t1 = starts[k + 1][0] if k + 1 < len(starts) else max(t_last, t0)
        if t1 <= t0 and k + 1 < len(starts):
            # A step that returns at once (a formation change) shares the span of the step after it.
            pending.append(f"{number} {_short_label(label)}")
            continue
        text = " + ".join([*pending, f"{number} {_short_label(label)}"])
        pending = []
        spans.append(StepSpan(number, text, t0, t1))
    return spans


def _short_label(label: str) -> str:
    """The words before the first comma or parenthesis: 'wedge formation', 'hold until settled'."""
    return label.split(",")[0].split(" (")[0]
