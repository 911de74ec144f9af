"""The MAVSDK backend end to end: real MAVSDK (one shared core) against the PX4-like simulator over UDP.

Every await is bounded (the backend's own timeouts, plus ``asyncio.timeout`` around the waits here), and no
assertion is about speed: a hang fails as a timeout, a wrong behaviour fails its assertion.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager

import numpy as np
import pytest

from swarmctl.errors import CommandRefused, ConfigError, ConnectError, NoAnswer
from swarmctl.frames import GeoPoint, geodetic_to_ned
from swarmctl.mission.replay import build_fleet
from swarmctl.shell import shell_mission
from swarmctl.sim.px4 import MAV
from swarmctl.sim.swarm import SimSwarm, free_udp_port_block
from swarmctl.sim.vehicle import SimVehicle
from swarmctl.vehicles.base import FlightMode, LandedState
from swarmctl.vehicles.mavsdk import MavsdkSwarm, MavsdkTimeouts, MavsdkVehicle, px4_sitl_urls

pytestmark = [pytest.mark.slow, pytest.mark.timeout(90)]

HOME = (47.397742, 8.545594, 488.0)
MISSION_ORIGIN = GeoPoint(*HOME)
SPACING_M = 6.0
ALTITUDE_M = 3.0


async def wait_until(condition: Callable[[], bool], timeout_s: float, what: str) -> None:
    try:
        async with asyncio.timeout(timeout_s):
            while not condition():
                await asyncio.sleep(0.05)
    except TimeoutError:
        raise AssertionError(f"not within {timeout_s} s: {what}") from None


async def stream(vehicles: list[MavsdkVehicle], velocity: tuple[float, float, float], seconds: float) -> None:
    """Send a velocity setpoint to every vehicle at 20 Hz for ``seconds``, as the fleet loop would."""
    for _ in range(round(seconds * 20)):
        await asyncio.gather(*(v.set_velocity_ned(velocity, 0.0) for v in vehicles))
        await asyncio.sleep(0.05)


@asynccontextmanager
async def one_connected_vehicle(
    params: dict[str, float] | None = None, telemetry_rate_hz: float | None = None
) -> AsyncIterator[tuple[SimVehicle, MavsdkVehicle]]:
    """One simulated PX4 (with ``params``) and its MAVSDK vehicle, connected."""
    base = free_udp_port_block(1, host="0.0.0.0")
    async with (
        SimSwarm(1, base_port=base, home=HOME, params=params) as sim,
        MavsdkSwarm(px4_sitl_urls(1, base), origin=MISSION_ORIGIN, telemetry_rate_hz=telemetry_rate_hz) as swarm,
    ):
        (vehicle,) = swarm.vehicles
        await vehicle.connect(timeout_s=15.0)
        yield sim.vehicles[0], vehicle



def px4_step_response(seconds: float) -> tuple[float, float]:
    """Velocity and distance after ``seconds`` of a 1 m/s setpoint from a hover, as PX4's loop flies it."""
    from swarmctl.control.dynamics import PointMassDynamics

    dyn = PointMassDynamics(np.array([[0.0, 0.0, -10.0]]))
    for _ in range(round(seconds / 0.01)):
        dyn.step(np.array([[1.0, 0.0, 0.0]]), 0.01)
    return float(dyn.velocity[0, 0]), float(dyn.position[0, 0])

def truth_in_common_frame(sim: SimSwarm, origin: GeoPoint) -> np.ndarray:
    return geodetic_to_ned([GeoPoint(*v.global_position) for v in sim.vehicles], origin)


def telemetry_positions(vehicles: list[MavsdkVehicle]) -> np.ndarray:
    return np.array([v.telemetry.position_ned for v in vehicles])


