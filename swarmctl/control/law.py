"""The formation control law of one tick: position controller + repulsion + limit (eq. 19, then eq. 16).

    v_rep     = repulsion_velocity(measured, ...)            eq. 17-18
    v_pos     = controller.step(desired, measured, v_rep)    ADRC (or P / PID) per axis, limited (eq. 16),
                                                             plus v_rep (eq. 19)
    command   = clip(v_pos, -u_max, u_max)                   the limit of eq. 16 on the sum
    command   = safety_layer.filter(command)                 planned avoidance only: every pair can still stop
    controller.commit(applied)                               the ESO learns what was actually applied

Committing the final command matters for ADRC: its observer then attributes the repulsion to the input, not
to the disturbance, and does not cancel it. The command really sent may differ again from the law's (a
geofence clamp, a non-finite command zeroed, zero velocity after a loop stall), so a caller that changes it
uses :meth:`FormationLaw.compute`, then :meth:`FormationLaw.commit` with what it sent; :meth:`FormationLaw.step`
is both at once. Inactive vehicles (landed, lost, held by the safety policy) get a
zero command but remain obstacles in the repulsion of the others.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from swarmctl.control.adrc import AdrcController, AdrcParams
from swarmctl.control.barrier import SafetyLayer
from swarmctl.control.baselines import PController, PidController, PidParams, PParams
from swarmctl.control.controller import Controller, check_states, limit
from swarmctl.control.repulsion import RepulsionParams, remove_approach, repulsion_velocity
from swarmctl.errors import ConfigError

__all__ = [
    "CONTROLLER_KINDS",
    "Controller",
    "ControllerParams",
    "FormationLaw",
    "LawOutput",
    "default_params",
    "make_controller",
]

CONTROLLER_KINDS = ("adrc", "p", "pid")

ControllerParams = AdrcParams | PParams | PidParams


_PARAMS: dict[str, type[ControllerParams]] = {"adrc": AdrcParams, "p": PParams, "pid": PidParams}
_CONTROLLERS: dict[str, Callable[..., Controller]] = {
    "adrc": AdrcController,
    "p": PController,
    "pid": PidController,
}


def _check_kind(kind: str) -> str:
    if kind not in CONTROLLER_KINDS:
        raise ConfigError(f"controller must be one of {', '.join(CONTROLLER_KINDS)}, got {kind!r}")
    return kind


def default_params(kind: str) -> ControllerParams:
    """The documented default parameters of a controller kind."""
    return _PARAMS[_check_kind(kind)]()


def make_controller(kind: str, params: ControllerParams | None, dt: float, n: int) -> Controller:
    """A controller of ``kind`` for ``n`` vehicles at step ``dt``; ``params`` None means the defaults."""
    kind = _check_kind(kind)
    if params is None:
        params = default_params(kind)
    if not isinstance(params, _PARAMS[kind]):
        raise ConfigError(f"controller {kind!r} needs {_PARAMS[kind].__name__}, got {type(params).__name__}")
    return _CONTROLLERS[kind](params, dt, n)


@dataclass(frozen=True)
class LawOutput:
    """What one tick of the law produced, all (N, 3) m/s."""

    command: np.ndarray
    """The velocity command to send (after repulsion, limit and the inactive mask)."""
    position_command: np.ndarray
    """The position controller's own output, v_pos."""
    repulsion: np.ndarray
    """The repulsive velocity, v_repulsion."""
    disturbance: np.ndarray
    """The controller's estimate of the disturbance (ADRC: z2; PID: -integral; P: zeros)."""


