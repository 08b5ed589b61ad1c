"""The switch that turns every C extension off.

Each C extension (the ``_*.c`` modules setup.py builds) has a pure-Python
reference that gives the same bits, slower, and is what an install without a
compiler (or not on CPython) runs. Every module that uses one loads it with
:func:`load_c_extension`; with ``WELDEMU_NO_C=1`` in the environment that
returns ``None`` for all of them, so a checkout with the C built runs exactly
the pure-Python install -- how the unit suite tests that install as a whole
(tools/test_all.sh runs it once more with the switch on). The variable is read
once, when this module is first imported.
"""
from __future__ import annotations

import importlib
import os
from types import ModuleType

NO_C_VARIABLE = "WELDEMU_NO_C"
#: Whether the environment turns the C extensions off: any value but empty or "0".
C_DISABLED = os.environ.get(NO_C_VARIABLE, "") not in ("", "0")


def load_c_extension(name: str) -> ModuleType | None:
    """The C extension module ``name``, or ``None`` when it is not built or ``WELDEMU_NO_C`` is set."""
    if C_DISABLED:
        return None
    try:
        return importlib.import_module(name)
    except ImportError:     # not built (no compiler, not CPython): the caller uses the Python reference
        return None
