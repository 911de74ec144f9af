"""The safety policy and the monitor that applies it every control tick.

Faults the ground station detects itself, and what it does (each configurable in the mission's ``safety:``
section, see missions/README.md):

=====================  ==========================================  =========================================
fault                  detected when                               action
=====================  ==========================================  =========================================
telemetry stale        no position sample for ``stale_s`` (0.5 s)  that vehicle is commanded to hold; the
                       or a non-finite position                    others keep formation (repulsion still
                                                                   counts its last known position); then
                                                                   ``on_vehicle_lost`` for the swarm
link lost              no heartbeat (backend's ``connected``)      same as stale
link back              fresh telemetry again for 1 s               re-admitted only if ``rejoin: auto``
command refused        arm / takeoff / offboard refused after      every airborne vehicle lands (or holds:
                       bounded retries with backoff                ``on_command_refused``)
loop overrun / stall   a tick more than two periods late           zero velocity sent at once, logged
separation breach      a pair closer than the collision distance   logged; ``on_separation: hold`` holds all
geofence               a setpoint that would leave the fence       clamped (the outward part removed)
                       a vehicle outside the fence                 commanded back inside, or landed
bad numbers            NaN or inf telemetry or controller output   zero velocity instead, logged
=====================  ==========================================  =========================================

Time the ground station itself could not read telemetry (its loop stalled, see :meth:`SafetyMonitor.note_blind`)
does not count towards ``stale_s``: a stall of our own is not the vehicles' silence. A vehicle that really went
quiet is then found stale at most that long later.

``on_vehicle_lost``: ``continue`` (the remaining vehicles take the formation's slots for N-1), ``hold`` (the
mission stops and every vehicle holds) or ``land`` (the mission stops and every vehicle lands).

Pure: no asyncio and no I/O; the fleet feeds it snapshots and carries out what it returns.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarmctl.errors import ConfigError
from swarmctl.settings import check_limits, limited, non_negative, one_of, positive

__all__ = ["VEHICLE_LOST_ACTIONS", "Geofence", "Incident", "SafetyMonitor", "SafetyPolicy"]

VEHICLE_LOST_ACTIONS = ("continue", "hold", "land")
REJOIN_RULES = ("auto", "never")
SEPARATION_ACTIONS = ("log", "hold")
REFUSED_ACTIONS = ("land", "hold")
FENCE_ACTIONS = ("return", "land")
_LOOKAHEAD = "geofence.lookahead_s and return_speed_mps must be > 0"


@dataclass(frozen=True)
class Geofence:
    """A vertical cylinder (``radius_m`` about the mission origin) or polygon (north, east vertices), with a
    ceiling (altitude above the origin). ``lookahead_s``: a setpoint is clamped when following it for that long
    would cross the fence."""

    radius_m: float | None = limited(None, 0.0, low_open=True, optional=True)
    polygon: tuple[tuple[float, float], ...] | None = None
    ceiling_m: float = positive(120.0)
    action: str = one_of("return", FENCE_ACTIONS)
    lookahead_s: float = positive(1.0, message=_LOOKAHEAD)
    return_speed_mps: float = positive(1.0, message=_LOOKAHEAD)

    def __post_init__(self) -> None:
        if (self.radius_m is None) == (self.polygon is None):
            raise ConfigError("geofence: give exactly one of radius_m or polygon")
        check_limits(self, "geofence.", plain=True)
        if self.polygon is not None and len(self.polygon) < 3:
            raise ConfigError("geofence.polygon needs at least 3 vertices (north, east)")

    def inside(self, positions: np.ndarray) -> np.ndarray:
        """Boolean (N,): strictly inside the fence (horizontally and below the ceiling)."""
        p = np.asarray(positions, dtype=float)
        below = -p[:, 2] <= self.ceiling_m
        if self.radius_m is not None:
            inside: np.ndarray = (np.hypot(p[:, 0], p[:, 1]) <= self.radius_m) & below
            return inside
        return _polygon_inside(np.asarray(self.polygon, dtype=float), p[:, :2]) & below

    def inward(self, positions: np.ndarray) -> np.ndarray:
        """Unit horizontal direction (N, 3) back towards the inside (towards the origin / polygon centroid)."""
        p = np.asarray(positions, dtype=float)
        centre = np.zeros(2) if self.polygon is None else np.asarray(self.polygon, dtype=float).mean(axis=0)
        d = centre - p[:, :2]
        norm = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        out = np.zeros_like(p)
        out[:, :2] = d / norm[:, None]
        out[:, 2] = np.where(-p[:, 2] > self.ceiling_m, 1.0, 0.0)  # above the ceiling: down
        return out

    def clamp(self, positions: np.ndarray, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Remove the part of each command that would carry its vehicle out within ``lookahead_s``.

        Returns (clamped commands, mask of vehicles whose command was changed)."""
        p = np.asarray(positions, dtype=float)
        c = np.array(commands, dtype=float, copy=True)
        ahead = p + c * self.lookahead_s
        leaving = ~self.inside(ahead) & self.inside(p)
        if leaving.any():
            inward = self.inward(p[leaving])
            horizontal = c[leaving].copy()
            horizontal[:, 2] = 0.0
            outward = -np.einsum("ij,ij->i", horizontal, inward)
            horizontal += np.maximum(outward, 0.0)[:, None] * inward  # drop only the outward component
            c[leaving, :2] = horizontal[:, :2]
            over = -(p[leaving, 2] + c[leaving, 2] * self.lookahead_s) > self.ceiling_m
            c[leaving, 2] = np.where(over, np.maximum(c[leaving, 2], 0.0), c[leaving, 2])
            # if that was not enough (e.g. a polygon corner), stop the vehicle
            still = ~self.inside(p[leaving] + c[leaving] * self.lookahead_s)
            rows = np.nonzero(leaving)[0][still]
            c[rows] = 0.0
        return c, leaving


