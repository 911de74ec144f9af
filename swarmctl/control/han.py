"""Han's nonlinear functions and the tracking differentiator of the ADRC (the paper's eq. 13 and 15).

- :func:`fhan`, the discrete time-optimal synthesis function the TD steps with;
- :func:`fal`, the power-law error of the nonlinear state error feedback (eq. 13);
- :class:`TrackingDifferentiator`: ``v1`` follows the reference without overshoot, ``v2 ~ dv1/dt``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["TrackingDifferentiator", "fal", "fhan"]


def fhan(
    x1: np.ndarray | float, x2: np.ndarray | float, r: np.ndarray | float, h0: np.ndarray | float
) -> np.ndarray:
    """Han's discrete time-optimal synthesis function, elementwise (broadcasting) on arrays.

    ``x1`` is the position error of the tracked signal, ``x2`` its rate, ``r`` the acceleration bound
    (the "fast factor") and ``h0`` the filter step. Far from the origin it is bang-bang (``-r*sign``);
    near it, linear.
    """
    x1 = np.asarray(x1, dtype=float)
    x2 = np.asarray(x2, dtype=float)
    r = np.asarray(r, dtype=float)
    h0 = np.asarray(h0, dtype=float)
    shape = np.broadcast_shapes(x1.shape, x2.shape, r.shape, h0.shape)
    # The standard formula, written with in-place updates: this runs on (N, 3) arrays every tick.
    d = r * h0 * h0
    a0 = np.array(h0 * x2, ndmin=1)
    y = x1 + a0
    a2 = np.abs(y)  # becomes a1 = sqrt(d*(d + 8|y|)), then a2 = a0 + sign(y)*(a1 - d)/2
    a2 *= 8.0
    a2 += d
    a2 *= d
    np.sqrt(a2, out=a2)
    a2 -= d
    a2 *= 0.5
    a2 *= np.sign(y)
    a2 += a0
    sy = np.sign(y + d)
    sy -= np.sign(y - d)
    sy *= 0.5
    a = a0 + y  # a = (a0 + y - a2)*sy + a2
    a -= a2
    a *= sy
    a += a2
    sa = np.sign(a + d)
    sa -= np.sign(a - d)
    sa *= 0.5
    sign_a = np.sign(a)
    out: np.ndarray = a / d  # -r*(a/d - sign(a))*sa - r*sign(a)
    out -= sign_a
    out *= sa
    out += sign_a
    out *= -r
    return out.reshape(shape)


def fal(e: np.ndarray | float, alpha: np.ndarray | float, delta: np.ndarray | float) -> np.ndarray:
    """Eq. 13 with its conditions: ``e / delta**(1-alpha)`` if ``|e| <= delta``, else ``|e|**alpha*sign(e)``.

    Continuous at ``|e| = delta``; elementwise (broadcasting) on arrays.
    """
    e = np.asarray(e, dtype=float)
    alpha_b, delta_b, abs_e = np.broadcast_arrays(
        np.asarray(alpha, dtype=float), np.asarray(delta, dtype=float), np.abs(e)
    )
    outside = abs_e > delta_b
    # Inside the linear zone (usual in formation) the power is not needed: only compute it outside.
    out = np.array(e / np.power(delta_b, 1.0 - alpha_b), dtype=float, ndmin=0)
    np.power(abs_e, alpha_b, out=out, where=outside)
    np.copysign(out, e, out=out, where=outside)
    return out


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
