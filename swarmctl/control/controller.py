"""What the position controllers (ADRC, P, PID) share: their interface (:class:`Controller`), the base of their
parameters, the checks of their arguments (parameters, step, vehicle count, (N, 3) state arrays) and the per-axis
output limit of eq. 16."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import TypeVar

import numpy as np

from swarmctl.errors import ConfigError
from swarmctl.settings import axis_values, check_limits, ned_property

__all__ = [
    "Controller",
    "ControllerSettings",
    "all_finite",
    "check_count",
    "check_dt",
    "check_params",
    "check_states",
    "limit",
]

S = TypeVar("S", bound="ControllerSettings")


class ControllerSettings:
    """Base of a controller's parameter dataclass: gains by name as (3,) arrays, the output limits
    ``u_max_xy`` and ``u_max_z`` (m/s) as one (3,) array, and the fields' limits checked on construction
    (messages name the class: ``PidParams.kp must be ...``)."""

    u_max_xy: float
    u_max_z: float

    def __post_init__(self) -> None:
        check_limits(self, f"{type(self).__name__}.")

    def axis(self, name: str) -> np.ndarray:
        """The named gain as a (3,) array (north, east, down)."""
        return axis_values(getattr(self, name), name, type(self).__name__)

    u_max = ned_property("(3,) per-axis output limit (north, east, down).")


class Controller(ABC):
    """A position controller for ``n`` vehicles x 3 axes, stepping (n, 3) arrays: reference and measured position
    -> velocity command, at a fixed step ``dt``. Per sample: ``u = step(reference, measured)``, then
    ``commit(applied)`` with the command actually sent."""

    def __init__(self, dt: float, n: int) -> None:
        self.dt = check_dt(dt)
        self.n = check_count(n)

    @abstractmethod
    def reset(self, measured: np.ndarray, reference: np.ndarray | None = None) -> None: ...

    def step(
        self,
        reference: np.ndarray,
        measured: np.ndarray,
        extra: np.ndarray | None = None,
        reference_rate: np.ndarray | None = None,
        arranged: bool = True,
    ) -> np.ndarray:
        """One sample: the velocity command (n, 3), limited per axis (eq. 16).

        ``extra`` (n, 3), a velocity asked on top of the position control (the repulsion), is added after the
        limit (eq. 19); the law limits the sum. ``reference_rate`` (n, 3), a moving reference's velocity, is fed
        forward; None: a fixed reference. ``arranged``: the moving reference is an arranged transition (a plan)
        to be flown as it is; False: it only moves (a moving leader), and a controller that arranges its own
        transitions (ADRC's TD) still arranges any step of it."""
        v = check_states(reference, self.n, "reference")
        y = check_states(measured, self.n, "measured")
        return self._step(v, y, extra, reference_rate, arranged)

    @abstractmethod
    def _step(
        self, v: np.ndarray, y: np.ndarray, extra: np.ndarray | None, v_rate: np.ndarray | None, arranged: bool
    ) -> np.ndarray:
        """``step`` with ``reference`` and ``measured`` checked (``v``, ``y``); ``v_rate``: its ``reference_rate``."""

    @abstractmethod
    def commit(self, applied: np.ndarray) -> None: ...

    @property
    @abstractmethod
    def disturbance(self) -> np.ndarray: ...


def check_params(params: object, kind: type[S]) -> S:
    """``params`` if it is a ``kind``; ConfigError otherwise."""
    if not isinstance(params, kind):
        raise ConfigError(f"params must be {kind.__name__}, got {type(params).__name__}")
    return params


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
    if not all_finite(out):
        bad = np.flatnonzero(~np.isfinite(out).all(axis=1)).tolist()
        raise ConfigError(f"{name} must be finite; non-finite rows (vehicles): {bad[:10]}")
    return out


def all_finite(values: np.ndarray) -> bool:
    """No NaN or infinity in ``values`` (a float array). A finite sum has none: one reduction, the cheap test of
    every tick; only a sum that overflowed or is not finite is looked at element by element."""
    return math.isfinite(np.add.reduce(values, axis=None)) or bool(np.isfinite(values).all())


def limit(command: np.ndarray, u_max: np.ndarray) -> np.ndarray:
    """Eq. 16, per axis: ``u`` if ``|u| < u_max`` else ``u_max*sign(u)``."""
    limited: np.ndarray = np.minimum(np.maximum(command, -u_max), u_max)
    return limited
