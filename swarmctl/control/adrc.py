"""First-order active disturbance rejection control (ADRC), vectorised over vehicles and axes.

Each axis of each vehicle is the first-order plant of eq. 3, ``x' = f(t) + b*u``: ``x`` is the position, ``u``
the velocity command and ``f`` the total disturbance (wind, model error). The controller is the composition of
the paper's section 2.2:

- tracking differentiator (TD, eq. 15): ``v1`` follows the reference without overshoot, ``v2 ~ dv1/dt``;
- linear extended state observer (ESO, eq. 5): ``z1 ~ x``, ``z2 ~ f``, with ``beta1 = 2*w0``,
  ``beta2 = w0**2`` (both observer poles at ``-w0``; ``beta1 < beta2`` as the paper asks whenever ``w0 > 2``);
- nonlinear state error feedback (NLSEF, eq. 12/14): ``u = (v2 + m*fal(v1 - z1, alpha, delta) - z2) / b``;
- output limit (eq. 16): ``u`` clipped per axis to ``[-u_max, u_max]``.

The ESO is fed the command that was actually applied (after repulsion was added and the limit and any safety
override applied), through :meth:`AdrcController.commit`. Fed with the ADRC's own output instead, the observer
would read the repulsion as a disturbance and cancel it.

Where the paper is silent: a PX4 vehicle in velocity offboard does not fly its setpoint at once. PX4's velocity
loop is a PID (MPC_XY_VEL_P/I/D_ACC) against the airframe's drag: a fast part reaches about two thirds of a
setpoint within a second, and the integral closes the rest over seconds (see
:mod:`swarmctl.control.dynamics`, fitted to PX4's recorded step response). Left inside ``f``, that loop makes
the observer fight PX4's own integrator: on real PX4 SITL the paper's structure with a 0.3 s lag model overshot
0.7 m and never settled fig12. So, with ``px4_model`` (the default):

- the ESO's plant is ``x' = f + b*w``, where ``w`` is the velocity :class:`Px4VelocityLoopModel` predicts from
  the commands actually applied (PX4's PID, drag and attitude lag with the vehicle's gains);
- the controller predicts over the setpoint's delay ``delay_s`` (a Smith predictor on that model);
- the NLSEF asks for ``v2 + velocity_lag_s*fh + m*fal(...) - z2`` (the TD's rate with the feed-forward of a
  first-order response of ``velocity_lag_s``), and the setpoint sent is the one that makes the modelled PX4
  loop fly that velocity as the first-order response ``w' = (wanted - w)/velocity_lag_s``: it leaves out what
  PX4's integral already gives and adds what drag takes;
- the repulsion is added after it, as eq. 19 says, scaled by ``(vel_p + drag)/vel_p`` so that PX4's P term
  flies it whole, and computed (by :class:`~swarmctl.control.law.FormationLaw`) at the positions
  :meth:`AdrcController.predict` gives: where the vehicles will be once the command acts.

With ``px4_model: false`` the vehicle is modelled as a first-order lag of ``velocity_lag_s`` (the ESO input is
the command through that lag, plus the ``velocity_lag_s*fh`` feed-forward). With ``velocity_lag_s = 0`` the
controller is exactly the paper's, whatever ``px4_model`` says.

Discretisation (fixed step ``dt``, one :meth:`AdrcController.step` per sample ``k``), in Han's usual order:

1. modelled velocity ``w``: the PX4 model stepped exactly (zero-order hold) with the command sent
   ``round(delay_s/dt)`` samples ago; or ``w += (1 - exp(-dt/velocity_lag_s)) * (u(k-1) - w)``; or
   ``w = u(k-1)`` (the paper);
2. ESO, explicit Euler with the measurement ``y(k)``: ``e = z1 - y; z1 += dt*(z2 - beta1*e + b*w);
   z2 += -dt*beta2*e``;
3. TD (eq. 15) with the reference ``v(k)``: ``fh = fhan(v1 - v, v2, r, h0); v1 += dt*v2; v2 += dt*fh``;
4. NLSEF and limit from the updated states:
   ``u(k) = limit((v2 + velocity_lag_s*fh + m*fal(v1 - z1, alpha, delta) - z2) / b)``, then the PX4 inversion
   (with ``z1`` and ``v1`` taken ahead over the delay) and the limit again.

The observer's error dynamics are ``[[1 - dt*beta1, dt], [-dt*beta2, 1]]``, a double eigenvalue at
``1 - w0*dt``: the discrete ESO is stable only for ``0 < w0*dt < 2``; :meth:`AdrcParams.validate_for` checks
the eigenvalues and rejects gains outside the unit circle.

Defaults (:class:`AdrcParams`), tuned on :class:`~swarmctl.control.dynamics.PointMassDynamics` with PX4's
default gains and the estimator drift of real PX4 SITL, at 20 Hz, and checked on real PX4 SITL (README,
docs/results.md): a 5 m step settles to 0.3 m in ~3 s with about 0.1 m overshoot, the formation holds within
about 0.05 m RMS against the estimator's 0.2 m/s drift, and a constant 1 m/s wind leaves no steady-state error.

==============  ================  ======================================================================
parameter       default           why
==============  ================  ======================================================================
r               1.5 m/s^2         TD acceleration: slow enough for the repulsion to act on converging moves
h0              0.1 s             TD filter step; >= dt at every rate from 10 Hz up (the paper's h0 > h)
w0              10 rad/s          ESO bandwidth: follows PX4's estimator drift (0.2 m/s over seconds);
                                  w0*dt = 0.5 at 20 Hz, 1.0 at 10 Hz, inside the bound w0*dt < 2
b               1.0               a velocity setpoint moves the position at that velocity (eq. 1)
m               1.5               NLSEF gain; in the linear zone the gain is m/delta**(1-alpha) = 2.7 1/s
alpha           0.75              fal exponent: a higher gain for small errors, a lower one for large errors
delta           0.1 m             fal linear zone, so the gain stays finite at zero error
velocity_lag_s  0.2 s             the velocity response the command shapes PX4 to fly; 0 = the paper
px4_model       true              model PX4's velocity loop (below); false: a first-order lag
vel_p           1.8, 1.8, 4.0     PX4's MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC
vel_i           0.4, 0.4, 2.0     PX4's MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC
vel_d           0.2, 0.2, 0.0     PX4's MPC_XY_VEL_D_ACC, MPC_Z_VEL_D_ACC
drag            0.91, 0.91, 1.3   the airframe's drag per unit mass, 1/s (fitted on PX4's SIH quadrotor)
attitude_tau_s  0.17, 0.17, 0.01  attitude (thrust) lag from acceleration setpoint to acceleration (fitted)
delay_s         0.1 s             setpoint-to-telemetry delay over MAVSDK (measured on real PX4 SITL)
u_max_xy        3.0 m/s           horizontal command limit
u_max_z         1.0 m/s           vertical command limit (PX4 climbs and sinks slower than it flies)
==============  ================  ======================================================================
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from swarmctl.errors import ConfigError

__all__ = [
    "AdrcController",
    "AdrcParams",
    "Gain",
    "Px4VelocityLoopModel",
    "axis_values",
    "check_count",
    "check_dt",
    "check_positive_gain",
    "check_speed_limit",
    "check_states",
    "fal",
    "fhan",
    "limit",
]

Gain = float | tuple[float, float, float]
"""A gain for all three axes, or one per axis (north, east, down)."""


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
    out = a / d  # -r*(a/d - sign(a))*sa - r*sign(a)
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


def axis_values(value: Gain, name: str, owner: str) -> np.ndarray:
    """A gain for all axes or per axis, as a (3,) float array; ConfigError naming the field otherwise."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(
            f"{owner}.{name} must be a number or a 3-tuple (north, east, down), got {value!r}"
        ) from exc
    if array.ndim == 0:
        return np.full(3, float(array))
    if array.shape != (3,):
        raise ConfigError(f"{owner}.{name} must be a number or a 3-tuple (north, east, down), got {value!r}")
    return array


