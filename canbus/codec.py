"""Encode and decode the cell's frames through cantools, with E2E checks.

``CellCodec`` wraps the cantools database of ``dbc/weld_cell.dbc``:

* ``encode(name, signals) -> can.Message``: strict cantools encode (every
  signal given, DBC ranges and choices checked); the ``<prefix>_Crc`` signal
  of an E2E-protected message is computed here and must not be passed.
  Frames are CAN FD with bit-rate switch, as the DBC says.
* ``check(msg) -> Rejection | None`` and ``decode(msg) -> (name, signals)``:
  receivers' view. A frame is rejected for an unknown id, a non-data frame,
  the wrong length, a bad CRC, or a value outside its DBC range or value
  table (garbage). Counters are the receiver's state: see
  ``canbus.crc.AliveCounter``.
* Typed helpers for the frames of every tick: ``encode_joint_setpoints`` and
  ``encode_drive_feedback`` use an encoder generated from the same layout
  (``canbus.packer``, bit-exact with cantools);
  ``decode_joint_setpoints``/``decode_drive_feedback`` return plain numbers
  in named tuples. ``frame_decoder(frame_id)`` is the same typed path over
  every signal of any DBC message, for a log reader's per-frame loop.

Speed (the decisions are in docs/run_speed.md): ``encode`` first tries a
packer generated from the DBC layout (``canbus.packer.SignalPacker``) that
handles the plain, valid case bit-exact with cantools and hands anything
else to cantools (which then encodes or raises). Decoding with
``decode_choices=False`` (the receivers' path) uses a decoder generated from
the DBC layout (``canbus.packer.TupleUnpacker``, bit-exact with cantools'
``Message.decode``, range checks included; ``decode_choices=True`` stays on
cantools); the typed helpers of the tick's frames use the same generated
code (``canbus.packer.PayloadCodec``). ``check`` and
the decoders are pure functions of the frame's id, flags and payload, and the
same frame reaches several receivers (six drives decode every SYNC and
JointSetpoints), so the outcome for the latest frame of each DBC id is kept
and reused while the next frame with that id carries the same bytes.
Returned signal dicts are fresh copies; the typed results are immutable.

Positions are radians, currents amperes, voltages volts, wire feed m/min.
"""
from __future__ import annotations

import functools
import operator
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

import can
import cantools
from cantools.database import EncodeError
from cantools.database.can import Database, Message
from cantools.database.namedsignalvalue import NamedSignalValue

from canbus import ids
from canbus.crc import Reject, Rejection, payload_crc, with_payload_crc
from canbus.errors import UserError
from canbus.packer import LinearPacker, PayloadCodec, SignalPacker, TupleUnpacker, accepted_range

# Installed from a wheel or the sdist, the DBC is inside the package (setup.py copies it there);
# in the checkout (an editable install) it is dbc/weld_cell.dbc.
_PACKAGED_DBC_PATH = Path(__file__).resolve().parent / "weld_cell.dbc"
DEFAULT_DBC_PATH = (_PACKAGED_DBC_PATH if _PACKAGED_DBC_PATH.exists()
                    else Path(__file__).resolve().parent.parent / "dbc" / "weld_cell.dbc")
CRC_SUFFIX = "_Crc"
CRC_BYTES = 2
#: A typed path's bound (values, pack), kept as attributes: one lookup fewer per frame on the tick.
_typed_paths = operator.attrgetter("values", "pack")


class FrameRejected(Exception):
    """Raised by the decoders for a frame a receiver must drop."""

    def __init__(self, rejection: Rejection) -> None:
        super().__init__(rejection.detail)
        self.rejection = rejection


def fd_frame(frame_id: int, data: bytes, timestamp: float = 0.0) -> can.Message:
    """The cell's frame: a CAN FD data frame with bit-rate switch and standard id ``frame_id`` carrying ``data``."""
    return can.Message(timestamp=timestamp, arbitration_id=frame_id, is_extended_id=False, data=data, is_fd=True,
                       bitrate_switch=True)


