"""Fast encoder and decoder generated at load time from a cantools message layout.

cantools spends most of its per-frame time in dict handling, validation and
bitstruct; the frames of this DBC only hold little-endian integer signals
with linear (or identity) scaling, so signal ``s`` is the bit field
``[s.start, s.start + s.length)`` of the payload read as one little-endian
integer. The payload is split into ``struct`` items (``_struct_layout``): a
byte-aligned 8/16/32/64-bit signal is an item of its own (struct does the
sign), the other signals share an unsigned item over the bytes they span
(shift and mask within it), unused bytes are pad bytes. The layout, shifts,
masks and scalings are read from the cantools ``Message`` (nothing is
hand-typed):

* ``LinearPacker`` converts with cantools' own ``numeric_scaled_to_raw`` so
  rounding is identical;
* ``TupleUnpacker`` computes ``raw * scale + offset`` exactly as cantools'
  ``Linear(Integer)Conversion.raw_to_scaled`` does (the raw value for an
  ``IdentityConversion``), i.e. the values ``Message.decode(data,
  decode_choices=False)`` returns, with the receiver's range and
  value-table checks folded in, and returns a tuple.

Tests (``tests/test_can_fastpath.py``) check both bit-exact against cantools
over random values (``hypothesis``).

``PayloadCodec`` is a message's typed receive and send path (the receive
checks, ``TupleUnpacker``, ``LinearPacker``, the CRC;
``tests/test_can_payload_codec.py``). ``c_fields`` gives the layout the drive
bank's C core decodes JointSetpoints with.
"""
from __future__ import annotations

import math
import struct
from collections.abc import Mapping, Sequence
from typing import NamedTuple

from cantools.database import EncodeError
from cantools.database.can import Message
from cantools.database.conversion import BaseConversion, IdentityConversion, LinearConversion, NamedSignalConversion

from canbus.crc import payload_crc, with_payload_crc

# cantools' strict range check allows this many scale steps of slack.
_RANGE_SLACK_STEPS = 1e-6


def accepted_range(signal) -> tuple[float, float]:
    """The values cantools' strict range check accepts for ``signal``: its DBC range widened by
    ``_RANGE_SLACK_STEPS`` of its scale (unbounded where the DBC gives no limit)."""
    slack = abs(signal.conversion.scale) * _RANGE_SLACK_STEPS
    return (-float("inf") if signal.minimum is None else signal.minimum - slack,
            float("inf") if signal.maximum is None else signal.maximum + slack)

_STRUCT_CODES = {1: "B", 2: "H", 4: "I", 8: "Q"}       # unsigned little-endian items by byte size
_SIGNED_CODES = {1: "b", 2: "h", 4: "i", 8: "q"}


class _Item(NamedTuple):
    """One ``struct`` item of a payload: ``size`` bytes at byte ``offset`` holding ``signals``.

    ``whole`` is true for a single byte-aligned signal filling the item (its
    raw value is the item, signed by struct when the signal is); otherwise
    each signal is the bit field ``start - 8 * offset`` of the unsigned item
    (an item of 3, 5, 6 or 7 bytes is read as bytes, then ``int.from_bytes``).
    """

    offset: int
    size: int
    signals: tuple
    whole: bool

    def code(self, signed_whole: bool) -> str:
        if self.whole and signed_whole and self.signals[0].is_signed:
            return _SIGNED_CODES[self.size]
        return _STRUCT_CODES.get(self.size, f"{self.size}s")


