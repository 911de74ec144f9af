"""The MAVSDK backend's failure paths, without a vehicle: a telemetry stream that fails is subscribed again, the
origin-distance check covers vehicles that connect before the first one, a failed open leaks nothing, and
offboard start is retried in one layer only (the fleet's)."""

from __future__ import annotations

import asyncio
import logging
import math
from types import SimpleNamespace

import pytest

from swarmctl import clock
from swarmctl.errors import CommandRefused, CommandTimeout, ConfigError
from swarmctl.frames import GeoPoint
from swarmctl.mission.replay import build_fleet
from swarmctl.shell import shell_mission
from swarmctl.vehicles.mavsdk import MavsdkSwarm, MavsdkTimeouts
from swarmctl.vehicles.mavsdk import swarm as backend
from swarmctl.vehicles.mavsdk import telemetry as streams_module
from swarmctl.vehicles.mavsdk.telemetry import TelemetryStreams, _Sample

pytestmark = pytest.mark.timeout(60)

URLS = ["udpin://0.0.0.0:24871", "udpin://0.0.0.0:24872"]


def position(lat: float, lon: float, alt: float) -> SimpleNamespace:
    return SimpleNamespace(latitude_deg=lat, longitude_deg=lon, absolute_altitude_m=alt, relative_altitude_m=0.0)


def test_a_telemetry_stream_that_fails_is_subscribed_again():
    swarm = MavsdkSwarm(URLS[:1])
    vehicle = swarm.vehicles[0]
    subscriptions = []

    def subscribe():
        subscriptions.append(1)
        attempt = len(subscriptions)

        async def stream():
            yield f"mode-{attempt}"
            if attempt == 1:
                raise RuntimeError("stream broke")
            while True:
                await asyncio.sleep(0.1)
                yield f"mode-{attempt}"

        return stream()

    async def go():
        pump = asyncio.create_task(vehicle._pump("flight_mode", subscribe))
        await asyncio.sleep(3.0)
        value = vehicle._sample("flight_mode").value
        age = asyncio.get_running_loop().time() - vehicle._sample("flight_mode").time_s
        pump.cancel()
        await asyncio.wait([pump])
        return value, age

    value, age = clock.run(go(), math.inf)
    assert len(subscriptions) == 2 and value == "mode-2" and age < 0.5
    assert vehicle.stream_restarts == {"flight_mode": 1}


class _SilentLink:
    """A MAVSDK system whose connection changes send no event (MAVSDK adds a subscription on its I/O thread
    later, and a change it handles before that reaches nobody): only reading the state shows them."""

    def __init__(self) -> None:
        self.state = False

    async def is_connected(self) -> bool:
        return self.state

    async def is_connected_state(self):  # an async generator that never yields
        await asyncio.Event().wait()
        yield True


@pytest.mark.parametrize("first", [False, True])
def test_a_link_change_without_an_event_is_still_seen(monkeypatch, caplog, first):
    monkeypatch.setattr(streams_module, "LINK_RECHECK_S", 0.05)
    lost = []

    async def on_link_lost() -> None:
        lost.append(asyncio.get_running_loop().time())

    async def go():
        link = _SilentLink()
        link.state = first
        streams = TelemetryStreams("uav1", lambda: None, lambda: 0.05, on_link_lost)
        watcher = asyncio.create_task(streams._watch_link(link))
        await asyncio.sleep(0.2)
        seen = [streams.connected]
        link.state = not first  # the change whose event is lost
        await asyncio.sleep(0.2)
        seen.append(streams.connected)
        watcher.cancel()
        await asyncio.wait([watcher])
        return seen

    with caplog.at_level(logging.WARNING, logger="swarmctl.vehicles.mavsdk.telemetry"):
        seen = clock.run(go(), math.inf)
    assert seen == [first, not first]
    assert len(lost) == (1 if first else 0)  # a link lost unannounced still zeroes the resent setpoint
    said = "lost (heartbeat timeout)" if first else "restored"
    assert f"uav1: link {said} (MAVSDK's state read; its change event never came)" in caplog.text


def test_a_vehicle_connecting_before_the_first_one_is_checked_against_the_origin():
    swarm = MavsdkSwarm(URLS)
    first, second = swarm.vehicles
    first._samples["position"] = _Sample(position(47.397742, 8.545594, 488.0), 1.0)
    second._samples["position"] = _Sample(position(48.5, 8.545594, 488.0), 1.0)  # about 120 km north
    swarm._vehicle_ready(second)  # uav2 is up first: no origin yet
    with pytest.raises(ConfigError, match="uav2: .* m from the mission origin"):
        swarm._vehicle_ready(first)
    assert swarm.origin == GeoPoint(47.397742, 8.545594, 488.0)


