"""The simulator over real UDP sockets with a raw pymavlink client, and the ``swarmctl sim`` command line."""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from swarmctl.errors import ConfigError
from swarmctl.sim import SimSwarm, free_udp_port_block
from swarmctl.sim.px4 import MAV

from .conftest import Gcs

ROOT = Path(__file__).resolve().parents[2]


class RawClient(asyncio.DatagramProtocol):
    """Listens where MAVSDK's udpin would (127.0.0.1:port), decodes with pymavlink, answers to the sender."""

    def __init__(self) -> None:
        self.parser = MAV.MAVLink(None, srcSystem=245, srcComponent=190)
        self.parser.robust_parsing = True
        self.messages: list[Any] = []
        self.peer: tuple[str, int] | None = None
        self.transport: Any = None
        self.gcs = Gcs()

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.peer = addr
        self.messages.extend(m for m in self.parser.parse_buffer(data) or [] if m.get_type() != "BAD_DATA")

    def send(self, name: str, *args: Any) -> None:
        assert self.peer is not None
        self.transport.sendto(self.gcs.raw(name, *args), self.peer)

    def of(self, kind: str) -> list[Any]:
        return [m for m in self.messages if m.get_type() == kind]

    async def wait_for(self, kind: str, count: int = 1, timeout: float = 3.0) -> list[Any]:
        async with asyncio.timeout(timeout):
            while len(self.of(kind)) < count:
                await asyncio.sleep(0.02)
        return self.of(kind)


async def client(port: int) -> RawClient:
    loop = asyncio.get_running_loop()
    _, protocol = await loop.create_datagram_endpoint(RawClient, local_addr=("127.0.0.1", port))
    return protocol


async def test_a_simulator_running_behind_still_reads_what_comes_in() -> None:
    base = free_udp_port_block(1)
    gcs = await client(base)
    async with SimSwarm(1, base_port=base, boot_delay_s=0.2) as sim:
        await gcs.wait_for("HEARTBEAT")
        period = 1.0 / sim.config.physics_rate_hz
        step_to, read_while_behind = sim.step_to, []

        def behind(now: float) -> None:  # each tick takes two periods: the simulator never catches up
            step_to(now)
            if len(read_while_behind) < 40:
                read_while_behind.append(sim.vehicles[0].received_counts.get("COMMAND_LONG", 0))
                time.sleep(2 * period)

        nan = float("nan")
        command = gcs.gcs.raw("command_long", 1, 1, MAV.MAV_CMD_REQUEST_MESSAGE, 0, 148, nan, nan, nan, nan, nan, nan)
        peer = gcs.peer
        assert peer is not None

        def send() -> None:  # from another thread: this loop may not run while the simulator is behind
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
                sock.sendto(command, peer)

        sim.step_to = behind  # type: ignore[method-assign]
        threading.Timer(10 * period, send).start()
        async with asyncio.timeout(5.0):
            while len(read_while_behind) < 40:
                await asyncio.sleep(period)
        # Read within a few late ticks of its arrival, not once the simulator caught up again.
        assert read_while_behind[-1] == 1 and read_while_behind.count(0) < 25, read_while_behind
    gcs.transport.close()


async def test_each_vehicle_talks_on_its_own_port_with_its_own_sysid() -> None:
    base = free_udp_port_block(2)
    clients = [await client(base), await client(base + 1)]
    async with SimSwarm(2, base_port=base, boot_delay_s=0.2):
        for k, c in enumerate(clients):
            await c.wait_for("HEARTBEAT", 2)
            await c.wait_for("ATTITUDE", 20)
            assert {m.get_srcSystem() for m in c.messages} == {k + 1}
            assert {m.get_srcComponent() for m in c.messages} == {1}
            hb = c.of("HEARTBEAT")[-1]
            assert (hb.type, hb.autopilot, hb.custom_mode) == (2, 12, 50593792)
            assert c.messages[0].get_msgbuf()[0] == 0xFD  # MAVLink 2
        counts = {kind: len(clients[0].of(kind)) for kind in ("ATTITUDE", "LOCAL_POSITION_NED", "HEARTBEAT")}
        print(f"messages seen on vehicle 1's port: {counts}")
        assert counts["ATTITUDE"] > counts["LOCAL_POSITION_NED"] > counts["HEARTBEAT"]
    for c in clients:
        c.transport.close()


