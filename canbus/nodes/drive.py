"""Emulated CiA 402 servo drive of one joint (node id 1 + joint, cyclic synchronous position).

Frames: receives NMT, SYNC (0x080), JointSetpoints (0x281), Heartbeat_Controller
(0x701); sends DriveFeedback<joint> (0x181 + node id), EMCY (0x080 + node id),
heartbeat (0x700 + node id).

JointSetpoints are checked on arrival (length, CRC, ranges, then SP_Counter
continuity with ``AliveCounter(max_delta=2)``); rejected frames are counted in
``rejected``. The newest accepted one is kept until the next SYNC.

On each SYNC (OPERATIONAL only), with ``c`` = SYNC_Counter:

1. latch: the kept JointSetpoints if its SP_Counter equals ``c`` (target
   ``T`` = SP_J<joint>, control bits SP_Ctrl<joint>); otherwise the previous
   target is held, the control bits are not re-evaluated, the warning bit is
   set and ``missed_setpoints`` counts it;
2. the CiA 402 machine evaluates the control bits (``cia402``);
3. checks in OPERATION_ENABLED, each a fault with EMCY: ``T`` outside
   ``[position_min_rad, position_max_rad]`` (POSITION_LIMIT 0x8612);
   ``|T - T_prev| > velocity_max * cycle + jump_margin`` (VELOCITY_LIMIT
   0x8400), where ``T_prev`` is the previous target, or the actual position
   on the first SYNC after enabling; following error ``e = T - p`` (``p`` the
   actual position sampled at this SYNC) above ``following_error_window_rad``
   on ``following_error_cycles`` consecutive SYNCs (FOLLOWING_ERROR 0x8611);
4. answer: DriveFeedback<joint> with ``p`` (+ injected bias/noise), the
   statusword after steps 2-3, DF_Counter = ``c``, and ``e``. A reported
   position outside DF<joint>_ActualPos's DBC range is sent as the range's
   nearer limit and is a fault, in any state (POSITION_LIMIT 0x8612;
   EMCY_Info the unsaturated value, or the limit where 32 bits of urad cannot
   carry it): a real drive faults rather than report a wrong position;
5. one servo step (``servo``): follow ``T`` with target velocity
   ``(T - T_prev)/cycle`` in OPERATION_ENABLED, brake on the quick-stop ramp
   in QUICK_STOP_ACTIVE / FAULT_REACTION_ACTIVE (ending them once the axis
   stands still), hold otherwise.

So a command sent with the JointSetpoints of tick k shows in the statusword
answering SYNC k, and the motion it causes in the position answering SYNC k+1.

Watchdogs, checked by ``poll`` (times in s, ``reached`` within 1 ns):

* setpoint timeout: in OPERATION_ENABLED, no latched setpoint for
  ``setpoint_timeout_s`` -> EMCY RPDO_TIMEOUT 0x8250 and quick stop;
* SYNC timeout: in OPERATION_ENABLED, no SYNC for ``sync_timeout_s`` -> EMCY
  SYNC_TIMEOUT 0xFF01 and quick stop. The model is stepped only by SYNC;
  while braking with SYNC overdue by ``sync_timeout_s`` the drive steps it on
  its own clock, one cycle per ``cycle_s`` counted from the last SYNC (so the
  missed cycles are replayed as braking, as if the quick stop had begun at
  the last SYNC: the conservative choice);
* controller heartbeat: armed by the first Heartbeat_Controller; none for
  ``heartbeat_timeout_s`` -> EMCY HEARTBEAT_LOST 0x8130 and a fault.

Each error is announced once by EMCY and cleared by an EMCY NO_ERROR: faults
at the fault reset, timeouts when setpoints (or SYNC, or heartbeats) return.
EMCY_Info: bits 0..31 the offending value in urad (two's complement; 0 for
timeouts), bits 32..39 the SYNC counter of the detection.

Leaving OPERATIONAL (NMT stop / pre-operational) is an internal quick stop.
"""
from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import can
import numpy as np

