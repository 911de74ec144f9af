"""The ADRC's extended state observer (eq. 5) and its model of PX4's velocity loop.

The observer estimates, per vehicle and axis, the position ``z1`` and the total disturbance ``z2`` of the
plant ``x' = f + b*w``, where ``w`` is the velocity the vehicle is modelled to fly from the commands actually
applied: through :class:`Px4VelocityLoopModel` (PX4's PID, drag and attitude lag, and the setpoint's delay),
through a first-order lag of ``velocity_lag_s``, or (the paper) the command itself. See
:mod:`swarmctl.control.adrc` for the discretisation and why.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numba
import numpy as np
from scipy.linalg import expm

from swarmctl.control.compiled import ufunc
from swarmctl.control.controller import check_states
from swarmctl.control.han import fal_scalar

__all__ = ["ExtendedStateObserver", "LoopGains", "ObserverParams", "Px4VelocityLoopModel"]


def _loop_step_python(phi: np.ndarray, gamma: np.ndarray, state: np.ndarray, setpoint: np.ndarray) -> np.ndarray:
    """``phi[a] @ state[k, a] + gamma[a] * setpoint[k, a]`` for every vehicle ``k`` and axis ``a``: (N, 3, 4)."""
    out = np.empty_like(state)
    for k in range(state.shape[0]):
        for a in range(3):
            for i in range(4):
                acc = 0.0
                for j in range(4):
                    acc += phi[a, i, j] * state[k, a, j]
                out[k, a, i] = acc + gamma[a, i] * setpoint[k, a]
    return out


# Compiled when imported (from the on-disk cache after the first time): the observer, its look ahead and the
# safety layer step this model six times a tick, where a numpy einsum costs several times the arithmetic.
_loop_step: Callable[..., np.ndarray] = numba.njit(
    "f8[:, :, :](f8[:, :, :], f8[:, :], f8[:, :, :], f8[:, :])", cache=True
)(_loop_step_python)


def _update_python(
    state: np.ndarray, acting: np.ndarray, applied: np.ndarray, velocity: np.ndarray, z1: np.ndarray,
    z2: np.ndarray, measured: np.ndarray, phi: np.ndarray, gamma: np.ndarray, px4_axes: np.ndarray,
    lag_gain: np.ndarray, beta1: np.ndarray, beta2: np.ndarray, b: np.ndarray, dt: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One observer sample with the PX4 model (new arrays): the loop state steps with the setpoint PX4 acts on
    now (``acting``); the modelled velocity is the loop's on PX4 axes, elsewhere the first-order lag towards
    ``applied``; then z1 and z2 (explicit Euler)."""
    stepped = _loop_step(phi, gamma, state, acting)
    n = z1.shape[0]
    w, new_z1, new_z2 = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    for k in range(n):
        for a in range(3):
            w[k, a] = stepped[k, a, 0] if px4_axes[a] else velocity[k, a] + lag_gain[a] * (applied[k, a] - velocity[k, a])
            error = z1[k, a] - measured[k, a]
            new_z1[k, a] = z1[k, a] + dt * (z2[k, a] - beta1[a] * error + b[a] * w[k, a])
            new_z2[k, a] = z2[k, a] - dt * beta2[a] * error
    return stepped, w, new_z1, new_z2