async def test_swarm_flies_in_the_common_frame() -> None:
    n = 3
    base = free_udp_port_block(n, host="0.0.0.0")
    async with (
        SimSwarm(n, base_port=base, home=HOME, spacing_m=SPACING_M) as sim,
        MavsdkSwarm(px4_sitl_urls(n, base), origin=MISSION_ORIGIN) as swarm,
    ):
        vehicles = swarm.vehicles
        await asyncio.gather(*(v.connect(timeout_s=15.0) for v in vehicles))
        assert [v.sysid for v in vehicles] == [1, 2, 3]
        assert swarm.origin == MISSION_ORIGIN
        for v in vehicles:
            t = v.telemetry
            assert t.connected and not t.armed and t.landed
            assert t.flight_mode is FlightMode.HOLD and t.landed_state is LandedState.ON_GROUND
            assert t.timestamp_s <= asyncio.get_running_loop().time()
        # Spawned on a 2x2 grid filled north first, each in its own local frame: in the common frame the
        # positions are the spawn offsets (to the 1e-7 degree resolution of GLOBAL_POSITION_INT, ~1 cm).
        spawn = np.array([[0.0, 0.0, 0.0], [SPACING_M, 0.0, 0.0], [0.0, SPACING_M, 0.0]])
        np.testing.assert_allclose(telemetry_positions(vehicles), spawn, atol=0.03)

        # Offboard without a setpoint stream is refused, by us as by PX4, and nothing is sent.
        with pytest.raises(CommandRefused, match="uav1: offboard start refused: no velocity setpoint"):
            await vehicles[0].start_offboard()
        assert sim.vehicles[0].mode.name != "OFFBOARD"

        await asyncio.gather(*(v.arm() for v in vehicles))
        await asyncio.gather(*(v.takeoff(ALTITUDE_M) for v in vehicles))
        for v in vehicles:
            # takeoff returns only once AUTO.TAKEOFF has ended in HOLD at altitude.
            assert v.telemetry.flight_mode is FlightMode.HOLD and v.telemetry.in_air
            assert v.relative_altitude_m >= ALTITUDE_M - 0.5

        await stream(vehicles, (0.0, 0.0, 0.0), 0.2)
        await asyncio.gather(*(v.start_offboard() for v in vehicles))
        assert all(v.telemetry.flight_mode is FlightMode.OFFBOARD for v in vehicles)
        assert all(s.mode.name == "OFFBOARD" for s in sim.vehicles)

        before = telemetry_positions(vehicles)
        started = asyncio.get_running_loop().time()
        await stream(vehicles, (1.0, -0.5, 0.0), 3.0)
        streamed_s = asyncio.get_running_loop().time() - started  # >= 3 s: this machine wakes sleeps late
        # While moving: our positions agree with the simulator's truth in the common frame.
        np.testing.assert_allclose(
            telemetry_positions(vehicles), truth_in_common_frame(sim, swarm.origin), atol=0.5
        )
        # What PX4's velocity loop (the simulator's model) flies in that time from a hover, for the tolerances.
        velocity_1, distance_1 = px4_step_response(streamed_s)
        velocities = np.array([v.telemetry.velocity_ned for v in vehicles])
        np.testing.assert_allclose(velocities, np.tile([velocity_1, -0.5 * velocity_1, 0.0], (n, 1)), atol=0.15)
        moved = telemetry_positions(vehicles) - before
        # Everyone moved the same way, north-west-ish, as far as PX4's loop flies a (1, -0.5) m/s setpoint.
        np.testing.assert_allclose(moved - moved.mean(axis=0), 0.0, atol=0.1)
        assert distance_1 - 0.4 < moved[0, 0] < distance_1 + 0.3
        assert -(distance_1 + 0.3) / 2 < moved[0, 1] < -(distance_1 - 0.4) / 2

        await stream(vehicles, (0.0, 0.0, 0.0), 1.0)
        await vehicles[2].stop_offboard()
        assert vehicles[2].telemetry.flight_mode is FlightMode.HOLD
        await asyncio.gather(*(v.hold() for v in vehicles[:2]))
        await wait_until(
            lambda: all(v.telemetry.flight_mode is FlightMode.HOLD for v in vehicles), 3.0, "all in HOLD"
        )
        held = telemetry_positions(vehicles)
        await asyncio.sleep(1.0)
        np.testing.assert_allclose(telemetry_positions(vehicles), held, atol=0.3)  # hold means holding

        await asyncio.gather(*(v.land() for v in vehicles))
        await wait_until(lambda: all(v.telemetry.landed for v in vehicles), 20.0, "all landed")
        await wait_until(lambda: not any(v.telemetry.armed for v in vehicles), 6.0, "auto-disarm")
        np.testing.assert_allclose(
            telemetry_positions(vehicles), truth_in_common_frame(sim, swarm.origin), atol=0.5
        )
        assert np.all(np.abs(telemetry_positions(vehicles)[:, 2]) < 0.3)  # back on the ground


