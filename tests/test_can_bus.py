"""Bus factory: the in-process lockstep default (or virtual), python-can config, filters per node, errors, CLI flags."""
from __future__ import annotations

import argparse
import contextlib

import can
from can.interfaces.virtual import VirtualBus
import pytest

from canbus.bus import add_bus_arguments, bus_from_args, drive_node, open_bus, receive_filters
from canbus.codec import CellCodec
from canbus.errors import UserError
from canbus.lockstep import LockstepBus
from run_log import write_program
from weldemu.cell import Cell
from weldemu.cli import main

CODEC = CellCodec()


@contextlib.contextmanager
def opened(*args, **kwargs):
    bus = open_bus(*args, **kwargs)
    try:
        yield bus
    finally:
        bus.shutdown()


@pytest.fixture(autouse=True)
def no_python_can_config(monkeypatch):
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)


@pytest.mark.parametrize("interface, bus_class", [(None, LockstepBus), ("virtual", VirtualBus)])
def test_default_is_an_in_process_fd_lockstep_bus_and_virtual_works_too(interface, bus_class):
    with opened(interface) as a, opened(interface) as b:
        assert type(a) is bus_class and a.protocol is can.CanProtocol.CAN_FD
        sent = CODEC.encode_joint_setpoints([0.25] * 6, [15] * 6, 9)
        a.send(sent)
        got = b.recv(1.0)
    assert got.arbitration_id == 0x281 and bytes(got.data) == bytes(sent.data)
    assert got.is_fd and got.bitrate_switch and not got.is_extended_id


def test_channels_are_separate_buses():
    with opened(channel="cellA") as a, opened(channel="cellB") as b:
        a.send(CODEC.encode("SYNC", {"SYNC_Counter": 1}))
        assert b.recv(0.05) is None


def test_receive_filters_follow_the_dbc_receivers():
    def filter_ids(node):
        return {f["can_id"] for f in receive_filters(node)}
    # A drive needs NMT, SYNC, the controller's EMCY, JointSetpoints and the controller heartbeat.
    assert filter_ids(drive_node(3)) == {0x000, 0x080, 0x081, 0x281, 0x701}
    assert filter_ids("Wps") == {0x000, 0x080, 0x081, 0x181, 0x701}
    assert filter_ids("Controller") == (set(range(0x082, 0x089)) | set(range(0x182, 0x189))
                                        | set(range(0x702, 0x709)))
    assert all(f["can_mask"] == 0x7FF and f["extended"] is False for f in receive_filters("Drive1"))
    with pytest.raises(UserError, match="not a DBC node"):
        receive_filters("Drive7")


def test_filters_let_a_node_see_only_its_frames():
    wanted = {0x000, 0x080, 0x081, 0x281, 0x701}
    with opened(channel="filters") as tx, opened(channel="filters", can_filters=receive_filters("Drive2")) as rx:
        for msg in CODEC.db.messages:
            tx.send(can.Message(arbitration_id=msg.frame_id, is_extended_id=False, is_fd=True,
                                data=bytes(msg.length)))
        # The same number as an extended id is a different frame.
        tx.send(can.Message(arbitration_id=0x281, is_extended_id=True, is_fd=True, data=bytes(32)))
        got = []
        while (m := rx.recv(0.05)) is not None:
            got.append((m.arbitration_id, m.is_extended_id))
    assert sorted(got) == sorted((i, False) for i in wanted)


def test_socketcan_without_the_device_is_a_one_line_user_error():
    # No vcan here (and no AF_CAN on this kernel): the error must name the channel, not trace back.
    with pytest.raises(UserError, match=r"^cannot open socketcan channel weldemu_absent0: ") as info:
        open_bus("socketcan", "weldemu_absent0")
    assert "\n" not in str(info.value)


def test_socketcan_defaults_to_vcan0():
    try:
        bus = open_bus("socketcan")
    except UserError as exc:
        assert str(exc).startswith("cannot open socketcan channel vcan0: ")
    else:  # a machine with vcan0: it opened the right channel
        assert bus.channel_info.endswith("vcan0") or "vcan0" in str(bus.channel)
        bus.shutdown()


def test_unknown_interface_and_missing_serial_port():
    with pytest.raises(UserError, match="interface: cannot use 'nope'"):
        open_bus("nope")
    with pytest.raises(UserError, match="cannot open slcan channel /dev/weldemu-no-such-tty: "):
        open_bus("slcan", "/dev/weldemu-no-such-tty", fd=False)


def test_any_python_can_interface_slcan_over_a_pyserial_loop():
    # pyserial's loop:// echoes what slcan writes, so a sent classic frame comes back.
    with opened("slcan", "loop://", fd=False) as bus:
        bus.send(can.Message(arbitration_id=0x701, is_extended_id=False, data=b"\x05"))
        echoed = bus.recv(1.0)
    assert (echoed.arbitration_id, bytes(echoed.data)) == (0x701, b"\x05")


def test_slcan_carries_can_fd_with_a_data_bit_rate():
    # With --data-bitrate the factory gives slcan a BitTimingFd: a 32-byte FD frame with BRS
    # goes through pyserial's loop:// and comes back whole.
    frame = CODEC.encode_joint_setpoints([0.1, -0.2, 0.3, 0.0, 1.0, -1.0], [15] * 6, 42)
    with opened("slcan", "loop://", fd=True, bitrate=1_000_000, data_bitrate=5_000_000,
                sleep_after_open=0) as bus:
        bus.send(frame)
        echoed = bus.recv(1.0)
    assert (echoed.arbitration_id, echoed.is_fd, echoed.bitrate_switch) == (0x281, True, True)
    assert bytes(echoed.data) == bytes(frame.data)


def test_interface_and_channel_from_python_can_environment(monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from_env")
    with opened() as a, opened(interface="virtual", channel="from_env") as b:
        a.send(CODEC.encode("SYNC", {"SYNC_Counter": 7}))
        assert b.recv(1.0).data == b"\x07"
    monkeypatch.setenv("CAN_INTERFACE", "bogus")
    with pytest.raises(UserError, match="bogus"):
        open_bus()


def parse(argv):
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    return parser.parse_args(argv)


def test_cli_flags():
    args = parse([])
    assert (args.interface, args.channel, args.fd, args.bitrate, args.data_bitrate) == (None, None, True, None, None)
    args = parse(["--interface", "virtual", "--channel", "flags", "--no-fd", "--bitrate", "500000",
                  "--data-bitrate", "2000000"])
    bus = bus_from_args(args)
    try:
        assert bus.protocol is can.CanProtocol.CAN_20 and bus.channel_info.endswith("flags")
    finally:
        bus.shutdown()


def test_cli_rejects_nonpositive_bitrates():
    with pytest.raises(UserError, match="--data-bitrate: must be > 0"):
        bus_from_args(parse(["--data-bitrate", "0"]))


def test_run_with_a_configured_real_bus_keeps_its_nodes_in_process(monkeypatch, tmp_path):
    """A python-can configuration names the user's real bus: ``weldemu run`` with in-process nodes
    still runs on the in-process bus, and ``--no-nodes`` goes to the configured one."""
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    monkeypatch.setenv("CAN_CHANNEL", "nosuchcan9")
    program = write_program(tmp_path, length_mm=2.0)
    assert main(["run", str(program), "--quiet"]) == 0
    with pytest.raises(UserError, match="cannot open socketcan channel nosuchcan9"):
        Cell(parse([]), no_nodes=True)
