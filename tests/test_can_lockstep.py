"""The weldemu-lockstep bus (canbus.lockstep) against python-can's own virtual interface, back to back.

python-can's ``virtual`` interface is the reference: the same buses, filters
and sends on both give the same frames, in the same order, to the same
receivers. Then what the lockstep bus does differently (no copy per
receiver) and that the frames of a whole run are plain ``can.Message``.
"""
from __future__ import annotations

import itertools
import threading
import time

import can
import pytest

from canbus.bus import DEFAULT_INTERFACE, open_bus
from canbus.lockstep import INTERFACE_NAME, LockstepBus
from run_log import write_program
from weldemu.cli import main

_channels = itertools.count()

# Per bus: its can_filters and receive_own_messages. Covers python-can's filter semantics: no filter,
# exact standard ids, a mask admitting a range, "extended" given either way and left out. python-can's
# recv(timeout=0) gives up at the first waiting frame the filters refuse, so the buses are drained with
# a short timeout (on both interfaces alike).
BUS_SETUPS = (
    (None, False),
    ([{"can_id": 0x181, "can_mask": 0x7FF, "extended": False},
      {"can_id": 0x080, "can_mask": 0x7FF, "extended": False}], False),
    ([{"can_id": 0x280, "can_mask": 0x7F0}], True),                       # any id 0x280..0x28F, either format
    ([{"can_id": 0x1234_5600, "can_mask": 0x1FFF_FF00, "extended": True}], False),
    ([{"can_id": 0, "can_mask": 0, "extended": False}], False),           # every standard frame
)


def _frames() -> list[tuple[int, can.Message]]:
    """(sending bus index, frame): standard and extended ids, FD and classic, a remote frame."""
    sends = []
    for i, (sender, frame_id, extended) in enumerate((
            (0, 0x181, False), (4, 0x080, False), (2, 0x281, False), (3, 0x28F, True), (4, 0x1234_5678, True),
            (0, 0x1234_5778, True), (2, 0x181, True), (2, 0x291, False), (3, 0x701, False))):
        fd = i % 2 == 0
        msg = can.Message(timestamp=0.001 * i, arbitration_id=frame_id, is_extended_id=extended,
                          data=bytes(range(i, i + (12 if fd else 8))), is_fd=fd, bitrate_switch=fd,
                          channel="back-to-back")
        sends.append((sender, msg))
    sends.append((3, can.Message(arbitration_id=0x181, is_extended_id=False, is_remote_frame=True, dlc=2,
                                 channel="back-to-back")))
    return sends


def _received(interface: str, extra: dict) -> list[list[tuple]]:
    """Every bus's received frames, as plain tuples, after the sends of ``_frames()``."""
    channel = "back-to-back"        # the senders' channel too: virtual stamps it, the lockstep bus keeps theirs
    buses = [can.Bus(interface=interface, channel=channel, can_filters=filters, receive_own_messages=own, **extra)
             for filters, own in BUS_SETUPS]
    try:
        for sender, msg in _frames():
            buses[sender].send(msg)
        out = []
        for bus in buses:
            frames = []
            while (msg := bus.recv(timeout=0.02)) is not None:
                frames.append((msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame,
                               msg.is_fd, msg.bitrate_switch, msg.error_state_indicator, msg.dlc, bytes(msg.data),
                               msg.timestamp, msg.channel, msg.is_rx))
            out.append(frames)
        return out
    finally:
        for bus in buses:
            bus.shutdown()


def test_the_same_frames_in_the_same_order_with_the_same_filters_as_virtual():
    lockstep = _received(INTERFACE_NAME, {})
    virtual = _received("virtual", {"preserve_timestamps": True})      # the lockstep bus keeps the sender's
    assert lockstep == virtual
    # Not vacuous: the unfiltered bus got everyone else's frames, the filters dropped some, the
    # empty filter list everything, and the bus with receive_own_messages its own (is_rx False).
    sent = _frames()
    assert len(virtual[0]) == sum(sender != 0 for sender, _ in sent)
    assert [f[0] for f in virtual[1]] == [0x181, 0x080, 0x181]          # not 0x181 extended; the remote one
    assert virtual[1][-1][2]
    assert [(f[0], f[-1]) for f in virtual[2]] == [(0x281, False), (0x28F, True)]   # its own, then extended
    assert [f[0] for f in virtual[3]] == [0x1234_5678]                  # not 0x1234_5778
    assert [f[0] for f in virtual[4]] == [0x181, 0x281, 0x291, 0x701, 0x181]


