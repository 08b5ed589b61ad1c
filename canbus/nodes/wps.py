"""Emulated welding power source (WPS, node 8).

Frames: receives NMT, ArcCommand (0x181), sends WpsStatus (0x188), EMCY
(0x088), heartbeat (0x708). ArcCommand is *fresh* when it passes the codec
checks (length, CRC, ranges) and its alive counter advances
(``AliveCounter(max_delta=2)``); anything else is counted in ``rejected``.
A repeated counter is dropped; a jump is dropped and the counter
resynchronises on it, so a foreign frame costs the controller at most its
next frame. An OFF that passes the codec checks is obeyed whatever its
counter (a fail-safe receiver never refuses the safe state), but only a fresh
one feeds the watchdog or acknowledges a fault.

Sequence (``poll``; durations from the entry into the state; ``M`` the mode
of the newest fresh ArcCommand, or of a later OFF):

==========  =================================================  ==========
state       condition                                          next
==========  =================================================  ==========
IDLE        M is GAS or ARC_ON (gas on)                        PREFLOW
PREFLOW     M is ARC_ON and gas on for ``preflow_s``           IGNITION
PREFLOW     M is OFF, WIRE_INCH or WIRE_RETRACT                IDLE
IGNITION    current has flowed for ``arc_detect_s``            WELD
IGNITION    no arc after ``ignition_timeout_s``                FAULT IGNITION_FAILED
IGNITION    M is not ARC_ON (aborted, no arc)                  POSTFLOW
WELD        M is CRATER                                        CRATER
CRATER      M is ARC_ON                                        WELD
WELD/CRATER M is anything else                                 BURNBACK
BURNBACK    after ``burnback_s``, wire free                    POSTFLOW
BURNBACK    after ``burnback_s``, wire stuck                   FAULT WIRE_STICK
POSTFLOW    M is ARC_ON (gas already flowing; after an arc     IGNITION
            loss only once ARC_ON was released)
POSTFLOW    after ``postflow_s``                               IDLE
FAULT       fresh M = OFF received >= ``fault_hold_s`` after   IDLE
            the fault (the acknowledgement)
any         no fresh ArcCommand for ``watchdog_timeout_s``     FAULT WATCHDOG
any w/ gas  gas fault injected                                 FAULT GAS_FAULT
WELD/CRATER arc loss injected (Wps_Fault ARC_LOST, EMCY)      POSTFLOW
==========  =================================================  ==========

Outputs: current, voltage and wire feed follow their targets with first-order
lags (``*_time_constant_s``, exact discretisation ``1 - exp(-dt/tau)``);
when the arc goes out (BURNBACK ends, FAULT, leaving OPERATIONAL) current and
voltage drop to 0 at once. Targets: IGNITION and WELD the ArcCommand weld
setpoints, CRATER the crater setpoints, BURNBACK the last arc's current and
voltage with the wire stopped, a failing ignition the open-circuit voltage
and no current, WIRE_INCH/WIRE_RETRACT in IDLE +/- ArcCmd_WireFeed. Reported
values add seeded Gaussian noise while non-zero (deterministic per seed).

The watchdog is armed by the first fresh ArcCommand and trips at the first
``poll`` with ``now - t_fresh >= watchdog_timeout_s`` (within 1 ns): with
commands stopping after tick k of a 1 ms lockstep loop and the default 20 ms,
the arc is off in the status of tick k + 20.

WpsStatus goes out at every change of state, fault, arc, wire stick or gas
valve, and otherwise ``status_period_s`` after the previous one (OPERATIONAL
only). Faults send EMCY (IGNITION_FAILED 0xFF10, ARC_LOST 0xFF11, WIRE_STICK
0xFF12, GAS_FAULT 0xFF13, ARC_WATCHDOG 0xFF14; EMCY_Info = the state left),
and the acknowledgement an EMCY NO_ERROR. Leaving OPERATIONAL switches
everything off and returns to IDLE.
"""
from __future__ import annotations