class JointSetpointsFrame(NamedTuple):
    """Decoded JointSetpoints: targets (rad), SP_Ctrl bits, SP_Counter."""

    positions_rad: tuple[float, ...]
    ctrl: tuple[int, ...]
    counter: int


class DriveFeedbackFrame(NamedTuple):
    """Decoded DriveFeedback<joint>."""

    joint: int
    actual_pos_rad: float
    statusword: int
    counter: int
    following_error_rad: float


class WpsStatusFrame(NamedTuple):
    """Decoded WpsStatus: value-table signals as raw numbers, physical values in A, V, m/min."""

    state: int
    counter: int
    arc_established: int
    wire_stick: int
    gas_valve: int
    fault: int
    current_a: float
    voltage_v: float
    wire_feed_m_min: float


class ArcCommandFrame(NamedTuple):
    """Decoded ArcCommand: the mode as its raw number, setpoints in A, V, m/min."""

    mode: int
    alive: int
    current_a: float
    voltage_v: float
    wire_feed_m_min: float
    crater_current_a: float
    crater_voltage_v: float
    crater_wire_feed_m_min: float


WPS_STATUS_SIGNALS = ("Wps_State", "Wps_Counter", "Wps_ArcEstablished", "Wps_WireStick", "Wps_GasValve",
                      "Wps_Fault", "Wps_Current", "Wps_Voltage", "Wps_WireFeed")
ARC_COMMAND_SIGNALS = ("ArcCmd_Mode", "ArcCmd_Alive", "ArcCmd_Current", "ArcCmd_Voltage", "ArcCmd_WireFeed",
                       "ArcCmd_CraterCurrent", "ArcCmd_CraterVoltage", "ArcCmd_CraterWireFeed")


@functools.lru_cache(maxsize=8)
def _load_cached(path: Path) -> Database:
    return cantools.database.load_file(str(path), strict=True)


def load_database(path: str | Path | None = None) -> Database:
    """The cantools database of ``path`` (default ``dbc/weld_cell.dbc``), cached.

    Raises ``UserError`` naming the file if it is missing or not a valid DBC.
    """
    resolved = Path(path).resolve() if path is not None else DEFAULT_DBC_PATH
    try:
        db = _load_cached(resolved)
    except (OSError, cantools.database.UnsupportedDatabaseFormatError, ValueError) as exc:
        first_line = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UserError(f"dbc: cannot load {resolved}: {first_line}") from exc
    if not isinstance(db, Database):
        raise UserError(f"dbc: {resolved} is not a CAN database")
    return db


class _Layout(NamedTuple):
    """What the checks need of one message, computed once at load time."""

    message: Message
    crc_slice: slice | None     # bytes of the CRC field
    crc_name: str | None        # its signal
    ranges: tuple[tuple[str, float, float, frozenset[int] | None], ...]
    packer: SignalPacker | None
    checked: TupleUnpacker | None     # every signal, decoded and range-checked in one call; None: needs cantools


def _generated(kind: Callable, message: Message):
    """The generated ``kind(message)`` (an unpacker or packer), or ``None`` if the layout needs cantools."""
    try:
        return kind(message)
    except ValueError:
        return None


def _all_signals_unpacker(message: Message) -> TupleUnpacker:
    return TupleUnpacker(message, [signal.name for signal in message.signals])


class _Outcome:
    """What a receiver learns from one frame: check result, then decoded signals or their rejection."""

    __slots__ = ("data", "error_frame", "remote_frame", "check_rejection", "rejection", "signals")

    def __init__(self, msg: can.Message, data: bytes, check_rejection: Rejection | None,
                 rejection: Rejection | None, signals: dict[str, object] | None) -> None:
        self.data = data                        # what the outcome depends on, with the id and the flags
        self.error_frame = msg.is_error_frame
        self.remote_frame = msg.is_remote_frame
        self.check_rejection = check_rejection  # what check returns
        self.rejection = rejection              # what decode raises: check's, or a range/value-table one
        self.signals = signals                  # None when rejected


