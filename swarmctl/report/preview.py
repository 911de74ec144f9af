"""``swarmctl validate --plot DIR``: the predicted flight drawn like a show preview, before anything flies.

The prediction (:func:`swarmctl.mission.preflight.predict`) writes its flight log into DIR; from it are drawn, with
:mod:`swarmctl.report.plot`'s figures and conventions (PNG and SVG, Agg and SVG canvases, no pyplot):

``trajectories``, ``formation``
    the whole predicted flight, as ``swarmctl plot`` draws a flown one (``mission.json`` tells them the
    collision distance and the wind the prediction flew);
``transitions``
    a top view per formation and move step: every vehicle's predicted track from the step's start until the
    next step that changes the target (open circle: where it starts, square: where it ends, cross: its slot
    at the end), and the step's closest approach marked: the pair joined by a line, with dashed circles of
    diameter ``collision_distance_m`` around both (they overlap exactly when the pair comes too close), red
    when it does.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from swarmctl.mission import Mission
from swarmctl.mission.preflight import Prediction, StepPrediction, planned_mission, step_label
from swarmctl.report.figures import colors_for, new_figure, save_figure
from swarmctl.report.flight_data import FlightData, read_log, write_mission_info
from swarmctl.report.plot import plot_log

__all__ = ["TRANSITION_KINDS", "plot_prediction"]

TRANSITION_KINDS = ("formation", "move")
"""The steps that get a panel of their own in the ``transitions`` figure."""


def plot_prediction(prediction: Prediction, mission: Mission, out: Path | str) -> list[Path]:
    """Draw the figures of a prediction whose log is in ``out`` (``predict(mission, log_dir=out)``) into it."""
    out = Path(out)
    write_mission_info(out, planned_mission(mission))
    report = plot_log(out, kinds=("trajectories", "formation"))
    data = read_log(out)
    return [*report.files, *_transitions_figure(data, prediction, mission.name, out)]


def _transitions_figure(data: FlightData, prediction: Prediction, name: str, out: Path) -> list[Path]:
    from matplotlib.lines import Line2D

    steps = [s for s in prediction.steps if s.flown and s.step.kind in TRANSITION_KINDS]
    cols = min(3, max(1, len(steps)))
    rows = max(1, math.ceil(len(steps) / cols))
    fig = new_figure(4.2 * cols, 4.2 * rows + 0.6)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    colors = colors_for(len(data.names))
    for ax, step in zip(axes, steps):
        _panel(ax, data, step, prediction.collision_distance_m, colors)
    for ax in axes[len(steps):]:
        ax.set_axis_off()
    if not steps:
        axes[0].text(0.5, 0.5, "no formation or move step", ha="center", va="center", transform=axes[0].transAxes)
    if steps and len(data.names) <= 10:
        axes[0].legend(
            handles=[Line2D([], [], color=colors[k], label=n) for k, n in enumerate(data.names)], fontsize=7,
            loc="best",
        )
    title = f"{name}: predicted transitions (no gusts, noise or faults)\n{_short_verdict(prediction)}"
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, out, "transitions")


def _short_verdict(prediction: Prediction) -> str:
    closest = prediction.closest
    if not closest.known or closest.pair is None:
        return "no two vehicles seen in flight"
    pair = f"{closest.pair[0]}-{closest.pair[1]} {closest.distance_m:.2f} m"
    if not prediction.conflicts:
        return f"no conflict: closest approach {pair} (collision distance {prediction.collision_distance_m:g} m)"
    step = prediction.first_conflict
    where = f" in step {step.number}" if step is not None else ""
    expected = ", expected (expect_collisions: true)" if prediction.expect_collisions else ""
    return f"CONFLICT{where}: {pair}, closer than {prediction.collision_distance_m:g} m{expected}"


def _panel(ax: Any, data: FlightData, step: StepPrediction, distance_m: float, colors: list[Any]) -> None:
    from matplotlib.patches import Circle

    assert step.t_start_s is not None and step.t_end_s is not None
    ticks = np.flatnonzero((data.t >= step.t_start_s - 1e-6) & (data.t <= step.t_end_s + 1e-6))
    many = len(data.names) > 10
    if ticks.size:
        track = data.position[ticks]
        for k in range(len(data.names)):
            ax.plot(track[:, k, 1], track[:, k, 0], color=colors[k], lw=0.7 if many else 1.2)
        first, last = track[0], track[-1]
        ax.scatter(first[:, 1], first[:, 0], marker="o", s=24, facecolors="white", edgecolors=colors, zorder=3)
        ax.scatter(last[:, 1], last[:, 0], marker="s", s=24, c=colors, zorder=3)
        slots = data.desired[ticks[-1]]
        ax.scatter(slots[:, 1], slots[:, 0], marker="x", s=30, c="0.3", lw=0.9, zorder=4)
    closest = step.closest
    title = f"step {step.number} {step_label(step.step)}"
    if closest.known and closest.pair is not None and closest.t_s is not None:
        a, b = (data.names.index(v) for v in closest.pair)
        tick = int(np.argmin(np.abs(data.t - closest.t_s)))
        pa, pb = data.position[tick, a], data.position[tick, b]
        color = "red" if closest.distance_m < distance_m else "tab:green"
        ax.plot([pa[1], pb[1]], [pa[0], pb[0]], color=color, lw=1.5, zorder=5)
        for p in (pa, pb):
            ring = Circle((p[1], p[0]), distance_m / 2.0, fill=False, ls="--", lw=1.0, color=color, zorder=5)
            ax.add_patch(ring)
        ax.annotate(
            f"{closest.pair[0]}-{closest.pair[1]} {closest.distance_m:.2f} m\nat {closest.t_s:.1f} s",
            ((pa[1] + pb[1]) / 2, (pa[0] + pb[0]) / 2), xytext=(10, 10), textcoords="offset points",
            color=color, fontsize=8,
        )
        title += f"\nclosest {closest.distance_m:.2f} m ({closest.pair[0]}, {closest.pair[1]})"
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)", fontsize=8)
    ax.set_ylabel("north (m)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, alpha=0.3)
