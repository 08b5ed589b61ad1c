"""EDS (CiA 306 electronic data sheet) generated from an object dictionary.

``python3 -m canbus.canopen.eds [DIR]`` writes ``weld_drive.eds`` and
``weld_wps.eds`` (default: the checkout's ``dbc/``, next to the DBC); a test
regenerates them and compares with the committed files. Installed from a
wheel or the sdist, the files are inside this package (setup.py copies them),
where ``eds_path`` finds them first.

Written: [FileInfo] (no creation time, so regenerating gives the same bytes),
[DeviceInfo], [DummyUsage] (no dummy mapping), [Comments], the three object
lists, and one section per object and sub-object with ParameterName,
ObjectType, DataType, AccessType, DefaultValue (``$NODEID+offset`` where the
default is relative to the node id), PDOMapping, and LowLimit/HighLimit where
the dictionary narrows the type's range. CiA 306 has no per-object description
keyword (Lely's dcfchk rejects ``Description``), so the entries' descriptions
(units, value meanings) are [Comments] lines ``0x6065: urad of q``.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from canbus.canopen.dictionaries import drive_dictionary, wps_dictionary
from canbus.canopen.od import DataType, Entry, ObjectDictionary, ObjectType

_PACKAGE_DIR = Path(__file__).resolve().parent
CHECKOUT_DBC_DIR = _PACKAGE_DIR.parent.parent / "dbc"
DRIVE_EDS = "weld_drive.eds"
WPS_EDS = "weld_wps.eds"


def dictionaries() -> dict[str, ObjectDictionary]:
    """File name -> dictionary, for every EDS this package ships."""
    return {d.file_name: d for d in (drive_dictionary(), wps_dictionary())}


def eds_path(name: str) -> Path:
    """The shipped EDS ``name``: inside the installed package, else the checkout's dbc/."""
    packaged = _PACKAGE_DIR / name
    return packaged if packaged.exists() else CHECKOUT_DBC_DIR / name


def _number(entry: Entry, value: int) -> str:
    if entry.data_type is DataType.UNSIGNED32:
        return f"0x{value:08X}"
    return str(value)


def _entry_lines(section: str, entry: Entry) -> list[str]:
    if entry.node_id_relative:
        default = f"$NODEID+0x{int(entry.default):X}"
    elif isinstance(entry.default, str):
        default = entry.default
    else:
        default = _number(entry, entry.default)
    lines = [f"[{section}]", f"ParameterName={entry.name}", f"ObjectType=0x{ObjectType.VAR:X}",
             f"DataType=0x{entry.data_type:04X}", f"AccessType={entry.access.value}", f"DefaultValue={default}",
             f"PDOMapping={int(entry.pdo_mappable)}"]
    if entry.low is not None:
        lines.append(f"LowLimit={_number(entry, entry.low)}")
    if entry.high is not None:
        lines.append(f"HighLimit={_number(entry, entry.high)}")
    return lines + [""]


def _object_list(section: str, indices: list[int]) -> list[str]:
    return ([f"[{section}]", f"SupportedObjects={len(indices)}"]
            + [f"{n}=0x{index:04X}" for n, index in enumerate(indices, 1)] + [""])


def eds_text(dictionary: ObjectDictionary) -> str:
    """The EDS of ``dictionary`` (CiA 306, INI syntax, CRLF-free)."""
    dev = dictionary.device
    indices = [o.index for o in dictionary]
    lines = ["[FileInfo]", f"FileName={dictionary.file_name}", "FileVersion=1", "FileRevision=0", "EDSVersion=4.0",
             f"Description={dictionary.description}", "CreatedBy=weldemu (python3 -m canbus.canopen.eds)", "",
             "[DeviceInfo]", f"VendorName={dev.vendor_name}", f"VendorNumber=0x{dev.vendor_number:08X}",
             f"ProductName={dev.product_name}", f"ProductNumber=0x{dev.product_number:08X}",
             f"RevisionNumber=0x{dev.revision_number:08X}", "OrderCode="]
    lines += [f"BaudRate_{rate}={int(rate in dev.baud_rates_kbit_s)}" for rate in (10, 20, 50, 125, 250, 500, 800, 1000)]
    lines += ["SimpleBootUpMaster=0", "SimpleBootUpSlave=1", "Granularity=8", "DynamicChannelsSupported=0",
              "GroupMessaging=0", f"NrOfRXPDO={sum(0x1400 <= i <= 0x15FF for i in indices)}",
              f"NrOfTXPDO={sum(0x1800 <= i <= 0x19FF for i in indices)}", "LSS_Supported=0", "",
              "[DummyUsage]"] + [f"Dummy{n:04d}=0" for n in range(1, 8)] + [""]
    comments = list(dictionary.comments) + [
        f"0x{index:04X}{'' if len(dictionary.object(index).entries) == 1 else f' sub {e.subindex}'}: {e.description}"
        for index, e in dictionary.entries() if e.description]
    lines += ["[Comments]", f"Lines={len(comments)}"]
    lines += [f"Line{n}={text}" for n, text in enumerate(comments, 1)] + [""]
    mandatory = [i for i in indices if i in (0x1000, 0x1001, 0x1018)]
    manufacturer = [i for i in indices if 0x2000 <= i <= 0x5FFF]
    optional = [i for i in indices if i not in mandatory and i not in manufacturer]
    lines += (_object_list("MandatoryObjects", mandatory) + _object_list("OptionalObjects", optional)
              + _object_list("ManufacturerObjects", manufacturer))
    for obj in dictionary:
        section = f"{obj.index:04X}"
        if obj.object_type is ObjectType.VAR:
            lines += _entry_lines(section, obj.entries[0])
            continue
        lines += [f"[{section}]", f"ParameterName={obj.name}", f"ObjectType=0x{obj.object_type:X}",
                  f"SubNumber=0x{len(obj.entries):X}", ""]
        for entry in obj.entries:
            lines += _entry_lines(f"{section}sub{entry.subindex:X}", entry)
    return "\n".join(lines)


def write_eds(directory: Path) -> list[Path]:
    """Write every shipped EDS into ``directory``; returns the paths."""
    written = []
    for name, dictionary in dictionaries().items():
        path = directory / name
        path.write_text(eds_text(dictionary))
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python3 -m canbus.canopen.eds", description=__doc__.splitlines()[0])
    parser.add_argument("directory", nargs="?", type=Path, default=CHECKOUT_DBC_DIR,
                        help="where to write the EDS files (default: the checkout's dbc/)")
    args = parser.parse_args(argv)
    for path in write_eds(args.directory):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