async def test_origin_is_the_first_vehicle_of_the_list_whoever_connects_first_and_sysid_none_adopts() -> None:
    base = free_udp_port_block(2, host="0.0.0.0")
    async with SimSwarm(2, base_port=base, home=HOME, spacing_m=SPACING_M) as sim:
        urls = px4_sitl_urls(2, base)
        async with MavsdkSwarm(urls, sysids=[1, None]) as swarm:
            first, second = swarm.vehicles
            await second.connect(timeout_s=15.0)  # sysid=None: adopts the autopilot nobody else expects
            assert second.sysid == 2
            assert swarm.origin is None  # not the second vehicle's place: the frame must not depend on timing
            assert np.isnan(second.telemetry.position_ned).all()
            await first.connect(timeout_s=15.0)
            np.testing.assert_allclose(
                geodetic_to_ned(swarm.origin, GeoPoint(*sim.origins[0])), [0.0, 0.0, 0.0], atol=0.02
            )
            # The second vehicle spawned SPACING_M north of the first.
            np.testing.assert_allclose(first.telemetry.position_ned, [0.0, 0.0, 0.0], atol=0.03)
            np.testing.assert_allclose(second.telemetry.position_ned, [SPACING_M, 0.0, 0.0], atol=0.03)


async def test_a_mission_origin_far_from_the_vehicles_is_refused() -> None:
    base = free_udp_port_block(1, host="0.0.0.0")
    wrong = GeoPoint(HOME[0], HOME[1], 0.0)  # "ground level" instead of metres above mean sea level
    async with SimSwarm(1, base_port=base, home=HOME) as _sim, MavsdkSwarm(px4_sitl_urls(1, base), origin=wrong) as swarm:
        said = r"uav1: 0 m from the mission origin and 488.0 m above it \(origin.alt is metres above sea level\)"
        with pytest.raises(ConfigError, match=said):
            await swarm.vehicles[0].connect(timeout_s=15.0)


async def test_vehicle_that_never_appears_is_named_and_the_others_fly() -> None:
    base = free_udp_port_block(3, host="0.0.0.0")
    async with (
        SimSwarm(2, base_port=base, home=HOME) as sim,
        MavsdkSwarm(px4_sitl_urls(3, base), origin=MISSION_ORIGIN) as swarm,
    ):
        # The missing vehicle's timeout is how long the test waits; the others get room for a slow machine.
        results = await asyncio.gather(
            *(v.connect(timeout_s=6.0 if k == 2 else 20.0) for k, v in enumerate(swarm.vehicles)),
            return_exceptions=True,
        )
        assert results[:2] == [None, None]
        assert isinstance(results[2], ConnectError)
        assert results[2].vehicle == "uav3"
        assert str(results[2]).endswith(f"waited for a heartbeat (from sysid 3 on udpin://0.0.0.0:{base + 2})")
        assert swarm.vehicles[0].telemetry.connected and not swarm.vehicles[2].telemetry.connected
        assert sim.vehicles[0].armed is False


