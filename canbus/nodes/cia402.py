"""CiA 402 device-control state machine of an emulated drive.

Driven by the 5-bit ``SP_Ctrl<n>`` field of JointSetpoints (``canbus.ids.Ctrl``:
bit0 switch on, bit1 enable voltage, bit2 quick stop (active low), bit3 enable
operation, bit4 fault reset = controlword bit 7, rising edge).

Commands are decoded from the bits in the CiA 402 priority order:
disable voltage (bit1 = 0) > quick stop (bit2 = 0) > shutdown (bit0 = 0) >
switch on (bit3 = 0) > enable operation. Transitions (CiA 402 numbering):

====================  =====================================  ======
from                  command / event                        to
====================  =====================================  ======
SWITCH_ON_DISABLED    shutdown                          (2)  READY_TO_SWITCH_ON
READY_TO_SWITCH_ON    switch on / enable operation      (3)  SWITCHED_ON
SWITCHED_ON           enable operation                  (4)  OPERATION_ENABLED
OPERATION_ENABLED     switch on (disable operation)     (5)  SWITCHED_ON
SWITCHED_ON           shutdown                          (6)  READY_TO_SWITCH_ON
READY/SWITCHED_ON     disable voltage or quick stop  (7,10)  SWITCH_ON_DISABLED
OPERATION_ENABLED     shutdown                          (8)  READY_TO_SWITCH_ON
OPERATION_ENABLED     disable voltage                   (9)  SWITCH_ON_DISABLED
OPERATION_ENABLED     quick stop / internal quick stop (11)  QUICK_STOP_ACTIVE
QUICK_STOP_ACTIVE     axis stopped, or disable voltage (12)  SWITCH_ON_DISABLED
any but FAULT         fault detected                   (13)  FAULT_REACTION_ACTIVE
FAULT_REACTION_ACTIVE axis stopped                     (14)  FAULT
FAULT                 fault reset rising edge          (15)  SWITCH_ON_DISABLED
====================  =====================================  ======

Decisions: one transition per evaluated controlword (so "enable operation"
sent to READY_TO_SWITCH_ON takes two SYNCs: 3 then 4); the quick-stop option
code is 2 (decelerate on the quick-stop ramp, then SWITCH_ON_DISABLED), so
transition 16 does not exist; NOT_READY_TO_SWITCH_ON (transition 1) is passed
at construction and never reported.
"""
from __future__ import annotations

import enum

from canbus.ids import Ctrl, Status


class Cia402State(enum.Enum):
    """Device-control states reported through the statusword."""

    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"

    # Members are singletons compared by identity, so the identity hash is
    # consistent; Enum's own __hash__ is a Python call in the per-SYNC dict
    # and set lookups.
    __hash__ = object.__hash__


class Command(enum.Enum):
    """CiA 402 device-control commands carried by the control bits."""

    DISABLE_VOLTAGE = "disable voltage"
    QUICK_STOP = "quick stop"
    SHUTDOWN = "shutdown"
    SWITCH_ON = "switch on"
    ENABLE_OPERATION = "enable operation"


# Speed (docs/run_speed.md): the per-SYNC code compares plain ints and module-level names, never
# IntFlag arithmetic (Python methods) or an enum member looked up on its class (the enum
# metaclass's attribute hook slows every lookup on the class).
SWITCH_ON_DISABLED = Cia402State.SWITCH_ON_DISABLED
READY_TO_SWITCH_ON = Cia402State.READY_TO_SWITCH_ON
SWITCHED_ON = Cia402State.SWITCHED_ON
OPERATION_ENABLED = Cia402State.OPERATION_ENABLED
QUICK_STOP_ACTIVE = Cia402State.QUICK_STOP_ACTIVE
FAULT_REACTION_ACTIVE = Cia402State.FAULT_REACTION_ACTIVE
FAULT = Cia402State.FAULT

#: Statusword state bits (0..6) per state, CiA 402 table "state coding".
#: Bit 4 (voltage enabled) is set while the power stage is energised;
#: bit 5 (quick stop, active low) is 1 in the three normal powered states.
STATE_BITS: dict[Cia402State, Status] = {
    SWITCH_ON_DISABLED: Status.SWITCH_ON_DISABLED,
    READY_TO_SWITCH_ON: Status.READY_TO_SWITCH_ON | Status.QUICK_STOP | Status.VOLTAGE_ENABLED,
    SWITCHED_ON: Status.READY_TO_SWITCH_ON | Status.SWITCHED_ON | Status.QUICK_STOP | Status.VOLTAGE_ENABLED,
    OPERATION_ENABLED: (Status.READY_TO_SWITCH_ON | Status.SWITCHED_ON | Status.OPERATION_ENABLED
                        | Status.QUICK_STOP | Status.VOLTAGE_ENABLED),
    QUICK_STOP_ACTIVE: (Status.READY_TO_SWITCH_ON | Status.SWITCHED_ON | Status.OPERATION_ENABLED
                        | Status.VOLTAGE_ENABLED),
    FAULT_REACTION_ACTIVE: (Status.READY_TO_SWITCH_ON | Status.SWITCHED_ON | Status.OPERATION_ENABLED
                            | Status.FAULT | Status.VOLTAGE_ENABLED),
    FAULT: Status.FAULT,
}

