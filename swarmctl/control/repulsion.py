"""Virtual repulsion between vehicles (eq. 17-18), vectorised, antisymmetric, zero at and beyond L_safe.

For every pair closer than the safe distance ``L = safe_distance_m``, with ``l_ij = x_j - x_i`` pointing from
vehicle i to vehicle j (the sign that makes eq. 17 repel):

    f_ij = (|l_ij| - L) * l_ij / |l_ij|        if |l_ij| < L, else 0          (eq. 17)
    v_repulsion_i = G * sum_j f_ij                                              (eq. 18)

``|l_ij| - L < 0``, so ``f_ij`` points from j to i: away from j, with a speed growing linearly from 0 at ``L``
to ``G*L`` at contact; ``f_ji = -f_ij``. Where the paper is silent:

- ``horizontal_only`` (default, as in the paper's section 3.2 where all vehicles fly at one altitude): the
  distance is the full 3-D distance (vehicles stacked far apart vertically do not interact), but the push is
  horizontal, along the horizontal part of ``l_ij``: a velocity setpoint never climbs or sinks to avoid.
- Coincident pair (horizontal distance below 1 mm): the direction is undefined, so the pair gets a
  deterministic direction from its indices, still antisymmetric (i is pushed one way, j the other).
- ``max_speed_mps``: an optional cap on the norm of each vehicle's summed repulsive speed.
- Inactive vehicles (``active`` False) are still obstacles for the others but get no repulsion themselves.

Pairs are found by all-pairs distances (a compiled loop) for small N and with
``scipy.spatial.cKDTree.query_pairs`` for large N; both lists are sorted and summed in the same order, so the two
give identical results. The threshold :data:`KDTREE_MIN_VEHICLES` = 300 was measured with
:func:`repulsion_pairs` on grid formations of 3 m spacing (``python -m swarmctl.study.safety_bench`` times both
inside the whole repulsion): all-pairs takes 2 us at N = 10, 9 us at N = 100 (the tree 12 and 25 us) and 29
against 41 us at N = 200; the tree wins from about 300 on (76 against 108 us at N = 400, 0.22 against 0.63 ms at
N = 1000).

Defaults (:class:`RepulsionParams`): ``safe_distance_m = 2.2`` and ``gain = 3.0 1/s`` (3.6 m/s at the
collision distance, more than the 3 m/s command limit, so near contact repulsion dominates). They suit
formation spacings of 2.5-3 m: the safe distance must stay below the spacing, or neighbours at their slots
push each other off them.
The paper's wedge -> column transformation (Fig. 12) then keeps every pair at least ~1.5 m apart. The
collision distance used by the experiments and tests is :data:`COLLISION_DISTANCE_M` = 1.0 m (two
quadrotors of ~0.5 m span whose centres are closer than 1 m touch, allowing for position error).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numba
import numpy as np
from scipy.spatial import cKDTree

from swarmctl.control.controller import all_finite
from swarmctl.errors import ConfigError
from swarmctl.settings import check_limits, flag, limited, positive

__all__ = [
    "COLLISION_DISTANCE_M",
    "KDTREE_MIN_VEHICLES",
    "RepulsionParams",
    "pairs_closer_than",
    "remove_approach",
    "repulsion_pairs",
    "repulsion_velocity",
    "separations",
]

COLLISION_DISTANCE_M = 1.0
"""Centre distance below which two vehicles count as collided (experiments, tests, safety default)."""

KDTREE_MIN_VEHICLES = 300
"""From this many vehicles on, pairs are found with a KD-tree instead of all-pairs distances."""

_COINCIDENT_M = 1e-3
_GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))
_METHODS = ("auto", "all_pairs", "kdtree")


@dataclass(frozen=True)
class RepulsionParams:
    """Parameters of eq. 17-18: gain G (1/s), safe distance L_safe (m), optional speed cap (m/s)."""

    enabled: bool = flag(True)
    gain: float = positive(3.0)
    safe_distance_m: float = positive(2.2)
    max_speed_mps: float | None = limited(
        None, 0.0, low_open=True, optional=True, rule="None or a finite speed > 0"
    )
    horizontal_only: bool = flag(True)
    approach_filter: bool = False
    """Beyond the paper: inside the safe distance, also remove the part of each final command that closes on
    the neighbour (see :func:`remove_approach`). Off by default, so the paper's experiments are its method."""

    def __post_init__(self) -> None:
        check_limits(self, "RepulsionParams.")


