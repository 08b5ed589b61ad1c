"""A scripted controller for exercising nodes in lockstep on the in-process bus.

``LockstepBench`` opens two bus objects on a private channel of the
in-process default bus (``canbus.lockstep``): the
controller side (``controller_bus``) and the nodes' side, stepped by a
``LockstepRunner``. A test or example queues controller frames with the
helpers (they fill counters and CRCs through the codec), then calls
``step()``: the nodes receive everything queued, are polled at the tick's
time ``tick * cycle_s``, and the frames they sent that tick are returned.
"""
from __future__ import annotations

import itertools
from collections.abc import Sequence

import can

from canbus import ids
from canbus.bus import LOCKSTEP_INTERFACE, open_bus
from canbus.codec import CellCodec
from canbus.crc import next_counter
from canbus.nodes.base import CanNode
from canbus.nodes.runner import LockstepRunner

_channels = itertools.count()


class LockstepBench:
    """Controller side + lockstep-stepped nodes; see the module docstring."""

    def __init__(self, codec: CellCodec, nodes: Sequence[CanNode], cycle_s: float = 0.001) -> None:
        self.codec = codec
        self.nodes = tuple(nodes)
        self.cycle_s = cycle_s
        channel = f"weldemu-bench-{next(_channels)}"
        self.controller_bus = open_bus(LOCKSTEP_INTERFACE, channel)
        # Unfiltered: the tests feed nodes malformed and foreign frames to exercise their own checks.
        self.runner = LockstepRunner(open_bus(LOCKSTEP_INTERFACE, channel), self.nodes, filtered=False)
        self.tick = 0
        self.arc_alive = 255

    @property
    def now_s(self) -> float:
        """Emulated time of the current tick (s)."""
        return self.tick * self.cycle_s

    def close(self) -> None:
        """Shut both bus objects down."""
        self.controller_bus.shutdown()
        self.runner.bus.shutdown()

    # -- controller frames -------------------------------------------------------
    def send(self, msg: can.Message) -> None:
        """Queue any frame (also malformed ones) for the nodes."""
        self.controller_bus.send(msg)

    def nmt(self, command: int, node_id: int = 0) -> None:
        """NMT command to ``node_id`` (0: all)."""
        self.send(self.codec.encode("NMT", {"NMT_Command": command, "NMT_NodeId": node_id}))

    def heartbeat(self, state: int = 5) -> None:
        """Controller heartbeat with NMT ``state`` (5 operational)."""
        self.send(self.codec.encode("Heartbeat_Controller", {"HB_State": state}))

    def setpoints(self, positions_rad: Sequence[float], ctrl: Sequence[int] | int, counter: int | None = None) -> None:
        """JointSetpoints; ``counter`` defaults to the tick number modulo 256."""
        ctrl6 = [int(ctrl)] * ids.JOINT_COUNT if isinstance(ctrl, int) else list(ctrl)
        self.send(self.codec.encode_joint_setpoints(positions_rad, ctrl6, self.tick % 256 if counter is None else counter))

    def sync(self, counter: int | None = None) -> None:
        """SYNC; ``counter`` defaults to the tick number modulo 256."""
        self.send(self.codec.encode("SYNC", {"SYNC_Counter": self.tick % 256 if counter is None else counter}))

    def arc_command(self, mode: int, current_a: float = 0.0, voltage_v: float = 0.0, wire_feed_m_min: float = 0.0,
                    crater_current_a: float = 0.0, crater_voltage_v: float = 0.0,
                    crater_wire_feed_m_min: float = 0.0, alive: int | None = None) -> None:
        """ArcCommand; the alive counter advances by one unless ``alive`` is given."""
        if alive is None:
            self.arc_alive = next_counter(self.arc_alive)
            alive = self.arc_alive
        self.send(self.codec.encode("ArcCommand", {
            "ArcCmd_Mode": mode, "ArcCmd_Alive": alive, "ArcCmd_Current": current_a,
            "ArcCmd_Voltage": voltage_v, "ArcCmd_WireFeed": wire_feed_m_min,
            "ArcCmd_CraterCurrent": crater_current_a, "ArcCmd_CraterVoltage": crater_voltage_v,
            "ArcCmd_CraterWireFeed": crater_wire_feed_m_min}))

    # -- stepping --------------------------------------------------------------
    def step(self) -> list[can.Message]:
        """Run one tick: nodes take the queued frames and are polled; returns what they sent."""
        self.runner.step(self.now_s)
        received = []
        while (msg := self.controller_bus.recv(timeout=0)) is not None:
            received.append(msg)
        self.tick += 1
        return received
