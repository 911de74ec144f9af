"""The built-in mock swarm: N in-process PX4-like vehicles on the core's point-mass dynamics.

It behaves like PX4 where the ground station can tell, so the fleet is exercised on exactly the code path that
drives PX4 through MAVSDK:

- arming is refused until the vehicle is ready (``boot_s`` after connect) and while a fault refuses it;
- ``takeoff`` climbs (AUTO.TAKEOFF) to the altitude and then holds (AUTO.LOITER, our ``HOLD``);
- ``start_offboard`` is refused unless setpoints are already streaming (one within the last second);
- offboard loss (no setpoint for more than ``offboard_loss_timeout_s``, PX4's COM_OF_LOSS_T = 1 s) falls back
  to ``offboard_loss_action`` (HOLD, as PX4 does with COM_OBL_RC_ACT = 5; or LAND), and the vehicle re-enters
  OFFBOARD by itself when setpoints resume (as PX4 does); an explicit hold/land ends that;
- land descends at MPC_LAND_SPEED and disarms on touchdown;
- telemetry arrives at ``telemetry_rate_hz`` with ``latency_s`` and measurement noise.

One physics task steps every vehicle together from one snapshot at ``physics_rate_hz`` (the dynamics are
vectorised), so the order of vehicles never changes the result. Randomness comes only from ``seed``.
Fault injection (:meth:`MockVehicle.inject`) covers: ``never_connect``, ``drop_link`` / ``restore_link``,
``freeze_telemetry`` / ``unfreeze_telemetry``, ``refuse`` (a command name, some times), ``no_answer`` (the same,
but the command is never acknowledged while the link stays up: a busy autopilot or ground core), ``nan_telemetry``,
``gust`` (a drift velocity for a duration) and ``kill``; ``clear`` (``fault=``) ends any of them.
"""

from __future__ import annotations

import asyncio
import collections
import math
from dataclasses import dataclass, field, replace
from typing import Any, Self

import numpy as np

from swarmctl.clock import now
from swarmctl.control.dynamics import DynamicsParams, PointMassDynamics, WindParams
from swarmctl.errors import CommandRefused, CommandTimeout, ConfigError, ConnectError, NoAnswer
from swarmctl.vehicles.base import EMPTY_TELEMETRY, FlightMode, LandedState, Telemetry

__all__ = ["COMMANDS", "MockSettings", "MockSwarm", "MockVehicle", "mock_swarm_for", "spawn_positions"]

COMMANDS = ("arm", "takeoff", "start_offboard", "stop_offboard", "hold", "land")
"""Commands a ``refuse`` or ``no_answer`` fault can name."""

_HOLD_GAIN = 1.0  # 1/s: PX4-like position hold, a gentle P loop on position
_TAKEOFF_SPEED = 1.5  # MPC_TKO_SPEED
_LAND_SPEED = 0.7  # MPC_LAND_SPEED
_ALT_REACHED_M = 0.15


