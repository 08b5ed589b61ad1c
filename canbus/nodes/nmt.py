"""CANopen NMT slave of an emulated node: NMT state and heartbeat producer.

CiA 301 behaviour: after power-on or a reset the node sends its boot-up
message (heartbeat with state 0) at its first ``poll`` and enters
PRE_OPERATIONAL; NMT START enters OPERATIONAL, STOP enters STOPPED,
ENTER_PRE_OPERATIONAL goes back; RESET_NODE and RESET_COMMUNICATION restart
from the boot-up (the node resets its application on RESET_NODE). Heartbeats
follow every ``heartbeat_period_s`` after the boot-up, on the grid
``t_boot + k * period`` (no drift). PDOs are processed and sent only in
OPERATIONAL; EMCY is sent in PRE_OPERATIONAL and OPERATIONAL.
"""
from __future__ import annotations

import enum

#: Tolerance of time comparisons: tick times built as k * 0.001 in floating
#: point must not move a deadline by one tick.
TIME_EPS_S = 1e-9


def reached(now_s: float, deadline_s: float) -> bool:
    """Whether ``now_s`` is at or past ``deadline_s`` (within ``TIME_EPS_S``)."""
    return now_s >= deadline_s - TIME_EPS_S


def due_s(deadline_s: float) -> float:
    """The time from which ``deadline_s`` counts as reached: ``now_s >= due_s(d)`` is ``reached(now_s, d)``.

    For deadlines tested at every poll: computed once when they are set, they
    cost one comparison a poll.
    """
    return deadline_s - TIME_EPS_S


class NmtState(enum.IntEnum):
    """Heartbeat state byte (values of the DBC's HB_State table)."""

    BOOTUP = 0
    STOPPED = 4
    OPERATIONAL = 5
    PRE_OPERATIONAL = 127


class NmtCommand(enum.IntEnum):
    """NMT command specifiers (values of the DBC's NMT_Command table)."""

    START = 1
    STOP = 2
    ENTER_PRE_OPERATIONAL = 128
    RESET_NODE = 129
    RESET_COMMUNICATION = 130


_NEXT_STATE = {
    NmtCommand.START: NmtState.OPERATIONAL,
    NmtCommand.STOP: NmtState.STOPPED,
    NmtCommand.ENTER_PRE_OPERATIONAL: NmtState.PRE_OPERATIONAL,
    NmtCommand.RESET_NODE: NmtState.BOOTUP,
    NmtCommand.RESET_COMMUNICATION: NmtState.BOOTUP,
}


# Speed (docs/run_speed.md): the per-frame code compares module-level names, never an enum member
# looked up on its class (the enum metaclass's attribute hook slows every lookup on the class).
_BOOTUP = NmtState.BOOTUP
_OPERATIONAL = NmtState.OPERATIONAL
_PRE_OPERATIONAL = NmtState.PRE_OPERATIONAL


class NmtSlave:
    """NMT state of node ``node_id`` and the schedule of its heartbeats.

    ``operational`` (PDOs are processed and sent) and ``emcy_allowed`` (EMCY
    may be sent: PRE_OPERATIONAL or OPERATIONAL) are plain attributes kept
    with ``state``: nodes read them for every frame.
    """

    def __init__(self, node_id: int, heartbeat_period_s: float = 0.1) -> None:
        if not heartbeat_period_s > 0:
            raise ValueError(f"heartbeat_period_s: must be > 0, got {heartbeat_period_s}")
        self.node_id = node_id
        self.heartbeat_period_s = heartbeat_period_s
        self.state = NmtState.BOOTUP
        self._boot_s = 0.0
        self._beats = 0
        self._beat_due_s = 0.0      # due_s of the next heartbeat

    @property
    def state(self) -> NmtState:
        """NMT state."""
        return self._state

    @state.setter
    def state(self, state: NmtState) -> None:
        self._state = state
        self.operational = state is _OPERATIONAL
        self.emcy_allowed = state is _PRE_OPERATIONAL or state is _OPERATIONAL

    @property
    def beat_due_s(self) -> float:
        """When ``heartbeat`` next returns a state (0 before the boot-up message)."""
        return self._beat_due_s

    def command(self, command: int, node_id: int) -> NmtCommand | None:
        """Execute an NMT frame; returns the command if it addressed this node and is known.

        Commands are ignored before the boot-up message has been sent.
        """
        if node_id not in (0, self.node_id) or self._state is _BOOTUP:
            return None
        try:
            cmd = NmtCommand(command)
        except ValueError:
            return None
        self.state = _NEXT_STATE[cmd]
        return cmd

    def heartbeat(self, now_s: float) -> NmtState | None:
        """The state byte to send now (boot-up, or a due heartbeat), else ``None``."""
        if self._state is _BOOTUP:
            self.state = _PRE_OPERATIONAL
            self._boot_s = now_s
            self._beats = 0
            self._schedule_beat()
            return _BOOTUP
        if now_s >= self._beat_due_s:
            # After a stall, send one heartbeat and rejoin the grid (no burst).
            self._beats = int((now_s - self._boot_s + TIME_EPS_S) // self.heartbeat_period_s)
            self._schedule_beat()
            return self._state
        return None

    def _schedule_beat(self) -> None:
        self._beat_due_s = due_s(self._boot_s + (self._beats + 1) * self.heartbeat_period_s)
