"""Flight metrics, computed online tick by tick (no need to keep the whole flight in memory).

- per step: when it started, when the formation settled (every vehicle within ``tolerance`` of its slot for
  ``dwell`` seconds; the time reported is when that window began), the RMS slot error after settling, the
  maximum slot error, and the overshoot (how far any vehicle went past its slot along its approach direction);
- for the flight: minimum separation while airborne; collisions: each time a pair comes closer than the
  collision distance counts once (until that pair is 0.1 m beyond it again); near misses: each time a pair comes closer
  than the near-miss distance without colliding counts once (until it is a little farther apart again). From
  ``KDTREE_MIN_VEHICLES`` on, the pairs are found with a KD-tree rather than from all N (N - 1) / 2 of them;
- for the loop: period and compute-time percentiles, ticks and overruns.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numba
import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "KDTREE_MIN_VEHICLES",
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


KDTREE_MIN_VEHICLES = 500
"""From this many vehicles on, pairs are found with a KD-tree instead of from all N (N - 1) / 2 of them (measured
on grid formations: all pairs, compiled, take 13 us at N = 100 and 0.21 ms at N = 400, the tree 78 us and 0.25 ms;
at N = 1000 the tree takes 0.66 ms, all pairs 1.1 ms)."""
_SLACK = 1e-9
"""The KD-tree's distances may differ from ``np.linalg.norm``'s in the last bits (see :func:`_measure`)."""


def _all_pairs_python(points: np.ndarray, reach: float) -> tuple[
    float, int, int, np.ndarray, np.ndarray, np.ndarray
]:
    """Over all pairs i < j of ``points`` (M >= 2, 3) in row order: the closest (distance, i, j), the first
    among equals, and every pair closer than ``reach`` with its distance (``np.linalg.norm``'s arithmetic)."""
    m = points.shape[0]
    cap = m * (m - 1) // 2
    near_i = np.empty(cap, dtype=np.intp)
    near_j = np.empty(cap, dtype=np.intp)
    near_d = np.empty(cap)
    best, best_i, best_j, count = math.inf, 0, 1, 0
    for i in range(m):
        for j in range(i + 1, m):
            dx = points[i, 0] - points[j, 0]
            dy = points[i, 1] - points[j, 1]
            dz = points[i, 2] - points[j, 2]
            d = math.sqrt(dx * dx + dy * dy + dz * dz)
            if d < best:
                best, best_i, best_j = d, i, j
            if d < reach:
                near_i[count], near_j[count], near_d[count] = i, j, d
                count += 1
    return best, best_i, best_j, near_i[:count], near_j[:count], near_d[:count]


# Compiled when imported (from the on-disk cache after the first time): every tick measures every pair.
_all_pairs: Callable[[np.ndarray, float], tuple[float, int, int, np.ndarray, np.ndarray, np.ndarray]] = numba.njit(
    "Tuple((f8, intp, intp, intp[:], intp[:], f8[:]))(f8[:, :], f8)", cache=True
)(_all_pairs_python)


def _slot_errors_python(delta: np.ndarray, approach: np.ndarray, tolerance: float) -> tuple[
    float, float, float, int, bool
]:
    """Per tick of a step, from ``delta`` (N, 3) = slot - position (NaN rows: not judged): the largest error,
    how far the farthest vehicle went past its slot along ``approach``, the sum of squared errors, how many
    were judged, and whether all of those are within ``tolerance``."""
    largest, past, sq_sum, count, inside = -math.inf, -math.inf, 0.0, 0, True
    for k in range(delta.shape[0]):
        e = math.sqrt(delta[k, 0] * delta[k, 0] + delta[k, 1] * delta[k, 1] + delta[k, 2] * delta[k, 2])
        if not math.isfinite(e):
            continue
        largest = max(largest, e)
        sq_sum += e * e
        count += 1
        inside = inside and e <= tolerance
        beyond = -(delta[k, 0] * approach[k, 0] + delta[k, 1] * approach[k, 1] + delta[k, 2] * approach[k, 2])
        if math.isfinite(beyond):
            past = max(past, beyond)
    return largest, past, sq_sum, count, inside and count > 0


# Compiled when imported (from the on-disk cache after the first time): every open step measures every tick.
_slot_errors: Callable[[np.ndarray, np.ndarray, float], tuple[float, float, float, int, bool]] = numba.njit(
    "Tuple((f8, f8, f8, intp, b1))(f8[:, :], f8[:, :], f8)", cache=True
)(_slot_errors_python)


def _measure(points: np.ndarray, tree: cKDTree | None, reach: float) -> tuple[
    tuple[float, int, int] | None, np.ndarray, np.ndarray, np.ndarray
]:
    """The closest pair of finite ``points`` (M, 3), the first in row order among equals, as (distance, i, j)
    (None with fewer than two), and every pair (i < j, in row order) closer than ``reach`` with its distance.

    ``tree``: a KD-tree of ``points`` (for many points); without one every pair is measured. Either way each
    distance is ``np.linalg.norm``'s: the tree is asked for a little more than needed, and what it finds is
    judged by the norm, so both give the same answer."""
    if len(points) < 2:
        empty = np.zeros(0, np.intp)
        return None, empty, empty, np.zeros(0)
    if tree is None:
        best, best_i, best_j, i, j, d = _all_pairs(np.asarray(points, dtype=float), float(reach))
        return (best, best_i, best_j), i, j, d
    nearest, _ = tree.query(points, k=2)
    shortest = float(np.asarray(nearest)[:, 1].min())
    i, j = _tree_pairs(tree, max(reach, shortest * (1.0 + 2 * _SLACK) + _SLACK))
    d = np.linalg.norm(points[i] - points[j], axis=1)
    k = int(np.argmin(d))
    keep = d < reach
    return (float(d[k]), int(i[k]), int(j[k])), i[keep], j[keep], d[keep]


def _tree(points: np.ndarray) -> cKDTree:
    return cKDTree(points, balanced_tree=False, compact_nodes=False)  # built every tick: the quicker build


def _tree_pairs(tree: cKDTree, reach: float) -> tuple[np.ndarray, np.ndarray]:
    pairs = tree.query_pairs(reach * (1.0 + _SLACK) + _SLACK, output_type="ndarray").reshape(-1, 2)
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    return pairs[:, 0].astype(np.intp), pairs[:, 1].astype(np.intp)


def min_separation(positions: np.ndarray) -> float:
    """The smallest distance between two vehicles with finite positions (N, 3); NaN with fewer than two."""
    finite = positions[np.isfinite(positions).all(axis=1)]
    closest, *_ = _measure(finite, _tree(finite) if len(finite) >= KDTREE_MIN_VEHICLES else None, 0.0)
    return math.nan if closest is None else closest[0]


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
        judged = np.isfinite(errors)  # NaN: a vehicle not judged; at least one must be
        self.update_inside(t, bool(judged.any()) and not ((errors > self.tolerance_m) & judged).any())

    def update_inside(self, t: float, inside: bool) -> None:
        """:meth:`update` with whether every known vehicle is within the tolerance already found."""
        if not inside:
            self.inside_since = None
            self.settled = False
            return
        if self.inside_since is None:
            self.inside_since = t
        self.settled = t - self.inside_since >= self.dwell_s - 1e-9


def _approach(delta: np.ndarray, errors: np.ndarray, tolerance: float) -> np.ndarray:
    """Unit vectors from where each vehicle is to its slot; zero for one already within ``tolerance``."""
    return delta / np.where(errors > tolerance, errors, np.inf)[:, None]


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
    _measured: bool = False
    """Whether any vehicle was judged in this step (else its errors are unknown, not zero)."""
    _approach: np.ndarray | None = None
    _desired: np.ndarray | None = None
    _desired_seen: np.ndarray | None = None

    def __post_init__(self) -> None:
        self._tracker = SettleTracker(self.tolerance_m, self.dwell_s)

    def update(self, t: float, positions: np.ndarray, desired: np.ndarray) -> None:
        if not self.measure:
            return
        delta = np.asarray(desired, dtype=float) - positions
        # A read-only target (the fleet's, computed once per formation) is unchanged if it is the same array.
        same = desired is self._desired_seen and not desired.flags.writeable
        if not same and (self._desired is None or not np.array_equal(desired, self._desired)):
            # A new target (or a moving leader): approach directions are taken from where each vehicle is now.
            errors = np.linalg.norm(delta, axis=1)
            if not np.isfinite(errors).any():
                return  # nobody seen: the approach is taken once somebody is
            self._approach = _approach(delta, errors, self.tolerance_m)
            self._desired = desired.copy()
        self._desired_seen = desired
        assert self._approach is not None
        unset = np.isnan(self._approach[:, 0])
        if unset.any():  # not seen when the target changed: its approach is taken from where it is first seen
            first = unset & np.isfinite(delta).all(axis=1)
            if first.any():
                self._approach[first] = _approach(delta[first], np.linalg.norm(delta[first], axis=1), self.tolerance_m)
        largest, past, sq_sum, count, inside = _slot_errors(delta, self._approach, self.tolerance_m)
        if count == 0:
            return
        self._measured = True
        self.max_error_m = max(self.max_error_m, largest)
        self.overshoot_m = max(self.overshoot_m, past)  # past > 0 once a vehicle is beyond its slot
        self._tracker.update_inside(t, inside)
        if self._tracker.settled and self.t_settled_s is None:
            self.t_settled_s = self._tracker.inside_since
        if self.t_settled_s is not None:
            self._sq_sum += sq_sum
            self._count += count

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
            "max_error_m": round(self.max_error_m, 4) if self.measure and self._measured else None,
            "overshoot_m": round(self.overshoot_m, 4) if self.measure and self._measured else None,
        }


