"""What pip installs from the sdist: the C extensions and the cell's DBC, which lives outside the packages."""
from __future__ import annotations

import os
import subprocess
import sys
import tarfile
import zipfile
from pathlib import Path

import cantools
import pytest

REPO = Path(__file__).resolve().parent.parent
DBC = REPO / "dbc" / "weld_cell.dbc"
EDS_FILES = [REPO / "dbc" / name for name in ("weld_drive.eds", "weld_wps.eds")]


def _run(command: list[str], cwd: Path) -> str:
    done = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


@pytest.fixture(scope="module")
def wheel_from_sdist(tmp_path_factory) -> Path:
    """The checkout's sdist (setuptools' PEP 517 ``build_sdist``), then the wheel pip builds from it."""
    tmp = tmp_path_factory.mktemp("packaging")
    code = f"from setuptools import build_meta; print(build_meta.build_sdist({str(tmp)!r}))"
    sdist = tmp / _run([sys.executable, "-c", code], REPO).strip().splitlines()[-1]
    with tarfile.open(sdist) as archive:
        (member,) = [m for m in archive.getmembers() if m.name.endswith("/dbc/weld_cell.dbc")]
        assert archive.extractfile(member).read() == DBC.read_bytes()
        for eds in EDS_FILES:
            (member,) = [m for m in archive.getmembers() if m.name.endswith(f"/dbc/{eds.name}")]
            assert archive.extractfile(member).read() == eds.read_bytes()
    _run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(tmp / "wheel"), str(sdist)], tmp)
    (wheel,) = (tmp / "wheel").glob("weldemu-*.whl")
    return wheel


def test_the_wheel_carries_the_dbc_the_eds_files_and_the_c_extensions(wheel_from_sdist):
    with zipfile.ZipFile(wheel_from_sdist) as wheel:
        names = wheel.namelist()
        assert wheel.read("canbus/weld_cell.dbc") == DBC.read_bytes()
        for eds in EDS_FILES:
            assert wheel.read(f"canbus/canopen/{eds.name}") == eds.read_bytes()
    for module in ("canbus/nodes/_drive_bank", "firmware_py/kinematics/_nearest_core"):
        assert any(name.startswith(module + ".") and name.endswith(".so") for name in names), module
    entry_points = next(name for name in names if name.endswith(".dist-info/entry_points.txt"))
    with zipfile.ZipFile(wheel_from_sdist) as wheel:
        text = wheel.read(entry_points).decode()
    assert "[can.interface]\nweldemu-lockstep = canbus.lockstep:LockstepBus" in text
    assert "[pytest11]\nweldemu = weldemu.pytest_plugin" in text


def test_an_installed_codec_finds_its_dbc_and_the_eds(wheel_from_sdist, tmp_path):
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel_from_sdist) as wheel:
        wheel.extractall(site)
    code = ("import canbus.codec as c; print(c.__file__); print(c.DEFAULT_DBC_PATH); "
            "print(len(c.CellCodec().db.messages)); import canbus.canopen.eds as e; print(e.eds_path(e.DRIVE_EDS))")
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(site)}, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    module_file, dbc_path, messages, eds_path = done.stdout.split()
    assert Path(module_file).is_relative_to(site) and Path(dbc_path) == site / "canbus" / "weld_cell.dbc"
    assert Path(eds_path) == site / "canbus" / "canopen" / "weld_drive.eds"
    assert int(messages) == len(cantools.database.load_file(DBC).messages)


def _third_party_imports(package_dirs: list[Path]) -> dict[str, Path]:
    """Top-level module -> one file importing it, for every non-stdlib, non-project import in the packages."""
    import ast
    own = {path.name for path in package_dirs}
    found: dict[str, Path] = {}
    for package in package_dirs:
        for path in sorted(package.rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    names = [alias.name for alias in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                for name in names:
                    top = name.split(".")[0]
                    if top not in sys.stdlib_module_names and top not in own:
                        found.setdefault(top, path)
    return found


#: Modules only their host program loads, importing that host: the pytest plugin runs inside pytest
#: (entry point pytest11), which a weldemu install does not need.
HOSTED_IMPORTS = {"weldemu/pytest_plugin.py": "pytest"}


def test_every_third_party_import_is_a_declared_dependency():
    """A module the installed packages import must come from a distribution pyproject.toml asks for
    (scipy was imported by the seam geometry without being declared until 2026-12-18)."""
    import importlib.metadata
    import re
    import tomllib
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    declared = {re.split(r"[<>=!~\[; ]", requirement, maxsplit=1)[0].lower().replace("_", "-")
                for requirement in project["dependencies"]}
    distributions = importlib.metadata.packages_distributions()
    imports = _third_party_imports([REPO / name for name in ("firmware_py", "canbus", "weldemu")])
    assert imports, "no third-party import found: the scan is broken"
    undeclared = {}
    for module, path in imports.items():
        if HOSTED_IMPORTS.get(str(path.relative_to(REPO))) == module:
            continue
        providers = {d.lower().replace("_", "-") for d in distributions.get(module, [module])}
        if not providers & declared:
            undeclared[module] = str(path.relative_to(REPO))
    assert not undeclared, f"imported but not in [project] dependencies: {undeclared}"