import enum
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from canbus import ids
from canbus.ids import ArcMode
from canbus.codec import CellCodec
from canbus.crc import AliveCounter, next_counter
from canbus.nodes.base import ERR_COMMUNICATION, ERR_CURRENT, ERR_GENERIC, ERR_MANUFACTURER, CanNode, ReceivedFrame
from canbus.nodes.faults import WPS_NAME, FaultKind, FaultSpec
from canbus.nodes.nmt import due_s, reached


class WpsState(enum.IntEnum):
    """Wps_State values (DBC value table)."""

    IDLE = 0
    PREFLOW = 1
    IGNITION = 2
    WELD = 3
    CRATER = 4
    BURNBACK = 5
    POSTFLOW = 6
    FAULT = 7


class WpsFault(enum.IntEnum):
    """Wps_Fault values (DBC value table)."""

    NONE = 0
    IGNITION_FAILED = 1
    ARC_LOST = 2
    WIRE_STICK = 3
    GAS_FAULT = 4
    WATCHDOG = 5


# Speed (docs/run_speed.md): the per-poll code compares module-level names, never an enum member
# looked up on its class (the enum metaclass's attribute hook slows every lookup on the class).
_IDLE, _PREFLOW, _IGNITION, _WELD = WpsState.IDLE, WpsState.PREFLOW, WpsState.IGNITION, WpsState.WELD
_CRATER, _BURNBACK, _POSTFLOW, _FAULT = WpsState.CRATER, WpsState.BURNBACK, WpsState.POSTFLOW, WpsState.FAULT
_MODE_OFF, _MODE_GAS, _MODE_ARC_ON = ArcMode.OFF, ArcMode.GAS, ArcMode.ARC_ON
_MODE_CRATER, _MODE_WIRE_INCH, _MODE_WIRE_RETRACT = ArcMode.CRATER, ArcMode.WIRE_INCH, ArcMode.WIRE_RETRACT

EMCY_NO_ERROR = 0x0000
EMCY_CODES = {
    WpsFault.IGNITION_FAILED: 0xFF10,
    WpsFault.ARC_LOST: 0xFF11,
    WpsFault.WIRE_STICK: 0xFF12,
    WpsFault.GAS_FAULT: 0xFF13,
    WpsFault.WATCHDOG: 0xFF14,
}
_REGISTER = {fault: ERR_GENERIC | ERR_MANUFACTURER for fault in EMCY_CODES}
_REGISTER[WpsFault.WATCHDOG] |= ERR_COMMUNICATION
_REGISTER[WpsFault.ARC_LOST] |= ERR_CURRENT

_GAS_STATES = frozenset({_PREFLOW, _IGNITION, _WELD, _CRATER, _BURNBACK, _POSTFLOW})
_ARC_STATES = frozenset({_WELD, _CRATER, _BURNBACK})
_MAX_TRANSITIONS_PER_POLL = 4


@dataclass(frozen=True)
class WpsConfig:
    """Parameters of the emulated power source (s, A, V, m/min)."""

    preflow_s: float = 0.3
    arc_detect_s: float = 0.016
    ignition_timeout_s: float = 2.0   # Hyundai default; above the controller's 1.5 s so the controller decides retries
    burnback_s: float = 0.4
    postflow_s: float = 0.5
    watchdog_timeout_s: float = 0.020
    status_period_s: float = 0.004
    fault_hold_s: float = 0.1
    current_time_constant_s: float = 0.005
    voltage_time_constant_s: float = 0.005
    wire_time_constant_s: float = 0.020
    current_noise_a: float = 1.0
    voltage_noise_v: float = 0.1
    open_circuit_voltage_v: float = 60.0
    heartbeat_period_s: float = 0.100
    seed: int = 0


class ArcCommand(NamedTuple):
    """The newest fresh ArcCommand (mode and setpoints).

    A named tuple: one is built for every fresh ArcCommand, several times
    cheaper than a frozen dataclass.
    """

    mode: ArcMode = ArcMode.OFF
    current_a: float = 0.0
    voltage_v: float = 0.0
    wire_feed_m_min: float = 0.0
    crater_current_a: float = 0.0
    crater_voltage_v: float = 0.0
    crater_wire_feed_m_min: float = 0.0