@dataclass
class SeparationTracker:
    """Minimum pairwise distance, collisions (a pair closer than ``collision_distance_m``) and near misses (a
    pair closer than ``near_miss_m``, ``collision_distance_m + NEAR_MISS_MARGIN_M`` unless given).

    Both are episodes, one event each: a collision begins below the collision distance, a near miss below
    ``near_miss_m``, and each lasts until the pair is ``hysteresis_m`` beyond its distance (or no longer seen). A near miss that comes within the collision distance is a collision, not a near miss as well: its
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
    kdtree_min_vehicles: int = KDTREE_MIN_VEHICLES
    """From this many vehicles seen on, close pairs and the closest pair are found with a KD-tree (the same
    figures and events as from every pair, without measuring all N (N - 1) / 2 of them every tick)."""
    _n: int = 0
    _close: set[int] = field(default_factory=set)
    """The keys (i * N + j, i < j) of the pairs closer than the collision distance at the last update."""
    _near: set[int] = field(default_factory=set)
    """... and of the pairs in a near miss (a collision is one too)."""
    _closest: dict[int, float] = field(default_factory=dict)
    """Per pair in a near miss: the closest distance of its current collision or near miss."""
    _open: dict[int, dict[str, object]] = field(default_factory=dict)
    """Pair key -> its collision event, while it lasts."""
    _open_near: dict[int, dict[str, object] | None] = field(default_factory=dict)
    """Pair key -> its near-miss event while it lasts (None once it became a collision)."""

    def __post_init__(self) -> None:
        if self.near_miss_m is None:
            self.near_miss_m = self.collision_distance_m + NEAR_MISS_MARGIN_M

    def restart(self) -> None:
        """A new flight: no pair is close yet."""
        self._n = 0
        self.new_near_misses = []

    def _event(self, t: float, i: int, j: int, distance: float) -> dict[str, object]:
        return {"t_s": round(t, 3), "vehicles": [self.names[i], self.names[j]], "distance_m": round(distance, 3)}

    def update(self, t: float, positions: np.ndarray) -> list[tuple[int, int]]:
        """Record this tick; returns the pairs that just came closer than the collision distance (the pairs whose
        near miss just began are in :attr:`new_near_misses`)."""
        self.new_near_misses = []
        n = positions.shape[0]
        if n < 2:
            return []
        if n != self._n:  # a new flight, or another swarm: nothing carried over
            self._n = n
            self._close, self._near, self._closest, self._open, self._open_near = set(), set(), {}, {}, {}
        assert self.near_miss_m is not None
        seen = np.nonzero(np.isfinite(positions).all(axis=1))[0]  # a pair no longer seen is apart
        points = positions[seen]
        tree = _tree(points) if len(points) >= max(2, self.kdtree_min_vehicles) else None
        # Only pairs within the near-miss distance (plus its hysteresis) can be near, or collide.
        closest, a, b, d = _measure(points, tree, self.near_miss_m + self.hysteresis_m)
        if closest is not None and closest[0] < self.min_separation_m:
            self.min_separation_m = closest[0]
            self.min_pair = (int(seen[closest[1]]), int(seen[closest[2]]))
        if not len(d) and not self._near:
            return []  # no pair is close, nor was one: nothing begins or ends
        i, j = seen[a], seen[b]
        keys = (i.astype(np.int64) * n + j).tolist()
        was_close = np.array([key in self._close for key in keys], dtype=bool)
        was_near = np.array([key in self._near for key in keys], dtype=bool)
        # Both end only once the pair is hysteresis_m beyond: a pair jittering about the distance is one episode.
        close = (d < self.collision_distance_m) | (was_close & (d < self.collision_distance_m + self.hysteresis_m))
        near = (d < self.near_miss_m) | (was_near & (d < self.near_miss_m + self.hysteresis_m)) | close
        began = close & ~was_close
        began_near = near & ~was_near
        fresh = began | began_near
        previous = np.array([math.inf if fresh[c] else self._closest.get(key, math.inf) for c, key in enumerate(keys)])
        closer = near & (d < previous)
        self._closest = {keys[c]: float(d[c] if closer[c] else previous[c]) for c in np.nonzero(near)[0]}
        for c in np.nonzero(began_near)[0]:
            event = None if close[c] else self._event(t, int(i[c]), int(j[c]), float(d[c]))
            self._open_near[keys[c]] = event
            if event is not None:
                self.near_miss_events.append(event)
                self.new_near_misses.append((int(i[c]), int(j[c])))
        for c in np.nonzero(began)[0]:
            self._open[keys[c]] = event = self._event(t, int(i[c]), int(j[c]), float(d[c]))
            self.events.append(event)
            withdrawn = self._open_near.get(keys[c])
            if withdrawn is not None:  # the near miss came within the collision distance: it is a collision
                self.near_miss_events = [e for e in self.near_miss_events if e is not withdrawn]
                self._open_near[keys[c]] = None
        for c in np.nonzero(closer)[0]:  # a pair still close: its event's distance is the closest so far
            for event in (self._open.get(keys[c]), self._open_near.get(keys[c])):
                if event is not None:
                    event["distance_m"] = round(float(d[c]), 3)
        close_keys = {keys[c] for c in np.nonzero(close)[0]}
        near_keys = {keys[c] for c in np.nonzero(near)[0]}
        for key in self._close - close_keys:
            self._open.pop(key, None)
        for key in self._near - near_keys:
            self._open_near.pop(key, None)
        self._close, self._near = close_keys, near_keys
        return [(int(i[c]), int(j[c])) for c in np.nonzero(began)[0]]


def _count_python(counts: np.ndarray, values: np.ndarray, bin_s: float) -> None:
    """Count each finite value in its bin of ``bin_s`` (negative ones in the first, the longest in the last)."""
    last = counts.shape[0] - 1
    for value in values:
        if math.isfinite(value):
            counts[last if value >= last * bin_s else int(max(value, 0.0) / bin_s)] += 1


# Compiled when imported (from the on-disk cache after the first time): every tick counts every vehicle's latency.
_count: Callable[[np.ndarray, np.ndarray, float], None] = numba.njit("void(i8[:], f8[:], f8)", cache=True)(
    _count_python
)


class LatencyHistogram:
    """Latencies counted in 0.1 ms bins up to 2 s (one more bin for longer ones): a flight of any length and
    size costs the same 160 KB, and a percentile is good to the bin."""

    BIN_S = 1e-4
    BINS = 20_000

    def __init__(self) -> None:
        self.counts = np.zeros(self.BINS + 1, dtype=np.int64)

    def add(self, latency_s: np.ndarray) -> None:
        _count(self.counts, np.asarray(latency_s, dtype=float), self.BIN_S)

    def percentile_ms(self, q: float) -> float | None:
        """The ``q``-th percentile in milliseconds (the middle of its bin; None before any value)."""
        total = int(self.counts.sum())
        if total == 0:
            return None
        k = int(np.searchsorted(np.cumsum(self.counts), max(1, math.ceil(q / 100.0 * total))))
        return round((k + 0.5) * self.BIN_S * 1e3, 2)


@dataclass
class LoopStats:
    """The control loop's figures. ``overruns`` counts the ticks that did not keep the period: deadlines passed
    before the loop got to them, or their own compute took longer than the period (in simulated time no deadline
    is ever missed, yet such a tick could not keep the rate in real time)."""

    rate_hz: float
    ticks: int = 0
    overruns: int = 0
    """Ticks that did not keep the period: deadlines were missed before them, or their compute exceeded it."""
    late: int = 0
    """Deadlines missed, as the loop's ticker counts them (over every flight of a session)."""
    slow: int = 0
    """Ticks whose own compute (CPU time where known) exceeded the period."""
    stalls: int = 0
    periods_s: list[float] = field(default_factory=list)
    """From one tick's start (when it reads the telemetry) to the next one's: the period the control law samples
    at."""
    handover_periods_s: list[float] = field(default_factory=list)
    """From one tick's end (its setpoints handed to the backend) to the next one's: what the vehicles see, the
    period plus the change in compute time."""
    compute_s: list[float] = field(default_factory=list)
    cpu_s: list[float] = field(default_factory=list)
    """The CPU time of each tick, where known (what a busy machine does not inflate)."""
    latency: LatencyHistogram = field(default_factory=lambda: LatencyHistogram())
    """Telemetry to setpoint: from a sample's arrival to the first setpoint computed from it being handed to the
    backend, one value per vehicle and new sample."""
    _last: tuple[float, float] | None = None
    """The previous tick's start and end."""
    _last_slow: bool = False

    def restart(self) -> None:
        """A new flight: the gap to its first tick is not a loop period."""
        self._last = None
        self._last_slow = False

    def record(
        self, t: float, compute_s: float, cpu_s: float | None = None, ended: float | None = None, missed: int = 0
    ) -> None:
        """One tick that started at ``t`` and ended at ``ended`` (default: ``t + compute_s``): its compute time
        (wall), if known the CPU time it used, and the deadlines ``missed`` before it; a tick is slow when its CPU
        time (else its compute time) exceeds the period. CPU time, since a tick descheduled by a busy machine did
        not itself take long."""
        ended = t + compute_s if ended is None else ended
        if self._last is not None:
            self.periods_s.append(t - self._last[0])
            self.handover_periods_s.append(ended - self._last[1])
        self._last = (t, ended)
        self.compute_s.append(compute_s)
        if cpu_s is not None:
            self.cpu_s.append(cpu_s)
        slow = (compute_s if cpu_s is None else cpu_s) > 1.0 / self.rate_hz
        self.slow += slow
        self.late += missed
        # A slow tick makes the next one late: that lateness is the slow tick's overrun, counted once.
        self.overruns += slow or (missed > 0 and not self._last_slow)
        self._last_slow = slow
        self.ticks += 1

    def record_latency(self, latency_s: np.ndarray) -> None:
        """Telemetry-to-setpoint latencies of setpoints handed over now (NaN: not counted)."""
        self.latency.add(latency_s)

    def as_dict(self) -> dict[str, object]:
        def ms(q: float, values: list[float] = self.periods_s) -> float | None:
            v = percentile(values, q)
            return None if v is None else round(v * 1e3, 3)

        def us(q: float, values: list[float] = self.compute_s) -> float | None:
            v = percentile(values, q)
            return None if v is None else round(v * 1e6, 1)

        return {
            "rate_hz": self.rate_hz,
            "ticks": self.ticks,
            "overruns": self.overruns,
            "stalls": self.stalls,
            "period_p50_ms": ms(50),
            "period_p99_ms": ms(99),
            "period_max_ms": ms(100),
            "handover_period_p50_ms": ms(50, self.handover_periods_s),
            "handover_period_p99_ms": ms(99, self.handover_periods_s),
            "compute_p50_us": us(50),
            "compute_p99_us": us(99),
            "compute_cpu_p50_us": us(50, self.cpu_s),
            "compute_cpu_p99_us": us(99, self.cpu_s),
            "latency_p50_ms": self.latency.percentile_ms(50),
            "latency_p99_ms": self.latency.percentile_ms(99),
        }
