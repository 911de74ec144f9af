"""The reactive safety layer: the smallest change to the velocity commands that keeps every pair able to stop.

It runs after the formation law (ADRC or P/PID, repulsion, limit) and before the command is sent, in the manner
of the safety barrier certificates of Wang, Ames and Egerstedt (2017), written for velocity setpoints and PX4's
velocity loop instead of acceleration inputs.

For a pair at distance ``d`` (``n`` the unit vector from j to i), the vehicles close the gap at
``c = -n . (v_i - v_j)``, where ``v = free + gain * u + w`` is what a vehicle will fly ``response_s`` after its
setpoint ``u`` (:class:`SafetyLayer` predicts ``free`` and ``gain`` from PX4's velocity loop) plus ``w``, the drift
it flies on top (the controller's disturbance estimate: wind, gusts, PX4's estimate wandering, none of which
telemetry's velocity shows). Between a changed setpoint and PX4 acting
on it pass ``response_s`` (delay, attitude lag); after that each vehicle can brake at ``max_accel_mps2``, a pair
of two vehicles in the loop at twice that. So the pair can still stop outside ``stop_distance_m`` if

    c <= v_allow(g),   g = d - stop_distance_m,   v_allow(g) * tau + v_allow(g)^2 / (2 a) = g   (g >= 0)

and ``v_allow(g) = g / tau`` below it (a pair already inside must open). This is the barrier condition: a
half-space in the pair's two commands. Each violated one is met with the smallest change, split equally between
two vehicles in the loop; a vehicle out of the loop (lost, landed, held) is an obstacle that keeps its velocity,
and the vehicle in the loop takes the whole change. Vehicles with several neighbours satisfy all their
constraints by averaged projections (a few sweeps, each vectorised over every pair), interleaved with the
command limit, so the result stays within it.

Pairs are found within the distance at which two vehicles at the speeds flown now could need to brake, with
all-pairs distances for small N and a KD-tree from ``KDTREE_MIN_VEHICLES`` on (see ``repulsion``).

The margins were chosen on the PX4 model (:mod:`swarmctl.control.dynamics`) so that a head-on pair closing at
2 x 3 m/s stops outside the collision distance (tests/control/test_barrier.py). Pure numpy (and the compiled pair search of ``repulsion``), no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmctl.control.adrc import AdrcParams
from swarmctl.control.eso import Px4VelocityLoopModel
from swarmctl.control.repulsion import repulsion_pairs
from swarmctl.settings import check_limits, limited, positive

__all__ = ["BarrierParams", "SafetyLayer", "allowed_closing_speed", "safe_commands"]


@dataclass(frozen=True)
class BarrierParams:
    """The reactive safety layer's model of braking: distance kept, deceleration, response time."""

    enabled: bool = True
    stop_distance_m: float = positive(1.2)
    """Every pair is kept able to stop at least this far apart (the collision distance plus a margin)."""
    max_accel_mps2: float = positive(2.0)
    """Deceleration each vehicle is counted on for once PX4 acts (PX4's velocity P term gives more: margin)."""
    response_s: float = positive(0.45)
    """Time from a changed setpoint to PX4 braking on it: link and setpoint delay plus the attitude lag."""
    sweeps: int = limited(6, 1, 100, integer=True, rule="an integer 1..100")
    """Projection sweeps per tick (a vehicle with many neighbours needs more than one)."""

    def __post_init__(self) -> None:
        check_limits(self, "barrier ")

    def reach_m(self, closing_speed_mps: float) -> float:
        """The distance at which a pair closing at ``closing_speed_mps`` must start braking."""
        return float(self.reach_m_array(np.asarray(closing_speed_mps, dtype=float)))

    def reach_m_array(self, closing_speed_mps: np.ndarray) -> np.ndarray:
        """:meth:`reach_m` for an array of closing speeds (against an obstacle only one vehicle brakes)."""
        a = self.max_accel_mps2
        v = closing_speed_mps
        reach: np.ndarray = self.stop_distance_m + v * self.response_s + v * v / (2.0 * a) + 1e-9
        return reach


def allowed_closing_speed(gap: np.ndarray, accel: np.ndarray, response_s: float) -> np.ndarray:
    """The fastest closing speed from which a pair ``gap`` metres outside its stop distance still stops there:
    the root of ``v*tau + v^2/(2a) = gap``; ``gap/tau`` (negative: opening) inside it."""
    g = np.asarray(gap, dtype=float)
    a = np.asarray(accel, dtype=float)
    tau = response_s
    outside = a * (np.sqrt(tau * tau + 2.0 * np.maximum(g, 0.0) / a) - tau)
    return np.where(g >= 0.0, outside, g / tau)


