"""The SDO server and NMT slave frame by frame, against the byte layouts of CiA 301 (no client library).

Expected frames are written out from the standard: command specifiers,
toggle bits, ``n`` (bytes without data), the abort frame ``80 idx sub code``.
Time is emulated (``poll(now_s)``), so heartbeat schedules are exact.
"""
from __future__ import annotations

import struct

import can
import pytest

from canbus.canopen.dictionaries import drive_dictionary
from canbus.canopen.drive import CanopenDrive
from canbus.canopen.node import CanopenNode
from canbus.canopen.od import Access, DataType, DeviceInfo, Entry, ObjectDictionary, var
from canbus.canopen.sdo import ObjectStore, SdoServer

NODE_ID = 2


def request(*data: int, node_id: int = NODE_ID) -> can.Message:
    return can.Message(arbitration_id=0x600 + node_id, data=bytes(data), is_extended_id=False)


def abort(index: int, sub: int, code: int) -> bytes:
    return struct.pack("<BHBI", 0x80, index, sub, code)


@pytest.fixture
def server() -> SdoServer:
    drive = CanopenDrive(1)
    return drive.sdo


def respond(server: SdoServer, *data: int) -> bytes:
    response = server.on_message(request(*data))
    assert response is not None and response.arbitration_id == 0x580 + NODE_ID and not response.is_extended_id
    assert len(response.data) == 8
    return bytes(response.data)


def test_expedited_upload_of_the_device_type(server):
    # 0x43: scs 2, n = 0, e = 1, s = 1; the value little-endian
    assert respond(server, 0x40, 0x00, 0x10, 0, 0, 0, 0, 0) == bytes([0x43, 0x00, 0x10, 0, 0x92, 0x01, 0x02, 0x00])


def test_expedited_upload_of_shorter_types_sets_n(server):
    # 0x6041 UNSIGNED16: n = 2 -> 0x4B; switch on disabled 0x40 plus remote 0x200 (CiA 402 bit 9)
    assert respond(server, 0x40, 0x41, 0x60, 0, 0, 0, 0, 0) == bytes([0x4B, 0x41, 0x60, 0, 0x40, 0x02, 0, 0])
    # 0x6060 INTEGER8: n = 3 -> 0x4F
    assert respond(server, 0x40, 0x60, 0x60, 0, 0, 0, 0, 0) == bytes([0x4F, 0x60, 0x60, 0, 8, 0, 0, 0])


def test_segmented_upload_with_alternating_toggle(server):
    name = b"weldemu CiA 402 drive"
    assert respond(server, 0x40, 0x08, 0x10, 0, 0, 0, 0, 0) == bytes([0x41, 0x08, 0x10, 0]) + struct.pack("<I", len(name))
    received = b""
    toggle = 0
    while True:
        segment = respond(server, 0x60 | toggle << 4, 0, 0, 0, 0, 0, 0, 0)
        assert segment[0] >> 5 == 0 and (segment[0] >> 4) & 1 == toggle
        unused = (segment[0] >> 1) & 7
        received += segment[1:8 - unused]
        if segment[0] & 1:
            break
        toggle ^= 1
    assert received == name


def test_a_repeated_toggle_bit_aborts_the_upload(server):
    respond(server, 0x40, 0x08, 0x10, 0, 0, 0, 0, 0)
    respond(server, 0x60, 0, 0, 0, 0, 0, 0, 0)
    assert respond(server, 0x60, 0, 0, 0, 0, 0, 0, 0) == abort(0x1008, 0, 0x05030000)
    # the transfer is over: a further segment request has no transfer to continue
    assert respond(server, 0x70, 0, 0, 0, 0, 0, 0, 0) == abort(0x1008, 0, 0x05040001)


def test_expedited_download_and_its_confirmation(server):
    # 0x2B: ccs 1, n = 2, e = 1, s = 1: UNSIGNED16 0x1017 = 250 ms
    assert respond(server, 0x2B, 0x17, 0x10, 0, 0xFA, 0, 0, 0) == bytes([0x60, 0x17, 0x10, 0, 0, 0, 0, 0])
    assert server.store[0x1017, 0] == 250


def test_expedited_download_without_size_takes_the_types_length(server):
    # e = 1, s = 0: four data bytes, the UNSIGNED16 takes the first two
    assert respond(server, 0x22, 0x17, 0x10, 0, 0x2C, 0x01, 0xFF, 0xFF)[0] == 0x60
    assert server.store[0x1017, 0] == 300


def test_segmented_download_with_toggle_and_length_check(server):
    value = (-2_000_000).to_bytes(4, "little", signed=True)
    assert respond(server, 0x21, 0x7D, 0x60, 1, 4, 0, 0, 0) == bytes([0x60, 0x7D, 0x60, 1, 0, 0, 0, 0])
    # last segment (c = 1) with 4 of 7 bytes: n = 3 -> 0x07
    assert respond(server, 0x07, *value, 0, 0, 0) == bytes([0x20, 0, 0, 0, 0, 0, 0, 0])
    assert server.store[0x607D, 1] == -2_000_000


def test_segmented_download_toggle_error(server):
    respond(server, 0x21, 0x65, 0x60, 0, 4, 0, 0, 0)
    assert respond(server, 0x10 | 0x07, 1, 2, 3, 4, 0, 0, 0) == abort(0x6065, 0, 0x05030000)
    assert server.store[0x6065, 0] == drive_dictionary().object(0x6065).entries[0].default


def test_segmented_download_of_the_wrong_size_is_refused_at_once(server):
    assert respond(server, 0x21, 0x65, 0x60, 0, 2, 0, 0, 0) == abort(0x6065, 0, 0x06070010)


