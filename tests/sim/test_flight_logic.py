"""PX4 mode rules, message rates and faults, stepped in simulated time (deterministic, no sockets)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarmctl.sim.autopilot import OFFBOARD_RESUME_S
from swarmctl.sim.geo import geodetic_to_ned
from swarmctl.sim.px4 import MAV, Px4Mode, custom_mode_for

ACCEPTED = MAV.MAV_RESULT_ACCEPTED
REJECTED = MAV.MAV_RESULT_TEMPORARILY_REJECTED
ARM = MAV.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = MAV.MAV_CMD_DO_SET_MODE


def heartbeat(o, k: int = 0):
    return o.messages(k, "HEARTBEAT")[-1]


def test_boot_then_ready_heartbeat_and_health(offline) -> None:
    o = offline(1)
    o.advance(0.5)
    hb = heartbeat(o)
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode) == (2, 12, 29, 50593792)
    assert hb.system_status == MAV.MAV_STATE_UNINIT
    assert (
        not o.messages(0, "SYS_STATUS")[-1].onboard_control_sensors_health & MAV.MAV_SYS_STATUS_PREARM_CHECK
    )
    assert o.command(0, ARM, 1) == [REJECTED]
    o.advance(1.5)
    assert heartbeat(o).system_status == MAV.MAV_STATE_STANDBY
    status = o.messages(0, "SYS_STATUS")[-1]
    assert status.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_PREARM_CHECK
    assert status.onboard_control_sensors_present & MAV.MAV_SYS_STATUS_SENSOR_GPS
    assert len(o.messages(0, "GPS_GLOBAL_ORIGIN")) == 1


def test_stream_rates_follow_px4_and_set_message_interval(offline) -> None:
    o = offline(1)
    o.advance(1.0)
    assert o.command(0, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1e6) == [
        ACCEPTED
    ]
    assert o.command(0, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_VFR_HUD, -1) == [ACCEPTED]
    assert o.command(0, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1e6) == [MAV.MAV_RESULT_DENIED]
    start = o.now
    o.advance(10.0)
    counts = {
        kind: len(o.messages(0, kind, since=start + 1e-9))
        for kind in (
            "ATTITUDE",
            "GLOBAL_POSITION_INT",
            "LOCAL_POSITION_NED",
            "GPS_RAW_INT",
            "HEARTBEAT",
            "EXTENDED_SYS_STATE",
            "VFR_HUD",
            "BATTERY_STATUS",
        )
    }
    expected = {
        "ATTITUDE": 1000,
        "GLOBAL_POSITION_INT": 500,
        "LOCAL_POSITION_NED": 300,
        "GPS_RAW_INT": 80,
        "HEARTBEAT": 10,
        "EXTENDED_SYS_STATE": 10,
        "VFR_HUD": 0,
        "BATTERY_STATUS": 5,
    }
    # Over 10 s a stream sends rate * 10 messages, +-1 for where the window cuts its phase.
    assert counts == {kind: pytest.approx(count, abs=1) for kind, count in expected.items()}


def test_request_message_and_ack_addressing(offline) -> None:
    o = offline(1)
    before = len(o.sent[0])
    assert o.command(0, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == [ACCEPTED]
    ack = next(m for _, m in o.sent[0][before:] if m.get_type() == "COMMAND_ACK")
    assert (ack.command, ack.target_system, ack.target_component) == (512, 245, 190)
    version = o.messages(0, "AUTOPILOT_VERSION")[-1]
    assert version.capabilities & MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.capabilities & MAV.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    assert o.command(0, MAV.MAV_CMD_DO_CHANGE_SPEED, 1, 2) == [MAV.MAV_RESULT_UNSUPPORTED]


def test_commands_for_another_sysid_are_ignored(offline) -> None:
    o = offline(2)
    o.advance(1.1)
    assert o.command(0, ARM, 1, target=2) == []
    assert o.swarm.vehicles[0].ignored_for_other_sysid == 1
    assert not o.swarm.vehicles[0].armed
    assert o.command(1, ARM, 1, target=2) == [ACCEPTED]
    assert o.swarm.vehicles[1].armed and not o.swarm.vehicles[0].armed
    assert o.command(0, ARM, 1, target=0) == [ACCEPTED]  # broadcast is for everyone


def test_parameter_protocol(offline) -> None:
    o = offline(1, params={"COM_OBL_RC_ACT": 5})
    o.send(0, "param_request_read", 1, 1, b"COM_OBL_RC_ACT", -1)
    value = o.messages(0, "PARAM_VALUE")[-1]
    assert (value.param_id, value.param_type) == ("COM_OBL_RC_ACT", MAV.MAV_PARAM_TYPE_INT32)
    assert value.param_value == 5 * 2.0**-149
    o.send(0, "param_set", 1, 1, b"MIS_TAKEOFF_ALT", 4.0, MAV.MAV_PARAM_TYPE_REAL32)
    echo = o.messages(0, "PARAM_VALUE")[-1]
    assert (echo.param_id, echo.param_value) == ("MIS_TAKEOFF_ALT", 4.0)
    assert o.swarm.vehicles[0].params["MIS_TAKEOFF_ALT"] == 4.0
    o.send(0, "param_request_list", 1, 1)
    listed = o.messages(0, "PARAM_VALUE")[-echo.param_count :]
    assert {m.param_index for m in listed} == set(range(echo.param_count))
    n_values = len(o.messages(0, "PARAM_VALUE"))
    o.send(0, "param_request_read", 1, 1, b"NO_SUCH_PARAM", -1)
    assert len(o.messages(0, "PARAM_VALUE")) == n_values


def test_takeoff_climbs_to_mis_takeoff_alt_then_holds(offline) -> None:
    o = offline(1, params={"MIS_TAKEOFF_ALT": 4.0})
    o.arm_and_take_off()
    vehicle = o.swarm.vehicles[0]
    assert -vehicle.position_ned[2] == pytest.approx(4.0, abs=0.1)
    o.advance(10.0)
    assert -vehicle.position_ned[2] == pytest.approx(4.0, abs=0.01)
    landed_states = [m.landed_state for m in o.messages(0, "EXTENDED_SYS_STATE")]
    assert [s for i, s in enumerate(landed_states) if i == 0 or s != landed_states[i - 1]] == [
        MAV.MAV_LANDED_STATE_ON_GROUND,
        MAV.MAV_LANDED_STATE_TAKEOFF,
        MAV.MAV_LANDED_STATE_IN_AIR,
    ]
    modes = [(m.base_mode, m.custom_mode, m.system_status) for m in o.messages(0, "HEARTBEAT")]
    assert (157, 33816576, 4) in modes and modes[-1] == (157, 50593792, 4)
    texts = [t for _, t in o.texts(0)]
    assert texts[:3] == [
        "Armed by external command",
        "Using default takeoff altitude: 4.0 m",
        "Takeoff detected",
    ]


def test_offboard_needs_a_setpoint_stream_and_follows_velocity(offline) -> None:
    o = offline(1)
    o.arm_and_take_off()
    assert o.command(0, SET_MODE, 129, 6, 0) == [REJECTED, REJECTED]
    o.setpoint_velocity(0, 2.0, 0.0, 0.0)
    assert o.command(0, SET_MODE, 129, 6, 0) == [ACCEPTED, ACCEPTED]  # PX4 acknowledges twice
    o.fly_velocity(0, 6.0, (2.0, 0.0, 0.0))
    vehicle = o.swarm.vehicles[0]
    assert vehicle.mode is Px4Mode.OFFBOARD
    # PX4's velocity loop: P against drag gets two thirds of the way at once, the integral closes the rest over
    # seconds (real PX4 SITL: 2.49 m/s of 3 m/s after 4 s).
    assert 1.6 < vehicle.velocity_ned[0] < 2.01
    assert np.allclose(vehicle.velocity_ned[1:], 0.0, atol=0.02)
    hb = heartbeat(o)
    assert (hb.base_mode, hb.custom_mode) == (145, 393216)
    lpn = o.messages(0, "LOCAL_POSITION_NED")[-1]
    assert lpn.vx == pytest.approx(vehicle.velocity_ned[0], abs=0.05)


@pytest.mark.parametrize(("rc_act", "failsafe_mode"), [(0, Px4Mode.RETURN_TO_LAUNCH), (5, Px4Mode.HOLD)])
def test_offboard_loss_failsafe_and_automatic_resume(offline, rc_act: int, failsafe_mode: Px4Mode) -> None:
    o = offline(1, params={"COM_OBL_RC_ACT": rc_act})
    o.arm_and_take_off()
    o.setpoint_velocity(0, 1.0, 0.0, 0.0)
    o.command(0, SET_MODE, 129, 6, 0)
    o.fly_velocity(0, 2.0, (1.0, 0.0, 0.0))
    vehicle = o.swarm.vehicles[0]
    last = vehicle.autopilot.last_setpoint_s
    o.advance(last + 0.95 - o.now)
    assert vehicle.mode is Px4Mode.OFFBOARD
    o.advance(0.1)
    assert vehicle.mode is failsafe_mode
    o.advance(0.5)
    hb = heartbeat(o)
    assert (hb.custom_mode, hb.system_status) == (custom_mode_for(failsafe_mode), MAV.MAV_STATE_CRITICAL)
    assert "Failsafe activated" in [t for _, t in o.texts(0)]
    o.fly_velocity(0, OFFBOARD_RESUME_S - 0.1, (1.0, 0.0, 0.0))
    assert vehicle.mode is failsafe_mode
    o.fly_velocity(0, 0.2, (1.0, 0.0, 0.0))
    assert vehicle.mode is Px4Mode.OFFBOARD
    o.fly_velocity(0, 1.1, (1.0, 0.0, 0.0))
    assert heartbeat(o).system_status == MAV.MAV_STATE_ACTIVE


def test_takeoff_race_offboard_request_lost_to_hold(offline) -> None:
    o = offline(1)
    o.advance(1.1)
    o.command(0, ARM, 1)
    o.command(0, MAV.MAV_CMD_NAV_TAKEOFF)
    vehicle = o.swarm.vehicles[0]
    while -vehicle.position_ned[2] < 2.5 - 0.2:
        o.advance(0.01)
    o.setpoint_velocity(0, 0.0, 0.0, 0.0)
    assert o.command(0, SET_MODE, 129, 6, 0) == [ACCEPTED, ACCEPTED]
    o.fly_velocity(0, 2.0, (0.0, 0.0, 0.0))
    assert vehicle.mode is Px4Mode.HOLD  # acknowledged, but the takeoff-complete switch won
    assert o.command(0, SET_MODE, 129, 6, 0) == [ACCEPTED, ACCEPTED]
    assert vehicle.mode is Px4Mode.OFFBOARD


def test_land_auto_disarm_and_home_moves_to_the_landing_point(offline) -> None:
    o = offline(1)
    o.arm_and_take_off()
    o.setpoint_velocity(0, 2.0, 0.0, 0.0)
    o.command(0, SET_MODE, 129, 6, 0)
    o.fly_velocity(0, 3.0, (2.0, 0.0, 0.0))
    assert o.command(0, MAV.MAV_CMD_NAV_LAND) == [ACCEPTED]
    vehicle = o.swarm.vehicles[0]
    for _ in range(400):
        o.advance(0.1)
        if not vehicle.armed:
            break
    texts = {text: t for t, text in o.texts(0)}
    assert texts["Disarmed by landing"] - texts["Landing detected"] == pytest.approx(2.0, abs=0.02)
    assert vehicle.mode is Px4Mode.HOLD and not vehicle.autopilot.in_air
    o.advance(2.5)
    home = o.messages(0, "HOME_POSITION")[-1]
    assert home.x == pytest.approx(vehicle.position_ned[0], abs=1e-4) and home.x > 3.5
    assert heartbeat(o).system_status == MAV.MAV_STATE_STANDBY


def test_rtl_returns_home_and_lands(offline) -> None:
    o = offline(1)
    o.arm_and_take_off()
    o.setpoint_velocity(0, 3.0, 0.0, 0.0)
    o.command(0, SET_MODE, 129, 6, 0)
    o.fly_velocity(0, 4.0, (3.0, 0.0, 0.0))
    assert o.command(0, MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH) == [ACCEPTED]
    vehicle = o.swarm.vehicles[0]
    for _ in range(600):
        o.advance(0.1)
        if not vehicle.armed:
            break
    assert not vehicle.armed
    assert np.hypot(*vehicle.position_ned[:2]) < 1.0
    assert "RTL: land at destination" in [t for _, t in o.texts(0)]


def test_preflight_auto_disarm_and_disarm_in_air_needs_force(offline) -> None:
    o = offline(1)
    o.advance(1.1)
    o.command(0, ARM, 1)
    o.advance(9.8)
    vehicle = o.swarm.vehicles[0]
    assert vehicle.armed
    o.advance(0.3)
    assert not vehicle.armed
    assert o.texts(0)[-1][1] == "Disarmed by auto preflight disarming"
    o.arm_and_take_off()
    assert o.command(0, ARM, 0) == [REJECTED]
    assert o.command(0, ARM, 0, 21196) == [ACCEPTED]
    o.advance(3.0)
    assert vehicle.position_ned[2] == 0.0  # motors off: it came down


def test_gps_positions_place_vehicles_on_their_spawn_grid(offline) -> None:
    o = offline(4, spacing_m=5.0)
    o.advance(1.5)
    first = o.messages(0, "GLOBAL_POSITION_INT")[-1]
    origin = (first.lat * 1e-7, first.lon * 1e-7, first.alt * 1e-3)
    for k, expected in enumerate([(0, 0), (5, 0), (0, 5), (5, 5)]):
        gpi = o.messages(k, "GLOBAL_POSITION_INT")[-1]
        ned = geodetic_to_ned(origin, np.array([gpi.lat * 1e-7, gpi.lon * 1e-7, gpi.alt * 1e-3]))
        assert np.allclose(ned[:2], expected, atol=0.02)
        assert o.messages(k, "LOCAL_POSITION_NED")[-1].x == 0.0  # each local frame starts at its own spawn


def test_faults_refuse_drop_freeze_nan_kill(offline) -> None:
    o = offline(1)
    o.advance(1.1)
    vehicle = o.swarm.vehicles[0]
    vehicle.refuse_command(ARM, times=2)
    assert [o.command(0, ARM, 1) for _ in range(3)] == [[REJECTED], [REJECTED], [ACCEPTED]]

    vehicle.drop_link(1.0)
    n_sent = len(o.sent[0])
    o.advance(0.5)
    assert len(o.sent[0]) == n_sent
    vehicle.datagram_received(o.gcs.raw("command_long", 1, 1, ARM, 0, 0, 0, 0, 0, 0, 0, 0), ("127.0.0.1", 1))
    assert vehicle.armed  # the disarm never arrived
    o.advance(0.6)
    assert o.messages(0, "HEARTBEAT", since=o.now - 0.5)  # the link is back

    vehicle.freeze_telemetry(1.0, repeat=True)
    start = o.now
    o.advance(1.0)
    frozen = o.messages(0, "LOCAL_POSITION_NED", since=start + 1e-9)
    assert len(frozen) == 30 and len({m.time_boot_ms for m in frozen}) == 1
    vehicle.freeze_telemetry(1.0)
    start = o.now
    o.advance(1.0)
    assert o.messages(0, "LOCAL_POSITION_NED", since=start + 1e-9) == []
    assert len(o.messages(0, "HEARTBEAT", since=start + 1e-9)) == 1

    vehicle.nan_telemetry(0.5)
    start = o.now
    o.advance(0.5)
    assert all(math.isnan(m.x) for m in o.messages(0, "LOCAL_POSITION_NED", since=start + 1e-9))
    assert o.messages(0, "GLOBAL_POSITION_INT", since=start + 1e-9) == []

    vehicle.kill()
    n_sent = len(o.sent[0])
    o.advance(2.0)
    assert len(o.sent[0]) == n_sent


def test_gust_in_hold_gives_the_p_controller_offset(offline) -> None:
    o = offline(1)
    o.arm_and_take_off()
    vehicle = o.swarm.vehicles[0]
    hold_n = vehicle.position_ned[0]
    vehicle.gust((1.0, 0.0, 0.0), duration_s=20.0)
    o.advance(15.0)
    # Steady state of x' = Kp (x_hold - x) + w: offset w / Kp with MPC_XY_P = 0.95.
    assert vehicle.position_ned[0] - hold_n == pytest.approx(1.0 / 0.95, abs=0.02)
    o.advance(20.0)
    assert vehicle.position_ned[0] - hold_n == pytest.approx(0.0, abs=0.02)


def test_px4_velocity_gains_and_estimator_drift_are_simulator_settings(offline) -> None:
    # --param MPC_XY_VEL_P_ACC means what it means on PX4: the gain of the simulated velocity loop.
    o = offline(2, params={"MPC_XY_VEL_P_ACC": 3.0, "MPC_Z_VEL_I_ACC": 1.0}, estimator_drift_mps=0.2)
    dyn = o.swarm.dynamics.params
    assert (dyn.vel_p_xy, dyn.vel_i_z, dyn.vel_i_xy) == (3.0, 1.0, 0.4)
    assert dyn.estimator_drift_std_mps == 0.2
    assert o.swarm.vehicles[0].autopilot.param("MPC_XY_VEL_P_ACC") == 3.0


def test_rows_layout_spawns_like_a_missions_grid() -> None:
    from swarmctl.sim.swarm import spawn_offsets
    from swarmctl.vehicles.mock import spawn_positions

    mock = spawn_positions(5, "grid", 3.0)
    assert np.allclose(spawn_offsets(5, 3.0, "rows"), mock - mock[0])
