"""What every emulated node shares: frame intake, NMT, heartbeat, EMCY, counters.

A node is driven by two calls, with times in seconds on the node's clock
(emulated time in lockstep, seconds since start on a real bus):

* ``on_message(msg, now_s)``: one received frame. Frames are checked with
  ``CellCodec.check`` (data frame, known id, length, CRC); rejected frames
  are counted in ``rejected[reason]`` and otherwise ignored. Valid frames of
  ids the node does not consume are counted in ``ignored``.
* ``poll(now_s) -> list[can.Message]``: timers (heartbeat, watchdogs,
  sequences) run, and every frame the node has to send is returned, in order.

``receive(frame, now_s)`` is ``on_message`` for a ``ReceivedFrame``: the
codec's verdicts on one frame, worked out once and shared by all the nodes
that take it (the lockstep runner hands every SYNC and JointSetpoints to six
drives). Each node still counts the rejections it meets.

While a ``drop`` injection is active the node neither hears nor sends.
"""
from __future__ import annotations

import collections
from collections.abc import Callable, Iterable

import can

from canbus import ids
from canbus.codec import ArcCommandFrame, CellCodec, FrameRejected, JointSetpointsFrame
from canbus.crc import Reject, Rejection
from canbus.nodes.faults import FaultKind, FaultSpec
from canbus.nodes.nmt import NmtCommand, NmtSlave

# CiA 301 error register (object 0x1001) bits.
ERR_GENERIC = 0x01
ERR_CURRENT = 0x02
ERR_COMMUNICATION = 0x10
ERR_DEVICE_PROFILE = 0x20
ERR_MANUFACTURER = 0x80

Signals = dict[str, object]


class ReceivedFrame:
    """One received frame and the codec's verdicts on it, each worked out once (see the module docstring).

    ``rejection`` is ``CellCodec.check``'s. ``signals``, ``setpoints`` and
    ``arc_command`` decode on first use; a receiver passes its ``rejected`` counter, which
    counts the frame if the decoder rejects it (the result is then ``None``).
    Decoded values are shared by the receivers: read only.
    """

    __slots__ = ("msg", "codec", "frame_id", "rejection", "_signals", "_setpoints", "_arc_command")

    def __init__(self, msg: can.Message, codec: CellCodec) -> None:
        self.msg = msg
        self.codec = codec
        self.frame_id = msg.arbitration_id
        self.rejection = codec.check(msg)
        self._signals: tuple[Signals | None, Rejection | None] | None = None
        self._setpoints: tuple[JointSetpointsFrame | None, Rejection | None] | None = None
        self._arc_command: tuple[ArcCommandFrame | None, Rejection | None] | None = None

    def signals(self, rejected: collections.Counter[Reject]) -> Signals | None:
        """Raw signal values (``decode(msg, decode_choices=False)``); ``None`` if rejected."""
        if self._signals is None:
            self._signals = _verdict(lambda msg: self.codec.decode(msg, decode_choices=False)[1], self.msg)
        return _counted(self._signals, rejected)

    def setpoints(self, rejected: collections.Counter[Reject]) -> JointSetpointsFrame | None:
        """``decode_joint_setpoints(msg)``; ``None`` if rejected."""
        if self._setpoints is None:
            self._setpoints = _verdict(self.codec.decode_joint_setpoints, self.msg)
        return _counted(self._setpoints, rejected)

    def arc_command(self, rejected: collections.Counter[Reject]) -> ArcCommandFrame | None:
        """``decode_arc_command(msg)``; ``None`` if rejected."""
        if self._arc_command is None:
            self._arc_command = _verdict(self.codec.decode_arc_command, self.msg)
        return _counted(self._arc_command, rejected)


def _verdict(decode: Callable[[can.Message], object], msg: can.Message) -> tuple[object, Rejection | None]:
    try:
        return decode(msg), None
    except FrameRejected as exc:
        return None, exc.rejection


def _counted(verdict: tuple[object, Rejection | None], rejected: collections.Counter[Reject]):
    """The decoded value of ``verdict``, or ``None`` with its rejection counted in ``rejected``."""
    value, rejection = verdict
    if rejection is not None:
        rejected[rejection.reason] += 1
    return value


Handler = Callable[[ReceivedFrame, float], None]