class SafetyLayer:
    """The barrier filter for ``n`` vehicles at step ``dt``, with its estimate of each vehicle's PX4 loop.

    What a setpoint does depends on PX4's velocity integral: after flying at 3 m/s against drag, a zero
    setpoint still leaves the vehicle coasting at about 1 m/s for seconds. So the layer predicts the velocity
    each vehicle will have ``response_s`` after a setpoint (``v = free + gain * setpoint`` per axis, from the
    PX4 loop model of :class:`~swarmctl.control.eso.Px4VelocityLoopModel`, its integral estimated from the
    setpoints sent and the velocities measured) and constrains that; the setpoint it chooses may point
    backwards to brake against the integral."""

    def __init__(self, params: BarrierParams, loop: AdrcParams, dt: float, n: int) -> None:
        self.params = params
        self.n = n
        self._tick = Px4VelocityLoopModel(loop, dt)
        self._ahead = Px4VelocityLoopModel(loop, params.response_s)
        # The model is linear: a unit setpoint from rest gives the velocity per unit setpoint, the same every tick.
        self._gain = self._ahead.velocity(self._ahead.step(np.zeros((1, 3, 4)), np.ones((1, 3))))[0]
        self._state = np.zeros((n, 3, 4))
        self._applied = np.zeros((n, 3))
        self.changed_pairs = 0
        """How many pairs the last :meth:`filter` changed a command for."""

    def reset(self, velocities: np.ndarray | None = None) -> None:
        v = np.zeros((self.n, 3)) if velocities is None else np.where(np.isfinite(velocities), velocities, 0.0)
        self._state = self._tick.steady_state(v)
        self._applied = np.zeros((self.n, 3))

    def commit(self, applied: np.ndarray) -> None:
        """The setpoints really sent this tick (the integral estimate's input)."""
        self._applied = np.where(np.isfinite(applied), applied, 0.0)

    def _observe(self, velocities: np.ndarray | None) -> None:
        self._state = self._tick.step(self._state, self._applied)
        if velocities is not None:
            # PX4 integrates its own velocity estimate, which is what telemetry reports: keep the model on it.
            measured = np.isfinite(velocities)
            self._state[..., 0] = np.where(measured, velocities, self._state[..., 0])

    def filter(
        self,
        positions: np.ndarray,
        commands: np.ndarray,
        u_max: np.ndarray,
        *,
        velocities: np.ndarray | None = None,
        drift: np.ndarray | None = None,
        active: np.ndarray | None = None,
        obstacle_velocities: np.ndarray | None = None,
    ) -> np.ndarray:
        """The commands (N, 3) changed as little as the barrier condition needs (see the module docstring)."""
        self._observe(velocities)
        free = self._ahead.velocity(self._ahead.step(self._state, np.zeros((self.n, 3))))
        out, changed = safe_commands(
            positions, commands, self.params, u_max, free=free, gain=self._gain, drift=drift,
            active=active, obstacle_velocities=obstacle_velocities,
        )
        self.changed_pairs = changed
        return out


def safe_commands(
    positions: np.ndarray,
    commands: np.ndarray,
    params: BarrierParams,
    u_max: np.ndarray,
    *,
    free: np.ndarray | None = None,
    gain: np.ndarray | None = None,
    drift: np.ndarray | None = None,
    active: np.ndarray | None = None,
    obstacle_velocities: np.ndarray | None = None,
) -> tuple[np.ndarray, int]:
    """The commands (N, 3) changed as little as the barrier condition needs, and how many pairs it changed.

    ``positions`` (N, 3): where the vehicles are (or will be when the command acts); ``commands``: the law's
    velocity setpoints. The velocity a vehicle flies for setpoint ``u`` is ``free + gain * u`` (per axis;
    default ``free`` 0, ``gain`` 1: it flies its setpoint) plus ``drift`` (default zero). ``active``: vehicles
    in the loop (default all); ``obstacle_velocities``: the velocity of the others (default zero). Non-finite
    positions are ignored. ``u_max`` (3,) bounds the result per axis, like the law's limit.
    """
    p = np.asarray(positions, dtype=float)
    u = np.array(commands, dtype=float, copy=True)
    n = len(p)
    if not params.enabled or n < 2:
        return u, 0
    known = np.all(np.isfinite(p), axis=1)
    if known.sum() < 2:
        return u, 0
    flight = _Flight.of(n, free, gain, drift, active, obstacle_velocities)
    i, j, diff, d = _pairs_in_reach(p, known, flight, u, params)
    if len(i) == 0:
        return u, 0
    pairs = _PairLimits.of(i, j, diff, d, flight, params)
    return _project(u, pairs, flight, params, np.broadcast_to(np.asarray(u_max, dtype=float), (3,)))


def _finite_or_zero(values: np.ndarray | None, n: int) -> np.ndarray:
    return np.zeros((n, 3)) if values is None else np.where(np.isfinite(values), values, 0.0)


