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
constraints by averaged projections (a few sweeps over every pair, one compiled loop), interleaved with the
command limit, so the result stays within it.

Pairs are found within the distance at which two vehicles at the speeds flown now could need to brake, with
all-pairs distances for small N and a KD-tree from ``KDTREE_MIN_VEHICLES`` on (see ``repulsion``).

The margins were chosen on the PX4 model (:mod:`swarmctl.control.dynamics`) so that a head-on pair closing at
2 x 3 m/s stops outside the collision distance (tests/control/test_barrier.py). Pure: numpy, and numba for the projections; no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np

from swarmctl.control.adrc import AdrcParams
from swarmctl.control.compiled import ufunc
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


def _allowed_closing_speed_scalar(gap: float, accel: float, response_s: float) -> float:
    """The root of ``v*tau + v^2/(2a) = gap`` for a gap >= 0; ``gap/tau`` (negative: opening) inside."""
    if gap >= 0.0:
        return accel * (math.sqrt(response_s * response_s + 2.0 * gap / accel) - response_s)
    return gap / response_s


_allowed_scalar: Callable[[float, float, float], float] = numba.njit("f8(f8, f8, f8)", cache=True)(
    _allowed_closing_speed_scalar
)
_allowed = ufunc("f8(f8, f8, f8)")(_allowed_closing_speed_scalar)


def allowed_closing_speed(gap: np.ndarray, accel: np.ndarray, response_s: float) -> np.ndarray:
    """The fastest closing speed from which a pair ``gap`` metres outside its stop distance still stops there:
    the root of ``v*tau + v^2/(2a) = gap``; ``gap/tau`` (negative: opening) inside it. Elementwise."""
    return np.asarray(_allowed(gap, accel, float(response_s)), dtype=float)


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
    g = np.ones(3) if gain is None else np.asarray(gain, dtype=float) * np.ones(3)  # (3,), whatever was given
    mask = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
    zeros = np.zeros((n, 3))
    base, other, speed, known, fastest = _flown(
        p, u, zeros if free is None else np.asarray(free, dtype=float),
        zeros if drift is None else np.asarray(drift, dtype=float), g,
        zeros if obstacle_velocities is None else np.asarray(obstacle_velocities, dtype=float), mask,
    )
    if np.count_nonzero(known) < 2:
        return u, 0
    # Candidates: pairs within the reach of two vehicles at the fastest speed flown now (the pair search of
    # ``repulsion``, all-pairs or a KD-tree); each is then judged at its own two speeds.
    index = np.nonzero(known)[0]
    pairs = repulsion_pairs(p[index], params.reach_m(2.0 * fastest))
    if len(pairs) == 0:
        return u, 0
    limit = np.asarray(u_max, dtype=float) * np.ones(3)  # (3,), as the gain
    changed = _project(
        p, u, index[pairs[:, 0]], index[pairs[:, 1]], speed, base, g, other,
        mask, params.stop_distance_m, params.max_accel_mps2, params.response_s, params.sweeps, limit,
    )
    return u, changed


