"""Emulated CANopen nodes on one end of a python-can ``virtual`` channel, the ``canopen`` library on the other.

``served(nodes)`` runs a thread that hands every frame to the nodes and sends
what they return from ``poll``; ``master(channel)`` is a connected
``canopen.Network``. The channel name is unique per use, so tests never hear
each other. ``frame``, ``nmt_frame``, ``sdo_download``: CiA 301 frames for tests on emulated time.
"""
from __future__ import annotations

import contextlib
import itertools
import struct
import threading
import time
from collections.abc import Iterator

import can
import canopen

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
def served(channel: str, nodes: list) -> Iterator[threading.Lock]:
    """Serve ``nodes`` on ``channel`` until the block ends; yields the lock held while the nodes work."""
    bus = can.Bus(interface="virtual", channel=channel)
    stop = threading.Event()
    lock = threading.Lock()
    start_s = time.monotonic()

    def step(msg: can.Message | None) -> None:
        now_s = time.monotonic() - start_s
        with lock:
            for node in nodes:
                if msg is not None:
                    node.on_message(msg, now_s)
            for node in nodes:
                for out in node.poll(now_s):
                    bus.send(out)

    def run() -> None:
        while not stop.is_set():
            step(bus.recv(0.002))

    step(None)      # power on: the boot-up messages go out before any request is taken

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        yield lock
    finally:
        stop.set()
        thread.join(5)
        bus.shutdown()


@contextlib.contextmanager
def master(channel: str) -> Iterator[canopen.Network]:
    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    try:
        yield network
    finally:
        network.disconnect()