@pytest.mark.parametrize("data, code", [
    ((0xE0, 0x00, 0x10, 0, 0, 0, 0, 0), 0x05040001),        # ccs 7: no such command
    ((0xC0, 0x00, 0x10, 0, 0, 0, 0, 0), 0x05040001),        # block download: not supported
    ((0xA0, 0x00, 0x10, 0, 0, 0, 0, 0), 0x05040001),        # block upload: not supported
    ((0x40, 0x00, 0x30, 0, 0, 0, 0, 0), 0x06020000),        # no object 0x3000
    ((0x40, 0x18, 0x10, 5, 0, 0, 0, 0), 0x06090011),        # 0x1018 has sub 0..4
    ((0x2B, 0x41, 0x60, 0, 0, 0, 0, 0), 0x06010002),        # statusword ro
    ((0x23, 0x00, 0x10, 0, 0, 0, 0, 0), 0x06010002),        # device type ro
    ((0x2F, 0x60, 0x60, 0, 1, 0, 0, 0), 0x06090030),        # mode 1 (profile position)
    ((0x2F, 0x60, 0x60, 0, 0xF8, 0, 0, 0), 0x06090030),     # mode -8 (manufacturer)
    ((0x23, 0x85, 0x60, 0, 0, 0, 0, 0), 0x06090030),        # quick-stop deceleration 0
    ((0x23, 0x40, 0x60, 0, 6, 0, 0, 0), 0x06070010),        # 4 bytes into the UNSIGNED16 controlword
])
def test_abort_frames(server, data, code):
    index, sub = struct.unpack_from("<HB", bytes(data), 1)
    assert respond(server, *data) == abort(index, sub, code)


def test_write_only_objects_cannot_be_read():
    # No standard object of the two devices is write-only: a dictionary with one.
    dictionary = ObjectDictionary("t.eds", "test", DeviceInfo("t", 0, "t", 0, 0, (1000,)), (
        var(0x1000, "Device type", DataType.UNSIGNED32, Access.RO, 0),
        var(0x2000, "Command", DataType.UNSIGNED8, Access.WO, 0)))
    server = SdoServer(ObjectStore(dictionary, NODE_ID))
    assert respond(server, 0x40, 0x00, 0x20, 0, 0, 0, 0, 0) == abort(0x2000, 0, 0x06010001)
    assert respond(server, 0x2F, 0x00, 0x20, 0, 7, 0, 0, 0)[0] == 0x60
    assert server.store[0x2000, 0] == 7


def test_frames_that_are_not_requests_for_this_node_are_ignored(server):
    assert server.on_message(request(0x40, 0x00, 0x10, 0, 0, 0, 0, 0, node_id=3)) is None
    assert server.on_message(request(0x40, 0x00, 0x10, 0)) is None                # not 8 bytes
    client_abort = request(0x80, 0x00, 0x10, 0, 0, 0, 4, 5)
    assert server.on_message(client_abort) is None


def test_a_range_is_checked_against_the_entry():
    with pytest.raises(ValueError):
        Entry(0, "x", DataType.UNSIGNED8, Access.RW, 300)
    with pytest.raises(ValueError):
        Entry(0, "x", DataType.INTEGER8, Access.RW, 0, low=-200)


# -- NMT and heartbeat on emulated time -------------------------------------------------------
def _beats(node: CanopenNode, times_s: list[float]) -> list[tuple[float, int]]:
    out = []
    for t in times_s:
        out += [(t, msg.data[0]) for msg in node.poll(t) if msg.arbitration_id == 0x700 + node.node_id]
    return out


def _ticks(first_s: float, last_s: float, step_s: float = 0.001) -> list[float]:
    return [round(first_s + k * step_s, 6) for k in range(round((last_s - first_s) / step_s) + 1)]


def test_boot_up_then_heartbeats_every_0x1017_ms():
    drive = CanopenDrive(1)
    # CiA 301: boot-up = heartbeat frame with state 0; then PRE-OPERATIONAL (127) every 100 ms
    assert _beats(drive, _ticks(0.0, 0.25)) == [(0.0, 0), (0.1, 127), (0.2, 127)]


def test_a_new_heartbeat_period_applies_from_the_next_beat_and_0_stops_them():
    drive = CanopenDrive(1)
    _beats(drive, _ticks(0.0, 0.25))
    drive.on_message(request(0x2B, 0x17, 0x10, 0, 20, 0, 0, 0), 0.25)
    assert [t for t, _ in _beats(drive, _ticks(0.251, 0.4))] == [0.3, 0.32, 0.34, 0.36, 0.38, 0.4]
    drive.on_message(request(0x2B, 0x17, 0x10, 0, 0, 0, 0, 0), 0.4)
    assert _beats(drive, _ticks(0.401, 1.0)) == []


def test_nmt_commands_and_node_id_0():
    drive = CanopenDrive(1)
    drive.poll(0.0)
    nmt = lambda command, node_id: can.Message(arbitration_id=0, data=bytes([command, node_id]),
                                               is_extended_id=False)
    drive.on_message(nmt(0x01, 3), 0.01)                       # another node
    assert _beats(drive, [0.1]) == [(0.1, 127)]
    drive.on_message(nmt(0x01, 0), 0.11)                       # all nodes: start
    assert _beats(drive, [0.2]) == [(0.2, 5)]
    drive.on_message(nmt(0x02, 2), 0.21)                       # stop
    assert _beats(drive, [0.3]) == [(0.3, 4)]
    drive.on_message(request(0x40, 0x00, 0x10, 0, 0, 0, 0, 0), 0.31)
    assert drive.poll(0.31) == []                              # no SDO in STOPPED
    drive.on_message(nmt(0x81, 2), 0.32)                       # reset node: boot-up again
    assert _beats(drive, [0.33]) == [(0.33, 0)]
