"""One CANopen slave's communication (CiA 301): NMT, heartbeat producer, SDO server, PDOs.

Classic CAN frames (no FD: a classic CANopen master or drive must be able to
share the bus). The node interface is the FD nodes' one
(``canbus.nodes.base``): ``on_message(msg, now_s)``, ``poll(now_s) -> list``.

* NMT: ``canbus.nodes.nmt.NmtSlave`` (the FD nodes' state machine): boot-up
  message at the first poll, then PRE_OPERATIONAL; START / STOP /
  ENTER_PRE_OPERATIONAL; RESET_NODE restores every default (and resets the
  application, ``_reset_application``), RESET_COMMUNICATION those of
  0x1000..0x1FFF; both send the boot-up again.
* Heartbeat every 0x1017 ms on the grid of the boot-up; 0 = none. A new value
  applies from the next heartbeat.
* SDO in PRE_OPERATIONAL and OPERATIONAL (CiA 301: not in STOPPED); the
  response is sent at the next ``poll``.
* PDO mapping (0x1600.., 0x1A00..) is written only in PRE_OPERATIONAL (abort
  0x08000022); an entry must name an existing, PDO-mappable object with its
  own length (0x06020000 / 0x06040041); sub 0 = n needs the first n entries
  to fit 64 bits (0x06040042). The CAN id of a valid PDO (COB-id bit 31
  clear) changes only through an invalid one (0x06090030), as CiA 301 says;
  29-bit ids (bit 29) are refused (0x06090030).
* PDOs (``canbus.canopen.pdo``) only in OPERATIONAL; an RPDO maps writable,
  a TPDO readable objects (else 0x06040041).
* 0x1019 (SYNC counter overflow) changes only while 0x1006 is 0 (0x08000022, CiA 301).
"""
from __future__ import annotations

import struct
from collections.abc import Callable

import can

from canbus import ids
from canbus.canopen.dictionaries import COB_ID_INVALID, ERROR_HISTORY
from canbus.canopen.od import ObjectDictionary, Value
from canbus.canopen.pdo import CAN_ID_MASK, RPDO_COMM, RPDO_MAPPING, TPDO_COMM, TPDO_MAPPING, PdoEngine
from canbus.canopen.sdo import (ABORT_DEVICE_STATE, ABORT_NO_OBJECT, ABORT_NOT_MAPPABLE, ABORT_PDO_LENGTH,
                                ABORT_VALUE_RANGE, ObjectStore, SdoAbort, SdoServer)
from canbus.nodes.nmt import NmtCommand, NmtSlave, NmtState

_PDO_COMM = (RPDO_COMM, TPDO_COMM)
_PDO_MAPPING = (RPDO_MAPPING, TPDO_MAPPING)
_PDO_BITS_MAX = 64
_COB_ID_EXTENDED = 0x20000000       # CiA 301 COB-id bit 29: a 29-bit CAN id


def _in(index: int, ranges: tuple[tuple[int, int], ...]) -> bool:
    return any(lo <= index <= hi for lo, hi in ranges)


