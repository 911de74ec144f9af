"""Keeping a new formation clear of vehicles that are not in it (lost ones hovering where they were last seen).

A vehicle out of the formation is still an obstacle in everyone's repulsion. A slot within the safe distance of
it can never be reached: repulsion holds its vehicle off, the formation never settles. :func:`clearing_shift`
finds the smallest horizontal translation of the whole formation that puts every slot at least ``distance``
from every obstacle. Translating (rather than moving single slots) keeps the shape, its spacing and therefore
the separation of the slots from one another. Pure numpy, no I/O.
"""

from __future__ import annotations

import numpy as np

__all__ = ["clearance", "clearing_shift"]


def clearance(slots: np.ndarray, obstacles: np.ndarray) -> float:
    """The smallest distance from any slot (M, 3) to any obstacle (K, 3); inf without obstacles."""
    s = np.asarray(slots, dtype=float)
    o = np.asarray(obstacles, dtype=float)
    if len(s) == 0 or len(o) == 0:
        return float("inf")
    return float(np.min(np.linalg.norm(s[:, None, :] - o[None, :, :], axis=2)))


def clearing_shift(
    slots: np.ndarray,
    obstacles: np.ndarray,
    distance: float,
    *,
    step_m: float = 0.25,
    directions: int = 32,
    max_shift_m: float | None = None,
) -> np.ndarray:
    """The smallest horizontal shift (3,) (NED, z = 0) after which every slot is ``distance`` or more from every
    obstacle; zero when they already are. Candidates lie on rings ``step_m`` apart with ``directions`` each;
    on the first ring that has any, the one with the most clearance is taken. If no ring up to ``max_shift_m``
    (default: the formation's extent plus twice ``distance``) clears them, the shift with the most clearance."""
    s = np.asarray(slots, dtype=float)
    o = np.asarray(obstacles, dtype=float)
    o = o[np.all(np.isfinite(o), axis=1)] if len(o) else o
    zero = np.zeros(3)
    if len(s) == 0 or len(o) == 0 or clearance(s, o) >= distance:
        return zero
    if max_shift_m is None:
        extent = float(np.max(np.ptp(s[:, :2], axis=0))) if len(s) > 1 else 0.0
        max_shift_m = extent + 2.0 * distance
    angles = np.linspace(0.0, 2.0 * np.pi, directions, endpoint=False)
    unit = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(directions)])
    best, best_clear = zero, clearance(s, o)
    radius = step_m
    while radius <= max_shift_m + 1e-9:
        shifts = unit * radius  # (D, 3)
        moved = s[None, :, :] + shifts[:, None, :]  # (D, M, 3)
        gaps = np.linalg.norm(moved[:, :, None, :] - o[None, None, :, :], axis=3).min(axis=(1, 2))  # (D,)
        k = int(np.argmax(gaps))
        if gaps[k] > best_clear:
            best, best_clear = shifts[k], float(gaps[k])
        if gaps[k] >= distance:
            shift: np.ndarray = shifts[k].copy()
            return shift
        radius += step_m
    return best.copy()
