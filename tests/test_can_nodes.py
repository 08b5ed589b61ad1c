"""Fault-spec grammar, node selection, the real-bus node server and the ``weldemu nodes`` command."""
from __future__ import annotations

import logging
import threading

import can
import pytest

from canbus import ids
from canbus.bus import open_bus, receive_filters
from canbus.codec import CellCodec
from canbus.errors import UserError
from canbus.nodes.faults import FaultKind, FaultSpec, parse_fault, parse_faults
from canbus.nodes.nmt import NmtCommand, due_s, reached
from canbus.nodes.runner import build_nodes, dbc_node_name, parse_only, serve_on_bus, union_filters
from weldemu.cli import main as cli_main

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


def test_union_filters_are_every_nodes_ids_once():
    nodes = build_nodes(CODEC, ("drive1", "drive2", "wps"))
    union = union_filters(nodes)
    # The controller's messages (issue 4's table): NMT, SYNC, EMCY_Controller, ArcCommand (to the WPS),
    # JointSetpoints (to the drives), Heartbeat_Controller; each once, as an exact standard id.
    assert [f["can_id"] for f in union] == [0x000, 0x080, 0x081, 0x181, 0x281, 0x701]
    assert all(f["can_mask"] == 0x7FF and not f["extended"] for f in union)
    assert 0x181 not in [f["can_id"] for f in union_filters(nodes[:2])]    # drives only: no ArcCommand


def _serve_in_thread(nodes, bus):
    stop = threading.Event()
    result = {}
    thread = threading.Thread(target=lambda: result.update(served=serve_on_bus(nodes, bus, stop)))
    thread.start()
    return stop, thread, result


def test_node_server_answers_sync_and_counts_per_node():
    # The nodes on one bus object with the union of their filters, as `weldemu nodes` runs them: they
    # boot, start on NMT and answer SYNC. Counts are per node: what its filters admit, what it sent.
    channel = "nodes-served-test"
    controller = open_bus("virtual", channel)
    nodes = build_nodes(CODEC, ("drive1", "wps"))
    stop, thread, result = _serve_in_thread(nodes, open_bus("virtual", channel, can_filters=union_filters(nodes)))
    sent_by_controller = 0
    received = []
    try:
        def wait_for(arb_id, send=None, tries=200):
            nonlocal sent_by_controller
            for _ in range(tries):
                if send is not None:
                    controller.send(send())
                    sent_by_controller += 1
                msg = controller.recv(timeout=0.05)
                while msg is not None:
                    received.append(msg)
                    if msg.arbitration_id == arb_id:
                        return msg
                    msg = controller.recv(timeout=0)
            raise AssertionError(f"no frame 0x{arb_id:X}")
        wait_for(ids.heartbeat_id(2))
        wait_for(ids.heartbeat_id(ids.WPS_NODE_ID))
        controller.send(CODEC.encode("NMT", {"NMT_Command": int(NmtCommand.START), "NMT_NodeId": 0}))
        sent_by_controller += 1
        fb = wait_for(ids.drive_feedback_id(1), send=lambda: CODEC.encode("SYNC", {"SYNC_Counter": 7}))
        assert CODEC.decode_drive_feedback(fb).counter == 7
    finally:
        stop.set()
        thread.join(timeout=5)
    assert not thread.is_alive()
    while (msg := controller.recv(timeout=0)) is not None:     # what was sent before the server stopped
        received.append(msg)
    controller.shutdown()
    assert result["served"].bus_error is None
    stats = result["served"].stats
    drive_ids = {ids.heartbeat_id(2), ids.drive_feedback_id(1), CODEC.frame_id("EMCY_Drive1")}
    wps_ids = {ids.heartbeat_id(ids.WPS_NODE_ID), CODEC.frame_id("WpsStatus"), CODEC.frame_id("EMCY_Wps")}
    assert stats["drive1"].sent == sum(m.arbitration_id in drive_ids for m in received) > 0
    assert stats["wps"].sent == sum(m.arbitration_id in wps_ids for m in received) > 0
    assert stats["drive1"].sent + stats["wps"].sent == len(received)
    # NMT and SYNC are for both nodes
    assert stats["drive1"].received == stats["wps"].received == sent_by_controller
    assert stats["drive1"].send_errors == stats["wps"].send_errors == 0


def test_node_server_counts_a_failed_send_and_goes_on():
    channel = "nodes-send-error-test"
    controller = open_bus("virtual", channel)
    nodes = build_nodes(CODEC, ("drive1",))
    bus = open_bus("virtual", channel, can_filters=union_filters(nodes))
    real_send = bus.send
    failures = []

    def send_failing_first(msg, timeout=None):
        if not failures:
            failures.append(msg)
            raise can.CanOperationError("No buffer space available")
        real_send(msg, timeout)

    bus.send = send_failing_first
    stop, thread, result = _serve_in_thread(nodes, bus)
    try:
        seen = None
        for _ in range(200):
            seen = controller.recv(timeout=0.05)
            if seen is not None:
                break
    finally:
        stop.set()
        thread.join(timeout=5)
        controller.shutdown()
    # the boot-up heartbeat was lost; the next heartbeat (state PRE_OPERATIONAL) got through
    assert failures and failures[0].data[0] == 0
    assert seen is not None and seen.arbitration_id == ids.heartbeat_id(2) and seen.data[0] == 0x7F
    stats = result["served"].stats
    assert stats["drive1"].send_errors == 1 and stats["drive1"].sent >= 1


def test_node_server_ends_on_a_failed_receive_and_returns_the_error():
    # The interface going down (here: the bus closed under the server) ends serving with the error
    # and the counts so far, instead of an exception out of the loop.
    channel = "nodes-recv-error-test"
    controller = open_bus("virtual", channel)
    nodes = build_nodes(CODEC, ("drive1",))
    bus = open_bus("virtual", channel, can_filters=union_filters(nodes))
    stop, thread, result = _serve_in_thread(nodes, bus)
    try:
        assert controller.recv(timeout=5) is not None      # serving: the boot-up heartbeat
        bus.shutdown()
        thread.join(timeout=5)
        assert not thread.is_alive()
    finally:
        stop.set()
        controller.shutdown()
    served = result["served"]
    assert "closed bus" in served.bus_error
    assert served.stats["drive1"].sent >= 1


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


def test_cli_nodes_bus_lost_is_one_line_exit_1(monkeypatch, caplog):
    # `weldemu nodes` whose bus fails under it (interface down) stops with its statistics, one error
    # line and exit status 1, not a traceback.
    import weldemu.commands.nodes as nodes_command

    caplog.set_level(logging.INFO)
    opened = []

    def bus_closed_soon(args, **kwargs):
        bus = open_bus("virtual", "cli-nodes-bus-lost", **kwargs)
        opened.append(threading.Timer(0.3, bus.shutdown))
        opened[-1].start()
        return bus

    monkeypatch.setattr(nodes_command, "bus_from_args", bus_closed_soon)
    assert cli_main(["nodes", "--interface", "virtual", "--channel", "cli-nodes-bus-lost", "--only", "drive1",
                     "--duration", "30"]) == 1
    opened[0].join()
    lines = [record.getMessage() for record in caplog.records]
    assert lines[-1] == "bus error, stopped: Cannot operate on a closed bus"
    assert caplog.records[-1].levelname == "ERROR" and caplog.records[-1].exc_info is None
    assert any(line.startswith("drive1: received") for line in lines)