class CanNode:
    """Base of the emulated drive and power source (see the module docstring)."""

    # Slots in the node classes: a node has ~40 attributes, beyond the 30 keys of
    # CPython's shared instance dicts, above which every attribute access and
    # method call on it runs unspecialised.
    __slots__ = ("name", "node_id", "codec", "faults", "nmt", "rejected", "ignored", "_out", "_handlers",
                 "_emcy_name", "_heartbeat_name", "_drops")

    def __init__(self, name: str, node_id: int, codec: CellCodec, faults: Iterable[FaultSpec] = (),
                 heartbeat_period_s: float = 0.1) -> None:
        self.name = name
        self.node_id = node_id
        self.codec = codec
        self.faults = tuple(faults)
        self.nmt = NmtSlave(node_id, heartbeat_period_s)
        self.rejected: collections.Counter[Reject] = collections.Counter()
        self.ignored = 0
        self._out: list[can.Message] = []        # frames for the next poll to return (subclasses append)
        self._handlers: dict[int, Handler] = {ids.NMT_ID: self._on_nmt}
        self._emcy_name = codec.db.get_message_by_frame_id(ids.emcy_id(node_id)).name
        self._heartbeat_name = codec.db.get_message_by_frame_id(ids.heartbeat_id(node_id)).name
        self._drops = tuple(f for f in self.faults if f.kind is FaultKind.DROP)

    # -- the two entry points ---------------------------------------------
    def on_message(self, msg: can.Message, now_s: float) -> None:
        """Take one received frame (see the module docstring)."""
        self.receive(ReceivedFrame(msg, self.codec), now_s)

    def receive(self, frame: ReceivedFrame, now_s: float) -> None:
        """Take one received frame whose verdicts other receivers may share (see the module docstring)."""
        if self._drops and self._dropped(now_s):
            return
        rejection = frame.rejection
        if rejection is not None:
            self.rejected[rejection.reason] += 1
            return
        handler = self._handlers.get(frame.frame_id)
        if handler is None:
            self.ignored += 1
            return
        handler(frame, now_s)

    def poll(self, now_s: float, timers: bool = True) -> list[can.Message]:
        """Run the timers and return the frames to send now.

        ``timers=False`` skips the node's own timers (``_tick``), for a caller that knows
        none of them is due (the lockstep runner's drive bank); the heartbeat still runs.
        """
        if self._drops and self._dropped(now_s):
            self._out.clear()
            return []
        state = self.nmt.heartbeat(now_s)
        if state is not None:
            self._out.append(self.codec.encode(self._heartbeat_name, {"HB_State": int(state)}))
        if timers:
            self._tick(now_s)
        out, self._out = self._out, []
        return out

    def queue(self, msg: can.Message) -> None:
        """Queue ``msg`` for the next ``poll`` to return."""
        self._out.append(msg)

    # -- for subclasses ---------------------------------------------------
    def _tick(self, now_s: float) -> None:
        """Per-poll work of the node (timers, sequence)."""
        raise NotImplementedError

    def _reset_application(self, now_s: float) -> None:
        """NMT RESET_NODE: back to the power-on state of the application."""
        raise NotImplementedError

    def _left_operational(self, now_s: float) -> None:
        """NMT left OPERATIONAL: bring the application to a safe state."""
        raise NotImplementedError

    def _emcy(self, error_code: int, error_register: int, info: int = 0) -> None:
        """Queue an EMCY frame (CiA 301: only in PRE_OPERATIONAL or OPERATIONAL)."""
        if self.nmt.emcy_allowed:
            self._out.append(self.codec.encode(self._emcy_name, {
                "EMCY_ErrorCode": error_code, "EMCY_ErrorRegister": error_register,
                "EMCY_Info": info & ((1 << 40) - 1)}))

    def _dropped(self, now_s: float) -> bool:
        """Whether a ``drop`` injection acts (callers test ``self._drops`` first: usually empty)."""
        return any(f.active(now_s) for f in self._drops)

    # -- NMT ----------------------------------------------------------------
    def _on_nmt(self, frame: ReceivedFrame, now_s: float) -> None:
        signals = frame.signals(self.rejected)
        if signals is None:
            return
        was_operational = self.nmt.operational
        command = self.nmt.command(int(signals["NMT_Command"]), int(signals["NMT_NodeId"]))
        if command is NmtCommand.RESET_NODE:
            self._reset_application(now_s)
        elif was_operational and not self.nmt.operational:
            self._left_operational(now_s)
