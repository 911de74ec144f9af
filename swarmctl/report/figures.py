"""The four figures of :mod:`swarmctl.report.plot`, each drawn on a :class:`matplotlib.figure.Figure` and written
as PNG and SVG, and the drawing helpers they share with :mod:`swarmctl.report.preview`."""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from swarmctl.report.flight_data import CollisionMarker, FlightData, StepSpan, collision_markers, step_spans

__all__ = [
    "FORMATS",
    "colors_for",
    "disturbance_figure",
    "formation_figure",
    "new_figure",
    "save_figure",
    "trajectory_figure",
    "vehicle_figure",
]

FORMATS = ("png", "svg")
_AXES = ("north", "east", "altitude")


def new_figure(width: float, height: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=100, layout="constrained")


def save_figure(fig: Any, out: Path, stem: str) -> list[Path]:
    paths = []
    for fmt in FORMATS:
        path = out / f"{stem}.{fmt}"
        fig.savefig(path, format=fmt)
        paths.append(path)
    return paths


def colors_for(n: int) -> list[Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n <= 10 else "viridis"]
    return [cmap(k % 10) if n <= 10 else cmap(k / max(1, n - 1)) for k in range(n)]


def _title(data: FlightData, what: str) -> str:
    mission = data.info.mission
    controller = data.info.controller
    parts = [p for p in (mission, controller) if p]
    return f"{what}" + (f" — {', '.join(parts)}" if parts else "")


def trajectory_figure(
    data: FlightData, out: Path, distance_m: float
) -> tuple[list[Path], list[CollisionMarker], int]:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle

    fig = new_figure(7.0, 6.5)
    ax = fig.add_subplot()
    n = len(data.names)
    colors = colors_for(n)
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
    return save_figure(fig, out, "trajectories"), markers, intermediate


def _first_finite(series: np.ndarray) -> np.ndarray:
    ok = np.flatnonzero(np.isfinite(series).all(axis=1))
    return series[ok[0]] if ok.size else np.full(3, np.nan)


def _as_axes(ned: np.ndarray) -> np.ndarray:
    """NED -> (north, east, altitude): altitude is up, as people read it."""
    out = np.array(ned, dtype=float, copy=True)
    out[..., 2] *= -1.0
    return out


def vehicle_figure(data: FlightData, out: Path, vehicle: str) -> list[Path]:
    k = data.names.index(vehicle)
    fig = new_figure(10.0, 7.5)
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
    return save_figure(fig, out, f"vehicle-{_file_safe(vehicle)}")


def _file_safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "vehicle"


def _shade_steps(ax: Any, spans: list[StepSpan], label: bool) -> None:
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


def formation_figure(data: FlightData, out: Path, distance_m: float) -> tuple[list[Path], int]:
    fig = new_figure(10.0, 6.5)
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
    return save_figure(fig, out, "formation"), len(spans)


def disturbance_figure(data: FlightData, out: Path, wind: tuple[float, float, float] | None) -> list[Path]:
    fig = new_figure(10.0, 7.0)
    axes = fig.subplots(3, 1, sharex=True)
    n = len(data.names)
    colors = colors_for(n)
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
    return save_figure(fig, out, "disturbance")
