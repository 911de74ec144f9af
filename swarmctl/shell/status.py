"""What the shell shows of the swarm: the ``status`` table and the terminal's one-line live status bar."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from swarmctl.clock import now
from swarmctl.mission import FormationStep
from swarmctl.report import min_separation

if TYPE_CHECKING:
    from swarmctl.fleet import Fleet, FormationTarget

__all__ = ["format_status", "status_line"]


def _loop_rate_hz(fleet: Fleet) -> float:
    """Measured loop rate over the last second of ticks (NaN before two ticks)."""
    periods = fleet.stats.periods_s[-int(fleet.settings.rate_hz) :]
    return 1.0 / float(np.mean(periods)) if periods else math.nan


def _shape_text(formation: FormationStep) -> str:
    what = "custom" if formation.shape == "custom" else f"{formation.shape} {formation.spacing_m:g} m"
    return f"{what}, heading {formation.heading_deg:g} deg, {formation.assignment}"


_LOOP_FLIES = ("taking off", "flying", "landing")
"""The shell's states in which the formation loop flies the swarm (not: on the ground, or after a landing that
failed, being secured in Hold or held there)."""


def _formation_text(formation: FormationStep | None, target: FormationTarget | None, state: str) -> str:
    """What the swarm flies now; while keeping station (takeoff, land) or when nothing is flown, the last
    formation is named as such rather than as the one flown."""
    last = "no formation yet" if formation is None else f"last {_shape_text(formation)}"
    if state not in _LOOP_FLIES or target is None:
        return f"none ({last})" if formation is not None else "none"
    if formation is None or target.fixed_positions is not None:
        return f"station keeping ({last})"
    return _shape_text(formation)


def format_status(fleet: Fleet, formation: FormationStep | None, state: str, mission: str | None = None) -> str:
    """The ``status`` table: one row per vehicle, then the swarm's formation, settling, separation and loop."""
    t = now()
    rows = [("vehicle", "mode", "armed", "north", "east", "alt", "slot err", "battery", "link age")]
    for k, vehicle in enumerate(fleet.vehicles):
        tel = vehicle.telemetry
        north, east, down = tel.position_ned
        err = fleet.errors[k] if fleet.target is not None and state != "ground" else math.nan
        age = t - tel.timestamp_s
        rows.append((
            vehicle.name,
            tel.flight_mode.value,
            "yes" if tel.armed else "no",
            f"{north:.2f}",
            f"{east:.2f}",
            f"{-down:.2f}",
            "-" if math.isnan(err) else f"{err:.2f} m",
            "-" if math.isnan(tel.battery_pct) else f"{tel.battery_pct:.0f} %",
            "never" if math.isinf(age) else f"{age:.2f} s",
        ))
    widths = [max(len(row[c]) for row in rows) for c in range(len(rows[0]))]
    lines = ["  ".join(cell.rjust(w) if c >= 3 else cell.ljust(w) for c, (cell, w) in enumerate(zip(row, widths)))
             for row in rows]
    target = fleet.target
    settled = fleet.settle.settled and state == "flying" and not (target is not None and target.moving)
    leader = moving = ""
    if target is not None and target.fixed_positions is None and state in _LOOP_FLIES:  # a formation is flown
        leader = f", leader ({target.leader[0]:.1f}, {target.leader[1]:.1f})"
        moving = " moving" if target.moving else ""
    lines.append(
        f"swarm: {state}; formation {_formation_text(formation, target, state)}{leader}{moving}; "
        f"settled {'yes' if settled else 'no'}"
        + (f"; mission {mission}" if mission else "")
    )
    flight_min = fleet.min_separation_m
    lines.append(
        f"separation: now {_metres(min_separation(fleet.positions))}, flight minimum "
        f"{'n/a' if math.isinf(flight_min) else f'{flight_min:.2f} m'}; collisions {len(fleet.separation.events)}, "
        f"near misses {len(fleet.separation.near_miss_events)}"
    )
    stats = fleet.stats
    lines.append(
        f"loop: {stats.ticks} ticks, {_hertz(_loop_rate_hz(fleet))} (target {stats.rate_hz:g} Hz), "
        f"{stats.overruns} overruns, {stats.stalls} stalls; repulsion "
        f"{'on' if fleet.law.repulsion.enabled else 'off'} (gain {fleet.law.repulsion.gain:g}, "
        f"safe {fleet.law.repulsion.safe_distance_m:g} m); avoidance {fleet.avoidance}; tick log {'on' if fleet.log.enabled else 'off'}"
    )
    return "\n".join(lines)


def _metres(value: float) -> str:
    """A distance, or n/a while it is not known (no two vehicles seen)."""
    return f"{value:.2f} m" if math.isfinite(value) else "n/a"


def _hertz(value: float) -> str:
    """A rate, or n/a before the loop has ticked."""
    return f"{value:.1f} Hz" if math.isfinite(value) else "n/a"


def status_line(fleet: Fleet, formation: FormationStep | None, state: str) -> str:
    """The one-line live status (the terminal's bottom bar)."""
    target = fleet.target
    shape = "none" if target is None or state not in _LOOP_FLIES else ("hold" if formation is None or target.fixed_positions is not None
                                           else formation.shape)
    settled = fleet.settle.settled and state == "flying"
    return (
        f" {state} | formation {shape} | settled {'yes' if settled else 'no'} | "
        f"min sep {_metres(min_separation(fleet.positions))} | loop {_hertz(_loop_rate_hz(fleet))}, "
        f"{fleet.stats.ticks} ticks"
    )