async def test_the_swarm_asks_each_vehicle_for_its_stream_rates_and_a_refusal_is_a_warning(
    caplog: pytest.LogCaptureFixture,
) -> None:
    streams = {
        MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1, MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 1.0,
        MAV.MAVLINK_MSG_ID_ATTITUDE: 1.0, MAV.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 1.0,
        MAV.MAVLINK_MSG_ID_ALTITUDE: 1.0, MAV.MAVLINK_MSG_ID_VFR_HUD: 1.0, MAV.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    }
    async with one_connected_vehicle(telemetry_rate_hz=10.0) as (px4, vehicle):
        assert {mid: px4._intervals[mid] for mid in streams} == pytest.approx(streams)
        assert vehicle.stream_rates_refused == []
        before = vehicle.telemetry.timestamp_s
        await asyncio.sleep(0.5)  # the samples keep coming, at the lean rate
        assert vehicle.telemetry.timestamp_s > before
    async with one_connected_vehicle() as (px4, vehicle):  # one vehicle: PX4's own rates, nothing asked
        assert px4._intervals[MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] == pytest.approx(1 / 50)
        assert px4._intervals[MAV.MAVLINK_MSG_ID_ATTITUDE] == pytest.approx(1 / 100)
    base = free_udp_port_block(1, host="0.0.0.0")
    async with (
        SimSwarm(1, base_port=base, home=HOME) as sim,
        MavsdkSwarm(px4_sitl_urls(1, base), origin=MISSION_ORIGIN, telemetry_rate_hz=10.0) as swarm,
    ):
        sim.vehicles[0].refuse_command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, times=100, result=MAV.MAV_RESULT_DENIED)
        with caplog.at_level(logging.WARNING, logger="swarmctl.vehicles.mavsdk.vehicle"):
            await swarm.vehicles[0].connect(timeout_s=15.0)  # connects all the same
        refused = ["position", "position_velocity_ned", "attitude_euler", "attitude_quaternion", "altitude",
                   "fixedwing_metrics", "gps_info"]
        assert swarm.vehicles[0].stream_rates_refused == refused
        assert "uav1: set position rate to 10 Hz refused: COMMAND_DENIED; it keeps PX4's own rate" in caplog.text


async def test_a_connect_that_times_out_on_unanswered_rate_requests_says_so() -> None:
    # Seen at N = 100 on a slow machine: discovered, then every rate request unanswered until the connect's
    # bound, which was reported as a wait for a heartbeat.
    base = free_udp_port_block(1, host="0.0.0.0")
    async with (
        SimSwarm(1, base_port=base, home=HOME) as sim,
        MavsdkSwarm(px4_sitl_urls(1, base), origin=MISSION_ORIGIN, telemetry_rate_hz=10.0) as swarm,
    ):
        px4 = sim.vehicles[0]
        answer = px4._handlers["COMMAND_LONG"]
        px4._handlers["COMMAND_LONG"] = lambda msg, now: (
            None if msg.command == MAV.MAV_CMD_SET_MESSAGE_INTERVAL else answer(msg, now)
        )
        with pytest.raises(ConnectError) as info:
            await swarm.vehicles[0].connect(timeout_s=3.0)
        assert str(info.value) == (
            f"uav1: not ready within 3 s: waited for the answers to its stream-rate requests "
            f"(sysid 1 on udpin://0.0.0.0:{base})"
        )


