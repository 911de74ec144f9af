"""Han's nonlinear functions and the tracking differentiator of the ADRC (the paper's eq. 13 and 15).

- :func:`fhan`, the discrete time-optimal synthesis function the TD steps with;
- :func:`fal`, the power-law error of the nonlinear state error feedback (eq. 13);
- :class:`TrackingDifferentiator`: ``v1`` follows the reference without overshoot, ``v2 ~ dv1/dt``.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np

from swarmctl.control.compiled import ufunc

__all__ = ["TrackingDifferentiator", "fal", "fhan"]


def _fhan_scalar(x1: float, x2: float, r: float, h0: float) -> float:
    """Han's discrete time-optimal synthesis function (eq. 15), the standard formula for one element (sign(0) is
    0 in it)."""
    d = r * h0 * h0
    a0 = h0 * x2
    y = x1 + a0
    a1 = math.sqrt(d * (d + 8.0 * abs(y)))
    a2 = a0 + np.sign(y) * (a1 - d) / 2.0
    sy = (np.sign(y + d) - np.sign(y - d)) / 2.0
    a = (a0 + y - a2) * sy + a2
    sa = (np.sign(a + d) - np.sign(a - d)) / 2.0
    return float(-r * (a / d - np.sign(a)) * sa - r * np.sign(a))


def _fal_scalar(e: float, alpha: float, delta: float) -> float:
    """Eq. 13 for one element: linear inside ``|e| <= delta``, the power law outside."""
    if abs(e) <= delta:
        return float(e / delta ** (1.0 - alpha))
    return math.copysign(float(abs(e) ** alpha), e)


# Compiled into numpy ufuncs (elementwise, broadcasting): the TD runs fhan on (N, 3) arrays every tick, where
# some forty small numpy operations per call cost more than the arithmetic.
_fhan = ufunc("f8(f8, f8, f8, f8)")(_fhan_scalar)
_fal = ufunc("f8(f8, f8, f8)")(_fal_scalar)
fal_scalar: Callable[[float, float, float], float] = numba.njit("f8(f8, f8, f8)", cache=True)(_fal_scalar)
"""Eq. 13 for one element, compiled, for kernels that apply it inside their own loops."""


def fhan(
    x1: np.ndarray | float, x2: np.ndarray | float, r: np.ndarray | float, h0: np.ndarray | float
) -> np.ndarray:
    """Han's discrete time-optimal synthesis function, elementwise (broadcasting) on arrays.

    ``x1`` is the position error of the tracked signal, ``x2`` its rate, ``r`` the acceleration bound
    (the "fast factor") and ``h0`` the filter step. Far from the origin it is bang-bang (``-r*sign``);
    near it, linear.
    """
    return np.asarray(_fhan(x1, x2, r, h0), dtype=float)


def fal(e: np.ndarray | float, alpha: np.ndarray | float, delta: np.ndarray | float) -> np.ndarray:
    """Eq. 13 with its conditions: ``e / delta**(1-alpha)`` if ``|e| <= delta``, else ``|e|**alpha*sign(e)``.

    Continuous at ``|e| = delta``; elementwise (broadcasting) on arrays.
    """
    return np.asarray(_fal(e, alpha, delta), dtype=float)


class TrackingDifferentiator:
    """The TD (eq. 15) for (N, 3) references at step ``dt``: ``fh = fhan(v1 - v, v2, r, h0); v1 += dt*v2;
    v2 += dt*fh``, per axis with the acceleration bound ``r`` and the filter step ``h0`` ((3,) arrays)."""

    def __init__(self, r: np.ndarray, h0: np.ndarray, dt: float) -> None:
        self.r = r
        self.h0 = h0
        self.dt = dt
        self.v1 = np.zeros((0, 3))
        """The smoothed reference."""
        self.v2 = np.zeros((0, 3))
        """Its rate."""

    def reset(self, position: np.ndarray) -> None:
        """Start at rest at ``position``: the first references are approached from there."""
        self.v1 = position.copy()
        self.v2 = np.zeros_like(position)

    def track(self, reference: np.ndarray, rate: np.ndarray | None = None) -> np.ndarray:
        """One step towards ``reference``; the acceleration ``fh`` it took.

        ``rate``: the reference's own velocity, where it is known (a moving virtual leader). The TD then closes
        on the moving reference rather than on the point it is at, ``fhan(v1 - v, v2 - rate)``: it follows it
        without the lag of ``v**2/(2r) + h0*v`` a point-chasing TD has, and still arranges any step. None: the
        paper's TD."""
        fh = fhan(self.v1 - reference, self.v2 if rate is None else self.v2 - rate, self.r, self.h0)
        self.v1 = self.v1 + self.dt * self.v2
        self.v2 = self.v2 + self.dt * fh
        return fh

    def follow(self, reference: np.ndarray, rate: np.ndarray) -> np.ndarray:
        """Take a planned transition as the arranged one (v1 = ``reference``, v2 = ``rate``); its acceleration
        (a step where it starts: bounded by ``r``)."""
        fh = (rate - self.v2) / self.dt
        fh = np.clip(fh, -self.r, self.r)
        self.v1 = reference.copy()
        self.v2 = rate.copy()
        return fh
