"""Fault-spec grammar, node selection, the threaded runner and the ``weldemu nodes`` command."""
from __future__ import annotations

import threading

import pytest

from canbus import ids
from canbus.bus import open_bus, receive_filters
from canbus.codec import CellCodec
from canbus.nodes.faults import FaultKind, FaultSpec, parse_fault, parse_faults
from canbus.nodes.nmt import NmtCommand, due_s, reached
from canbus.nodes.runner import build_nodes, dbc_node_name, parse_only, run_on_buses
from weldemu.cli import main as cli_main
from weldemu.errors import UserError

CODEC = CellCodec()


@pytest.mark.parametrize("text, expected", [
    ("drive3:drop@2.0s", FaultSpec("drive3", FaultKind.DROP, None, 2.0)),
    ("drive3:drop@2s+500ms", FaultSpec("drive3", FaultKind.DROP, None, 2.0, 0.5)),
    ("wps:ignition_fail=2", FaultSpec("wps", FaultKind.IGNITION_FAIL, 2.0)),
    ("wps:arc_loss@5.0s", FaultSpec("wps", FaultKind.ARC_LOSS, None, 5.0)),
    ("wps:wire_stick", FaultSpec("wps", FaultKind.WIRE_STICK, 1.0)),
    ("wps:gas_fault", FaultSpec("wps", FaultKind.GAS_FAULT)),
    ("drive2:freeze@1.0s", FaultSpec("drive2", FaultKind.FREEZE, None, 1.0)),
    ("drive1:noise=1e-4", FaultSpec("drive1", FaultKind.NOISE, 1e-4)),
    ("drive1:bias=-0.01", FaultSpec("drive1", FaultKind.BIAS, -0.01)),
])
def test_parse_fault(text, expected):
    assert parse_fault(text) == expected
    assert parse_fault(str(expected)) == expected          # round trip through the printed form


@pytest.mark.parametrize("text, message", [
    ("drive7:drop", "unknown node 'drive7'"),
    ("drive1:arc_loss", "unknown fault 'arc_loss' for drive1"),
    ("wps:freeze", "unknown fault 'freeze' for wps"),
    ("drive1:noise", "noise needs a value"),
    ("drive1:drop=3", "drop takes no value"),
    ("wps:ignition_fail=1.5", "whole number"),
    ("wps:ignition_fail=0", "whole number"),
    ("drive1:noise=-1", "noise standard deviation must be >= 0"),
    ("drive1:bias=nan", "must be finite"),
    ("drive1:drop@soon", "start must be a time"),
    ("drive1:drop@1s+0s", "duration must be > 0"),
    ("drop", "expected NODE:KIND"),
])
def test_parse_fault_errors_name_the_spec(text, message):
    with pytest.raises(UserError, match=message):
        parse_fault(text)


def test_active_window():
    f = parse_fault("drive1:drop@1s+0.5s")
    assert [f.active(t) for t in (0.99, 1.0, 1.49, 1.5)] == [False, True, True, False]


def test_due_s_is_reached_precomputed():
    # Tick times k * 0.001 against deadlines set at other tick times, as the watchdogs use them.
    for start in (0.0, 0.007, 1.234, 987.654):
        for timeout in (0.004, 0.010, 0.020, 0.250):
            due = due_s(start + timeout)
            for k in range(int(start * 1000) - 2, int((start + timeout) * 1000) + 3):
                assert (k * 0.001 >= due) == reached(k * 0.001, start + timeout)


def test_parse_faults_splits_commas_and_repeats():
    assert [f.node for f in parse_faults(["drive1:drop,wps:gas_fault", "drive2:freeze"])] == [
        "drive1", "wps", "drive2"]


def test_only_and_build_nodes():
    assert parse_only("drive3,wps") == ("drive3", "wps")
    with pytest.raises(UserError, match="unknown node 'drive9'"):
        parse_only("drive9")
    nodes = build_nodes(CODEC, ("drive3", "wps"))
    assert [(n.name, n.node_id) for n in nodes] == [("drive3", 4), ("wps", 8)]
    with pytest.raises(UserError, match="not run"):
        build_nodes(CODEC, ("wps",), parse_faults(["drive1:drop"]))


def test_kernel_filter_lists_are_the_nodes_ids():
    drive = {f["can_id"] for f in receive_filters(dbc_node_name(build_nodes(CODEC, ("drive2",))[0]), CODEC.db)}
    assert {0x000, 0x080, 0x281, 0x701} <= drive and 0x181 not in drive
    wps = {f["can_id"] for f in receive_filters("Wps", CODEC.db)}
    assert {0x000, 0x181, 0x701} <= wps and 0x281 not in wps


def test_threaded_runner_on_separate_bus_objects():
    # One bus object per node on a shared virtual channel, as on socketcan: the nodes boot,
    # start on NMT and answer SYNC from their own threads. No wall-clock timing is asserted.
    channel = "nodes-threaded-test"
    controller = open_bus("virtual", channel)
    stop = threading.Event()
    nodes = build_nodes(CODEC, ("drive1", "wps"))
    result = {}
    thread = threading.Thread(target=lambda: result.update(stats=run_on_buses(
        nodes, lambda node: open_bus("virtual", channel,
                                     can_filters=receive_filters(dbc_node_name(node), CODEC.db)), stop)))
    thread.start()
    try:
        seen = set()
        def wait_for(arb_id, send=None, tries=200):
            for _ in range(tries):
                if send is not None:
                    controller.send(send())
                msg = controller.recv(timeout=0.05)
                while msg is not None:
                    seen.add(msg.arbitration_id)
                    if msg.arbitration_id == arb_id:
                        return msg
                    msg = controller.recv(timeout=0)
            raise AssertionError(f"no frame 0x{arb_id:X}")
        wait_for(ids.heartbeat_id(2))
        controller.send(CODEC.encode("NMT", {"NMT_Command": int(NmtCommand.START), "NMT_NodeId": 0}))
        fb = wait_for(ids.drive_feedback_id(1), send=lambda: CODEC.encode("SYNC", {"SYNC_Counter": 7}))
        assert CODEC.decode_drive_feedback(fb).counter == 7
    finally:
        stop.set()
        thread.join(timeout=5)
        controller.shutdown()
    assert not thread.is_alive()
    assert all(not s.errors for s in result["stats"].values())


def test_cli_bad_inject_is_one_line_exit_2(capsys):
    assert cli_main(["nodes", "--inject", "drive3:explode", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown fault 'explode'" in err[0]


def test_cli_runs_for_a_duration_and_logs(tmp_path, capsys):
    import can
    log = tmp_path / "nodes.log"
    assert cli_main(["nodes", "--interface", "virtual", "--channel", "cli-nodes-test", "--only", "drive1",
                     "--duration", "0.25", "--log", str(log)]) == 0
    frames = list(can.LogReader(str(log)))
    assert frames and frames[0].arbitration_id == ids.heartbeat_id(2) and frames[0].data[0] == 0
