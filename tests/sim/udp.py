"""UDP helpers for the simulator's process tests."""

from __future__ import annotations

import selectors
import socket
import subprocess
import time

from swarmctl.sim.px4 import MAV


def ground_station_sockets(base: int, n: int) -> list[socket.socket]:
    """Where a ground station listens (MAVSDK's udpin://0.0.0.0:base+K), bound BEFORE the simulator starts."""
    socks = []
    for k in range(n):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", base + k))
        sock.setblocking(False)
        socks.append(sock)
    return socks


def hear_each_vehicle(
    socks: list[socket.socket], process: subprocess.Popen[str], timeout_s: float
) -> dict[int, tuple[int, int]]:
    """Read the ground-station sockets until each has had a MAVLink message, ``timeout_s`` passed or ``process``
    (the simulator) ended: socket index K -> (the message's sysid, the port it was sent from)."""
    heard: dict[int, tuple[int, int]] = {}
    with selectors.DefaultSelector() as selector:
        for k, sock in enumerate(socks):
            selector.register(sock, selectors.EVENT_READ, k)
        deadline = time.monotonic() + timeout_s
        while len(heard) < len(socks) and time.monotonic() < deadline and process.poll() is None:
            for key, _ in selector.select(timeout=0.5):
                data, (_, port) = key.fileobj.recvfrom(4096)  # type: ignore[union-attr]
                msg = MAV.MAVLink(None).parse_char(data)
                if msg is not None:
                    heard[key.data] = (msg.get_srcSystem(), port)
    return heard