async def test_the_fleet_sends_every_vehicles_setpoint_through_the_swarms_batch() -> None:
    base = free_udp_port_block(2, host="0.0.0.0")
    async with (
        SimSwarm(2, base_port=base, home=HOME, spacing_m=SPACING_M) as sim,
        MavsdkSwarm(px4_sitl_urls(2, base), origin=MISSION_ORIGIN) as swarm,
    ):
        await asyncio.gather(*(v.connect(timeout_s=15.0) for v in swarm.vehicles))
        fleet = build_fleet(shell_mission(2), swarm.vehicles)
        batch, rows = fleet.state.batch  # type: ignore[misc]
        assert batch is swarm and rows.tolist() == [0, 1]
        arrays = batch.telemetry_arrays(rows)  # every position projected at once, as each vehicle's own
        assert np.allclose(arrays.position_ned, telemetry_positions(swarm.vehicles), atol=1e-6)
        assert np.isfinite(arrays.position_ned).all()
        assert arrays.armed.tolist() == [False, False] and arrays.connected.tolist() == [True, True]
        await batch.set_velocities_ned(rows, np.array([[0.5, 0.0, 0.0], [0.0, -0.5, 0.0]]), 90.0)
        await wait_until(
            lambda: all(v.autopilot.setpoint is not None for v in sim.vehicles), 3.0, "both setpoints in the sim"
        )
        assert [tuple(v.autopilot.setpoint.velocity) for v in sim.vehicles] == [(0.5, 0.0, 0.0), (0.0, -0.5, 0.0)]
        swarm.vehicles[1].set_velocity_ned = swarm.vehicles[1].set_velocity_ned  # type: ignore[method-assign]
        assert swarm.vehicles[1].batch() is None  # replaced: the fleet drives it through what was put there


async def test_refused_command_keeps_the_result_name() -> None:
    async with one_connected_vehicle() as (px4, vehicle):
        px4.refuse_command(
            MAV.MAV_CMD_COMPONENT_ARM_DISARM, times=1, result=MAV.MAV_RESULT_DENIED
        )
        with pytest.raises(CommandRefused, match=r"uav1: arm refused: COMMAND_DENIED"):
            await vehicle.arm()
        assert not px4.armed
        await vehicle.arm()  # the refusal was one-off
        await wait_until(lambda: vehicle.telemetry.armed, 3.0, "armed in telemetry")


async def test_px4s_status_texts_arrive_and_a_refusal_quotes_px4s_reason() -> None:
    async with one_connected_vehicle() as (px4, vehicle):
        vehicle.take_messages()  # whatever PX4 said while booting
        # On the ground, disarmed, in LAND: PX4 takes the mode, says so, and refuses to arm in it, saying why.
        await vehicle.land()
        with pytest.raises(CommandRefused) as refused:
            await vehicle.arm()
        assert not px4.armed
        error = str(refused.value)
        assert error.startswith("uav1: arm refused: "), error
        assert error.endswith('; PX4 said: "Arming denied: not in an armable mode"'), error
        await wait_until(lambda: len(vehicle.messages) >= 2, 3.0, "both status texts")
        said = [(m.severity, m.text) for m in vehicle.take_messages()]
        assert said == [("INFO", "Landing at current position"), ("CRITICAL", "Arming denied: not in an armable mode")]
        assert vehicle.take_messages() == []


async def test_mavsdk_waits_per_send_as_long_as_the_swarm_says() -> None:
    # MAVSDK sends a command 4 times, waiting command_attempt_s after each: set on the core through its C API
    # (the Python binding does not wrap it). At MAVSDK's own 0.5 s an unanswered land fails after 2 s.
    base = free_udp_port_block(1, host="0.0.0.0")
    timeouts = MavsdkTimeouts(command_attempt_s=1.0, command_s=8.0)
    async with (
        SimSwarm(1, base_port=base, home=HOME) as sim,
        MavsdkSwarm(px4_sitl_urls(1, base), origin=MISSION_ORIGIN, timeouts=timeouts) as swarm,
    ):
        (vehicle,) = swarm.vehicles
        await vehicle.connect(timeout_s=15.0)
        sim.vehicles[0].drop_link(30.0)
        loop = asyncio.get_running_loop()
        started = loop.time()
        with pytest.raises(NoAnswer, match=r"uav1: land: no answer \(TIMEOUT\)"):  # MAVSDK's, not our 8 s
            await vehicle.land()
        assert loop.time() - started >= 3.5