def _frame(can_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


class CanopenNode:
    """The CANopen slave ``node_id`` with ``dictionary`` (see the module docstring); the dictionary
    has the CiA 301 communication objects (0x1017 at least)."""

    def __init__(self, dictionary: ObjectDictionary, node_id: int, name: str | None = None) -> None:
        self.name = name or f"node{node_id}"
        self.node_id = node_id
        self.store = ObjectStore(dictionary, node_id)
        self.sdo = SdoServer(self.store)
        self.pdo = PdoEngine(self.store)
        # NmtSlave needs a period > 0; with 0x1017 = 0 its beats are dropped in poll.
        self.nmt = NmtSlave(node_id, self._heartbeat_period_s(self.store[0x1017, 0]) or 1.0)
        self._outbox: list[can.Message] = []
        self.error_register = 0         # 0x1001, as in the last EMCY
        self.errors: list[int] = []     # 0x1003 subs 1..: the error codes of the EMCYs sent, newest first
        for index, entry in dictionary.entries():
            key = (index, entry.subindex)
            if _in(index, _PDO_MAPPING):
                self.store.writers[key] = self._mapping_writer(index, entry.subindex)
            elif _in(index, _PDO_COMM) and entry.subindex == 1:
                self.store.writers[key] = self._cob_id_writer(index)
        self.store.readers[0x1001, 0] = lambda: self.error_register
        self.store.readers[0x1003, 0] = lambda: len(self.errors)
        self.store.writers[0x1003, 0] = lambda value: self.errors.clear()     # the range admits 0 only
        for sub in range(1, ERROR_HISTORY + 1):
            self.store.readers[0x1003, sub] = lambda i=sub - 1: self.errors[i] if i < len(self.errors) else 0
        self.store.writers[0x1017, 0] = self._set_heartbeat_period
        self.store.writers[0x1019, 0] = self._set_sync_counter_overflow

    # -- objects -----------------------------------------------------------
    @staticmethod
    def _heartbeat_period_s(period_ms: Value) -> float:
        return int(period_ms) / 1000.0

    def _set_heartbeat_period(self, period_ms: Value) -> None:
        if int(period_ms):
            self.nmt.heartbeat_period_s = self._heartbeat_period_s(period_ms)

    def _set_sync_counter_overflow(self, value: Value) -> None:
        if int(self.store[0x1006, 0]):
            raise SdoAbort(ABORT_DEVICE_STATE, "0x1019 changes only while 0x1006 is 0 (CiA 301)")

    def _mapping_writer(self, index: int, subindex: int) -> Callable[[Value], None]:
        def write(value: Value) -> None:
            if self.nmt.state is not NmtState.PRE_OPERATIONAL:
                raise SdoAbort(ABORT_DEVICE_STATE, f"0x{index:04X}: PDO mapping only in PRE_OPERATIONAL")
            if subindex == 0:
                bits = sum(int(self.store[index, s]) & 0xFF for s in range(1, int(value) + 1))
                if bits > _PDO_BITS_MAX:
                    raise SdoAbort(ABORT_PDO_LENGTH, f"0x{index:04X}: {bits} bits mapped")
            elif int(value):
                self._check_mappable(int(value), receive=RPDO_MAPPING[0] <= index <= RPDO_MAPPING[1])
        return write

    def _check_mappable(self, mapping: int, receive: bool) -> None:
        """An RPDO maps objects the PDO may write, a TPDO objects it may read."""
        index, subindex, bits = mapping >> 16, (mapping >> 8) & 0xFF, mapping & 0xFF
        try:
            entry = self.store.entry(index, subindex)
        except SdoAbort as abort:
            raise SdoAbort(ABORT_NO_OBJECT, f"mapping 0x{mapping:08X}") from abort
        access = entry.access.writable if receive else entry.access.readable
        if (not entry.pdo_mappable or not access or entry.data_type.size_bytes is None
                or bits != 8 * entry.data_type.size_bytes):
            raise SdoAbort(ABORT_NOT_MAPPABLE, f"mapping 0x{mapping:08X}: {entry.name}")

    def _cob_id_writer(self, index: int) -> Callable[[Value], None]:
        def write(value: Value) -> None:
            old = int(self.store[index, 1])
            new = int(value)
            if new & _COB_ID_EXTENDED:
                raise SdoAbort(ABORT_VALUE_RANGE, f"0x{index:04X}: 29-bit ids are not supported")
            if not old & COB_ID_INVALID and not new & COB_ID_INVALID and (old ^ new) & CAN_ID_MASK:
                raise SdoAbort(ABORT_VALUE_RANGE, f"0x{index:04X}: set bit 31 before changing the CAN id")
        return write

    def _reset_application(self) -> None:
        """NMT reset node: the device's own state (subclasses)."""

    # -- frames ------------------------------------------------------------
    def on_message(self, msg: can.Message, now_s: float) -> None:
        """Take one received frame (NMT, or an SDO request)."""
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            return
        if msg.arbitration_id == ids.NMT_ID and len(msg.data) == 2:
            self._on_nmt(msg.data[0], msg.data[1])
        elif msg.arbitration_id == self.sdo.rx_id:
            if self.nmt.state in (NmtState.PRE_OPERATIONAL, NmtState.OPERATIONAL):
                response = self.sdo.on_message(msg)
                if response is not None:
                    self._outbox.append(response)
        elif self.nmt.operational:
            # SYNC with or without its counter byte (0x1019 says which the producer sends)
            if msg.arbitration_id == int(self.store[0x1005, 0]) & CAN_ID_MASK and len(msg.data) <= 1:
                self._on_sync(now_s, msg.data[0] if msg.data else 0)
            else:
                self.pdo.receive(msg, now_s)

    def _on_sync(self, now_s: float, counter: int) -> None:
        """A SYNC in OPERATIONAL (``counter``: its counter byte, 0 without): the RPDOs that waited for
        it, then the TPDOs due (subclasses run their application in between)."""
        self.pdo.apply_received()
        self._outbox += self.pdo.due_tpdos()

    def _emcy(self, error_code: int, error_register: int, info: int = 0) -> None:
        """Queue an EMCY (CiA 301: code U16, error register 0x1001, 5 manufacturer bytes ``info``)
        on 0x1014's COB-id; sent only in PRE_OPERATIONAL and OPERATIONAL. An error (code != 0) is
        recorded in 0x1003 in any state."""
        self.error_register = error_register
        if error_code:
            self.errors = [error_code, *self.errors[:ERROR_HISTORY - 1]]
        if self.nmt.emcy_allowed:
            data = struct.pack("<HB", error_code, error_register) + (info & (1 << 40) - 1).to_bytes(5, "little")
            self._outbox.append(_frame(int(self.store[0x1014, 0]) & CAN_ID_MASK, data))

    def _left_operational(self) -> None:
        """NMT left OPERATIONAL: the application's safe state (subclasses)."""

    def _on_nmt(self, command: int, node_id: int) -> None:
        was_operational = self.nmt.operational
        done = self.nmt.command(command, node_id)
        if done is not None:
            self.pdo.reset()
        if done is NmtCommand.RESET_NODE:
            self.store.reset()
            self._reset_application()
        elif done is NmtCommand.RESET_COMMUNICATION:
            self.store.reset(0x1000, 0x1FFF)
        if done in (NmtCommand.RESET_NODE, NmtCommand.RESET_COMMUNICATION):
            self._outbox.clear()
            self.sdo = SdoServer(self.store)        # a transfer in progress ends with the reset
            self._set_heartbeat_period(self.store[0x1017, 0])
        if was_operational and not self.nmt.operational and done is not NmtCommand.RESET_NODE:
            self._left_operational()

    def poll(self, now_s: float) -> list[can.Message]:
        """The frames to send now: SDO responses, then the boot-up message or a due heartbeat."""
        out, self._outbox = self._outbox, []
        state = self.nmt.heartbeat(now_s)
        if state is NmtState.BOOTUP or (state is not None and int(self.store[0x1017, 0])):
            out.append(_frame(ids.heartbeat_id(self.node_id), bytes([int(state)])))
        return out