def _struct_layout(message: Message) -> list[_Item]:
    """The payload of ``message`` as ``struct`` items in byte order (see the module docstring).

    Signals whose bytes overlap share one item, so every bit is in exactly
    one item; bytes no signal touches are left out (pad bytes).
    """
    for signal in message.signals:
        if signal.byte_order != "little_endian" or signal.is_float:
            raise ValueError(f"{message.name}.{signal.name}: only little-endian integer signals")
    spans = sorted(((s.start // 8, (s.start + s.length - 1) // 8, s) for s in message.signals),
                   key=lambda span: (span[0], span[1]))
    groups: list[list] = []
    for first, last, signal in spans:
        if groups and first <= groups[-1][1]:
            groups[-1][1] = max(groups[-1][1], last)
            groups[-1][2].append(signal)
        else:
            groups.append([first, last, [signal]])
    items = []
    for first, last, signals in groups:
        size = last - first + 1
        whole = len(signals) == 1 and signals[0].start % 8 == 0 and signals[0].length == 8 * size \
            and size in _STRUCT_CODES
        items.append(_Item(first, size, tuple(signals), whole))
    return items


def _struct_format(message: Message, items: Sequence[_Item], signed_whole: bool) -> str:
    """The little-endian ``struct`` format of ``items`` over ``message.length`` bytes, gaps padded."""
    parts = ["<"]
    position = 0
    for item in items:
        if item.offset > position:
            parts.append(f"{item.offset - position}x")
        parts.append(item.code(signed_whole))
        position = item.offset + item.size
    if message.length > position:
        parts.append(f"{message.length - position}x")
    return "".join(parts)


class LinearPacker:
    """Pack chosen signals of ``message`` in the order ``signal_names``.

    Signals of the message not in ``signal_names`` are packed as raw 0 (CRC
    fields, which the caller fills in afterwards). Only little-endian,
    integer-raw, linearly scaled signals are supported; anything else raises
    ``ValueError`` at construction. A signal with a value table takes its
    number (as cantools' strict encode does for a number), not a name.

    ``pack`` is generated source: per signal a range check (skipped, as
    cantools skips it, for a value whose raw value is in the signal's value
    table), the raw value
    (cantools' ``numeric_scaled_to_raw`` written out for ``LinearConversion``,
    ``round((v - offset) / scale)``, and ``IdentityConversion``, ``round(v)``;
    called as is for any other conversion), masked and shifted into place.
    """

    def __init__(self, message: Message, signal_names: Sequence[str]) -> None:
        _supported(message)
        items = _struct_layout(message)
        namespace: dict[str, object] = {"EncodeError": EncodeError, "_out_of_range": self._out_of_range,
                                        "_isfinite": math.isfinite,
                                        "_pack": struct.Struct(_struct_format(message, items, False)).pack}
        lines = []
        raws: dict[str, str] = {}
        ranges = []
        for k, name in enumerate(signal_names):
            signal = message.get_signal_by_name(name)
            conversion = signal.conversion
            namespace[f"lo{k}"], namespace[f"hi{k}"] = accepted_range(signal)
            ranges.append((namespace[f"lo{k}"], namespace[f"hi{k}"]))
            if type(conversion) is LinearConversion:
                namespace[f"s{k}"], namespace[f"o{k}"] = conversion.scale, conversion.offset
                raw = f"round((v{k} - o{k}) / s{k})"
            elif type(conversion) is IdentityConversion:
                raw = f"round(v{k})"
            else:
                namespace[f"raw{k}"] = conversion.numeric_scaled_to_raw
                raw = f"raw{k}(v{k})"
            in_range = f"lo{k} <= v{k} <= hi{k}"
            if signal.choices:   # as cantools: a value whose raw value is in the table skips the range check
                namespace[f"c{k}"] = frozenset(signal.choices)
                in_range += f" or (_isfinite(v{k}) and {raw} in c{k})"
            lines.append(f"    if not ({in_range}): _out_of_range({name!r}, v{k}, lo{k}, hi{k})")
            # Two's complement of signed raws falls out of the mask.
            raws[name] = f"({raw}) & {(1 << signal.length) - 1:#x}"
        fields = []
        for item in items:
            terms = [raws[s.name] if item.whole else _shifted(f"({raws[s.name]})", s.start - 8 * item.offset)
                     for s in item.signals if s.name in raws]
            field = " | ".join(terms) or "0"
            if item.size not in _STRUCT_CODES:
                field = f"({field}).to_bytes({item.size}, 'little')"
            fields.append(field)
        arguments = ", ".join(f"v{k}" for k in range(len(signal_names)))
        if signal_names:
            lines.insert(0, f"    {arguments}{',' if len(signal_names) == 1 else ''} = values")
        source = "\n".join(["def pack(values):", *lines, f"    return _pack({', '.join(fields)})"]) + "\n"
        self.message_name = message.name
        self.length = message.length
        self.signal_names = tuple(signal_names)
        self.ranges: tuple[tuple[float, float], ...] = tuple(ranges)
        """Per signal, the (low, high) physical values ``pack`` accepts (the DBC range with
        cantools' slack)."""
        self.source = source
        self.pack = _compiled("LinearPacker", message, source, namespace, "pack")
        """``pack(values) -> bytes`` for physical ``values`` (order ``signal_names``).

        Raises cantools' ``EncodeError`` for a value outside the DBC range,
        exactly as ``Message.encode(..., strict=True)`` does.
        """

    def _out_of_range(self, name: str, value: float, low: float, high: float) -> None:
        raise EncodeError(f'{self.message_name}: signal "{name}" value {value} outside [{low}, {high}]')


def _compiled(kind: str, message: Message, source: str, namespace: dict[str, object], name: str):
    """The function ``name`` defined by generated ``source`` (run in ``namespace``); its code is
    labelled ``<kind message>`` in tracebacks and profiles."""
    exec(compile(source, f"<{kind} {message.name}>", "exec"), namespace)
    return namespace[name]


def _supported(message: Message) -> None:
    if message.is_multiplexed():
        raise ValueError(f"{message.name}: multiplexed messages are not supported")


def _shifted(source: str, shift: int) -> str:
    return f"{source} << {shift}" if shift else source


def _conversion(signal):
    """The numeric conversion of ``signal``; for one with a value table, the conversion cantools builds
    for its numbers (``NamedSignalConversion`` makes it with ``BaseConversion.factory`` from the same
    scale, offset and raw type, and decodes ``decode_choices=False`` with it)."""
    conversion = signal.conversion
    if isinstance(conversion, NamedSignalConversion):
        conversion = BaseConversion.factory(scale=conversion.scale, offset=conversion.offset, choices=None,
                                            is_float=conversion.is_float)
    return conversion


def _identity(signal) -> bool:
    return isinstance(_conversion(signal), IdentityConversion)


def _scaled_expression(signal, k: int, item: _Item, j: int, constants: dict[str, object]) -> str:
    """Source of signal ``k``'s value, as cantools decodes it, from ``item`` ``j`` of the payload.

    The raw field: the item ``r{j}`` itself for a whole item (struct signs
    it), else the bit field of the unsigned ``w{j}`` (two's complement for
    signed signals); then ``raw * s{k} + o{k}`` with the conversion's own
    scale and offset objects, which are put in ``constants``; identity
    conversions give the raw value.
    """
    conversion = _conversion(signal)
    if item.whole:
        raw = f"r{j}"
    else:
        shift = signal.start - 8 * item.offset
        raw = f"({f'(w{j} >> {shift})' if shift else f'w{j}'} & {(1 << signal.length) - 1:#x})"
        if signal.is_signed:   # two's complement: subtract 2**length when the sign bit is set
            sign = 1 << (signal.length - 1)
            raw = f"({raw} ^ {sign:#x}) - {sign:#x}"
    if not isinstance(conversion, IdentityConversion):
        constants[f"s{k}"], constants[f"o{k}"] = conversion.scale, conversion.offset
        raw = f"({raw}) * s{k} + o{k}"
    return raw


class TupleUnpacker:
    """Decode and range-check ``message`` in one generated function, for the typed tick paths.

    ``unpack(data)`` returns the values of ``signal_names`` as a tuple, each
    computed exactly as cantools decodes it (``_scaled_expression``), or ``None`` when any
    signal of the message (named or not) is outside its DBC range (with
    cantools' slack) or its value table: the caller then takes the general
    path, which names the offending signal. No dict, no per-frame objects
    beyond the tuple. ``unpack`` does not check a CRC; ``data`` must have
    the message's length (``struct.error`` otherwise: callers check it first).
    """

    def __init__(self, message: Message, signal_names: Sequence[str]) -> None:
        _supported(message)
        items = _struct_layout(message)
        namespace: dict[str, object] = {"_unpack": struct.Struct(_struct_format(message, items, True)).unpack}
        # A whole item with an identity conversion is the signal's value itself.
        index = {signal.name: k for k, signal in enumerate(message.signals)}
        names = [(f"v{index[item.signals[0].name]}" if _identity(item.signals[0]) else f"r{j}") if item.whole
                 else f"w{j}" for j, item in enumerate(items)]
        unpacked = f"{', '.join(names)}{',' if len(names) == 1 else ''} = " if names else ""
        lines = ["def unpack(data):", f"    {unpacked}_unpack(data)"]
        lines += [f"    w{j} = int.from_bytes(w{j}, 'little')" for j, item in enumerate(items)
                  if item.size not in _STRUCT_CODES]
        where = {signal.name: (item, j) for j, item in enumerate(items) for signal in item.signals}
        local = {}
        for k, signal in enumerate(message.signals):
            item, j = where[signal.name]
            if not (item.whole and _identity(signal)):
                lines.append(f"    v{k} = {_scaled_expression(signal, k, item, j, namespace)}")
            if signal.choices:
                namespace[f"c{k}"] = frozenset(signal.choices)
                lines.append(f"    if v{k} not in c{k}: return None")
            else:
                namespace[f"lo{k}"], namespace[f"hi{k}"] = accepted_range(signal)
                lines.append(f"    if not lo{k} <= v{k} <= hi{k}: return None")
            local[signal.name] = f"v{k}"
        try:
            returned = [local[name] for name in signal_names]
        except KeyError as exc:
            raise ValueError(f"{message.name}: no signal {exc.args[0]}") from None
        lines.append(f"    return ({', '.join(returned)}{',' if len(returned) == 1 else ''})")
        source = "\n".join(lines) + "\n"
        self.message_name = message.name
        self.length = message.length
        self.signal_names = tuple(signal_names)
        self.source = source
        self.unpack = _compiled("TupleUnpacker", message, source, namespace, "unpack")
        """``unpack(data) -> tuple | None`` (see the class docstring)."""


class SignalPacker:
    """Strict encode of a whole message for the plain case, ``None`` for anything else.

    ``try_pack(signals)`` returns the payload ``Message.encode(signals,
    strict=True)`` would, when ``signals`` names exactly the message's
    signals, every value is an ``int``/``float`` inside its DBC range (with
    cantools' slack) or a value-table name, and every raw value fits its
    field. Otherwise it returns ``None`` and the caller runs cantools, which
    gives the same bytes or raises its own error: this path never decides
    that an input is wrong. Raw values come from cantools'
    ``numeric_scaled_to_raw`` / ``choice_to_number``.
    """

    def __init__(self, message: Message) -> None:
        _supported(message)
        fields = []
        for signal in message.signals:
            if signal.byte_order != "little_endian" or signal.is_float:
                raise ValueError(f"{message.name}.{signal.name}: only little-endian integer signals")
            low, high = accepted_range(signal)
            names = {str(v): k for k, v in signal.choices.items()} if signal.choices else {}
            raw_low, raw_high = ((-(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1) if signal.is_signed
                                 else (0, (1 << signal.length) - 1))
            fields.append((signal.name, signal.start, (1 << signal.length) - 1, raw_low, raw_high,
                           signal.conversion.numeric_scaled_to_raw, low, high, names))
        self.message_name = message.name
        self.length = message.length
        self._fields = tuple(fields)

    def try_pack(self, signals: Mapping[str, object]) -> bytes | None:
        """Payload bytes, or ``None`` when cantools must handle ``signals`` (see the class docstring)."""
        if len(signals) != len(self._fields):
            return None
        word = 0
        for name, start, mask, raw_low, raw_high, to_raw, low, high, choice_names in self._fields:
            value = signals.get(name)
            kind = type(value)
            if kind is str:
                raw = choice_names.get(value)
                if raw is None:
                    return None
            elif (kind is int or kind is float) and low <= value <= high:
                raw = to_raw(value)
            else:
                return None
            if not raw_low <= raw <= raw_high:
                return None
            word |= (raw & mask) << start
        return word.to_bytes(self.length, "little")


def c_fields(message: Message) -> tuple | None:
    """Every signal of ``message`` as a field of the drive bank's C decoder (``canbus/nodes/_payload.h``): ``(start,
    length, signed, scaled, scale, offset, lo, hi, choices)`` with ``lo..hi`` from
    :func:`accepted_range` and ``choices`` the raw values of its value table (``()``: none); ``None``
    when one is beyond them (not a little-endian integer of at most 32 bits, a conversion other than
    linear or identity, a value table on a scaled signal or of more than 32 entries) or the message is
    multiplexed."""
    if message.is_multiplexed():
        return None
    fields = []
    for signal in message.signals:
        conversion = _conversion(signal)
        choices = tuple(sorted(signal.choices)) if signal.choices else ()
        if (signal.byte_order != "little_endian" or signal.is_float or signal.length > 32
                or type(conversion) not in (LinearConversion, IdentityConversion)
                or (choices and (type(conversion) is not IdentityConversion or len(choices) > 32))):
            return None
        fields.append((signal.start, signal.length, signal.is_signed, type(conversion) is LinearConversion,
                       conversion.scale, conversion.offset, *accepted_range(signal), choices))
    return tuple(fields)


class PayloadCodec:
    """One message's typed receive and send path.

    ``values(msg)``: the values of ``signal_names`` in a received frame, or
    ``None``: the receive checks of the codec's typed paths (a data frame with
    the message's standard id and length, the E2E CRC when ``crc``, the CRC
    field's bytes, is given), then :class:`TupleUnpacker` (ranges, value
    tables). ``None`` means the general path must decide and name the reason.

    ``pack(values)``: the payload of ``values`` (order ``signal_names``) as
    :class:`LinearPacker` packs it, the CRC field filled in; raises cantools'
    ``EncodeError`` for a value outside its range.
    """

    def __init__(self, message: Message, signal_names: Sequence[str], crc: slice | None) -> None:
        self.frame_id, self.length, self.crc = message.frame_id, message.length, crc
        self.unpack = TupleUnpacker(message, signal_names).unpack
        self.packer = LinearPacker(message, signal_names)

    def values(self, msg) -> tuple | None:
        if (msg.arbitration_id != self.frame_id or msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame
                or len(msg.data) != self.length):
            return None
        data = bytes(msg.data)
        crc = self.crc
        if crc is not None and int.from_bytes(data[crc], "little") != payload_crc(self.frame_id, data, crc):
            return None
        return self.unpack(data)

    def pack(self, values: Sequence[float]) -> bytes:
        data = self.packer.pack(values)
        return data if self.crc is None else with_payload_crc(self.frame_id, data, self.crc)