async def test_offboard_lost_at_the_end_of_takeoff_is_confirmed_and_retried(
    caplog: pytest.LogCaptureFixture,
) -> None:
    # PX4 acknowledged an OFFBOARD request sent during the last part of the climb, then switched to HOLD anyway.
    async with one_connected_vehicle() as (px4, vehicle):
        await vehicle.arm()
        # Take off around the backend's wait, to ask for offboard in the race window on purpose.
        action = vehicle._action
        assert action is not None
        await action.set_takeoff_altitude(ALTITUDE_M)
        await action.takeoff()
        await wait_until(lambda: vehicle.relative_altitude_m >= ALTITUDE_M - 0.22, 15.0, "end of the climb")
        await vehicle.set_velocity_ned((0.0, 0.0, 0.0), 0.0)
        # One start_offboard asks once; the fleet's retry (with backoff) is the one retry layer.
        fleet = build_fleet(shell_mission(1), [vehicle])
        with caplog.at_level(logging.WARNING, logger="swarmctl.vehicles.mavsdk"):
            await fleet.each_or_raise("offboard start", lambda v: v.start_offboard(), fleet.settings.command_retries)
        assert vehicle.telemetry.flight_mode is FlightMode.OFFBOARD
        assert px4.mode.name == "OFFBOARD"
        assert any("attempt 1" in r.getMessage() for r in caplog.records), "the first request should be lost"


async def test_link_loss_shows_as_disconnected_and_offboard_resumes() -> None:
    async with one_connected_vehicle({"COM_OBL_RC_ACT": 5}) as (px4, vehicle):
        await vehicle.arm()
        await vehicle.takeoff(2.0)
        await stream([vehicle], (0.0, 0.0, 0.0), 0.2)
        await vehicle.start_offboard()
        px4.drop_link()
        # Setpoint calls keep "succeeding" on a dead link; only the connection state tells. The stream
        # outlasts every wait below (cancelled at the end): setpoints must still flow when the link returns.
        sender = asyncio.create_task(stream([vehicle], (0.0, 0.0, 0.0), 60.0))
        try:
            await wait_until(lambda: not vehicle.telemetry.connected, 6.0, "link loss seen")
            # Offboard loss with COM_OBL_RC_ACT=5: PX4 holds (this is the simulator's truth, we cannot see it).
            await wait_until(lambda: px4.mode.name == "HOLD", 3.0, "offboard-loss hold")
            px4.restore_link()
            await wait_until(lambda: vehicle.telemetry.connected, 5.0, "link restored")
            # Setpoints never stopped: PX4 re-enters OFFBOARD by itself.
            await wait_until(
                lambda: vehicle.telemetry.flight_mode is FlightMode.OFFBOARD, 5.0, "offboard resumed"
            )
        finally:
            sender.cancel()
            await asyncio.gather(sender, return_exceptions=True)


async def test_duplicate_url_and_port_in_use_are_config_errors() -> None:
    base = free_udp_port_block(1, host="0.0.0.0")
    url = px4_sitl_urls(1, base)[0]
    with pytest.raises(ConfigError, match="one per vehicle"):
        MavsdkSwarm([url, url])
    async with (
        SimSwarm(1, base_port=base, home=HOME),
        MavsdkSwarm([url]) as late,
        MavsdkSwarm([url]) as first,
    ):
        await first.vehicles[0].connect(timeout_s=15.0)
        # The port is ours now: a swarm opened later fails at once, one opened earlier when it connects.
        with pytest.raises(ConfigError, match=f"UDP port {base} is already in use"):
            async with MavsdkSwarm([url]):
                pass
        with pytest.raises(
            ConfigError, match=f"uav1: cannot listen on {url}: UDP port {base} is already in use"
        ):
            await late.vehicles[0].connect(timeout_s=5.0)
        assert first.vehicles[0].telemetry.connected


