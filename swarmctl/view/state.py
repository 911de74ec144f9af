"""What the web view shows, read from the fleet between ticks: one cheap snapshot, then JSON off the tick.

:func:`snapshot` copies a few numbers per vehicle (N x a dozen floats) into plain Python values; it runs in the
view's own task on the event loop, never inside a control tick, and touches nothing the loop owns (it only
reads). :class:`Trails` keeps each vehicle's recent track and the leader's, sampled at the view's own rate.
Serialising (``json.dumps``) happens once per frame for every viewer, in the publisher, not in the loop.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from swarmctl.clock import now
from swarmctl.report import min_separation

if TYPE_CHECKING:
    from swarmctl.mission.replay import MissionRun
    from swarmctl.shell import Shell

__all__ = ["Trails", "snapshot"]

TRAIL_POINTS = 60
"""Points kept per trail (at the view's rate of about 5 a second: about 12 s of track)."""
EVENTS_SHOWN = 30


def _num(value: float, digits: int = 3) -> float | None:
    """JSON has no NaN: unknown numbers go as null."""
    return round(float(value), digits) if math.isfinite(value) else None


def _point(p: Sequence[float] | np.ndarray) -> list[float | None]:
    return [_num(p[0]), _num(p[1]), _num(p[2]) if len(p) > 2 else None]


class Trails:
    """The last :data:`TRAIL_POINTS` horizontal positions of each vehicle and of the virtual leader."""

    def __init__(self, n: int, points: int = TRAIL_POINTS) -> None:
        self.vehicles: list[deque[tuple[float, float]]] = [deque(maxlen=points) for _ in range(n)]
        self.leader: deque[tuple[float, float]] = deque(maxlen=points * 4)

    def add(self, positions: np.ndarray, leader: np.ndarray | None) -> None:
        for trail, p in zip(self.vehicles, positions):
            if math.isfinite(p[0]) and math.isfinite(p[1]):
                point = (round(float(p[0]), 2), round(float(p[1]), 2))
                if not trail or trail[-1] != point:
                    trail.append(point)
        if leader is not None:
            point = (round(float(leader[0]), 2), round(float(leader[1]), 2))
            if not self.leader or self.leader[-1] != point:
                self.leader.append(point)


def _close_pairs(positions: np.ndarray, distance_m: float) -> list[list[int]]:
    n = len(positions)
    if n < 2:
        return []
    i, j = np.triu_indices(n, 1)
    d = np.linalg.norm(positions[i] - positions[j], axis=1)
    close = np.nonzero(np.isfinite(d) & (d < distance_m))[0]
    return [[int(i[c]), int(j[c])] for c in close]


def snapshot(run: MissionRun, shell: Shell | None, trails: Trails) -> dict[str, Any]:
    """The state of the flight now, as plain JSON-ready values (one frame of the view)."""
    fleet = run.fleet
    t = now()
    telemetry = [v.telemetry for v in fleet.vehicles]
    positions = np.array([tel.position_ned for tel in telemetry], dtype=float)
    target = fleet.target
    flying = target is not None and not fleet.monitoring
    desired = target.desired() if flying and target is not None else None
    leader = target.leader if target is not None else None
    trails.add(positions, leader)
    safe_m = float(fleet.law.repulsion.safe_distance_m)
    collision_m = float(fleet.settings.collision_distance_m)
    vehicles = []
    for k, (vehicle, tel) in enumerate(zip(fleet.vehicles, telemetry)):
        age = t - tel.timestamp_s
        vehicles.append({
            "name": vehicle.name,
            "mode": tel.flight_mode.value,
            "armed": tel.armed,
            "pos": _point(tel.position_ned),
            "alt": _num(-tel.position_ned[2], 2),
            "slot": None if desired is None else _point(desired[k]),
            "error": _num(fleet.errors[k]) if desired is not None else None,
            "link_age": None if math.isinf(age) else _num(age, 2),
            "battery": _num(tel.battery_pct, 0),
            "active": bool(fleet.safety.active[k]),
            "trail": list(trails.vehicles[k]),
        })
    periods = fleet.stats.periods_s[-int(fleet.settings.rate_hz):]
    rate = 1.0 / float(np.mean(periods)) if periods else math.nan
    settled = bool(fleet.settle.settled) and target is not None and not target.moving
    state = shell.state if shell is not None else ("flying" if flying else "ground")
    formation = getattr(shell, "formation", None) if shell is not None else None
    now_sep = [] if len(positions) < 2 else _close_pairs(positions, safe_m)
    return {
        "t": _num(t - run.t0, 2),
        "state": state,
        "step": run.current,
        "mission": None if shell is None else shell._mission_text(),
        "formation": None if formation is None else {
            "shape": formation.shape, "spacing": formation.spacing_m, "heading": formation.heading_deg,
            "assignment": formation.assignment,
        },
        "leader": None if leader is None else _point(leader),
        "leader_path": [] if target is None else [_point(p) for p in target.path],
        "leader_trail": list(trails.leader),
        "moving": bool(target is not None and target.moving),
        "settled": settled,
        "min_sep": _num(fleet.min_separation_m),
        "min_sep_now": _num(min_separation(positions)),
        "safe_m": safe_m,
        "collision_m": collision_m,
        "close_pairs": now_sep,
        "colliding": _close_pairs(positions, collision_m),
        "collisions": fleet.separation.events[-20:],
        "collision_count": len(fleet.separation.events),
        "loop": {
            "rate_hz": _num(rate, 1), "target_hz": fleet.stats.rate_hz, "ticks": fleet.stats.ticks,
            "overruns": fleet.stats.overruns, "stalls": fleet.stats.stalls,
        },
        "incidents": [i.as_dict() for i in fleet.safety.incidents[-20:]],
        "events": fleet.log.events[-EVENTS_SHOWN:],
        "vehicles": vehicles,
    }

