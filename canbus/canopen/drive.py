"""The CiA 402 objects of an emulated drive on CANopen, bound to the FD drive's state machine.

0x6040 controlword and 0x6041 statusword go through ``canbus.nodes.cia402.Cia402Machine``,
the one implementation of the device-control behaviour: a written controlword
(bits 0..3 and 7, ``ids.ctrl_from_controlword``) is evaluated at once, one
transition per write (SDO, or an RPDO at its SYNC), as the FD drive evaluates
one per SYNC; the statusword is the state coding of ``cia402.STATE_BITS`` with
bit 9 (remote). The bits that need the servo model (7 warning, 10 target
reached, 12, 13), and the servo itself, are not part of this object layer yet. 0x6061 shows 0x6060,
whose only accepted value is 8 (cyclic synchronous position).
"""
from __future__ import annotations

from canbus import ids
from canbus.canopen.dictionaries import drive_dictionary
from canbus.canopen.node import CanopenNode
from canbus.canopen.od import Value
from canbus.ids import Status
from canbus.nodes.cia402 import Cia402Machine
from canbus.nodes.drive import DriveConfig

_REMOTE = int(Status.REMOTE)


class CanopenDrive(CanopenNode):
    """The drive of ``joint`` (1..6, node id joint + 1) with its object dictionary."""

    def __init__(self, joint: int, config: DriveConfig | None = None) -> None:
        super().__init__(drive_dictionary(config), ids.drive_node_id(joint))
        self.joint = joint
        self.machine = Cia402Machine()
        self.store.writers[0x6040, 0] = self._controlword
        self.store.readers[0x6041, 0] = self.statusword
        self.store.readers[0x6061, 0] = lambda: self.store[0x6060, 0]

    def _controlword(self, value: Value) -> None:
        self.machine.apply(int(ids.ctrl_from_controlword(int(value))))

    def statusword(self) -> int:
        """0x6041: the state coding of the CiA 402 machine, remote (bit 9) always."""
        return int(self.machine.state_bits) | _REMOTE

    def _reset_application(self) -> None:
        self.machine.reset()
