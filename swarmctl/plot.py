"""``swarmctl plot LOGDIR``: the paper's kinds of figure from any flight log (see :mod:`swarmctl.log`).

Four figures, each written as PNG and SVG into the output directory (the log directory by default):

``trajectories``
    XY trajectories of every vehicle (east on the x axis, north on the y axis, as in the paper's Figs. 9-12),
    with the start, the end and the position at the start of every mission step marked, and dashed circles
    of diameter ``collision_distance_m`` around both vehicles of every pair that came too close, drawn where
    that pair was closest (the circles overlap exactly when the pair was closer than the collision distance).
``vehicle-<name>``
    north, east and altitude of one vehicle over time: position, desired position and velocity command, like
    Fig. 7.
``formation``
    the slot error (largest and mean over the vehicles) and the minimum pairwise separation over time, with
    the mission steps shaded and labelled and the collision distance drawn.
``disturbance``
    the controller's disturbance estimate per axis (ADRC: the ESO's z2; PID: minus the integral term) of every
    vehicle, against the injected mean wind when it is known.

What the log alone does not say (the collision distance, the mean wind) is read from ``LOGDIR/mission.json``
(written by ``swarmctl fly --plot`` and ``swarmctl compare``, see :func:`write_mission_info`), else from
``LOGDIR/summary.json`` when the summary was written there; without either, the collision distance is the
mission format's default (1 m) and no wind reference is drawn. Collisions come from the ``collision`` rows of
``events.csv``; a log without ``events.csv`` has them recomputed from the ticks.

Figures are drawn with :class:`matplotlib.figure.Figure` on the Agg and SVG canvases (no display, no pyplot
global state). A log of 50 vehicles over 2 minutes at 20 Hz (120,000 rows) reads in well under a second: the
numbers are parsed by :func:`numpy.loadtxt` and scattered into (T, N, 3) arrays in one vectorised step.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import re
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarmctl.errors import ConfigError
from swarmctl.log import TICK_COLUMNS

__all__ = [
    "FIGURE_KINDS",
    "CollisionMarker",
    "FlightData",
    "LogEvent",
    "LogInfo",
    "PlotReport",
    "collisions_from_ticks",
    "main",
    "plot_log",
    "read_log",
    "write_mission_info",
]

FIGURE_KINDS = ("trajectories", "vehicle", "formation", "disturbance")
FORMATS = ("png", "svg")
DEFAULT_COLLISION_DISTANCE_M = 1.0  # the mission format's default (swarmctl.mission)
_AXES = ("north", "east", "altitude")
_STEP_TEXT = re.compile(r"^step (\d+)/(\d+) (.*)$")


# --------------------------------------------------------------------------------------------------- values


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
        return np.linalg.norm(self.position - self.desired, axis=2)

    def min_separation(self) -> np.ndarray:
        """(T,) the smallest pairwise 3-D distance at each tick (NaN with fewer than two vehicles)."""
        n = len(self.names)
        if n < 2:
            return np.full(self.t.shape, np.nan)
        i, j = np.triu_indices(n, 1)
        distances = np.linalg.norm(self.position[:, i] - self.position[:, j], axis=2)
        return np.nanmin(np.where(np.isfinite(distances), distances, np.inf), axis=1)


@dataclass(frozen=True)
class CollisionMarker:
    """A pair that came closer than the collision distance, at its closest approach."""

    t_s: float
    vehicles: tuple[str, str]
    distance_m: float
    positions_en: tuple[tuple[float, float], tuple[float, float]]
    """(east, north) of both vehicles at that moment: the centres of the two dashed circles."""


@dataclass(frozen=True)
class PlotReport:
    """What :func:`plot_log` drew, so that callers (and tests) can check it without reading pixels."""

    files: tuple[Path, ...]
    vehicle: str
    collisions: tuple[CollisionMarker, ...]
    """The collision circles on the trajectory figure (two circles per marker)."""
    wind_reference: tuple[float, float, float] | None
    """The wind drawn on the disturbance figure, or None if it was not known."""
    steps_shaded: int
    intermediate_markers: int
    """Positions marked on the trajectories between the start and the end (one per vehicle per step start)."""


# --------------------------------------------------------------------------------------------------- reading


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


def write_mission_info(directory: Path | str, mission: Any, controller_params: object | None = None) -> Path:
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
    markers = []
    for event in events:
        a, b = (index.get(v) for v in event.vehicles)
        if a is None or b is None:
            continue
        distance = np.linalg.norm(data.position[:, a] - data.position[:, b], axis=1)
        start = int(np.searchsorted(data.t, event.t_s - 1e-6))
        if start >= len(data.t):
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
class _StepSpan:
    number: int
    label: str
    t_start: float
    t_end: float


def step_spans(data: FlightData) -> list[_StepSpan]:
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
        spans.append(_StepSpan(number, text, t0, t1))
    return spans


def _short_label(label: str) -> str:
    """The words before the first comma or parenthesis: 'wedge formation', 'hold until settled'."""
    return label.split(",")[0].split(" (")[0]


# --------------------------------------------------------------------------------------------------- figures


def _figure(width: float, height: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=100, layout="constrained")


def _save(fig: Any, out: Path, stem: str) -> list[Path]:
    paths = []
    for fmt in FORMATS:
        path = out / f"{stem}.{fmt}"
        fig.savefig(path, format=fmt)
        paths.append(path)
    return paths


def _colors(n: int) -> list[Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n <= 10 else "viridis"]
    return [cmap(k % 10) if n <= 10 else cmap(k / max(1, n - 1)) for k in range(n)]


def _title(data: FlightData, what: str) -> str:
    mission = data.info.mission
    controller = data.info.controller
    parts = [p for p in (mission, controller) if p]
    return f"{what}" + (f" — {', '.join(parts)}" if parts else "")


def _trajectory_figure(
    data: FlightData, out: Path, distance_m: float
) -> tuple[list[Path], list[CollisionMarker], int]:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    fig = _figure(7.0, 6.5)
    ax = fig.add_subplot()
    n = len(data.names)
    colors = _colors(n)
    many = n > 10
    east, north = data.position[:, :, 1], data.position[:, :, 0]
    for k, name in enumerate(data.names):
        ax.plot(
            east[:, k], north[:, k], color=colors[k], lw=0.8 if many else 1.4, label=None if many else name
        )
    first = np.array([_first_finite(data.position[:, k]) for k in range(n)])
    last = np.array([_first_finite(data.position[::-1, k]) for k in range(n)])
    ax.scatter(first[:, 1], first[:, 0], marker="o", s=36, facecolors="white", edgecolors=colors, zorder=3)
    ax.scatter(last[:, 1], last[:, 0], marker="s", s=36, c=colors, zorder=3)
    # Intermediate positions: where each vehicle was when each step after the first began.
    intermediate = 0
    t_first, t_last = float(data.t[0]), float(data.t[-1])
    marks = [s.t_start for s in step_spans(data) if t_first < s.t_start < t_last]
    for t_mark in sorted(set(marks)):
        tick = min(int(np.searchsorted(data.t, t_mark)), len(data.t) - 1)
        p = data.position[tick]
        ok = np.isfinite(p).all(axis=1)
        ax.scatter(
            p[ok, 1],
            p[ok, 0],
            marker="^",
            s=18,
            c=[colors[k] for k in np.flatnonzero(ok)],
            alpha=0.6,
            zorder=3,
        )
        intermediate += int(ok.sum())
    markers = collision_markers(data, distance_m)
    for marker in markers:
        for east_m, north_m in marker.positions_en:
            ax.add_patch(
                Circle(
                    (east_m, north_m), distance_m / 2.0, fill=False, ls="--", lw=1.2, color="red", zorder=4
                )
            )
        (ea, na), (eb, nb) = marker.positions_en
        ax.annotate(
            f"{marker.vehicles[0]}-{marker.vehicles[1]} {marker.distance_m:.2f} m\nat {marker.t_s:.1f} s",
            ((ea + eb) / 2, (na + nb) / 2),
            xytext=(12, 12),
            textcoords="offset points",
            color="red",
            fontsize=8,
        )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(True, alpha=0.3)
    handles = [
        Line2D([], [], marker="o", ls="", mfc="white", mec="k", label="start"),
        Line2D([], [], marker="s", ls="", color="k", label="end"),
        Line2D([], [], marker="^", ls="", color="k", alpha=0.6, label="at each step start"),
        Line2D([], [], ls="--", color="red", label=f"collision ({distance_m:g} m: circles overlap)"),
    ]
    if not many:
        handles = ax.get_legend_handles_labels()[0] + handles
    ax.legend(handles=handles, fontsize=8, loc="best")
    ax.set_title(_title(data, f"trajectories, {len(markers)} collision{'s' if len(markers) != 1 else ''}"))
    return _save(fig, out, "trajectories"), markers, intermediate


def _first_finite(series: np.ndarray) -> np.ndarray:
    ok = np.flatnonzero(np.isfinite(series).all(axis=1))
    return series[ok[0]] if ok.size else np.full(3, np.nan)


def _as_axes(ned: np.ndarray) -> np.ndarray:
    """NED -> (north, east, altitude): altitude is up, as people read it."""
    out = np.array(ned, dtype=float, copy=True)
    out[..., 2] *= -1.0
    return out


def _vehicle_figure(data: FlightData, out: Path, vehicle: str) -> list[Path]:
    k = data.names.index(vehicle)
    fig = _figure(10.0, 7.5)
    axes = fig.subplots(3, 2, sharex=True)
    position, desired = _as_axes(data.position[:, k]), _as_axes(data.desired[:, k])
    command, velocity = _as_axes(data.command[:, k]), _as_axes(data.velocity[:, k])
    for axis, name in enumerate(_AXES):
        left, right = axes[axis]
        left.plot(data.t, position[:, axis], lw=1.4, label="position")
        left.plot(data.t, desired[:, axis], lw=1.2, ls="--", label="desired")
        left.set_ylabel(f"{name} (m)")
        right.plot(data.t, command[:, axis], lw=1.2, color="tab:green", label="velocity command")
        right.plot(data.t, velocity[:, axis], lw=0.8, color="tab:gray", alpha=0.8, label="velocity")
        right.set_ylabel(f"{name} (m/s)")
        for ax in (left, right):
            ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=8)
    axes[0][1].legend(fontsize=8)
    axes[-1][0].set_xlabel("time (s)")
    axes[-1][1].set_xlabel("time (s)")
    fig.suptitle(_title(data, f"{vehicle}: position, desired position and velocity command"))
    return _save(fig, out, f"vehicle-{_file_safe(vehicle)}")


def _file_safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "vehicle"


def _shade_steps(ax: Any, spans: list[_StepSpan], label: bool) -> None:
    for k, span in enumerate(spans):
        if span.t_end <= span.t_start:
            continue
        ax.axvspan(span.t_start, span.t_end, color="0.85" if k % 2 == 0 else "0.95", zorder=0, lw=0)
        if label:
            ax.text(
                (span.t_start + span.t_end) / 2,
                0.98,
                span.label.replace(" + ", "\n"),
                transform=ax.get_xaxis_transform(),
                rotation=90,
                ha="center",
                va="top",
                fontsize=7,
                color="0.25",
                clip_on=True,
            )


def _formation_figure(data: FlightData, out: Path, distance_m: float) -> tuple[list[Path], int]:
    fig = _figure(10.0, 6.5)
    top, bottom = fig.subplots(2, 1, sharex=True)
    spans = [s for s in step_spans(data) if s.t_end > data.t[0]]
    error = data.slot_error
    with np.errstate(all="ignore"), warnings.catch_warnings():  # ticks while landing have no slots (NaN)
        warnings.simplefilter("ignore", RuntimeWarning)
        top.plot(data.t, np.nanmax(error, axis=1), lw=1.3, color="tab:red", label="max slot error")
        top.plot(data.t, np.nanmean(error, axis=1), lw=1.3, color="tab:blue", label="mean slot error")
    top.set_ylabel("formation error (m)")
    top.set_ylim(bottom=0)
    _shade_steps(top, spans, label=True)
    top.legend(fontsize=8, loc="upper right")
    separation = data.min_separation()
    bottom.plot(data.t, separation, lw=1.3, color="tab:purple", label="minimum separation")
    bottom.axhline(distance_m, color="red", ls="--", lw=1.0, label=f"collision distance {distance_m:g} m")
    bottom.set_ylabel("separation (m)")
    bottom.set_xlabel("time (s)")
    bottom.set_ylim(bottom=0)
    _shade_steps(bottom, spans, label=False)
    bottom.legend(fontsize=8, loc="upper right")
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
        ax.set_xlim(data.t[0], data.t[-1])
    fig.suptitle(_title(data, "formation error and minimum separation"))
    return _save(fig, out, "formation"), len(spans)


def _disturbance_figure(data: FlightData, out: Path, wind: tuple[float, float, float] | None) -> list[Path]:
    fig = _figure(10.0, 7.0)
    axes = fig.subplots(3, 1, sharex=True)
    n = len(data.names)
    colors = _colors(n)
    estimate = data.disturbance  # NED, like the wind; the down axis stays down here (it is a velocity)
    axis_names = ("north", "east", "down")
    spans = [s for s in step_spans(data) if s.t_end > data.t[0]]
    with warnings.catch_warnings():  # ticks while landing carry no estimate (NaN): their mean is NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        mean = np.nanmean(estimate, axis=1)
    for axis, ax in enumerate(axes):
        for k in range(n):
            ax.plot(
                data.t,
                estimate[:, k, axis],
                lw=0.7,
                color=colors[k],
                alpha=0.6,
                label=data.names[k] if n <= 10 and axis == 0 else None,
            )
        ax.plot(data.t, mean[:, axis], lw=1.6, color="k", label="mean over vehicles" if axis == 0 else None)
        if wind is not None:
            ax.axhline(
                wind[axis], color="red", ls="--", lw=1.2, label="injected mean wind" if axis == 0 else None
            )
        ax.set_ylabel(f"{axis_names[axis]} (m/s)")
        ax.grid(True, alpha=0.3)
        # Shaded steps show where the estimate means nothing (the autopilot lands on its own, not on our command).
        _shade_steps(ax, spans, label=axis == 0)
        ax.set_xlim(data.t[0], data.t[-1])
    axes[0].legend(fontsize=7, ncol=3, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    reference = "" if wind is not None else " (injected wind unknown)"
    fig.suptitle(_title(data, f"disturbance estimate{reference}"))
    return _save(fig, out, "disturbance")


def plot_log(
    directory: Path | str,
    out: Path | str | None = None,
    vehicle: str | None = None,
    kinds: Sequence[str] = FIGURE_KINDS,
) -> PlotReport:
    """Draw the figures of the flight log in ``directory`` into ``out`` (default: the log directory).

    ``vehicle`` names the vehicle of the per-axis figure (default: the first one); ``kinds`` picks figures
    from :data:`FIGURE_KINDS`.
    """
    unknown = [k for k in kinds if k not in FIGURE_KINDS]
    if unknown:
        raise ConfigError(f"figure kind {unknown[0]!r} is not known; allowed: {', '.join(FIGURE_KINDS)}")
    data = read_log(directory)
    chosen = data.names[0] if vehicle is None else vehicle
    if chosen not in data.names:
        from swarmctl.fleet.plural import names_text

        allowed = names_text(data.names, data.names)  # short at any N
        raise ConfigError(f"--vehicle {chosen!r} is not in the log; allowed: {allowed}")
    target = Path(directory) if out is None else Path(out)
    target.mkdir(parents=True, exist_ok=True)
    distance = data.info.collision_distance_m
    files: list[Path] = []
    markers: list[CollisionMarker] = []
    intermediate = steps = 0
    if "trajectories" in kinds:
        paths, markers, intermediate = _trajectory_figure(data, target, distance)
        files += paths
    if "vehicle" in kinds:
        files += _vehicle_figure(data, target, chosen)
    if "formation" in kinds:
        paths, steps = _formation_figure(data, target, distance)
        files += paths
    if "disturbance" in kinds:
        files += _disturbance_figure(data, target, data.info.wind_mean)
    return PlotReport(
        files=tuple(files),
        vehicle=chosen,
        collisions=tuple(markers),
        wind_reference=data.info.wind_mean if "disturbance" in kinds else None,
        steps_shaded=steps,
        intermediate_markers=intermediate,
    )


def describe(report: PlotReport) -> str:
    """One line per figure written, and what the trajectory figure marked."""
    lines = [str(p) for p in report.files]
    pairs = ", ".join(
        f"{'-'.join(m.vehicles)} {m.distance_m:.2f} m at {m.t_s:.1f} s" for m in report.collisions
    )
    lines.append(f"collisions marked: {len(report.collisions)}" + (f" ({pairs})" if pairs else ""))
    if report.wind_reference is None:
        lines.append("wind reference: unknown (no mission.json or summary.json with the wind)")
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``swarmctl plot`` (shared by ``python -m swarmctl.plot``)."""
    parser.add_argument(
        "logdir", help="flight log directory (ticks.csv, events.csv) from `swarmctl fly --log`"
    )
    parser.add_argument("--out", metavar="DIR", help="where to write the figures (default: LOGDIR)")
    parser.add_argument(
        "--vehicle", metavar="NAME", help="vehicle of the per-axis figure (default: the first)"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m swarmctl.plot", description=__doc__.splitlines()[0])
    add_arguments(parser)
    args = parser.parse_args(argv)
    print(describe(plot_log(args.logdir, args.out, args.vehicle)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
