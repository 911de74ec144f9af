"""Helpers for the simulator tests: an offline swarm stepped in simulated time, and a MAVSDK-like sender."""

from __future__ import annotations

from typing import Any

import pytest

from swarmctl.sim import SimSwarm
from swarmctl.sim.px4 import MAV

GCS_SYSID, GCS_COMPID = 245, 190  # what MAVSDK identifies as


class Gcs:
    """Builds messages the way a ground station sends them (with a real MAVLink 2 header)."""

    def __init__(self) -> None:
        self.mav = MAV.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self._decoder = MAV.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)

    def raw(self, name: str, *args: Any) -> bytes:
        msg = getattr(self.mav, f"{name}_encode")(*args)
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(buf)

    def msg(self, name: str, *args: Any) -> Any:
        return self._decoder.decode(bytearray(self.raw(name, *args)))


class Offline:
    """A swarm that is not started: no sockets, no wall clock; time moves only by :meth:`advance`."""

    def __init__(self, n: int = 1, **options: Any) -> None:
        options.setdefault("boot_delay_s", 1.0)
        self.swarm = SimSwarm(n, base_port=14540, **options)
        self.swarm.advance(0.0)  # its time starts at 0 however long building it took (a loaded machine)
        self.gcs = Gcs()
        self.sent: list[list[tuple[float, Any]]] = [[] for _ in range(n)]
        for k, vehicle in enumerate(self.swarm.vehicles):
            vehicle.add_listener(lambda m, k=k: self.sent[k].append((self.swarm.now(), m)))

    @property
    def now(self) -> float:
        return self.swarm.now()

    def advance(self, seconds: float) -> None:
        self.swarm.advance(seconds)

    def send(self, k: int, name: str, *args: Any) -> None:
        self.swarm.vehicles[k].handle(self.gcs.msg(name, *args), self.now)

    def command(self, k: int, command: int, *params: float, target: int | None = None) -> list[int]:
        """COMMAND_LONG to vehicle k; returns the MAV_RESULTs of the ACKs it answered with at once."""
        before = len(self.sent[k])
        p = list(params) + [float("nan")] * (7 - len(params))
        self.send(k, "command_long", k + 1 if target is None else target, 1, command, 0, *p)
        return [m.result for _, m in self.sent[k][before:] if m.get_type() == "COMMAND_ACK"]

    def messages(self, k: int, kind: str, since: float = -1.0) -> list[Any]:
        return [m for t, m in self.sent[k] if m.get_type() == kind and t >= since]

    def texts(self, k: int) -> list[tuple[float, str]]:
        return [(t, m.text) for t, m in self.sent[k] if m.get_type() == "STATUSTEXT"]

    def setpoint_velocity(self, k: int, vn: float, ve: float, vd: float) -> None:
        # MAVSDK's set_velocity_ned: type_mask 2503 (velocity + yaw), LOCAL_NED.
        self.send(
            k, "set_position_target_local_ned", 0, k + 1, 1, 1, 2503, 0, 0, 0, vn, ve, vd, 0, 0, 0, 0.0, 0.0
        )

    def fly_velocity(
        self, k: int, seconds: float, v: tuple[float, float, float], rate_hz: float = 20.0
    ) -> None:
        for _ in range(round(seconds * rate_hz)):
            self.setpoint_velocity(k, *v)
            self.advance(1.0 / rate_hz)

    def arm_and_take_off(self, k: int = 0) -> None:
        self.advance(max(0.0, 1.05 - self.now))
        assert self.command(k, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == [MAV.MAV_RESULT_ACCEPTED]
        assert self.command(k, MAV.MAV_CMD_NAV_TAKEOFF) == [MAV.MAV_RESULT_ACCEPTED]
        for _ in range(300):
            self.advance(0.1)
            if self.swarm.vehicles[k].autopilot.in_air and self.swarm.vehicles[k].mode.name == "HOLD":
                return
        raise AssertionError("takeoff did not end in HOLD")


@pytest.fixture
def offline() -> type[Offline]:
    return Offline
