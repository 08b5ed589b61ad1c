"""The typed payload codec (``canbus.packer.PayloadCodec``) gives what cantools gives.

References: cantools' ``Message.decode`` with the receiver's rules read off
the DBC (``reference_decode``: CRC, ranges, value tables) and its strict
``Message.encode`` with the CRC filled in. Frames are random: payloads of every length near the message's,
with and without a valid CRC, raw values across and beyond each signal's
range, and frames that are not the message's data frame; values to pack
are drawn across and beyond each signal's range, off the scale's grid.
"""
from __future__ import annotations

import can
import pytest
from cantools.database import EncodeError
from cantools.database.can import Message, Signal
from cantools.database.conversion import BaseConversion, IdentityConversion
from hypothesis import given, settings
from hypothesis import strategies as st

from canbus.crc import with_payload_crc
from canbus.packer import PayloadCodec, c_fields
from test_can_fastpath import CODEC, reference_decode, with_valid_crc

TICK_MESSAGES = ["SYNC", "JointSetpoints", *(f"DriveFeedback{j}" for j in range(1, 7)), "WpsStatus", "ArcCommand"]


def _signal(name, start, length, signed=False, scale=1, offset=0, low=None, high=None):
    return Signal(name, start, length, is_signed=signed, minimum=low, maximum=high,
                  conversion=BaseConversion.factory(scale=scale, offset=offset, is_float=False))


SYNTHETIC = {
    # signed and unsigned 32-bit fields off byte boundaries, a 1-bit flag, ranges narrower than the fields
    "narrow": Message(0x301, "Narrow", 12, [
        _signal("Flag", 0, 1),
        _signal("Pos", 3, 32, signed=True, scale=1e-6, low=-2.5, high=2.5),
        _signal("Level", 35, 7, low=10, high=100),
        _signal("Trim", 42, 11, signed=True, scale=0.5, offset=-1, low=-300, high=250),
        _signal("Count", 64, 32, low=0, high=4_000_000_000),
    ]),
    # a gap first, an identity field without limits, an offset-only conversion
    "open": Message(0x302, "Open", 6, [
        _signal("Raw", 8, 16, signed=True),
        _signal("Offset", 24, 24, scale=1, offset=0.5, low=0.5, high=1e6),
    ]),
}