def _crc_slice(message: Message) -> slice | None:
    crc = [s for s in message.signals if s.name.endswith(CRC_SUFFIX)]
    if not crc:
        return None
    (signal,) = crc
    if signal.byte_order != "little_endian" or signal.start % 8 or signal.length != 8 * CRC_BYTES:
        raise ValueError(f"{message.name}.{signal.name}: CRC must be a byte-aligned little-endian 16-bit field")
    first = signal.start // 8
    return slice(first, first + CRC_BYTES)


def _ranges(message: Message) -> tuple[tuple[str, float, float, frozenset[int] | None], ...]:
    out = []
    for signal in message.signals:
        choices = frozenset(signal.choices) if signal.choices else None
        out.append((signal.name, *accepted_range(signal), choices))
    return tuple(out)


class CellCodec:
    """cantools codec of the cell with E2E CRC handling and fast tick paths."""

    def __init__(self, dbc_path: str | Path | None = None) -> None:
        self.db = load_database(dbc_path)
        self._by_id = {}
        self._by_name = {}
        self._outcomes: dict[int, _Outcome] = {}     # by frame id: the latest frame's outcome
        for message in self.db.messages:
            crc_name = next((sg.name for sg in message.signals if sg.name.endswith(CRC_SUFFIX)), None)
            layout = _Layout(message, _crc_slice(message), crc_name, _ranges(message),
                             _generated(SignalPacker, message), _generated(_all_signals_unpacker, message))
            self._by_id[message.frame_id] = layout
            self._by_name[message.name] = layout
        sp = self.message("JointSetpoints")
        self._sp_id = sp.frame_id
        self._sp_id_set = frozenset((sp.frame_id,))
        self._sp_crc = self._by_name[sp.name].crc_slice
        sp_signals = ([f"SP_J{j}" for j in range(1, ids.JOINT_COUNT + 1)]
                      + [f"SP_Ctrl{j}" for j in range(1, ids.JOINT_COUNT + 1)] + ["SP_Counter"])
        self._sp_signals = tuple(sp_signals)
        self._sp_values, self._sp_pack = _typed_paths(PayloadCodec(sp, sp_signals, self._sp_crc))
        sync = self.message("SYNC")
        self._sync_id = sync.frame_id
        self._sync_values, self._sync_pack = _typed_paths(PayloadCodec(sync, ["SYNC_Counter"], None))
        self._sync_id_set = frozenset((sync.frame_id,))
        self._df_packers: dict[int, LinearPacker] = {}   # by joint
        self._df_packs: dict[int, Callable[[Sequence[float]], bytes]] = {}   # by joint
        self._df_values: dict[int, tuple[int, Callable]] = {}   # frame id -> (joint, values(msg))
        self._df_ids: dict[int, int] = {}                # joint -> frame id
        self._df_joint_by_id: dict[int, int] = {}
        for joint in range(1, ids.JOINT_COUNT + 1):
            df = self.message(f"DriveFeedback{joint}")
            p = f"DF{joint}"
            packer = LinearPacker(df, [f"{p}_ActualPos", f"{p}_Statusword", f"{p}_Counter", f"{p}_FollowingError"])
            self._df_packers[joint] = packer
            values, self._df_packs[joint] = _typed_paths(PayloadCodec(df, packer.signal_names, None))
            self._df_values[df.frame_id] = (joint, values)
            self._df_ids[joint] = df.frame_id
            self._df_joint_by_id[df.frame_id] = joint
        self._df_id_set = frozenset(self._df_joint_by_id)
        wps = self.message("WpsStatus")
        self._wps_id = wps.frame_id
        self._wps_id_set = frozenset((wps.frame_id,))
        self._wps_crc = self._by_name[wps.name].crc_slice
        self._wps_values, self._wps_pack = _typed_paths(PayloadCodec(wps, WPS_STATUS_SIGNALS, self._wps_crc))
        arc = self.message("ArcCommand")
        self._arc_id = arc.frame_id
        self._arc_id_set = frozenset((arc.frame_id,))
        self._arc_values, self._arc_pack = _typed_paths(PayloadCodec(arc, ARC_COMMAND_SIGNALS,
                                                                      self._by_name[arc.name].crc_slice))
        # Frame id -> its typed decoder: one that accepts a frame has checked all that ``check`` checks.
        self._typed_values = {self._sp_id: self._sp_values, self._sync_id: self._sync_values,
                              self._wps_id: self._wps_values, self._arc_id: self._arc_values,
                              **{frame_id: values for frame_id, (_, values) in self._df_values.items()}}
        fe = self.db.get_message_by_name("DriveFeedback1").get_signal_by_name("DF1_FollowingError")
        self._fe_limits_rad = (fe.minimum, fe.maximum)
        self._frame_decoders: dict[int, Callable[[can.Message], tuple | None] | None] = {}

    # -- lookup ---------------------------------------------------------
    def message(self, name: str) -> Message:
        """The cantools message ``name`` (KeyError if not in the DBC)."""
        return self._by_name[name].message

    def frame_id(self, name: str) -> int:
        """CAN id of message ``name``."""
        return self._by_name[name].message.frame_id

    def has_crc(self, name: str) -> bool:
        """Whether message ``name`` carries an E2E CRC field."""
        return self._by_name[name].crc_slice is not None

    def crc_field(self, name: str) -> slice | None:
        """The payload bytes of message ``name``'s E2E CRC field (``None``: it has none)."""
        return self._by_name[name].crc_slice

    # -- E2E ------------------------------------------------------------
    def crc_of(self, name: str, data: bytes) -> int:
        """The E2E CRC that payload ``data`` of message ``name`` must carry."""
        layout = self._by_name[name]
        if layout.crc_slice is None:
            raise KeyError(f"{name} has no CRC field")
        return payload_crc(layout.message.frame_id, data, layout.crc_slice)

    # -- generic encode/decode --------------------------------------------
    def encode_data(self, name: str, signals: Mapping[str, object]) -> bytes:
        """Payload of message ``name`` (strict cantools encode, CRC filled in).

        Raises cantools ``EncodeError`` for a missing or extra signal, a value
        outside its DBC range, an unknown choice name or NaN.
        """
        layout = self._by_name[name]
        crc_name = layout.crc_name
        if crc_name is not None:
            if crc_name in signals:
                raise ValueError(f"{name}: {crc_name} is computed by the codec, do not pass it")
            signals = {**signals, crc_name: 0}
        data = None if layout.packer is None else layout.packer.try_pack(signals)
        if data is None:
            try:
                data = layout.message.encode(signals, strict=True)
            except (KeyError, ValueError) as exc:  # unknown choice name, NaN
                raise EncodeError(f"{name}: cannot encode {exc}") from exc
        if crc_name is None:
            return data
        return with_payload_crc(layout.message.frame_id, data, layout.crc_slice)

    def encode(self, name: str, signals: Mapping[str, object], timestamp: float = 0.0) -> can.Message:
        """A CAN FD (BRS) ``can.Message`` of ``name`` carrying ``signals``."""
        return fd_frame(self._by_name[name].message.frame_id, self.encode_data(name, signals), timestamp)

    def check(self, msg: can.Message) -> Rejection | None:
        """Why a receiver must drop ``msg`` (id, frame type, length, CRC), or ``None``.

        Value ranges are checked by ``decode``, which needs the decoded values.
        """
        # A frame a typed decoder accepts passes (one C call); otherwise no decoding here: a receiver
        # that goes on to decode pays for it once, in decode.
        values = self._typed_values.get(msg.arbitration_id)
        if values is not None and values(msg) is not None:
            return None
        outcome = self._memo(msg)
        return self._check(msg) if outcome is None else outcome.check_rejection

    def _memo(self, msg: can.Message) -> _Outcome | None:
        """The memoised outcome of a frame equal to ``msg`` (id, flags, payload), if any."""
        outcome = self._outcomes.get(msg.arbitration_id)
        if (outcome is not None and outcome.data == msg.data and not msg.is_extended_id
                and outcome.error_frame == msg.is_error_frame and outcome.remote_frame == msg.is_remote_frame):
            return outcome
        return None

    def _outcome(self, msg: can.Message) -> _Outcome | None:
        """The (memoised) outcome of a data frame of a DBC id with ``decode_choices=False``; ``None`` otherwise."""
        outcome = self._memo(msg)
        if outcome is not None:
            return outcome
        frame_id = msg.arbitration_id
        layout = self._by_id.get(frame_id)
        if layout is None or layout.checked is None or msg.is_extended_id:
            return None
        data = bytes(msg.data)
        check_rejection = rejection = self._check(msg)
        signals = None
        if rejection is None:
            values = layout.checked.unpack(data)
            if values is not None:
                signals = dict(zip(layout.checked.signal_names, values))
            else:   # some signal out of range (rare): cantools' values, and the general check names it
                rejection = self._range_rejection(layout, layout.message.decode(data, decode_choices=False))
        outcome = _Outcome(msg, data, check_rejection, rejection, signals)
        self._outcomes[frame_id] = outcome
        return outcome

    def _check(self, msg: can.Message) -> Rejection | None:
        if msg.is_error_frame or msg.is_remote_frame:
            return Rejection(Reject.DECODE, f"id 0x{msg.arbitration_id:03X}: not a data frame")
        layout = self._by_id.get(msg.arbitration_id) if not msg.is_extended_id else None
        if layout is None:
            kind = "extended" if msg.is_extended_id else "standard"
            return Rejection(Reject.UNKNOWN_ID, f"id 0x{msg.arbitration_id:X} ({kind}): not in the DBC")
        message = layout.message
        if len(msg.data) != message.length:
            return Rejection(Reject.LENGTH, f"{message.name}: {len(msg.data)} bytes, expected {message.length}")
        if layout.crc_slice is not None:
            data = bytes(msg.data)
            expected = payload_crc(message.frame_id, data, layout.crc_slice)
            carried = int.from_bytes(data[layout.crc_slice], "little")
            if carried != expected:
                return Rejection(Reject.CRC, f"{message.name}: crc 0x{carried:04X}, expected 0x{expected:04X}")
        return None

    def decode(self, msg: can.Message, *, decode_choices: bool = True) -> tuple[str, dict[str, object]]:
        """``(message name, signals)`` of ``msg``; raises ``FrameRejected`` if it must be dropped.

        With ``decode_choices`` values with a value table come back as
        cantools ``NamedSignalValue`` (compares equal to its name string).
        """
        if not decode_choices:
            outcome = self._outcome(msg)
            if outcome is not None:
                if outcome.signals is None:
                    raise FrameRejected(outcome.rejection)
                return self._by_id[msg.arbitration_id].message.name, dict(outcome.signals)
        rejection = self._check(msg)
        if rejection is not None:
            raise FrameRejected(rejection)
        layout = self._by_id[msg.arbitration_id]
        signals = layout.message.decode(bytes(msg.data), decode_choices=decode_choices)
        rejection = self._range_rejection(layout, signals)
        if rejection is not None:
            raise FrameRejected(rejection)
        return layout.message.name, signals

    @staticmethod
    def _range_rejection(layout: _Layout, signals: Mapping[str, object]) -> Rejection | None:
        """The first signal outside its DBC range or value table, as a rejection; ``None`` if all fit."""
        for name, low, high, choices in layout.ranges:
            value = signals[name]
            raw = value.value if isinstance(value, NamedSignalValue) else value
            if choices is not None:
                if raw not in choices:
                    return Rejection(Reject.DECODE, f"{layout.message.name}: {name}={raw} not in its value table")
            elif not low <= raw <= high:
                return Rejection(Reject.DECODE, f"{layout.message.name}: {name}={raw} outside [{low:g}, {high:g}]")
        return None

    def _checked_outcome(self, msg: can.Message, wanted: frozenset[int], what: str) -> _Outcome:
        """The accepted outcome of a frame that must be one of ``wanted``; raises ``FrameRejected``."""
        if msg.arbitration_id not in wanted or msg.is_extended_id:
            raise FrameRejected(Rejection(Reject.UNKNOWN_ID, f"id 0x{msg.arbitration_id:X}: not {what}"))
        outcome = self._outcome(msg)
        if outcome is None:   # not reached: the wanted ids are DBC ids with a generated decoder
            raise FrameRejected(self._check(msg) or Rejection(Reject.DECODE, f"id 0x{msg.arbitration_id:X}"))
        if outcome.signals is None:
            raise FrameRejected(outcome.rejection)
        return outcome

    def _typed(self, msg: can.Message, values: Callable[[can.Message], tuple | None], wanted: frozenset[int],
               what: str, signal_names: Sequence[str]) -> tuple:
        """``values(msg)``, the typed decoder's fields; for a frame it refuses, the general path's
        (which raises ``FrameRejected`` naming the reason)."""
        fields = values(msg)
        if fields is None:
            outcome = self._checked_outcome(msg, wanted, what)
            fields = tuple(outcome.signals[name] for name in signal_names)
        return fields

    def frame_decoder(self, frame_id: int) -> Callable[[can.Message], tuple | None] | None:
        """The typed decoder of every signal of DBC message ``frame_id``, for a log reader's per-frame loop.

        It returns the values of ``decode(msg, decode_choices=False)``, in the DBC's signal order, for
        a frame that passes every check, else ``None`` (then ``decode`` names the rejection).
        ``None`` for an id not in the DBC or a layout the typed decoders cannot handle (multiplexed,
        big-endian, float signals: ``decode`` serves those).
        """
        if frame_id not in self._frame_decoders:
            layout = self._by_id.get(frame_id)
            decoder = None
            if layout is not None and layout.checked is not None:
                decoder = PayloadCodec(layout.message, layout.checked.signal_names, layout.crc_slice).values
            self._frame_decoders[frame_id] = decoder
        return self._frame_decoders[frame_id]

    # -- fast tick paths ------------------------------------------------
    def encode_joint_setpoints(self, positions_rad: Sequence[float], ctrl: Sequence[int], counter: int,
                               timestamp: float = 0.0) -> can.Message:
        """JointSetpoints for six joint targets (rad), six SP_Ctrl values and SP_Counter.

        Same bytes as ``encode("JointSetpoints", ...)``; raises cantools
        ``EncodeError`` for a value outside its DBC range.
        """
        return fd_frame(self._sp_id, self._sp_pack((*positions_rad, *ctrl, counter)), timestamp)

    def encode_sync(self, counter: int, timestamp: float = 0.0) -> can.Message:
        """SYNC with ``SYNC_Counter`` = ``counter``: the bytes of ``encode("SYNC", ...)``."""
        return fd_frame(self._sync_id, self._sync_pack((counter,)), timestamp)

    def decode_sync(self, msg: can.Message) -> int:
        """The SYNC_Counter of the SYNC in ``msg``; raises ``FrameRejected`` (id, length, range)."""
        return self._typed(msg, self._sync_values, self._sync_id_set, "SYNC", ("SYNC_Counter",))[0]

    def decode_joint_setpoints(self, msg: can.Message) -> JointSetpointsFrame:
        """The JointSetpoints in ``msg``; raises ``FrameRejected`` (id, length, CRC, range)."""
        # No memo here: in lockstep the six drives share one decode per frame (nodes.base.ReceivedFrame).
        values = self._typed(msg, self._sp_values, self._sp_id_set, "JointSetpoints", self._sp_signals)
        n = ids.JOINT_COUNT
        return JointSetpointsFrame(values[:n], values[n:2 * n], values[2 * n])

    def df_packer(self, joint: int) -> LinearPacker:
        """The packer of DriveFeedback<joint> (signals ActualPos, Statusword, Counter, FollowingError)."""
        return self._df_packers[joint]

    @property
    def following_error_limits_rad(self) -> tuple[float, float]:
        """The DF<n>_FollowingError field range, to which senders saturate."""
        return self._fe_limits_rad

    def saturate_following_error(self, following_error_rad: float) -> float:
        """Clamp to the DF<n>_FollowingError field range (the DBC says senders saturate)."""
        low, high = self._fe_limits_rad
        return min(max(following_error_rad, low), high)

    def encode_drive_feedback(self, joint: int, actual_pos_rad: float, statusword: int, counter: int,
                              following_error_rad: float, timestamp: float = 0.0) -> can.Message:
        """DriveFeedback<joint> (1..6); the following error is saturated to its field."""
        data = self._df_packs[joint]((actual_pos_rad, statusword, counter,
                                      self.saturate_following_error(following_error_rad)))
        return fd_frame(self._df_ids[joint], data, timestamp)

    def decode_drive_feedback(self, msg: can.Message) -> DriveFeedbackFrame:
        """The DriveFeedback<n> in ``msg``; raises ``FrameRejected`` (id, length, range)."""
        return DriveFeedbackFrame(*self.drive_feedback_fields(msg))

    def drive_feedback_decoders(self) -> dict[int, tuple[int, Callable[[can.Message], tuple | None]]]:
        """Frame id -> (joint, typed decoder) of the DriveFeedback<n> messages, for a per-frame loop.

        The decoder returns (actual position rad, statusword, counter, following error rad) for a
        frame that passes every check, else ``None``: :meth:`drive_feedback_fields` then names the
        rejection.
        """
        return dict(self._df_values)

    def drive_feedback_fields(self, msg: can.Message) -> tuple[int, float, int, int, float]:
        """:meth:`decode_drive_feedback`'s fields as a plain tuple (the controller's per-frame call)."""
        fast = self._df_values.get(msg.arbitration_id)
        if fast is not None:
            joint, decode = fast
            values = decode(msg)
            if values is not None:
                return (joint, *values)
        # Rejected: the general path names the reason.
        outcome = self._checked_outcome(msg, self._df_id_set, "DriveFeedback")
        joint = self._df_joint_by_id[msg.arbitration_id]
        signals = outcome.signals
        return (joint, *(signals[name] for name in self._df_packers[joint].signal_names))

    def decode_wps_status(self, msg: can.Message) -> WpsStatusFrame:
        """The WpsStatus in ``msg``; raises ``FrameRejected`` (id, length, CRC, range, value table)."""
        return WpsStatusFrame(*self._typed(msg, self._wps_values, self._wps_id_set, "WpsStatus", WPS_STATUS_SIGNALS))

    def decode_arc_command(self, msg: can.Message) -> ArcCommandFrame:
        """The ArcCommand in ``msg``; raises ``FrameRejected`` (id, length, CRC, range, value table)."""
        return ArcCommandFrame(*self._typed(msg, self._arc_values, self._arc_id_set, "ArcCommand",
                                            ARC_COMMAND_SIGNALS))

    def encode_wps_status(self, state: int, counter: int, arc_established: int, wire_stick: int, gas_valve: int,
                          fault: int, current_a: float, voltage_v: float, wire_feed_m_min: float,
                          timestamp: float = 0.0) -> can.Message:
        """WpsStatus (value-table signals as their numbers), CRC filled in: the bytes of
        ``encode("WpsStatus", ...)``; raises cantools ``EncodeError`` for a value outside its DBC range."""
        data = self._wps_pack((state, counter, arc_established, wire_stick, gas_valve, fault, current_a, voltage_v,
                               wire_feed_m_min))
        return fd_frame(self._wps_id, data, timestamp)

    def encode_arc_command(self, mode: int, alive: int, current_a: float, voltage_v: float, wire_feed_m_min: float,
                           crater_current_a: float, crater_voltage_v: float, crater_wire_feed_m_min: float,
                           timestamp: float = 0.0) -> can.Message:
        """ArcCommand (mode as its number), CRC filled in: the bytes of ``encode("ArcCommand", ...)``;
        raises cantools ``EncodeError`` for a value outside its DBC range."""
        data = self._arc_pack((mode, alive, current_a, voltage_v, wire_feed_m_min, crater_current_a,
                               crater_voltage_v, crater_wire_feed_m_min))
        return fd_frame(self._arc_id, data, timestamp)
