"""N simulated PX4 vehicles in one asyncio process: the clock, the physics loop, sockets and faults.

One :class:`~swarmctl.control.dynamics.PointMassDynamics` holds all N vehicles (each in its own local NED frame,
origin = its spawn point, ground at z = 0). Every physics step reads one snapshot, lets each vehicle's autopilot
choose its guidance, turns all guidance into velocity setpoints at once (a P position controller with per-vehicle
speed limits, vectorised over (N, 3)) and steps the dynamics. After the physics of a tick each vehicle sends the
MAVLink streams that are due.
"""

from __future__ import annotations

import asyncio
import errno
import math
import random
import socket
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from types import TracebackType
from typing import Self

import numpy as np

from swarmctl.control.dynamics import DynamicsParams, PointMassDynamics, WindParams
from swarmctl.errors import ConfigError
from swarmctl.settings import REQUIRED, check_limits, limited, non_negative, one_of, positive
from swarmctl.sim.autopilot import POSITION_GAIN, SimAutopilot, validate_params
from swarmctl.sim.geo import ned_to_geodetic
from swarmctl.sim.vehicle import SimVehicle
from swarmctl.tasks import cancel_and_wait

__all__ = ["DEFAULT_HOME", "SimClock", "SimConfig", "SimSwarm", "free_udp_port_block", "spawn_offsets"]

DEFAULT_HOME = (47.397742, 8.545594, 488.0)
"""PX4 SITL's default home (Zurich), as PX4_HOME_LAT/LON/ALT."""
MAX_SUBSTEPS_PER_TICK = 50
SPAWN_LAYOUTS = ("grid", "row", "column", "rows")


