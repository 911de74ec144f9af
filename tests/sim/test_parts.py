"""A swarm simulated in parts: ``--sysids`` hosts some of its vehicles where the whole swarm would put them, and
``--processes`` spreads one swarm over processes that together serve every sysid, and stop together."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from swarmctl.control.dynamics import DynamicsParams
from swarmctl.errors import ConfigError
from swarmctl.sim import SimSwarm, free_udp_port_block
from swarmctl.sim.cli import _config, banner, build_parser, parts
from swarmctl.sim.swarm import SimConfig
from tests.sim.udp import ground_station_sockets, hear_each_vehicle

ROOT = Path(__file__).resolve().parents[2]


def test_a_part_hosts_its_sysids_where_the_whole_swarm_puts_them() -> None:
    whole = SimSwarm(6, spacing_m=4.0)
    part = SimSwarm(6, config=SimConfig(n=6, spacing_m=4.0, sysids=(4, 6)))
    assert [v.sysid for v in part.vehicles] == [4, 5, 6]
    assert [v.target[1] for v in part.vehicles] == [14543, 14544, 14545]
    assert part.origins == whole.origins[3:]
    assert part.vehicle(5) is part.vehicles[1]
    with pytest.raises(KeyError, match=r"sysid 2 is not simulated here \(sysid 4\.\.6 of 6\)"):
        part.vehicle(2)


def test_a_gust_on_a_part_moves_its_own_vehicle() -> None:
    part = SimSwarm(4, config=SimConfig(n=4, sysids=(3, 4), boot_delay_s=0.0))
    part.vehicle(4).gust((1.0, 0.0, 0.0), 5.0)
    assert np.array_equal(part.dynamics.extra_disturbance[1], [1.0, 0.0, 0.0])
    assert not part.dynamics.extra_disturbance[0].any()


@pytest.mark.parametrize("sysids", [(0, 3), (3, 2), (2, 7)])
def test_sysids_outside_the_swarm_are_refused(sysids: tuple[int, int]) -> None:
    with pytest.raises(ConfigError, match=r"--sysids must be FIRST-LAST with 1 <= FIRST <= LAST <= 6"):
        SimConfig(n=6, sysids=sysids)


def test_parts_cover_the_sysids_once_in_runs_of_nearly_equal_size() -> None:
    assert parts(range(100), 2) == [(1, 50), (51, 100)]
    assert parts(range(7), 3) == [(1, 3), (4, 5), (6, 7)]
    assert parts(range(50, 100), 2) == [(51, 75), (76, 100)]


def _configure(*argv: str) -> tuple[SimConfig, list[object], int]:
    config, faults, processes = _config(build_parser().parse_args(list(argv)))
    return config, list(faults), processes


def test_the_simulator_holds_on_offboard_loss_like_the_launchers_px4_unless_told_otherwise() -> None:
    from swarmctl.sim.autopilot.failsafes import offboard_loss_action
    from swarmctl.sim.px4 import PARAM_SPECS, Px4Mode

    def default_params() -> dict[str, float]:
        return {spec.name: spec.default for spec in PARAM_SPECS}

    assert offboard_loss_action({**default_params(), **_configure("--vehicles", "4")[0].params}) is Px4Mode.HOLD
    own = _configure("--vehicles", "4", "--param", "COM_OBL_RC_ACT=0")[0].params
    assert offboard_loss_action({**default_params(), **own}) is Px4Mode.RETURN_TO_LAUNCH  # PX4's own default


def test_the_number_of_processes_follows_the_vehicles_and_the_cores(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    assert _configure("--vehicles", "50")[2] == 1
    assert _configure("--vehicles", "100")[2] == 2
    assert _configure("--vehicles", "250")[2] == 2
    assert _configure("--vehicles", "100", "--sysids", "51-100")[2] == 1
    assert _configure("--vehicles", "4", "--processes", "3")[2] == 3


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--processes", "0"], "--processes must be auto or an integer from 1 to 4 (the vehicles), got '0'"),
        (["--processes", "5"], "--processes must be auto or an integer from 1 to 4 (the vehicles), got '5'"),
        (["--processes", "two"], "--processes must be auto or an integer from 1 to 4 (the vehicles), got 'two'"),
        (["--sysids", "2-x"], "--sysids must be FIRST-LAST (or one sysid) with 1 <= FIRST <= LAST <= 4, got '2-x'"),
        (["--sysids", "3-4", "--fault", "5,1,kill"],
         "--fault '5,1,kill': sysid 1 is not simulated here (sysid 3..4 of 4)"),
        (["--model", "attitude_tau_s=slow"], "--model 'attitude_tau_s=slow': expected NAME=VALUE with a finite number"),
        (["--model", "MPC_XY_VEL_P_ACC=2"], ("--model: unknown model field 'MPC_XY_VEL_P_ACC' (allowed: drag_xy, "
                                            "drag_z, attitude_tau_s, thrust_tau_s, setpoint_delay_s)")),
        (["--model", "setpoint_delay_s=-0.1"],
         "--model: setpoint_delay_s must be a finite number >= 0, got -0.1"),
    ],
)
def test_bad_parts_are_one_clear_error(argv: list[str], message: str) -> None:
    with pytest.raises(ConfigError) as info:
        _configure("--vehicles", "4", *argv)
    assert str(info.value) == message


def test_the_simulator_flies_the_model_fields_it_is_given() -> None:
    # The airframe and the link as fitted to a recording (`python -m swarmctl.study.fidelity --fit`), beside PX4's
    # own parameters: each reaches the vehicles' model, and the rest stays at the model's defaults.
    config = _configure("--vehicles", "2", "--model", "drag_xy=1.4", "--model", "setpoint_delay_s=0.1",
                        "--param", "MPC_XY_VEL_P_ACC=2.5")[0]
    params = SimSwarm(2, config=config).dynamics.params
    assert (params.drag_xy, params.setpoint_delay_s, params.vel_p_xy) == (1.4, 0.1, 2.5)
    assert params.attitude_tau_s == DynamicsParams().attitude_tau_s
    assert "; model drag_xy=1.4, setpoint_delay_s=0.1)" in banner(config)
    assert "model" not in banner(_configure("--vehicles", "2")[0])


def _children(pid: int) -> list[int]:
    return [int(child) for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_one_swarm_over_two_processes_serves_every_sysid_and_stops_as_one() -> None:
    n = 6
    base = free_udp_port_block(n)
    socks = ground_station_sockets(base, n)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    process = subprocess.Popen(
        [sys.executable, "-m", "swarmctl.sim", "--vehicles", str(n), "--base-port", str(base), "--processes", "2",
         "--local-base-port", "0", "--boot-delay", "0"],
        stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
    )  # fmt: skip
    children: list[int] = []
    try:
        heard = hear_each_vehicle(socks, process, 60.0)
        children = [pid for pid in _children(process.pid) if _alive(pid)]
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=30)
        for sock in socks:
            sock.close()
    assert sorted(heard) == list(range(n)), f"heard {sorted(heard)}; simulator said: {stderr.strip()}"
    assert all(sysid == k + 1 for k, (sysid, _) in heard.items())  # vehicle K on API port base+K, whichever part
    assert process.returncode == 0, stderr
    assert f"swarmctl sim: {n} vehicles, sysid 1..{n} -> udp 127.0.0.1:{base}..{base + n - 1}" in stderr
    assert "2 processes" in stderr
    assert len(children) >= 2  # the two parts (and multiprocessing's resource tracker)
    # SIGTERM to the simulator stopped its parts too (joined before it exits; the resource tracker follows).
    deadline = time.monotonic() + 10.0
    while any(_alive(pid) for pid in children) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(_alive(pid) for pid in children)


def test_a_part_that_cannot_start_stops_the_swarm_and_says_which() -> None:
    n = 4
    local = free_udp_port_block(n)
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", local + 3))  # sysid 4's own port, in the second part
    try:
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        result = subprocess.run(
            [sys.executable, "-m", "swarmctl.sim", "--vehicles", str(n), "--base-port", str(free_udp_port_block(n)),
             "--processes", "2", "--local-base-port", str(local)],
            capture_output=True, text=True, check=False, timeout=90, env=env, cwd=ROOT,
        )  # fmt: skip
    finally:
        taken.close()
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert f"swarmctl sim: UDP port {local + 3} for simulated vehicle sysid 4 is already in use" in lines[0]
    assert lines[-1] == ("swarmctl sim: the process simulating sysid 3..4 of 4 ended with code 2; stopping the "
                         "others")  # fmt: skip
    assert "Traceback" not in result.stderr


def test_the_simulators_faults_take_the_missions_names_too() -> None:
    from swarmctl.sim.cli import FAULT_HELP, parse_fault

    assert parse_fault("5,2,freeze_telemetry,3", 4).kind == parse_fault("5,2,freeze,3", 4).kind == "freeze"
    assert parse_fault("5,2,nan_telemetry", 4).kind == "nan"
    with pytest.raises(ConfigError, match="KIND one of drop_link, freeze"):
        parse_fault("5,2,freezing", 4)
    assert "freeze_telemetry" in FAULT_HELP and "gust,VN,VE,VD,S" in FAULT_HELP


@pytest.mark.parametrize(
    ("text", "said"),
    [
        ("-1,1,kill", "AT must be 0..3600"),
        ("inf,1,kill", "AT must be 0..3600"),
        ("1,1,drop_link,-5", "S (how long) must be > 0"),
        ("1,1,drop_link,nan", "S (how long) must be > 0"),
        ("1,1,gust,1,1,1,nan", "gust takes VN,VE,VD"),
        ("1,1,gust,40,0,0,2", "gust takes VN,VE,VD"),
        ("1,1,refuse,400.5", "refuse takes a MAV_CMD number"),
        ("1,1,refuse,400,0", "refuse takes a MAV_CMD number"),
        ("1,1,refuse,400,1001", "refuse takes a MAV_CMD number"),
    ],
)
def test_a_fault_that_would_never_come_or_never_end_is_refused(text: str, said: str) -> None:
    from swarmctl.sim.cli import parse_fault

    with pytest.raises(ConfigError, match=re.escape(said)):
        parse_fault(text, 4)


def test_a_fault_at_its_limits_is_taken() -> None:
    from swarmctl.sim.cli import parse_fault

    assert parse_fault("3600,4,drop_link,3600", 4).args == (3600.0,)
    assert parse_fault("0,1,gust,-30,30,0,3600", 4).args == (-30.0, 30.0, 0.0, 3600.0)
    assert parse_fault("1,1,refuse,400,1000", 4).args == (400.0, 1000.0)