def _flown_python(
    p: np.ndarray, u: np.ndarray, free: np.ndarray, drift: np.ndarray, gain: np.ndarray, other: np.ndarray,
    mask: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """What each vehicle flies for its setpoint: ``base = free + drift`` (non-finite parts as 0), the obstacles'
    velocities ``other`` (non-finite as 0), the speed flown (``base + gain*u`` in the loop, ``other`` out of it),
    which positions are known (finite), and the fastest speed of a known vehicle (NaN if one is NaN)."""
    n = p.shape[0]
    base = np.empty((n, 3))
    obstacle = np.empty((n, 3))
    speed = np.empty(n)
    known = np.empty(n, dtype=np.bool_)
    fastest = -math.inf
    for k in range(n):
        squares = 0.0
        for a in range(3):
            b = (free[k, a] if math.isfinite(free[k, a]) else 0.0) + (drift[k, a] if math.isfinite(drift[k, a]) else 0.0)
            base[k, a] = b
            obstacle[k, a] = other[k, a] if math.isfinite(other[k, a]) else 0.0
            v = b + gain[a] * u[k, a] if mask[k] else obstacle[k, a]
            squares += v * v
        speed[k] = math.sqrt(squares)
        known[k] = math.isfinite(p[k, 0]) and math.isfinite(p[k, 1]) and math.isfinite(p[k, 2])
        if known[k] and not math.isnan(fastest) and (math.isnan(speed[k]) or speed[k] > fastest):
            fastest = speed[k]
    return base, obstacle, speed, known, fastest


def _project_python(
    p: np.ndarray, u: np.ndarray, cand_i: np.ndarray, cand_j: np.ndarray, speed: np.ndarray, base: np.ndarray,
    gain: np.ndarray, other: np.ndarray, mask: np.ndarray, stop_m: float, max_accel: float, response_s: float,
    sweeps: int, limit: np.ndarray,
) -> int:
    """The barrier on ``u`` in place, over the candidate pairs ``cand_i < cand_j``; how many pairs it changed.

    A vehicle in the loop (``mask``) flies ``base + gain*u``, one out of it ``other``. A candidate matters if
    one of the two is in the loop and they are closer than the reach of their closing speed at most
    (``speed_i + speed_j``). Per pair: the unit normal from j to i, the allowed closing speed along it (two
    vehicles in the loop brake together, against an obstacle only one does), the share of a correction each
    side takes, and the smallest setpoint change per unit of velocity along the normal (along ``gain*normal``,
    scaled by ``1/|gain*normal|^2``). Then up to ``sweeps`` averaged projections, each limited to ``limit``: a
    vehicle pushed by k pairs at once takes the mean of their pushes, which converges to a command meeting all of
    them without overshooting any. (Pairs the corrections of this tick bring into reach are found on the next
    tick, one period later.)"""
    n, m = u.shape[0], cand_i.shape[0]
    pi = np.empty(m, dtype=np.intp)
    pj = np.empty(m, dtype=np.intp)
    normal = np.empty((m, 3))
    scaled = np.empty((m, 3))
    allowed = np.empty(m)
    share_i = np.empty(m)
    share_j = np.empty(m)
    count = 0
    for c in range(m):
        i, j = cand_i[c], cand_j[c]
        if not (mask[i] or mask[j]):
            continue
        d0, d1, d2 = p[i, 0] - p[j, 0], p[i, 1] - p[j, 1], p[i, 2] - p[j, 2]
        d = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        v = speed[i] + speed[j]
        if not d < stop_m + v * response_s + v * v / (2.0 * max_accel) + 1e-9:
            continue
        pi[count], pj[count] = i, j
        if d < 1e-6:
            normal[count, 0], normal[count, 1], normal[count, 2] = 1.0, 0.0, 0.0
        else:
            normal[count, 0], normal[count, 1], normal[count, 2] = d0 / d, d1 / d, d2 / d
        both = mask[i] and mask[j]
        allowed[count] = _allowed_scalar(d - stop_m, (2.0 if both else 1.0) * max_accel, response_s)
        share_i[count] = 0.5 if both else (1.0 if mask[i] else 0.0)
        share_j[count] = 0.5 if both else (1.0 if mask[j] else 0.0)
        norm2 = 0.0
        for a in range(3):
            scaled[count, a] = gain[a] * normal[count, a]
            norm2 += scaled[count, a] * scaled[count, a]
        for a in range(3):
            scaled[count, a] /= max(norm2, 1e-12)
        count += 1
    changed = np.zeros(count, dtype=np.bool_)
    plus = np.empty((n, 3))
    minus = np.empty((n, 3))
    pushes = np.empty(n)
    for _ in range(sweeps):
        plus[:] = 0.0
        minus[:] = 0.0
        pushes[:] = 0.0
        violated_any = False
        for c in range(count):
            i, j = pi[c], pj[c]
            closing = 0.0
            for a in range(3):
                vi = base[i, a] + gain[a] * u[i, a] if mask[i] else other[i, a]
                vj = base[j, a] + gain[a] * u[j, a] if mask[j] else other[j, a]
                closing += normal[c, a] * (vi - vj)
            excess = -closing - allowed[c]
            if not excess > 1e-9:
                continue
            violated_any = True
            changed[c] = True
            for a in range(3):
                push = excess * scaled[c, a]
                plus[i, a] += share_i[c] * push
                minus[j, a] += share_j[c] * push
            if share_i[c] > 0.0:
                pushes[i] += 1.0
            if share_j[c] > 0.0:
                pushes[j] += 1.0
        if not violated_any:
            break
        for k in range(n):
            for a in range(3):
                moved = u[k, a] + (plus[k, a] - minus[k, a]) / max(pushes[k], 1.0)
                u[k, a] = min(max(moved, -limit[a]), limit[a])
    return int(changed.sum())


_flown: Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]] = numba.njit(
    "Tuple((f8[:, :], f8[:, :], f8[:], b1[:], f8))(f8[:, :], f8[:, :], f8[:, :], f8[:, :], f8[:], f8[:, :], b1[:])",
    cache=True,
)(_flown_python)

# Compiled when imported (from the on-disk cache after the first time): as numpy array operations over the pairs
# the layer cost some 100 us a tick at N = 10, most of it the overhead of small operations.
_project: Callable[..., int] = numba.njit(
    "intp(f8[:, :], f8[:, :], intp[:], intp[:], f8[:], f8[:, :], f8[:], f8[:, :], b1[:], f8, f8, f8, intp, f8[:])",
    cache=True,
)(_project_python)
