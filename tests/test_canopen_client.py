"""The emulated CANopen nodes as the ``canopen`` library (2.4.1) sees them: an independent SDO client and NMT master.

Every default in the shipped EDS (parsed by canopen) is what the node's SDO
server returns; segmented upload and download; the CiA 301 abort codes as
canopen raises them; the CiA 402 state machine driven by ``canopen.BaseNode402``;
NMT, heartbeat states and PDO remapping through canopen's own NMT and PDO classes.
"""
from __future__ import annotations

import time

import canopen
import pytest
from canopen.sdo.exceptions import SdoAbortedError

from canbus.canopen.drive import CanopenDrive
from canbus.canopen.eds import DRIVE_EDS, WPS_EDS, eds_path, eds_text
from canbus.canopen.node import CanopenNode
from canbus.canopen.wps import CanopenWps
from canbus.canopen.od import Access, DataType, DeviceInfo, Entry, ObjectDictionary, ObjectType, compound, var
from canopen_bus import master, new_channel, served

DRIVE_NODE_ID = 2       # joint 1
WPS_NODE_ID = 8
#: canopen's SDO response timeout is 0.3 s; the test machine's cores are shared, so more.
SDO_TIMEOUT_S = 2.0


def _remote(node: canopen.RemoteNode) -> canopen.RemoteNode:
    node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
    return node


BOOTUP = 0


def _booted(remote: canopen.RemoteNode) -> list[int]:
    """The heartbeat states ``remote`` receives from now on (canopen's ``wait_for_bootup`` misses a
    boot-up that comes before it is called)."""
    states: list[int] = []
    remote.nmt.add_heartbeat_callback(states.append)
    return states


def _wait_for_bootup(states: list[int], timeout_s: float = 2.0) -> None:
    deadline_s = time.monotonic() + timeout_s
    while BOOTUP not in states:
        assert time.monotonic() < deadline_s, f"no boot-up message, states {states}"
        time.sleep(0.005)
    states.clear()


@pytest.fixture
def drive():
    """A canopen RemoteNode (the shipped EDS) talking to the emulated drive of joint 1, booted,
    and the heartbeat states it has received since."""
    channel = new_channel()
    emulated = CanopenDrive(1)
    with master(channel) as network:
        remote = _remote(canopen.RemoteNode(DRIVE_NODE_ID, str(eds_path(DRIVE_EDS))))
        network.add_node(remote)
        states = _booted(remote)
        with served(channel, [emulated]):
            _wait_for_bootup(states)
            yield remote, emulated, states


def _readable_variables(od: canopen.ObjectDictionary):
    for obj in od.values():
        members = obj.values() if isinstance(obj, (canopen.objectdictionary.ODRecord,
                                                   canopen.objectdictionary.ODArray)) else [obj]
        for var in members:
            if var.readable:
                yield var


def _assert_every_default_is_served(remote: canopen.RemoteNode) -> int:
    checked = 0
    for var in _readable_variables(remote.object_dictionary):
        raw = remote.sdo.upload(var.index, var.subindex)
        assert var.decode_raw(raw) == var.default, f"0x{var.index:04X} sub {var.subindex} {var.name}"
        checked += 1
    return checked


def test_every_drive_eds_default_is_what_the_sdo_server_returns(drive):
    remote, _, _ = drive
    assert _assert_every_default_is_served(remote) > 60


def test_every_wps_eds_default_is_what_the_sdo_server_returns():
    channel = new_channel()
    with master(channel) as network:
        remote = _remote(canopen.RemoteNode(WPS_NODE_ID, str(eds_path(WPS_EDS))))
        network.add_node(remote)
        states = _booted(remote)
        with served(channel, [CanopenWps()]):
            _wait_for_bootup(states)
            assert _assert_every_default_is_served(remote) > 40
            assert remote.sdo[0x1000].raw == 0             # no standard device profile (CiA 301)
            assert remote.sdo[0x1400][1].raw == 0x200 + WPS_NODE_ID


