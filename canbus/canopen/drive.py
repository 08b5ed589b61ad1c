"""The emulated CiA 402 drive on CANopen: cyclic synchronous position on the FD drive's axis.

One behaviour, two wire formats: the state machine (``canbus.nodes.cia402.Cia402Machine``),
the servo model (``canbus.nodes.servo``) and the per-SYNC checks, statusword and
EMCY bookkeeping (``canbus.nodes.drive.CspAxis``) are the FD drive's; this class
maps them onto CiA 402 objects. Units: 1 increment = 1 urad of q.

* 0x6040 controlword: evaluated at the write (SDO, or RPDO1 at its SYNC), one
  transition per write; a fault reset (bit 7 rising) clears the faults' EMCYs.
* At each SYNC (OPERATIONAL): the RPDOs are written (0x6040, then 0x607A),
  the target ``T`` = 0x607A is taken and checked as in the FD drive
  (``CspAxis._check``: 0x607D limits -> fault EMCY 0x8612; a step above
  ``velocity_max * cycle`` -> fault 0x8400; |T - p| above 0x6065 for
  ``ceil(0x6066 / cycle)`` SYNCs in a row -> fault 0x8611), the TPDOs are sent
  with the values at that SYNC (0x6064 the position before the step), then the
  servo model steps one cycle. So a target sent before SYNC k shows in the
  position of the TPDO answering SYNC k+1, and an SDO read of 0x6064 between
  two SYNCs returns what the next TPDO will carry.
* The cycle is 0x60C2 (value * 10^index s); 0x6065, 0x6066, 0x607D, 0x6085 and
  0x60C2 apply from the next SYNC.
* 0x6064 position, 0x606C velocity of the model; 0x60F4 = T - p (CiA 402:
  position demand - position actual). 0x603F: the code of the newest active
  error (0 when none); 0x1001 the error register of the last EMCY.
* Software position limits: CiA 402 lets a drive limit the target; this drive
  faults instead (EMCY 0x8612, as the FD drive and issue #22 ask): a welding
  controller must not have its path silently cut.
* Watchdogs (checked by ``poll``): heartbeat consumer 0x1016 (armed by the
  consumed node's first heartbeat; none for its time -> fault, EMCY 0x8130,
  until heartbeats return); SYNC loss: 0x1006 != 0, OPERATION_ENABLED and no
  SYNC for ``SYNC_LOSS_PERIODS`` * 0x1006 -> EMCY 0x8100 and quick stop (EMCY
  0x0000 when SYNC returns). A braking axis without SYNC brakes on the drive's
  own clock after that time (with 0x1006 = 0: after ``SYNC_LOSS_PERIODS``
  interpolation periods), as the FD drive.
* RPDO deadline: an RPDO with an event timer (0x1400.. sub 5, ms; 0 = off,
  the default) that has been received once and not again within it, in
  OPERATION_ENABLED -> EMCY 0x8250 and quick stop (EMCY 0x0000 when it
  comes again); statusword bit 7 (warning) at a SYNC for which such an RPDO
  brought nothing.
* Leaving OPERATIONAL is an internal quick stop.
"""
from __future__ import annotations

import math
from dataclasses import replace

import can

from canbus import ids
from canbus.canopen.dictionaries import drive_dictionary
from canbus.canopen.node import CanopenNode
from canbus.canopen.od import Value
from canbus.nodes.cia402 import OPERATION_ENABLED, Cia402Machine, Cia402State
from canbus.nodes.drive import EMCY_HEARTBEAT_LOST, EMCY_RPDO_TIMEOUT, EMCY_SYNC_LOST, CspAxis, DriveConfig
from canbus.nodes.nmt import due_s
from canbus.nodes.servo import ServoModel

#: SYNC is lost after this many communication cycles without one (two missed SYNCs).
SYNC_LOSS_PERIODS = 3
_URAD = 1e-6
#: Objects that parameterise the axis, applied at the next SYNC.
_AXIS_PARAMETERS = ((0x6065, 0), (0x6066, 0), (0x607D, 1), (0x607D, 2), (0x6085, 0), (0x60C2, 1), (0x60C2, 2))


def _increments(value_rad: float) -> int:
    """The INTEGER32 increments (urad) of ``value_rad``, saturated."""
    return max(-2**31, min(2**31 - 1, round(value_rad / _URAD)))