def _positions(positions: np.ndarray) -> np.ndarray:
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ConfigError(f"positions must have shape (N, 3), got {p.shape}")
    if not all_finite(p):
        raise ConfigError("positions must be finite")
    return p


def _pairs_closer_python(p: np.ndarray, distance: float) -> np.ndarray:
    """(P, 2) index pairs ``i < j`` of ``p`` (N, 3) whose 3-D distance is strictly below ``distance``, in
    lexicographic order, from all N (N - 1) / 2 pairs."""
    n = p.shape[0]
    limit = distance * distance
    out = np.empty((n * (n - 1) // 2, 2), dtype=np.intp)
    count = 0
    for i in range(n):
        for j in range(i + 1, n):
            dx = p[j, 0] - p[i, 0]
            dy = p[j, 1] - p[i, 1]
            dz = p[j, 2] - p[i, 2]
            if dx * dx + dy * dy + dz * dz < limit:
                out[count, 0] = i
                out[count, 1] = j
                count += 1
    return out[:count]


# Compiled when imported (from the on-disk cache after the first time): as numpy array operations the pairs of
# ten vehicles cost some 20 us of call overhead, three times a tick (repulsion, its filter, the safety layer).
_pairs_closer: Callable[[np.ndarray, float], np.ndarray] = numba.njit("intp[:, :](f8[:, :], f8)", cache=True)(
    _pairs_closer_python
)


def _sorted_pairs(pairs: np.ndarray) -> np.ndarray:
    if len(pairs) == 0:
        return np.empty((0, 2), dtype=np.intp)
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return pairs[order].astype(np.intp, copy=False)


def repulsion_pairs(positions: np.ndarray, distance: float, method: str = "auto") -> np.ndarray:
    """(P, 2) index pairs ``i < j`` whose 3-D distance is strictly below ``distance``, sorted."""
    p = _positions(positions)
    if method not in _METHODS:
        raise ConfigError(f"method must be one of {', '.join(_METHODS)}, got {method!r}")
    n = p.shape[0]
    if n < 2:
        return np.empty((0, 2), dtype=np.intp)
    use_tree = method == "kdtree" or (method == "auto" and n >= KDTREE_MIN_VEHICLES)
    if use_tree:
        # query_pairs keeps d <= r; the strict inequality of eq. 17 is applied below.
        # An unbalanced tree without compacted nodes builds ~3x faster and queries as fast for formations.
        tree = cKDTree(p, balanced_tree=False, compact_nodes=False)
        candidates = tree.query_pairs(distance, output_type="ndarray")
        if len(candidates):
            d = np.linalg.norm(p[candidates[:, 1]] - p[candidates[:, 0]], axis=1)
            candidates = candidates[d < distance]
        return _sorted_pairs(candidates)
    return _pairs_closer(p, float(distance))


def repulsion_velocity(
    positions: np.ndarray,
    params: RepulsionParams,
    active: np.ndarray | None = None,
    method: str = "auto",
) -> np.ndarray:
    """(N, 3) repulsive velocity of every vehicle (eq. 17-18). ``method``: "auto", "all_pairs" or "kdtree"."""
    p = _positions(positions)
    n = p.shape[0]
    out = np.zeros((n, 3))
    if active is not None:
        active = np.asarray(active, dtype=bool)
        if active.shape != (n,):
            raise ConfigError(f"active must have shape ({n},), got {active.shape}")
    if not params.enabled or n < 2:
        return out
    safe = float(params.safe_distance_m)
    pairs = repulsion_pairs(p, safe, method)
    if len(pairs) == 0:
        return out
    i, j = pairs[:, 0], pairs[:, 1]
    l_ij = p[j] - p[i]
    distance = np.linalg.norm(l_ij, axis=1)
    direction = l_ij.copy()
    if params.horizontal_only:
        direction[:, 2] = 0.0
    norm = np.linalg.norm(direction, axis=1)
    coincident = norm < _COINCIDENT_M
    if coincident.any():
        # A pair-specific fixed direction: deterministic, and opposite for i and j like any other pair.
        angle = _GOLDEN_ANGLE * (i[coincident] * 7919 + j[coincident])
        direction[coincident] = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=1)
        norm[coincident] = 1.0
    # f_ij = (|l_ij| - L) * unit(l_ij): negative along l_ij, i.e. away from j.
    f_ij = ((distance - safe) / norm)[:, None] * direction
    for axis in range(3):
        out[:, axis] = np.bincount(i, weights=f_ij[:, axis], minlength=n) - np.bincount(
            j, weights=f_ij[:, axis], minlength=n
        )
    out *= params.gain
    if params.max_speed_mps is not None:
        speed = np.linalg.norm(out, axis=1)
        out *= np.minimum(1.0, params.max_speed_mps / np.maximum(speed, 1e-12))[:, None]
    if active is not None:
        out[~active] = 0.0
    return out


def remove_approach(positions: np.ndarray, command: np.ndarray, safe_distance_m: float) -> np.ndarray:
    """For every pair closer than ``safe_distance_m``, drop the horizontal part of each vehicle's command that
    points towards the other (a safety filter on top of eq. 19).

    Repulsion is a spring: vehicles that close fast (two at 3 m/s, with a 0.3 s velocity lag and a 3 m/s^2
    acceleration limit) need more room to stop than the linear push of eq. 17 gives them near L_safe, and a
    formation controller whose slot lies beyond the neighbour keeps pushing. This filter keeps every command
    from closing on a neighbour inside the safe distance; motion along and away from it is kept.
    """
    p = _positions(positions)
    out = np.array(command, dtype=float, copy=True)
    pairs = repulsion_pairs(p, safe_distance_m)
    for i, j in pairs:
        u = p[j] - p[i]
        u[2] = 0.0
        norm = float(np.hypot(u[0], u[1]))
        if norm < _COINCIDENT_M:
            continue
        u /= norm
        closing_i = float(out[i] @ u)
        if closing_i > 0:
            out[i] -= closing_i * u
        closing_j = -float(out[j] @ u)
        if closing_j > 0:
            out[j] += closing_j * u
    return out


def separations(positions: np.ndarray) -> tuple[float, tuple[int, int]]:
    """The minimum pairwise 3-D distance and the pair ``(i, j)``, ``i < j``; ``(inf, (-1, -1))`` for N < 2."""
    p = _positions(positions)
    n = p.shape[0]
    if n < 2:
        return math.inf, (-1, -1)
    if n < KDTREE_MIN_VEHICLES:
        i, j = np.triu_indices(n, k=1)
        d = np.linalg.norm(p[j] - p[i], axis=1)
        k = int(np.argmin(d))
        return float(d[k]), (int(i[k]), int(j[k]))
    # Points in, arrays out (the declared return also covers one point's scalars).
    d, idx = cast("tuple[np.ndarray, np.ndarray]", cKDTree(p).query(p, k=2))
    k = int(np.argmin(d[:, 1]))
    # With coincident points the query may list the other point first and k itself second.
    other = int(idx[k, 1]) if int(idx[k, 1]) != k else int(idx[k, 0])
    a, b = sorted((k, other))
    return float(d[k, 1]), (a, b)


def pairs_closer_than(positions: np.ndarray, distance: float) -> list[tuple[int, int]]:
    """Sorted pairs ``(i, j)``, ``i < j``, whose 3-D distance is strictly below ``distance``."""
    if not (math.isfinite(distance) and distance > 0):
        raise ConfigError(f"distance must be a finite number > 0, got {distance!r}")
    return [(int(a), int(b)) for a, b in repulsion_pairs(positions, distance)]
