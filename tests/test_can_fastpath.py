"""The generated receive path is bit-exact with cantools, and memoisation never changes an answer.

References are cantools itself (``Message.decode``) plus the DBC's ranges
and value tables read straight from cantools' ``Signal`` objects; payloads
are random bytes (hypothesis), so both accepted and rejected frames occur.
"""
from __future__ import annotations

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from canbus import ids
from canbus.codec import ARC_COMMAND_SIGNALS, WPS_STATUS_SIGNALS, CellCodec, FrameRejected
from canbus.crc import Reject, frame_crc
from canbus.packer import TupleUnpacker

CODEC = CellCodec()
MESSAGES = [m.name for m in CODEC.db.messages]


def reference_decode(message, data: bytes):
    """cantools decode, then the receiver's rules from the DBC: CRC, ranges, value tables."""
    crc = [s for s in message.signals if s.name.endswith("_Crc")]
    signals = message.decode(data, decode_choices=False)
    if crc:
        start = crc[0].start // 8
        covered = data[:start] + data[start + 2:]
        if signals[crc[0].name] != frame_crc(message.frame_id, covered):
            return Reject.CRC, None
    for s in message.signals:
        value = signals[s.name]
        if s.choices:
            if value not in s.choices:
                return Reject.DECODE, None
        elif (s.minimum is not None and value < s.minimum - abs(s.conversion.scale) * 1e-6) or (
                s.maximum is not None and value > s.maximum + abs(s.conversion.scale) * 1e-6):
            return Reject.DECODE, None
    return None, signals


def with_valid_crc(message, data: bytes) -> bytes:
    """``data`` with its CRC field (if any) made correct, so range checks get exercised."""
    crc = [s for s in message.signals if s.name.endswith("_Crc")]
    if not crc:
        return data
    start = crc[0].start // 8
    value = frame_crc(message.frame_id, data[:start] + data[start + 2:])
    return data[:start] + value.to_bytes(2, "little") + data[start + 2:]


def frame(message, data: bytes) -> can.Message:
    return can.Message(arbitration_id=message.frame_id, data=data, is_extended_id=False, is_fd=True)


@pytest.mark.parametrize("name", MESSAGES)
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_tuple_unpacker_equals_reference_decode_and_ranges(name, data):
    message = CODEC.message(name)
    payload = with_valid_crc(message, data.draw(st.binary(min_size=message.length, max_size=message.length)))
    chosen = data.draw(st.permutations([s.name for s in message.signals]))
    chosen = chosen[:data.draw(st.integers(1, len(chosen)))]
    reason, expected = reference_decode(message, payload)
    got = TupleUnpacker(message, chosen).unpack(payload)
    if reason is None:
        assert got == tuple(expected[n] for n in chosen)
        assert [type(v) for v in got] == [type(expected[n]) for n in chosen]
    else:
        assert got is None


def test_tuple_unpacker_refuses_an_unknown_signal():
    with pytest.raises(ValueError, match="no signal"):
        TupleUnpacker(CODEC.message("SYNC"), ["SP_J1"])


@pytest.mark.parametrize("name", MESSAGES)
@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_decode_without_choices_matches_reference(name, data):
    message = CODEC.message(name)
    payload = data.draw(st.binary(min_size=message.length, max_size=message.length))
    if data.draw(st.booleans()):
        payload = with_valid_crc(message, payload)
    reason, expected = reference_decode(message, payload)
    codec = CellCodec()
    for _ in range(2):    # the second call is answered from the memo
        if reason is None:
            got_name, got = codec.decode(frame(message, payload), decode_choices=False)
            assert got_name == name and got == expected
            assert [type(v) for v in got.values()] == [type(v) for v in expected.values()]
        else:
            with pytest.raises(FrameRejected) as info:
                codec.decode(frame(message, payload), decode_choices=False)
            assert info.value.rejection.reason is reason
        # check sees id, length and CRC only; ranges are decode's.
        checked = codec.check(frame(message, payload))
        assert (None if checked is None else checked.reason) is (Reject.CRC if reason is Reject.CRC else None)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.integers(-12_566_371, 12_566_371), min_size=6, max_size=6),
       st.lists(st.integers(0, 31), min_size=6, max_size=6), st.integers(0, 255))
