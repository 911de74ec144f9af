"""Formation shapes as slot offsets around the virtual leader (eq. 2), for any number of vehicles N >= 1 (one
vehicle of any shape flies on the leader itself).

Formation frame: x forward (north at heading 0), y right (east at heading 0), z down; offsets are centred on
the virtual leader (their mean is zero) and flat (z = 0). ``desired_positions`` turns the offsets by the
formation heading about the down axis and adds the leader position (eq. 2, generalised to any heading).

Shapes (``s`` = spacing; the nearest pair of slots is exactly ``s`` apart in every shape):

- ``row``: side by side along y, ``s`` apart.
- ``column``: one behind another along x, ``s`` apart.
- ``triangle``: one slot in front, the other N-1 in a row behind it (``s`` apart). The front slot is ``s``
  ahead of the row's middle slot when N-1 is odd; when N-1 is even it sits ``s*sqrt(3)/2`` ahead of the gap
  between the two middle slots, making an equilateral triangle with them.
- ``wedge``: a V opening backwards with its tip at the front; each arm makes 30 degrees with the backward axis
  (60-degree opening), so the slots form equilateral triangles of side ``s``. Rank k (k = 1, 2, ...) has one
  slot on each arm at distance ``k*s`` from the tip. For odd N a slot sits at the tip; for even N the tip is
  empty and the front pair straddles it (still ``s`` apart), so both arms are equally long.
- ``circle``: N slots on a circle whose neighbouring slots are ``s`` apart (radius ``s/(2 sin(pi/N))``), the
  first one straight ahead.
- ``grid``: ``ceil(sqrt(N))`` slots per rank, ranks ``s`` apart front to back, the last rank centred.

Slot numbering (the same rule for every shape): slots are numbered from left to right across the formation
(ascending y in the formation frame); slots at the same lateral position are numbered front first. So the
row is numbered left to right, the column front to back, and for N = 4::

    row        0  1  2  3          column   0        triangle    1            wedge    1     2
                                            1                 0  2  3              0           3
                                            2
                                            3

(triangle: 1 in front of the row 0 2 3; wedge: 1 and 2 the front pair, 0 and 3 the rear pair, front up.) With
fixed assignment (slot k stays with vehicle k, as in the paper), triangle -> wedge keeps the lateral order and
nobody crosses (Fig. 10), while wedge -> column sends the rear-left vehicle 0 to the front of the column
through the path of the front-left vehicle 1: they collide without repulsion (Fig. 11) and pass each other
with it (Fig. 12).
"""

from __future__ import annotations

import math

import numpy as np

from swarmctl.errors import ConfigError

__all__ = [
    "SHAPES",
    "WEDGE_HALF_ANGLE_DEG",
    "custom_offsets",
    "desired_positions",
    "formation_offsets",
    "polar_offsets",
    "rotation_about_down",
]

SHAPES = ("row", "column", "triangle", "wedge", "circle", "grid")

WEDGE_HALF_ANGLE_DEG = 30.0
"""Angle between each arm of the wedge and the backward axis."""

_LATERAL_DECIMALS = 9  # round y to a nanometre before sorting, so float noise does not reorder equal columns


def _number_left_to_right(points: np.ndarray) -> np.ndarray:
    """Centre ``points`` (M, 2) on their mean and order them by the slot-numbering rule; returns (M, 3)."""
    order = np.lexsort((-points[:, 0], np.round(points[:, 1], _LATERAL_DECIMALS)))
    ordered = points[order] - points.mean(axis=0)
    return np.column_stack([ordered, np.zeros(len(ordered))])


def _row(n: int, s: float) -> np.ndarray:
    return np.column_stack([np.zeros(n), (np.arange(n) - (n - 1) / 2.0) * s])


def _column(n: int, s: float) -> np.ndarray:
    return np.column_stack([((n - 1) / 2.0 - np.arange(n)) * s, np.zeros(n)])


def _triangle(n: int, s: float) -> np.ndarray:
    behind = n - 1
    depth = s if behind % 2 == 1 else s * math.sqrt(3.0) / 2.0
    front = np.array([[depth, 0.0]])
    return np.vstack([front, _row(behind, s)])


def _wedge(n: int, s: float) -> np.ndarray:
    angle = math.radians(WEDGE_HALF_ANGLE_DEG)
    ranks = np.arange(1, n // 2 + 1, dtype=float) * s
    back = -ranks * math.cos(angle)
    side = ranks * math.sin(angle)
    arms = np.vstack([np.column_stack([back, -side]), np.column_stack([back, side])])
    if n % 2 == 1:
        arms = np.vstack([np.zeros((1, 2)), arms])
    return arms


def _circle(n: int, s: float) -> np.ndarray:
    radius = s / (2.0 * math.sin(math.pi / n))
    angle = 2.0 * math.pi * np.arange(n) / n
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle)])


def _grid(n: int, s: float) -> np.ndarray:
    per_rank = math.ceil(math.sqrt(n))
    points = []
    for start in range(0, n, per_rank):
        count = min(per_rank, n - start)
        rank = start // per_rank
        ys = (np.arange(count) - (count - 1) / 2.0) * s
        points.append(np.column_stack([np.full(count, -rank * s), ys]))
    return np.vstack(points)


