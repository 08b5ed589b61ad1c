"""Emulated CANopen nodes on one end of a python-can ``virtual`` channel, the ``canopen`` library on the other.

``served(nodes)`` serves them with ``canbus.canopen.serve.serve_canopen`` in a thread;
``master(channel)`` is a connected
``canopen.Network``. The channel name is unique per use, so tests never hear
each other. ``frame``, ``nmt_frame``, ``sdo_download``: CiA 301 frames for tests on emulated time.
"""
from __future__ import annotations

import contextlib
import itertools
import struct
import threading
from collections.abc import Iterator

import can
import canopen

from canbus.canopen.serve import serve_canopen

_channels = itertools.count()


def frame(can_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


def nmt_frame(command: int, node_id: int) -> can.Message:
    return frame(0x000, bytes([command, node_id]))


def sdo_download(node_id: int, index: int, sub: int, fmt: str, value: int) -> can.Message:
    """An expedited SDO download request (CiA 301: 0x23 | unused bytes << 2) of ``value`` packed as ``fmt``."""
    data = struct.pack("<" + fmt, value)
    return frame(0x600 + node_id, bytes([0x23 | (4 - len(data)) << 2]) + struct.pack("<HB", index, sub)
                 + data.ljust(4, b"\x00"))


def new_channel() -> str:
    return f"weldemu-canopen-test-{next(_channels)}"


@contextlib.contextmanager
def served(channel: str, nodes: list) -> Iterator[None]:
    """Serve ``nodes`` on ``channel`` (``serve_canopen``, in a thread) until the block ends."""
    bus = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()
    thread = threading.Thread(target=serve_canopen, args=(nodes, bus, stop), kwargs={"poll_period_s": 0.002},
                              daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(5)


@contextlib.contextmanager
def master(channel: str) -> Iterator[canopen.Network]:
    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    try:
        yield network
    finally:
        network.disconnect()
