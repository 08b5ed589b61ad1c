"""The package layers: ``canbus`` at the bottom, ``firmware_py`` on it, ``weldemu`` (the command line) on both.

Read from the sources with ``ast``: every ``import``, ``from ... import`` and
``importlib.import_module("...")`` with a literal name, at any depth (inside
functions too).
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
#: package -> the project packages it must not import (the ones above it)
FORBIDDEN = {"canbus": {"firmware_py", "weldemu"}, "firmware_py": {"weldemu"}}


def imported_modules(source: str, filename: str = "<source>") -> set[str]:
    """Every absolute module name ``source`` imports (relative imports stay inside their package)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(source, filename)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add(node.module)
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and (isinstance(node.func, ast.Attribute) and node.func.attr == "import_module"
                   or isinstance(node.func, ast.Name) and node.func.id in ("import_module", "__import__"))):
            found.add(node.args[0].value)
    return found


def _upward_imports(package: str) -> dict[str, list[str]]:
    """Module file -> the modules above ``package`` it imports."""
    bad: dict[str, list[str]] = {}
    files = sorted((REPO / package).rglob("*.py"))
    assert files, f"no sources found under {package}/"
    for path in files:
        above = sorted(name for name in imported_modules(path.read_text(), str(path))
                       if name.split(".")[0] in FORBIDDEN[package])
        if above:
            bad[str(path.relative_to(REPO))] = above
    return bad


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_no_package_imports_a_layer_above_it(package):
    assert _upward_imports(package) == {}


def test_the_scan_sees_every_form_of_import():
    source = """
import weldemu
import os, weldemu.cli as cli
from weldemu.signals import stop_signals
from . import sibling
def late():
    from firmware_py.controller import Controller
    importlib.import_module("weldemu.commands.run")
    __import__("weldemu.cell")
"""
    assert imported_modules(source) == {"weldemu", "os", "weldemu.cli", "weldemu.signals", "firmware_py.controller",
                                        "weldemu.commands.run", "weldemu.cell"}


def test_the_scan_reads_the_real_imports():
    # firmware_py raises the error type from the bottom layer: the scan must see that import.
    names = imported_modules((REPO / "firmware_py" / "kinematics" / "errors.py").read_text())
    assert "canbus.errors" in names


def test_the_error_module_imports_only_the_standard_library():
    names = imported_modules((REPO / "canbus" / "errors.py").read_text())
    assert {name.split(".")[0] for name in names} <= set(sys.stdlib_module_names) | {"__future__"}