async def test_a_serial_device_that_is_missing_or_not_a_port_is_said_at_once(tmp_path) -> None:
    missing = f"serial://{tmp_path}/ttyUSB9:57600"
    async with MavsdkSwarm([missing, "serial:///dev/null:57600"]) as swarm:
        with pytest.raises(ConfigError, match=f"uav1: {missing}: no such device {tmp_path}/ttyUSB9; allowed: "):
            await swarm.vehicles[0].connect(timeout_s=15.0)
        with pytest.raises(ConnectError, match="uav2: cannot open serial device /dev/null: CONNECTION_ERROR"):
            await asyncio.wait_for(swarm.vehicles[1].connect(timeout_s=15.0), 5.0)  # at once, not at the timeout


async def test_after_a_disconnect_the_vehicle_keeps_what_it_last_said_with_its_link_down() -> None:
    # As the mock does: the summary's final state of a vehicle disconnected after another's failed connect is
    # what it said last, not "never heard".
    async with one_connected_vehicle() as (_px4, vehicle):
        loop = asyncio.get_running_loop()
        await wait_until(lambda: loop.time() - vehicle.telemetry.timestamp_s < 0.5, 5.0, "fresh telemetry")
        before = vehicle.telemetry
        await vehicle.disconnect()
        after = vehicle.telemetry
        assert not after.connected and after.timestamp_s == before.timestamp_s
        assert after.position_ned == pytest.approx(before.position_ned, abs=0.05)
        assert after.landed and not after.armed


async def test_position_and_velocity_come_in_one_message_and_stall_together() -> None:
    # Both from GLOBAL_POSITION_INT: a stalled LOCAL_POSITION_NED changes nothing, a stalled GLOBAL_POSITION_INT
    # leaves the whole state stale (no position with a velocity from elsewhere, or the other way round).
    async with one_connected_vehicle() as (px4, vehicle):
        loop = asyncio.get_running_loop()
        await wait_until(lambda: loop.time() - vehicle.telemetry.timestamp_s < 0.5, 5.0, "fresh telemetry")
        px4.freeze_telemetry(messages=frozenset({MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED}))
        await asyncio.sleep(1.5)
        assert loop.time() - vehicle.telemetry.timestamp_s < 0.5
        assert all(map(math.isfinite, vehicle.telemetry.velocity_ned))
        stalled_at = loop.time()
        px4.freeze_telemetry(messages=frozenset({MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT}))
        await asyncio.sleep(2.0)
        assert vehicle.telemetry.timestamp_s < stalled_at + 0.1
        assert vehicle._sample("velocity_ned").time_s < stalled_at + 0.1
        assert vehicle.telemetry.connected


async def test_mavsdks_callback_thread_keeps_one_python_thread_state(monkeypatch) -> None:
    """ctypes gives MAVSDK's thread a new Python thread state per callback unless one is kept: the first sample
    keeps it, and every later sample on that thread finds it kept (a thread-local flag survives only on a kept
    state), where before each one made and deleted its own."""
    import threading

    from swarmctl.vehicles.mavsdk import telemetry

    calls: list[tuple[int, bool]] = []  # (thread, did this call keep the state)
    original = telemetry.keep_thread_state

    def watched() -> bool:
        kept_now = original()
        calls.append((threading.get_ident(), kept_now))
        return kept_now

    monkeypatch.setattr(telemetry, "keep_thread_state", watched)
    async with one_connected_vehicle():
        await asyncio.sleep(1.0)
    loop_thread = threading.get_ident()
    threads = {thread for thread, _ in calls}
    assert len(calls) > 50 and loop_thread not in threads  # PX4's rates: ~100 samples a second
    for thread in threads:
        on_thread = [kept for t, kept in calls if t == thread]
        assert on_thread[0] and not any(on_thread[1:]), f"thread {thread}: {on_thread[:5]}..."