_BUILDERS = {
    "row": _row,
    "column": _column,
    "triangle": _triangle,
    "wedge": _wedge,
    "circle": _circle,
    "grid": _grid,
}


def formation_offsets(shape: str, n: int, spacing: float) -> np.ndarray:
    """(n, 3) slot offsets of ``shape`` in the formation frame, centred on the virtual leader, numbered by the
    module's rule. One vehicle sits on the leader, whatever the shape. ConfigError for an unknown shape, n < 1
    or a spacing that is not a finite number > 0."""
    if shape not in _BUILDERS:
        raise ConfigError(f"formation shape must be one of {', '.join(SHAPES)}, got {shape!r}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"a formation needs an integer number of vehicles >= 1, got {n!r}")
    if (
        isinstance(spacing, bool)
        or not isinstance(spacing, (int, float, np.floating, np.integer))
        or not (math.isfinite(spacing) and spacing > 0)
    ):
        raise ConfigError(f"formation spacing must be a finite distance > 0 m, got {spacing!r}")
    if n == 1:
        return np.zeros((1, 3))
    return _number_left_to_right(_BUILDERS[shape](int(n), float(spacing)))


def polar_offsets(distances: np.ndarray | list[float], angles_deg: np.ndarray | list[float]) -> np.ndarray:
    """Eq. 2: (N, 3) offsets ``(l_d cos phi_d, l_d sin phi_d, 0)`` from distances l_d (m) and angles phi_d
    (degrees, from forward towards the right). Kept as given: neither centred nor renumbered."""
    d = np.asarray(distances, dtype=float)
    a = np.asarray(angles_deg, dtype=float)
    if d.ndim != 1 or a.shape != d.shape or len(d) == 0:
        raise ConfigError(
            "distances and angles_deg must be two non-empty lists of the same length, "
            f"got shapes {d.shape} and {a.shape}"
        )
    if not (np.isfinite(d).all() and np.isfinite(a).all()) or (d < 0).any():
        raise ConfigError("distances must be finite and >= 0 m, angles_deg finite")
    phi = np.radians(a)
    return np.column_stack([d * np.cos(phi), d * np.sin(phi), np.zeros_like(d)])


def custom_offsets(offsets: np.ndarray | list[list[float]], min_spacing_m: float = 0.0) -> np.ndarray:
    """Validate custom slot offsets: (N, 3) finite (or (N, 2), then z = 0), pairwise farther apart than
    ``min_spacing_m`` (distinct slots when 0). Kept as given: neither centred nor renumbered."""
    o = np.asarray(offsets, dtype=float)
    if o.ndim != 2 or o.shape[1] not in (2, 3) or o.shape[0] < 1:
        raise ConfigError(f"custom offsets must be a list of [x, y] or [x, y, z] slots, got shape {o.shape}")
    if o.shape[1] == 2:
        o = np.column_stack([o, np.zeros(len(o))])
    if not np.isfinite(o).all():
        raise ConfigError("custom offsets must be finite")
    if len(o) >= 2:
        i, j = np.triu_indices(len(o), k=1)
        d = np.linalg.norm(o[j] - o[i], axis=1)
        k = int(np.argmin(d))
        if d[k] <= min_spacing_m:
            raise ConfigError(
                f"custom offsets: slots {int(i[k])} and {int(j[k])} are {d[k]:.3g} m apart, "
                f"must be more than {min_spacing_m:g} m"
            )
    return o


def rotation_about_down(heading_deg: float) -> np.ndarray:
    """(3, 3) rotation of the formation frame to NED for a heading (degrees, from north towards east)."""
    psi = math.radians(heading_deg)
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def desired_positions(
    leader: np.ndarray,
    offsets: np.ndarray,
    heading_deg: float = 0.0,
    altitude_m: float | np.ndarray | None = None,
) -> np.ndarray:
    """(N, 3) NED slot positions: leader + offsets turned by ``heading_deg`` about the down axis (eq. 2).

    ``altitude_m`` (positive up): one altitude for all slots (section 3.2) or one per slot; z = -altitude.
    ``None`` keeps z = leader z + offset z.
    """
    lead = np.asarray(leader, dtype=float)
    o = np.asarray(offsets, dtype=float)
    if lead.shape != (3,) or not np.isfinite(lead).all():
        raise ConfigError(f"leader must be a finite NED position of shape (3,), got {lead.shape}")
    if o.ndim != 2 or o.shape[1] != 3:
        raise ConfigError(f"offsets must have shape (N, 3), got {o.shape}")
    if not math.isfinite(heading_deg):
        raise ConfigError(f"heading_deg must be finite, got {heading_deg!r}")
    out: np.ndarray = lead + o @ rotation_about_down(heading_deg).T
    if altitude_m is not None:
        alt = np.asarray(altitude_m, dtype=float)
        if alt.ndim not in (0, 1) or (alt.ndim == 1 and alt.shape != (len(o),)) or not np.isfinite(alt).all():
            raise ConfigError(
                f"altitude_m must be one finite altitude or one per slot ({len(o)}), got shape {alt.shape}"
            )
        out[:, 2] = -alt
    return out