def _payloads(message, data):
    """A payload: random bytes of the message's length (CRC fixed or not) or one byte off it, or the
    encoding of values drawn inside every signal's range or value table (valid but for the CRC, which
    is fixed or not), with a bit flipped or not."""
    length = message.length
    kind = data.draw(st.sampled_from(["random", "off by one", "encoded", "encoded, one bit flipped"]))
    if kind == "off by one":
        return data.draw(st.sampled_from([max(length - 1, 0), length + 1]).flatmap(
            lambda size: st.binary(min_size=size, max_size=size)))
    if kind == "random":
        payload = data.draw(st.binary(min_size=length, max_size=length))
    else:
        values = {}
        for signal in message.signals:
            if signal.choices:
                values[signal.name] = data.draw(st.sampled_from(sorted(signal.choices)))
            else:
                values[signal.name] = _physical(signal, data, beyond=False)
        payload = message.encode(values, strict=False)
        if kind.endswith("flipped"):
            bit = data.draw(st.integers(0, 8 * length - 1))
            flipped = bytearray(payload)
            flipped[bit // 8] ^= 1 << (bit % 8)
            payload = bytes(flipped)
    return with_valid_crc(message, payload) if data.draw(st.booleans()) else payload


def _check(message, decoder, signal_names, payload):
    msg = can.Message(arbitration_id=message.frame_id, data=payload, is_extended_id=False, is_fd=True)
    got = decoder.values(msg)
    if len(payload) != message.length:
        assert got is None
        return got
    reason, signals = reference_decode(message, payload)
    expected = None if reason is not None else tuple(signals[n] for n in signal_names)
    assert got == expected
    assert [type(v) for v in got or ()] == [type(v) for v in expected or ()]
    return got


@pytest.mark.parametrize("name", TICK_MESSAGES)
@settings(max_examples=400, deadline=None)
@given(data=st.data())
def test_decoder_equals_cantools_on_the_cells_messages(name, data):
    message = CODEC.message(name)
    names = data.draw(st.permutations([s.name for s in message.signals]))
    names = names[:data.draw(st.integers(1, len(names)))]
    _check(message, PayloadCodec(message, names, CODEC.crc_field(name)), names, _payloads(message, data))


@pytest.mark.parametrize("name", sorted(SYNTHETIC))
@settings(max_examples=600, deadline=None)
@given(data=st.data())
def test_decoder_equals_cantools_on_synthetic_layouts(name, data):
    message = SYNTHETIC[name]
    names = [s.name for s in message.signals]
    _check(message, PayloadCodec(message, names, None), names, _payloads(message, data))


def test_the_checks_both_ways():
    """Each check accepts and refuses at least once over these frames, so none of them is idle."""
    message = CODEC.message("JointSetpoints")
    names = [s.name for s in message.signals]
    decoder = PayloadCodec(message, names, CODEC.crc_field("JointSetpoints"))
    good = bytes(CODEC.encode_joint_setpoints([0.1, -0.2, 0.3, -0.4, 0.5, -0.6], (3,) * 6, 42).data)
    assert _check(message, decoder, names, good)[names.index("SP_Counter")] == 42
    assert _check(message, decoder, names, good[:-1]) is None
    flipped = bytearray(good)
    flipped[5] ^= 0x10
    assert _check(message, decoder, names, bytes(flipped)) is None                      # CRC
    past = bytearray(good)
    past[0:4] = (12_566_371 + 1).to_bytes(4, "little")                                   # SP_J1 past its range
    assert _check(message, decoder, names, with_valid_crc(message, bytes(past))) is None
    narrow = SYNTHETIC["narrow"]
    at_limit = narrow.encode({"Flag": 1, "Pos": 2.5, "Level": 100, "Trim": -300, "Count": 4_000_000_000})
    narrow_names = [s.name for s in narrow.signals]
    narrow_decoder = PayloadCodec(narrow, narrow_names, None)
    assert _check(narrow, narrow_decoder, narrow_names, at_limit) == (1, 2.5, 100, -300.0, 4_000_000_000)
    beyond = bytearray(at_limit)
    beyond[8:12] = (4_000_000_001).to_bytes(4, "little")
    assert _check(narrow, narrow_decoder, narrow_names, bytes(beyond)) is None


@pytest.mark.parametrize("change", [dict(arbitration_id=0x7FF), dict(is_extended_id=True),
                                    dict(is_remote_frame=True), dict(is_error_frame=True)])
def test_only_the_messages_data_frame_is_decoded(change):
    good = CODEC.encode_drive_feedback(2, 0.25, 0x1237, 9, 0.001)
    message = CODEC.message("DriveFeedback2")
    decoder = PayloadCodec(message, [s.name for s in message.signals], None)
    assert decoder.values(good) == (0.25, 0x1237, 9, 0.001)
    other = can.Message(arbitration_id=good.arbitration_id, data=good.data, is_extended_id=False, is_fd=True)
    for attribute, value in change.items():
        setattr(other, attribute, value)
    assert decoder.values(other) is None


def test_c_fields_refuses_what_the_drive_banks_core_cannot_decode():
    wide = Message(0x303, "Wide", 8, [_signal("Wide", 0, 33)])
    big_endian = Message(0x304, "Big", 2, [Signal("B", 7, 16, byte_order="big_endian")])
    floating = Message(0x305, "Float", 4, [Signal("F", 0, 32, conversion=BaseConversion.factory(is_float=True))])
    scaled_table = Message(0x306, "ScaledTable", 1, [Signal("T", 0, 8, conversion=BaseConversion.factory(
        scale=0.5, offset=0, choices={0: "OFF", 2: "ON"}, is_float=False))])
    long_table = Message(0x307, "LongTable", 1, [Signal("T", 0, 8, conversion=BaseConversion.factory(
        scale=1, offset=0, choices={k: f"V{k}" for k in range(33)}, is_float=False))])
    for message in (wide, big_endian, floating, scaled_table, long_table):
        assert c_fields(message) is None
    assert all(c_fields(CODEC.message(name)) is not None for name in TICK_MESSAGES)


def test_the_codec_refuses_an_unknown_signal():
    with pytest.raises(ValueError, match="no signal"):
        PayloadCodec(CODEC.message("SYNC"), ["Nope"], None)


def _physical(signal, data, beyond: bool):
    """A value for ``signal``: in its range, on or off the scale's grid; past it when ``beyond`` (and
    the DBC gives the range: without one, the packers mask what does not fit, cantools raises)."""
    low, high = signal.minimum, signal.maximum
    if low is None or high is None:     # an open range: stay within the field
        raw = (1 << signal.length) - 1
        low, high = (-(raw // 2) - 1, raw // 2) if signal.is_signed else (0, raw)
        low, high = (low * signal.conversion.scale + signal.conversion.offset,
                     high * signal.conversion.scale + signal.conversion.offset)
    elif beyond:
        span = max(high - low, 1)
        return data.draw(st.sampled_from([low - span * 0.01 - 1e-3, high + span * 0.01 + 1e-3, float("nan")]))
    if isinstance(signal.conversion, IdentityConversion):
        return data.draw(st.integers(int(low), int(high)))
    return data.draw(st.floats(low, high, allow_nan=False))


def _check_pack(message, names, crc, data):
    codec = PayloadCodec(message, names, crc)
    beyond = data.draw(st.integers(-1, len(names) - 1))          # one value past its range, or none
    values = tuple(_physical(message.get_signal_by_name(n), data, k == beyond) for k, n in enumerate(names))
    signals = {s.name: 0 for s in message.signals} | dict(zip(names, values))
    try:
        # cantools lets NaN through its range check and fails rounding it (ValueError); the packer refuses it
        expected = None if any(v != v for v in values) else message.encode(signals, strict=True)
    except EncodeError:
        expected = None
    if expected is None:
        with pytest.raises(EncodeError):
            codec.pack(values)
        return
    if crc is not None:
        expected = with_payload_crc(message.frame_id, expected, crc)
    assert codec.pack(values) == expected


@pytest.mark.parametrize("name", TICK_MESSAGES)
@settings(max_examples=400, deadline=None)
@given(data=st.data())
def test_pack_equals_cantools_on_the_cells_messages(name, data):
    message = CODEC.message(name)
    names = [s.name for s in message.signals if not s.name.endswith("_Crc")]
    names = data.draw(st.permutations(names))
    _check_pack(message, names, CODEC.crc_field(name), data)


@pytest.mark.parametrize("name", sorted(SYNTHETIC))
@settings(max_examples=600, deadline=None)
@given(data=st.data())
def test_pack_equals_cantools_on_synthetic_layouts(name, data):
    message = SYNTHETIC[name]
    _check_pack(message, [s.name for s in message.signals], None, data)


def test_a_value_rounding_into_the_value_table_skips_the_range_check_as_in_cantools():
    message = CODEC.message("WpsStatus")
    names = [s.name for s in message.signals if not s.name.endswith("_Crc")]
    codec = PayloadCodec(message, names, CODEC.crc_field("WpsStatus"))
    base = {name: 0 for name in names}
    for state, accepted in ((-0.3, True), (-0.7, False), (7.4, True), (float("inf"), False)):
        values = tuple((base | {"Wps_State": state})[name] for name in names)
        if accepted:        # raw 0 / 7: in the table, so cantools takes it though it is outside [0, 7]
            expected = with_payload_crc(message.frame_id, message.encode(
                dict(zip(names, values)) | {"Wps_Crc": 0}, strict=True), CODEC.crc_field("WpsStatus"))
            assert codec.pack(values) == expected
        else:
            with pytest.raises((EncodeError, OverflowError)):     # cantools fails rounding infinity
                message.encode(dict(zip(names, values)) | {"Wps_Crc": 0}, strict=True)
            with pytest.raises(EncodeError):
                codec.pack(values)
