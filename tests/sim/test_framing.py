"""The simulator's own MAVLink 2 framing writes exactly the bytes pymavlink's MAVLink.send() writes."""

from __future__ import annotations

import random
from typing import Any

import pytest

from swarmctl.sim import framing
from swarmctl.sim.px4 import MAV

_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}


def _value(rng: random.Random, kind: str, length: int, zero: bool) -> Any:
    def one() -> Any:
        if zero:
            return 0.0 if kind in ("float", "double") else 0
        if kind in ("float", "double"):
            return rng.uniform(-1e6, 1e6)
        low, high = _INT_RANGES[kind]
        return rng.randint(low, high)

    if kind == "char":
        return b"" if zero else bytes(rng.randint(32, 126) for _ in range(rng.randint(1, length or 1)))
    if length:
        values = [one() for _ in range(length)]
        if not zero and rng.random() < 0.5:  # trailing zeros in an array: what MAVLink 2 truncates
            cut = rng.randrange(length)
            values[cut:] = [values[0] * 0] * (length - cut)
        return values
    return one()


def _message(cls: type, rng: random.Random, zero: bool) -> Any:
    args = []
    for name, kind in zip(cls.fieldnames, cls.fieldtypes, strict=True):  # type: ignore[attr-defined]
        length = cls.array_lengths[cls.ordered_fieldnames.index(name)]  # type: ignore[attr-defined]
        args.append(_value(rng, kind, length, zero))
    return cls(*args)


def _pymavlink_bytes(msg: Any, seq: int, sysid: int, compid: int) -> bytes:
    class File:
        written = b""

        def write(self, buf: bytes) -> None:
            self.written = buf

    out = File()
    mav = MAV.MAVLink(out, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    mav.send(msg)
    return out.written


@pytest.mark.parametrize("zero", [False, True], ids=["random", "all-zero"])
def test_every_message_of_the_dialect_is_framed_as_pymavlink_frames_it(zero: bool) -> None:
    rng = random.Random(7)
    classes = sorted(MAV.mavlink_map.values(), key=lambda cls: cls.id)
    assert len(classes) > 200
    for cls in classes:
        for _ in range(3):
            msg = _message(cls, rng, zero)
            seq, sysid, compid = rng.randrange(256), rng.randint(1, 255), rng.randint(0, 255)
            assert framing.pack(msg, seq, sysid, compid) == _pymavlink_bytes(msg, seq, sysid, compid), cls.msgname


def test_a_framed_message_parses_back_to_its_fields() -> None:
    msg = MAV.MAVLink_attitude_quaternion_message(1234, 1.0, 0.0, 0.0, 0.0, 0.5, -0.25, 0.125, [0, 0, 0, 0])
    parser = MAV.MAVLink(None)
    (back,) = parser.parse_buffer(framing.pack(msg, 9, 3, 1))
    assert back.get_type() == "ATTITUDE_QUATERNION"
    assert (back.get_srcSystem(), back.get_srcComponent(), back.get_seq()) == (3, 1, 9)
    assert (back.time_boot_ms, back.q1, back.rollspeed, back.pitchspeed) == (1234, 1.0, 0.5, -0.25)
