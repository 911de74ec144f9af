"""MAVSDK connection URLs: PX4 SITL's ports, what a URL occupies, and whether a UDP port is already taken."""

from __future__ import annotations

import errno
import socket
from collections.abc import Sequence
from dataclasses import dataclass
from urllib.parse import urlsplit

from swarmctl.errors import ConfigError

__all__ = [
    "PX4_LOCAL_PORT_OFFSET",
    "PX4_SITL_BASE_PORT",
    "ConnectionEndpoint",
    "local_port_hint",
    "parse_connection_url",
    "px4_sitl_urls",
    "udp_port_in_use",
]

PX4_SITL_BASE_PORT = 14540
"""PX4 SITL instance K sends its API (onboard) link to 127.0.0.1:14540+K."""


def px4_sitl_urls(count: int, base_port: int = PX4_SITL_BASE_PORT) -> list[str]:
    """Connection URLs for ``count`` local PX4 SITL (or simulated) vehicles: ``udpin://0.0.0.0:base_port+K``."""
    if count < 1:
        raise ConfigError(f"the number of PX4 vehicles must be >= 1, got {count}")
    if not 1 <= base_port <= 65535 - (count - 1):
        raise ConfigError(f"base port must leave room for {count} ports below 65536, got {base_port}")
    return [f"udpin://0.0.0.0:{base_port + k}" for k in range(count)]


@dataclass(frozen=True)
class ConnectionEndpoint:
    """What a MAVSDK connection URL occupies: two URLs with the same endpoint are the same connection."""

    kind: str
    """``udp-listen``, ``tcp-listen``, ``udp-send``, ``tcp-connect`` or ``serial``."""
    host: str
    port: int
    """0 for serial."""

    @property
    def occupies(self) -> tuple[str, str, int]:
        """What two connections of one ground station cannot share: a listener's port whatever its address (MAVSDK
        binds with address reuse, so a second listener on the port would split its datagrams with the first),
        else the endpoint itself."""
        return (self.kind, "", self.port) if self.kind.endswith("listen") else (self.kind, self.host, self.port)

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial device {self.host}"
        if self.kind.endswith("listen"):
            return f"{self.kind.split('-')[0].upper()} port {self.port}"
        return f"{self.kind.split('-')[0].upper()} {self.host}:{self.port}"


_LISTEN_SCHEMES = {"udpin": "udp-listen", "udp": "udp-listen", "tcpin": "tcp-listen"}
_CONNECT_SCHEMES = {"udpout": "udp-send", "tcpout": "tcp-connect", "tcp": "tcp-connect"}


def parse_connection_url(url: str) -> ConnectionEndpoint:
    """Check a MAVSDK connection URL and say what it occupies; ConfigError naming the allowed forms otherwise."""
    allowed = (
        "udpin://HOST:PORT (e.g. udpin://0.0.0.0:14540), udpout://HOST:PORT, tcpin://HOST:PORT, tcpout://HOST:PORT, "
        "serial:///dev/ttyUSB0[:BAUD]"
    )
    if url != url.strip() or any(c.isspace() for c in url):
        raise ConfigError(f"connection URL {url!r} has a space in it; allowed: {allowed}")
    scheme, sep, rest = url.partition("://")
    if not sep:
        raise ConfigError(f"connection URL {url!r} has no scheme; allowed: {allowed}")
    scheme = scheme.lower()
    if scheme in ("serial", "serial_flowcontrol"):
        device = rest.rsplit(":", 1)[0] if rest.count(":") else rest
        if not device:
            raise ConfigError(f"connection URL {url!r} names no serial device; allowed: {allowed}")
        return ConnectionEndpoint("serial", device, 0)
    kind = _LISTEN_SCHEMES.get(scheme) or _CONNECT_SCHEMES.get(scheme)
    if kind is None:
        raise ConfigError(f"connection URL {url!r} has unknown scheme {scheme!r}; allowed: {allowed}")
    try:
        parts = urlsplit(f"{scheme}://{rest}")
        port = parts.port
    except ValueError:
        port = None
    if port is None or not 1 <= port <= 65535:
        raise ConfigError(f"connection URL {url!r} needs a port in 1..65535; allowed: {allowed}")
    host = parts.hostname or "0.0.0.0"
    if kind in ("udp-send", "tcp-connect") and not parts.hostname:
        raise ConfigError(f"connection URL {url!r} needs a host to send to; allowed: {allowed}")
    return ConnectionEndpoint(kind, host, port)


PX4_LOCAL_PORT_OFFSET = 40
"""PX4 SITL instance K (and ``swarmctl sim`` by default) binds its own end of the API link on 14580+K: the API
port plus 40."""



def local_port_hint(port: int, endpoints: Sequence[ConnectionEndpoint]) -> str:
    """Why a listen port of ours may be taken: it is the local port of the vehicle that sends to port - 40."""
    ours = {e.port for e in endpoints if e.kind == "udp-listen"}
    if port - PX4_LOCAL_PORT_OFFSET not in ours:
        return ""
    return (
        f" (probably as the simulator's or PX4's own local port of the vehicle that sends to "
        f"{port - PX4_LOCAL_PORT_OFFSET}: they bind API port + {PX4_LOCAL_PORT_OFFSET}, so more than "
        f"{PX4_LOCAL_PORT_OFFSET} vehicles collide; start `swarmctl sim` with --local-base-port 0)"
    )


def udp_port_in_use(host: str, port: int) -> bool:
    """True when another socket already holds the UDP port (the bind MAVSDK would do fails)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.bind((host, port))
        except OSError as exc:
            if exc.errno in (errno.EADDRINUSE, errno.EACCES):
                return True
            raise ConfigError(f"cannot listen on UDP {host}:{port}: {exc.strerror}") from exc
    return False