def _ahead_python(
    z1: np.ndarray, z2: np.ndarray, b: np.ndarray, state: np.ndarray, queued: np.ndarray, phi: np.ndarray,
    gamma: np.ndarray, dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The position and the loop state once the setpoints on their way (``queued``, oldest first) have acted:
    each step moves on at the observer's velocity ``z2 + b*w``, then the loop flies that setpoint."""
    position = z1.copy()
    for q in range(queued.shape[0]):
        for k in range(z1.shape[0]):
            for a in range(3):
                position[k, a] = position[k, a] + dt * (z2[k, a] + b[a] * state[k, a, 0])
        state = _loop_step(phi, gamma, state, queued[q])
    return position, state.copy()


def _setpoint_for_scalar(
    w: float, integral: float, filtered: float, wanted: float, tau: float, drag: float, d: float, p: float
) -> float:
    """The setpoint whose acceleration makes ``w`` approach ``wanted`` as ``w' = (wanted - w)/tau`` (see
    :meth:`Px4VelocityLoopModel.setpoint_for`)."""
    accel = (wanted - w) / (tau if tau > 0.0 else 1.0) + drag * w
    return w + (accel - integral + d * filtered) / p


# Compiled when imported, as the loop step above: the observer's sample and its look ahead every tick.
_update: Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = numba.njit(
    "Tuple((f8[:, :, :], f8[:, :], f8[:, :], f8[:, :]))(f8[:, :, :], f8[:, :], f8[:, :], f8[:, :], f8[:, :], "
    "f8[:, :], f8[:, :], f8[:, :, :], f8[:, :], b1[:], f8[:], f8[:], f8[:], f8[:], f8)",
    cache=True,
)(_update_python)
_ahead: Callable[..., tuple[np.ndarray, np.ndarray]] = numba.njit(
    "Tuple((f8[:, :], f8[:, :, :]))(f8[:, :], f8[:, :], f8[:], f8[:, :, :], f8[:, :, :], f8[:, :, :], f8[:, :], f8)",
    cache=True,
)(_ahead_python)
_setpoint_for = ufunc("f8(f8, f8, f8, f8, f8, f8, f8, f8)")(_setpoint_for_scalar)
_setpoint_for_jit: Callable[..., float] = numba.njit("f8(f8, f8, f8, f8, f8, f8, f8, f8)", cache=True)(
    _setpoint_for_scalar
)


def _feedback_python(
    z1: np.ndarray, z2: np.ndarray, b: np.ndarray, state: np.ndarray, queued: np.ndarray, phi: np.ndarray,
    gamma: np.ndarray, dt: float, delay_ticks: int, px4_axes: np.ndarray, v1: np.ndarray, v2: np.ndarray,
    fh: np.ndarray, lag: np.ndarray, m: np.ndarray, alpha: np.ndarray, delta: np.ndarray, u_max: np.ndarray,
    drag: np.ndarray, vel_d: np.ndarray, vel_p: np.ndarray,
) -> np.ndarray:
    """The NLSEF through the observer, per vehicle and axis (eq. 12/14 and 16):

    - the error is taken at where the vehicle will be when a command sent now acts: on PX4 axes ``z1`` moved on
      over the commands still on their way (:func:`_ahead_python`), less the way a reference moving at ``v2``
      goes meanwhile; ``z1`` elsewhere;
    - ``u0 = v2 + lag*fh + m*fal(v1 - ahead)``: the lag feed-forward makes the modelled velocity, not just the
      command, follow v2 (without it the vehicle trails the TD by lag*acceleration and coasts past the target:
      the zero of (s + k)/(tau s^2 + s + k));
    - the command ``(u0 - z2)/b`` limited to ``u_max``;
    - on PX4 axes the setpoint that makes PX4's loop, in its state then, fly that command as a first-order
      response of ``lag`` (PX4's integral and drag are in the model: the setpoint leaves out what the integral
      already gives and adds what drag takes), limited again."""
    position, ahead_state = _ahead(z1, z2, b, state, queued, phi, gamma, dt)
    horizon = dt * delay_ticks
    n = z1.shape[0]
    out = np.empty((n, 3))
    for k in range(n):
        for a in range(3):
            ahead = position[k, a] - v2[k, a] * horizon if px4_axes[a] else z1[k, a]
            u0 = v2[k, a] + lag[a] * fh[k, a] + m[a] * fal_scalar(v1[k, a] - ahead, alpha[a], delta[a])
            command = min(max((u0 - z2[k, a]) / b[a], -u_max[a]), u_max[a])
            if px4_axes[a]:
                setpoint = _setpoint_for_jit(
                    ahead_state[k, a, 0], ahead_state[k, a, 1], ahead_state[k, a, 3], command, lag[a], drag[a],
                    vel_d[a], vel_p[a],
                )
                command = min(max(setpoint, -u_max[a]), u_max[a])
            out[k, a] = command
    return out


# Compiled when imported, as the kernels above: at N = 100 the look ahead, eq. 13's ufunc, the limits and the
# inversion's ufunc took some 60 us a tick as numpy calls, most of it the calls themselves.
_feedback: Callable[..., np.ndarray] = numba.njit(
    "f8[:, :](f8[:, :], f8[:, :], f8[:], f8[:, :, :], f8[:, :, :], f8[:, :, :], f8[:, :], f8, intp, b1[:], "
    "f8[:, :], f8[:, :], f8[:, :], f8[:], f8[:], f8[:], f8[:], f8[:], f8[:], f8[:], f8[:])",
    cache=True,
)(_feedback_python)


class LoopGains(Protocol):
    """Per-axis gains by name (``vel_p``, ``vel_i``, ``vel_d``, ``drag``, ``attitude_tau_s``) as (3,) arrays."""

    def axis(self, name: str) -> np.ndarray: ...


class ObserverParams(LoopGains, Protocol):
    """What the observer takes from the ADRC's parameters (:class:`~swarmctl.control.adrc.AdrcParams`): also
    the gains ``b`` and ``velocity_lag_s`` by name."""

    @property
    def px4_model(self) -> bool: ...

    @property
    def delay_s(self) -> float: ...

    @property
    def beta1(self) -> np.ndarray: ...

    @property
    def beta2(self) -> np.ndarray: ...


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

    def __init__(self, params: LoopGains, dt: float) -> None:
        self.vel_p = params.axis("vel_p")
        self.vel_i = params.axis("vel_i")
        self.vel_d = params.axis("vel_d")
        self.drag = params.axis("drag")
        tau = params.axis("attitude_tau_s")
        phi = np.empty((3, 4, 4))
        gamma = np.empty((3, 4))
        for axis in range(3):
            p, i, d, drag, t, f = self.vel_p[axis], self.vel_i[axis], self.vel_d[axis], self.drag[axis], tau[axis], self._FILTER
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
        self.phi = phi
        """(3, 4, 4) per axis, the exact transition of the state over one step."""
        self.gamma = gamma
        """(3, 4) per axis, the state's response to the setpoint held over one step."""

    def steady_state(self, velocity: np.ndarray) -> np.ndarray:
        """(N, 3, 4) state of a vehicle flying ``velocity`` steadily: the integral holds it against drag."""
        state = np.zeros((*velocity.shape, 4))
        state[..., 0] = velocity
        state[..., 1] = self.drag * velocity
        state[..., 2] = self.drag * velocity
        return state

    def step(self, state: np.ndarray, setpoint: np.ndarray) -> np.ndarray:
        """The state one step later with ``setpoint`` (N, 3) held."""
        return _loop_step(self.phi, self.gamma, state, np.asarray(setpoint, dtype=float))

    @property
    def plateau_gain(self) -> np.ndarray:
        """(3,) what a setpoint needs to be multiplied by for PX4's P term alone to fly it against drag."""
        gain: np.ndarray = (self.vel_p + self.drag) / self.vel_p
        return gain

    @staticmethod
    def velocity(state: np.ndarray) -> np.ndarray:
        return state[..., 0].copy()

    def setpoint_for(self, state: np.ndarray, wanted: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The setpoint whose acceleration makes ``w`` approach ``wanted`` as ``w' = (wanted - w)/tau``.

        PX4's own integral and drag are part of the model, so the setpoint leaves out what the integral already
        gives and adds what drag takes; the attitude lag is left to the observer."""
        return np.asarray(_setpoint_for(state[..., 0], state[..., 1], state[..., 3], wanted, tau, self.drag,
                                        self.vel_d, self.vel_p), dtype=float)


_NO_LOOP = (np.zeros((3, 4, 4)), np.zeros((3, 4)), np.zeros(3), np.zeros(3), np.zeros(3))
"""What :meth:`ExtendedStateObserver.feedback` passes for the loop model where there is none (phi, gamma, drag,
vel_d, vel_p): it is read on PX4 axes only."""


class ExtendedStateObserver:
    """The linear ESO for ``n`` vehicles x 3 axes at step ``dt``, with the modelled velocity ``w`` it feeds in.

    Per sample: :meth:`update` with the measurement (the velocity model steps with the command applied last),
    then the controller takes its command through :meth:`feedback`, and the command actually sent becomes
    :attr:`applied` (the controller's ``commit``)."""

    def __init__(self, params: ObserverParams, dt: float, n: int) -> None:
        self.dt = dt
        self.n = n
        self.b = params.axis("b")
        self._beta1 = params.beta1
        self._beta2 = params.beta2
        # Exact discretisation of the modelled lag: the velocity moves this fraction towards the command.
        lag = params.axis("velocity_lag_s")
        self.lag = lag
        self._lag_gain = np.where(lag > 0, -np.expm1(-dt / np.where(lag > 0, lag, 1.0)), 1.0)
        # Axes where the observer models PX4's velocity loop (not on the paper's axes, lag 0).
        self.px4_axes = (lag > 0) & bool(params.px4_model)
        self.loop = Px4VelocityLoopModel(params, dt) if self.px4_axes.any() else None
        self.delay_ticks = round(params.delay_s / dt) if self.loop is not None else 0
        # What predict() moves the measurement on by, and what shape_extra() scales by, per axis.
        self._horizon = np.where(self.px4_axes, dt * self.delay_ticks + lag, 0.0)
        self._extra_gain = np.where(self.px4_axes, self.loop.plateau_gain, 1.0) if self.loop is not None else None
        self._queued = np.zeros((self.delay_ticks, n, 3))
        """The commands sent but not yet acted on by PX4, oldest first."""
        zeros = np.zeros((n, 3))
        self.z1 = zeros.copy()
        """The estimated position."""
        self.z2 = zeros.copy()
        """The estimated total disturbance f (m/s)."""
        self.applied = zeros.copy()
        """The command applied last (the input of the next update)."""
        self.velocity = zeros.copy()
        """The modelled velocity w."""
        self._loop_state = np.zeros((n, 3, 4))

    def reset(self, measured: np.ndarray, velocity: np.ndarray | None = None) -> None:
        """z1 = measured, z2 = 0, no command applied; ``velocity`` (or rest) the modelled velocity."""
        self.z1 = measured.copy()
        self.z2 = np.zeros_like(measured)
        self.applied = np.zeros_like(measured)
        self.velocity = (
            np.zeros_like(measured) if velocity is None else check_states(velocity, self.n, "velocity").copy()
        )
        if self.loop is not None:
            self._loop_state = self.loop.steady_state(self.velocity)
        self._queued = np.zeros((self.delay_ticks, *measured.shape))

    def update(self, measured: np.ndarray) -> None:
        """One sample: the modelled velocity steps with the command applied, then z1 and z2 (explicit Euler)."""
        if self.loop is not None:
            # The command PX4 acts on now was sent delay_ticks ago; the newer ones are still on their way.
            acting = self.applied
            if self.delay_ticks:
                acting = self._queued[0].copy()
                self._queued[:-1] = self._queued[1:]
                self._queued[-1] = self.applied
            self._loop_state, self.velocity, self.z1, self.z2 = _update(
                self._loop_state, acting, self.applied, self.velocity, self.z1, self.z2,
                np.asarray(measured, dtype=float), self.loop.phi, self.loop.gamma, self.px4_axes, self._lag_gain,
                self._beta1, self._beta2, self.b, self.dt,
            )
            return
        self.velocity = self.velocity + self._lag_gain * (self.applied - self.velocity)
        error = self.z1 - measured
        self.z1 = self.z1 + self.dt * (self.z2 - self._beta1 * error + self.b * self.velocity)
        self.z2 = self.z2 - self.dt * self._beta2 * error

    def feedback(
        self, v1: np.ndarray, v2: np.ndarray, fh: np.ndarray, m: np.ndarray, alpha: np.ndarray, delta: np.ndarray,
        u_max: np.ndarray,
    ) -> np.ndarray:
        """The NLSEF's command through this observer (:func:`_feedback_python`): eq. 12/14 on the TD's ``v1``,
        ``v2`` and acceleration ``fh`` with the gains ``m``, ``alpha``, ``delta`` (3,), limited to ``u_max``; on
        PX4 axes at where the vehicles will be when it acts, and then PX4's setpoint that flies it."""
        loop = self.loop
        phi, gamma, drag, vel_d, vel_p = (
            _NO_LOOP if loop is None else (loop.phi, loop.gamma, loop.drag, loop.vel_d, loop.vel_p)
        )
        return _feedback(
            self.z1, self.z2, self.b, self._loop_state, self._queued, phi, gamma, self.dt, self.delay_ticks,
            self.px4_axes, v1, v2, fh, self.lag, m, alpha, delta, u_max, drag, vel_d, vel_p,
        )

    def shape_extra(self, extra: np.ndarray) -> np.ndarray:
        """A velocity added on top of the position control (the repulsion), as the setpoint must carry it.

        Eq. 19 adds the repulsion as it is; PX4's P term alone would fly only vel_p/(vel_p + drag) of it (0.66),
        so on PX4 axes it is scaled up by the inverse. Shaped through the full inversion instead, its gain
        (about 3) made pairs under repulsion chatter between the limits on real PX4."""
        if self._extra_gain is None:
            return extra
        return extra * self._extra_gain

    def predict(self, measured: np.ndarray) -> np.ndarray:
        """``measured`` moved on by the estimated velocity (z2 + b*w) over the setpoint delay and
        ``velocity_lag_s`` on PX4 axes; ``measured`` itself without the PX4 model."""
        if self.loop is None:
            return measured.copy()
        return measured + self._horizon * (self.z2 + self.b * self.velocity)