def test_decode_joint_setpoints_equals_cantools(raw_positions, ctrl, counter):
    positions = [r * 1e-6 for r in raw_positions]
    msg = CODEC.encode_joint_setpoints(positions, ctrl, counter)
    expected = CODEC.message("JointSetpoints").decode(bytes(msg.data), decode_choices=False)
    for _ in range(2):
        got = CODEC.decode_joint_setpoints(msg)
        assert got.positions_rad == tuple(expected[f"SP_J{j}"] for j in range(1, 7))
        assert got.ctrl == tuple(expected[f"SP_Ctrl{j}"] for j in range(1, 7))
        assert got.counter == expected["SP_Counter"] == counter


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 6), st.integers(-12_566_371, 12_566_371), st.integers(0, 0xFFFF), st.integers(0, 255),
       st.integers(-128, 127))
def test_decode_drive_feedback_equals_cantools(joint, raw_pos, word, counter, raw_fe):
    msg = CODEC.encode_drive_feedback(joint, raw_pos * 1e-6, word, counter, raw_fe * 1e-4)
    expected = CODEC.message(f"DriveFeedback{joint}").decode(bytes(msg.data), decode_choices=False)
    got = CODEC.decode_drive_feedback(msg)
    p = f"DF{joint}"
    assert got == (joint, expected[f"{p}_ActualPos"], expected[f"{p}_Statusword"], expected[f"{p}_Counter"],
                   expected[f"{p}_FollowingError"])


TYPED_DECODERS = {"WpsStatus": ("decode_wps_status", WPS_STATUS_SIGNALS),
                  "ArcCommand": ("decode_arc_command", ARC_COMMAND_SIGNALS)}


@pytest.mark.parametrize("name", sorted(TYPED_DECODERS))
@settings(max_examples=500, deadline=None)
@given(data=st.data(), fix_crc=st.booleans())
def test_typed_decode_equals_reference(name, data, fix_crc):
    """Random payloads (CRC made valid or not): the typed decode accepts exactly what the reference
    accepts, with cantools' values, and otherwise raises the reference's reason."""
    message = CODEC.message(name)
    method, signal_names = TYPED_DECODERS[name]
    payload = data.draw(st.binary(min_size=message.length, max_size=message.length))
    if fix_crc:
        payload = with_valid_crc(message, payload)
    reason, expected = reference_decode(message, payload)
    decode = getattr(CellCodec(), method)       # a new codec: no memo of an earlier example's frame
    if reason is None:
        got = decode(frame(message, payload))
        assert got == tuple(expected[n] for n in signal_names)
        assert [type(v) for v in got] == [type(expected[n]) for n in signal_names]
    else:
        with pytest.raises(FrameRejected) as info:
            decode(frame(message, payload))
        assert info.value.rejection.reason is reason


GOOD_SIGNALS = {
    "WpsStatus": {"Wps_State": 3, "Wps_Counter": 1, "Wps_ArcEstablished": 1, "Wps_WireStick": 0, "Wps_GasValve": 1,
                  "Wps_Fault": 0, "Wps_Current": 180.0, "Wps_Voltage": 22.0, "Wps_WireFeed": 6.5},
    "ArcCommand": {"ArcCmd_Mode": 2, "ArcCmd_Alive": 9, "ArcCmd_Current": 180.0, "ArcCmd_Voltage": 22.0,
                   "ArcCmd_WireFeed": 6.5, "ArcCmd_CraterCurrent": 120.0, "ArcCmd_CraterVoltage": 19.5,
                   "ArcCmd_CraterWireFeed": 4.0},
}


@pytest.mark.parametrize("name", sorted(TYPED_DECODERS))
def test_typed_decode_rejects_other_frames_with_the_general_reasons(name):
    method, signal_names = TYPED_DECODERS[name]
    decode = getattr(CODEC, method)
    good = CODEC.encode(name, GOOD_SIGNALS[name])
    assert decode(good) == tuple(GOOD_SIGNALS[name][n] for n in signal_names)
    short = can.Message(arbitration_id=good.arbitration_id, data=good.data[:8], is_extended_id=False, is_fd=True)
    extended = can.Message(arbitration_id=good.arbitration_id, data=good.data, is_extended_id=True, is_fd=True)
    other = CODEC.encode("SYNC", {"SYNC_Counter": 1})
    for msg, reason in ((short, Reject.LENGTH), (extended, Reject.UNKNOWN_ID), (other, Reject.UNKNOWN_ID)):
        with pytest.raises(FrameRejected) as info:
            decode(msg)
        assert info.value.rejection.reason is reason