def check_positive_gain(value: Gain, name: str, owner: str, allow_zero: bool = False) -> np.ndarray:
    array = axis_values(value, name, owner)
    ok = np.isfinite(array) & ((array >= 0) if allow_zero else (array > 0))
    if not ok.all():
        bound = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{owner}.{name} must be finite and {bound} on every axis, got {value!r}")
    return array


def check_speed_limit(value: float, name: str, owner: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ConfigError(f"{owner}.{name} must be a number (m/s), got {value!r}")
    if not (np.isfinite(value) and value > 0):
        raise ConfigError(f"{owner}.{name} must be a finite speed > 0 m/s, got {value!r}")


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


@dataclass(frozen=True)
class AdrcParams:
    """Gains of the first-order ADRC. Every gain is one float for all axes or a 3-tuple (north, east, down).

    See the module docstring for the defaults and why. ``__post_init__`` checks the ranges the paper gives
    (``0 < alpha < 1``, ``delta > 0``, ...); :meth:`validate_for` checks what depends on the sample time.
    """

    r: Gain = 1.5
    """TD fast factor: the largest acceleration of ``v1`` (m/s^2)."""
    h0: Gain = 0.1
    """TD filter step (s); must be >= dt."""
    w0: Gain = 10.0
    """ESO bandwidth (rad/s): beta1 = 2*w0, beta2 = w0**2."""
    b: Gain = 1.0
    """Control gain of the plant x' = f + b*u."""
    m: Gain = 1.5
    """NLSEF gain (1/s in the linear zone, scaled by delta**(alpha-1))."""
    alpha: Gain = 0.75
    """fal exponent, 0 < alpha < 1."""
    delta: Gain = 0.1
    """fal linear zone (m), > 0."""
    u_max_xy: float = 3.0
    """Command limit on the north and east axes (m/s)."""
    u_max_z: float = 1.0
    """Command limit on the down axis (m/s)."""
    velocity_lag_s: Gain = 0.2
    """Time constant (s) of the velocity response the controller shapes and models; 0 = the paper exactly."""
    px4_model: bool = True
    """The observer models PX4's velocity PID and the airframe (``vel_*``, ``drag``, ``attitude_tau_s``) and
    the command inverts it, so the vehicle flies a first-order response of ``velocity_lag_s``; False: the
    vehicle is modelled as that first-order lag itself."""
    vel_p: Gain = (1.8, 1.8, 4.0)
    """PX4's velocity P gains (MPC_XY_VEL_P_ACC, MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC), 1/s."""
    vel_i: Gain = (0.4, 0.4, 2.0)
    """PX4's velocity I gains (MPC_XY_VEL_I_ACC, MPC_Z_VEL_I_ACC), 1/s^2."""
    vel_d: Gain = (0.2, 0.2, 0.0)
    """PX4's velocity D gains (MPC_XY_VEL_D_ACC, MPC_Z_VEL_D_ACC)."""
    drag: Gain = (0.91, 0.91, 1.3)
    """The airframe's linear drag per unit mass (1/s); fitted on PX4's SIH quadrotor."""
    attitude_tau_s: Gain = (0.17, 0.17, 0.01)
    """Lag (s) from PX4's acceleration setpoint to the acceleration flown (attitude loop; thrust vertically)."""
    delay_s: float = 0.1
    """Delay (s) from a setpoint leaving to its effect showing in telemetry, rounded to whole ticks; the
    controller predicts over it (a Smith predictor on the PX4 model). Measured on MAVSDK flights of real PX4
    SITL at 20 Hz: 0.1 s (PX4 itself, from its own clock: 0.06 s)."""

    def __post_init__(self) -> None:
        owner = "AdrcParams"
        for name in ("r", "h0", "w0", "b", "m", "delta"):
            check_positive_gain(getattr(self, name), name, owner)
        check_positive_gain(self.velocity_lag_s, "velocity_lag_s", owner, allow_zero=True)
        if not isinstance(self.px4_model, bool):
            raise ConfigError(f"{owner}.px4_model must be true or false, got {self.px4_model!r}")
        check_positive_gain(self.vel_p, "vel_p", owner)
        check_positive_gain(self.attitude_tau_s, "attitude_tau_s", owner)
        for name in ("vel_i", "vel_d", "drag"):
            check_positive_gain(getattr(self, name), name, owner, allow_zero=True)
        if isinstance(self.delay_s, bool) or not (
            isinstance(self.delay_s, (int, float)) and np.isfinite(self.delay_s) and 0 <= self.delay_s <= 1.0
        ):
            raise ConfigError(f"{owner}.delay_s must be a number of seconds from 0 to 1, got {self.delay_s!r}")
        alpha = axis_values(self.alpha, "alpha", owner)
        if not (np.isfinite(alpha).all() and (alpha > 0).all() and (alpha < 1).all()):
            raise ConfigError(
                f"{owner}.alpha must be strictly between 0 and 1 on every axis, got {self.alpha!r}"
            )
        check_speed_limit(self.u_max_xy, "u_max_xy", owner)
        check_speed_limit(self.u_max_z, "u_max_z", owner)

    def axis(self, name: str) -> np.ndarray:
        """The named gain as a (3,) array (north, east, down)."""
        return axis_values(getattr(self, name), name, "AdrcParams")

    @property
    def u_max(self) -> np.ndarray:
        """(3,) per-axis output limit (north, east, down)."""
        return np.array([self.u_max_xy, self.u_max_xy, self.u_max_z], dtype=float)

    @property
    def beta1(self) -> np.ndarray:
        return 2.0 * self.axis("w0")

    @property
    def beta2(self) -> np.ndarray:
        return self.axis("w0") ** 2

    def eso_eigenvalues(self, dt: float) -> np.ndarray:
        """(3, 2) eigenvalues of the Euler-discretised observer error dynamics per axis at step ``dt``."""
        dt = check_dt(dt)
        out = np.empty((3, 2), dtype=complex)
        for axis, (beta1, beta2) in enumerate(zip(self.beta1, self.beta2)):
            matrix = np.array([[1.0 - dt * beta1, dt], [-dt * beta2, 1.0]])
            out[axis] = np.linalg.eigvals(matrix)
        return out

    def validate_for(self, dt: float) -> None:
        """ConfigError unless they work at sample time ``dt``: h0 >= dt and the discrete ESO is stable."""
        dt = check_dt(dt)
        h0 = self.axis("h0")
        # A relative tolerance so that h0 = dt computed as 1/rate is not rejected by rounding.
        if (h0 < dt * (1.0 - 1e-9)).any():
            raise ConfigError(f"AdrcParams.h0 must be >= dt = {dt:g} s (the TD filter step), got {self.h0!r}")
        radius = np.abs(self.eso_eigenvalues(dt)).max(axis=1)
        if (radius >= 1.0).any():
            axis = int(np.argmax(radius))
            w0_max = 2.0 / dt
            raise ConfigError(
                f"AdrcParams.w0 = {self.w0!r} makes the discrete ESO unstable at dt = {dt:g} s "
                f"(axis {'NED'[axis]}: eigenvalue radius {radius[axis]:.3g} >= 1); "
                f"w0 must be < {w0_max:g} rad/s at this rate (w0*dt < 2), and well below that in practice"
            )


class Px4VelocityLoopModel:
    """The linear part of PX4's velocity loop on its airframe, per axis, as the observer's plant model.

    State per vehicle and axis: the velocity ``w``, PX4's integral ``I``, the acceleration flown ``a`` and the
    low-passed acceleration its D term reads ``af`` (the structure of
    :class:`~swarmctl.control.dynamics.PointMassDynamics`, without its limits and delay)::

        w'  = a - drag*w
        I'  = vel_i*(u - w)
        a'  = (vel_p*(u - w) + I - vel_d*af - a) / attitude_tau_s
        af' = (w' - af) * 2*pi*5                 (MPC_VELD_LP)

    discretised exactly for a setpoint ``u`` held over each step (zero-order hold).
    """

    _FILTER = 2.0 * np.pi * 5.0

    def __init__(self, params: AdrcParams, dt: float) -> None:
        from scipy.linalg import expm

        self._p = params.axis("vel_p")
        self._i = params.axis("vel_i")
        self._d = params.axis("vel_d")
        self._drag = params.axis("drag")
        tau = params.axis("attitude_tau_s")
        phi = np.empty((3, 4, 4))
        gamma = np.empty((3, 4))
        for axis in range(3):
            p, i, d, drag, t, f = self._p[axis], self._i[axis], self._d[axis], self._drag[axis], tau[axis], self._FILTER
            a = np.array(
                [
                    [-drag, 0.0, 1.0, 0.0],
                    [-i, 0.0, 0.0, 0.0],
                    [-p / t, 1.0 / t, -1.0 / t, -d / t],
                    [-drag * f, 0.0, f, -f],
                ]
            )
            b = np.array([0.0, i, p / t, 0.0])
            # Zero-order hold: expm of the augmented matrix gives both the transition and the input matrix.
            augmented = np.zeros((5, 5))
            augmented[:4, :4] = a * dt
            augmented[:4, 4] = b * dt
            exact = expm(augmented)
            phi[axis] = exact[:4, :4]
            gamma[axis] = exact[:4, 4]
        self._phi = phi
        self._gamma = gamma

    def steady_state(self, velocity: np.ndarray) -> np.ndarray:
        """(N, 3, 4) state of a vehicle flying ``velocity`` steadily: the integral holds it against drag."""
        state = np.zeros((*velocity.shape, 4))
        state[..., 0] = velocity
        state[..., 1] = self._drag * velocity
        state[..., 2] = self._drag * velocity
        return state

    def step(self, state: np.ndarray, setpoint: np.ndarray) -> np.ndarray:
        """The state one step later with ``setpoint`` (N, 3) held."""
        return np.einsum("aij,naj->nai", self._phi, state) + self._gamma * setpoint[..., None]

    @property
    def plateau_gain(self) -> np.ndarray:
        """(3,) what a setpoint needs to be multiplied by for PX4's P term alone to fly it against drag."""
        return (self._p + self._drag) / self._p

    @staticmethod
    def velocity(state: np.ndarray) -> np.ndarray:
        return state[..., 0].copy()

    def setpoint_for(self, state: np.ndarray, wanted: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The setpoint whose acceleration makes ``w`` approach ``wanted`` as ``w' = (wanted - w)/tau``.

        PX4's own integral and drag are part of the model, so the setpoint leaves out what the integral already
        gives and adds what drag takes; the attitude lag is left to the observer."""
        w, integral, filtered = state[..., 0], state[..., 1], state[..., 3]
        accel = (wanted - w) / np.where(tau > 0, tau, 1.0) + self._drag * w
        return w + (accel - integral + self._d * filtered) / self._p


class AdrcController:
    """First-order ADRC for ``n`` vehicles x 3 axes, stepped as (n, 3) arrays at a fixed ``dt``.

    Usage per sample: ``u = step(reference, measured)``; build the command actually sent from ``u`` (add
    repulsion, limit, safety override); ``commit(applied)``. If ``commit`` is not called, the ESO assumes the
    limited output of ``step`` was applied. The first ``step`` without a ``reset`` resets at the measurement.
    """

    def __init__(self, params: AdrcParams, dt: float, n: int) -> None:
        if not isinstance(params, AdrcParams):
            raise ConfigError(f"params must be AdrcParams, got {type(params).__name__}")
        self.params = params
        self.dt = check_dt(dt)
        self.n = check_count(n)
        params.validate_for(self.dt)
        self._r = params.axis("r")
        self._h0 = params.axis("h0")
        self._beta1 = params.beta1
        self._beta2 = params.beta2
        self._b = params.axis("b")
        self._m = params.axis("m")
        self._alpha = params.axis("alpha")
        self._delta = params.axis("delta")
        self._u_max = params.u_max
        # Exact discretisation of the modelled lag: the velocity moves this fraction towards the command.
        lag = params.axis("velocity_lag_s")
        self._lag = lag
        self._lag_gain = np.where(lag > 0, -np.expm1(-self.dt / np.where(lag > 0, lag, 1.0)), 1.0)
        # Axes where the observer models PX4's velocity loop (not on the paper's axes, lag 0).
        self._px4_axes = (lag > 0) & bool(params.px4_model)
        self._loop = Px4VelocityLoopModel(params, self.dt) if self._px4_axes.any() else None
        self._delay_ticks = round(params.delay_s / self.dt) if self._loop is not None else 0
        self._pending: deque[np.ndarray] = deque()
        self.added_extra = np.zeros((self.n, 3))
        """The velocity ``step`` last added on top of the position control (the repulsion, as shaped)."""
        zeros = np.zeros((self.n, 3))
        self._v1 = zeros.copy()
        self._v2 = zeros.copy()
        self._z1 = zeros.copy()
        self._z2 = zeros.copy()
        self._applied = zeros.copy()
        self._velocity = zeros.copy()
        self._initialised = False

    def reset(
        self, measured: np.ndarray, reference: np.ndarray | None = None, velocity: np.ndarray | None = None
    ) -> None:
        """Start TD and ESO at the current state: v1 = z1 = measured, v2 = z2 = 0, last command 0.

        No bump: the position error starts at zero, so the first command is only the TD's first acceleration
        (at most ``r*(dt + velocity_lag_s)``), and the TD shapes the approach to whatever reference follows.
        ``velocity`` (N, 3), if known, starts the modelled velocity there instead of at rest. ``reference`` is
        accepted for interface symmetry and shape-checked only: starting the TD at a distant reference would
        turn it into a step.
        """
        y = check_states(measured, self.n, "measured")
        if reference is not None:
            check_states(reference, self.n, "reference")
        self._v1 = y.copy()
        self._v2 = np.zeros_like(y)
        self._z1 = y.copy()
        self._z2 = np.zeros_like(y)
        self._applied = np.zeros_like(y)
        self._velocity = (
            np.zeros_like(y) if velocity is None else check_states(velocity, self.n, "velocity").copy()
        )
        if self._loop is not None:
            self._loop_state = self._loop.steady_state(self._velocity)
        self._pending = deque(np.zeros_like(y) for _ in range(self._delay_ticks))
        self.added_extra = np.zeros_like(y)
        self._initialised = True

    def step(
        self,
        reference: np.ndarray,
        measured: np.ndarray,
        extra: np.ndarray | None = None,
        reference_rate: np.ndarray | None = None,
    ) -> np.ndarray:
        """One sample: update the ESO (with the last committed command) and the TD; the limited command.

        ``extra`` (N, 3), a velocity asked on top of the position control (the repulsion), is added after the
        limit (eq. 19); the law limits the sum. ``reference_rate`` (N, 3): the reference is a planned transition
        moving at this velocity; it is then the transition itself (v1 = reference, v2 = its rate), which is the
        TD's job otherwise: arranging the transition process. None: the TD arranges it, as in the paper."""
        v = check_states(reference, self.n, "reference")
        y = check_states(measured, self.n, "measured")
        if not self._initialised:
            self.reset(y)
        dt = self.dt

        if self._loop is not None:
            # The command PX4 acts on now was sent delay_ticks ago; the newer ones are still on their way.
            self._pending.append(self._applied)
            self._loop_state = self._loop.step(self._loop_state, self._pending.popleft())
            modelled = self._loop.velocity(self._loop_state)
            lagged = self._velocity + self._lag_gain * (self._applied - self._velocity)
            self._velocity = np.where(self._px4_axes, modelled, lagged)
        else:
            self._velocity = self._velocity + self._lag_gain * (self._applied - self._velocity)
        error = self._z1 - y
        self._z1 = self._z1 + dt * (self._z2 - self._beta1 * error + self._b * self._velocity)
        self._z2 = self._z2 - dt * self._beta2 * error

        if reference_rate is None:
            fh = fhan(self._v1 - v, self._v2, self._r, self._h0)
            self._v1 = self._v1 + dt * self._v2
            self._v2 = self._v2 + dt * fh
        else:
            rate = check_states(reference_rate, self.n, "reference_rate")
            fh = (rate - self._v2) / dt  # the plan's acceleration (a step where it starts: bounded by r below)
            fh = np.clip(fh, -self._r, self._r)
            self._v1 = v.copy()
            self._v2 = rate.copy()

        # The lag feed-forward makes the modelled velocity, not just the command, follow v2: without it the
        # vehicle trails the TD by lag*acceleration and coasts past the target: the zero of
        # (s + k)/(tau s^2 + s + k).
        if self._loop is None:
            error = self._v1 - self._z1
        else:
            # Where the vehicle will be when this command acts: the model flies the commands on their way.
            state, position = self._loop_state, self._z1
            for queued in self._pending:
                position = position + dt * (self._z2 + self._b * self._loop.velocity(state))
                state = self._loop.step(state, queued)
            ahead = np.where(self._px4_axes, position - self._v2 * (dt * self._delay_ticks), self._z1)
            error = self._v1 - ahead
        u0 = self._v2 + self._lag * fh + self._m * fal(error, self._alpha, self._delta)
        command = limit((u0 - self._z2) / self._b, self._u_max)
        if self._loop is not None:
            # The setpoint that makes PX4's loop fly the command as a first-order response of velocity_lag_s.
            inverted = self._loop.setpoint_for(state, command, self._lag)
            command = np.where(self._px4_axes, limit(inverted, self._u_max), command)
        self.added_extra = np.zeros_like(command)
        if extra is not None:
            extra = check_states(extra, self.n, "extra")
            if self._loop is not None:
                # Eq. 19 adds the repulsion as it is; PX4's P term alone would fly only vel_p/(vel_p + drag) of
                # it (0.66), so it is scaled up by the inverse. Shaped through the full inversion instead, its
                # gain (about 3) made pairs under repulsion chatter between the limits on real PX4.
                extra = np.where(self._px4_axes, extra * self._loop.plateau_gain, extra)
            command = command + extra
            self.added_extra = extra
        self._applied = command
        return command.copy()

    def commit(self, applied: np.ndarray) -> None:
        """Record the command actually sent; the ESO's next update uses it instead of ``step``'s output."""
        self._applied = check_states(applied, self.n, "applied").copy()

    def predict(self, measured: np.ndarray) -> np.ndarray:
        """(n, 3) where the vehicles will be once a command sent now has taken effect: ``measured`` moved on by
        the observer's velocity (z2 + b*w) over the setpoint delay and ``velocity_lag_s``; ``measured`` itself
        on the paper's axes."""
        y = check_states(measured, self.n, "measured")
        if self._loop is None or not self._initialised:
            return y.copy()
        horizon = np.where(self._px4_axes, self.dt * self._delay_ticks + self._lag, 0.0)
        return y + horizon * (self._z2 + self._b * self._velocity)

    @property
    def disturbance(self) -> np.ndarray:
        """(n, 3) z2: the ESO's estimate of the total disturbance f (m/s)."""
        return self._z2.copy()

    @property
    def tracked_reference(self) -> np.ndarray:
        """(n, 3) v1: the TD's smoothed reference."""
        return self._v1.copy()

    @property
    def reference_rate(self) -> np.ndarray:
        """(n, 3) v2: the TD's estimate of the reference's rate."""
        return self._v2.copy()

    @property
    def estimated_position(self) -> np.ndarray:
        """(n, 3) z1: the ESO's estimate of the position."""
        return self._z1.copy()