@dataclass(frozen=True)
class _Flight:
    """The velocity each vehicle flies: ``base + gain*u`` for setpoint ``u`` in the loop (``mask``), what it
    was last seen flying (``other``) out of it."""

    base: np.ndarray
    gain: np.ndarray
    other: np.ndarray
    mask: np.ndarray

    @classmethod
    def of(
        cls,
        n: int,
        free: np.ndarray | None,
        gain: np.ndarray | None,
        drift: np.ndarray | None,
        active: np.ndarray | None,
        obstacle_velocities: np.ndarray | None,
    ) -> _Flight:
        g = np.ones(3) if gain is None else np.asarray(gain, dtype=float)
        base = _finite_or_zero(free, n)
        if drift is not None:
            base = base + np.where(np.isfinite(drift), drift, 0.0)
        mask = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        return cls(base, g, _finite_or_zero(obstacle_velocities, n), mask)

    def velocity(self, u: np.ndarray, rows: np.ndarray | slice = slice(None)) -> np.ndarray:
        """(len(rows), 3) the velocities the vehicles ``rows`` (default all) fly for the setpoints ``u``."""
        return np.where(self.mask[rows, None], self.base[rows] + self.gain * u[rows], self.other[rows])


def _pairs_in_reach(
    p: np.ndarray, known: np.ndarray, flight: _Flight, u: np.ndarray, params: BarrierParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The pairs (i, j, p[i] - p[j], distance) of known positions, one in the loop, that may need to brake."""
    speed = np.linalg.norm(flight.velocity(u), axis=1)
    fastest = float(np.max(speed[known], initial=0.0))
    index = np.nonzero(known)[0]
    pairs = repulsion_pairs(p[index], params.reach_m(2.0 * fastest)).reshape(-1, 2)
    i, j = index[pairs[:, 0]], index[pairs[:, 1]]
    diff = p[i] - p[j]
    d = np.linalg.norm(diff, axis=1)
    # A pair matters if it could need to brake at the speeds flown now: closing at most |v_i| + |v_j|. (Pairs
    # the corrections of this tick bring into reach are found on the next tick, one period later.)
    keep = (flight.mask[i] | flight.mask[j]) & (d < params.reach_m_array(speed[i] + speed[j]))
    return i[keep], j[keep], diff[keep], d[keep]


@dataclass(frozen=True)
class _PairLimits:
    """Per pair: the unit ``normal`` from j to i, the ``allowed`` closing speed along it, the share of a
    correction each side takes and the smallest setpoint change (``scaled``) per unit of velocity along it."""

    i: np.ndarray
    j: np.ndarray
    normal: np.ndarray
    allowed: np.ndarray
    share_i: np.ndarray
    share_j: np.ndarray
    scaled: np.ndarray

    @classmethod
    def of(
        cls,
        i: np.ndarray,
        j: np.ndarray,
        diff: np.ndarray,
        d: np.ndarray,
        flight: _Flight,
        params: BarrierParams,
    ) -> _PairLimits:
        mask = flight.mask
        coincident = d < 1e-6
        normal = diff / np.where(coincident, 1.0, d)[:, None]
        normal[coincident] = np.array([1.0, 0.0, 0.0])
        both = mask[i] & mask[j]
        # Two vehicles in the loop brake together; against an obstacle only one does.
        accel = np.where(both, 2.0, 1.0) * params.max_accel_mps2
        allowed = allowed_closing_speed(d - params.stop_distance_m, accel, params.response_s)
        share_i = np.where(both, 0.5, np.where(mask[i], 1.0, 0.0))
        share_j = np.where(both, 0.5, np.where(mask[j], 1.0, 0.0))
        # A setpoint change du changes the velocity flown by gain*du: the smallest du for a velocity change
        # along the normal is along gain*normal, scaled by 1/|gain*normal|^2.
        scaled = flight.gain * normal
        scaled /= np.maximum(np.einsum("ij,ij->i", scaled, scaled), 1e-12)[:, None]
        return cls(i, j, normal, allowed, share_i, share_j, scaled)


def _project(
    u: np.ndarray, pairs: _PairLimits, flight: _Flight, params: BarrierParams, limit: np.ndarray
) -> tuple[np.ndarray, int]:
    """Up to ``params.sweeps`` averaged projections of ``u`` onto every pair's allowed closing speed, each
    limited to ``limit``; the result and how many pairs were changed."""
    i, j, n = pairs.i, pairs.j, len(u)
    changed = np.zeros(len(i), dtype=bool)
    for _ in range(params.sweeps):
        closing = -np.einsum("ij,ij->i", pairs.normal, flight.velocity(u, i) - flight.velocity(u, j))
        excess = closing - pairs.allowed
        violated = excess > 1e-9
        if not violated.any():
            break
        changed |= violated
        push = np.where(violated, excess, 0.0)[:, None] * pairs.scaled
        wi = pairs.share_i[:, None] * push
        wj = pairs.share_j[:, None] * push
        delta = np.stack(
            [np.bincount(i, wi[:, k], n) - np.bincount(j, wj[:, k], n) for k in range(3)], axis=1
        )
        count = np.bincount(i, violated & (pairs.share_i > 0), n)
        count += np.bincount(j, violated & (pairs.share_j > 0), n)
        # Averaged projections: a vehicle pushed by k pairs at once takes the mean of their pushes, which
        # converges to a command meeting all of them without overshooting any.
        u += delta / np.maximum(count, 1.0)[:, None]
        u = np.clip(u, -limit, limit)
    return u, int(changed.sum())
