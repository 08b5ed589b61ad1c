"""The switch that turns C extensions off, all of them or by name.

Each C extension (the ``_*.c`` modules setup.py builds) has a pure-Python
reference that gives the same bits, slower, and is what an install without a
compiler (or not on CPython) runs. Every module that uses one loads it with
:func:`load_c_extension`, which returns ``None`` for the ones the environment
turns off:

* ``WELDEMU_NO_C=1`` (or any value that is not a list of module names): all of
  them, so a checkout with the C built runs exactly the pure-Python install --
  how the unit suite tests that install as a whole (tools/test_all.sh runs it
  once more with the switch on);
* ``WELDEMU_NO_C=canbus.nodes._drive_bank``: the extensions named (dotted
  module names, comma-separated), to measure or test what one is worth
  (docs/run_speed.md); a name that matches no extension turns nothing off;
* unset, empty or ``0``: none.

The variable is read once, when this module is first imported.
"""
from __future__ import annotations

import importlib
import os
from types import ModuleType

NO_C_VARIABLE = "WELDEMU_NO_C"


def _parse(value: str) -> tuple[bool, frozenset[str]]:
    """(every extension off, the extensions named) for the variable's ``value``."""
    if value in ("", "0"):
        return False, frozenset()
    names = frozenset(name.strip() for name in value.split(","))
    if all("." in name for name in names):     # every extension is in a package: "1", "yes" name none
        return False, names
    return True, frozenset()


#: Whether the environment turns every C extension off; DISABLED_NAMES, the ones it names.
C_DISABLED, DISABLED_NAMES = _parse(os.environ.get(NO_C_VARIABLE, ""))


def c_disabled(name: str) -> bool:
    """Whether the environment turns the C extension ``name`` off."""
    return C_DISABLED or name in DISABLED_NAMES


def load_c_extension(name: str) -> ModuleType | None:
    """The C extension module ``name``, or ``None`` when it is not built or ``WELDEMU_NO_C`` turns it off."""
    if c_disabled(name):
        return None
    try:
        return importlib.import_module(name)
    except ImportError:     # not built (no compiler, not CPython): the caller uses the Python reference
        return None
