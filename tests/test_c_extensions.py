"""``WELDEMU_NO_C``: the switch turns every C extension of the packages off, or those it names, and
only it decides.

Each check runs a fresh interpreter with the variable set explicitly, so it holds whether this
suite runs with the C extensions or without them.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from canbus.c_extensions import load_c_extension

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("canbus", "firmware_py")
#: Every C extension in the packages, named after its source file (setup.py builds one per file).
C_MODULES = sorted(".".join(path.relative_to(REPO).with_suffix("").parts)
                   for package in PACKAGES for path in (REPO / package).rglob("_*.c"))

# Imports every Python module of the packages, then names the C extensions among what got loaded.
IMPORT_ALL = f"""
import importlib, json, pkgutil, sys
for package in {PACKAGES!r}:
    for module in pkgutil.walk_packages(importlib.import_module(package).__path__, package + "."):
        if module.name not in {C_MODULES!r}:
            importlib.import_module(module.name)
import canbus.c_extensions
print(json.dumps([canbus.c_extensions.C_DISABLED, sorted(set({C_MODULES!r}) & set(sys.modules))]))
"""


def _loaded(no_c: str) -> tuple[bool, list[str]]:
    """(C_DISABLED, the C extensions loaded) of a fresh interpreter with ``WELDEMU_NO_C=no_c``."""
    done = subprocess.run([sys.executable, "-c", IMPORT_ALL], cwd=REPO, capture_output=True, text=True,
                          env={**os.environ, "WELDEMU_NO_C": no_c}, timeout=240)
    assert done.returncode == 0, done.stderr[-2000:]
    disabled, loaded = json.loads(done.stdout.splitlines()[-1])
    return disabled, loaded


def test_the_packages_have_the_c_extensions_setup_py_builds():
    setup = (REPO / "setup.py").read_text()
    assert len(C_MODULES) == setup.count("Extension(\"") >= 2
    assert all(f'Extension("{name}"' in setup for name in C_MODULES)


@pytest.mark.parametrize("no_c", ["1", "yes"])
def test_the_switch_leaves_every_c_extension_unloaded(no_c):
    assert _loaded(no_c) == (True, [])


@pytest.mark.skipif(sys.implementation.name != "cpython", reason="setup.py builds the C on CPython only")
@pytest.mark.parametrize("no_c", ["", "0"])
def test_without_the_switch_every_built_c_extension_is_used(no_c):
    assert _loaded(no_c) == (False, C_MODULES)


@pytest.mark.skipif(sys.implementation.name != "cpython", reason="setup.py builds the C on CPython only")
@pytest.mark.parametrize("name", C_MODULES)
def test_a_named_extension_alone_is_left_unloaded(name):
    assert _loaded(name) == (False, [m for m in C_MODULES if m != name])


@pytest.mark.skipif(sys.implementation.name != "cpython", reason="setup.py builds the C on CPython only")
def test_a_list_of_names_leaves_each_of_them_unloaded():
    first, *rest = C_MODULES
    assert _loaded(f"{first}, canbus._no_such_extension") == (False, rest)
    assert _loaded(",".join(C_MODULES)) == (False, [])


def test_an_extension_that_is_not_built_loads_as_none():
    assert load_c_extension("canbus._no_such_extension") is None
