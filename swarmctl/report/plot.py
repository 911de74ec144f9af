"""``swarmctl plot LOGDIR``: the paper's kinds of figure from any flight log (see :mod:`swarmctl.report.log`).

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
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from swarmctl.argv import ArgumentParser, run_main
from swarmctl.errors import ConfigError
from swarmctl.report.figures import (
    disturbance_figure,
    formation_figure,
    trajectory_figure,
    vehicle_figure,
)
from swarmctl.report.flight_data import CollisionMarker, read_log

__all__ = ["FIGURE_KINDS", "PlotReport", "add_arguments", "describe", "main", "plot_log"]

FIGURE_KINDS = ("trajectories", "vehicle", "formation", "disturbance")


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
        paths, markers, intermediate = trajectory_figure(data, target, distance)
        files += paths
    if "vehicle" in kinds:
        files += vehicle_figure(data, target, chosen)
    if "formation" in kinds:
        paths, steps = formation_figure(data, target, distance)
        files += paths
    if "disturbance" in kinds:
        files += disturbance_figure(data, target, data.info.wind_mean)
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
    """The options of ``swarmctl plot`` (shared by ``python -m swarmctl.report.plot``)."""
    parser.add_argument(
        "logdir", help="flight log directory (ticks.csv, events.csv) from `swarmctl fly --log`"
    )
    parser.add_argument("--out", metavar="DIR", help="where to write the figures (default: LOGDIR)")
    parser.add_argument(
        "--vehicle", metavar="NAME", help="vehicle of the per-axis figure (default: the first)"
    )


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(
        prog="python -m swarmctl.report.plot", description="Draw the paper's kinds of figure from a flight log."
    )
    add_arguments(parser)
    args = parser.parse_args(argv)
    print(describe(plot_log(args.logdir, args.out, args.vehicle)))
    return 0


if __name__ == "__main__":
    run_main(main, "python -m swarmctl.report.plot")

