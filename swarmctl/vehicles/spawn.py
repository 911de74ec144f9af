"""Where a swarm's vehicles stand on the ground before take-off: the spawn layouts shared by the backends and
the missions."""

from __future__ import annotations

import math

import numpy as np

from swarmctl.errors import ConfigError

__all__ = ["spawn_positions"]


def spawn_positions(n: int, layout: str = "grid", spacing_m: float = 3.0) -> np.ndarray:
    """Ground positions (N, 3) in NED for N vehicles, centred on the origin: grid, row (east) or column."""
    if layout == "row":
        cells = [(0, k) for k in range(n)]
    elif layout == "column":
        cells = [(k, 0) for k in range(n)]
    elif layout == "grid":
        cols = math.ceil(math.sqrt(n))
        cells = [(k // cols, k % cols) for k in range(n)]
    else:
        raise ConfigError(f"spawn layout {layout!r} is not allowed; use grid, row or column")
    grid = np.array(cells, dtype=float) * spacing_m
    grid -= grid.mean(axis=0)
    # NED: rows of the grid go south (behind the leader), columns east.
    return np.column_stack([-grid[:, 0], grid[:, 1], np.zeros(n)])