class CanopenDrive(CspAxis, CanopenNode):
    """The drive of ``joint`` (1..6, node id joint + 1) with its object dictionary (see the module docstring)."""

    def __init__(self, joint: int, config: DriveConfig | None = None, initial_position_rad: float = 0.0) -> None:
        self._base_config = config or DriveConfig()
        super().__init__(drive_dictionary(self._base_config), ids.drive_node_id(joint), f"drive{joint}")
        self.joint = joint
        self._initial_position_rad = initial_position_rad
        store = self.store
        store.writers[0x6040, 0] = lambda value: self._apply_ctrl(int(ids.ctrl_from_controlword(int(value))))
        store.readers[0x6041, 0] = self.statusword
        store.readers[0x6061, 0] = lambda: store[0x6060, 0]
        store.readers[0x6064, 0] = lambda: _increments(self.servo.position_rad)
        store.readers[0x606C, 0] = lambda: _increments(self.servo.velocity_rad_s)
        store.readers[0x60F4, 0] = lambda: _increments(self.target_rad - self.servo.position_rad)
        store.readers[0x603F, 0] = self._error_code
        for key in _AXIS_PARAMETERS:
            store.writers[key] = self._parameter_written
        self._reset_application()

    # -- state -------------------------------------------------------------
    def _reset_application(self) -> None:
        self.machine = Cia402Machine()
        self._refresh_config()
        self.servo = ServoModel(self.config.servo, self.config.cycle_s, self._initial_position_rad)
        self.target_rad = self._target_prev_rad = self._initial_position_rad
        self._warning = False
        self._fe_count = 0
        self._active_errors: set[int] = set()
        self._newest_error = 0
        self._model_s = 0.0
        self._sync_due_s = math.inf          # armed by the first SYNC
        self._heartbeat_due_s = math.inf     # armed by the consumed node's first heartbeat

    @property
    def state(self) -> Cia402State:
        """CiA 402 state."""
        return self.machine.state

    def _parameter_written(self, value: Value) -> None:
        self._config_stale = True

    def _refresh_config(self) -> None:
        """The axis parameters of the objects (the FD drive's ``DriveConfig`` fields)."""
        s = self.store
        cycle_s = int(s[0x60C2, 1]) * 10.0 ** int(s[0x60C2, 2])
        self.config = cfg = replace(
            self._base_config, cycle_s=cycle_s,
            following_error_window_rad=int(s[0x6065, 0]) * _URAD,
            following_error_cycles=max(1, math.ceil(int(s[0x6066, 0]) * 1e-3 / cycle_s - 1e-9)),
            position_min_rad=int(s[0x607D, 1]) * _URAD, position_max_rad=int(s[0x607D, 2]) * _URAD,
            quick_stop_deceleration_rad_s2=int(s[0x6085, 0]) * _URAD)
        self._jump_max_rad = cfg.jump_max_rad
        self._quick_stop_rad_s2 = cfg.quick_stop_rad_s2
        self._config_stale = False

    def _error_code(self) -> int:
        return self._newest_error if self._active_errors else 0

    def _raise(self, code: int, value_rad: float = 0.0, counter: int = 0) -> None:
        if code not in self._active_errors:
            self._newest_error = code
        super()._raise(code, value_rad, counter)

    # -- SYNC --------------------------------------------------------------
    def _sync_loss_s(self) -> float:
        period_us = int(self.store[0x1006, 0])
        return SYNC_LOSS_PERIODS * (period_us * 1e-6 if period_us else self.config.cycle_s)

    def _on_sync(self, now_s: float, counter: int) -> None:
        # bit 7 (warning): a monitored RPDO brought nothing for this SYNC (the FD drive's missed setpoint)
        self._warning = any(not self.pdo.waiting(c) for c, _ in self.pdo.monitored())
        self.pdo.apply_received()
        if self._config_stale:
            self._refresh_config()
            self.servo.cycle_s = self.config.cycle_s
        self._model_s = now_s
        self._sync_due_s = due_s(now_s + self._sync_loss_s())
        if self._active_errors:
            self._clear((EMCY_SYNC_LOST,))
        self.target_rad = int(self.store[0x607A, 0]) * _URAD
        self._check(counter)
        self._outbox += self.pdo.due_tpdos()
        self._step()

    def _left_operational(self) -> None:
        self.machine.quick_stop()

    # -- frames and watchdogs ------------------------------------------------
    def on_message(self, msg: can.Message, now_s: float) -> None:
        consumer = int(self.store[0x1016, 1])
        node, time_ms = consumer >> 16 & 0xFF, consumer & 0xFFFF
        if (node and time_ms and msg.arbitration_id == ids.heartbeat_id(node) and len(msg.data) == 1
                and not msg.is_extended_id and not msg.is_remote_frame):
            self._heartbeat_due_s = due_s(now_s + time_ms * 1e-3)
            if self._active_errors:
                self._clear((EMCY_HEARTBEAT_LOST,))
            return
        super().on_message(msg, now_s)

    def _rpdo_overdue(self, now_s: float) -> bool:
        """A monitored RPDO, received once, has not come again within its deadline."""
        received = self.pdo.received_s
        return any(c in received and now_s >= due_s(received[c] + deadline_s) for c, deadline_s in self.pdo.monitored())

    def poll(self, now_s: float) -> list[can.Message]:
        if self.nmt.operational and self.machine.state is OPERATION_ENABLED:
            if int(self.store[0x1006, 0]) and now_s >= self._sync_due_s:
                self._raise(EMCY_SYNC_LOST)
                self.machine.quick_stop()
            elif self._rpdo_overdue(now_s):
                self._raise(EMCY_RPDO_TIMEOUT)
                self.machine.quick_stop()
        if EMCY_RPDO_TIMEOUT in self._active_errors and not self._rpdo_overdue(now_s):
            self._clear((EMCY_RPDO_TIMEOUT,))
        if now_s >= self._heartbeat_due_s:
            # The cause persists until heartbeats return: a fault reset does not stick.
            self._fault(EMCY_HEARTBEAT_LOST)
        if now_s >= self._sync_due_s:
            self._free_run(now_s)
        return super().poll(now_s)
