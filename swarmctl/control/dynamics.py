"""A PX4-like model of multicopters in velocity offboard control, vectorised over vehicles.

The controller assumes the particle model x' = v of the paper (eq. 1). What we simulate is what PX4 really
does with a velocity setpoint (PX4 main, ``mc_pos_control``'s ``PositionControl::_velocityControl``), on the
airframe PX4's SIH simulator flies:

- the setpoint is clipped like PX4 does (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN) and takes
  ``setpoint_delay_s`` to act (link, estimator and scheduling delay);
- PX4's velocity PID turns the velocity error into an acceleration setpoint,
  ``a_sp = P*(v_sp - v) + I - D*dv/dt`` with MPC_XY_VEL_{P,I,D}_ACC horizontally and MPC_Z_VEL_{P,I,D}_ACC
  vertically (D on the measured acceleration, low-passed like MPC_VELD_LP), and the horizontal part limited by
  the tilt (MPC_TILTMAX_AIR: ``|a_xy| <= g*tan(tilt)``), with PX4's tracking anti-windup of the integral;
- the attitude loop reaches the horizontal acceleration with a first-order lag ``attitude_tau_s``, the
  collective thrust the vertical one with ``thrust_tau_s``;
- the airframe has linear drag, ``dv/dt = a - drag*v`` (SIH: SIH_KDV / SIH_MASS): against it, P alone holds
  only P/(P + drag) of a setpoint (0.64 at PX4's defaults), and the integral closes the rest over seconds.

Fitted to PX4's recorded answer to offboard velocity steps and a chirp
(``python -m swarmctl.study.fidelity``): with PX4's default gains, the fit gives drag 0.91 1/s horizontally
and 1.3 1/s vertically, an attitude lag of 0.17 s and 0.06 s of delay; the model then replays the recording
within about 0.07 m/s RMS.

In modes other than offboard (takeoff, hold, land) the simulated autopilots feed this same loop their own
velocity setpoints; ``max_accel_*`` (MPC_ACC_HOR, MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX) are what those modes
brake with.

Wind enters as the drift velocity the vehicle's own velocity loop does not reject (constant plus
Ornstein-Uhlenbeck gusts plus injected gust events): exactly the "total disturbance" f(t) of eq. 3 that ADRC's
observer has to estimate.

Frame: NED (x north, y east, z down), metres; the ground is z = ground_z (per vehicle, default 0).
Pure: numpy, and numba to compile the velocity loop; the only randomness is the Generator passed in (seeded), time only advances through ``dt``.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numba
import numpy as np

from swarmctl.errors import ConfigError
from swarmctl.settings import check_limits, limited, ned_property, non_negative, parse_assignments, positive

__all__ = ["GRAVITY", "MODEL_FIELDS", "PX4_PARAM_FIELDS", "PX4_SITL_ESTIMATOR", "DynamicsParams", "PointMassDynamics", "WindParams"]


GRAVITY = 9.80665
"""Standard gravity (m/s^2), PX4's CONSTANTS_ONE_G."""

_SUBSTEP_S = 0.005
"""The velocity loop is integrated in steps of at most this (PX4's controller runs at 50-250 Hz)."""

PX4_SITL_ESTIMATOR = {"estimator_drift_std_mps": 0.2, "estimator_drift_tau_s": 3.0}
"""The velocity-estimate error of real PX4 SITL (SIH), measured from the recorded step response: its position
moves away from the integral of its own reported velocity at about 0.2 m/s (std), correlated over seconds."""

PX4_PARAM_FIELDS = {
    "MPC_XY_VEL_P_ACC": "vel_p_xy",
    "MPC_XY_VEL_I_ACC": "vel_i_xy",
    "MPC_XY_VEL_D_ACC": "vel_d_xy",
    "MPC_Z_VEL_P_ACC": "vel_p_z",
    "MPC_Z_VEL_I_ACC": "vel_i_z",
    "MPC_Z_VEL_D_ACC": "vel_d_z",
    "MPC_TILTMAX_AIR": "tilt_max_deg",
    "MPC_XY_VEL_MAX": "max_speed_xy",
    "MPC_Z_VEL_MAX_UP": "max_speed_up",
    "MPC_Z_VEL_MAX_DN": "max_speed_down",
    "MPC_ACC_HOR": "max_accel_xy",
    "MPC_ACC_UP_MAX": "max_accel_up",
    "MPC_ACC_DOWN_MAX": "max_accel_down",
}
"""PX4 parameters that are fields of :class:`DynamicsParams` (``DynamicsParams.with_px4_params``)."""