def _polygon_inside(polygon: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Even-odd rule, vectorised over points."""
    x, y = points[:, 0][:, None], points[:, 1][:, None]
    x1, y1 = polygon[:, 0][None, :], polygon[:, 1][None, :]
    x2, y2 = np.roll(polygon[:, 0], -1)[None, :], np.roll(polygon[:, 1], -1)[None, :]
    crosses = ((y1 > y) != (y2 > y)) & (x < (x2 - x1) * (y - y1) / np.where(y2 == y1, 1e-12, y2 - y1) + x1)
    inside: np.ndarray = np.count_nonzero(crosses, axis=1) % 2 == 1
    return inside


BLIND_MEMORY_S = 60.0
"""How long a stall of the ground station is remembered (longer-silent vehicles are stale whatever it was)."""


@dataclass(frozen=True)
class SafetyPolicy:
    stale_s: float = positive(0.5)
    rejoin_after_s: float = non_negative(1.0)
    dead_reckoning_s: float = non_negative(1.5)
    on_vehicle_lost: str = one_of("hold", VEHICLE_LOST_ACTIONS)
    rejoin: str = one_of("never", REJOIN_RULES)
    on_separation: str = one_of("log", SEPARATION_ACTIONS)
    on_command_refused: str = one_of("land", REFUSED_ACTIONS)
    geofence: Geofence | None = None

    def __post_init__(self) -> None:
        check_limits(self, "safety.", plain=True)


@dataclass(frozen=True)
class Incident:
    t_s: float
    kind: str
    vehicles: tuple[str, ...]
    action: str

    def as_dict(self) -> dict[str, object]:
        return {"t_s": round(self.t_s, 3), "kind": self.kind, "vehicles": list(self.vehicles), "action": self.action}


@dataclass
class SafetyMonitor:
    """Tracks which vehicles are usable and reports changes as incidents. Feed it one snapshot per tick."""

    policy: SafetyPolicy
    names: list[str]
    active: np.ndarray = field(init=False)
    """Vehicles the formation controls. A lost vehicle is inactive until it rejoins."""
    last_good: np.ndarray = field(init=False)
    """Last fresh position of each vehicle."""
    last_velocity: np.ndarray = field(init=False)
    last_time: np.ndarray = field(init=False)
    incidents: list[Incident] = field(default_factory=list)
    _fresh_since: np.ndarray = field(init=False)
    _link_reported: np.ndarray = field(init=False)
    _blind: list[tuple[float, float]] = field(init=False)

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Every vehicle usable, nothing known: a new flight. The incidents so far are kept."""
        n = len(self.names)
        self.active = np.ones(n, dtype=bool)
        self.last_good = np.full((n, 3), np.nan)
        self.last_velocity = np.zeros((n, 3))
        self.last_time = np.full(n, np.nan)
        self._fresh_since = np.full(n, np.nan)
        self._link_reported = np.zeros(n, dtype=bool)
        self._blind = []

    def note_blind(self, start: float, end: float) -> None:
        """The ground station could not process telemetry from ``start`` to ``end`` (its loop stalled)."""
        self._blind = [b for b in self._blind if b[1] > end - BLIND_MEMORY_S] + [(start, end)]

    def silence(self, t: float, timestamps: np.ndarray) -> np.ndarray:
        """How long each vehicle has not been heard at ``t``, without the time we were not listening."""
        age = t - np.asarray(timestamps, dtype=float)
        for start, end in self._blind:
            age -= np.clip(min(end, t) - np.maximum(start, timestamps), 0.0, None)
        return age

    def record(self, t: float, kind: str, indices: list[int] | tuple[int, ...], action: str) -> Incident:
        incident = Incident(t, kind, tuple(self.names[i] for i in indices), action)
        self.incidents.append(incident)
        return incident

    def assess(
        self,
        t: float,
        positions: np.ndarray,
        timestamps: np.ndarray,
        connected: np.ndarray,
        velocities: np.ndarray | None = None,
    ) -> tuple[list[int], list[int], list[tuple[int, str]]]:
        """Returns (vehicles lost now, vehicles that may rejoin now, [(vehicle, reason)]): the reasons also list
        vehicles already out whose link has now gone too."""
        finite = np.isfinite(positions).all(axis=1)
        fresh = finite & connected & (self.silence(t, timestamps) <= self.policy.stale_s)
        np.copyto(self.last_good, positions, where=fresh[:, None])
        np.copyto(self.last_time, timestamps, where=fresh)
        if velocities is not None:
            np.copyto(self.last_velocity, velocities, where=(fresh & np.isfinite(velocities).all(axis=1))[:, None])
        if fresh.all() and self.active.all() and not self._link_reported.any():
            return [], [], []  # every vehicle heard, in the formation, on its link: nothing changes
        lost_now: list[tuple[int, str]] = []
        for i in (int(k) for k in np.nonzero(self.active & ~fresh)[0]):
            if not connected[i]:
                reason = "link_lost"
            elif not finite[i]:
                reason = "bad_telemetry"
            else:
                reason = "telemetry_stale"
            lost_now.append((i, reason))
        newly_out = {i for i, _ in lost_now}
        for i, _ in lost_now:
            self.active[i] = False
            self._fresh_since[i] = np.nan
        # A link loss is reported once per loss, also when stale telemetry (which shows first) took it out.
        link_gone = ~connected & ~self._link_reported
        self._link_reported = ~connected
        for i in (int(k) for k in np.nonzero(link_gone)[0]):
            if i not in newly_out:
                lost_now.append((i, "link_lost"))
        rejoin: list[int] = []
        for i in (int(k) for k in np.nonzero(~self.active)[0]):
            if not fresh[i]:
                self._fresh_since[i] = np.nan
                continue
            if np.isnan(self._fresh_since[i]):
                self._fresh_since[i] = t
            if self.policy.rejoin == "auto" and t - self._fresh_since[i] >= self.policy.rejoin_after_s:
                rejoin.append(i)
                self._fresh_since[i] = np.nan  # one request; if it fails, it waits for a fresh spell again
        newly = [i for i, _ in lost_now if i in newly_out]
        return newly, rejoin, lost_now

    def obstacle_positions(self, t: float, positions: np.ndarray) -> np.ndarray:
        """Where each vehicle is, as far as we know: a lost one is dead-reckoned from its last fresh sample.

        It goes on at about its last velocity for a while: it is sent zero velocity when it is taken out, and
        PX4's velocity loop takes about a second to stop it; one whose link is down flies its last command until
        PX4's offboard-loss failsafe stops it (COM_OF_LOSS_T, 1 s, and the stop). So it is extrapolated with its
        last velocity for up to ``dead_reckoning_s``: the others then keep clear of where it really is, not of
        where it was seen last.
        """
        out = np.array(positions, dtype=float, copy=True)
        rows = ~self.active | ~np.isfinite(out).all(axis=1)
        if rows.any():
            age = np.clip(t - self.last_time[rows], 0.0, self.policy.dead_reckoning_s)
            age = np.where(np.isfinite(age), age, 0.0)
            out[rows] = self.last_good[rows] + self.last_velocity[rows] * age[:, None]
        return out
