"""MAVLink 2 framing of pymavlink messages at a fraction of pymavlink's cost: the simulator's hot path.

``pack(msg, seq, sysid, compid)`` returns the bytes pymavlink's ``MAVLink.send()`` writes for ``msg`` (unsigned
MAVLink 2), byte for byte. pymavlink builds a header object, a bytearray, a CRC object and three structs per
message and strips the payload's trailing zeros one byte at a time in Python: about 24 us a message on a slow
core, and a 100-vehicle swarm at PX4's stream rates sends 27,000 messages a second. Here the payload is packed
with the message class's own ``struct.Struct`` (pymavlink's wire order and formats) and the CRC is pymavlink's
(``fastcrc`` where it is installed, as the dialect itself chooses).
"""

from __future__ import annotations

import functools
import operator
import re
import struct
from collections.abc import Callable
from typing import Any

from swarmctl.sim.px4 import MAV

__all__ = ["pack"]

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")
_STX_V2 = 0xFD
_TOKEN = re.compile(r"(\d*)([a-zA-Z?])")


def _crc16(data: bytes) -> int:
    fast = MAV.mcrf4xx  # the dialect's own choice: fastcrc's where it is installed, else None
    if fast is not None:
        return int(fast(data, 0xFFFF))
    return int(MAV.x25crc(data).crc)


@functools.cache
def _payload_packer(cls: Any) -> Callable[[Any], bytes]:
    """The payload of a ``cls`` message: its ordered fields, array fields spread out, as the class's pack() does."""
    tokens = _TOKEN.findall(cls.unpacker.format.lstrip("<"))
    names = list(cls.ordered_fieldnames)
    if len(tokens) != len(names):
        raise ValueError(f"{cls.__name__}: format {cls.unpacker.format!r} does not match its fields {names}")
    spread = [bool(count) and int(count) > 1 and kind != "s" for count, kind in tokens]
    # A char array is packed from the bytes the message was made with (its attribute is the decoded str).
    names = [f"_{name}_raw" if kind == "s" else name for name, (_, kind) in zip(names, tokens, strict=True)]
    fields = operator.attrgetter(*names) if len(names) > 1 else (lambda msg: (getattr(msg, names[0]),))
    struct_pack: Callable[..., bytes] = cls.unpacker.pack
    if not any(spread):
        return lambda msg: struct_pack(*fields(msg))

    def packed(msg: Any) -> bytes:
        values: list[Any] = []
        for value, is_array in zip(fields(msg), spread, strict=True):
            if is_array:
                values.extend(value)
            else:
                values.append(value)
        return struct_pack(*values)

    return packed


def pack(msg: Any, seq: int, sysid: int, compid: int) -> bytes:
    """``msg`` framed as unsigned MAVLink 2 with sequence number ``seq`` (0..255)."""
    cls: Any = type(msg)
    payload = _payload_packer(cls)(msg).rstrip(b"\0") or b"\0"  # MAVLink 2 drops trailing zeros, keeps one byte
    msgid = cls.id
    frame = _HEADER.pack(_STX_V2, len(payload), 0, 0, seq, sysid, compid, msgid & 0xFFFF, msgid >> 16) + payload
    crc = _crc16(frame[1:] + bytes((cls.crc_extra,)))
    return frame + _CRC.pack(crc)