def test_a_frame_reaches_every_receiver_as_sent_and_the_sender_only_as_a_copy():
    channel = f"lockstep-same-{next(_channels)}"
    sender = LockstepBus(channel, receive_own_messages=True)
    receivers = [LockstepBus(channel) for _ in range(3)]
    try:
        msg = can.Message(arbitration_id=0x181, data=b"\x01\x02", is_extended_id=False, timestamp=2.5)
        sender.send(msg)
        assert all(bus.recv(timeout=0) is msg for bus in receivers)       # no copy per receiver
        own = sender.recv(timeout=0)
        assert own is not msg and own.equals(msg, timestamp_delta=0.0, check_direction=False)
        assert not own.is_rx and msg.is_rx
        assert all(bus.recv(timeout=0) is None for bus in (sender, *receivers))
    finally:
        for bus in (sender, *receivers):
            bus.shutdown()


def test_a_receive_with_a_timeout_waits_for_another_thread():
    channel = f"lockstep-thread-{next(_channels)}"
    waiting, sending = LockstepBus(channel), LockstepBus(channel)
    try:
        started = time.monotonic()
        assert waiting.recv(timeout=0.05) is None
        assert time.monotonic() - started >= 0.05
        msg = can.Message(arbitration_id=0x701, data=b"\x05", is_extended_id=False)
        timer = threading.Timer(0.05, sending.send, (msg,))
        timer.start()
        assert waiting.recv(timeout=5.0) is msg
        timer.join()
    finally:
        waiting.shutdown()
        sending.shutdown()


def test_a_shut_down_bus_neither_sends_nor_receives_and_leaves_the_channel():
    channel = f"lockstep-closed-{next(_channels)}"
    first, second = LockstepBus(channel), LockstepBus(channel)
    second.shutdown()
    first.send(can.Message(arbitration_id=0x080, data=b"", is_extended_id=False))   # no one left to get it
    for call in (lambda: second.send(can.Message(arbitration_id=0x080)), lambda: second.recv(timeout=0)):
        with pytest.raises(can.CanOperationError):
            call()
    third = LockstepBus(channel)
    assert third.recv(timeout=0) is None
    first.shutdown()
    third.shutdown()


def test_python_can_finds_the_interface_by_name_and_it_is_the_default():
    assert INTERFACE_NAME in can.VALID_INTERFACES and DEFAULT_INTERFACE == INTERFACE_NAME
    bus = open_bus(channel=f"lockstep-default-{next(_channels)}", fd=False)
    try:
        assert type(bus) is LockstepBus and bus.protocol is can.CanProtocol.CAN_20
    finally:
        bus.shutdown()
    with can.Bus(interface=INTERFACE_NAME, channel="lockstep-fd") as bus:
        assert type(bus) is LockstepBus and bus.protocol is can.CanProtocol.CAN_FD


def test_the_frames_of_a_run_are_plain_can_messages(tmp_path):
    """A tap on the run's channel sees every frame both the controller and the nodes send."""
    program = write_program(tmp_path, length_mm=5.0)
    tap = LockstepBus("lockstep-plain")
    try:
        assert main(["run", str(program), "--quiet", "--channel", "lockstep-plain"]) == 0
        frames = []
        while (msg := tap.recv(timeout=0)) is not None:
            frames.append(msg)
    finally:
        tap.shutdown()
    assert {type(msg) for msg in frames} == {can.Message}
    frame_ids = {msg.arbitration_id for msg in frames}
    assert {0x080, 0x281, 0x181, 0x182, 0x187, 0x188} <= frame_ids    # SYNC, JointSetpoints, ArcCommand, Drive1/6, Wps


def test_a_run_logs_the_same_bytes_on_virtual(tmp_path):
    """``weldemu run --interface virtual`` (python-can's own in-process bus) writes the default's log."""
    program = write_program(tmp_path, length_mm=5.0)
    logs = {}
    for interface in (INTERFACE_NAME, "virtual"):
        logs[interface] = tmp_path / f"{interface}.log"
        assert main(["run", str(program), "--quiet", "--interface", interface, "--channel", "lockstep-same-log",
                     "--log", str(logs[interface])]) == 0
    frames = logs[INTERFACE_NAME].read_bytes()
    assert frames.count(b"\n") > 1000 and frames == logs["virtual"].read_bytes()
