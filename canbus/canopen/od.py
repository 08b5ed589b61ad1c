"""CANopen object dictionaries as data (CiA 301 object model).

An ``ObjectDictionary`` is a tuple of ``OdObject`` (index, name, object type)
each holding its ``Entry`` sub-objects (subindex, data type, access, default,
range, PDO mappability). It is plain data, like a cantools database: the SDO
server (``canbus.canopen.sdo``) reads and checks values with it, and the EDS
(``canbus.canopen.eds``) is generated from it.
"""
from __future__ import annotations

import enum
import struct
from collections.abc import Iterator
from dataclasses import dataclass


class DataType(enum.IntEnum):
    """CiA 301 static data types (the index of their definition object)."""

    BOOLEAN = 0x0001
    INTEGER8 = 0x0002
    INTEGER16 = 0x0003
    INTEGER32 = 0x0004
    UNSIGNED8 = 0x0005
    UNSIGNED16 = 0x0006
    UNSIGNED32 = 0x0007
    VISIBLE_STRING = 0x0009

    @property
    def struct_format(self) -> str | None:
        """Little-endian ``struct`` format of a numeric type; ``None`` for strings."""
        return _FORMATS.get(self)

    @property
    def size_bytes(self) -> int | None:
        """Encoded size of a numeric type; ``None`` for strings (any length)."""
        fmt = self.struct_format
        return None if fmt is None else struct.calcsize(fmt)

    @property
    def limits(self) -> tuple[int, int] | None:
        """The range the type itself can carry (``None`` for strings)."""
        size = self.size_bytes
        if size is None:
            return None
        if self is DataType.BOOLEAN:
            return 0, 1
        bits = 8 * size
        if self in (DataType.INTEGER8, DataType.INTEGER16, DataType.INTEGER32):
            return -(1 << (bits - 1)), (1 << (bits - 1)) - 1
        return 0, (1 << bits) - 1


_FORMATS = {
    DataType.BOOLEAN: "<B", DataType.INTEGER8: "<b", DataType.INTEGER16: "<h", DataType.INTEGER32: "<i",
    DataType.UNSIGNED8: "<B", DataType.UNSIGNED16: "<H", DataType.UNSIGNED32: "<I",
}


class Access(enum.Enum):
    """CiA 306 AccessType."""

    RO = "ro"
    WO = "wo"
    RW = "rw"
    CONST = "const"

    @property
    def readable(self) -> bool:
        return self is not Access.WO

    @property
    def writable(self) -> bool:
        return self in (Access.RW, Access.WO)


class ObjectType(enum.IntEnum):
    """CiA 301 object codes (EDS ObjectType)."""

    VAR = 0x7
    ARRAY = 0x8
    RECORD = 0x9


Value = int | str


@dataclass(frozen=True)
class Entry:
    """One sub-object (the only one, subindex 0, of a VAR).

    ``low``/``high``: the accepted range (``None``: the data type's).
    ``node_id_relative``: the default is added to the node id (EDS
    ``$NODEID+...``; CiA 301 pre-defined connection set COB-ids).
    ``refused``: values inside the range that are reserved (no EDS keyword
    carries them; the SDO server refuses them as out of range).
    ``description`` carries units (EDS ``Description``).
    """

    subindex: int
    name: str
    data_type: DataType
    access: Access
    default: Value
    low: int | None = None
    high: int | None = None
    pdo_mappable: bool = False
    node_id_relative: bool = False
    refused: tuple[int, ...] = ()
    description: str = ""

    def __post_init__(self) -> None:
        limits = self.data_type.limits
        if limits is None:
            if not isinstance(self.default, str) or self.low is not None or self.high is not None:
                raise ValueError(f"{self.name}: a string entry has a str default and no range")
            return
        lo, hi = self.range
        if not limits[0] <= lo <= hi <= limits[1]:
            raise ValueError(f"{self.name}: range [{lo}, {hi}] outside {self.data_type.name} {limits}")
        if not self.node_id_relative and not lo <= int(self.default) <= hi:
            raise ValueError(f"{self.name}: default {self.default} outside [{lo}, {hi}]")

    @property
    def range(self) -> tuple[int, int]:
        """The accepted range of a numeric entry."""
        limits = self.data_type.limits
        assert limits is not None, f"{self.name}: a string has no range"
        return (limits[0] if self.low is None else self.low, limits[1] if self.high is None else self.high)

    def accepts(self, value: Value) -> bool:
        """Whether ``value`` is inside the range and not refused (strings: always)."""
        if self.data_type.limits is None:
            return True
        lo, hi = self.range
        return lo <= int(value) <= hi and int(value) not in self.refused

    def default_for(self, node_id: int) -> Value:
        """The value this entry starts with on node ``node_id``."""
        return int(self.default) + node_id if self.node_id_relative else self.default

    def encode(self, value: Value) -> bytes:
        """The value as it travels in an SDO or PDO (little-endian; strings as ASCII)."""
        fmt = self.data_type.struct_format
        return str(value).encode("ascii") if fmt is None else struct.pack(fmt, int(value))

    def decode(self, data: bytes) -> Value:
        """The inverse of ``encode``; ``data`` must have the type's size."""
        fmt = self.data_type.struct_format
        return data.decode("ascii") if fmt is None else struct.unpack(fmt, data)[0]