def test_identity_and_device_type_as_cia_402_defines_them(drive):
    remote, _, _ = drive
    assert remote.sdo[0x1000].raw == 0x00020192            # profile 402, servo drive
    assert remote.sdo[0x6502].raw & (1 << 7)               # cyclic synchronous position supported
    assert remote.sdo["Modes of operation display"].raw == 8
    # CiA 301 pre-defined connection set for node 2
    assert remote.sdo[0x1014].raw == 0x82
    assert remote.sdo[0x1400][1].raw == 0x202
    assert remote.sdo[0x1800][1].raw == 0x182
    assert remote.sdo[0x1600][1].raw == 0x60400010 and remote.sdo[0x1600][2].raw == 0x607A0020
    assert remote.sdo[0x1A00][1].raw == 0x60410010 and remote.sdo[0x1A00][2].raw == 0x60640020


def test_segmented_upload_of_the_device_name(drive):
    remote, _, _ = drive
    name = remote.sdo[0x1008].raw
    assert name == "weldemu CiA 402 drive" and len(name) > 4 * 2 + 7   # several segments


def test_segmented_download_then_expedited_read_back(drive):
    remote, emulated, _ = drive
    remote.sdo.download(0x6065, 0, (123456).to_bytes(4, "little"), force_segment=True)
    assert remote.sdo[0x6065].raw == 123456
    remote.sdo.download(0x607D, 2, (-1000000).to_bytes(4, "little", signed=True), force_segment=True)
    assert remote.sdo[0x607D][2].raw == -1000000
    assert emulated.store[0x607D, 2] == -1000000


@pytest.mark.parametrize("access, code", [
    (lambda r: r.sdo.upload(0x2000, 0), 0x06020000),                               # no such object
    (lambda r: r.sdo.upload(0x1018, 9), 0x06090011),                               # no such sub-index
    (lambda r: r.sdo.download(0x6041, 0, b"\x00\x00"), 0x06010002),                 # statusword is ro
    (lambda r: r.sdo.download(0x1008, 0, b"robot"), 0x06010002),                    # const
    (lambda r: r.sdo.download(0x6060, 0, b"\x01"), 0x06090030),                     # profile position: refused
    (lambda r: r.sdo.download(0x6060, 0, b"\x09"), 0x06090030),                     # CSV: refused
    (lambda r: r.sdo.download(0x1019, 0, b"\x01"), 0x06090030),                     # reserved value (CiA 301)
    (lambda r: r.sdo.download(0x6040, 0, b"\x06\x00\x00\x00"), 0x06070010),         # 4 bytes for a UNSIGNED16
    (lambda r: r.sdo.download(0x6065, 0, b"\x01\x02\x03\x04\x05", force_segment=True), 0x06070010),
    (lambda r: r.sdo.open(0x1008, 0, "rb", block_transfer=True).read(), 0x05040001),  # block upload
])
def test_abort_codes_as_canopen_raises_them(drive, access, code):
    remote, _, _ = drive
    with pytest.raises(SdoAbortedError) as raised:
        access(remote)
    assert raised.value.code == code


def test_a_write_only_object_aborts_a_read(tmp_path):
    # Neither device has a write-only object: a dictionary with one, its generated EDS, canopen's client.
    dictionary = ObjectDictionary("t.eds", "test", DeviceInfo("t", 0, "t", 0, 0, (1000,)), (
        var(0x1000, "Device type", DataType.UNSIGNED32, Access.RO, 0),
        var(0x1001, "Error register", DataType.UNSIGNED8, Access.RO, 0),
        var(0x1017, "Producer heartbeat time", DataType.UNSIGNED16, Access.RW, 100),
        compound(0x1018, "Identity object", ObjectType.RECORD, [Entry(1, "Vendor-ID", DataType.UNSIGNED32, Access.RO, 0)]),
        var(0x2000, "Command", DataType.UNSIGNED8, Access.WO, 0)))
    eds = tmp_path / "t.eds"
    eds.write_text(eds_text(dictionary))
    channel = new_channel()
    emulated = CanopenNode(dictionary, 9)
    with master(channel) as network:
        remote = _remote(canopen.RemoteNode(9, str(eds)))
        network.add_node(remote)
        states = _booted(remote)
        with served(channel, [emulated]):
            _wait_for_bootup(states)
            remote.sdo[0x2000].raw = 3
            with pytest.raises(SdoAbortedError) as raised:
                remote.sdo.upload(0x2000, 0)
    assert raised.value.code == 0x06010001
    assert emulated.store[0x2000, 0] == 3