#: States in which the servo loop follows the target.
FOLLOWING_STATES = frozenset({OPERATION_ENABLED})
#: States in which the axis decelerates on the quick-stop ramp.
BRAKING_STATES = frozenset({QUICK_STOP_ACTIVE, FAULT_REACTION_ACTIVE})

_TRANSITIONS: dict[tuple[Cia402State, Command], Cia402State] = {
    (SWITCH_ON_DISABLED, Command.SHUTDOWN): READY_TO_SWITCH_ON,
    (READY_TO_SWITCH_ON, Command.SWITCH_ON): SWITCHED_ON,
    (READY_TO_SWITCH_ON, Command.ENABLE_OPERATION): SWITCHED_ON,
    (READY_TO_SWITCH_ON, Command.DISABLE_VOLTAGE): SWITCH_ON_DISABLED,
    (READY_TO_SWITCH_ON, Command.QUICK_STOP): SWITCH_ON_DISABLED,
    (SWITCHED_ON, Command.ENABLE_OPERATION): OPERATION_ENABLED,
    (SWITCHED_ON, Command.SHUTDOWN): READY_TO_SWITCH_ON,
    (SWITCHED_ON, Command.DISABLE_VOLTAGE): SWITCH_ON_DISABLED,
    (SWITCHED_ON, Command.QUICK_STOP): SWITCH_ON_DISABLED,
    (OPERATION_ENABLED, Command.SWITCH_ON): SWITCHED_ON,
    (OPERATION_ENABLED, Command.SHUTDOWN): READY_TO_SWITCH_ON,
    (OPERATION_ENABLED, Command.DISABLE_VOLTAGE): SWITCH_ON_DISABLED,
    (OPERATION_ENABLED, Command.QUICK_STOP): QUICK_STOP_ACTIVE,
    (QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE): SWITCH_ON_DISABLED,
}


_ENABLE_VOLTAGE = int(Ctrl.ENABLE_VOLTAGE)
_QUICK_STOP = int(Ctrl.QUICK_STOP)
_SWITCH_ON = int(Ctrl.SWITCH_ON)
_ENABLE_OPERATION = int(Ctrl.ENABLE_OPERATION)
_FAULT_RESET = int(Ctrl.FAULT_RESET)
_COMMAND_BITS = _SWITCH_ON | _ENABLE_VOLTAGE | _QUICK_STOP | _ENABLE_OPERATION


def decode_command(ctrl: int) -> Command:
    """The device-control command of SP_Ctrl bits ``ctrl`` (fault reset aside)."""
    if not ctrl & _ENABLE_VOLTAGE:
        return Command.DISABLE_VOLTAGE
    if not ctrl & _QUICK_STOP:
        return Command.QUICK_STOP
    if not ctrl & _SWITCH_ON:
        return Command.SHUTDOWN
    if not ctrl & _ENABLE_OPERATION:
        return Command.SWITCH_ON
    return Command.ENABLE_OPERATION


#: Per state, the state after each value of the command bits (SP_Ctrl & 0x0F):
#: one lookup per evaluated controlword.
_NEXT_STATE: dict[Cia402State, tuple[Cia402State, ...]] = {
    state: tuple(_TRANSITIONS.get((state, decode_command(bits)), state) for bits in range(_COMMAND_BITS + 1))
    for state in Cia402State}


class Cia402Machine:
    """The state and the level of the last fault-reset bit (``fault_reset_level``, for its edge)."""

    def __init__(self) -> None:
        self.state = SWITCH_ON_DISABLED
        self.fault_reset_level = False

    def reset(self) -> None:
        """Back to SWITCH_ON_DISABLED (NMT reset node)."""
        self.state = SWITCH_ON_DISABLED
        self.fault_reset_level = False

    def apply(self, ctrl: int) -> Cia402State:
        """Evaluate control bits ``ctrl``: at most one transition; returns the new state."""
        level = (ctrl & _FAULT_RESET) != 0
        rising = level and not self.fault_reset_level
        self.fault_reset_level = level
        state = self.state
        if state is FAULT:
            if rising:
                self.state = SWITCH_ON_DISABLED
        elif state is not FAULT_REACTION_ACTIVE:
            self.state = _NEXT_STATE[state][ctrl & _COMMAND_BITS]
        return self.state

    def quick_stop(self) -> None:
        """Internal quick stop (setpoint/SYNC timeout): 11 from OPERATION_ENABLED, else 7/10."""
        if self.state is OPERATION_ENABLED:
            self.state = QUICK_STOP_ACTIVE
        elif self.state in (READY_TO_SWITCH_ON, SWITCHED_ON):
            self.state = SWITCH_ON_DISABLED

    def fault(self) -> None:
        """A fault was detected (13): FAULT_REACTION_ACTIVE unless already faulted."""
        if self.state not in (FAULT, FAULT_REACTION_ACTIVE):
            self.state = FAULT_REACTION_ACTIVE

    def stopped(self) -> None:
        """The axis has come to rest: ends QUICK_STOP_ACTIVE (12) and FAULT_REACTION_ACTIVE (14)."""
        if self.state is QUICK_STOP_ACTIVE:
            self.state = SWITCH_ON_DISABLED
        elif self.state is FAULT_REACTION_ACTIVE:
            self.state = FAULT

    @property
    def state_bits(self) -> Status:
        """Statusword bits 0..6 of the current state."""
        return STATE_BITS[self.state]