@dataclass(frozen=True)
class SimConfig:
    """Everything that defines a simulated swarm. Validated on construction (raises ConfigError)."""

    n: int = limited(
        REQUIRED, 1, 250, integer=True, message="--vehicles must be an integer from 1 to 250, got {value!r}"
    )
    base_port: int = 14540
    home: tuple[float, float, float] = DEFAULT_HOME
    spacing_m: float = positive(5.0, message="--spacing must be a finite number > 0, got {value!r}")
    layout: str = one_of(
        "grid",
        SPAWN_LAYOUTS,
        message=f"--layout {{value!r}} is not allowed; use one of {', '.join(SPAWN_LAYOUTS)}",
    )
    """Spawn layout: grid (filled north first, like the recorded SITL), row (a line east) or column (south)."""
    speed_factor: float = positive(1.0, message="--speed-factor must be a finite number > 0, got {value!r}")
    wind: WindParams = field(default_factory=WindParams)
    seed: int = 0
    params: Mapping[str, float] = field(default_factory=dict)
    model: Mapping[str, float] = field(default_factory=dict)
    """The airframe's and the link's fields of the PX4 model by name (``MODEL_FIELDS``: drag, attitude and
    thrust response, setpoint delay), e.g. as ``python -m swarmctl.study.fidelity --fit`` fitted them."""
    boot_delay_s: float = non_negative(1.5)
    physics_rate_hz: float = positive(100.0)
    local_base_port: int | None = None
    """First local UDP port (vehicle K binds local_base_port + K); 0 = any free port (never an API port);
    None = base_port + 40 like PX4 (14580+K) where that collides with no API port (up to 40 vehicles), else any
    free port. A given base whose ports overlap the API ports is refused, naming both ranges."""
    host: str = "127.0.0.1"
    position_noise_m: float = non_negative(0.0)
    velocity_noise_mps: float = non_negative(0.0)
    estimator_drift_mps: float = limited(
        0.0, 0.0, 2.0, message="--estimator-drift must be from 0 to 2 m/s, got {value!r}"
    )
    """Std of each vehicle's velocity-estimate drift, m/s (real PX4 SITL: about 0.2)."""
    sysids: tuple[int, int] | None = None
    """The sysids this process simulates, (first, last) inclusive; None = all, 1..n. Processes (or machines)
    that each simulate a part of the swarm share its spawn grid, ports and sysids this way."""

    def __post_init__(self) -> None:
        check_limits(self, "")
        if self.sysids is not None:
            first, last = self.sysids
            if not 1 <= first <= last <= self.n:
                raise ConfigError(
                    f"--sysids must be FIRST-LAST with 1 <= FIRST <= LAST <= {self.n} (--vehicles), got {first}-{last}"
                )
        # The port ranges depend on n, and home's bounds differ per coordinate: checked here.
        if not 1 <= self.base_port <= 65535 - self.n + 1:
            raise ConfigError(
                f"--base-port must leave room for {self.n} ports below 65536, got {self.base_port}"
            )
        lat, lon, _alt = self.home
        if not (-90 < lat < 90 and -180 <= lon <= 180 and all(map(math.isfinite, self.home))):
            raise ConfigError(
                f"--home must be LAT,LON,ALT with |LAT| < 90 and |LON| <= 180, got {self.home!r}"
            )
        if self.local_base_port is not None and not 0 <= self.local_base_port <= 65535 - self.n + 1:
            raise ConfigError(
                f"--local-base-port must be 0 or leave room for {self.n} ports below 65536, got {self.local_base_port}"
            )
        if self.local_base_port and _overlap(self.local_base_port, self.base_port, self.n):
            raise ConfigError(self._collision(self.local_base_port))
        object.__setattr__(self, "params", validate_params(self.params))

    def _collision(self, local_base: int) -> str:
        n, base = self.n, self.base_port
        first, last = max(local_base, base), min(local_base, base) + n - 1
        fits = [f"at least {base + n}"] + ([f"at most {base - n}"] if base - n >= 1 else [])
        return (
            f"local ports {_span(local_base, n)} would collide with the vehicles' API ports {_span(base, n)} "
            f"(both use {_span(first, last - first + 1)}); allowed: --local-base-port 0 (any free port) or a base "
            f"{' or '.join(fits)}"
        )

    @property
    def hosted(self) -> range:
        """The indices (sysid - 1) of the vehicles this process simulates."""
        first, last = self.sysids or (1, self.n)
        return range(first - 1, last)

    def hosted_text(self) -> str:
        """``"sysid 1..4"``; a part of a larger swarm says so: ``"sysid 51..100 of 100"``."""
        hosted = self.hosted
        of = f" of {self.n}" if len(hosted) < self.n else ""
        return f"sysid {_span(hosted.start + 1, len(hosted))}{of}"

    @property
    def local_base(self) -> int:
        """The first local port in use: the one given; else PX4's base_port + 40 when those ports collide with
        no API port and fit below 65536; else 0 (each vehicle binds any free port that is not an API port)."""
        if self.local_base_port is not None:
            return self.local_base_port
        px4 = self.base_port + PX4_LOCAL_PORT_OFFSET
        if px4 + self.n - 1 > 65535 or _overlap(px4, self.base_port, self.n):
            return 0
        return px4

    def local_port(self, index: int) -> int:
        base = self.local_base
        return 0 if base == 0 else base + index

    def ports_text(self) -> str:
        """Which local ports the vehicles bind, and why when the PX4 convention could not be kept."""
        base = self.local_base
        if base:
            return f"local ports {_span(base, self.n)}"
        if self.local_base_port == 0:
            return "local ports: any free"
        px4 = self.base_port + PX4_LOCAL_PORT_OFFSET
        return (
            f"local ports: any free (PX4's {_span(px4, self.n)} would collide with the API ports "
            f"above {PX4_LOCAL_PORT_OFFSET} vehicles)"
        )


PX4_LOCAL_PORT_OFFSET = 40
"""PX4 SITL instance K binds its end of the API link on 14580+K: the API port (14540+K) plus 40."""


def _overlap(first_a: int, first_b: int, n: int) -> bool:
    return first_a < first_b + n and first_b < first_a + n


def _span(first: int, n: int) -> str:
    return str(first) if n == 1 else f"{first}..{first + n - 1}"


