"""End-to-end protection of the cell's frames: CRC and alive counters.

Rules (stated in the network comment of ``dbc/weld_cell.dbc``):

* CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0;
  check value 0x29B1 over ASCII ``123456789``), computed over the 16-bit data
  ID (the frame's CAN id, low byte first) followed by every payload byte
  except the two CRC bytes, in byte order.
* Counters are 8 bit and wrap 255 -> 0; a sender adds exactly 1 per frame.
  A receiver rejects a repeated value (stale) and an advance beyond its
  allowed delta (a jump; it resynchronises on that value).

``binascii.crc_hqx`` is the standard library's CRC-CCITT (poly 0x1021, no
reflection); seeded with 0xFFFF it is exactly CRC-16/CCITT-FALSE.
"""
from __future__ import annotations

import binascii
import dataclasses
import enum

CRC_INIT = 0xFFFF
COUNTER_MODULO = 256


def crc16_ccitt_false(data: bytes, value: int = CRC_INIT) -> int:
    """CRC-16/CCITT-FALSE of ``data``, continuing from ``value``."""
    return binascii.crc_hqx(data, value)


def data_id_crc(data_id: int) -> int:
    """The E2E CRC after the data id alone (2 bytes, little-endian): where ``covered`` continues."""
    return binascii.crc_hqx(data_id.to_bytes(2, "little"), CRC_INIT)


def frame_crc(data_id: int, covered: bytes) -> int:
    """The E2E CRC: over ``data_id`` (2 bytes, little-endian), then ``covered``."""
    return binascii.crc_hqx(covered, data_id_crc(data_id))


def payload_crc(data_id: int, data: bytes, crc: slice) -> int:
    """The E2E CRC a payload ``data`` whose CRC field is the bytes ``crc`` must carry: over every other byte."""
    return frame_crc(data_id, data[:crc.start] + data[crc.stop:])


def with_payload_crc(data_id: int, data: bytes, crc: slice) -> bytes:
    """``data`` with its CRC field (the bytes ``crc``, little-endian) set to :func:`payload_crc`."""
    value = payload_crc(data_id, data, crc)
    return data[:crc.start] + value.to_bytes(crc.stop - crc.start, "little") + data[crc.stop:]


def next_counter(counter: int) -> int:
    """The counter value a sender puts in its next frame."""
    return (counter + 1) % COUNTER_MODULO


def counter_delta(previous: int, current: int) -> int:
    """How far ``current`` is ahead of ``previous`` modulo 256 (0..255)."""
    return (current - previous) % COUNTER_MODULO


class Reject(enum.Enum):
    """Why a receiver drops a frame."""

    UNKNOWN_ID = "unknown id"
    LENGTH = "length"
    CRC = "crc"
    COUNTER_STALE = "counter stale"
    COUNTER_JUMP = "counter jump"
    DECODE = "decode"


@dataclasses.dataclass(frozen=True)
class Rejection:
    """A dropped frame: the reason (count by it) and a one-line detail."""

    reason: Reject
    detail: str


class AliveCounter:
    """Receiver-side check of one sender's counter.

    ``check(value)`` returns ``None`` and remembers ``value`` when the frame is
    fresh: the first frame, or an advance of 1..``max_delta``. A repeat is
    stale (state unchanged); an advance beyond ``max_delta`` is a jump: the
    frame is rejected and the counter resynchronises on ``value``.
    ``lost`` counts the frames skipped by accepted advances greater than 1.
    """

    def __init__(self, max_delta: int = 2) -> None:
        if not 1 <= max_delta < COUNTER_MODULO:
            raise ValueError(f"max_delta: must be in 1..{COUNTER_MODULO - 1}, got {max_delta}")
        self.max_delta = max_delta
        self.last: int | None = None
        self.lost = 0

    def reset(self) -> None:
        """Forget the sender (e.g. after its bootup heartbeat): next frame is accepted."""
        self.last = None

    def check(self, value: int) -> Rejection | None:
        """Accept (``None``) or reject ``value``; see the class docstring."""
        previous = self.last
        if previous is None:
            self.last = value
            return None
        delta = counter_delta(previous, value)
        if delta == 0:
            return Rejection(Reject.COUNTER_STALE, f"counter: repeated value {value}")
        self.last = value
        if delta > self.max_delta:
            return Rejection(
                Reject.COUNTER_JUMP,
                f"counter: jumped from {previous} to {value} (advance {delta} > {self.max_delta})",
            )
        self.lost += delta - 1
        return None
