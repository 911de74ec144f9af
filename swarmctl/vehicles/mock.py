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

One physics task steps every vehicle together from one snapshot at ``physics_rate_hz`` (the order of vehicles
never changes the result): the swarm's state is a set of arrays, one row per vehicle, and each step is a few
array operations for all of them. A vehicle's :class:`~swarmctl.vehicles.base.Telemetry` object is built only when it is
read. The swarm also offers the fleet a plural path (:class:`~swarmctl.vehicles.base.SwarmBatch`): telemetry as
arrays and all setpoints in one call. Randomness comes only from ``seed``. Faults are injected with
:meth:`MockVehicle.inject`; :mod:`swarmctl.vehicles.mock_faults` lists them and what each does.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Self

import numpy as np

from swarmctl.clock import now, skip_to
from swarmctl.control.dynamics import DynamicsParams, PointMassDynamics, WindParams
from swarmctl.errors import CommandRefused, CommandTimeout, ConfigError, ConnectError
from swarmctl.settings import check_limits, non_negative, one_of, positive
from swarmctl.tasks import cancel_and_wait
from swarmctl.vehicles.base import (
    AutopilotMessage,
    FlightMode,
    LandedState,
    Telemetry,
    TelemetryArrays,
    own_methods,
    unreplaced,
)
from swarmctl.vehicles.mock_autopilot import (
    after_physics,
    stopping_point,
    velocity_setpoints,
)
from swarmctl.vehicles.mock_faults import FAULT_KINDS, VehicleFaults
from swarmctl.vehicles.mock_link import LANDED_CODE, MODE, MODES, PublishedTelemetry
from swarmctl.vehicles.mock_messages import ARMING_DENIED, OFFBOARD_DENIED, MockMessages
from swarmctl.vehicles.spawn import spawn_positions

if TYPE_CHECKING:
    from swarmctl.mission import Mission

__all__ = ["MockSettings", "MockSwarm", "MockVehicle", "mock_swarm_for", "spawn_positions"]


@dataclass(frozen=True)
class MockSettings:
    """Behaviour of the simulated vehicles (PX4 defaults where PX4 has a parameter)."""

    physics_rate_hz: float = positive(100.0)
    telemetry_rate_hz: float = positive(20.0)
    latency_s: float = non_negative(0.0)
    boot_s: float = non_negative(1.0)
    command_delay_s: float = non_negative(0.02)
    command_timeout_s: float = positive(2.0)
    offboard_loss_timeout_s: float = positive(1.0)  # COM_OF_LOSS_T
    offboard_loss_action: FlightMode = one_of(  # COM_OBL_RC_ACT = 5
        FlightMode.HOLD, (FlightMode.HOLD, FlightMode.LAND)
    )
    offboard_stream_window_s: float = positive(1.0)
    heartbeat_timeout_s: float = positive(1.5)
    battery_drain_pct_per_min: float = non_negative(1.5)
    takeoff_speed_mps: float = positive(1.5)  # MPC_TKO_SPEED
    dynamics: DynamicsParams = field(default_factory=DynamicsParams)
    wind: WindParams = field(default_factory=WindParams)

    def __post_init__(self) -> None:
        check_limits(self, "MockSettings.")


_OFFBOARD, _TAKEOFF, _LAND, _HOLD = (MODE[m] for m in (FlightMode.OFFBOARD, FlightMode.TAKEOFF, FlightMode.LAND,
                                                       FlightMode.HOLD))
_TAKING_OFF, _LANDING, _ON_GROUND, _IN_AIR = (
    LANDED_CODE[s] for s in (LandedState.TAKING_OFF, LandedState.LANDING, LandedState.ON_GROUND, LandedState.IN_AIR)
)


def _field(name: str, read: Callable[[Any], Any], write: Callable[[Any], Any] = lambda value: value) -> Any:
    """A property for one vehicle's entry of the swarm's array ``name``."""

    def get(self: _VehicleState) -> Any:
        return read(getattr(self._swarm, name)[self._index])

    def put(self: _VehicleState, value: Any) -> None:
        getattr(self._swarm, name)[self._index] = write(value)

    return property(get, put)


