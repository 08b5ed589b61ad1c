"""The controller's frame intake: accepted DriveFeedback goes into its inputs, the rest is counted by reason.

Expectations come from cantools decoding the same bytes and from the DBC's
rules (length, range, standard ids), not from the codec under test.
"""
from __future__ import annotations

import itertools

import can
import pytest

from canbus import ids
from canbus.bus import open_bus
from canbus.codec import CellCodec
from firmware_py.clock import LockstepClock
from firmware_py.controller import Controller
from firmware_py.preflight import preflight
from firmware_py.program import load_program
from run_log import write_program

_channels = itertools.count()


@pytest.fixture()
def controller(tmp_path):
    plan = preflight(load_program(write_program(tmp_path)))
    channel = f"intake-test-{next(_channels)}"
    bus, other = open_bus("virtual", channel), open_bus("virtual", channel)
    clock = LockstepClock(plan.program.motion.tick_s)
    ctrl = Controller(plan, bus, clock, feedback_timeout_s=0.001)
    clock.start()
    yield ctrl, other
    bus.shutdown()
    other.shutdown()


def _frame(frame_id: int, data: bytes, extended: bool = False) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=extended, is_fd=True)


def test_feedback_is_taken_and_bad_frames_are_counted_by_reason(controller):
    ctrl, other = controller
    codec = CellCodec()
    good = codec.encode_drive_feedback(3, 0.25, 0x0237, 7, -0.0012)
    expected = codec.message("DriveFeedback3").decode(bytes(good.data), decode_choices=False)
    position = codec.message("DriveFeedback5").get_signal_by_name("DF5_ActualPos")
    beyond_raw = round(position.maximum / position.conversion.scale) + 1000     # raw past the DBC maximum
    beyond = bytearray(codec.encode_drive_feedback(5, 0.0, 0, 7, 0.0).data)
    beyond[0:4] = beyond_raw.to_bytes(4, "little", signed=True)
    for msg in (good,
                _frame(ids.drive_feedback_id(4), bytes(7)),                        # short
                _frame(ids.drive_feedback_id(5), bytes(beyond)),                    # ActualPos out of range
                _frame(ids.drive_feedback_id(2), bytes(good.data), extended=True)):  # not a DBC id
        other.send(msg)
    ctrl.tick()
    assert ctrl.inputs.actual_rad[2] == expected["DF3_ActualPos"]
    assert ctrl.inputs.statuswords[2] == expected["DF3_Statusword"] == 0x0237
    assert ctrl.counters.max_following_error_rad == abs(expected["DF3_FollowingError"])
    assert ctrl.counters.rejected == {"length": 1, "decode": 1, "unknown_id": 1}


def _last_sync_counter(bus: can.BusABC, codec: CellCodec) -> int:
    """The SYNC_Counter of the newest SYNC on ``bus`` (cantools decode)."""
    counters = [codec.db.decode_message(msg.arbitration_id, bytes(msg.data))["SYNC_Counter"]
                for msg in iter(lambda: bus.recv(timeout=0), None) if msg.arbitration_id == ids.SYNC_ID]
    return counters[-1]


def test_feedback_to_an_older_sync_is_rejected_as_stale(controller):
    ctrl, other = controller
    codec = CellCodec()
    for node in [f"Drive{j}" for j in range(1, ids.JOINT_COUNT + 1)] + ["Wps"]:     # every node is up
        other.send(codec.encode(f"Heartbeat_{node}", {"HB_State": 5}))
    ctrl.tick()             # out of IDLE: from this SYNC on the loop waits for the drives' answers
    before = list(ctrl.inputs.actual_rad)
    stale = (_last_sync_counter(other, codec) - 1) % 256
    other.send(codec.encode_drive_feedback(1, 0.5, 0x0237, stale, 0.0))
    ctrl.tick()
    assert ctrl.counters.rejected.get("counter_stale") == 1
    assert ctrl.inputs.actual_rad[0] == before[0]