_LAG_GAINS_KEPT = 64      # step lengths remembered (a lockstep tick has about 15 float spellings of its period)


def _lag_gain(dt_s: float, tau_s: float) -> float | None:
    """The share of the gap to its target a first-order lag closes in ``dt_s`` (``None``: tau 0, at once)."""
    return None if tau_s <= 0 else 1.0 - math.exp(-dt_s / tau_s)


class WpsSequence:
    """The power source's behaviour, whatever the wire (the FD ``WpsNode`` and the CANopen node of
    ``canbus.canopen.wps``): the sequence, the watchdog, the outputs and the faults' EMCYs.

    The class using it provides ``config``, ``node_id``, ``_lag_gains``, room for the
    attributes ``_inject`` and ``_reset_sequence`` set, and ``_emcy(code, register, info)``
    (its wire format).
    """

    __slots__ = ()

    def _inject(self, faults: Iterable[FaultSpec]) -> None:
        """The sequence's injected faults (``FaultKind`` IGNITION_FAIL, ARC_LOSS, WIRE_STICK, GAS_FAULT)."""
        faults = tuple(faults)
        self._ignition_fail = tuple(f for f in faults if f.kind is FaultKind.IGNITION_FAIL)
        self._arc_loss = tuple(f for f in faults if f.kind is FaultKind.ARC_LOSS)
        self._wire_stick = tuple(f for f in faults if f.kind is FaultKind.WIRE_STICK)
        self._gas_fault = tuple(f for f in faults if f.kind is FaultKind.GAS_FAULT)
        self._injects_faults = bool(self._arc_loss or self._gas_fault)     # checked at every poll

    def _reset_sequence(self, now_s: float) -> None:
        """Power-on state of the sequence and the outputs."""
        self.state = _IDLE
        self.fault = WpsFault.NONE
        self.wire_stick = False
        self.command = ArcCommand()
        self.current_a = 0.0
        self.voltage_v = 0.0
        self.wire_feed_m_min = 0.0
        self.ignition_attempts = 0
        self._rng = np.random.default_rng(self.config.seed + self.node_id)
        self._fresh_s: float | None = None
        self._watchdog_due_s = math.inf     # due_s of the watchdog; armed by the first fresh command
        self._entered_s = now_s
        self._gas_on_s = now_s
        self._physics_s = now_s
        self._ignition_ok = True
        self._arc_current_a = 0.0
        self._arc_voltage_v = 0.0
        self._arc_losses_done = 0
        self._restrike_blocked = False
        self._stuck_ends = 0

    def _take_command(self, command: ArcCommand, now_s: float) -> None:
        """A fresh command: obeyed, and it feeds the watchdog."""
        self.command = command
        self._fresh_s = now_s
        self._watchdog_due_s = due_s(now_s + self.config.watchdog_timeout_s)

    def _switch_off(self, now_s: float) -> None:
        """Leaving OPERATIONAL: everything off, IDLE, the watchdog disarmed."""
        self.state = _IDLE
        self._entered_s = now_s
        self.current_a = self.voltage_v = self.wire_feed_m_min = 0.0
        self.command = ArcCommand()
        self._fresh_s = None
        self._watchdog_due_s = math.inf

    def _run_sequence(self, now_s: float) -> None:
        """The per-poll work in OPERATIONAL: watchdog, injected faults, sequence, outputs."""
        if now_s >= self._watchdog_due_s and self.state is not _FAULT:
            self._enter(_FAULT, now_s, WpsFault.WATCHDOG)
        if self._injects_faults and self.state is not _FAULT:
            self._injected_faults(now_s)
        for _ in range(_MAX_TRANSITIONS_PER_POLL):
            before = self.state
            self._step_sequence(now_s)
            if self.state is before:
                break
        self._update_outputs(now_s)

    @property
    def arc_established(self) -> bool:
        """Whether an arc burns (WELD, CRATER, BURNBACK)."""
        return self.state in _ARC_STATES

    @property
    def gas_valve_open(self) -> bool:
        """Whether the gas valve is open."""
        return self.state in _GAS_STATES

    # -- sequence --------------------------------------------------------------
    def _enter(self, state: WpsState, now_s: float, fault: WpsFault = WpsFault.NONE) -> None:
        left = self.state
        if state in _GAS_STATES and left not in _GAS_STATES:
            self._gas_on_s = now_s
        if left in (_WELD, _CRATER) and state is _BURNBACK:
            self._arc_current_a, self._arc_voltage_v = self._arc_targets(left)
        self.state = state
        self._entered_s = now_s
        if state is _FAULT:
            self.fault = fault
            self.wire_stick = fault is WpsFault.WIRE_STICK
            self._emcy(EMCY_CODES[fault], _REGISTER[fault], int(left))
        if state not in _ARC_STATES and state is not _IGNITION:
            self.current_a = 0.0      # the arc goes out at once
            self.voltage_v = 0.0
        if state is _IGNITION:
            self.fault = WpsFault.NONE
            self.ignition_attempts += 1
            self._ignition_ok = not self._ignition_fails(now_s)

    def _ignition_fails(self, now_s: float) -> bool:
        budget = sum(int(f.value) for f in self._ignition_fail if f.active(now_s))
        return self.ignition_attempts <= budget

    def _elapsed(self, now_s: float, duration_s: float) -> bool:
        return reached(now_s, self._entered_s + duration_s)

    def _step_sequence(self, now_s: float) -> None:
        cfg = self.config
        mode = self.command.mode
        s = self.state
        if s is _FAULT:
            acknowledged = (mode is _MODE_OFF and self._fresh_s is not None
                            and reached(self._fresh_s, self._entered_s + cfg.fault_hold_s))
            if acknowledged:
                self.fault = WpsFault.NONE
                self.wire_stick = False
                self._enter(_IDLE, now_s)
                self._emcy(EMCY_NO_ERROR, 0)
        elif s is _IDLE:
            if mode in (_MODE_GAS, _MODE_ARC_ON):
                self._enter(_PREFLOW, now_s)
        elif s is _PREFLOW:
            if mode in (_MODE_OFF, _MODE_WIRE_INCH, _MODE_WIRE_RETRACT):
                self._enter(_IDLE, now_s)
            elif mode is _MODE_ARC_ON and reached(now_s, self._gas_on_s + cfg.preflow_s):
                self._enter(_IGNITION, now_s)
        elif s is _IGNITION:
            if mode is not _MODE_ARC_ON:
                self._enter(_POSTFLOW, now_s)
            elif self._ignition_ok and self._elapsed(now_s, cfg.arc_detect_s):
                self._enter(_WELD, now_s)
            elif self._elapsed(now_s, cfg.ignition_timeout_s):
                self._enter(_FAULT, now_s, WpsFault.IGNITION_FAILED)
        elif s in (_WELD, _CRATER):
            if mode is _MODE_CRATER and s is _WELD:
                self._enter(_CRATER, now_s)
            elif mode is _MODE_ARC_ON and s is _CRATER:
                self._enter(_WELD, now_s)
            elif mode not in (_MODE_ARC_ON, _MODE_CRATER):
                self._enter(_BURNBACK, now_s)
        elif s is _BURNBACK:
            if self._elapsed(now_s, cfg.burnback_s):
                if self._wire_sticks(now_s):
                    self._enter(_FAULT, now_s, WpsFault.WIRE_STICK)
                else:
                    self._enter(_POSTFLOW, now_s)
        elif s is _POSTFLOW:
            if mode is not _MODE_ARC_ON:
                self._restrike_blocked = False
            if mode is _MODE_ARC_ON and not self._restrike_blocked:
                self._enter(_IGNITION, now_s)
            elif self._elapsed(now_s, cfg.postflow_s):
                self._enter(_IDLE, now_s)

    def _wire_sticks(self, now_s: float) -> bool:
        budget = sum(int(f.value) for f in self._wire_stick if f.active(now_s))
        if self._stuck_ends < budget:
            self._stuck_ends += 1
            return True
        return False

    def _injected_faults(self, now_s: float) -> None:
        if self.gas_valve_open and any(f.active(now_s) for f in self._gas_fault):
            self._enter(_FAULT, now_s, WpsFault.GAS_FAULT)
        elif self.state in (_WELD, _CRATER):
            due = [f for f in self._arc_loss if f.active(now_s) and (
                f.value is None or (self.state is _WELD and reached(now_s, self._entered_s + f.value)))]
            if len(due) > self._arc_losses_done:
                self._arc_losses_done += 1
                self._lose_arc(now_s)

    def _lose_arc(self, now_s: float) -> None:
        """The arc went out by itself: report it, keep the gas, wait for the controller.

        Not a latched FAULT: the controller's restart policy re-ignites from
        POSTFLOW, but only after it has released ARC_ON once (no re-strike
        behind its back).
        """
        left = self.state
        self._enter(_POSTFLOW, now_s)
        self.fault = WpsFault.ARC_LOST
        self._restrike_blocked = True
        self._emcy(EMCY_CODES[WpsFault.ARC_LOST], _REGISTER[WpsFault.ARC_LOST], int(left))

    # -- outputs ---------------------------------------------------------------
    def _arc_targets(self, state: WpsState) -> tuple[float, float]:
        cmd = self.command
        if state is _CRATER:
            return cmd.crater_current_a, cmd.crater_voltage_v
        return cmd.current_a, cmd.voltage_v

    def _targets(self) -> tuple[float, float, float]:
        """(current A, voltage V, wire feed m/min) the outputs move toward."""
        cmd = self.command
        s = self.state
        if s is _IGNITION:
            if self._ignition_ok:
                return cmd.current_a, cmd.voltage_v, cmd.wire_feed_m_min
            return 0.0, self.config.open_circuit_voltage_v, cmd.wire_feed_m_min
        if s is _WELD:
            return cmd.current_a, cmd.voltage_v, cmd.wire_feed_m_min
        if s is _CRATER:
            return cmd.crater_current_a, cmd.crater_voltage_v, cmd.crater_wire_feed_m_min
        if s is _BURNBACK:
            return self._arc_current_a, self._arc_voltage_v, 0.0
        if s is _IDLE and cmd.mode is _MODE_WIRE_INCH:
            return 0.0, 0.0, cmd.wire_feed_m_min
        if s is _IDLE and cmd.mode is _MODE_WIRE_RETRACT:
            return 0.0, 0.0, -cmd.wire_feed_m_min
        return 0.0, 0.0, 0.0

    def _update_outputs(self, now_s: float) -> None:
        dt = now_s - self._physics_s
        if 0.0 > dt:        # max(dt, 0.0) without the call
            dt = 0.0
        self._physics_s = now_s
        gains = self._lag_gains.get(dt)
        if gains is None:
            if len(self._lag_gains) >= _LAG_GAINS_KEPT:
                self._lag_gains.clear()
            cfg = self.config
            gains = self._lag_gains[dt] = tuple(_lag_gain(dt, tau) for tau in (
                cfg.current_time_constant_s, cfg.voltage_time_constant_s, cfg.wire_time_constant_s))
        current_gain, voltage_gain, wire_gain = gains
        current, voltage, wire = self._targets()
        self.current_a = current if current_gain is None else self.current_a + current_gain * (current - self.current_a)
        self.voltage_v = voltage if voltage_gain is None else self.voltage_v + voltage_gain * (voltage - self.voltage_v)
        self.wire_feed_m_min = (wire if wire_gain is None
                                else self.wire_feed_m_min + wire_gain * (wire - self.wire_feed_m_min))

    def _measured(self, value: float, noise: float, low: float, high: float) -> float:
        if value == 0.0:
            return 0.0
        return min(max(value + noise * self._rng.standard_normal(), low), high)