@dataclass(frozen=True)
class OdObject:
    """One object: a VAR has a single entry with subindex 0; ARRAY and RECORD start with sub 0."""

    index: int
    name: str
    object_type: ObjectType
    entries: tuple[Entry, ...]

    def __post_init__(self) -> None:
        subs = [e.subindex for e in self.entries]
        if self.object_type is ObjectType.VAR and subs != [0]:
            raise ValueError(f"0x{self.index:04X}: a VAR has exactly subindex 0")
        if self.object_type is not ObjectType.VAR:
            if not subs or subs[0] != 0 or subs != sorted(set(subs)):
                raise ValueError(f"0x{self.index:04X}: sub-indices must start at 0 and increase")
            if self.entries[0].data_type is not DataType.UNSIGNED8:
                raise ValueError(f"0x{self.index:04X}: sub 0 is UNSIGNED8 (CiA 301)")

    def entry(self, subindex: int) -> Entry | None:
        """The sub-object ``subindex``, or ``None``."""
        for e in self.entries:
            if e.subindex == subindex:
                return e
        return None


@dataclass(frozen=True)
class DeviceInfo:
    """The EDS [DeviceInfo] fields that are not implied by the objects."""

    vendor_name: str
    vendor_number: int
    product_name: str
    product_number: int
    revision_number: int
    baud_rates_kbit_s: tuple[int, ...]


@dataclass(frozen=True)
class ObjectDictionary:
    """A device's objects in index order, its device info, and free comment lines for the EDS."""

    file_name: str
    description: str
    device: DeviceInfo
    objects: tuple[OdObject, ...]
    comments: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        indices = [o.index for o in self.objects]
        if indices != sorted(set(indices)):
            raise ValueError(f"{self.file_name}: object indices must be unique and increasing")

    def __iter__(self) -> Iterator[OdObject]:
        return iter(self.objects)

    def object(self, index: int) -> OdObject | None:
        """Object ``index``, or ``None``."""
        for o in self.objects:
            if o.index == index:
                return o
        return None

    def entries(self) -> Iterator[tuple[int, Entry]]:
        """Every (index, entry) in index and subindex order."""
        for o in self.objects:
            for e in o.entries:
                yield o.index, e


def var(index: int, name: str, data_type: DataType, access: Access, default: Value, **kw: object) -> OdObject:
    """A VAR object."""
    return OdObject(index, name, ObjectType.VAR, (Entry(0, name, data_type, access, default, **kw),))


def compound(index: int, name: str, object_type: ObjectType, entries: list[Entry],
             sub0_access: Access = Access.RO, sub0_default: int | None = None, sub0_high: int | None = None
             ) -> OdObject:
    """An ARRAY or RECORD: sub 0 ("Highest sub-index supported" or, if writable, the number of
    entries in use) defaults to the highest subindex of ``entries``."""
    highest = entries[-1].subindex
    sub0 = Entry(0, "Highest sub-index supported" if sub0_access is Access.RO else "Number of entries",
                 DataType.UNSIGNED8, sub0_access, highest if sub0_default is None else sub0_default,
                 high=sub0_high if sub0_access is not Access.RO else None)
    return OdObject(index, name, object_type, (sub0, *entries))
