"""MavsdkSwarm without any vehicle: URL checks, ports, executor, error mapping, a vehicle that never appears."""

from __future__ import annotations

import asyncio
import logging
import socket

import pytest
from mavsdk.asyncio import MavsdkConnectionError
from mavsdk.asyncio.plugins.action import ActionError, ActionResult
from mavsdk.asyncio.plugins.offboard import OffboardError, OffboardResult
from mavsdk.asyncio.plugins.telemetry import TelemetryError, TelemetryResult

from swarmctl.errors import BackendError, CommandRefused, ConfigError, ConnectError, NoAnswer
from swarmctl.frames import GeoPoint
from swarmctl.vehicles.base import EMPTY_TELEMETRY, Vehicle
from swarmctl.vehicles.mavsdk import (
    MavsdkSwarm,
    MavsdkTimeouts,
    map_mavsdk_error,
    mavsdk_errors,
    parse_connection_url,
    px4_sitl_urls,
)
from swarmctl.vehicles.mavsdk.swarm import _forward_mavsdk_log

pytestmark = pytest.mark.timeout(60)


def free_udp_ports(count: int) -> list[int]:
    """Distinct UDP ports nobody holds right now (the OS picks them)."""
    sockets = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]
    try:
        for s in sockets:
            s.bind(("0.0.0.0", 0))
        return [s.getsockname()[1] for s in sockets]
    finally:
        for s in sockets:
            s.close()


def test_px4_sitl_urls() -> None:
    assert px4_sitl_urls(3) == ["udpin://0.0.0.0:14540", "udpin://0.0.0.0:14541", "udpin://0.0.0.0:14542"]
    assert px4_sitl_urls(1, base_port=15000) == ["udpin://0.0.0.0:15000"]
    with pytest.raises(ConfigError, match=">= 1"):
        px4_sitl_urls(0)


@pytest.mark.parametrize(
    ("url", "kind", "port"),
    [
        ("udpin://0.0.0.0:14540", "udp-listen", 14540),
        ("udp://:14541", "udp-listen", 14541),
        ("udpout://192.168.1.20:14550", "udp-send", 14550),
        ("tcpout://10.0.0.2:5760", "tcp-connect", 5760),
        ("serial:///dev/ttyUSB0:57600", "serial", 0),
    ],
)
def test_parse_connection_url(url: str, kind: str, port: int) -> None:
    endpoint = parse_connection_url(url)
    assert (endpoint.kind, endpoint.port) == (kind, port)


@pytest.mark.parametrize(
    "url", ["14540", "udpin://0.0.0.0", "udpin://0.0.0.0:70000", "http://x:80", "udpout://:14550"]
)
def test_bad_connection_urls(url: str) -> None:
    with pytest.raises(ConfigError, match="connection URL"):
        parse_connection_url(url)


def test_duplicate_urls_and_ports_rejected() -> None:
    with pytest.raises(ConfigError, match="both use UDP port 14540"):
        MavsdkSwarm(["udpin://0.0.0.0:14540", "udpin://0.0.0.0:14541", "udpin://0.0.0.0:14540"])
    # Same port, other spelling: still the same socket.
    with pytest.raises(ConfigError, match="both use UDP port 14542"):
        MavsdkSwarm(["udpin://0.0.0.0:14542", "udp://:14542"])


def test_swarm_arguments_validated() -> None:
    with pytest.raises(ConfigError, match="at least one"):
        MavsdkSwarm([])
    with pytest.raises(ConfigError, match="names"):
        MavsdkSwarm(px4_sitl_urls(2), names=["a"])
    with pytest.raises(ConfigError, match="distinct"):
        MavsdkSwarm(px4_sitl_urls(2), names=["a", "a"])
    with pytest.raises(ConfigError, match="sysids"):
        MavsdkSwarm(px4_sitl_urls(2), sysids=[3, 3])
    with pytest.raises(ConfigError, match="executor_workers"):
        MavsdkSwarm(px4_sitl_urls(2), executor_workers=0)
    with pytest.raises(ConfigError, match="offboard_attempts"):
        MavsdkTimeouts(offboard_attempts=0)
    for bad in (0.5, 300.0, float("nan"), -1.0):
        with pytest.raises(ConfigError, match=r"^telemetry_rate_hz must be 0 \(PX4's own rates\) or from 1 to 250 Hz"):
            MavsdkSwarm(px4_sitl_urls(2), telemetry_rate_hz=bad)


def test_stream_rates_are_px4s_own_for_a_small_swarm_and_lean_beyond_ten_vehicles() -> None:
    lean = {"position": 20.0, "position_velocity_ned": 1.0, "attitude_euler": 1.0, "attitude_quaternion": 1.0,
            "altitude": 1.0, "fixedwing_metrics": 1.0, "gps_info": 1.0}
    assert MavsdkSwarm(px4_sitl_urls(10)).stream_rates == {}
    assert MavsdkSwarm(px4_sitl_urls(11)).stream_rates == lean
    assert MavsdkSwarm(px4_sitl_urls(11), telemetry_rate_hz=0).stream_rates == {}
    assert MavsdkSwarm(px4_sitl_urls(2), telemetry_rate_hz=50).stream_rates == {**lean, "position": 50.0}


def test_default_names_sysids_and_executor_size() -> None:
    swarm = MavsdkSwarm(px4_sitl_urls(3))
    assert [v.name for v in swarm.vehicles] == ["uav1", "uav2", "uav3"]
    assert [v.sysid for v in swarm.vehicles] == [1, 2, 3]
    assert swarm.executor_workers == 16
    assert all(isinstance(v, Vehicle) for v in swarm.vehicles)
    assert swarm.vehicles[0].telemetry == EMPTY_TELEMETRY