@dataclass(frozen=True)
class MockSettings:
    """Behaviour of the simulated vehicles (PX4 defaults where PX4 has a parameter)."""

    physics_rate_hz: float = 100.0
    telemetry_rate_hz: float = 20.0
    latency_s: float = 0.0
    boot_s: float = 1.0
    command_delay_s: float = 0.02
    command_timeout_s: float = 2.0
    offboard_loss_timeout_s: float = 1.0  # COM_OF_LOSS_T
    offboard_loss_action: FlightMode = FlightMode.HOLD  # COM_OBL_RC_ACT = 5
    offboard_stream_window_s: float = 1.0
    heartbeat_timeout_s: float = 1.5
    battery_drain_pct_per_min: float = 1.5
    dynamics: DynamicsParams = field(default_factory=DynamicsParams)
    wind: WindParams = field(default_factory=WindParams)

    def __post_init__(self) -> None:
        for name in ("physics_rate_hz", "telemetry_rate_hz", "command_timeout_s", "offboard_loss_timeout_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"MockSettings.{name} must be > 0")
        if self.offboard_loss_action not in (FlightMode.HOLD, FlightMode.LAND):
            raise ConfigError("MockSettings.offboard_loss_action must be HOLD or LAND")


def spawn_positions(n: int, layout: str = "grid", spacing_m: float = 3.0) -> np.ndarray:
    """Ground positions (N, 3) in NED for N vehicles, centred on the origin: grid, row (east) or column."""
    if layout == "row":
        cells = [(0, k) for k in range(n)]
    elif layout == "column":
        cells = [(k, 0) for k in range(n)]
    elif layout == "grid":
        cols = math.ceil(math.sqrt(n))
        cells = [(k // cols, k % cols) for k in range(n)]
    else:
        raise ConfigError(f"spawn layout {layout!r} is not allowed; use grid, row or column")
    grid = np.array(cells, dtype=float) * spacing_m
    grid -= grid.mean(axis=0)
    # NED: rows of the grid go south (behind the leader), columns east.
    return np.column_stack([-grid[:, 0], grid[:, 1], np.zeros(n)])


@dataclass
class _VehicleState:
    mode: FlightMode = FlightMode.UNKNOWN
    armed: bool = False
    connected: bool = False
    ready_at: float = math.inf
    hold_point: np.ndarray = field(default_factory=lambda: np.zeros(3))
    takeoff_altitude_m: float = 2.5
    setpoint: np.ndarray = field(default_factory=lambda: np.zeros(3))
    last_setpoint_at: float = -math.inf
    offboard_failsafe: bool = False
    touchdown_at: float | None = None
    battery_pct: float = 100.0


class MockVehicle:
    """One simulated vehicle; state lives here, motion in the swarm's shared dynamics (row ``index``)."""

    def __init__(self, swarm: MockSwarm, index: int, name: str) -> None:
        self._swarm = swarm
        self.index = index
        self._name = name
        self.state = _VehicleState()
        self._telemetry = EMPTY_TELEMETRY
        self._pending: collections.deque[tuple[float, Telemetry]] = collections.deque()
        self.faults: dict[str, object] = {}
        self.refusals: dict[str, int] = {}
        self.silences: dict[str, int] = {}
        """Commands (``no_answer`` faults) left unanswered, how many more times."""
        self.nonfinite_setpoints = 0

    # -- the Vehicle interface -------------------------------------------------------------------------

    @property
    def name(self) -> str:
        return self._name

    @property
    def telemetry(self) -> Telemetry:
        return self._telemetry

    @property
    def command_concurrency(self) -> int:
        """Every vehicle answers on its own (no shared core): a plural command goes to all at once."""
        return len(self._swarm.vehicles)

    async def connect(self, timeout_s: float) -> None:
        self._swarm._ensure_running()
        st = self.state
        if "never_connect" in self.faults or "kill" in self.faults:
            await asyncio.sleep(timeout_s)
            raise ConnectError(f"no heartbeat within {timeout_s:g} s", self.name)
        st.connected = True
        st.ready_at = now() + self._swarm.settings.boot_s
        st.mode = FlightMode.HOLD
        try:
            async with asyncio.timeout(timeout_s):
                while now() < st.ready_at or not math.isfinite(self._telemetry.timestamp_s):
                    await asyncio.sleep(0.05)
        except TimeoutError:
            raise ConnectError(f"not ready to arm within {timeout_s:g} s", self.name) from None

    async def arm(self) -> None:
        await self._command("arm")
        st = self.state
        if now() < st.ready_at:
            raise CommandRefused("arming refused: not ready (position estimate not yet valid)", self.name)
        if st.armed:
            return
        st.armed = True
        st.touchdown_at = None
        st.hold_point = self._swarm.dynamics.position[self.index].copy()

    async def takeoff(self, altitude_m: float) -> None:
        await self._command("takeoff")
        st = self.state
        if not st.armed:
            raise CommandRefused("takeoff refused: not armed", self.name)
        st.takeoff_altitude_m = altitude_m
        ground = self._swarm.dynamics.position[self.index].copy()
        st.hold_point = np.array([ground[0], ground[1], self._swarm.dynamics.ground_z[self.index] - altitude_m])
        st.mode = FlightMode.TAKEOFF
        timeout = self._swarm.settings.command_timeout_s + altitude_m / _TAKEOFF_SPEED * 3 + 10.0
        try:
            async with asyncio.timeout(timeout):
                while st.mode is FlightMode.TAKEOFF:
                    await asyncio.sleep(0.05)
        except TimeoutError:
            raise CommandTimeout(f"takeoff to {altitude_m:g} m did not finish within {timeout:g} s", self.name) from None
        if st.mode is not FlightMode.HOLD:
            raise CommandRefused(f"takeoff ended in {st.mode.value}, not HOLD", self.name)

    async def start_offboard(self) -> None:
        await self._command("start_offboard")
        st = self.state
        if not st.armed:
            raise CommandRefused("offboard refused: not armed", self.name)
        if now() - st.last_setpoint_at > self._swarm.settings.offboard_stream_window_s:
            raise CommandRefused("offboard refused: no setpoint stream", self.name)
        st.mode = FlightMode.OFFBOARD
        st.offboard_failsafe = False

    async def stop_offboard(self) -> None:
        await self._command("stop_offboard")
        self._enter_hold()

    async def set_velocity_ned(self, velocity_ned: tuple[float, float, float], yaw_deg: float) -> None:
        if not self._link_up():
            return  # like MAVSDK: a setpoint on a dead link is silently lost
        v = np.asarray(velocity_ned, dtype=float)
        if not np.all(np.isfinite(v)):
            self.nonfinite_setpoints += 1
            return
        st = self.state
        st.setpoint = v
        st.last_setpoint_at = now()
        if st.offboard_failsafe and st.mode is FlightMode.HOLD:
            st.mode = FlightMode.OFFBOARD  # PX4 re-enters offboard by itself when setpoints resume
            st.offboard_failsafe = False

    async def hold(self) -> None:
        await self._command("hold")
        if self.state.armed:
            self._enter_hold()

    async def land(self) -> None:
        await self._command("land")
        st = self.state
        if st.armed:
            st.mode = FlightMode.LAND
            st.offboard_failsafe = False
            st.hold_point = self._swarm.dynamics.position[self.index].copy()

    async def disconnect(self) -> None:
        self.state.connected = False

    # -- fault injection -------------------------------------------------------------------------------

    def inject(self, kind: str, **options: object) -> None:
        """Inject a fault now. ``refuse`` and ``no_answer`` take ``command=`` (one of COMMANDS) and ``times=``
        (default forever)."""
        if kind in ("refuse", "no_answer"):
            command = str(options.get("command"))
            if command not in COMMANDS:
                raise ConfigError(f"{kind}: command {command!r} is not one of {', '.join(COMMANDS)}")
            times = options.get("times", 1_000_000)
            table = self.refusals if kind == "refuse" else self.silences
            table[command] = int(times) if isinstance(times, (int, float, str)) else 1_000_000
        elif kind == "gust":
            velocity = np.asarray(options.get("velocity", (3.0, 0.0, 0.0)), dtype=float)
            duration = float(options.get("duration_s", 2.0))  # type: ignore[arg-type]
            self._swarm._add_gust(self.index, velocity, duration)
        elif kind in ("restore_link", "unfreeze_telemetry"):
            self.faults.pop({"restore_link": "drop_link", "unfreeze_telemetry": "freeze_telemetry"}[kind], None)
        elif kind == "clear":
            self.faults.pop(str(options.get("fault")), None)
        elif kind in ("never_connect", "drop_link", "freeze_telemetry", "nan_telemetry", "kill"):
            self.faults[kind] = options
        else:
            raise ConfigError(f"unknown fault {kind!r}")

    # -- internals -------------------------------------------------------------------------------------

    def _link_up(self) -> bool:
        return self.state.connected and "drop_link" not in self.faults and "kill" not in self.faults

    async def _command(self, command: str) -> None:
        settings = self._swarm.settings
        if not self._link_up() or self.silences.get(command, 0) > 0:
            if self._link_up():
                self.silences[command] -= 1
            await asyncio.sleep(settings.command_timeout_s)
            raise NoAnswer(f"{command}: no answer within {settings.command_timeout_s:g} s", self.name)
        await asyncio.sleep(settings.command_delay_s)
        if self.refusals.get(command, 0) > 0:
            self.refusals[command] -= 1
            raise CommandRefused(f"{command} refused (injected fault)", self.name)

    def _enter_hold(self) -> None:
        st = self.state
        st.mode = FlightMode.HOLD
        st.offboard_failsafe = False
        st.hold_point = self._stopping_point()

    def _stopping_point(self) -> np.ndarray:
        """Where the vehicle comes to rest braking at the acceleration limit: PX4 holds there, not where it was
        when the hold began (it does not fly back)."""
        dyn = self._swarm.dynamics
        p, v = dyn.position[self.index], dyn.velocity[self.index]
        limits = dyn.params
        stop = p.copy()
        stop[:2] += v[:2] * np.hypot(v[0], v[1]) / (2.0 * limits.max_accel_xy)
        stop[2] += v[2] * abs(v[2]) / (2.0 * (limits.max_accel_up if v[2] > 0 else limits.max_accel_down))
        return stop

    def _velocity_setpoint(self, t: float, position: np.ndarray) -> np.ndarray:
        """What PX4's controllers would ask of the velocity loop in the current mode."""
        st = self.state
        settings = self._swarm.settings
        if "kill" in self.faults:
            # a dead autopilot: the airframe comes down (at the descent limit, a kind stand-in for a fall)
            return np.array([0.0, 0.0, self._swarm.settings.dynamics.max_speed_down])
        if not st.armed:
            return np.zeros(3)
        if st.mode is FlightMode.OFFBOARD:
            if t - st.last_setpoint_at > settings.offboard_loss_timeout_s:
                st.offboard_failsafe = True
                st.hold_point = self._stopping_point()
                st.mode = settings.offboard_loss_action
            else:
                return st.setpoint
        if st.mode is FlightMode.TAKEOFF:
            sp = _HOLD_GAIN * (st.hold_point - position)
            sp[2] = max(-_TAKEOFF_SPEED, min(_TAKEOFF_SPEED, 1.5 * (st.hold_point[2] - position[2])))
            if abs(st.hold_point[2] - position[2]) < _ALT_REACHED_M:
                st.mode = FlightMode.HOLD
            return sp
        if st.mode is FlightMode.LAND:
            sp = _HOLD_GAIN * (st.hold_point - position)
            sp[2] = _LAND_SPEED
            return sp
        return _HOLD_GAIN * (st.hold_point - position)

    def _after_physics(self, t: float, on_ground: bool) -> None:
        st = self.state
        if "kill" in self.faults and on_ground:
            st.armed = False
        if st.armed and st.mode is FlightMode.LAND and on_ground:
            if st.touchdown_at is None:
                st.touchdown_at = t
            elif t - st.touchdown_at >= 0.5:  # the land detector's confirmation, then auto-disarm
                st.armed = False
                st.mode = FlightMode.HOLD
        if st.armed:
            st.battery_pct = max(0.0, st.battery_pct - self._swarm.settings.battery_drain_pct_per_min / 60.0 / self._swarm.settings.physics_rate_hz)

    def _sample(self, t: float, position: np.ndarray, velocity: np.ndarray, on_ground: bool) -> None:
        """Take a telemetry sample now; it is published after the link latency."""
        if not self._link_up() or "freeze_telemetry" in self.faults:
            self._expire_connection(t)
            return
        st = self.state
        if "nan_telemetry" in self.faults:
            position = np.full(3, np.nan)
        if st.mode is FlightMode.TAKEOFF:
            landed = LandedState.TAKING_OFF
        elif st.mode is FlightMode.LAND and not on_ground:
            landed = LandedState.LANDING
        elif on_ground:
            landed = LandedState.ON_GROUND
        else:
            landed = LandedState.IN_AIR
        sample = Telemetry(
            timestamp_s=t,
            position_ned=(float(position[0]), float(position[1]), float(position[2])),
            velocity_ned=(float(velocity[0]), float(velocity[1]), float(velocity[2])),
            armed=st.armed,
            in_air=not on_ground,
            landed_state=landed,
            flight_mode=st.mode,
            battery_pct=round(st.battery_pct, 1),
            connected=True,
        )
        self._pending.append((t, sample))
        self._publish(t)

    def _publish(self, t: float) -> None:
        latency = self._swarm.settings.latency_s
        while self._pending and self._pending[0][0] <= t - latency + 1e-9:
            self._telemetry = self._pending.popleft()[1]

    def _expire_connection(self, t: float) -> None:
        latest = self._telemetry
        silent = "drop_link" in self.faults or "kill" in self.faults  # frozen telemetry still has heartbeats
        if silent and latest.connected and t - latest.timestamp_s > self._swarm.settings.heartbeat_timeout_s:
            self._telemetry = replace(latest, connected=False)


class MockSwarm:
    """N mock vehicles and the task that steps their physics; use as ``async with MockSwarm(...) as swarm``."""

    def __init__(
        self,
        n: int,
        *,
        spawn: np.ndarray | None = None,
        settings: MockSettings | None = None,
        seed: int = 0,
        names: list[str] | None = None,
    ) -> None:
        if n < 1:
            raise ConfigError("a mock swarm needs at least one vehicle")
        self.settings = settings or MockSettings()
        rng = np.random.default_rng(seed)
        positions = spawn_positions(n) if spawn is None else np.asarray(spawn, dtype=float)
        if positions.shape != (n, 3):
            raise ConfigError(f"spawn positions must have shape ({n}, 3), got {positions.shape}")
        self.dynamics = PointMassDynamics(
            positions, params=self.settings.dynamics, wind=self.settings.wind, rng=rng
        )
        names = names or [f"uav{k + 1}" for k in range(n)]
        self.vehicles = [MockVehicle(self, k, names[k]) for k in range(n)]
        self._gusts: list[tuple[int, np.ndarray, float]] = []
        self._task: asyncio.Task[None] | None = None

    async def __aenter__(self) -> Self:
        self._ensure_running()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def _ensure_running(self) -> None:
        if self._task is None:
            self._task = asyncio.get_running_loop().create_task(self._run(), name="mock-physics")

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
            self._task = None

    def _add_gust(self, index: int, velocity: np.ndarray, duration_s: float) -> None:
        self._gusts.append((index, velocity, now() + duration_s))

    async def _run(self) -> None:
        settings = self.settings
        dt = 1.0 / settings.physics_rate_hz
        telemetry_every = max(1, round(settings.physics_rate_hz / settings.telemetry_rate_hz))
        t0 = now()
        k = 0
        while True:
            k += 1
            deadline = t0 + k * dt
            delay = deadline - now()
            if delay > 0:
                await asyncio.sleep(delay)
            self._step(deadline, dt, sample=(k % telemetry_every == 0))

    def _step(self, t: float, dt: float, sample: bool) -> None:
        dyn = self.dynamics
        positions = dyn.position.copy()  # one snapshot for every vehicle's decision
        setpoints = np.stack([v._velocity_setpoint(t, positions[v.index]) for v in self.vehicles])
        extra = np.zeros_like(dyn.extra_disturbance)
        self._gusts = [g for g in self._gusts if g[2] > t]
        for index, velocity, _ in self._gusts:
            extra[index] += velocity
        dyn.extra_disturbance = extra
        dyn.step(setpoints, dt)
        on_ground = dyn.on_ground
        for v in self.vehicles:
            v._after_physics(t, bool(on_ground[v.index]))
        if sample:
            measured_pos, measured_vel = dyn.measure()
            for v in self.vehicles:
                v._sample(t, measured_pos[v.index], measured_vel[v.index], bool(on_ground[v.index]))
        elif self.settings.latency_s > 0:
            for v in self.vehicles:
                v._publish(t)


def mock_swarm_for(mission: Any, settings: MockSettings | None = None) -> MockSwarm:
    """The mock swarm a mission asks for: its vehicle count, spawn layout, wind, noise and seed."""
    base = settings or MockSettings()
    dynamics = replace(
        base.dynamics,
        position_noise_std_m=mission.position_noise_std_m,
        estimator_drift_std_mps=mission.estimator_drift_mps,
    )
    settings = replace(base, dynamics=dynamics, wind=mission.wind)
    spawn = spawn_positions(mission.vehicles, mission.spawn_layout, mission.spawn_spacing_m)
    return MockSwarm(mission.vehicles, spawn=spawn, settings=settings, seed=mission.seed)
