"""LockstepRunner hands each frame only to the nodes the DBC names as its receivers."""
from __future__ import annotations

import can

from canbus.bus import open_bus
from canbus.codec import CellCodec
from canbus.crc import Reject
from canbus.nodes.runner import LockstepRunner, build_nodes

CODEC = CellCodec()


def run_one(frames, filtered):
    channel = f"routing-{filtered}-{id(frames)}"
    controller, node_bus = open_bus("virtual", channel), open_bus("virtual", channel)
    try:
        nodes = build_nodes(CODEC)
        runner = LockstepRunner(node_bus, nodes, filtered=filtered)
        for msg in frames:
            controller.send(msg)
        runner.step(0.0)
        return {n.name: (n.ignored, sum(n.rejected.values())) for n in nodes}
    finally:
        controller.shutdown()
        node_bus.shutdown()


ARC = CODEC.encode("ArcCommand", {"ArcCmd_Mode": "OFF", "ArcCmd_Alive": 1, "ArcCmd_Current": 0.0,
                                  "ArcCmd_Voltage": 0.0, "ArcCmd_WireFeed": 0.0, "ArcCmd_CraterCurrent": 0.0,
                                  "ArcCmd_CraterVoltage": 0.0, "ArcCmd_CraterWireFeed": 0.0})
FOREIGN = can.Message(arbitration_id=0x6A5, data=b"\x01\x02", is_extended_id=False)
FEEDBACK = CODEC.encode_drive_feedback(2, 0.0, 0, 0, 0.0)      # a drive's frame: the controller's to read


def test_filtered_runner_delivers_by_dbc_receivers():
    # The drives do not receive ArcCommand (DBC receivers: Wps), nobody receives 0x6A5 or DriveFeedback2.
    seen = run_one([ARC, FOREIGN, FEEDBACK], filtered=True)
    assert all(seen[f"drive{j}"] == (0, 0) for j in range(1, 7))
    assert seen["wps"] == (0, 0)      # taken by its handler (not yet operational: dropped there)


def test_unfiltered_runner_delivers_everything():
    seen = run_one([ARC, FOREIGN, FEEDBACK], filtered=False)
    # each drive: ArcCommand and DriveFeedback2 are valid but not theirs (ignored), 0x6A5 unknown (rejected)
    assert all(seen[f"drive{j}"] == (2, 1) for j in range(1, 7))
    assert seen["wps"] == (1, 1)


def _with_crc(name, data):
    """``data`` with the E2E CRC of message ``name`` filled in (the CRC is the last two bytes here)."""
    data = bytearray(data)
    data[-2:] = CODEC.crc_of(name, bytes(data)).to_bytes(2, "little")
    return bytes(data)


def _script():
    """Frames per tick: NMT start, then setpoints + SYNC with bad, stale, out-of-range and foreign frames mixed in."""
    setpoints = CODEC.encode_joint_setpoints([0.0] * 6, [6] * 6, 3)
    too_far = bytearray(setpoints.data)
    too_far[0:4] = (20_000_000).to_bytes(4, "little", signed=True)       # SP_J1 = 20 rad: outside its DBC range
    bad_crc = bytearray(setpoints.data)
    bad_crc[5] ^= 0x01
    frames = {
        1: [CODEC.encode("NMT", {"NMT_Command": 1, "NMT_NodeId": 0})],
        2: [CODEC.encode("Heartbeat_Controller", {"HB_State": 5})],
        3: [setpoints, CODEC.encode("SYNC", {"SYNC_Counter": 3}),
            can.Message(arbitration_id=0x281, data=_with_crc("JointSetpoints", too_far), is_fd=True,
                        is_extended_id=False),
            can.Message(arbitration_id=0x281, data=bytes(bad_crc), is_fd=True, is_extended_id=False),
            CODEC.encode_joint_setpoints([0.0] * 6, [6] * 6, 3),                  # stale counter
            can.Message(arbitration_id=0x080, data=b"", is_extended_id=False),    # SYNC of the wrong length
            can.Message(arbitration_id=0x000, data=b"\x03\x00", is_fd=True, is_extended_id=False),  # unknown NMT command
            ARC, FOREIGN, FEEDBACK],
    }
    return [frames.get(tick, []) for tick in range(5)]


def test_shared_verdicts_count_like_separate_delivery():
    # The runner works the codec's verdicts out once per frame; each node must still count what it meets
    # (decode rejections only where its state lets it decode), exactly as with one on_message per node.
    script = _script()
    channel = "routing-shared"
    controller, node_bus = open_bus("virtual", channel), open_bus("virtual", channel)
    try:
        shared = build_nodes(CODEC)
        runner = LockstepRunner(node_bus, shared, filtered=False)
        shared_out = []
        for tick, frames in enumerate(script):
            for msg in frames:
                controller.send(msg)
            shared_out.append([(m.arbitration_id, bytes(m.data)) for m in runner.step(tick * 0.001)])
    finally:
        controller.shutdown()
        node_bus.shutdown()
    separate = build_nodes(CODEC)
    separate_out = []
    for tick, frames in enumerate(script):
        for msg in frames:
            for node in separate:
                node.on_message(msg, tick * 0.001)
        separate_out.append([(m.arbitration_id, bytes(m.data)) for node in separate for m in node.poll(tick * 0.001)])
    assert shared_out == separate_out
    for a, b in zip(shared, separate):
        assert (a.rejected, a.ignored) == (b.rejected, b.ignored), a.name
    drive = shared[0]
    assert drive.rejected == {Reject.DECODE: 2, Reject.CRC: 1, Reject.COUNTER_STALE: 1, Reject.LENGTH: 1,
                              Reject.UNKNOWN_ID: 1}
    assert shared[-1].rejected[Reject.DECODE] == 1          # the WPS decodes NMT only