async def test_port_in_use_is_one_clear_config_error() -> None:
    (port,) = free_udp_ports(1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", port))
        with pytest.raises(ConfigError) as info:
            async with MavsdkSwarm([f"udpin://0.0.0.0:{port}"]):
                pass
    message = str(info.value)
    assert f"UDP port {port} is already in use" in message and "\n" not in message


async def test_executor_installed_for_the_swarm_lifetime_and_restored() -> None:
    loop = asyncio.get_running_loop()
    before = getattr(loop, "_default_executor", None)
    async with MavsdkSwarm([f"udpin://0.0.0.0:{p}" for p in free_udp_ports(2)], executor_workers=7) as swarm:
        installed = loop._default_executor  # type: ignore[attr-defined]
        assert installed is not before and installed._max_workers == 7
        # MAVSDK's asyncio layer runs its requests there: a worker thread of ours does them.
        names = await asyncio.gather(*(loop.run_in_executor(None, _thread_name) for _ in range(3)))
        assert all(name.startswith("swarmctl-mavsdk") for name in names)
        assert swarm.origin is None
    assert getattr(loop, "_default_executor", None) is before


def _thread_name() -> str:
    import threading

    return threading.current_thread().name


async def test_vehicle_that_never_appears_is_named_within_the_timeout() -> None:
    ports = free_udp_ports(2)
    urls = [f"udpin://0.0.0.0:{p}" for p in ports]
    loop = asyncio.get_running_loop()
    async with MavsdkSwarm(urls, names=["alpha", "bravo"], origin=GeoPoint(47.0, 8.0, 400.0)) as swarm:
        started = loop.time()
        with pytest.raises(ConnectError) as info:
            await swarm.vehicles[1].connect(timeout_s=1.0)
        elapsed = loop.time() - started
        assert info.value.vehicle == "bravo"
        assert str(info.value).startswith("bravo: not ready within 1 s")
        assert str(info.value).endswith(f"waited for a heartbeat (from sysid 2 on {urls[1]})")
        assert info.value.general == "not ready within 1 s: waited for a heartbeat"
        assert elapsed < 3.0  # bounded (not a speed check: a hang would be the failure)
        # The connection was removed again: the port is free for someone else.
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("0.0.0.0", ports[1]))


async def test_commands_before_connect_are_backend_errors() -> None:
    async with MavsdkSwarm([f"udpin://0.0.0.0:{p}" for p in free_udp_ports(1)]) as swarm:
        with pytest.raises(BackendError, match="uav1: not connected"):
            await swarm.vehicles[0].arm()
        with pytest.raises(ConfigError, match="altitude_m"):
            await swarm.vehicles[0].takeoff(-1.0)


async def test_connect_outside_the_swarm_context_is_refused() -> None:
    swarm = MavsdkSwarm(px4_sitl_urls(1))
    with pytest.raises(BackendError, match="not open"):
        await swarm.vehicles[0].connect(1.0)


@pytest.mark.parametrize(
    ("exc", "expected_type", "text"),
    [
        (
            ActionError(ActionResult.COMMAND_DENIED, "arm()"),
            CommandRefused,
            "uav3: arm refused: COMMAND_DENIED",
        ),
        (ActionError(ActionResult.TIMEOUT, "land()"), NoAnswer, "uav3: arm: no answer (TIMEOUT)"),
        (
            ActionError(ActionResult.NO_SYSTEM, "hold()"),
            BackendError,
            "uav3: arm failed, link down: NO_SYSTEM",
        ),
        (
            OffboardError(OffboardResult.NO_SETPOINT_SET, "start()"),
            CommandRefused,
            "arm refused: NO_SETPOINT_SET",
        ),
        (OffboardError(OffboardResult.BUSY, "start()"), CommandRefused, "arm refused: BUSY"),
        (TelemetryError(TelemetryResult.TIMEOUT, "x"), NoAnswer, "no answer (TIMEOUT)"),
        (MavsdkConnectionError("Connection failed: BIND_ERROR"), ConfigError, "port already in use"),
        (MavsdkConnectionError("Connection failed: CONNECTION_URL_INVALID"), ConfigError, "rejected"),
    ],
)
def test_map_mavsdk_error(exc: Exception, expected_type: type, text: str) -> None:
    mapped = map_mavsdk_error(exc, "uav3", "arm")
    assert type(mapped) is expected_type
    assert text in str(mapped)


async def test_mavsdk_errors_context_maps_and_bounds() -> None:
    with pytest.raises(CommandRefused, match="uav1: offboard start refused: NO_SETPOINT_SET") as info:
        async with mavsdk_errors("uav1", "offboard start", 1.0):
            raise OffboardError(OffboardResult.NO_SETPOINT_SET, "start()")
    assert isinstance(info.value.__cause__, OffboardError)
    with pytest.raises(NoAnswer, match="uav2: land: no answer within 0.05 s"):
        async with mavsdk_errors("uav2", "land", 0.05):
            await asyncio.sleep(5)


def test_mavsdk_log_goes_to_python_logging_at_debug(caplog: pytest.LogCaptureFixture) -> None:
    import mavsdk

    with caplog.at_level(logging.DEBUG, logger="swarmctl.mavsdk"):
        suppressed = _forward_mavsdk_log(mavsdk.LogLevel.ERROR, "Bind error", "udp_connection.cpp", 113)
    assert suppressed is True  # MAVSDK does not print it as well
    (record,) = caplog.records
    assert record.levelno == logging.DEBUG and "Bind error" in record.getMessage()