async def test_command_ack_over_udp_and_sysid_filtering() -> None:
    base = free_udp_port_block(2)
    c = await client(base)
    async with SimSwarm(2, base_port=base, boot_delay_s=0.2) as swarm:
        await c.wait_for("HEARTBEAT")
        nan = float("nan")
        sent: list[str] = []
        swarm.vehicles[0].add_listener(lambda m: sent.append(m.get_type()))
        c.send("command_long", 2, 1, MAV.MAV_CMD_REQUEST_MESSAGE, 0, 148, nan, nan, nan, nan, nan, nan)
        async with asyncio.timeout(5.0):  # however late the simulator's loop gets to the datagram
            while swarm.vehicles[0].ignored_for_other_sysid == 0:
                await asyncio.sleep(0.02)
        # The vehicle answers in the handler that counted the command: what it sent is all it will send.
        assert swarm.vehicles[0].ignored_for_other_sysid == 1
        assert "COMMAND_ACK" not in sent and c.of("COMMAND_ACK") == []
        c.send("command_long", 1, 1, MAV.MAV_CMD_REQUEST_MESSAGE, 0, 148, nan, nan, nan, nan, nan, nan)
        ack = (await c.wait_for("COMMAND_ACK"))[0]
        assert (ack.command, ack.result, ack.target_system, ack.target_component) == (512, 0, 245, 190)
        version = (await c.wait_for("AUTOPILOT_VERSION"))[0]
        assert version.capabilities & MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        assert sent.count("COMMAND_ACK") == 1
    c.transport.close()


async def test_port_in_use_is_a_config_error_naming_the_port() -> None:
    base = free_udp_port_block(4)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as blocker:
        blocker.bind(("127.0.0.1", base + 41))
        swarm = SimSwarm(2, base_port=base, local_base_port=base + 40)
        with pytest.raises(ConfigError, match=f"UDP port {base + 41} .*sysid 2 is already in use"):
            await swarm.start()
        await swarm.stop()


def run_cli(*args: str, timeout: float = 10.0) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-m", "swarmctl.sim", *args],
        capture_output=True,
        text=True,
        check=False,
        timeout=timeout,
        env=env,
        cwd=ROOT,
    )


@pytest.mark.parametrize(
    "args",
    [
        ["--vehicles", "0"],
        ["--vehicles", "2", "--home", "47.3,8.5"],
        ["--vehicles", "2", "--param", "NOPE=1"],
        ["--vehicles", "2", "--fault", "1,3,kill"],
        ["--vehicles", "x"],
        ["--vehicles", "1", "--speed-factor", "0"],
    ],
)
def test_cli_bad_arguments_exit_2_with_one_line(args: list[str]) -> None:
    result = run_cli(*args)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1 and result.stderr.startswith("swarmctl sim: ")


def test_cli_port_in_use_exits_2_with_one_line() -> None:
    base = free_udp_port_block(1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as blocker:
        blocker.bind(("127.0.0.1", base + 40))
        result = run_cli("--vehicles", "1", "--base-port", str(base))
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        (
            f"swarmctl sim: UDP port {base + 40} for simulated vehicle sysid 1 is already in use "
            "(another simulator or PX4 SITL running?)"
        )
    ]


def test_cli_runs_until_sigterm_and_exits_0() -> None:
    base = free_udp_port_block(2)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as listener:
        listener.bind(("127.0.0.1", base + 1))
        listener.settimeout(10.0)
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "swarmctl.sim",
                "--vehicles",
                "2",
                "--base-port",
                str(base),
                "--local-base-port",
                "0",
                "--fault",
                "0,2,gust,1,0,0,1",
            ],
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=ROOT,
        )
        try:
            data, _ = listener.recvfrom(2048)
            msg = MAV.MAVLink(None).parse_char(data)
            assert msg is not None and msg.get_srcSystem() == 2
        finally:
            process.send_signal(signal.SIGTERM)
            _, stderr = process.communicate(timeout=10)
    assert process.returncode == 0
    assert "2 vehicles" in stderr
