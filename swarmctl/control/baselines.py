"""P and PID position controllers behind the ADRC's interface, so every experiment can compare the three.

Both map the position error of each axis to a velocity command, limited per axis like eq. 16, and share the
methods of :class:`~swarmctl.control.adrc.AdrcController`: ``reset``, ``step``, ``commit`` and
``disturbance``.

- :class:`PController`: ``u = kp*(reference - measured)``. Against a constant drift ``d`` it settles with
  the error ``d/kp`` (the vehicle stops where ``kp*error`` cancels the drift), which ADRC's observer removes.
- :class:`PidController`: ``u = kp*e + I - kd*dy/dt`` with ``I`` the integral term (in m/s) and the
  derivative taken on the measurement, so a reference step does not kick the command. Anti-windup by
  back-calculation with the command actually applied (``commit``):
  ``I += dt*(ki*e + (applied - unlimited)/tracking_time_s)``, so saturation from the limit, from repulsion or
  from a safety override all bleed the integral instead of winding it up.

Defaults, for the same PX4-like vehicle as the ADRC defaults (velocity lag 0.3 s): ``kp = 1.0 1/s`` (damping
ratio ~0.9 with the lag), PID ``kp = 1.0 1/s, ki = 0.2 1/s^2, kd = 0.1, tracking_time_s = 0.3 s`` (a 5 m step
settles to 0.1 m in ~5 s; a 1 m/s wind is rejected in ~10 s); limits 3 m/s horizontal, 1 m/s vertical.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarmctl.control.controller import Controller, ControllerSettings, check_params, check_states, limit
from swarmctl.settings import Gain, gain, speed

__all__ = ["PController", "PParams", "PidController", "PidParams"]


def add_extra(command: np.ndarray, extra: np.ndarray | None, n: int) -> np.ndarray:
    """The limited command plus a velocity asked on top of it (the repulsion), as a new array."""
    return command.copy() if extra is None else command + check_states(extra, n, "extra")


@dataclass(frozen=True)
class PParams(ControllerSettings):
    """Gain of the proportional controller (per axis or shared) and the output limits (m/s)."""

    kp: Gain = gain(1.0)
    u_max_xy: float = speed(3.0)
    u_max_z: float = speed(1.0)



@dataclass(frozen=True)
class PidParams(ControllerSettings):
    """Gains of the PID controller (per axis or shared), its anti-windup tracking time, the output limits."""

    kp: Gain = gain(1.0)
    ki: Gain = gain(0.2, zero=True)
    kd: Gain = gain(0.1, zero=True)
    u_max_xy: float = speed(3.0)
    u_max_z: float = speed(1.0)
    tracking_time_s: float = speed(0.3)
    """Back-calculation time constant: how fast the integral follows a saturated command."""

class PController(Controller):
    """``u = limit(kp*(reference - measured))`` for ``n`` vehicles x 3 axes; stateless."""

    def __init__(self, params: PParams, dt: float, n: int) -> None:
        self.params = check_params(params, PParams)
        super().__init__(dt, n)
        self._kp = params.axis("kp")
        self._u_max = params.u_max

    def reset(self, measured: np.ndarray, reference: np.ndarray | None = None) -> None:
        """Nothing to reset; checks the shapes."""
        check_states(measured, self.n, "measured")
        if reference is not None:
            check_states(reference, self.n, "reference")

    def _step(
        self, v: np.ndarray, y: np.ndarray, extra: np.ndarray | None, v_rate: np.ndarray | None, arranged: bool
    ) -> np.ndarray:
        ahead = 0.0 if v_rate is None else check_states(v_rate, self.n, "reference_rate")
        return add_extra(limit(self._kp * (v - y) + ahead, self._u_max), extra, self.n)

    def commit(self, applied: np.ndarray) -> None:
        """A P controller has no state the applied command could correct; checks the shape."""
        check_states(applied, self.n, "applied")

    @property
    def disturbance(self) -> np.ndarray:
        """(n, 3) zeros: a P controller estimates no disturbance."""
        return np.zeros((self.n, 3))


class PidController(Controller):
    """PID with derivative on measurement and back-calculation anti-windup, ``n`` vehicles x 3 axes.

    Per sample: ``u = step(reference, measured)``, then ``commit(applied)`` with the command actually sent.
    The integral is updated at the start of the next ``step`` from the previous error and committed command.
    """

    def __init__(self, params: PidParams, dt: float, n: int) -> None:
        self.params = check_params(params, PidParams)
        super().__init__(dt, n)
        self._kp = params.axis("kp")
        self._ki = params.axis("ki")
        self._kd = params.axis("kd")
        self._u_max = params.u_max
        self._integral = np.zeros((self.n, 3))
        self._last_error = np.zeros((self.n, 3))
        self._last_measured = np.zeros((self.n, 3))
        self._unlimited = np.zeros((self.n, 3))
        self._applied = np.zeros((self.n, 3))
        self._pending = False
        self._initialised = False

    def reset(self, measured: np.ndarray, reference: np.ndarray | None = None) -> None:
        """Zero the integral and start the derivative at the current measurement (no kick, no bump)."""
        y = check_states(measured, self.n, "measured")
        v = y if reference is None else check_states(reference, self.n, "reference")
        self._integral = np.zeros_like(y)
        self._last_measured = y.copy()
        self._last_error = v - y
        # The integral advances only once a step has produced an error and a command to account for.
        self._unlimited = np.zeros_like(y)
        self._applied = np.zeros_like(y)
        self._pending = False
        self._initialised = True

    def _step(
        self, v: np.ndarray, y: np.ndarray, extra: np.ndarray | None, v_rate: np.ndarray | None, arranged: bool
    ) -> np.ndarray:
        if not self._initialised:
            self.reset(y, v)
        dt = self.dt
        if self._pending:
            self._integral = self._integral + dt * (
                self._ki * self._last_error + (self._applied - self._unlimited) / self.params.tracking_time_s
            )
        error = v - y
        rate = (y - self._last_measured) / dt
        unlimited = self._kp * error + self._integral - self._kd * rate
        if v_rate is not None:
            unlimited = unlimited + check_states(v_rate, self.n, "reference_rate")
        command = limit(unlimited, self._u_max)
        self._last_error = error
        self._last_measured = y
        self._unlimited = unlimited
        self._applied = command
        self._pending = True
        return add_extra(command, extra, self.n)

    def commit(self, applied: np.ndarray) -> None:
        """Record the command actually sent; the back-calculation uses it at the next step."""
        self._applied = check_states(applied, self.n, "applied").copy()

    @property
    def integral(self) -> np.ndarray:
        """(n, 3) the integral term's contribution to the command (m/s)."""
        return self._integral.copy()

    @property
    def disturbance(self) -> np.ndarray:
        """(n, 3) the disturbance the integral term is cancelling: ``-integral``, comparable to ADRC's z2."""
        return -self._integral
