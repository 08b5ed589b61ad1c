"""SDO server (CiA 301) of one node: ``can.Message`` in (0x600 + node id), ``can.Message`` out (0x580 + node id).

Expedited and segmented upload and download, with the toggle bit. Block
transfers are not supported (abort 0x05040001, as for any unknown command
specifier). Requests that are not 8-byte standard data frames are ignored (CiA
301 SDOs always have 8 bytes). A new initiate request ends a transfer in
progress; a client abort ends it silently.

``ObjectStore`` holds the node's live values and checks every access against
the dictionary. Objects whose value lives elsewhere (the statusword, in the
CiA 402 machine) have a ``readers`` entry; ``writers`` hooks act on a written
value after the checks and may refuse it by raising ``SdoAbort``.
"""
from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from canbus.canopen.od import Entry, ObjectDictionary, Value

SDO_RX_BASE = 0x600     # client -> server
SDO_TX_BASE = 0x580     # server -> client

ABORT_TOGGLE = 0x05030000
ABORT_COMMAND = 0x05040001
ABORT_WRITE_ONLY = 0x06010001
ABORT_READ_ONLY = 0x06010002
ABORT_NO_OBJECT = 0x06020000
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_LENGTH = 0x06070010
ABORT_NO_SUBINDEX = 0x06090011
ABORT_VALUE_RANGE = 0x06090030
ABORT_DEVICE_STATE = 0x08000022

Key = tuple[int, int]


class SdoAbort(Exception):
    """An SDO access refused with CiA 301 abort ``code``."""

    def __init__(self, code: int, reason: str = "") -> None:
        super().__init__(f"SDO abort 0x{code:08X}{': ' + reason if reason else ''}")
        self.code = code


class ObjectStore:
    """The live values of ``dictionary`` on node ``node_id`` (see the module docstring)."""

    def __init__(self, dictionary: ObjectDictionary, node_id: int) -> None:
        self.dictionary = dictionary
        self.node_id = node_id
        self._entries: dict[Key, Entry] = {(index, e.subindex): e for index, e in dictionary.entries()}
        self._indices = {o.index for o in dictionary}
        self.values: dict[Key, Value] = {}
        self.readers: dict[Key, Callable[[], Value]] = {}
        self.writers: dict[Key, Callable[[Value], None]] = {}
        self.reset()

    def reset(self, first_index: int = 0x0000, last_index: int = 0xFFFF) -> None:
        """Restore the defaults of the objects ``first_index..last_index`` (NMT resets)."""
        for key, entry in self._entries.items():
            if first_index <= key[0] <= last_index:
                self.values[key] = entry.default_for(self.node_id)

    def entry(self, index: int, subindex: int) -> Entry:
        """The entry, or ``SdoAbort`` 0x06020000 (no object) / 0x06090011 (no sub-index)."""
        entry = self._entries.get((index, subindex))
        if entry is None:
            raise SdoAbort(ABORT_NO_SUBINDEX if index in self._indices else ABORT_NO_OBJECT,
                           f"0x{index:04X} sub {subindex}")
        return entry

    def __getitem__(self, key: Key) -> Value:
        reader = self.readers.get(key)
        return reader() if reader is not None else self.values[key]

    def upload(self, index: int, subindex: int) -> bytes:
        """The encoded value, as an SDO upload returns it."""
        entry = self.entry(index, subindex)
        if not entry.access.readable:
            raise SdoAbort(ABORT_WRITE_ONLY, entry.name)
        return entry.encode(self[index, subindex])

    def writable_entry(self, index: int, subindex: int) -> Entry:
        """The entry if SDO may write it, else ``SdoAbort`` (checked before a segmented download starts)."""
        entry = self.entry(index, subindex)
        if not entry.access.writable:
            raise SdoAbort(ABORT_READ_ONLY, entry.name)
        return entry

    def download(self, index: int, subindex: int, data: bytes) -> None:
        """Write encoded ``data``: access, length, range, then the object's hook, then store."""
        entry = self.writable_entry(index, subindex)
        size = entry.data_type.size_bytes
        if size is not None and len(data) != size:
            raise SdoAbort(ABORT_LENGTH, f"{entry.name}: {len(data)} bytes, {entry.data_type.name} has {size}")
        try:
            value = entry.decode(data)
        except UnicodeDecodeError as exc:
            raise SdoAbort(ABORT_VALUE_RANGE, f"{entry.name}: not ASCII") from exc
        if not entry.accepts(value):
            raise SdoAbort(ABORT_VALUE_RANGE, f"{entry.name}: {value} outside {entry.range}")
        writer = self.writers.get((index, subindex))
        if writer is not None:
            writer(value)
        self.values[index, subindex] = value


