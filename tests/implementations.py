"""The implementations a behaviour test runs against (python-can's back-to-back pattern: one test,
parametrized over the implementations, instead of a copy per implementation).

``"python"`` is the pure-Python reference every install has; ``"c"`` a C extension, present
wherever it is expected: on CPython (setup.py builds it there) unless ``WELDEMU_NO_C`` turns it
off (all of them, or it by name). An expected extension that is not built is an error (pip failed
to build it), not a quiet second run of the Python path.
"""
from __future__ import annotations

import importlib
import sys
from types import ModuleType

import pytest

from canbus.c_extensions import c_disabled

DRIVE_BANK = "canbus.nodes._drive_bank"


def c_expected(name: str) -> bool:
    """Whether the C extension ``name`` must be built and used here."""
    return sys.implementation.name == "cpython" and not c_disabled(name)


def implementations(name: str) -> tuple[str, ...]:
    """The implementations of the behaviour the C extension ``name`` speeds up."""
    return ("python", "c") if c_expected(name) else ("python",)


def requires_c(name: str) -> pytest.MarkDecorator:
    """Skips a test of the C extension ``name`` where it is not expected."""
    return pytest.mark.skipif(not c_expected(name), reason=f"{name}: off (WELDEMU_NO_C) or not CPython")


def c_extension(name: str) -> ModuleType:
    """The C extension ``name`` for a test module about that extension alone: skips the module where
    it is not expected; raises ImportError where it is expected and not built."""
    if not c_expected(name):
        pytest.skip(f"{name}: off (WELDEMU_NO_C) or not CPython", allow_module_level=True)
    return importlib.import_module(name)
