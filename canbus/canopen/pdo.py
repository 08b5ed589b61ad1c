"""CiA 301 PDO processing of one node, read from its PDO objects (0x1400.., 0x1600.., 0x1800.., 0x1A00..).

Only synchronous PDOs move data so far (the cell's schedule: RPDOs, then SYNC):

* RPDO (transmission type 0..240): a frame with the COB-id of a valid RPDO
  is kept until the next SYNC, then its mapped objects are written in mapping
  order through the object store (its checks and hooks: a controlword goes
  to the CiA 402 machine). A frame shorter than its mapping, or a value the
  store refuses, is dropped (the EMCY 0x8210 of CiA 301 comes with EMCY).
  Types 254/255 (event-driven) are written on arrival.
* TPDO (transmission type 1..240): sent at every n-th SYNC, with the mapped
  objects' values at that SYNC after the RPDOs it applied. Types 0 and
  254/255 (sent on an application event or the event timer) are not sent yet.
* An RPDO's event timer (sub 5) is its deadline: ``received_s`` and
  ``monitored`` give the application what it checks (``canbus.canopen.drive``).
"""
from __future__ import annotations

import can

from canbus.canopen.dictionaries import COB_ID_INVALID
from canbus.canopen.sdo import ObjectStore, SdoAbort

_SYNCHRONOUS_MAX = 240
CAN_ID_MASK = 0x7FF
#: CiA 301 index ranges of the PDO communication and mapping parameters.
RPDO_COMM = (0x1400, 0x15FF)
TPDO_COMM = (0x1800, 0x19FF)
MAPPING_OFFSET = 0x200      # 0x1400 -> 0x1600, 0x1800 -> 0x1A00
RPDO_MAPPING = (RPDO_COMM[0] + MAPPING_OFFSET, RPDO_COMM[1] + MAPPING_OFFSET)
TPDO_MAPPING = (TPDO_COMM[0] + MAPPING_OFFSET, TPDO_COMM[1] + MAPPING_OFFSET)

Mapped = list[tuple[int, int, int]]     # (index, subindex, length in bytes)


class PdoEngine:
    """The PDOs of ``store``'s node (see the module docstring)."""

    def __init__(self, store: ObjectStore) -> None:
        self.store = store
        indices = [o.index for o in store.dictionary]
        self._rpdos = [i for i in indices if RPDO_COMM[0] <= i <= RPDO_COMM[1]]
        self._tpdos = [i for i in indices if TPDO_COMM[0] <= i <= TPDO_COMM[1]]
        self._pending: dict[int, bytes] = {}        # RPDO communication index -> data waiting for SYNC
        self.received_s: dict[int, float] = {}      # RPDO communication index -> time of its last frame
        self._syncs: dict[int, int] = {}            # TPDO communication index -> SYNCs since it was sent

    def reset(self) -> None:
        """Forget received data and SYNC counts (NMT state changes and resets)."""
        self._pending.clear()
        self._syncs.clear()
        self.received_s.clear()

    def _valid_id(self, comm_index: int) -> int | None:
        cob_id = int(self.store[comm_index, 1])
        return None if cob_id & COB_ID_INVALID else cob_id & CAN_ID_MASK

    def _mapped(self, comm_index: int) -> Mapped:
        map_index = comm_index + MAPPING_OFFSET
        entries = (int(self.store[map_index, s]) for s in range(1, int(self.store[map_index, 0]) + 1))
        return [(e >> 16, (e >> 8) & 0xFF, (e & 0xFF) // 8) for e in entries]

    def monitored(self) -> list[tuple[int, float]]:
        """The valid RPDOs with deadline monitoring (sub 5 != 0): (communication index, deadline s)."""
        return [(c, int(self.store[c, 5]) * 1e-3) for c in self._rpdos
                if self._valid_id(c) is not None and int(self.store[c, 5])]

    def waiting(self, comm_index: int) -> bool:
        """Whether synchronous RPDO ``comm_index`` has data for the next SYNC."""
        return comm_index in self._pending

    def receive(self, msg: can.Message, now_s: float) -> bool:
        """Take ``msg`` if it is one of the node's RPDOs; returns whether it was."""
        for comm_index in self._rpdos:
            if self._valid_id(comm_index) == msg.arbitration_id:
                self.received_s[comm_index] = now_s
                if int(self.store[comm_index, 2]) <= _SYNCHRONOUS_MAX:
                    self._pending[comm_index] = bytes(msg.data)
                else:
                    self._write(comm_index, bytes(msg.data))
                return True
        return False

    def _write(self, comm_index: int, data: bytes) -> None:
        mapped = self._mapped(comm_index)
        if len(data) < sum(size for _, _, size in mapped):
            return
        offset = 0
        for index, subindex, size in mapped:
            try:
                self.store.download(index, subindex, data[offset:offset + size])
            except SdoAbort:
                pass        # a refused value keeps the object's value
            offset += size

    def apply_received(self) -> None:
        """At a SYNC, first: write the RPDOs that waited for it."""
        for comm_index in sorted(self._pending):
            self._write(comm_index, self._pending[comm_index])
        self._pending.clear()

    def due_tpdos(self) -> list[can.Message]:
        """At a SYNC, after the application has run: the TPDOs due at this SYNC."""
        out = []
        for comm_index in self._tpdos:
            can_id = self._valid_id(comm_index)
            every = int(self.store[comm_index, 2])
            if can_id is None or not 1 <= every <= _SYNCHRONOUS_MAX:
                continue
            count = self._syncs.get(comm_index, 0) + 1
            if count < every:
                self._syncs[comm_index] = count
                continue
            self._syncs[comm_index] = 0
            data = b"".join(self.store.upload(index, subindex) for index, subindex, _ in self._mapped(comm_index))
            out.append(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        return out