class FormationLaw:
    """Eq. 19 + eq. 16 over all vehicles at once; one ``step`` per tick from one snapshot of positions."""

    def __init__(
        self,
        controller: Controller,
        repulsion: RepulsionParams,
        u_max: np.ndarray,
        safety_layer: SafetyLayer | None = None,
    ) -> None:
        if not isinstance(repulsion, RepulsionParams):
            raise ConfigError(f"repulsion must be RepulsionParams, got {type(repulsion).__name__}")
        limit = np.asarray(u_max, dtype=float)
        if limit.shape not in ((3,), ()) or not (np.isfinite(limit).all() and (limit > 0).all()):
            raise ConfigError(
                f"u_max must be one or three finite speeds > 0 (north, east, down), got {u_max!r}"
            )
        self.controller = controller
        self.repulsion = repulsion
        self.u_max = np.broadcast_to(limit, (3,)).copy()
        self.safety_layer = safety_layer
        """The reactive safety layer after the limit (``avoidance: planned``); None: the paper's law."""
        self.repulsion_cap_m: float | None = None
        """If set, eq. 17 acts within at most this distance (``avoidance: planned`` fits it to the formation, so
        that neighbours in a formation tighter than the safe distance are not pushed off their slots)."""

    def step(self, desired: np.ndarray, measured: np.ndarray, **inputs: Any) -> LawOutput:
        """One tick: desired slot positions and measured positions (N, 3) -> :class:`LawOutput`, committed.

        ``inputs``: :meth:`compute`'s other arguments (``active``, ``velocities``, ``desired_rate``,
        ``rate_arranged``), by name."""
        out = self.compute(desired, measured, **inputs)
        self.commit(out.command)
        return out

    def commit(self, applied: np.ndarray) -> None:
        """Tell the controller the command really sent this tick (its observer's input for the next one)."""
        self.controller.commit(np.asarray(applied, dtype=float))
        if self.safety_layer is not None:
            self.safety_layer.commit(np.asarray(applied, dtype=float))

    def reset(self, measured: np.ndarray, velocities: np.ndarray | None = None) -> None:
        """Start the controller (and the safety layer's model of PX4's loop) at the vehicles' current state."""
        self.controller.reset(measured)
        if self.safety_layer is not None:
            self.safety_layer.reset(velocities)

    def compute(
        self,
        desired: np.ndarray,
        measured: np.ndarray,
        active: np.ndarray | None = None,
        velocities: np.ndarray | None = None,
        desired_rate: np.ndarray | None = None,
        rate_arranged: bool = True,
    ) -> LawOutput:
        """One tick without committing: the caller sends a command (this one, or a safe change of it) and then
        calls :meth:`commit` with what it sent, before the next ``compute``. ``velocities`` (N, 3), the measured
        ones, feed the safety layer (the obstacles' motion, and its estimate of PX4's loop). ``desired_rate`` (N, 3):
        the velocity of a planned, moving ``desired`` (``avoidance: planned``), or, with ``rate_arranged`` False, of
        slots that only move with the leader; None for slots that step or stand."""
        measured = np.asarray(measured, dtype=float)
        if measured.ndim != 2:
            raise ConfigError(f"measured must have shape (N, 3), got {measured.shape}")
        n = measured.shape[0]
        measured = check_states(measured, n, "measured")
        mask = None
        if active is not None:
            mask = np.asarray(active, dtype=bool)
            if mask.shape != (n,):
                raise ConfigError(f"active must have shape ({n},), got {mask.shape}")
        # Eq. 17 at where the vehicles will be when this command acts (a controller that models PX4's delay and
        # lag predicts it; the others, and the paper's ADRC, give the measured positions): computed at the
        # measured positions, the push came a delay late on real PX4 and pairs under repulsion swung into each
        # other. Vehicles out of the loop (lost, landed, held) stay obstacles where the caller says they are.
        predict = getattr(self.controller, "predict", None)
        at = measured
        if predict is not None:
            at = predict(measured) if mask is None else np.where(mask[:, None], predict(measured), measured)
        repulsion = self.repulsion
        if self.repulsion_cap_m is not None and self.repulsion_cap_m < repulsion.safe_distance_m:
            repulsion = replace(repulsion, safe_distance_m=self.repulsion_cap_m)
        v_rep = repulsion_velocity(at, repulsion, mask)
        # The controller adds the repulsion after its own limit (eq. 19 on eq. 16), the law limits the sum.
        total = self.controller.step(desired, measured, v_rep, desired_rate, rate_arranged)
        v_pos = total - getattr(self.controller, "added_extra", v_rep)
        command = limit(total, self.u_max)
        if self.repulsion.enabled and self.repulsion.approach_filter:
            command = remove_approach(measured, command, self.repulsion.safe_distance_m)
        if self.safety_layer is not None:
            # After the limit and at the predicted positions: the command is what will be sent, the positions
            # where the vehicles are when PX4 acts on it. The observer is then committed this command.
            # The drift each vehicle flies on top of what PX4's loop makes of its setpoint (wind, gusts, PX4's
            # estimate wandering) is the controller's disturbance estimate: telemetry's velocity does not show it.
            command = self.safety_layer.filter(
                at, command, self.u_max, velocities=velocities, drift=self.controller.disturbance, active=mask,
                obstacle_velocities=velocities,
            )
        if mask is not None:
            command[~mask] = 0.0
        return LawOutput(
            command=command,
            position_command=v_pos,
            repulsion=v_rep,
            disturbance=self.controller.disturbance,
        )
