"""The arguments every controller of the package checks: the step, the vehicle count, (N, 3) state arrays;
and the per-axis output limit of eq. 16."""

from __future__ import annotations

import numpy as np

from swarmctl.errors import ConfigError

__all__ = ["check_count", "check_dt", "check_states", "limit"]


def check_dt(dt: float) -> float:
    """``dt`` as a float; ConfigError unless it is finite and > 0."""
    if (
        isinstance(dt, bool)
        or not isinstance(dt, (int, float, np.floating, np.integer))
        or not (np.isfinite(dt) and dt > 0)
    ):
        raise ConfigError(f"dt must be a finite number of seconds > 0, got {dt!r}")
    return float(dt)


def check_count(n: int) -> int:
    """``n`` (number of vehicles) as an int; ConfigError unless it is an integer >= 1."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"n (number of vehicles) must be an integer >= 1, got {n!r}")
    return int(n)


def check_states(array: np.ndarray, n: int, name: str) -> np.ndarray:
    """``array`` as a finite float (n, 3) array; ConfigError naming the argument otherwise."""
    out = np.asarray(array, dtype=float)
    if out.shape != (n, 3):
        raise ConfigError(f"{name} must have shape ({n}, 3), got {out.shape}")
    if not np.isfinite(out).all():
        bad = np.flatnonzero(~np.isfinite(out).all(axis=1)).tolist()
        raise ConfigError(f"{name} must be finite; non-finite rows (vehicles): {bad[:10]}")
    return out


def limit(command: np.ndarray, u_max: np.ndarray) -> np.ndarray:
    """Eq. 16, per axis: ``u`` if ``|u| < u_max`` else ``u_max*sign(u)``."""
    return np.minimum(np.maximum(command, -u_max), u_max)
