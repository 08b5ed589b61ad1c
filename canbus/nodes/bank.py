"""The lockstep runner's fast path for the drives in their steady state (C core ``_drive_bank``).

In a weld, every tick the six drives each take one JointSetpoints and one
SYNC, check the target, answer with DriveFeedback and step their servo
model: nothing else happens. ``DriveBank`` does that work for all of them in
one C call per frame (``_drive_bank.c``: the operations of ``DriveNode`` and
``ServoModel.step`` in the same order, so the frames are the same bytes) and
leaves the rest to the Python drives, which stay the reference:

* it takes the drives over (``engage``) only when each of them is in the
  steady state (``DriveNode.bank_state``) and shares one codec and config
  (no jerk limit, counters checked with a delta of 2);
* a frame the steady state does not cover (NMT, a rejected or out-of-order
  JointSetpoints, a missed setpoint, control bits leaving OPERATION_ENABLED,
  a limit, jump or following-error fault, a position outside
  DF<n>_ActualPos's range) hands the state back
  (``release``, ``DriveNode.take_bank_state``) before the Python drives take
  that frame, as do a watchdog or controller-heartbeat deadline reached at a
  poll; the next step engages again once all drives are steady;
* controller heartbeats still go to the Python drives (they only move the
  heartbeat deadline, and queue no frame: a banked drive has no error to
  clear); the DriveFeedback frames of a SYNC wait in the bank
  (``pending_feedback``) for the runner, which sends them itself while no
  banked drive's own heartbeat is due (``feedback_to_send``) and otherwise queues
  them to their drives and polls those, as a release does.

The core reads the JointSetpoints payload itself (length, CRC, decode and
range checks as the codec's; ``_setpoints_layout``) and leaves any frame it
does not take to the codec, which names the rejection.

Without the compiled core (no C compiler at install) ``for_nodes`` returns
``None`` and the Python drives do everything, with the same frames.
"""
from __future__ import annotations

from collections.abc import Sequence

import can

from canbus import ids
from canbus.c_extensions import load_c_extension
from canbus.codec import FrameRejected, fd_frame
from canbus.crc import data_id_crc
from canbus.ids import Ctrl, Status
from canbus.nodes.base import CanNode
from canbus.nodes.cia402 import OPERATION_ENABLED, STATE_BITS, Cia402Machine
from canbus.nodes.drive import DriveNode
from canbus.nodes.nmt import due_s
from canbus.packer import c_fields

# None where not built or WELDEMU_NO_C is set: the Python drives do the work
_drive_bank = load_c_extension("canbus.nodes._drive_bank")

_CTRL_VALUES = 32       # SP_Ctrl<n> is 5 bits
# The DriveFeedback<n> payload the core writes: (signal, start bit, length, signed), little-endian.
_FEEDBACK_LAYOUT = (("ActualPos", 0, 32, True), ("Statusword", 32, 16, False), ("Counter", 48, 8, False),
                    ("FollowingError", 56, 8, True))