def spawn_offsets(n: int, spacing_m: float, layout: str = "grid") -> np.ndarray:
    """Spawn points (N, 3) in the first vehicle's local NED: by default a grid filled north first, like the
    recorded SITL (instance 1 north of 0, instance 2 east of 0, instance 3 north-east); ``row`` is a line to
    the east, ``column`` a line to the south (behind the first vehicle); ``rows`` a grid filled east first with
    its rows going south, as a mission's ``spawn: {layout: grid}`` places the mock swarm."""
    k = np.arange(n)
    if layout == "rows":
        cols = max(1, math.ceil(math.sqrt(n)))
        return np.stack([-(k // cols) * spacing_m, (k % cols) * spacing_m, np.zeros(n)], axis=1).astype(float)
    if layout == "row":
        return np.stack([np.zeros(n), k * spacing_m, np.zeros(n)], axis=1).astype(float)
    if layout == "column":
        return np.stack([-k * spacing_m, np.zeros(n), np.zeros(n)], axis=1).astype(float)
    rows = max(1, math.ceil(math.sqrt(n)))
    return np.stack([(k % rows) * spacing_m, (k // rows) * spacing_m, np.zeros(n)], axis=1).astype(float)


class SimClock:
    """Simulated seconds since start: wall monotonic time times the speed factor (like PX4_SIM_SPEED_FACTOR)."""

    def __init__(self, speed_factor: float, wall: Callable[[], float] = time.monotonic) -> None:
        self.speed_factor = speed_factor
        self._wall = wall
        self._start = wall()

    def now(self) -> float:
        return (self._wall() - self._start) * self.speed_factor


def free_udp_port_block(n: int, host: str = "127.0.0.1", attempts: int = 200) -> int:
    """A base port B such that UDP ports B .. B+n-1 can be bound on ``host`` right now (for tests)."""
    rng = random.Random()
    for _ in range(attempts):
        base = rng.randrange(20000, 60000 - n)
        sockets: list[socket.socket] = []
        try:
            for port in range(base, base + n):
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sockets.append(sock)
                sock.bind((host, port))
            return base
        except OSError:
            continue
        finally:
            for sock in sockets:
                sock.close()
    raise OSError(f"no block of {n} free UDP ports found on {host}")


class SimSwarm:
    """N PX4-like vehicles; use as ``async with SimSwarm(4, base_port=...) as swarm:``.

    ``vehicles[k]`` is a :class:`~swarmctl.sim.vehicle.SimVehicle` (sysid k+1, or of a part of the swarm
    (``config.sysids``) its k-th; :meth:`vehicle` finds one by sysid) with state and fault hooks.
    Statistics for measurements: :attr:`ticks`, :attr:`overruns`, each vehicle's ``sent_counts``.
    """

    def __init__(
        self,
        n: int,
        base_port: int = 14540,
        home: tuple[float, float, float] = DEFAULT_HOME,
        *,
        spacing_m: float = 5.0,
        layout: str = "grid",
        speed_factor: float = 1.0,
        wind: WindParams | None = None,
        seed: int = 0,
        params: Mapping[str, float] | None = None,
        boot_delay_s: float = 1.5,
        physics_rate_hz: float = 100.0,
        local_base_port: int | None = 0,
        position_noise_m: float = 0.0,
        velocity_noise_mps: float = 0.0,
        estimator_drift_mps: float = 0.0,
        config: SimConfig | None = None,
    ) -> None:
        self.config = config or SimConfig(
            n=n,
            base_port=base_port,
            home=(*home,),  # a tuple whatever sequence the caller passed
            spacing_m=spacing_m,
            layout=layout,
            speed_factor=speed_factor,
            wind=wind or WindParams(),
            seed=seed,
            params=params or {},
            boot_delay_s=boot_delay_s,
            physics_rate_hz=physics_rate_hz,
            local_base_port=local_base_port,
            position_noise_m=position_noise_m,
            velocity_noise_mps=velocity_noise_mps,
            estimator_drift_mps=estimator_drift_mps,
        )
        cfg = self.config
        hosted = cfg.hosted
        self.clock = SimClock(cfg.speed_factor)
        spawn = spawn_offsets(cfg.n, cfg.spacing_m, cfg.layout)[hosted.start : hosted.stop]  # the whole swarm's grid
        self.origins = [tuple(map(float, lla)) for lla in ned_to_geodetic(cfg.home, spawn)]
        # The whole swarm keeps the seed's own stream; a part draws its own, so that two parts differ.
        entropy: int | tuple[int, int] = cfg.seed if cfg.sysids is None else (cfg.seed, hosted.start)
        # Speed limits above PX4's defaults come only from --param; per-vehicle limits are applied in guidance.
        p = {"MPC_XY_VEL_MAX": 12.0, "MPC_Z_VEL_MAX_UP": 3.0, "MPC_Z_VEL_MAX_DN": 1.5, **cfg.params}
        self.dynamics = PointMassDynamics(
            position=np.zeros((len(hosted), 3)),
            params=replace(
                DynamicsParams(estimator_drift_std_mps=cfg.estimator_drift_mps).with_px4_params(cfg.params)
                .with_model(cfg.model),
                max_speed_xy=max(p["MPC_XY_VEL_MAX"], 12.0),
                max_speed_up=max(p["MPC_Z_VEL_MAX_UP"], 3.0),
                max_speed_down=max(p["MPC_Z_VEL_MAX_DN"], 10.0),  # room for a vehicle falling after a kill
                position_noise_std_m=cfg.position_noise_m,
                velocity_noise_std_mps=cfg.velocity_noise_mps,
            ),
            wind=cfg.wind,
            rng=np.random.default_rng(entropy),
        )
        self.vehicles: list[SimVehicle] = [
            SimVehicle(
                index=k,
                origin=origin,  # type: ignore[arg-type]
                target=(cfg.host, cfg.base_port + k),
                autopilot=SimAutopilot(k + 1, cfg.params, cfg.boot_delay_s, origin[2]),
                clock=self.now,
                on_gust=self._set_gust,
            )
            for k, origin in zip(hosted, self.origins, strict=True)
        ]
        self._origins = np.array(self.origins, dtype=float)
        self.ticks = 0
        self.overruns = 0
        self.physics_time = 0.0
        self._acceleration = np.zeros((len(hosted), 3))
        self._scheduled: list[tuple[float, Callable[[], None]]] = []
        self._task: asyncio.Task[None] | None = None
        self._started = False
        self._manual_now: float | None = None

    def now(self) -> float:
        """Simulated seconds since start (of the real-time loop, or as advanced by :meth:`advance`)."""
        return self._manual_now if self._manual_now is not None else self.clock.now()

    def advance(self, seconds: float) -> None:
        """Run ``seconds`` of simulated time at once, tick by tick, without the real-time loop or sockets.

        Deterministic: for tests of the flight logic that feed messages to ``vehicle.handle()`` directly."""
        if self._task is not None:
            raise RuntimeError("advance() is for a swarm whose real-time loop is not running")
        tick = 1.0 / self.config.physics_rate_hz
        if self._manual_now is None:
            self._manual_now = 0.0  # from now on its time is the advanced one, never the wall clock's
        end = self._manual_now + seconds
        while self._manual_now + tick <= end + 1e-9:
            self._manual_now += tick
            self.step_to(self._manual_now)

    # ----------------------------------------------------------------- lifecycle
    async def __aenter__(self) -> Self:
        await self.start()
        return self

    async def __aexit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        await self.stop()

    async def start(self) -> None:
        """Bind every vehicle's socket (ConfigError naming the port if one is in use) and start the loop."""
        if self._started:
            return
        loop = asyncio.get_running_loop()
        cfg = self.config
        rejected: list[socket.socket] = []
        try:
            for vehicle in self.vehicles:
                k = vehicle.index
                port = cfg.local_port(k)

                def protocol(v: SimVehicle = vehicle) -> SimVehicle:
                    return v

                sock = self._free_socket(k, rejected) if port == 0 else self._bound_socket(k, port)
                vehicle.use_socket(sock)
                await loop.create_datagram_endpoint(protocol, sock=sock)
        except BaseException:
            for vehicle in self.vehicles:
                vehicle.close()
            raise
        finally:
            for sock in rejected:
                sock.close()
        self.clock = SimClock(cfg.speed_factor)
        self._started = True
        self._task = asyncio.create_task(self._run(), name="swarmctl-sim")

    def _bound_socket(self, index: int, port: int) -> socket.socket:
        cfg = self.config
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((cfg.host, port))
        except OSError as exc:
            sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise ConfigError(
                    f"UDP port {port} for simulated vehicle sysid {index + 1} is already in use "
                    f"(another simulator or PX4 SITL running?)"
                ) from exc
            raise ConfigError(f"cannot bind UDP {cfg.host}:{port} for sysid {index + 1}: {exc}") from exc
        sock.setblocking(False)
        return sock

    def _free_socket(self, index: int, rejected: list[socket.socket]) -> socket.socket:
        """A UDP socket bound to a free port that is no vehicle's API port (the kernel may offer one: it is held
        in ``rejected`` until every vehicle is bound, so it is not offered again)."""
        cfg = self.config
        for _ in range(64):
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            try:
                sock.bind((cfg.host, 0))
            except OSError:
                sock.close()
                raise
            if not cfg.base_port <= sock.getsockname()[1] < cfg.base_port + cfg.n:
                sock.setblocking(False)
                return sock
            rejected.append(sock)
        raise ConfigError(f"no free UDP port outside the API ports {_span(cfg.base_port, cfg.n)} for sysid {index + 1}")

    async def stop(self) -> None:
        if self._task is not None:
            for error in await cancel_and_wait([self._task]):
                raise error  # the physics loop failed: say so, as awaiting it did
            self._task = None
        for vehicle in self.vehicles:
            vehicle.close()
        self._started = False

    def schedule(self, at_s: float, action: Callable[[], None]) -> None:
        """Run ``action`` once the simulated clock reaches ``at_s`` (used for ``--fault``)."""
        self._scheduled.append((at_s, action))
        self._scheduled.sort(key=lambda item: item[0])

    def vehicle(self, sysid: int) -> SimVehicle:
        """The vehicle with ``sysid`` (KeyError if this process does not simulate it)."""
        hosted = self.config.hosted
        if sysid - 1 not in hosted:
            raise KeyError(f"sysid {sysid} is not simulated here ({self.config.hosted_text()})")
        return self.vehicles[sysid - 1 - hosted.start]

    def _set_gust(self, index: int, velocity: np.ndarray) -> None:
        self.dynamics.extra_disturbance[index - self.config.hosted.start] = velocity

    # ----------------------------------------------------------------- the loop
    async def _run(self) -> None:
        cfg = self.config
        period = 1.0 / cfg.physics_rate_hz  # wall seconds per tick
        start = time.monotonic()
        tick = 0
        while True:
            tick += 1
            deadline = start + tick * period
            delay = deadline - time.monotonic()
            if delay < -period:
                # Late by more than a tick: count it and skip ahead instead of bursting to catch up.
                self.overruns += 1
                tick = int((time.monotonic() - start) / period)
            # A turn of the loop on every tick, late or not: that is where the datagrams that came in (commands,
            # setpoints) are read. A simulator running behind went deaf without it: at 100 vehicles on a slow
            # machine not one request was answered, as a PX4 whose link thread never ran.
            await asyncio.sleep(max(0.0, delay))
            self.step_to(self.clock.now())

    def step_to(self, now: float) -> None:
        """Advance physics in fixed steps up to ``now`` (simulated seconds), then send the due messages."""
        dt = 1.0 / self.config.physics_rate_hz
        steps = 0
        while self.physics_time + dt <= now and steps < MAX_SUBSTEPS_PER_TICK:
            self._physics_step(self.physics_time + dt, dt)
            self.physics_time += dt
            steps += 1
        if steps == MAX_SUBSTEPS_PER_TICK:
            self.physics_time = now
        while self._scheduled and self._scheduled[0][0] <= now:
            _, action = self._scheduled.pop(0)
            action()
        position, velocity = self.dynamics.measure()
        geodetic = ned_to_geodetic(self._origins, position)  # every vehicle's, in its own frame, at once
        for k, vehicle in enumerate(self.vehicles):
            vehicle.set_motion(position[k], velocity[k], self._acceleration[k], geodetic[k])
            vehicle.send_due(now)
        self.ticks += 1

    def _physics_step(self, now: float, dt: float) -> None:
        dyn = self.dynamics
        n = dyn.n
        target = np.empty((n, 3))
        feed_forward = np.empty((n, 3))
        limits = np.empty((n, 3))
        on_ground = dyn.on_ground
        for k, vehicle in enumerate(self.vehicles):
            g = vehicle.autopilot.update(now, dt, dyn.position[k], dyn.velocity[k], bool(on_ground[k]))
            target[k] = g.position
            feed_forward[k] = g.velocity
            limits[k] = (g.max_speed_xy, g.max_speed_up, g.max_speed_down)
        setpoint = self.position_control(dyn.position, target, feed_forward, limits)
        before = dyn.velocity.copy()
        dyn.step(setpoint, dt)
        # A light low-pass on the acceleration keeps the reported attitude free of step-to-step chatter.
        self._acceleration += 0.2 * ((dyn.velocity - before) / dt - self._acceleration)

    @staticmethod
    def position_control(
        position: np.ndarray, target: np.ndarray, feed_forward: np.ndarray, limits: np.ndarray
    ) -> np.ndarray:
        """Velocity setpoints (N, 3): feed-forward plus P on the position-controlled axes, speed-limited.

        ``target`` NaN = axis not position-controlled; ``feed_forward`` NaN = 0; ``limits`` columns are
        (max horizontal speed, max up speed, max down speed)."""
        error = np.where(np.isfinite(target), target - position, 0.0)
        setpoint: np.ndarray = np.where(np.isfinite(feed_forward), feed_forward, 0.0) + POSITION_GAIN * error
        horizontal = np.hypot(setpoint[:, 0], setpoint[:, 1])
        scale = np.minimum(1.0, limits[:, 0] / np.maximum(horizontal, 1e-12))
        setpoint[:, :2] *= scale[:, None]
        setpoint[:, 2] = np.clip(setpoint[:, 2], -limits[:, 1], limits[:, 2])
        return setpoint