def test_cia_402_state_machine_through_base_node_402(drive):
    _, emulated, _ = drive
    node = _remote(canopen.BaseNode402(DRIVE_NODE_ID, str(eds_path(DRIVE_EDS))))
    node.TIMEOUT_SWITCH_STATE_SINGLE = node.TIMEOUT_SWITCH_STATE_FINAL = SDO_TIMEOUT_S
    drive[0].network.add_node(node)     # replaces the RemoteNode of the same id
    assert node.state == "SWITCH ON DISABLED"
    node.state = "OPERATION ENABLED"
    assert node.state == "OPERATION ENABLED"
    assert node.sdo[0x6041].raw & 0x6F == 0x27          # CiA 402 state coding: operation enabled
    node.state = "READY TO SWITCH ON"
    assert node.sdo[0x6041].raw & 0x6F == 0x21
    node.state = "SWITCH ON DISABLED"
    assert node.sdo[0x6041].raw & 0x4F == 0x40
    assert emulated.machine.state.name == "SWITCH_ON_DISABLED"


def test_fault_reset_by_controlword_bit_7(drive):
    remote, emulated, _ = drive
    emulated.machine.fault()
    emulated.machine.stopped()          # fault reaction done: FAULT
    assert remote.sdo[0x6041].raw & 0x4F == 0x08
    remote.sdo[0x6040].raw = 0x0080     # rising edge of bit 7
    assert remote.sdo[0x6041].raw & 0x4F == 0x40


def _heartbeat_state(remote: canopen.RemoteNode, expected: str, timeout_s: float = 2.0) -> str:
    """The state of the first heartbeat that reports ``expected`` (a beat sent before an NMT
    command may still be on its way), or of the last one when ``timeout_s`` has passed."""
    deadline_s = time.monotonic() + timeout_s
    remote.nmt.wait_for_heartbeat(timeout_s)
    while remote.nmt.state != expected and time.monotonic() < deadline_s:
        remote.nmt.wait_for_heartbeat(timeout_s)
    return remote.nmt.state


def test_nmt_states_and_heartbeat_seen_by_the_canopen_master(drive):
    remote, emulated, _ = drive
    assert _heartbeat_state(remote, "PRE-OPERATIONAL") == "PRE-OPERATIONAL"
    remote.nmt.state = "OPERATIONAL"
    assert _heartbeat_state(remote, "OPERATIONAL") == "OPERATIONAL"
    assert remote.sdo[0x1000].raw == 0x00020192         # SDO works in OPERATIONAL
    remote.nmt.state = "STOPPED"
    assert _heartbeat_state(remote, "STOPPED") == "STOPPED"
    remote.sdo.RESPONSE_TIMEOUT = 0.3
    with pytest.raises(canopen.SdoCommunicationError):  # no SDO in STOPPED (CiA 301)
        remote.sdo.upload(0x1000, 0)
    remote.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
    remote.nmt.state = "PRE-OPERATIONAL"
    assert _heartbeat_state(remote, "PRE-OPERATIONAL") == "PRE-OPERATIONAL"


def test_reset_node_restores_defaults_and_boots_again(drive):
    remote, _, states = drive
    remote.sdo[0x6065].raw = 5
    remote.sdo[0x1017].raw = 50
    remote.sdo[0x6040].raw = 0x06
    assert remote.sdo[0x6041].raw & 0x6F == 0x21
    remote.nmt.state = "RESET"
    _wait_for_bootup(states)
    assert remote.sdo[0x6065].raw == remote.object_dictionary[0x6065].default
    assert remote.sdo[0x1017].raw == remote.object_dictionary[0x1017].default
    assert remote.sdo[0x6041].raw & 0x4F == 0x40


