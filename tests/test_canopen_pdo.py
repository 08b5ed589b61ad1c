"""Synchronous PDOs of the emulated drive: frame by frame on emulated time (CiA 301 layouts), and with the
canopen library's PDO classes and SYNC on a virtual bus."""
from __future__ import annotations

import struct

import can
import canopen
import pytest

from canbus.canopen.drive import CanopenDrive
from canbus.canopen.eds import DRIVE_EDS, eds_path
from canopen_bus import frame, master, new_channel, nmt_frame, sdo_download, served

NODE_ID = 2
SYNC = frame(0x080, b"")


def nmt(command: int) -> can.Message:
    return nmt_frame(command, NODE_ID)


def sdo_write(index: int, sub: int, fmt: str, value: int) -> can.Message:
    return sdo_download(NODE_ID, index, sub, fmt, value)


def pdos(drive: CanopenDrive, msg: can.Message, now_s: float = 0.01) -> list[can.Message]:
    drive.on_message(msg, now_s)
    return [m for m in drive.poll(now_s) if 0x180 <= m.arbitration_id < 0x580]


def booted() -> CanopenDrive:
    drive = CanopenDrive(1)
    drive.poll(0.0)
    return drive


@pytest.fixture
def operational() -> CanopenDrive:
    drive = booted()
    drive.on_message(nmt(0x01), 0.001)
    return drive


def test_no_pdo_outside_operational():
    drive = booted()
    assert pdos(drive, SYNC) == []
    drive.on_message(frame(0x202, bytes([0x06, 0, 1, 0, 0, 0])), 0.01)
    assert pdos(drive, SYNC) == [] and drive.store[0x607A, 0] == 0


def test_tpdo1_at_every_sync_with_statusword_and_position(operational):
    (tpdo,) = pdos(operational, SYNC)
    # 0x182: statusword 0x0240 (switch on disabled + remote), position actual value 0 (INTEGER32)
    assert tpdo.arbitration_id == 0x182 and bytes(tpdo.data) == bytes([0x40, 0x02, 0, 0, 0, 0])
    assert not tpdo.is_fd and not tpdo.is_extended_id


def test_rpdo1_takes_effect_at_the_next_sync(operational):
    # 0x202: controlword 0x0006 (shutdown), target position 1000 urad
    assert pdos(operational, frame(0x202, bytes([0x06, 0x00]) + (1000).to_bytes(4, "little"))) == []
    assert operational.store[0x607A, 0] == 0 and operational.statusword() & 0x4F == 0x40
    (tpdo,) = pdos(operational, SYNC)
    assert operational.store[0x607A, 0] == 1000
    assert struct.unpack("<H", tpdo.data[:2])[0] & 0x6F == 0x21      # ready to switch on, at this SYNC


def test_a_short_rpdo_is_dropped(operational):
    pdos(operational, frame(0x202, bytes([0x06, 0x00, 0xE8, 0x03])))
    pdos(operational, SYNC)
    assert operational.statusword() & 0x4F == 0x40 and operational.store[0x607A, 0] == 0


def test_transmission_type_n_sends_at_every_nth_sync():
    drive = booted()
    drive.on_message(sdo_write(0x1800, 2, "B", 3), 0.001)
    drive.on_message(nmt(0x01), 0.002)
    assert [len(pdos(drive, SYNC)) for _ in range(7)] == [0, 0, 1, 0, 0, 1, 0]


def test_a_disabled_tpdo_is_not_sent_and_an_enabled_one_is():
    drive = booted()
    drive.on_message(sdo_write(0x1800, 1, "I", 0x80000182), 0.001)     # TPDO1 off
    drive.on_message(sdo_write(0x1801, 1, "I", 0x00000282), 0.001)     # TPDO2 on
    drive.on_message(nmt(0x01), 0.002)
    (tpdo,) = pdos(drive, SYNC)
    assert tpdo.arbitration_id == 0x282 and len(tpdo.data) == 8         # velocity + following error


def test_an_rpdo_cannot_map_a_read_only_object():
    drive = booted()
    drive.on_message(sdo_write(0x1600, 0, "B", 0), 0.001)
    drive.on_message(sdo_write(0x1600, 1, "I", 0x60410010), 0.001)     # statusword into an RPDO
    (response,) = drive.poll(0.001)[1:]
    assert bytes(response.data) == struct.pack("<BHBI", 0x80, 0x1600, 1, 0x06040041)


def test_canopen_master_drives_the_state_machine_by_pdo():
    channel = new_channel()
    emulated = CanopenDrive(1)
    with master(channel) as network:
        node = canopen.RemoteNode(NODE_ID, str(eds_path(DRIVE_EDS)))
        node.sdo.RESPONSE_TIMEOUT = 2.0
        network.add_node(node)
        with served(channel, [emulated]):
            node.tpdo.read()
            node.rpdo.read()
            node.nmt.state = "OPERATIONAL"
            node.nmt.wait_for_heartbeat(2.0)
            for controlword, state_bits in ((0x06, 0x21), (0x07, 0x23), (0x0F, 0x27)):
                node.rpdo[1]["Controlword"].raw = controlword
                node.rpdo[1]["Target position"].raw = -1234
                node.rpdo[1].transmit()
                network.sync.transmit()
                # the TPDO answering this SYNC shows the state the RPDO commanded (CiA 402 state coding)
                deadline = 20
                while node.tpdo[1]["Statusword"].raw & 0x6F != state_bits and deadline:
                    node.tpdo[1].wait_for_reception(2.0)
                    deadline -= 1
                assert node.tpdo[1]["Statusword"].raw & 0x6F == state_bits
            assert node.sdo[0x607A].raw == -1234
            # 0x6064 read between two SYNCs is the position the next SYNC's TPDO carries
            position = node.sdo[0x6064].raw
            node.rpdo[1].transmit()
            network.sync.transmit()
            node.tpdo[1].wait_for_reception(2.0)
            assert node.tpdo[1]["Position actual value"].raw == position