class WpsNode(WpsSequence, CanNode):
    """The emulated welding power source; see the module docstring."""

    __slots__ = ("config", "_alive", "_ignition_fail", "_arc_loss", "_wire_stick", "_gas_fault", "_injects_faults",
                 # state of the application (_reset_application)
                 "state", "fault", "wire_stick", "command", "current_a", "voltage_v", "wire_feed_m_min",
                 "ignition_attempts", "_rng", "_fresh_s", "_watchdog_due_s", "_entered_s", "_gas_on_s", "_physics_s",
                 "_ignition_ok", "_arc_current_a", "_arc_voltage_v", "_arc_losses_done", "_restrike_blocked",
                 "_stuck_ends", "_status_counter", "_status_due_s", "_reported", "_lag_gains")

    def __init__(self, codec: CellCodec, config: WpsConfig | None = None,
                 faults: Iterable[FaultSpec] = ()) -> None:
        cfg = config or WpsConfig()
        super().__init__(WPS_NAME, ids.WPS_NODE_ID, codec, faults, cfg.heartbeat_period_s)
        self.config = cfg
        self._alive = AliveCounter(max_delta=2)
        self._handlers[ids.ARC_COMMAND_ID] = self._on_arc_command
        self._inject(self.faults)
        self._lag_gains: dict[float, tuple[float | None, ...]] = {}     # step length s -> the three lags' gains
        self._reset_application(0.0)

    # -- state ---------------------------------------------------------------
    def _reset_application(self, now_s: float) -> None:
        self._reset_sequence(now_s)
        self._alive.reset()
        self._status_counter = 255      # the first frame carries 0
        self._status_due_s = -math.inf      # due_s of the next periodic WpsStatus; the first is due at once
        self._reported: tuple[int, ...] | None = None

    # -- frames ----------------------------------------------------------------
    def _on_arc_command(self, frame: ReceivedFrame, now_s: float) -> None:
        if not self.nmt.operational:
            return
        cmd = frame.arc_command(self.rejected)
        if cmd is None:
            return
        rejection = self._alive.check(int(cmd.alive))
        if rejection is not None:
            self.rejected[rejection.reason] += 1
            if int(cmd.mode) != _MODE_OFF:
                return
        command = ArcCommand(
            ArcMode(int(cmd.mode)), float(cmd.current_a), float(cmd.voltage_v), float(cmd.wire_feed_m_min),
            float(cmd.crater_current_a), float(cmd.crater_voltage_v), float(cmd.crater_wire_feed_m_min))
        if rejection is not None:     # an OFF is obeyed whatever its counter, but is not fresh
            self.command = command
            return
        self._take_command(command, now_s)

    def _send_status(self, now_s: float) -> None:
        # Compared as numbers (IntEnum and bool compare equal to their ints); converted when sent.
        state = self.state
        discrete = (state, self.fault, state in _ARC_STATES, self.wire_stick, state in _GAS_STATES)
        if discrete == self._reported and now_s < self._status_due_s:
            return
        self._reported = discrete
        self._status_due_s = due_s(now_s + self.config.status_period_s)
        self._status_counter = next_counter(self._status_counter)
        cfg = self.config
        self._out.append(self.codec.encode_wps_status(
            int(self.state), self._status_counter, int(self.arc_established), int(self.wire_stick),
            int(self.gas_valve_open), int(self.fault),
            self._measured(self.current_a, cfg.current_noise_a, 0.0, 1000.0),
            self._measured(self.voltage_v, cfg.voltage_noise_v, 0.0, 100.0),
            min(max(self.wire_feed_m_min, -30.0), 30.0)))

    # -- timers ----------------------------------------------------------------
    def _tick(self, now_s: float) -> None:
        if not self.nmt.operational:
            return
        self._run_sequence(now_s)
        self._send_status(now_s)

    def _left_operational(self, now_s: float) -> None:
        self._switch_off(now_s)
        self._reported = None