class _VehicleState:
    """One vehicle's row of the swarm's state arrays, read and written by name (``vehicle.state.mode``)."""

    mode = _field("mode", lambda code: MODES[code], lambda mode: MODE[mode])
    armed = _field("armed", bool)
    connected = _field("connected", bool)
    ready_at = _field("ready_at", float)
    hold_point = _field("hold_point", lambda row: row)
    takeoff_altitude_m = _field("takeoff_altitude_m", float)
    setpoint = _field("setpoint", lambda row: row)
    last_setpoint_at = _field("last_setpoint_at", float)
    offboard_failsafe = _field("offboard_failsafe", bool)
    touchdown_at = _field(
        "touchdown_at", lambda t: None if math.isnan(t) else float(t), lambda t: math.nan if t is None else t
    )
    battery_pct = _field("battery_pct", float)

    def __init__(self, swarm: MockSwarm, index: int) -> None:
        self._swarm = swarm
        self._index = index


Condition = Callable[["MockSwarm", np.ndarray], np.ndarray]
"""What a vehicle's command waits for: a test of the swarm's state for the given rows."""


def _booted(swarm: MockSwarm, rows: np.ndarray) -> np.ndarray:
    """Ready to arm, and a first telemetry sample out."""
    ready: np.ndarray = (swarm.ready_at[rows] <= now()) & np.isfinite(swarm.link.time[rows])
    return ready


def _took_off(swarm: MockSwarm, rows: np.ndarray) -> np.ndarray:
    """No longer taking off (at the altitude and holding, or another mode since)."""
    done: np.ndarray = swarm.mode[rows] != _TAKEOFF
    return done