class DriveBank:
    """The steady-state work of ``drives`` (see the module docstring)."""

    def __init__(self, drives: Sequence[DriveNode]) -> None:
        first = drives[0]
        cfg, codec = first.config, first.codec
        servo = cfg.servo
        _, _, _, (fe_lo, fe_hi) = codec.df_packer(1).ranges
        position, error = (codec.message("DriveFeedback1").get_signal_by_name(f"DF1_{name}")
                           for name in ("ActualPos", "FollowingError"))
        pos_conv, fe_conv = position.conversion, error.conversion
        # A position outside the DBC range is the Python drive's fault to raise (DriveNode._answer).
        pos_lo, pos_hi = position.minimum, position.maximum
        sat_lo, sat_hi = codec.following_error_limits_rad
        keep = bytes(_keeps_enabled(ctrl) for ctrl in range(_CTRL_VALUES))
        self.core = _drive_bank.DriveBank(
            tuple(d.joint - 1 for d in drives),
            (cfg.cycle_s, servo.velocity_max_rad_s, servo.acceleration_max_rad_s2, servo.position_gain_1_s,
             servo.velocity_feedforward, cfg.position_min_rad, cfg.position_max_rad, cfg.following_error_window_rad,
             cfg.target_window_rad, first.jump_max_rad, cfg.following_error_cycles,
             int(STATE_BITS[OPERATION_ENABLED] | Status.REMOTE | Status.DRIVE_FOLLOWS_COMMAND),
             int(Status.FOLLOWING_ERROR), int(Status.TARGET_REACHED), int(Ctrl.FAULT_RESET)),
            keep,
            (pos_conv.scale, pos_conv.offset, pos_lo, pos_hi, fe_conv.scale, fe_conv.offset, fe_lo, fe_hi,
             sat_lo, sat_hi))
        setpoints_layout = _setpoints_layout(codec)
        if setpoints_layout is not None:
            self.core.layout_setpoints(*setpoints_layout)
        #: Whether the core takes JointSetpoints payloads itself (else the codec decodes them).
        self.decodes_setpoints = setpoints_layout is not None
        self.drives = tuple(drives)
        self.codec = codec
        self.engaged = False
        self._sync_timeout_s = cfg.sync_timeout_s
        self._setpoint_timeout_s = cfg.setpoint_timeout_s
        self._df_ids = tuple(codec.frame_id(f"DriveFeedback{d.joint}") for d in drives)
        self._df_timestamps = (0.0,) * len(drives)     # as the Python drives: the bus stamps what it sends
        self._sp_id, self._sync_id = ids.JOINT_SETPOINTS_ID, ids.SYNC_ID
        self._heartbeat_id = ids.heartbeat_id(ids.CONTROLLER_NODE_ID)
        self._due_s = 0.0                       # the earliest SYNC or setpoint deadline
        self._watchdog_s = 0.0                  # the earliest controller-heartbeat deadline
        self._watchdog_stale = True             # a controller heartbeat went to the drives since
        self._beats_s = 0.0                     # the earliest heartbeat a drive sends
        self._sync_s: float | None = None       # the last SYNC answered while engaged
        self._feedback: list[can.Message | None] = [None] * len(drives)
        self._pending: list[can.Message] = []    # this step's DriveFeedback, not yet sent

    @classmethod
    def for_nodes(cls, nodes: Sequence[CanNode]) -> DriveBank | None:
        """A bank of the drives among ``nodes`` it can serve, or ``None`` (no core, or none)."""
        if _drive_bank is None:
            return None
        drives = [n for n in nodes if isinstance(n, DriveNode) and not n.faults]
        if not drives:
            return None
        first = drives[0]
        if (first.config.servo.jerk_max_rad_s3 is not None
                or any(d.config != first.config or d.codec is not first.codec for d in drives)
                or not _feedback_layout_is_the_cores(first.codec)):
            return None
        return cls(drives)

    # -- engage and release -------------------------------------------------
    def engage(self) -> None:
        """Take the drives over if every one is in the steady state (else nothing changes)."""
        states = [d.bank_state() for d in self.drives]
        if None in states:
            return
        for j, (state, _) in enumerate(states):
            self.core.load(j, state)
        self._due_s = min(timers_due_s for _, timers_due_s in states)
        self._watchdog_stale = True
        self.rearm_beats()
        self._sync_s = None
        self.engaged = True

    def release(self) -> None:
        """Hand the state back to the Python drives (with this step's DriveFeedback queued to them)."""
        for j, drive in enumerate(self.drives):
            drive.take_bank_state(self.core.state(j), self._sync_s, self._feedback[j])
        self.queue_pending()
        self.engaged = False

    def pending_feedback(self) -> list[can.Message]:
        """The DriveFeedback frames of this step's SYNC, in drive order (empty: none), handed over."""
        pending, self._pending = self._pending, []
        return pending

    def queue_pending(self) -> None:
        """Queue this step's DriveFeedback frames to their drives, for their ``poll`` to send."""
        drives = self.drives
        for i, feedback in enumerate(self.pending_feedback()):     # more than one SYNC: drive by drive, in order
            drives[i % len(drives)].queue(feedback)

    # -- while engaged --------------------------------------------------------
    def take(self, msg: can.Message, now_s: float) -> bool:
        """Whether the bank did the drives' work for ``msg`` (True: the banked drives must not get
        it); False after a release, or for a controller heartbeat (theirs to take)."""
        frame_id = msg.arbitration_id
        if frame_id == self._heartbeat_id:
            self._watchdog_stale = True
            return False
        try:
            if frame_id == self._sp_id:
                if (self.decodes_setpoints and not (msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame)
                        and self.core.setpoints_payload(msg.data)):
                    return True
                # Not taken by the core (rejected, or an alive counter it does not accept): the codec
                # decides, and names a rejection.
                setpoints = self.codec.decode_joint_setpoints(msg)
                if self.core.setpoints(setpoints.counter, setpoints.positions_rad, setpoints.ctrl):
                    return True
            elif frame_id == self._sync_id and self._sync(self.codec.decode_sync(msg), now_s):
                return True
        except FrameRejected:       # the Python drives count it
            pass
        self.release()
        return False

    def _sync(self, counter: int, now_s: float) -> bool:
        payloads = self.core.sync(counter)
        if payloads is None:
            return False
        self._feedback = feedback = list(map(fd_frame, self._df_ids, payloads, self._df_timestamps))
        self._pending += feedback
        self._sync_s = now_s
        self._due_s = min(due_s(now_s + self._sync_timeout_s), due_s(now_s + self._setpoint_timeout_s))
        return True

    def timers_due(self, now_s: float) -> bool:
        """Whether a drive's own timer (SYNC, setpoint, controller heartbeat) is due at ``now_s``."""
        if self._watchdog_stale:
            self._watchdog_s = min(d.heartbeat_due_s for d in self.drives)
            self._watchdog_stale = False
        return now_s >= self._due_s or now_s >= self._watchdog_s

    def feedback_to_send(self, now_s: float) -> list[can.Message] | None:
        """This step's DriveFeedback frames (drive order; empty: no SYNC) when they are all the banked
        drives send at ``now_s``, for the caller to send; ``None`` (nothing handed over) when a drive's
        own heartbeat is due or more than one SYNC was answered: the drives' ``poll`` must send them."""
        if now_s >= self._beats_s or len(self._pending) > len(self.drives):
            return None
        return self.pending_feedback()

    def rearm_beats(self) -> None:
        """Re-read the drives' heartbeat schedules (after their ``poll`` ran)."""
        self._beats_s = min(d.nmt.beat_due_s for d in self.drives)


