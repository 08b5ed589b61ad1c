"""The node clock of ``weldemu nodes --clock sync``: node time from the controller's SYNCs.

A lockstep controller ticks at the speed of the host, not of the wall clock.
Nodes serving it on a real bus keep its time by counting its SYNC frames:
every SYNC advances node time by one SYNC period and is the moment the node
process steps (``serve_on_bus`` in ``canbus.nodes.runner`` delivers the
frames received up to and including that SYNC). The same frames in the same
order then give the same node time at every step, however fast the host.

A dead controller sends no SYNC, and node time would stand still with every
watchdog armed. So once no SYNC has come for ``dead_master_s`` of wall time,
node time runs with the wall clock from the last SYNC's node time (the
watchdogs then fire as for a controller that died at that SYNC); a SYNC
afterwards again adds one period to where node time stands: it never goes
backwards. Before the first SYNC there is no master to lose: node time stays 0.
"""
from __future__ import annotations

import math

import can

from canbus.ids import SYNC_ID

DEFAULT_DEAD_MASTER_S = 4.0


class SyncClock:
    """Node time stepped by SYNC frames, with the dead-controller fallback (see the module docstring)."""

    __slots__ = ("period_s", "dead_master_s", "now_s", "_base_s", "_syncs", "_sync_wall_s", "_sync_now_s")

    def __init__(self, period_s: float, dead_master_s: float = DEFAULT_DEAD_MASTER_S) -> None:
        for name, value in (("period_s", period_s), ("dead_master_s", dead_master_s)):
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name}: must be finite and > 0, got {value}")
        self.period_s = period_s
        self.dead_master_s = dead_master_s
        self.now_s = 0.0
        # now_s = _base_s + _syncs * period_s: SYNC count x period exactly, until a fallback moves the base.
        self._base_s = 0.0
        self._syncs = 0
        self._sync_wall_s: float | None = None     # wall time of the last SYNC (None: none yet)
        self._sync_now_s = 0.0                     # node time of the last SYNC

    def step_time(self, msg: can.Message | None, wall_s: float) -> float | None:
        """The node time of a step due now that ``msg`` (``None``: nothing) was received at ``wall_s``,
        or ``None``: no step (``msg`` waits for the next SYNC)."""
        if msg is not None and msg.arbitration_id == SYNC_ID and not msg.is_extended_id:
            self._syncs += 1
            self.now_s = self._sync_now_s = self._base_s + self._syncs * self.period_s
            self._sync_wall_s = wall_s
            return self.now_s
        if self._sync_wall_s is None:
            return None
        silent_s = wall_s - self._sync_wall_s
        if silent_s < self.dead_master_s:
            return None
        self.now_s = self._base_s = max(self.now_s, self._sync_now_s + silent_s)
        self._syncs = 0
        return self.now_s