def test_decode_sync_equals_cantools_and_rejects_with_the_general_reasons():
    message = CODEC.message("SYNC")
    for counter in range(256):
        msg = CODEC.encode("SYNC", {"SYNC_Counter": counter})
        assert CODEC.decode_sync(msg) == message.decode(bytes(msg.data))["SYNC_Counter"] == counter
    good = CODEC.encode_sync(7)
    long = can.Message(arbitration_id=good.arbitration_id, data=bytes(good.data) + b"\0", is_extended_id=False,
                       is_fd=True)
    extended = can.Message(arbitration_id=good.arbitration_id, data=good.data, is_extended_id=True, is_fd=True)
    remote = can.Message(arbitration_id=good.arbitration_id, is_remote_frame=True, dlc=1, is_extended_id=False)
    other = CODEC.encode_drive_feedback(1, 0.0, 0, 7, 0.0)
    for msg, reason in ((long, Reject.LENGTH), (extended, Reject.UNKNOWN_ID), (other, Reject.UNKNOWN_ID),
                        (remote, CODEC.check(remote).reason)):
        with pytest.raises(FrameRejected) as info:
            CODEC.decode_sync(msg)
        assert info.value.rejection.reason is reason


@settings(max_examples=500, deadline=None)
@given(st.integers(0, 5), st.integers(0, 255), st.integers(0, 6000), st.integers(0, 6000), st.integers(0, 3000),
       st.integers(0, 6000), st.integers(0, 6000), st.integers(0, 3000))
def test_encode_arc_command_equals_cantools(mode, alive, current, voltage, wire, c_current, c_voltage, c_wire):
    """The fast ArcCommand encoder gives the generic (cantools strict) encoder's bytes, CRC included."""
    values = (mode, alive, current / 10, voltage / 100, wire / 100, c_current / 10, c_voltage / 100, c_wire / 100)
    names = ("ArcCmd_Mode", "ArcCmd_Alive", "ArcCmd_Current", "ArcCmd_Voltage", "ArcCmd_WireFeed",
             "ArcCmd_CraterCurrent", "ArcCmd_CraterVoltage", "ArcCmd_CraterWireFeed")
    message = CODEC.message("ArcCommand")
    expected = with_valid_crc(message, message.encode({**dict(zip(names, values)), "ArcCmd_Crc": 0}, strict=True))
    assert bytes(CODEC.encode_arc_command(*values).data) == expected


@settings(max_examples=500, deadline=None)
@given(st.integers(0, 7), st.integers(0, 255), st.integers(0, 1), st.integers(0, 1), st.integers(0, 1),
       st.integers(0, 255), st.integers(0, 10000), st.integers(0, 10000), st.integers(-3000, 3000),
       st.floats(-0.49, 0.49))
def test_encode_wps_status_equals_cantools(state, counter, arc, stick, gas, fault, current, voltage, wire, jitter):
    """The fast WpsStatus encoder gives cantools' strict encode's bytes, CRC included; the physical
    values are off the grid by up to half a step (the power source sends measured values)."""
    values = (state, counter, arc, stick, gas, fault, min(max((current + jitter) / 10, 0.0), 1000.0),
              min(max((voltage + jitter) / 100, 0.0), 100.0), min(max((wire + jitter) / 100, -30.0), 30.0))
    message = CODEC.message("WpsStatus")
    fields = dict(zip(("Wps_State", "Wps_Counter", "Wps_ArcEstablished", "Wps_WireStick", "Wps_GasValve",
                       "Wps_Fault", "Wps_Current", "Wps_Voltage", "Wps_WireFeed"), values))
    expected = with_valid_crc(message, message.encode({**fields, "Wps_Crc": 0}, strict=True))
    assert bytes(CODEC.encode_wps_status(*values).data) == expected


def test_encode_arc_command_raises_cantools_error_out_of_range():
    from cantools.database import EncodeError
    with pytest.raises(EncodeError):
        CODEC.encode_arc_command(2, 0, 601.0, 22.0, 6.5, 120.0, 18.0, 4.0)