def _setpoints_layout(codec) -> tuple | None:
    """The core's ``layout_setpoints`` arguments for the DBC's JointSetpoints, or ``None`` when the
    message is beyond it (no CRC, a value table, a non-linear conversion, a field over 32 bits, a joint's
    signal missing): the codec then decodes every JointSetpoints."""
    name = "JointSetpoints"
    message, crc = codec.message(name), codec.crc_field(name)
    fields = c_fields(message)
    if crc is None or fields is None:
        return None
    index = {signal.name: k for k, signal in enumerate(message.signals)}
    joints = range(1, ids.JOINT_COUNT + 1)
    try:
        positions = tuple(index[f"SP_J{j}"] for j in joints)
        ctrls = tuple(index[f"SP_Ctrl{j}"] for j in joints)
        counter = index["SP_Counter"]
    except KeyError:
        return None
    if any(fields[k][3] for k in (*ctrls, counter)):     # control bits and counter are raw integers
        return None
    return (message.length, crc.start, crc.stop, data_id_crc(message.frame_id), fields, positions, ctrls,
            counter)


def _feedback_layout_is_the_cores(codec) -> bool:
    """Whether every DriveFeedback<n> of the DBC is the 8-byte layout ``_drive_bank.c`` writes, with
    the scaling and range of DriveFeedback1 (the core's)."""
    def fields(joint: int) -> tuple:
        message = codec.message(f"DriveFeedback{joint}")
        signals = [message.get_signal_by_name(f"DF{joint}_{name}") for name, *_ in _FEEDBACK_LAYOUT]
        if message.length != 8 or len(message.signals) != len(_FEEDBACK_LAYOUT) or any(
                (s.start, s.length, s.is_signed, s.byte_order) != (start, length, signed, "little_endian")
                for s, (_, start, length, signed) in zip(signals, _FEEDBACK_LAYOUT)):
            return ()
        return tuple((s.conversion.scale, s.conversion.offset, s.minimum, s.maximum) for s in signals)
    reference = fields(1)
    return bool(reference) and all(fields(joint) == reference for joint in range(2, ids.JOINT_COUNT + 1))


def _keeps_enabled(ctrl: int) -> bool:
    """Whether control bits ``ctrl`` keep a drive in OPERATION_ENABLED (asked of the real machine)."""
    machine = Cia402Machine()
    machine.state = OPERATION_ENABLED
    return machine.apply(ctrl) is OPERATION_ENABLED