MODEL_FIELDS = ("drag_xy", "drag_z", "attitude_tau_s", "thrust_tau_s", "setpoint_delay_s")
"""The fields of :class:`DynamicsParams` that are the airframe's and the link's, not PX4 parameters: what
``python -m swarmctl.study.fidelity --fit`` fits to a recording, and ``swarmctl sim --model`` flies
(``DynamicsParams.with_model``)."""


def model_option(items: Sequence[str]) -> dict[str, float]:
    """The ``--model NAME=VALUE`` items of a command line as :data:`MODEL_FIELDS`, checked against their
    limits: a ConfigError naming the item, the unknown field or the limit, before anything flies."""
    values = parse_assignments(items, "--model")
    try:
        DynamicsParams().with_model(values)
    except ConfigError as exc:
        raise ConfigError(f"--model: {str(exc).removeprefix('DynamicsParams.')}") from None
    return values


@dataclass(frozen=True)
class DynamicsParams:
    """PX4's velocity loop and the airframe it flies. PX4 fields have PX4's names (see ``PX4_PARAM_FIELDS``)
    and PX4 main's multicopter defaults; the airframe fields are fitted to PX4's SIH quadrotor."""

    vel_p_xy: float = positive(1.8)  # MPC_XY_VEL_P_ACC
    vel_i_xy: float = non_negative(0.4)  # MPC_XY_VEL_I_ACC
    vel_d_xy: float = non_negative(0.2)  # MPC_XY_VEL_D_ACC
    vel_p_z: float = positive(4.0)  # MPC_Z_VEL_P_ACC
    vel_i_z: float = non_negative(2.0)  # MPC_Z_VEL_I_ACC
    vel_d_z: float = non_negative(0.0)  # MPC_Z_VEL_D_ACC
    tilt_max_deg: float = limited(  # MPC_TILTMAX_AIR
        45.0, 0.0, 90.0, low_open=True, high_open=True, rule="between 0 and 90 degrees"
    )
    drag_xy: float = non_negative(0.91)
    """Airframe: linear drag per unit mass (1/s) horizontally (SIH_KDV/SIH_MASS, fitted)."""
    drag_z: float = non_negative(1.3)
    """Airframe: linear drag per unit mass (1/s) vertically (fitted)."""
    attitude_tau_s: float = positive(0.17)
    """Time constant of the attitude loop reaching a horizontal acceleration setpoint (fitted)."""
    thrust_tau_s: float = positive(0.01)
    """Time constant of the collective thrust reaching a vertical acceleration setpoint (fitted)."""
    setpoint_delay_s: float = non_negative(0.06)
    """Delay from a setpoint being sent to PX4 acting on it, estimator and link included (fitted)."""
    max_speed_xy: float = positive(12.0)  # MPC_XY_VEL_MAX
    max_speed_up: float = positive(3.0)  # MPC_Z_VEL_MAX_UP
    max_speed_down: float = positive(1.5)  # MPC_Z_VEL_MAX_DN
    max_accel_xy: float = positive(3.0)  # MPC_ACC_HOR (auto modes: braking into a hold)
    max_accel_up: float = positive(4.0)  # MPC_ACC_UP_MAX
    max_accel_down: float = positive(3.0)  # MPC_ACC_DOWN_MAX
    position_noise_std_m: float = non_negative(0.0)
    """Standard deviation of the position measurement noise (per axis)."""
    velocity_noise_std_mps: float = non_negative(0.0)
    estimator_drift_std_mps: float = non_negative(0.0)
    """Error of PX4's velocity estimate (stationary std per horizontal axis; vertical 0.75 of it): PX4 flies
    its estimate, so the vehicle drifts by this much while reporting the velocity it was asked for. Real PX4
    SITL (SIH) shows about 0.2 m/s with a correlation time of about 3 s (``PX4_SITL_ESTIMATOR``)."""
    estimator_drift_tau_s: float = positive(3.0)
    """Correlation time of the estimator's velocity error (s)."""

    def __post_init__(self) -> None:
        check_limits(self, "DynamicsParams.")

    def with_px4_params(self, params: Mapping[str, float]) -> DynamicsParams:
        """A copy with the fields named by PX4 parameters (``PX4_PARAM_FIELDS``) set; others are ignored."""
        changes = {PX4_PARAM_FIELDS[name]: float(value) for name, value in params.items() if name in PX4_PARAM_FIELDS}
        return replace(self, **changes)

    def with_model(self, values: Mapping[str, float]) -> DynamicsParams:
        """A copy with the :data:`MODEL_FIELDS` named in ``values`` set; a ConfigError names an unknown field
        or a value its limit does not allow."""
        unknown = [name for name in values if name not in MODEL_FIELDS]
        if unknown:
            raise ConfigError(f"unknown model field {unknown[0]!r} (allowed: {', '.join(MODEL_FIELDS)})")
        return replace(self, **{name: float(value) for name, value in values.items()})

    vel_p = ned_property("(3,) velocity P gains (north, east, down).")
    vel_i = ned_property("(3,) velocity I gains (north, east, down).")
    vel_d = ned_property("(3,) velocity D gains (north, east, down).")
    drag = ned_property("(3,) linear drag per unit mass (1/s; north, east, down).")


