"""A PX4-like point-mass model of quadrotors in velocity offboard control, vectorised over vehicles.

The controller assumes the particle model x' = v of the paper (eq. 1). What we simulate is closer to a PX4
multicopter flying velocity setpoints: the commanded velocity is limited like PX4's position controller does
(MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN), tracked with a first-order lag, and the change of velocity
is limited in acceleration (MPC_ACC_HOR, MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX). Wind enters as the drift velocity the
vehicle's own velocity loop does not reject (constant plus Ornstein-Uhlenbeck gusts plus injected gust events):
exactly the "total disturbance" f(t) of eq. 3 that ADRC's observer has to estimate.

Frame: NED (x north, y east, z down), metres; the ground is z = ground_z (per vehicle, default 0).
Pure: numpy only; the only randomness is the Generator passed in (seeded), time only advances through ``dt``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarmctl.errors import ConfigError

__all__ = ["DynamicsParams", "PointMassDynamics", "WindParams"]


@dataclass(frozen=True)
class DynamicsParams:
    """Limits and lag of the simulated velocity loop; defaults are PX4 v1.15+ multicopter defaults."""

    velocity_tau_s: float = 0.3
    """Time constant of the first-order lag from velocity setpoint to velocity."""
    max_speed_xy: float = 12.0  # MPC_XY_VEL_MAX
    max_speed_up: float = 3.0  # MPC_Z_VEL_MAX_UP
    max_speed_down: float = 1.5  # MPC_Z_VEL_MAX_DN
    max_accel_xy: float = 3.0  # MPC_ACC_HOR
    max_accel_up: float = 4.0  # MPC_ACC_UP_MAX
    max_accel_down: float = 3.0  # MPC_ACC_DOWN_MAX
    position_noise_std_m: float = 0.0
    """Standard deviation of the position measurement noise (per axis)."""
    velocity_noise_std_mps: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "velocity_tau_s",
            "max_speed_xy",
            "max_speed_up",
            "max_speed_down",
            "max_accel_xy",
            "max_accel_up",
            "max_accel_down",
        ):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"DynamicsParams.{name} must be a finite number > 0, got {value!r}")
        for name in ("position_noise_std_m", "velocity_noise_std_mps"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"DynamicsParams.{name} must be a finite number >= 0, got {value!r}")


@dataclass(frozen=True)
class WindParams:
    """Wind as an unrejected drift velocity: constant part plus Ornstein-Uhlenbeck gusts (NED, m/s)."""

    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std: float = 0.0
    """Stationary standard deviation of the gust process per horizontal axis (vertical gets a quarter)."""
    gust_tau_s: float = 2.0
    """Correlation time of the gusts."""

    def __post_init__(self) -> None:
        if len(self.mean) != 3 or not all(np.isfinite(self.mean)):
            raise ConfigError(f"WindParams.mean must be three finite numbers (north, east, down), got {self.mean!r}")
        if not (np.isfinite(self.gust_std) and self.gust_std >= 0):
            raise ConfigError(f"WindParams.gust_std must be >= 0, got {self.gust_std!r}")
        if not (np.isfinite(self.gust_tau_s) and self.gust_tau_s > 0):
            raise ConfigError(f"WindParams.gust_tau_s must be > 0, got {self.gust_tau_s!r}")


@dataclass
class PointMassDynamics:
    """State and step of N simulated vehicles. All vehicles step together from one snapshot.

    ``step(velocity_setpoint, dt)`` advances every vehicle by ``dt``; ``measure()`` returns noisy position and
    velocity samples. A vehicle on the ground (``z >= ground_z``) is not moved by wind and cannot sink below it.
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

    @property
    def n(self) -> int:
        return int(self.position.shape[0])

    @property
    def on_ground(self) -> np.ndarray:
        """Boolean (N,): vehicles resting on the ground (within 5 cm of it)."""
        return self.position[:, 2] >= self.ground_z - 0.05

    def disturbance(self) -> np.ndarray:
        """The drift velocity acting on each vehicle now (wind + gusts + injected), (N, 3)."""
        return np.asarray(self.wind.mean, dtype=float) + self.gust + self.extra_disturbance

    def limit_setpoint(self, velocity_setpoint: np.ndarray) -> np.ndarray:
        """Clip a velocity setpoint like PX4 does: horizontal norm, then up/down speed separately."""
        p = self.params
        sp = np.array(velocity_setpoint, dtype=float, copy=True)
        sp[~np.isfinite(sp)] = 0.0  # PX4 ignores non-finite setpoint fields; never integrate NaN
        horizontal = np.hypot(sp[:, 0], sp[:, 1])
        scale = np.minimum(1.0, p.max_speed_xy / np.maximum(horizontal, 1e-12))
        sp[:, :2] *= scale[:, None]
        sp[:, 2] = np.clip(sp[:, 2], -p.max_speed_up, p.max_speed_down)
        return sp

    def step(self, velocity_setpoint: np.ndarray, dt: float) -> None:
        """Advance all vehicles by ``dt`` seconds under the given NED velocity setpoints, (N, 3)."""
        if not dt > 0:
            raise ConfigError(f"dt must be > 0, got {dt!r}")
        p = self.params
        shape = np.shape(velocity_setpoint)
        if shape != (self.n, 3):
            raise ConfigError(f"velocity_setpoint must have shape ({self.n}, 3), got {shape}")
        target = self.limit_setpoint(velocity_setpoint)
        # Exact discretisation of the first-order lag, then the acceleration limit on the change.
        lagged = target + (self.velocity - target) * np.exp(-dt / p.velocity_tau_s)
        dv = lagged - self.velocity
        dv_h = np.hypot(dv[:, 0], dv[:, 1])
        max_dv_h = p.max_accel_xy * dt
        dv[:, :2] *= np.minimum(1.0, max_dv_h / np.maximum(dv_h, 1e-12))[:, None]
        # NED: a negative dv_z is an upward acceleration.
        dv[:, 2] = np.clip(dv[:, 2], -p.max_accel_up * dt, p.max_accel_down * dt)
        self.velocity = self.velocity + dv

        self._step_gusts(dt)
        airborne = ~self.on_ground
        drift = self.disturbance() * airborne[:, None]
        self.position = self.position + (self.velocity + drift) * dt

        # The ground stops a descent; a vehicle resting on it does not slide.
        below = self.position[:, 2] >= self.ground_z
        self.position[below, 2] = self.ground_z[below]
        self.velocity[below] = 0.0

    def _step_gusts(self, dt: float) -> None:
        std = self.wind.gust_std
        if std == 0.0:
            return
        # Exact OU update: stationary std per axis, vertical gusts a quarter of horizontal.
        a = np.exp(-dt / self.wind.gust_tau_s)
        axis_std = std * np.array([1.0, 1.0, 0.25])
        noise = self.rng.standard_normal(self.gust.shape) * axis_std * np.sqrt(1.0 - a * a)
        self.gust = self.gust * a + noise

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