@dataclass
class _Transfer:
    """A segmented transfer in progress: the data (upload) or what has arrived (download)."""

    data: bytearray = field(default_factory=bytearray)
    size: int | None = None       # download: the size the client indicated
    toggle: int = 0
    offset: int = 0               # upload: bytes already sent


def _frame(can_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


class SdoServer:
    """The SDO server of ``store``'s node (see the module docstring)."""

    def __init__(self, store: ObjectStore) -> None:
        self.store = store
        self.rx_id = SDO_RX_BASE + store.node_id
        self.tx_id = SDO_TX_BASE + store.node_id
        self._key: Key = (0, 0)             # multiplexer of the transfer in progress
        self._upload: _Transfer | None = None
        self._download: _Transfer | None = None

    def on_message(self, msg: can.Message) -> can.Message | None:
        """The response to request ``msg``, or ``None`` (not a request for this server, or a client abort)."""
        if (msg.arbitration_id != self.rx_id or msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame
                or len(msg.data) != 8):
            return None
        request = bytes(msg.data)
        try:
            response = self._respond(request)
        except SdoAbort as abort:
            self._upload = self._download = None
            index, subindex = self._key
            response = struct.pack("<BHBI", 0x80, index, subindex, abort.code)
        return None if response is None else _frame(self.tx_id, response)

    def _respond(self, request: bytes) -> bytes | None:
        command = request[0]
        ccs = command >> 5
        if ccs not in (0, 3, 4):    # all but segments and aborts carry the multiplexer (bytes 1..3)
            self._upload = self._download = None
            self._key = struct.unpack_from("<HB", request, 1)
        if ccs == 1:
            return self._initiate_download(command, request)
        if ccs == 0:
            return self._download_segment(command, request)
        if ccs == 2:
            return self._initiate_upload()
        if ccs == 3:
            return self._upload_segment(command)
        if ccs == 4:
            self._upload = self._download = None
            return None
        raise SdoAbort(ABORT_COMMAND, f"command specifier {ccs}")

    def _mux(self) -> bytes:
        return struct.pack("<HB", *self._key)

    def _initiate_download(self, command: int, request: bytes) -> bytes:
        index, subindex = self._key
        expedited, size_indicated = command & 0x02, command & 0x01
        if expedited:
            if size_indicated:
                data = request[4:8 - ((command >> 2) & 0x03)]
            else:   # unspecified length: a numeric value is the type's size
                data = request[4:4 + (self.store.entry(index, subindex).data_type.size_bytes or 4)]
            self.store.download(index, subindex, data)
        else:
            entry = self.store.writable_entry(index, subindex)
            size = struct.unpack_from("<I", request, 4)[0] if size_indicated else None
            if size is not None and entry.data_type.size_bytes not in (None, size):
                raise SdoAbort(ABORT_LENGTH, f"{entry.name}: {size} bytes indicated")
            self._download = _Transfer(size=size)
        return b"\x60" + self._mux() + bytes(4)

    def _download_segment(self, command: int, request: bytes) -> bytes:
        transfer = self._download
        if transfer is None:
            raise SdoAbort(ABORT_COMMAND, "download segment without a transfer")
        toggle = (command >> 4) & 0x01
        if toggle != transfer.toggle:
            raise SdoAbort(ABORT_TOGGLE)
        transfer.data += request[1:8 - ((command >> 1) & 0x07)]
        transfer.toggle ^= 1
        if command & 0x01:      # last segment
            self._download = None
            if transfer.size is not None and len(transfer.data) != transfer.size:
                raise SdoAbort(ABORT_LENGTH, f"{len(transfer.data)} bytes, {transfer.size} indicated")
            self.store.download(*self._key, bytes(transfer.data))
        return bytes([0x20 | toggle << 4]) + bytes(7)

    def _initiate_upload(self) -> bytes:
        data = self.store.upload(*self._key)
        if 1 <= len(data) <= 4:
            return bytes([0x43 | (4 - len(data)) << 2]) + self._mux() + data.ljust(4, b"\x00")
        self._upload = _Transfer(data=bytearray(data))
        return b"\x41" + self._mux() + struct.pack("<I", len(data))

    def _upload_segment(self, command: int) -> bytes:
        transfer = self._upload
        if transfer is None:
            raise SdoAbort(ABORT_COMMAND, "upload segment without a transfer")
        toggle = (command >> 4) & 0x01
        if toggle != transfer.toggle:
            raise SdoAbort(ABORT_TOGGLE)
        chunk = bytes(transfer.data[transfer.offset:transfer.offset + 7])
        transfer.offset += len(chunk)
        transfer.toggle ^= 1
        last = transfer.offset >= len(transfer.data)
        if last:
            self._upload = None
        return bytes([toggle << 4 | (7 - len(chunk)) << 1 | last]) + chunk.ljust(7, b"\x00")