@dataclass(frozen=True)
class WindParams:
    """Wind as an unrejected drift velocity: constant part plus Ornstein-Uhlenbeck gusts (NED, m/s)."""

    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std: float = non_negative(0.0)
    """Stationary standard deviation of the gust process per horizontal axis (vertical gets a quarter)."""
    gust_tau_s: float = positive(2.0)
    """Correlation time of the gusts."""

    def __post_init__(self) -> None:
        if len(self.mean) != 3 or not all(np.isfinite(self.mean)):
            raise ConfigError(f"WindParams.mean must be three finite numbers (north, east, down), got {self.mean!r}")
        check_limits(self, "WindParams.", plain=True)


@dataclass(frozen=True)
class _LoopConstants:
    """The velocity loop's constants for one :class:`DynamicsParams` and physics step ``dt``, computed once."""

    params: DynamicsParams
    dt: float
    substeps: int
    h: float
    """The substep (s): ``dt`` split into steps of at most ``_SUBSTEP_S``."""
    p: np.ndarray
    i: np.ndarray
    d: np.ndarray
    drag: np.ndarray
    lag: np.ndarray
    """Per substep, the fraction of the way the attitude (horizontal) and thrust (vertical) go to their setpoint."""
    a_max: float
    """The horizontal acceleration the tilt limit allows."""
    d_lag: float
    """Per substep, the D term's low-pass (MPC_VELD_LP, 5 Hz)."""
    wind: WindParams
    mean_wind: np.ndarray
    """(3,) the wind's constant part."""
    drift: _OrnsteinUhlenbeck
    """The estimator's velocity error over one step ``dt``."""
    gust: _OrnsteinUhlenbeck
    """The wind's gusts over one step ``dt``."""

    @classmethod
    def of(cls, params: DynamicsParams, wind: WindParams, dt: float) -> _LoopConstants:
        substeps = max(1, math.ceil(dt / _SUBSTEP_S - 1e-9))
        h = dt / substeps
        tau = np.array([params.attitude_tau_s, params.attitude_tau_s, params.thrust_tau_s])
        drift = _OrnsteinUhlenbeck.of(params.estimator_drift_std_mps, params.estimator_drift_tau_s, 0.75, dt)
        gust = _OrnsteinUhlenbeck.of(wind.gust_std, wind.gust_tau_s, 0.25, dt)
        return cls(params, dt, substeps, h, params.vel_p, params.vel_i, params.vel_d, params.drag,
                   -np.expm1(-h / tau), GRAVITY * math.tan(math.radians(params.tilt_max_deg)),
                   float(-np.expm1(-h * 2.0 * np.pi * 5.0)), wind, np.asarray(wind.mean, dtype=float), drift, gust)