from canbus import ids
from canbus.codec import CellCodec
from canbus.crc import AliveCounter
from canbus.errors import UserError
from canbus.ids import Status
from canbus.nodes.base import (ERR_COMMUNICATION, ERR_DEVICE_PROFILE, ERR_GENERIC, ERR_MANUFACTURER, CanNode,
                               ReceivedFrame)
from canbus.nodes.cia402 import (BRAKING_STATES, FAULT, OPERATION_ENABLED, QUICK_STOP_ACTIVE, STATE_BITS,
                                 Cia402Machine, Cia402State)
from canbus.nodes.faults import FaultKind, FaultSpec
from canbus.nodes.nmt import due_s, reached
from canbus.nodes.servo import ServoLimits, ServoModel

EMCY_NO_ERROR = 0x0000
EMCY_HEARTBEAT_LOST = 0x8130
EMCY_RPDO_TIMEOUT = 0x8250
EMCY_VELOCITY_LIMIT = 0x8400
EMCY_FOLLOWING_ERROR = 0x8611
EMCY_POSITION_LIMIT = 0x8612
EMCY_SYNC_TIMEOUT = 0xFF01
#: CiA 301 communication error: the CANopen drive's SYNC loss (0x1006), where the FD drive sends 0xFF01.
EMCY_SYNC_LOST = 0x8100

_REGISTER = {
    EMCY_HEARTBEAT_LOST: ERR_GENERIC | ERR_COMMUNICATION,
    EMCY_RPDO_TIMEOUT: ERR_GENERIC | ERR_COMMUNICATION,
    EMCY_SYNC_TIMEOUT: ERR_GENERIC | ERR_COMMUNICATION | ERR_MANUFACTURER,
    EMCY_SYNC_LOST: ERR_GENERIC | ERR_COMMUNICATION,
    EMCY_VELOCITY_LIMIT: ERR_GENERIC | ERR_DEVICE_PROFILE,
    EMCY_FOLLOWING_ERROR: ERR_GENERIC | ERR_DEVICE_PROFILE,
    EMCY_POSITION_LIMIT: ERR_GENERIC | ERR_DEVICE_PROFILE,
}


@dataclass(frozen=True)
class DriveConfig:
    """Parameters of one emulated drive (radians, seconds)."""

    cycle_s: float = 0.001
    servo: ServoLimits = field(default_factory=ServoLimits)
    position_min_rad: float = -2 * math.pi
    position_max_rad: float = 2 * math.pi
    following_error_window_rad: float = 0.01
    following_error_cycles: int = 3
    target_window_rad: float = 1e-4
    jump_margin_rad: float = 2e-6
    quick_stop_deceleration_rad_s2: float | None = None  # None: the servo's acceleration limit
    setpoint_timeout_s: float = 0.010
    sync_timeout_s: float = 0.010
    heartbeat_timeout_s: float = 0.250
    heartbeat_period_s: float = 0.100
    seed: int = 0

    @property
    def jump_max_rad(self) -> float:
        """Largest target step per cycle before a VELOCITY_LIMIT fault."""
        return self.servo.velocity_max_rad_s * self.cycle_s + self.jump_margin_rad

    @property
    def quick_stop_rad_s2(self) -> float:
        """Deceleration of the quick-stop and fault-reaction ramps."""
        q = self.quick_stop_deceleration_rad_s2
        return self.servo.acceleration_max_rad_s2 if q is None else q


# Speed (docs/run_speed.md): the per-SYNC code compares plain ints and module-level names, never
# IntFlag arithmetic (Python methods) or an enum member looked up on its class (the enum
# metaclass's attribute hook slows every lookup on the class).
_STATE_WORD = {state: int(bits) for state, bits in STATE_BITS.items()}
_REMOTE = int(Status.REMOTE)
_WARNING = int(Status.WARNING)
_FOLLOWING_ERROR = int(Status.FOLLOWING_ERROR)
_DRIVE_FOLLOWS_COMMAND = int(Status.DRIVE_FOLLOWS_COMMAND)
_TARGET_REACHED = int(Status.TARGET_REACHED)