def test_memo_follows_the_payload_and_the_frame_kind():
    codec = CellCodec()
    a = codec.encode("SYNC", {"SYNC_Counter": 3})
    b = codec.encode("SYNC", {"SYNC_Counter": 4})
    assert codec.decode(a, decode_choices=False)[1] == {"SYNC_Counter": 3}
    assert codec.decode(b, decode_choices=False)[1] == {"SYNC_Counter": 4}
    assert codec.decode(a, decode_choices=False)[1] == {"SYNC_Counter": 3}
    # Same id and bytes, but a remote / error frame: rejected although the data frame was accepted.
    remote = can.Message(arbitration_id=a.arbitration_id, data=a.data, is_extended_id=False,
                         is_remote_frame=True, dlc=1)
    assert codec.check(remote).reason is Reject.DECODE
    extended = can.Message(arbitration_id=a.arbitration_id, data=a.data, is_extended_id=True)
    assert codec.check(extended).reason is Reject.UNKNOWN_ID
    assert codec.check(a) is None


def test_returned_signals_are_independent_copies():
    codec = CellCodec()
    msg = codec.encode("SYNC", {"SYNC_Counter": 9})
    first = codec.decode(msg, decode_choices=False)[1]
    first["SYNC_Counter"] = 0
    assert codec.decode(msg, decode_choices=False)[1] == {"SYNC_Counter": 9}


def test_corrupted_setpoints_are_rejected_after_a_good_one():
    codec = CellCodec()
    good = codec.encode_joint_setpoints([0.1] * 6, [15] * 6, 7)
    codec.decode_joint_setpoints(good)
    bad = bytearray(good.data)
    bad[0] ^= 0x01
    with pytest.raises(FrameRejected) as info:
        codec.decode_joint_setpoints(can.Message(arbitration_id=ids.JOINT_SETPOINTS_ID, data=bad,
                                                 is_extended_id=False, is_fd=True))
    assert info.value.rejection.reason is Reject.CRC


def any_signal_values(message):
    """Valid and invalid inputs alike: in-range, out-of-range, choice names, wrong names and types."""
    fields = {}
    for s in message.signals:
        scale, offset = s.conversion.scale, s.conversion.offset
        raw_lo = round((s.minimum - offset) / scale)
        raw_hi = round((s.maximum - offset) / scale)
        options = [st.integers(raw_lo, raw_hi).map(lambda r, sc=scale, of=offset: r * sc + of),
                   st.floats(allow_nan=True, allow_infinity=True, width=64),
                   st.integers(raw_lo - 3, raw_hi + 3), st.just("NOT_A_CHOICE"), st.booleans()]
        if s.choices:
            options.append(st.sampled_from([str(v) for v in s.choices.values()]))
        fields[s.name] = st.one_of(*options)
    return st.fixed_dictionaries(fields)


@pytest.mark.parametrize("name", MESSAGES)
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_signal_packer_equals_cantools_strict_encode_or_defers(name, data):
    from canbus.packer import SignalPacker
    message = CODEC.message(name)
    values = data.draw(any_signal_values(message))
    if data.draw(st.booleans()) and values:
        values.pop(next(iter(values)))           # a missing signal
    fast = SignalPacker(message).try_pack(values)
    try:
        expected = message.encode(values, strict=True)
    except Exception:   # cantools refuses this input (EncodeError, bitstruct errors...): the fast path must defer
        assert fast is None
        return
    if fast is not None:
        assert fast == expected


@pytest.mark.parametrize("name", MESSAGES)
@settings(max_examples=100, deadline=None)
@given(data=st.data())
def test_signal_packer_takes_every_valid_input(name, data):
    from canbus.packer import SignalPacker
    message = CODEC.message(name)
    values = {}
    for s in message.signals:
        if s.choices and data.draw(st.booleans()):
            values[s.name] = data.draw(st.sampled_from([str(v) for v in s.choices.values()]))
        else:
            scale, offset = s.conversion.scale, s.conversion.offset
            raw = data.draw(st.integers(round((s.minimum - offset) / scale), round((s.maximum - offset) / scale)))
            values[s.name] = raw * scale + offset
    assert SignalPacker(message).try_pack(values) == message.encode(values, strict=True)
