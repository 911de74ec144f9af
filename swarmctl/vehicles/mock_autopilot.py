"""What the mock autopilots decide in each physics step, for every vehicle, compiled with numba.

Each function takes the mock swarm's arrays (one row per vehicle) and updates them in place: the velocity
setpoint each vehicle's mode hands PX4's velocity loop (offboard, hold, takeoff, land, a dead autopilot) with the
mode changes that decides (offboard loss, takeoff altitude reached), and after the physics the land detector,
auto-disarm and the battery. Written per vehicle, one compiled call per physics step: the same decisions the
masked array form made, without its dozen small numpy operations per step.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np

from swarmctl.vehicles.base import FlightMode
from swarmctl.vehicles.mock_link import MODE

__all__ = ["HOLD_GAIN", "after_physics", "stopping_point", "velocity_setpoints"]

HOLD_GAIN = 1.0
"""1/s: PX4-like position hold, a gentle P loop on position."""
_LAND_SPEED = 0.7  # MPC_LAND_SPEED
_ALT_REACHED_M = 0.15
_TOUCHDOWN_CONFIRM_S = 0.5
"""The land detector's wait before PX4 disarms on the ground."""

_OFFBOARD, _TAKEOFF, _LAND, _HOLD = (MODE[m] for m in (FlightMode.OFFBOARD, FlightMode.TAKEOFF, FlightMode.LAND,
                                                       FlightMode.HOLD))


def _stopping_point_python(
    out: np.ndarray, position: np.ndarray, velocity: np.ndarray, accel_xy: float, accel_up: float,
    accel_down: float,
) -> None:
    """Where a vehicle comes to rest braking at the acceleration limit, into ``out`` (3,): PX4 holds there, not
    where it was when the hold began (it does not fly back)."""
    speed_xy = math.hypot(velocity[0], velocity[1])
    for a in range(2):
        out[a] = position[a] + velocity[a] * speed_xy / (2.0 * accel_xy)
    brake = accel_up if velocity[2] > 0 else accel_down
    out[2] = position[2] + velocity[2] * abs(velocity[2]) / (2.0 * brake)


# Each compiled when imported, for these types only (see control/dynamics.py): nothing compiles in flight.
stopping_point: Callable[..., None] = numba.njit("void(f8[:], f8[:], f8[:], f8, f8, f8)", cache=True)(
    _stopping_point_python
)


def _velocity_setpoints_python(
    t: float, position: np.ndarray, velocity: np.ndarray, mode: np.ndarray, armed: np.ndarray,
    killed: np.ndarray, last_setpoint_at: np.ndarray, setpoint: np.ndarray, hold_point: np.ndarray,
    offboard_failsafe: np.ndarray, loss_timeout_s: float, loss_mode: int, accel_xy: float, accel_up: float,
    accel_down: float, max_speed_down: float, takeoff_speed: float, out: np.ndarray, lost_rows: np.ndarray,
) -> int:
    """What PX4's controllers ask of the velocity loop in each vehicle's mode, into ``out`` (N, 3), and the
    mode changes that decides: offboard loss (the stopping point becomes the hold point), takeoff altitude
    reached (hold). Returns how many vehicles lost offboard in this step; their rows are the first ones of
    ``lost_rows`` (N,)."""
    lost = 0
    for k in range(position.shape[0]):
        flying = armed[k] and not killed[k]
        offboard = flying and mode[k] == _OFFBOARD
        if offboard and t - last_setpoint_at[k] > loss_timeout_s:
            offboard_failsafe[k] = True
            lost_rows[lost] = k
            lost += 1
            stopping_point(hold_point[k], position[k], velocity[k], accel_xy, accel_up, accel_down)
            mode[k] = loss_mode
            offboard = False
        for a in range(3):
            out[k, a] = setpoint[k, a] if offboard else HOLD_GAIN * (hold_point[k, a] - position[k, a])
        if flying and mode[k] == _TAKEOFF:
            climb = hold_point[k, 2] - position[k, 2]
            out[k, 2] = max(-takeoff_speed, min(takeoff_speed, 1.5 * climb))
            if abs(climb) < _ALT_REACHED_M:
                mode[k] = _HOLD
        if flying and mode[k] == _LAND:
            out[k, 2] = _LAND_SPEED
        if not flying:
            for a in range(3):
                out[k, a] = 0.0
        if killed[k]:
            # a dead autopilot: the airframe comes down (at the descent limit, a kind stand-in for a fall)
            out[k, 0] = 0.0
            out[k, 1] = 0.0
            out[k, 2] = max_speed_down
    return lost


velocity_setpoints: Callable[..., int] = numba.njit(
    "intp(f8, f8[:, :], f8[:, :], i1[:], b1[:], b1[:], f8[:], f8[:, :], f8[:, :], b1[:], f8, intp, f8, f8, f8, f8, "
    "f8, f8[:, :], intp[:])",
    cache=True,
)(_velocity_setpoints_python)


def _after_physics_python(
    t: float, on_ground: np.ndarray, mode: np.ndarray, armed: np.ndarray, killed: np.ndarray,
    touchdown_at: np.ndarray, battery_pct: np.ndarray, drain_pct: float,
) -> None:
    """After a physics step: a dead vehicle on the ground disarms; a landing one disarms (and holds) once the
    land detector has seen it down for a while; every armed vehicle drains its battery by ``drain_pct``."""
    for k in range(on_ground.shape[0]):
        if killed[k] and on_ground[k]:
            armed[k] = False
        if armed[k] and mode[k] == _LAND and on_ground[k]:
            if math.isnan(touchdown_at[k]):
                touchdown_at[k] = t
            elif t - touchdown_at[k] >= _TOUCHDOWN_CONFIRM_S:
                armed[k] = False
                mode[k] = _HOLD
        if armed[k]:
            battery_pct[k] = max(battery_pct[k] - drain_pct, 0.0)


after_physics: Callable[..., None] = numba.njit("void(f8, b1[:], i1[:], b1[:], b1[:], f8[:], f8[:], f8)", cache=True)(
    _after_physics_python
)