_EMCY_INFO_MAX_RAD = (2**31 - 1) * 1e-6    # EMCY_Info bits 0..31: a signed value in urad


def _urad(value_rad: float) -> int:
    return int(round(value_rad * 1e6)) & 0xFFFFFFFF


class CspAxis:
    """The cyclic-synchronous-position behaviour of one axis, whatever the wire (the FD
    ``DriveNode`` and ``canbus.canopen.drive.CanopenDrive``): statusword, errors and their
    EMCY bookkeeping, the per-SYNC checks (step 3 of the module docstring) and servo step (step 5).

    The class using it provides ``config``, ``machine``, ``servo``, ``target_rad``,
    ``_target_prev_rad``, ``_warning``, ``_fe_count``, ``_jump_max_rad``, ``_quick_stop_rad_s2``,
    ``_active_errors``, ``_model_s`` and ``_emcy(code, register, info)`` (its wire format).
    """

    __slots__ = ()

    def statusword(self) -> int:
        """Statusword (object 0x6041) of the present state, as sent at the last SYNC."""
        state = self.machine.state
        word = _STATE_WORD[state] | _REMOTE
        if self._warning:
            word |= _WARNING
        if self._fe_count:
            word |= _FOLLOWING_ERROR
        if state is OPERATION_ENABLED:
            word |= _DRIVE_FOLLOWS_COMMAND
            if abs(self.target_rad - self.servo.position_rad) <= self.config.target_window_rad:
                word |= _TARGET_REACHED
        elif state is QUICK_STOP_ACTIVE and self.servo.stationary:
            word |= _TARGET_REACHED
        return word

    # -- errors ------------------------------------------------------------
    def _raise(self, code: int, value_rad: float = 0.0, counter: int = 0) -> None:
        if code in self._active_errors:
            return
        self._active_errors.add(code)
        self._emcy(code, _REGISTER[code], _urad(value_rad) | (counter & 0xFF) << 32)

    def _clear(self, codes: Iterable[int]) -> None:
        cleared = self._active_errors.intersection(codes)
        if cleared:
            self._active_errors.difference_update(cleared)
            register = 0
            for code in self._active_errors:
                register |= _REGISTER[code]
            self._emcy(EMCY_NO_ERROR, register)

    def _fault(self, code: int, value_rad: float = 0.0, counter: int = 0) -> None:
        self._raise(code, value_rad, counter)
        self.machine.fault()

    def _apply_ctrl(self, ctrl: int) -> None:
        """Evaluate control bits ``ctrl`` (``canbus.ids.Ctrl``); a fault reset clears the faults' EMCYs."""
        before = self.machine.state
        after = self.machine.apply(ctrl)
        if before is FAULT and after is not before:
            self._clear((EMCY_FOLLOWING_ERROR, EMCY_POSITION_LIMIT, EMCY_VELOCITY_LIMIT))

    def _check(self, counter: int) -> None:
        if self.machine.state is not OPERATION_ENABLED:
            self._fe_count = 0
            return
        cfg = self.config
        target = self.target_rad
        if not cfg.position_min_rad <= target <= cfg.position_max_rad:
            self._fault(EMCY_POSITION_LIMIT, target, counter)
            return
        jump = target - self._target_prev_rad
        if abs(jump) > self._jump_max_rad:
            self._fault(EMCY_VELOCITY_LIMIT, jump, counter)
            return
        error = target - self.servo.position_rad
        self._fe_count = self._fe_count + 1 if abs(error) > cfg.following_error_window_rad else 0
        if self._fe_count >= cfg.following_error_cycles:
            self._fault(EMCY_FOLLOWING_ERROR, error, counter)

    def _step(self) -> None:
        state = self.machine.state
        servo = self.servo
        if state is OPERATION_ENABLED:
            target = self.target_rad
            servo.step(target, (target - self._target_prev_rad) / self.config.cycle_s)
            self._target_prev_rad = target
            return
        if state in BRAKING_STATES:
            servo.brake(self._quick_stop_rad_s2)
            if servo.stationary:
                self.machine.stopped()
        else:
            servo.hold()
        # Not following: the next enable starts from where the axis is.
        self._target_prev_rad = servo.position_rad

    def _free_run(self, now_s: float) -> None:
        """Brake on the drive's own clock while no SYNC arrives."""
        while self.machine.state in BRAKING_STATES and reached(now_s, self._model_s + self.config.cycle_s):
            self._model_s += self.config.cycle_s
            self._step()