def test_a_failed_open_leaks_neither_the_log_forwarding_nor_the_executor(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("no core today")

    monkeypatch.setattr(backend, "Mavsdk", broken)
    users = backend._log_users

    async def go():
        loop = asyncio.get_running_loop()
        before = getattr(loop, "_default_executor", None)
        swarm = MavsdkSwarm(URLS[:1])
        with pytest.raises(RuntimeError, match="no core today"):
            async with swarm:
                pass
        return before, getattr(loop, "_default_executor", None), swarm

    before, after, swarm = asyncio.run(go())
    assert backend._log_users == users
    assert after is before
    assert swarm._executor is None


def test_offboard_start_is_retried_by_the_fleet_only():
    swarm = MavsdkSwarm(URLS[:1], timeouts=MavsdkTimeouts(mode_confirm_s=1.0))
    vehicle = swarm.vehicles[0]
    starts = []

    async def start() -> None:
        starts.append(1)

    sent = []
    vehicle._action = SimpleNamespace()
    native = SimpleNamespace(set_velocity_ned=sent.append)
    vehicle._offboard = SimpleNamespace(start=start, _plugin=native)
    vehicle._setpoint_streamed = True
    vehicle._samples["flight_mode"] = _Sample(SimpleNamespace(name="HOLD"), math.inf)  # never OFFBOARD

    async def go():
        fleet = build_fleet(shell_mission(1), [vehicle])
        with pytest.raises(CommandRefused, match="offboard start failed after 4 attempts"):
            await fleet.each_or_raise("offboard start", lambda v: v.start_offboard(), fleet.settings.command_retries)

    clock.run(go(), math.inf)
    assert len(starts) == 4  # the fleet's 1 + 3 retries, each one request: not 4 x 3
    assert len(sent) == 4  # each attempt primes MAVSDK's resend with the last setpoint first


def status_text(severity: str, text: str) -> SimpleNamespace:
    """What MAVSDK's status text stream yields (``.type`` a StatusTextType, ``.text``)."""
    return SimpleNamespace(type=SimpleNamespace(name=severity), text=text)


def test_a_vehicle_that_disarms_during_takeoff_fails_at_once_with_px4s_reason():
    swarm = MavsdkSwarm(URLS[:1], timeouts=MavsdkTimeouts())
    vehicle = swarm.vehicles[0]
    streams = vehicle._streams

    async def accepted(*args: object) -> None:
        return None

    async def takeoff() -> None:
        # PX4 takes the command, then its simulator stalls: a preflight failure, a failsafe, it lands and disarms.
        async def px4() -> None:
            await asyncio.sleep(2.0)
            t = asyncio.get_running_loop().time()
            streams._keep_message(status_text("CRITICAL", "Preflight Fail: No valid data from Baro 0"), t)
            streams._keep_message(status_text("CRITICAL", "Failsafe activated"), t)
            streams._keep_message(status_text("INFO", "Disarmed by auto disarm on land"), t + 0.5)
            vehicle._samples["armed"] = _Sample(False, t + 0.5)

        asyncio.get_running_loop().create_task(px4())

    vehicle._action = SimpleNamespace(set_takeoff_altitude=accepted, takeoff=takeoff)
    vehicle._offboard = SimpleNamespace()
    vehicle._system = SimpleNamespace()
    streams.connected = True
    vehicle._samples["position"] = _Sample(position(47.397742, 8.545594, 488.0), 0.0)
    vehicle._samples["armed"] = _Sample(True, 0.0)
    vehicle._samples["flight_mode"] = _Sample(SimpleNamespace(name="HOLD"), 0.0)

    async def go():
        loop = asyncio.get_running_loop()
        started = loop.time()
        with pytest.raises(CommandTimeout) as raised:
            await vehicle.takeoff(5.0)
        return loop.time() - started, str(raised.value)

    took_s, error = clock.run(go(), math.inf)
    assert "uav1: disarmed during takeoff to 5 m" in error, error
    assert error.endswith('; PX4 said: "Failsafe activated"'), error  # the most recent warning, not the INFO
    assert took_s < 4.0  # not the takeoff's bound of 27 s
    assert [m.text for m in vehicle.take_messages()][-1] == "Disarmed by auto disarm on land"
    assert vehicle.take_messages() == []


def test_a_takeoff_that_times_out_says_what_px4_said_last():
    swarm = MavsdkSwarm(URLS[:1], timeouts=MavsdkTimeouts())
    vehicle = swarm.vehicles[0]
    streams = vehicle._streams

    async def accepted(*args: object) -> None:
        return None

    async def takeoff() -> None:
        loop = asyncio.get_running_loop()
        streams._keep_message(status_text("WARNING", "an old warning"), loop.time())  # > 10 s before the end
        loop.call_later(20.0, lambda: streams._keep_message(status_text("WARNING", "Takeoff: low battery"),
                                                            loop.time()))

    vehicle._action = SimpleNamespace(set_takeoff_altitude=accepted, takeoff=takeoff)
    vehicle._offboard = SimpleNamespace()
    vehicle._system = SimpleNamespace()
    streams.connected = True
    vehicle._samples["position"] = _Sample(position(47.397742, 8.545594, 488.0), 0.0)
    vehicle._samples["flight_mode"] = _Sample(SimpleNamespace(name="HOLD"), 0.0)

    async def go():
        with pytest.raises(CommandTimeout) as raised:
            await vehicle.takeoff(5.0)
        return str(raised.value)

    error = clock.run(go(), math.inf)
    assert "did not end in HOLD within" in error and error.endswith('; PX4 said: "Takeoff: low battery"'), error
    assert "an old warning" not in error


def test_px4s_trailing_tabs_are_not_part_of_its_messages():
    # Real PX4 SITL sends "Armed by external command\t" (seen over MAVSDK 4.x).
    streams = MavsdkSwarm(URLS[:1], timeouts=MavsdkTimeouts()).vehicles[0]._streams
    streams._keep_message(status_text("INFO", "Armed by external command\t"), 1.0)
    streams._keep_message(status_text("CRITICAL", "Failsafe activated\n"), 2.0)
    assert [m.text for m in streams.take_messages()] == ["Armed by external command", "Failsafe activated"]
    assert streams.reason(0.0) == '; PX4 said: "Failsafe activated"'