@dataclass(frozen=True)
class _OrnsteinUhlenbeck:
    """The exact step ``x = x*decay + normal*axis_std*spread`` of a process with stationary std ``axis_std`` per
    axis (NED), or nothing when its std is 0."""

    active: bool
    decay: float
    axis_std: np.ndarray
    spread: float

    @classmethod
    def of(cls, std: float, tau_s: float, vertical: float, dt: float) -> _OrnsteinUhlenbeck:
        decay = float(np.exp(-dt / tau_s))
        return cls(std > 0.0, decay, std * np.array([1.0, 1.0, vertical]), float(np.sqrt(1.0 - decay * decay)))

    def step(self, value: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        noise = rng.standard_normal(value.shape) * self.axis_std * self.spread
        stepped: np.ndarray = value * self.decay + noise
        return stepped


def _velocity_loop_python(
    position: np.ndarray, velocity: np.ndarray, integral: np.ndarray, acceleration: np.ndarray,
    accel_filtered: np.ndarray, ground_z: np.ndarray, targets: np.ndarray, drift: np.ndarray,
    gain_p: np.ndarray, gain_i: np.ndarray, gain_d: np.ndarray, drag: np.ndarray, lag: np.ndarray,
    a_max: float, d_lag: float, h: float,
) -> None:
    """PX4's velocity loop and the airframe for ``len(targets)`` substeps of ``h`` seconds, in place.

    Per vehicle and substep: the PID's acceleration setpoint, the tilt limit with PX4's tracking anti-windup,
    the attitude and thrust lags, drag, the drift (only while airborne) and the ground. Scalar loops for numba:
    one compiled call per physics step instead of ~40 small numpy operations per substep, with the arithmetic in
    the order of the numpy form it replaced (a recorded flight replays to 1e-9 m: tests/vehicles)."""
    n = position.shape[0]
    accel_sp = np.empty(3)
    error = np.empty(3)
    anti_windup = 2.0 / gain_p[0]
    for s in range(targets.shape[0]):
        for k in range(n):
            for a in range(3):
                error[a] = targets[s, k, a] - velocity[k, a]
                accel_sp[a] = gain_p[a] * error[a] + integral[k, a] - gain_d[a] * accel_filtered[k, a]
            scale = min(1.0, a_max / max(math.hypot(accel_sp[0], accel_sp[1]), 1e-12))
            airborne = not position[k, 2] >= ground_z[k] - 0.05
            for a in range(3):
                produced = accel_sp[a]
                if a < 2:
                    produced = accel_sp[a] * scale
                    error[a] -= anti_windup * (accel_sp[a] - produced)
                integral[k, a] += gain_i[a] * error[a] * h
                if a == 2:
                    integral[k, 2] = min(max(integral[k, 2], -GRAVITY), GRAVITY)
                acceleration[k, a] += (produced - acceleration[k, a]) * lag[a]
                before = velocity[k, a]
                velocity[k, a] = before + (acceleration[k, a] - drag[a] * before) * h
                # PX4's D term acts on the measured acceleration, low-passed (MPC_VELD_LP, 5 Hz).
                accel_filtered[k, a] += ((velocity[k, a] - before) / h - accel_filtered[k, a]) * d_lag
                position[k, a] = position[k, a] + (velocity[k, a] + (drift[k, a] if airborne else 0.0)) * h
            # The ground stops a descent; a vehicle resting on it does not slide, and PX4 resets its loop there.
            if position[k, 2] >= ground_z[k]:
                position[k, 2] = ground_z[k]
                if targets[s, k, 2] >= 0.0:
                    for a in range(3):
                        velocity[k, a] = 0.0
                        integral[k, a] = 0.0
                        acceleration[k, a] = 0.0
                        accel_filtered[k, a] = 0.0
                velocity[k, 2] = min(velocity[k, 2], 0.0)


# Compiled when imported, for these types only (from the on-disk cache after the first time): nothing compiles
# in flight, where a compile would stall a real-time loop for a second.
_velocity_loop: Callable[..., None] = numba.njit(
    "void(f8[:, :], f8[:, :], f8[:, :], f8[:, :], f8[:, :], f8[:], f8[:, :, :], f8[:, :], f8[:], f8[:], f8[:], "
    "f8[:], f8[:], f8, f8, f8)",
    cache=True,
)(_velocity_loop_python)


def _limit_setpoint_python(sp: np.ndarray, max_xy: float, max_up: float, max_down: float) -> None:
    """PX4's setpoint limits, in place on (N, 3): the horizontal norm, then the climb and descent speeds. PX4
    ignores non-finite setpoint fields: they become 0, so nothing integrates NaN."""
    for k in range(sp.shape[0]):
        for a in range(3):
            if not math.isfinite(sp[k, a]):
                sp[k, a] = 0.0
        scale = min(1.0, max_xy / max(math.hypot(sp[k, 0], sp[k, 1]), 1e-12))
        sp[k, 0] *= scale
        sp[k, 1] *= scale
        sp[k, 2] = min(max(sp[k, 2], -max_up), max_down)


_limit_setpoint: Callable[..., None] = numba.njit("void(f8[:, :], f8, f8, f8)", cache=True)(_limit_setpoint_python)


@dataclass
class PointMassDynamics:
    """State and step of N simulated vehicles. All vehicles step together from one snapshot.

    ``step(velocity_setpoint, dt)`` advances every vehicle by ``dt``; ``measure()`` returns noisy position and
    velocity samples. PX4's velocity loop and the airframe are described in the module docstring. A vehicle on the ground (``z >= ground_z``) is not moved by wind and cannot sink below it.
    """

    position: np.ndarray
    params: DynamicsParams = field(default_factory=DynamicsParams)
    wind: WindParams = field(default_factory=WindParams)
    rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    velocity: np.ndarray = field(init=False)
    ground_z: np.ndarray = field(init=False)
    gust: np.ndarray = field(init=False)
    """Current value of the gust process, (N, 3)."""
    extra_disturbance: np.ndarray = field(init=False)
    """Injected disturbance velocity (fault injection: a gust event), (N, 3); added to the wind."""
    integral: np.ndarray = field(init=False)
    """PX4's velocity-loop integral (an acceleration, m/s^2), (N, 3)."""
    acceleration: np.ndarray = field(init=False)
    """The acceleration the attitude loop produces now (before drag), (N, 3)."""
    estimator_drift: np.ndarray = field(init=False)
    """The velocity each vehicle flies that its estimate does not show (N, 3)."""
    _accel_filtered: np.ndarray = field(init=False, repr=False)
    _pending: deque[tuple[float, np.ndarray]] = field(init=False, repr=False)
    _time: float = field(init=False, repr=False, default=0.0)
    _acting: np.ndarray = field(init=False, repr=False)
    _loop: _LoopConstants | None = field(init=False, repr=False, default=None)

    def __post_init__(self) -> None:
        self.position = np.array(self.position, dtype=float, copy=True)
        if self.position.ndim != 2 or self.position.shape[1] != 3:
            raise ConfigError(f"position must have shape (N, 3), got {self.position.shape}")
        n = self.position.shape[0]
        self.velocity = np.zeros((n, 3))
        # A vehicle starting above z = 0 has its ground at 0; one starting below it stands on its own ground.
        self.ground_z = np.maximum(self.position[:, 2], 0.0)
        self.gust = np.zeros((n, 3))
        self.extra_disturbance = np.zeros((n, 3))
        self.integral = np.zeros((n, 3))
        self.acceleration = np.zeros((n, 3))
        self._accel_filtered = np.zeros((n, 3))
        self.estimator_drift = np.zeros((n, 3))
        self._pending = deque()
        self._acting = np.zeros((n, 3))

    @property
    def n(self) -> int:
        return int(self.position.shape[0])

    @property
    def on_ground(self) -> np.ndarray:
        """Boolean (N,): vehicles resting on the ground (within 5 cm of it)."""
        return self.position[:, 2] >= self.ground_z - 0.05

    def disturbance(self) -> np.ndarray:
        """The drift velocity acting on each vehicle now (wind + gusts + injected), (N, 3)."""
        return self._drift(np.asarray(self.wind.mean, dtype=float), gusts=True, estimator=False)

    def _drift(self, mean_wind: np.ndarray, gusts: bool, estimator: bool) -> np.ndarray:
        """The wind and the injected disturbance, plus the gusts and the estimator's error where asked (a step
        adds only those that act)."""
        drift: np.ndarray = mean_wind + self.extra_disturbance
        if gusts:
            drift = drift + self.gust
        if estimator:
            drift = drift + self.estimator_drift
        return drift

    def limit_setpoint(self, velocity_setpoint: np.ndarray) -> np.ndarray:
        """Clip a velocity setpoint like PX4 does: horizontal norm, then up/down speed separately."""
        p = self.params
        sp = np.array(velocity_setpoint, dtype=float, copy=True)
        _limit_setpoint(sp, p.max_speed_xy, p.max_speed_up, p.max_speed_down)
        return sp

    def step(self, velocity_setpoint: np.ndarray, dt: float) -> None:
        """Advance all vehicles by ``dt`` seconds under the given NED velocity setpoints, (N, 3)."""
        if not dt > 0:
            raise ConfigError(f"dt must be > 0, got {dt!r}")
        shape = np.shape(velocity_setpoint)
        if shape != self.position.shape:
            raise ConfigError(f"velocity_setpoint must have shape ({self.n}, 3), got {shape}")
        self._pending.append((self._time, self.limit_setpoint(velocity_setpoint)))
        loop = self._loop_for(dt)
        self._step_gusts(loop)
        targets = np.empty((loop.substeps, *shape))
        pending, delay = self._pending, self.params.setpoint_delay_s
        for k in range(loop.substeps):
            # The setpoint PX4 acts on then: the newest one sent at least setpoint_delay_s before.
            due = self._time + k * loop.h - delay + 1e-9
            while pending and pending[0][0] <= due:
                self._acting = pending.popleft()[1]
            targets[k] = self._acting
        # New position and velocity arrays, as before: a caller may hold the old ones as a snapshot.
        self.position = self.position.copy()
        self.velocity = self.velocity.copy()
        _velocity_loop(
            self.position, self.velocity, self.integral, self.acceleration, self._accel_filtered, self.ground_z,
            targets, self._drift(loop.mean_wind, loop.gust.active, loop.drift.active), loop.p, loop.i, loop.d, loop.drag, loop.lag,
            loop.a_max, loop.d_lag, loop.h,
        )
        self._time += dt

    def _loop_for(self, dt: float) -> _LoopConstants:
        loop = self._loop
        if loop is None or loop.params is not self.params or loop.wind is not self.wind or loop.dt != dt:
            loop = self._loop = _LoopConstants.of(self.params, self.wind, dt)
        return loop

    def _step_gusts(self, loop: _LoopConstants) -> None:
        """The estimator's error, then the gusts, one step on (in this order: the random stream is seeded)."""
        if loop.drift.active:
            self.estimator_drift = loop.drift.step(self.estimator_drift, self.rng)
        if loop.gust.active:
            self.gust = loop.gust.step(self.gust, self.rng)

    def measure(self) -> tuple[np.ndarray, np.ndarray]:
        """A noisy (position, velocity) sample of every vehicle, each (N, 3)."""
        p = self.params
        pos = self.position.copy()
        vel = self.velocity.copy()
        if p.position_noise_std_m > 0:
            pos += self.rng.standard_normal(pos.shape) * p.position_noise_std_m
        if p.velocity_noise_std_mps > 0:
            vel += self.rng.standard_normal(vel.shape) * p.velocity_noise_std_mps
        return pos, vel