class MockVehicle:
    """One simulated vehicle: a row of the swarm's arrays (``index``), which the swarm steps all together."""

    def __init__(self, swarm: MockSwarm, index: int, name: str) -> None:
        self._swarm = swarm
        self.index = index
        self._name = name
        self.state = _VehicleState(swarm, index)
        self._faults = VehicleFaults(swarm.faults, index, name, swarm._add_gust)
        self.refusals, self.silences = self._faults.refusals, self._faults.silences

    # -- the Vehicle interface -------------------------------------------------------------------------

    @property
    def name(self) -> str:
        return self._name

    @property
    def telemetry(self) -> Telemetry:
        return self._swarm.link.telemetry(self.index)

    @property
    def command_concurrency(self) -> int:
        """Every vehicle answers on its own (no shared core): a plural command goes to all at once."""
        return len(self._swarm.vehicles)

    async def connect(self, timeout_s: float) -> None:
        swarm, k = self._swarm, self.index
        swarm._ensure_running()
        if swarm.faults["never_connect"][k] or swarm.faults["kill"][k]:
            await asyncio.sleep(timeout_s)
            raise ConnectError(f"no heartbeat within {timeout_s:g} s", self.name)
        swarm.connected[k] = True
        swarm.ready_at[k] = now() + swarm.settings.boot_s
        swarm.mode[k] = _HOLD
        try:
            async with asyncio.timeout(timeout_s):
                await asyncio.sleep(swarm.settings.boot_s)
                await swarm.until(k, _booted)
        except TimeoutError:
            raise ConnectError(f"not ready to arm within {timeout_s:g} s", self.name) from None

    async def arm(self) -> None:
        await self._command("arm")
        swarm, k = self._swarm, self.index
        if now() < swarm.ready_at[k]:
            swarm.messages.say(k, "CRITICAL", ARMING_DENIED)
            raise CommandRefused("arming refused: not ready (position estimate not yet valid)", self.name)
        if swarm.armed[k]:
            return
        swarm.armed[k] = True
        swarm.touchdown_at[k] = math.nan
        swarm.hold_point[k] = swarm.dynamics.position[k]

    async def takeoff(self, altitude_m: float) -> None:
        await self._command("takeoff")
        swarm, k = self._swarm, self.index
        if not swarm.armed[k]:
            raise CommandRefused("takeoff refused: not armed", self.name)
        swarm.takeoff_altitude_m[k] = altitude_m
        ground = swarm.dynamics.position[k]
        swarm.hold_point[k] = (ground[0], ground[1], swarm.dynamics.ground_z[k] - altitude_m)
        swarm.mode[k] = _TAKEOFF
        timeout = swarm.settings.command_timeout_s + altitude_m / swarm.settings.takeoff_speed_mps * 3 + 10.0
        try:
            async with asyncio.timeout(timeout):
                await swarm.until(k, _took_off)
        except TimeoutError:
            raise CommandTimeout(f"takeoff to {altitude_m:g} m did not finish within {timeout:g} s", self.name) from None
        if swarm.mode[k] != _HOLD:
            raise CommandRefused(f"takeoff ended in {MODES[swarm.mode[k]].value}, not HOLD", self.name)

    async def start_offboard(self) -> None:
        await self._command("start_offboard")
        swarm, k = self._swarm, self.index
        if not swarm.armed[k]:
            swarm.messages.say(k, "CRITICAL", OFFBOARD_DENIED)
            raise CommandRefused("offboard refused: not armed", self.name)
        if now() - swarm.last_setpoint_at[k] > swarm.settings.offboard_stream_window_s:
            swarm.messages.say(k, "CRITICAL", OFFBOARD_DENIED)
            raise CommandRefused("offboard refused: no setpoint stream", self.name)
        swarm.mode[k] = _OFFBOARD
        swarm.offboard_failsafe[k] = False

    async def stop_offboard(self) -> None:
        await self._command("stop_offboard")
        self._swarm._enter_hold(self.index)

    async def set_velocity_ned(self, velocity_ned: tuple[float, float, float], yaw_deg: float) -> None:
        self._swarm._set_velocities(np.array([self.index]), np.asarray(velocity_ned, dtype=float).reshape(1, 3))

    async def hold(self) -> None:
        await self._command("hold")
        if self._swarm.armed[self.index]:
            self._swarm._enter_hold(self.index)

    async def land(self) -> None:
        await self._command("land")
        swarm, k = self._swarm, self.index
        if swarm.armed[k]:
            swarm.mode[k] = _LAND
            swarm.offboard_failsafe[k] = False
            swarm.hold_point[k] = swarm.dynamics.position[k]

    async def disconnect(self) -> None:
        self._swarm.connected[self.index] = False

    def take_messages(self) -> list[AutopilotMessage]:
        """The PX4-like status texts said since the last call (see :mod:`~swarmctl.vehicles.mock_messages`)."""
        return self._swarm.messages.take(self.index)

    # -- the plural path -------------------------------------------------------------------------------

    def batch(self) -> tuple[MockSwarm, int] | None:
        """The swarm and this vehicle's row, for the fleet's plural path (:class:`~swarmctl.vehicles.base.SwarmBatch`).

        None when this vehicle's ``set_velocity_ned`` or ``telemetry`` is not the mock's own (replaced on the
        class or the instance, as a test does to watch or break it): the fleet then drives it per vehicle, through
        exactly what was put there."""
        return (self._swarm, self.index) if unreplaced(self, _OWN) else None

    # -- fault injection -------------------------------------------------------------------------------

    @property
    def faults(self) -> dict[str, object]:
        """The lasting faults injected now (kind -> options)."""
        return dict(self._faults.options)

    @property
    def nonfinite_setpoints(self) -> int:
        """Setpoints refused because a number in them was not finite (they never reach the dynamics)."""
        return int(self._swarm.nonfinite_setpoints[self.index])

    def inject(self, kind: str, **options: object) -> None:
        """Inject a fault now (see :class:`~swarmctl.vehicles.mock_faults.VehicleFaults`). ``refuse`` and
        ``no_answer`` take ``command=`` (one of COMMANDS) and ``times=`` (default forever)."""
        self._faults.inject(kind, **options)

    # -- internals -------------------------------------------------------------------------------------

    async def _command(self, command: str) -> None:
        settings = self._swarm.settings
        link_up = bool(self._swarm._link_up(self.index))
        await self._faults.answer(command, link_up, settings.command_delay_s, settings.command_timeout_s)


_OWN = own_methods(MockVehicle)


