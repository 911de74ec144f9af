"""Flight metrics, computed online tick by tick (no need to keep the whole flight in memory).

- per step: when it started, when the formation settled (every vehicle within ``tolerance`` of its slot for
  ``dwell`` seconds; the time reported is when that window began), the RMS slot error after settling, the
  maximum slot error, and the overshoot (how far any vehicle went past its slot along its approach direction);
- for the flight: minimum separation while airborne; collisions: each time a pair comes closer than the
  collision distance counts once (until that pair is apart again); near misses: each time a pair comes closer
  than the near-miss distance without colliding counts once (until it is a little farther apart again);
- for the loop: period and compute-time percentiles, ticks and overruns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "NEAR_MISS_HYSTERESIS_M",
    "NEAR_MISS_MARGIN_M",
    "LoopStats",
    "SeparationTracker",
    "SettleTracker",
    "StepMetrics",
    "min_separation",
    "percentile",
]

NEAR_MISS_MARGIN_M = 0.5
"""A pair within this much of the collision distance is a near miss, by default (see the mission format)."""
NEAR_MISS_HYSTERESIS_M = 0.1
"""A near miss ends once the pair is this much beyond the near-miss distance: a pair hovering at the threshold
is one near miss, not one per tick."""


def min_separation(positions: np.ndarray) -> float:
    """The smallest distance between two vehicles with finite positions (N, 3); NaN with fewer than two."""
    finite = positions[np.all(np.isfinite(positions), axis=1)]
    if len(finite) < 2:
        return math.nan
    i, j = np.triu_indices(len(finite), 1)
    return float(np.min(np.linalg.norm(finite[i] - finite[j], axis=1)))


def percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(np.asarray(values), q)) if values else None


@dataclass
class SettleTracker:
    """Is the formation settled? Every vehicle within ``tolerance_m`` of its slot for ``dwell_s``."""

    tolerance_m: float
    dwell_s: float
    inside_since: float | None = None
    settled: bool = False

    def reset(self) -> None:
        self.inside_since = None
        self.settled = False

    def update(self, t: float, errors: np.ndarray) -> None:
        known = errors[np.isfinite(errors)]
        inside = bool(known.size) and bool(np.all(known <= self.tolerance_m))
        if not inside:
            self.inside_since = None
            self.settled = False
            return
        if self.inside_since is None:
            self.inside_since = t
        self.settled = t - self.inside_since >= self.dwell_s - 1e-9


@dataclass
class StepMetrics:
    """Metrics of one mission step, fed every tick from its start until the next step that moves the target."""

    name: str
    kind: str
    formation: str | None
    t_start_s: float
    tolerance_m: float
    dwell_s: float
    measure: bool = True
    """False for steps whose slot error means nothing (takeoff, land)."""
    t_settled_s: float | None = None
    max_error_m: float = 0.0
    overshoot_m: float = 0.0
    _tracker: SettleTracker = field(init=False)
    _sq_sum: float = 0.0
    _count: int = 0
    _approach: np.ndarray | None = None
    _desired: np.ndarray | None = None

    def __post_init__(self) -> None:
        self._tracker = SettleTracker(self.tolerance_m, self.dwell_s)

    def update(self, t: float, positions: np.ndarray, desired: np.ndarray) -> None:
        if not self.measure:
            return
        delta = desired - positions
        errors = np.linalg.norm(delta, axis=1)
        finite = np.isfinite(errors)
        if not finite.any():
            return
        if self._desired is None or not np.array_equal(desired, self._desired):
            # A new target (or a moving leader): approach directions are taken from where each vehicle is now.
            norms = np.where(errors > self.tolerance_m, errors, np.inf)
            self._approach = delta / norms[:, None]
            self._desired = desired.copy()
        self.max_error_m = max(self.max_error_m, float(np.nanmax(errors)))
        assert self._approach is not None
        past = -np.einsum("ij,ij->i", delta, self._approach)  # > 0 once a vehicle is beyond its slot
        past = past[np.isfinite(past)]
        if past.size:
            self.overshoot_m = max(self.overshoot_m, float(past.max()))
        self._tracker.update(t, errors)
        if self._tracker.settled and self.t_settled_s is None:
            self.t_settled_s = self._tracker.inside_since
        if self.t_settled_s is not None:
            self._sq_sum += float(np.sum(errors[finite] ** 2))
            self._count += int(finite.sum())

    @property
    def rms_error_m(self) -> float | None:
        return math.sqrt(self._sq_sum / self._count) if self._count else None

    def as_dict(self) -> dict[str, object]:
        return {
            "name": self.name,
            "kind": self.kind,
            "formation": self.formation,
            "t_start_s": round(self.t_start_s, 3),
            "t_settled_s": None if self.t_settled_s is None else round(self.t_settled_s, 3),
            "settle_time_s": None if self.t_settled_s is None else round(self.t_settled_s - self.t_start_s, 3),
            "rms_error_m": None if self.rms_error_m is None else round(self.rms_error_m, 4),
            "max_error_m": round(self.max_error_m, 4) if self.measure else None,
            "overshoot_m": round(self.overshoot_m, 4) if self.measure else None,
        }


@dataclass
class SeparationTracker:
    """Minimum pairwise distance, collisions (a pair closer than ``collision_distance_m``) and near misses (a
    pair closer than ``near_miss_m``, ``collision_distance_m + NEAR_MISS_MARGIN_M`` unless given).

    Both are episodes, one event each: a collision lasts while the pair stays closer than the collision distance;
    a near miss begins below ``near_miss_m`` and lasts until the pair is ``hysteresis_m`` beyond it (or no longer
    seen). A near miss that comes within the collision distance is a collision, not a near miss as well: its
    near-miss event is withdrawn (the console line said so when it began, which was true then)."""

    collision_distance_m: float
    names: list[str]
    near_miss_m: float | None = None
    hysteresis_m: float = NEAR_MISS_HYSTERESIS_M
    min_separation_m: float = math.inf
    min_pair: tuple[int, int] | None = None
    events: list[dict[str, object]] = field(default_factory=list)
    """One per collision: when it began (``t_s``), the pair, and the closest distance while it lasted."""
    near_miss_events: list[dict[str, object]] = field(default_factory=list)
    """One per near miss that did not become a collision: when it began, the pair, and the closest distance."""
    new_near_misses: list[tuple[int, int]] = field(default_factory=list)
    """The pairs whose near miss began at the last :meth:`update` (not those that collided at once)."""
    _pairs: tuple[np.ndarray, np.ndarray] = field(default_factory=lambda: (np.zeros(0, int), np.zeros(0, int)))
    _close: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    _near: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    _closest: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Per pair: the closest distance of its current collision or near miss."""
    _open: dict[int, dict[str, object]] = field(default_factory=dict)
    """Pair index -> its collision event, while it lasts."""
    _open_near: dict[int, dict[str, object] | None] = field(default_factory=dict)
    """Pair index -> its near-miss event while it lasts (None once it became a collision)."""

    def __post_init__(self) -> None:
        if self.near_miss_m is None:
            self.near_miss_m = self.collision_distance_m + NEAR_MISS_MARGIN_M

    def restart(self) -> None:
        """A new flight: no pair is close yet."""
        self._close = np.zeros(0, bool)
        self._near = np.zeros(0, bool)
        self._open = {}
        self._open_near = {}
        self.new_near_misses = []

    def _pair_indices(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        if len(self._pairs[0]) != n * (n - 1) // 2:
            self._pairs = np.triu_indices(n, 1)
        if len(self._close) != len(self._pairs[0]):
            p = len(self._pairs[0])
            self._close, self._near, self._closest = np.zeros(p, bool), np.zeros(p, bool), np.full(p, np.inf)
            self._open, self._open_near = {}, {}
        return self._pairs

    def _event(self, t: float, k: int, distance: float) -> dict[str, object]:
        a, b = int(self._pairs[0][k]), int(self._pairs[1][k])
        return {"t_s": round(t, 3), "vehicles": [self.names[a], self.names[b]], "distance_m": round(distance, 3)}

    def update(self, t: float, positions: np.ndarray) -> list[tuple[int, int]]:
        """Record this tick; returns the pairs that just came closer than the collision distance (the pairs whose
        near miss just began are in :attr:`new_near_misses`)."""
        self.new_near_misses = []
        n = positions.shape[0]
        if n < 2:
            return []
        i, j = self._pair_indices(n)
        d = np.linalg.norm(positions[i] - positions[j], axis=1)
        ok = np.isfinite(d)
        if ok.any():
            k = int(np.argmin(np.where(ok, d, np.inf)))
            if d[k] < self.min_separation_m:
                self.min_separation_m = float(d[k])
                self.min_pair = (int(i[k]), int(j[k]))
        assert self.near_miss_m is not None
        close = d < self.collision_distance_m  # NaN compares False: a pair no longer seen is apart
        near = (d < self.near_miss_m) | (self._near & (d < self.near_miss_m + self.hysteresis_m)) | close
        began = close & ~self._close
        began_near = near & ~self._near
        self._closest[began | began_near] = np.inf
        closer = near & (d < self._closest)
        self._closest = np.where(closer, d, self._closest)
        for c in np.nonzero(began_near)[0]:
            event = None if close[c] else self._event(t, int(c), float(d[c]))
            self._open_near[int(c)] = event
            if event is not None:
                self.near_miss_events.append(event)
                self.new_near_misses.append((int(i[c]), int(j[c])))
        for c in np.nonzero(began)[0]:
            self._open[int(c)] = event = self._event(t, int(c), float(d[c]))
            self.events.append(event)
            withdrawn = self._open_near.get(int(c))
            if withdrawn is not None:  # the near miss came within the collision distance: it is a collision
                self.near_miss_events = [e for e in self.near_miss_events if e is not withdrawn]
                self._open_near[int(c)] = None
        for c in np.nonzero(closer)[0]:  # a pair still close: its event's distance is the closest so far
            for event in (self._open.get(int(c)), self._open_near.get(int(c))):
                if event is not None:
                    event["distance_m"] = round(float(d[c]), 3)
        for c in np.nonzero(self._close & ~close)[0]:
            self._open.pop(int(c), None)
        for c in np.nonzero(self._near & ~near)[0]:
            self._open_near.pop(int(c), None)
        self._close, self._near = close, near
        return [(int(i[c]), int(j[c])) for c in np.nonzero(began)[0]]


@dataclass
class LoopStats:
    """The control loop's figures. ``overruns`` counts the ticks that did not keep the period: deadlines that
    passed before the loop got to them (the ticker's count, set by the fleet), or, where more, ticks whose own
    compute took longer than the period (in simulated time no deadline is ever missed, yet such a tick could
    not keep the rate in real time)."""

    rate_hz: float
    ticks: int = 0
    late: int = 0
    """Deadlines missed, as the ticker counts them."""
    slow: int = 0
    """Ticks whose own compute (CPU time where known) exceeded the period."""
    stalls: int = 0
    periods_s: list[float] = field(default_factory=list)
    compute_s: list[float] = field(default_factory=list)
    _last: float | None = None

    @property
    def overruns(self) -> int:
        return max(self.late, self.slow)

    @overruns.setter
    def overruns(self, value: int) -> None:
        self.late = value

    def restart(self) -> None:
        """A new flight: the gap to its first tick is not a loop period."""
        self._last = None

    def record(self, t: float, compute_s: float, cpu_s: float | None = None) -> None:
        """One tick at ``t``: its compute time (wall) and, if known, the CPU time it used; a tick is slow when
        its CPU time (else its compute time) exceeds the period. CPU time, since a tick descheduled by a busy
        machine did not itself take long."""
        if self._last is not None:
            self.periods_s.append(t - self._last)
        self._last = t
        self.compute_s.append(compute_s)
        if (compute_s if cpu_s is None else cpu_s) > 1.0 / self.rate_hz:
            self.slow += 1
        self.ticks += 1

    def as_dict(self) -> dict[str, object]:
        def ms(q: float) -> float | None:
            v = percentile(self.periods_s, q)
            return None if v is None else round(v * 1e3, 3)

        def us(q: float) -> float | None:
            v = percentile(self.compute_s, q)
            return None if v is None else round(v * 1e6, 1)

        return {
            "rate_hz": self.rate_hz,
            "ticks": self.ticks,
            "overruns": self.overruns,
            "stalls": self.stalls,
            "period_p50_ms": ms(50),
            "period_p99_ms": ms(99),
            "compute_p50_us": us(50),
            "compute_p99_us": us(99),
        }
