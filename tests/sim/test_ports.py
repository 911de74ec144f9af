"""The simulator's own ports never land on the vehicles' API ports: PX4's 14580+K convention where it fits,
any free port beyond 40 vehicles, and one clear line for a given base that collides."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from swarmctl.errors import ConfigError
from swarmctl.sim import SimSwarm, free_udp_port_block
from swarmctl.sim.swarm import SimConfig
from tests.sim.udp import ground_station_sockets, hear_each_vehicle

ROOT = Path(__file__).resolve().parents[2]


def test_px4_convention_is_kept_where_it_fits_and_left_beyond_40_vehicles() -> None:
    assert SimConfig(n=40).local_base == 14580
    assert SimConfig(n=40).ports_text() == "local ports 14580..14619"
    fifty = SimConfig(n=50)
    assert fifty.local_base == 0 and fifty.local_port(49) == 0
    assert "14580..14629 would collide with the API ports" in fifty.ports_text()
    assert SimConfig(n=2, base_port=65500).local_base == 0  # 65540 does not exist


@pytest.mark.parametrize(
    ("n", "local", "expected"),
    [
        (50, 14560, ("local ports 14560..14609 would collide with the vehicles' API ports 14540..14589 "
                    "(both use 14560..14589); allowed: --local-base-port 0 (any free port) or a base at least "
                    "14590 or at most 14490")),
        (2, 14541, ("local ports 14541..14542 would collide with the vehicles' API ports 14540..14541 "
                   "(both use 14541); allowed: --local-base-port 0 (any free port) or a base at least 14542 or "
                   "at most 14538")),
    ],
)
def test_a_given_local_base_that_collides_names_both_ranges_and_the_fix(n: int, local: int, expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        SimConfig(n=n, local_base_port=local)
    assert str(info.value) == expected


async def test_any_free_port_is_never_an_api_port(monkeypatch: pytest.MonkeyPatch) -> None:
    # The kernel hands out the API ports first: the simulator must refuse them and take the next.
    base = free_udp_port_block(3)
    offered = iter([base + 1, base + 2, 0, 0, 0, 0])
    real_bind = socket.socket.bind

    def bind(self: socket.socket, address: tuple[str, int]) -> None:
        host, port = address
        real_bind(self, (host, next(offered) if port == 0 else port))

    monkeypatch.setattr(socket.socket, "bind", bind)
    swarm = SimSwarm(3, base_port=base, local_base_port=0)
    await swarm.start()
    try:
        ports = [v._transport.get_extra_info("sockname")[1] for v in swarm.vehicles]  # type: ignore[union-attr]
    finally:
        await swarm.stop()
    assert len(set(ports)) == 3 and not any(base <= p < base + 3 for p in ports), ports


def test_swarmctl_sim_with_50_vehicles_starts_beside_a_ground_station_on_the_api_ports() -> None:
    # With PX4's 14580+K, vehicle 0's local port is vehicle 40's API port: the ground station below holds it,
    # and before the automatic choice the simulator refused to start ("UDP port B+40 ... already in use").
    n = 50
    base = free_udp_port_block(n)
    socks = ground_station_sockets(base, n)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    process = subprocess.Popen(
        [sys.executable, "-m", "swarmctl.sim", "--vehicles", str(n), "--base-port", str(base), "--boot-delay", "0"],
        stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT,
    )
    try:
        heard = hear_each_vehicle(socks, process, 30.0)
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
        _, stderr = process.communicate(timeout=20)
        for sock in socks:
            sock.close()
    assert len(heard) == n, f"heard {len(heard)} of {n} vehicles; simulator said: {stderr.strip()}"
    assert all(sysid == k + 1 for k, (sysid, _) in heard.items())  # vehicle K on API port base+K
    ports = [port for _, port in heard.values()]
    assert not any(base <= port < base + n for port in ports)  # sent from a port that is no API port
    assert len(set(ports)) == n  # every vehicle its own local port
    assert process.returncode == 0
    assert "local ports: any free" in stderr and "would collide with the API ports above 40 vehicles" in stderr


def test_swarmctl_sim_refuses_a_colliding_local_base_in_one_line() -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    result = subprocess.run(
        [sys.executable, "-m", "swarmctl.sim", "--vehicles", "50", "--local-base-port", "14560"],
        capture_output=True, text=True, check=False, timeout=20, env=env, cwd=ROOT,
    )
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("swarmctl sim: local ports 14560..14609 would collide with "
                                                   "the vehicles' API ports 14540..14589"), lines
    assert "--local-base-port 0" in lines[0]