class DriveNode(CspAxis, CanNode):
    """The emulated drive of ``joint`` (1..6); see the module docstring."""

    __slots__ = ("joint", "config", "_index", "_jump_max_rad", "_quick_stop_rad_s2", "_initial_position_rad",
                 "_sp_counter", "_noise", "_bias", "_freeze", "_report_lo_rad", "_report_hi_rad",
                 "missed_setpoints",
                 # state of the application (_reset_application)
                 "machine", "servo", "_rng", "_pending", "target_rad", "_target_prev_rad", "_warning", "_fe_count",
                 "_setpoint_due_s", "_sync_due_s", "_heartbeat_due_s", "_model_s", "_active_errors",
                 "_frozen_frame", "_last_feedback")

    def __init__(self, joint: int, codec: CellCodec, config: DriveConfig | None = None,
                 faults: Iterable[FaultSpec] = (), initial_position_rad: float = 0.0) -> None:
        cfg = config or DriveConfig()
        super().__init__(f"drive{joint}", ids.drive_node_id(joint), codec, faults, cfg.heartbeat_period_s)
        self.joint = joint
        self.config = cfg
        self._index = joint - 1          # of the joint's fields in JointSetpoints
        self._jump_max_rad = cfg.jump_max_rad
        self._quick_stop_rad_s2 = cfg.quick_stop_rad_s2
        self._initial_position_rad = initial_position_rad
        self._sp_counter = AliveCounter(max_delta=2)
        self._noise = tuple(f for f in self.faults if f.kind is FaultKind.NOISE)
        self._bias = tuple(f for f in self.faults if f.kind is FaultKind.BIAS)
        self._freeze = tuple(f for f in self.faults if f.kind is FaultKind.FREEZE)
        position = codec.message(f"DriveFeedback{joint}").get_signal_by_name(f"DF{joint}_ActualPos")
        self._report_lo_rad, self._report_hi_rad = position.minimum, position.maximum
        if not position.minimum <= initial_position_rad <= position.maximum:
            raise UserError(
                f"--initial-deg: joint {joint} at {math.degrees(initial_position_rad):g} deg is outside "
                f"{position.name}'s range [{math.degrees(position.minimum):g}, {math.degrees(position.maximum):g}] deg")
        for f in self._bias:
            if f.value + cfg.position_min_rad > position.maximum or f.value + cfg.position_max_rad < position.minimum:
                raise UserError(
                    f"--inject {f}: bias {f.value:g} rad puts joint {joint} outside {position.name}'s range "
                    f"[{position.minimum:.6f}, {position.maximum:.6f}] at every position within its limits "
                    f"[{cfg.position_min_rad:.6f}, {cfg.position_max_rad:.6f}]")
        self._handlers.update({
            ids.SYNC_ID: self._on_sync,
            ids.JOINT_SETPOINTS_ID: self._on_setpoints,
            ids.heartbeat_id(ids.CONTROLLER_NODE_ID): self._on_controller_heartbeat,
        })
        self.missed_setpoints = 0
        self._reset_application(0.0)

    # -- state -------------------------------------------------------------
    def _reset_application(self, now_s: float) -> None:
        cfg = self.config
        self.machine = Cia402Machine()
        self.servo = ServoModel(cfg.servo, cfg.cycle_s, self._initial_position_rad)
        self._rng = np.random.default_rng(cfg.seed + self.node_id)
        self._sp_counter.reset()
        self._pending: tuple[int, float, int] | None = None     # (counter, target, ctrl)
        self.target_rad = self._initial_position_rad
        self._target_prev_rad = self._initial_position_rad
        self._warning = False
        self._fe_count = 0
        # Watchdog deadlines as due_s times, set when the watched frame arrives.
        self._setpoint_due_s = due_s(now_s + cfg.setpoint_timeout_s)
        self._sync_due_s = due_s(now_s + cfg.sync_timeout_s)
        self._heartbeat_due_s = math.inf        # armed by the first controller heartbeat
        self._model_s = now_s
        self._active_errors: set[int] = set()
        self._frozen_frame: can.Message | None = None
        self._last_feedback: can.Message | None = None

    @property
    def state(self) -> Cia402State:
        """CiA 402 state."""
        return self.machine.state

    @property
    def position_rad(self) -> float:
        """True (model) position of the axis, without injected bias or noise."""
        return self.servo.position_rad

    # -- frames ------------------------------------------------------------
    def _frozen(self, now_s: float) -> bool:
        """Whether a ``freeze`` injection acts (callers test ``self._freeze`` first: usually empty)."""
        return any(f.active(now_s) for f in self._freeze)

    def _on_setpoints(self, frame: ReceivedFrame, now_s: float) -> None:
        if not self.nmt.operational or (self._freeze and self._frozen(now_s)):
            return
        setpoints = frame.setpoints(self.rejected)
        if setpoints is None:
            return
        rejection = self._sp_counter.check(setpoints.counter)
        if rejection is not None:
            self.rejected[rejection.reason] += 1
            return
        j = self._index
        self._pending = (setpoints.counter, setpoints.positions_rad[j], setpoints.ctrl[j])

    def _on_controller_heartbeat(self, frame: ReceivedFrame, now_s: float) -> None:
        if (self._freeze and self._frozen(now_s)) or frame.signals(self.rejected) is None:
            return
        self._heartbeat_due_s = due_s(now_s + self.config.heartbeat_timeout_s)
        self._clear((EMCY_HEARTBEAT_LOST,))

    def _on_sync(self, frame: ReceivedFrame, now_s: float) -> None:
        if not self.nmt.operational:
            return
        signals = frame.signals(self.rejected)
        if signals is None:
            return
        if self._freeze and self._frozen(now_s):
            if self._frozen_frame is None:
                self._frozen_frame = self._last_feedback
            if self._frozen_frame is not None:
                self._out.append(self._frozen_frame)
            return
        self._frozen_frame = None
        counter = signals["SYNC_Counter"]
        self._sync_due_s = due_s(now_s + self.config.sync_timeout_s)
        self._model_s = now_s
        if self._active_errors:     # usually none: no call at every SYNC
            self._clear((EMCY_SYNC_TIMEOUT,))
        self._latch(counter, now_s)
        self._check(counter)
        self._answer(counter, now_s)
        self._step()

    def _latch(self, counter: int, now_s: float) -> None:
        pending = self._pending
        self._pending = None
        if pending is None or pending[0] != counter:
            self._warning = True
            self.missed_setpoints += 1
            return
        _, self.target_rad, ctrl = pending
        self._warning = False
        self._setpoint_due_s = due_s(now_s + self.config.setpoint_timeout_s)
        if self._active_errors:
            self._clear((EMCY_RPDO_TIMEOUT,))
        self._apply_ctrl(ctrl)

    def _answer(self, counter: int, now_s: float) -> None:
        position = self.servo.position_rad
        reported = position
        for f in self._bias:
            if f.active(now_s):
                reported += f.value
        for f in self._noise:
            if f.active(now_s):
                reported += f.value * self._rng.standard_normal()
        if not self._report_lo_rad <= reported <= self._report_hi_rad:     # NaN too
            reported = self._report_out_of_range(reported, counter)
        self._last_feedback = self.codec.encode_drive_feedback(
            self.joint, reported, self.statusword(), counter, self.target_rad - position)
        self._out.append(self._last_feedback)

    def _report_out_of_range(self, reported_rad: float, counter: int) -> float:
        """Fault on a position the DriveFeedback field cannot carry; the field's limit to report instead."""
        hi = self._report_hi_rad
        saturated = hi if reported_rad > hi else self._report_lo_rad
        # EMCY_Info carries the unsaturated value where its 32 bits of urad can (injected noise can
        # make any float, inf and NaN included).
        info_rad = reported_rad if abs(reported_rad) <= _EMCY_INFO_MAX_RAD else saturated
        self._fault(EMCY_POSITION_LIMIT, info_rad, counter)
        return saturated

    # -- the lockstep runner's drive bank (canbus.nodes.bank) ----------------
    def bank_state(self) -> tuple | None:
        """The state the C drive bank takes over, or ``None`` when this drive is not in the
        steady state the bank covers: NMT operational, OPERATION_ENABLED, no fault injected, no
        active error, no setpoint waiting for its SYNC, a setpoint counter to continue from.

        ``((position, velocity, acceleration, target, previous target, following-error count,
        last SP_Counter, fault-reset level), earliest SYNC or setpoint deadline)``; the timers are
        the bank's while it runs.
        """
        if (self.faults or not self.nmt.operational or self.machine.state is not OPERATION_ENABLED
                or self._active_errors or self._pending is not None or self._sp_counter.last is None
                or self._sp_counter.max_delta != 2):
            return None
        servo = self.servo
        return ((servo.position_rad, servo.velocity_rad_s, servo.acceleration_rad_s2, self.target_rad,
                 self._target_prev_rad, self._fe_count, self._sp_counter.last, self.machine.fault_reset_level),
                min(self._sync_due_s, self._setpoint_due_s))

    @property
    def jump_max_rad(self) -> float:
        """Largest target step per cycle before a VELOCITY_LIMIT fault."""
        return self._jump_max_rad

    @property
    def heartbeat_due_s(self) -> float:
        """When the controller heartbeat watchdog fires (``inf`` until the first heartbeat)."""
        return self._heartbeat_due_s

    def take_bank_state(self, state: tuple, sync_s: float | None, feedback: can.Message | None) -> None:
        """Continue from the bank's ``state`` (``DriveBank.state``): ``sync_s`` is the time of the
        last SYNC the bank answered (``None``: none) with ``feedback``."""
        (position, velocity, acceleration, self.target_rad, self._target_prev_rad, self._fe_count,
         self._sp_counter.last, lost, self.machine.fault_reset_level, self._pending) = state
        servo = self.servo
        servo.position_rad, servo.velocity_rad_s, servo.acceleration_rad_s2 = position, velocity, acceleration
        self._sp_counter.lost += lost
        if sync_s is not None:
            cfg = self.config
            self._warning = False
            self._last_feedback = feedback
            self._model_s = sync_s
            self._sync_due_s = due_s(sync_s + cfg.sync_timeout_s)
            self._setpoint_due_s = due_s(sync_s + cfg.setpoint_timeout_s)

    # -- timers --------------------------------------------------------------
    def _tick(self, now_s: float) -> None:
        if self._freeze and self._frozen(now_s):
            return
        if self.machine.state is OPERATION_ENABLED and self.nmt.operational:
            if now_s >= self._sync_due_s:
                self._raise(EMCY_SYNC_TIMEOUT)
                self.machine.quick_stop()
            elif now_s >= self._setpoint_due_s:
                self._raise(EMCY_RPDO_TIMEOUT)
                self.machine.quick_stop()
        if now_s >= self._heartbeat_due_s:
            # The cause persists until heartbeats return: a fault reset does not stick.
            self._fault(EMCY_HEARTBEAT_LOST)
        if self.machine.state in BRAKING_STATES and now_s >= self._sync_due_s:
            self._free_run(now_s)

    def _left_operational(self, now_s: float) -> None:
        self.machine.quick_stop()
        self._sync_due_s = due_s(now_s + self.config.sync_timeout_s)
        self._model_s = now_s