def test_reset_communication_keeps_the_application_objects(drive):
    remote, _, states = drive
    remote.sdo[0x6065].raw = 5
    remote.sdo[0x1017].raw = 50
    remote.nmt.state = "RESET COMMUNICATION"
    _wait_for_bootup(states)
    assert remote.sdo[0x6065].raw == 5
    assert remote.sdo[0x1017].raw == remote.object_dictionary[0x1017].default


def test_pdo_remap_with_canopens_pdo_classes_in_pre_operational(drive):
    remote, emulated, _ = drive
    remote.tpdo.read()
    assert [v.index for v in remote.tpdo[1].map] == [0x6041, 0x6064]
    tpdo = remote.tpdo[1]
    tpdo.clear()
    tpdo.add_variable(0x6041)
    tpdo.add_variable(0x6061)
    tpdo.add_variable(0x60F4)
    tpdo.trans_type = 1
    tpdo.enabled = True
    tpdo.save()                             # disable, sub 0 = 0, entries, sub 0 = n, enable
    assert [emulated.store[0x1A00, s] for s in range(4)] == [3, 0x60410010, 0x60610008, 0x60F40020]
    assert emulated.store[0x1800, 1] == 0x182     # valid again, same id
    remote.tpdo.read()
    assert [v.index for v in remote.tpdo[1].map] == [0x6041, 0x6061, 0x60F4]


@pytest.mark.parametrize("index, sub, value, code", [
    (0x1A00, 1, 0x60420010, 0x06020000),    # no object 0x6042
    (0x1A00, 1, 0x60650020, 0x06040041),    # following error window is not mappable
    (0x1A00, 1, 0x60410020, 0x06040041),    # wrong length for the statusword
    (0x1800, 1, 0x00000183, 0x06090030),    # a valid PDO's CAN id changes only through bit 31
    (0x1801, 1, 0xA0000282, 0x06090030),    # bit 29: a 29-bit id
])
def test_pdo_parameters_refuse_what_cia_301_forbids(drive, index, sub, value, code):
    remote, _, _ = drive
    with pytest.raises(SdoAbortedError) as raised:
        remote.sdo[index][sub].raw = value
    assert raised.value.code == code


def test_sync_counter_overflow_changes_only_without_a_communication_cycle(drive):
    remote, _, _ = drive
    remote.sdo[0x1019].raw = 16
    remote.sdo[0x1006].raw = 2000
    with pytest.raises(SdoAbortedError) as raised:
        remote.sdo[0x1019].raw = 0
    assert raised.value.code == 0x08000022
    assert remote.sdo[0x1019].raw == 16


def test_more_than_64_bits_cannot_be_mapped(drive):
    remote, _, _ = drive
    remote.sdo[0x1A01][0].raw = 0
    remote.sdo[0x1A01][3].raw = 0x60640020
    with pytest.raises(SdoAbortedError) as raised:
        remote.sdo[0x1A01][0].raw = 3        # 32 + 32 + 32 bits
    assert raised.value.code == 0x06040042


def test_pdo_mapping_is_refused_outside_pre_operational(drive):
    remote, emulated, _ = drive
    remote.nmt.state = "OPERATIONAL"
    assert _heartbeat_state(remote, "OPERATIONAL") == "OPERATIONAL"
    with pytest.raises(SdoAbortedError) as raised:
        remote.sdo[0x1600][0].raw = 0
    assert raised.value.code == 0x08000022
    assert emulated.store[0x1600, 0] == 2
    remote.nmt.state = "PRE-OPERATIONAL"
    assert _heartbeat_state(remote, "PRE-OPERATIONAL") == "PRE-OPERATIONAL"
    remote.sdo[0x1600][0].raw = 1
    assert emulated.store[0x1600, 0] == 1
