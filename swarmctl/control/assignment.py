"""Which vehicle flies to which slot when the formation changes.

- ``fixed``: slot k stays with vehicle k, as in the paper. Simple and predictable, but vehicles may have to
  cross each other's paths (the paper's Fig. 11 collides this way; repulsion resolves it, Fig. 12).
- ``optimal``: the assignment with the minimum total squared travel distance, solved exactly with
  ``scipy.optimize.linear_sum_assignment``. Minimising squared distances (rather than distances) also avoids
  crossing straight-line paths: two crossing paths can always be swapped for a smaller sum of squares.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from swarmctl.errors import ConfigError

__all__ = ["ASSIGNMENTS", "assign_slots", "total_squared_travel"]

ASSIGNMENTS = ("fixed", "optimal")


def _points(array: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(array, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ConfigError(f"{name} must have shape (N, 3), got {a.shape}")
    if not np.isfinite(a).all():
        raise ConfigError(f"{name} must be finite")
    return a


def assign_slots(positions: np.ndarray, slots: np.ndarray, method: str) -> np.ndarray:
    """(N,) int array: the slot index for each vehicle, every slot used at most once.

    ``positions`` (N, 3) are the vehicles' current positions, ``slots`` (M, 3) the new slot positions, M >= N.
    """
    p = _points(positions, "positions")
    q = _points(slots, "slots")
    if method not in ASSIGNMENTS:
        raise ConfigError(f"assignment must be one of {', '.join(ASSIGNMENTS)}, got {method!r}")
    if len(q) < len(p):
        raise ConfigError(f"{len(p)} vehicles need at least as many slots, got {len(q)}")
    if method == "fixed":
        return np.arange(len(p), dtype=np.intp)
    rows, cols = linear_sum_assignment(cdist(p, q, "sqeuclidean"))
    out = np.empty(len(p), dtype=np.intp)
    out[rows] = cols
    return out


def total_squared_travel(positions: np.ndarray, slots: np.ndarray, assignment: np.ndarray) -> float:
    """Sum over vehicles of the squared distance to the assigned slot."""
    p = _points(positions, "positions")
    q = _points(slots, "slots")
    return float(((q[np.asarray(assignment)] - p) ** 2).sum())
