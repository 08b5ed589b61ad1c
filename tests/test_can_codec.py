"""cantools round trips, E2E CRC and counters, rejections, fast paths bit-exact with cantools."""
from __future__ import annotations

import can
import pytest
from cantools.database import EncodeError
from hypothesis import given, settings
from hypothesis import strategies as st

from canbus import ids
from canbus.codec import CellCodec, FrameRejected, fd_frame
from canbus.crc import AliveCounter, Reject, crc16_ccitt_false, frame_crc, next_counter

CODEC = CellCodec()
MESSAGES = [m.name for m in CODEC.db.messages]


def reference_crc16_ccitt_false(data: bytes) -> int:
    """Bitwise CRC-16/CCITT-FALSE straight from its definition (poly 0x1021, init 0xFFFF)."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def test_crc_check_value():
    # The catalogued check value of CRC-16/CCITT-FALSE (CRC-16/IBM-3740) over "123456789".
    assert crc16_ccitt_false(b"123456789") == 0x29B1
    assert reference_crc16_ccitt_false(b"123456789") == 0x29B1


@given(st.integers(0, 0x7FF), st.binary(max_size=62))
def test_frame_crc_is_crc_over_data_id_then_payload(data_id, payload):
    assert frame_crc(data_id, payload) == reference_crc16_ccitt_false(
        bytes([data_id & 0xFF, data_id >> 8]) + payload)


def signal_values(message):
    """Hypothesis strategy of a full, in-range signal dict for ``message`` (CRC excluded)."""
    fields = {}
    for s in message.signals:
        if s.name.endswith("_Crc"):
            continue
        if s.choices:
            fields[s.name] = st.sampled_from([str(v) for v in s.choices.values()])
            continue
        scale, offset = s.conversion.scale, s.conversion.offset
        raw_lo = round((s.minimum - offset) / scale)
        raw_hi = round((s.maximum - offset) / scale)
        fields[s.name] = st.integers(raw_lo, raw_hi).map(lambda r, sc=scale, of=offset: r * sc + of)
    return st.fixed_dictionaries(fields)


@pytest.mark.parametrize("name", MESSAGES)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_every_message_round_trips(name, data):
    message = CODEC.message(name)
    values = data.draw(signal_values(message))
    frame = CODEC.encode(name, values, timestamp=1.5)
    assert frame.arbitration_id == message.frame_id and not frame.is_extended_id
    assert frame.is_fd and frame.bitrate_switch and frame.dlc == message.length
    assert frame.timestamp == 1.5
    decoded_name, decoded = CODEC.decode(frame)
    assert decoded_name == name
    crc_names = [s for s in decoded if s.endswith("_Crc")]
    for crc_name in crc_names:
        carried = decoded.pop(crc_name)
        covered = bytes(frame.data[:-2])  # every CRC field of this DBC is the last two bytes
        assert carried == reference_crc16_ccitt_false(
            message.frame_id.to_bytes(2, "little") + covered)
    assert {k: (str(v) if isinstance(values[k], str) else v) for k, v in decoded.items()} == values


def arc_signals(**over):
    base = dict(ArcCmd_Mode="ARC_ON", ArcCmd_Alive=7, ArcCmd_Current=180.0, ArcCmd_Voltage=22.5,
                ArcCmd_WireFeed=8.0, ArcCmd_CraterCurrent=110.0, ArcCmd_CraterVoltage=18.0,
                ArcCmd_CraterWireFeed=4.5)
    return {**base, **over}


def test_encode_refuses_a_caller_crc_and_out_of_range_values():
    with pytest.raises(ValueError, match="computed by the codec"):
        CODEC.encode("ArcCommand", {**arc_signals(), "ArcCmd_Crc": 0})
    with pytest.raises(EncodeError):
        CODEC.encode("ArcCommand", arc_signals(ArcCmd_Current=600.2))
    with pytest.raises(EncodeError):
        CODEC.encode("ArcCommand", arc_signals(ArcCmd_Mode="WELD"))
    with pytest.raises(EncodeError):  # strict: every signal must be given
        CODEC.encode("SYNC", {})


def _fd(frame_id, data, **kw):
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, is_fd=True, **kw)


def _reason(frame):
    with pytest.raises(FrameRejected) as info:
        CODEC.decode(frame)
    return info.value.rejection.reason


@given(st.integers(0, 14 * 8 + 15))
def test_any_single_bit_flip_fails_the_crc(bit):
    good = CODEC.encode("ArcCommand", arc_signals())
    data = bytearray(good.data)
    data[bit // 8] ^= 1 << (bit % 8)
    assert CODEC.check(_fd(0x181, bytes(data))).reason is Reject.CRC


def test_rejections():
    good = CODEC.encode("ArcCommand", arc_signals())
    assert CODEC.check(good) is None
    assert _reason(_fd(0x181, bytes(good.data[:12]))) is Reject.LENGTH
    assert _reason(_fd(0x123, bytes(8))) is Reject.UNKNOWN_ID
    assert _reason(can.Message(arbitration_id=0x181, data=bytes(good.data), is_extended_id=True,
                               is_fd=True)) is Reject.UNKNOWN_ID
    assert _reason(can.Message(arbitration_id=0x701, is_extended_id=False, is_remote_frame=True,
                               dlc=1)) is Reject.DECODE
    assert _reason(can.Message(arbitration_id=0x701, is_extended_id=False, is_error_frame=True)) is Reject.DECODE


def _with_reference_crc(frame_id, payload_without_crc):
    crc = reference_crc16_ccitt_false(frame_id.to_bytes(2, "little") + payload_without_crc)
    return payload_without_crc + crc.to_bytes(2, "little")


def test_garbage_with_a_valid_crc_is_rejected_by_range_and_value_table():
    # ArcCmd_Mode = 9: no such mode.
    payload = bytes([9, 1]) + bytes(12)
    assert _reason(_fd(0x181, _with_reference_crc(0x181, payload))) is Reject.DECODE
    # SP_J1 raw = 0x7FFFFFFF (2147 rad) is outside the DBC range.
    payload = (0x7FFFFFFF).to_bytes(4, "little") + bytes(26)
    assert _reason(_fd(0x281, _with_reference_crc(0x281, payload))) is Reject.DECODE
    # HB_State 3 is not a CANopen NMT state.
    assert _reason(_fd(0x702, b"\x03")) is Reject.DECODE


def test_decoded_values_compare_with_choice_names():
    frame = CODEC.encode("Heartbeat_Drive2", {"HB_State": "OPERATIONAL"})
    assert frame.data == b"\x05"  # CANopen heartbeat: operational = 5
    _, signals = CODEC.decode(frame)
    assert signals["HB_State"] == "OPERATIONAL"
    assert CODEC.decode(frame, decode_choices=False)[1]["HB_State"] == 5


def test_nmt_frame_bytes_are_canopen():
    frame = CODEC.encode("NMT", {"NMT_Command": "START", "NMT_NodeId": 0})
    assert (frame.arbitration_id, bytes(frame.data)) == (0x000, b"\x01\x00")


# -- fast paths --------------------------------------------------------------
POS = st.integers(-12_566_371, 12_566_371).map(lambda r: r * 1e-6)
CTRL = st.integers(0, 31)
COUNTER = st.integers(0, 255)


@settings(max_examples=300, deadline=None)
@given(st.lists(POS, min_size=6, max_size=6), st.lists(CTRL, min_size=6, max_size=6), COUNTER)
def test_joint_setpoints_fast_path_is_bit_exact_with_cantools(pos, ctrl, counter):
    fast = CODEC.encode_joint_setpoints(pos, ctrl, counter)
    signals = {**{f"SP_J{j}": p for j, p in enumerate(pos, 1)},
               **{f"SP_Ctrl{j}": c for j, c in enumerate(ctrl, 1)}, "SP_Counter": counter}
    assert bytes(fast.data) == CODEC.encode_data("JointSetpoints", signals)
    frame = CODEC.decode_joint_setpoints(fast)
    _, slow = CODEC.decode(fast)
    assert frame.positions_rad == tuple(slow[f"SP_J{j}"] for j in range(1, 7))
    assert frame.ctrl == tuple(ctrl) and frame.counter == counter


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 6), POS, st.integers(0, 0xFFFF), COUNTER, st.integers(-128, 127).map(lambda r: r * 1e-4))
def test_drive_feedback_fast_path_is_bit_exact_with_cantools(joint, pos, status, counter, fe):
    fast = CODEC.encode_drive_feedback(joint, pos, status, counter, fe)
    p = f"DF{joint}"
    slow_bytes = CODEC.encode_data(f"DriveFeedback{joint}", {f"{p}_ActualPos": pos, f"{p}_Statusword": status,
                                                            f"{p}_Counter": counter, f"{p}_FollowingError": fe})
    assert bytes(fast.data) == slow_bytes
    assert fast.arbitration_id == ids.drive_feedback_id(joint)
    frame = CODEC.decode_drive_feedback(fast)
    _, slow = CODEC.decode(fast)
    assert frame == (joint, slow[f"{p}_ActualPos"], slow[f"{p}_Statusword"], slow[f"{p}_Counter"],
                     slow[f"{p}_FollowingError"])


def test_fast_paths_refuse_what_cantools_refuses():
    with pytest.raises(EncodeError):
        CODEC.encode_joint_setpoints([13.0, 0, 0, 0, 0, 0], [0] * 6, 0)
    with pytest.raises(EncodeError):
        CODEC.encode_joint_setpoints([0.0] * 6, [32, 0, 0, 0, 0, 0], 0)
    with pytest.raises(EncodeError):
        CODEC.encode_drive_feedback(1, 0.0, 0x1_0000, 0, 0.0)


def test_following_error_is_saturated_to_its_field():
    frame = CODEC.decode_drive_feedback(CODEC.encode_drive_feedback(2, 0.0, 0, 0, 0.5))
    assert frame.following_error_rad == pytest.approx(0.0127)
    frame = CODEC.decode_drive_feedback(CODEC.encode_drive_feedback(2, 0.0, 0, 0, -0.5))
    assert frame.following_error_rad == pytest.approx(-0.0128)


def test_fast_decoders_reject_bad_frames():
    sp = CODEC.encode_joint_setpoints([0.1] * 6, [15] * 6, 3)
    corrupted = bytearray(sp.data)
    corrupted[0] ^= 0x01
    for frame, reason in [(_fd(0x281, bytes(corrupted)), Reject.CRC),
                          (_fd(0x281, bytes(sp.data[:24])), Reject.LENGTH),
                          (_fd(0x182, bytes(8)), Reject.UNKNOWN_ID)]:
        with pytest.raises(FrameRejected) as info:
            CODEC.decode_joint_setpoints(frame)
        assert info.value.rejection.reason is reason
    for frame, reason in [(_fd(0x183, bytes(7)), Reject.LENGTH), (_fd(0x281, bytes(8)), Reject.UNKNOWN_ID),
                          (_fd(0x183, (0x7FFFFFFF).to_bytes(4, "little") + bytes(4)), Reject.DECODE)]:
        with pytest.raises(FrameRejected) as info:
            CODEC.decode_drive_feedback(frame)
        assert info.value.rejection.reason is reason


# -- counters ----------------------------------------------------------------
def test_alive_counter_rules():
    counter = AliveCounter(max_delta=2)
    assert counter.check(254) is None            # first frame accepted
    assert counter.check(255) is None
    assert counter.check(255).reason is Reject.COUNTER_STALE
    assert counter.check(0) is None              # wraps 255 -> 0
    assert counter.check(2) is None and counter.lost == 1   # one frame lost, within the delta
    assert counter.check(6).reason is Reject.COUNTER_JUMP   # advance 4 > 2
    assert counter.check(7) is None              # resynchronised on 6
    counter.reset()
    assert counter.check(100) is None


def test_next_counter_wraps():
    assert [next_counter(c) for c in (0, 254, 255)] == [1, 255, 0]


def test_controlword_subset_maps_cia402_bits():
    # CiA 402: "enable operation" = 0x000F, "shutdown" = 0x0006, fault reset = bit 7.
    assert ids.ctrl_from_controlword(0x000F) == ids.CTRL_ENABLE_OPERATION == 0x0F
    assert ids.ctrl_from_controlword(0x0006) == ids.CTRL_SHUTDOWN
    assert ids.ctrl_from_controlword(0x0080) == ids.Ctrl.FAULT_RESET
    assert ids.controlword_from_ctrl(ids.Ctrl.FAULT_RESET | ids.CTRL_SWITCH_ON) == 0x0087


# -- the codec's frames are plain can.Message -------------------------------------

@pytest.mark.parametrize("data", [b"", bytes(range(12)), bytearray(64), memoryview(bytes(range(8)))])
def test_fd_frame_is_the_can_message_python_can_builds(data):
    built = fd_frame(0x181, data, 1.25)
    assert type(built) is can.Message
    assert built.equals(can.Message(arbitration_id=0x181, data=bytes(data), is_extended_id=False, is_fd=True,
                                    bitrate_switch=True, timestamp=1.25))
    assert (built.is_rx, built.channel, built.is_remote_frame, built.is_error_frame) == (True, None, False, False)


def test_every_encoder_gives_a_plain_can_message():
    frames = [CODEC.encode("NMT", {"NMT_Command": "START", "NMT_NodeId": 0}), CODEC.encode_sync(3),
              CODEC.encode_joint_setpoints([0.0] * 6, [0] * 6, 1), CODEC.encode_drive_feedback(2, 0.1, 0x1237, 4, 0.0),
              CODEC.encode_arc_command(0, 1, 0, 0, 0, 0, 0, 0),
              CODEC.encode_wps_status(0, 1, 0, 0, 0, 0, 0.0, 0.0, 0.0)]
    assert {type(frame) for frame in frames} == {can.Message}
    assert all(frame.is_fd and frame.bitrate_switch and not frame.is_extended_id for frame in frames)


@pytest.mark.parametrize("counter", [0, 1, 127, 255])
def test_encode_sync_is_the_generic_encoding(counter):
    fast = CODEC.encode_sync(counter, 0.5)
    assert bytes(fast.data) == CODEC.encode_data("SYNC", {"SYNC_Counter": counter})
    assert fast.arbitration_id == CODEC.frame_id("SYNC") and fast.timestamp == 0.5
    with pytest.raises(EncodeError):
        CODEC.encode_sync(256)