class MockSwarm:
    """N mock vehicles and the task that steps them; use as ``async with MockSwarm(...) as swarm``.

    The state of every vehicle lives here as arrays, one row per vehicle (flight mode codes, armed, hold points,
    setpoints, fault masks; the telemetry last published in :attr:`link`), and each physics step updates all rows
    at once. :meth:`telemetry_arrays` and :meth:`set_velocities_ned` serve the fleet's plural path
    (:class:`~swarmctl.vehicles.base.SwarmBatch`)."""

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
        # What each vehicle's autopilot is doing (row k = vehicle k).
        self.mode = np.full(n, MODE[FlightMode.UNKNOWN], dtype=np.int8)
        self.armed = np.zeros(n, dtype=bool)
        self.connected = np.zeros(n, dtype=bool)
        self.ready_at = np.full(n, math.inf)
        self.hold_point = np.zeros((n, 3))
        self.takeoff_altitude_m = np.full(n, 2.5)
        self.setpoint = np.zeros((n, 3))
        self.last_setpoint_at = np.full(n, -math.inf)
        self.offboard_failsafe = np.zeros(n, dtype=bool)
        self.touchdown_at = np.full(n, math.nan)
        """When the land detector first saw it down (NaN: not yet)."""
        self.battery_pct = np.full(n, 100.0)
        self.nonfinite_setpoints = np.zeros(n, dtype=np.int64)
        self.faults = {kind: np.zeros(n, dtype=bool) for kind in FAULT_KINDS}
        self.link = PublishedTelemetry(n, self.settings.latency_s, self.settings.heartbeat_timeout_s)
        """What the ground station sees: the telemetry each vehicle has published."""
        names = names or [f"uav{k + 1}" for k in range(n)]
        self.vehicles = [MockVehicle(self, k, names[k]) for k in range(n)]
        self._gusts: list[tuple[int, np.ndarray, float]] = []
        self._gusting = False
        """Gust events acted in the last step (their disturbance is cleared once the last one ends)."""
        self._setpoints = np.zeros((n, 3))
        """What each autopilot hands the velocity loop in this physics step."""
        self.messages = MockMessages(n)
        """What each autopilot says (PX4's status texts), until taken."""
        self._task: asyncio.Task[None] | None = None
        self._waiters: dict[Condition, tuple[np.ndarray, list[asyncio.Future[None]]]] = {}
        """Per condition, the rows waiting for it and their futures."""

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
            for error in await cancel_and_wait([self._task]):
                raise error  # the physics task failed: say so, as awaiting it did
            self._task = None

    async def until(self, k: int, condition: Condition, poll_s: float = 0.05) -> None:
        """Return once ``condition`` holds for vehicle ``k``, as a wait that looks every ``poll_s`` would (a ground
        station polling its telemetry): at the first of those instants after the physics step that made it
        hold. The swarm checks each condition once per step for all the vehicles waiting for it, where a
        hundred vehicles each polling cost a tenth of a flight. Bound it with a timeout: a stopped swarm never
        steps again."""
        start = now()
        if condition(self, np.array([k]))[0]:
            return
        future: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        rows, futures = self._waiters.get(condition, (np.zeros(0, dtype=np.intp), []))
        self._waiters[condition] = (np.append(rows, k), [*futures, future])
        await future
        polls = math.ceil((now() - start) / poll_s - 1e-9)
        await asyncio.sleep(max(0.0, start + polls * poll_s - now()))

    def _wake_waiters(self) -> None:
        for condition, (rows, futures) in list(self._waiters.items()):
            met = condition(self, rows)
            if not met.any():
                continue
            for future in (f for f, ok in zip(futures, met, strict=True) if ok and not f.done()):
                future.set_result(None)  # (one cancelled by its timeout is done: dropped here)
            if met.all():
                del self._waiters[condition]
            else:
                self._waiters[condition] = (rows[~met], [f for f, ok in zip(futures, met, strict=True) if not ok])

    # -- the plural path (SwarmBatch) ------------------------------------------------------------------

    def telemetry_arrays(self, rows: np.ndarray) -> TelemetryArrays:
        """What each row's ``telemetry`` says now, as arrays (copies)."""
        return self.link.arrays(rows)

    async def set_velocities_ned(self, rows: np.ndarray, velocities_ned: np.ndarray, yaw_deg: float) -> None:
        """``set_velocity_ned`` for every row at once (in-process: it never waits)."""
        self._set_velocities(np.asarray(rows, dtype=np.intp), np.asarray(velocities_ned, dtype=float))

    def _set_velocities(self, rows: np.ndarray, velocities: np.ndarray) -> None:
        up = self._link_up(rows)  # like MAVSDK: a setpoint on a dead link is silently lost
        finite = np.isfinite(velocities).all(axis=1)
        refused = rows[up & ~finite]
        if len(refused):
            np.add.at(self.nonfinite_setpoints, refused, 1)
        take = up & finite
        rows = rows[take]
        self.setpoint[rows] = velocities[take]
        self.last_setpoint_at[rows] = now()
        # PX4 re-enters offboard by itself when setpoints resume after its offboard-loss failsafe.
        resume = rows[self.offboard_failsafe[rows] & (self.mode[rows] == _HOLD)]
        self.mode[resume] = _OFFBOARD
        self.offboard_failsafe[resume] = False

    # -- telemetry -------------------------------------------------------------------------------------

    def _sample(self, t: float, position: np.ndarray, velocity: np.ndarray, on_ground: np.ndarray) -> None:
        """Every vehicle whose link is up takes a telemetry sample now (published after the link latency); a
        dropped link or a dead vehicle sends no heartbeat either (frozen telemetry still has heartbeats)."""
        sampling = self._link_up() & ~self.faults["freeze_telemetry"]
        if not sampling.all():
            self.link.expire(t, ~sampling & (self.faults["drop_link"] | self.faults["kill"]))
        if not sampling.any():
            return
        landed = np.where(on_ground, _ON_GROUND, _IN_AIR).astype(np.int8)
        landed[(self.mode == _LAND) & ~on_ground] = _LANDING
        landed[self.mode == _TAKEOFF] = _TAKING_OFF
        nan = self.faults["nan_telemetry"]
        if nan.any():
            position = np.where(nan[:, None], np.nan, position)
        self.link.take(t, sampling, position, velocity, self.armed, ~on_ground, landed, self.mode, self.battery_pct)

    # -- the autopilots --------------------------------------------------------------------------------

    def _link_up(self, rows: Any = slice(None)) -> Any:
        return self.connected[rows] & ~self.faults["drop_link"][rows] & ~self.faults["kill"][rows]

    def _enter_hold(self, k: int) -> None:
        self.mode[k] = _HOLD
        self.offboard_failsafe[k] = False
        self._stopping_point(k)

    def _stopping_point(self, k: int) -> None:
        """Vehicle ``k`` holds where it comes to rest braking at the acceleration limit."""
        dyn = self.dynamics
        limits = dyn.params
        stopping_point(self.hold_point[k], dyn.position[k], dyn.velocity[k], limits.max_accel_xy,
                       limits.max_accel_up, limits.max_accel_down)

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
            if delay > 0 and not skip_to(deadline):
                await asyncio.sleep(delay)
            self._step(deadline, dt, sample=(k % telemetry_every == 0))

    def _step(self, t: float, dt: float, sample: bool) -> None:
        dyn = self.dynamics
        settings = self.settings
        limits = dyn.params
        positions = dyn.position.copy()  # one snapshot for every vehicle's decision
        killed = self.faults["kill"]
        lost = velocity_setpoints(
            t, positions, dyn.velocity, self.mode, self.armed, killed, self.last_setpoint_at, self.setpoint,
            self.hold_point, self.offboard_failsafe, settings.offboard_loss_timeout_s,
            MODE[settings.offboard_loss_action], limits.max_accel_xy, limits.max_accel_up, limits.max_accel_down,
            limits.max_speed_down, settings.takeoff_speed_mps, self._setpoints, self.messages.lost_rows,
        )
        if lost:
            self.messages.offboard_lost(t, lost, self._link_up())
        if self._gusts or self._gusting:
            extra = np.zeros_like(dyn.extra_disturbance)
            self._gusts = [g for g in self._gusts if g[2] > t]
            for index, velocity, _ in self._gusts:
                extra[index] += velocity
            dyn.extra_disturbance = extra
            self._gusting = bool(self._gusts)
        dyn.step(self._setpoints, dt)
        on_ground = dyn.on_ground
        drain = settings.battery_drain_pct_per_min / 60.0 / settings.physics_rate_hz
        after_physics(t, on_ground, self.mode, self.armed, killed, self.touchdown_at, self.battery_pct, drain)
        if sample:
            measured_pos, measured_vel = dyn.measure()
            self._sample(t, measured_pos, measured_vel, on_ground)
        elif self.link.pending:
            self.link.publish(t, np.ones(len(self.vehicles), dtype=bool))
        if self._waiters:
            self._wake_waiters()


def mock_swarm_for(mission: Mission, settings: MockSettings | None = None) -> MockSwarm:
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
