"""The shipped EDS files: generated from the dictionaries, accepted by the canopen library and Lely's dcfchk,
with the data types and access of CiA 301/402."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import canopen
import pytest

from canbus.canopen.eds import DRIVE_EDS, WPS_EDS, dictionaries, eds_text, main

REPO = Path(__file__).resolve().parent.parent
EDS_FILES = {DRIVE_EDS: 2, WPS_EDS: 8}      # file -> a node id it serves

# CiA 301 / CiA 402 data types (index of the type) and access of the objects the issue lists.
U8, U16, U32, I8, I16, I32, STRING = 0x5, 0x6, 0x7, 0x2, 0x3, 0x4, 0x9
COMMUNICATION = {
    (0x1000, 0): (U32, "ro"), (0x1001, 0): (U8, "ro"), (0x1005, 0): (U32, "rw"), (0x1006, 0): (U32, "rw"),
    (0x1008, 0): (STRING, "const"), (0x1014, 0): (U32, "ro"), (0x1016, 1): (U32, "rw"), (0x1017, 0): (U16, "rw"),
    (0x1018, 1): (U32, "ro"), (0x1018, 2): (U32, "ro"), (0x1018, 3): (U32, "ro"), (0x1018, 4): (U32, "ro"),
    (0x1019, 0): (U8, "rw"),
    **{(index, 1): (U32, "rw") for index in (0x1400, 0x1401, 0x1800, 0x1801)},
    **{(index, 2): (U8, "rw") for index in (0x1400, 0x1401, 0x1800, 0x1801)},
    **{(index, sub): (U32, "rw") for index in (0x1600, 0x1601, 0x1A00, 0x1A01) for sub in range(1, 9)},
    **{(index, 0): (U8, "rw") for index in (0x1600, 0x1601, 0x1A00, 0x1A01)},
}
DRIVE = {
    (0x603F, 0): (U16, "ro"), (0x6040, 0): (U16, "rw"), (0x6041, 0): (U16, "ro"), (0x605A, 0): (I16, "rw"),
    (0x6060, 0): (I8, "rw"), (0x6061, 0): (I8, "ro"), (0x6064, 0): (I32, "ro"), (0x6065, 0): (U32, "rw"),
    (0x6066, 0): (U16, "rw"), (0x606C, 0): (I32, "ro"), (0x607A, 0): (I32, "rw"), (0x607D, 1): (I32, "rw"),
    (0x607D, 2): (I32, "rw"), (0x6085, 0): (U32, "rw"), (0x60C2, 1): (U8, "rw"), (0x60C2, 2): (I8, "rw"),
    (0x60F4, 0): (I32, "ro"), (0x6502, 0): (U32, "ro"),
}


@pytest.mark.parametrize("name", sorted(EDS_FILES))
def test_regenerating_gives_the_committed_file(name):
    assert eds_text(dictionaries()[name]) == (REPO / "dbc" / name).read_text(), \
        "run python3 -m canbus.canopen.eds"


def test_the_module_writes_both_files(tmp_path, capsys):
    assert main([str(tmp_path)]) == 0
    for name in EDS_FILES:
        assert (tmp_path / name).read_text() == (REPO / "dbc" / name).read_text()


def _variable(od: canopen.ObjectDictionary, index: int, sub: int):
    obj = od[index]
    return obj if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[sub]


@pytest.mark.parametrize("name, expected", [(DRIVE_EDS, {**COMMUNICATION, **DRIVE}), (WPS_EDS, COMMUNICATION)])
def test_canopen_imports_the_eds_with_the_standard_types_and_access(name, expected):
    od = canopen.import_od(str(REPO / "dbc" / name), EDS_FILES[name])
    for (index, sub), (data_type, access) in expected.items():
        var = _variable(od, index, sub)
        assert (var.data_type, var.access_type) == (data_type, access), f"0x{index:04X} sub {sub}"


def test_drive_eds_values_the_standard_fixes():
    od = canopen.import_od(str(REPO / "dbc" / DRIVE_EDS), 5)
    assert od[0x1000].default == 0x00020192
    assert od[0x1005].default == 0x80
    assert od[0x1014].default == 0x85 and od[0x1014].relative
    assert od[0x1400][1].default == 0x205 and od[0x1800][1].default == 0x185
    assert od[0x1401][1].default & 0x80000000 and od[0x1801][1].default == 0x80000285   # off by default
    assert (od[0x6060].min, od[0x6060].max, od[0x6060].default) == (8, 8, 8)
    for index in (0x6040, 0x6041, 0x6064, 0x607A, 0x606C, 0x60F4):
        assert od[index].pdo_mappable
    assert not od[0x6065].pdo_mappable


def test_every_pdo_mapping_names_a_mappable_object_of_its_length():
    for name, node_id in EDS_FILES.items():
        od = canopen.import_od(str(REPO / "dbc" / name), node_id)
        for index in (0x1600, 0x1601, 0x1A00, 0x1A01):
            count = od[index][0].default
            for sub in range(1, count + 1):
                value = od[index][sub].default
                mapped = _variable(od, value >> 16, (value >> 8) & 0xFF)
                assert mapped.pdo_mappable and len(mapped) == value & 0xFF, f"{name} 0x{index:04X} sub {sub}"
            assert sum(od[index][s].default & 0xFF for s in range(1, count + 1)) <= 64


@pytest.mark.parametrize("name", sorted(EDS_FILES))
def test_lely_dcfchk_accepts_the_eds(name):
    dcfchk = shutil.which("dcfchk")
    if dcfchk is None:
        pytest.skip("dcfchk not installed (pip install dcf-tools)")
    done = subprocess.run([dcfchk, "-n", str(EDS_FILES[name]), str(REPO / "dbc" / name)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0 and not done.stderr.strip(), done.stderr
