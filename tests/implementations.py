"""The implementations a behaviour test runs against (python-can's back-to-back pattern: one test,
parametrized over the implementations, instead of a copy per implementation).

``"python"`` is the pure-Python reference every install has; ``"c"`` the C extensions, present
wherever they are expected: on CPython (setup.py builds them there) unless ``WELDEMU_NO_C`` turns
them off. An expected extension that is not built is an error (pip failed to build it), not a
quiet second run of the Python paths.
"""
from __future__ import annotations

import contextlib
import functools
import importlib
import sys
from collections.abc import Iterator
from types import ModuleType

import pytest

from canbus import packer
from canbus.c_extensions import C_DISABLED
from canbus.codec import CellCodec

C_EXPECTED = sys.implementation.name == "cpython" and not C_DISABLED
IMPLEMENTATIONS = ("python", "c") if C_EXPECTED else ("python",)
requires_c = pytest.mark.skipif(not C_EXPECTED, reason="the C extensions are off (WELDEMU_NO_C) or not CPython")


def built_c_extension(name: str) -> ModuleType | None:
    """The C extension ``name``, ``None`` where C is not expected; raises ImportError where it is
    expected and not built."""
    return importlib.import_module(name) if C_EXPECTED else None


def c_extension(name: str) -> ModuleType:
    """The C extension ``name`` for a test module about that extension alone: skips the module where
    C is not expected; raises ImportError where it is expected and not built."""
    module = built_c_extension(name)
    if module is None:
        pytest.skip(f"{name}: the C extensions are off (WELDEMU_NO_C) or not CPython", allow_module_level=True)
    return module


@contextlib.contextmanager
def python_paths(implementation: str) -> Iterator[None]:
    """Codecs built inside use ``implementation``'s typed paths: the Python references for
    ``"python"``, the C ones (the default where built) for ``"c"``."""
    if implementation not in IMPLEMENTATIONS:
        raise ValueError(f"implementation {implementation!r}: expected one of {IMPLEMENTATIONS}")
    if implementation == "c":
        yield
        return
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(packer, "_CPayloadCodec", None)
        yield


def typed_path_types(codec: CellCodec) -> set[type]:
    """The classes behind ``codec``'s typed decoders (one per frame id of the tick)."""
    return {type(values.__self__) for values in codec._typed_values.values()}


@functools.cache
def codec_of(implementation: str) -> CellCodec:
    """A codec whose typed encode and decode paths are ``implementation``'s (shared, like a module-level codec)."""
    with python_paths(implementation):
        codec = CellCodec()
    expected = {packer.PythonPayloadCodec} if implementation == "python" else {packer._CPayloadCodec}
    assert typed_path_types(codec) == expected, f"{implementation}: the codec runs {typed_path_types(codec)}"
    return codec
