"""Build of the C fast path of the per-tick IK; the package metadata is in pyproject.toml.

Optional: where it cannot be compiled (no C compiler, not CPython) pip prints a warning and
the pure-Python reference (firmware_py/kinematics/nearest.py) is used, which gives the same
bits, slower. The test suite imports it directly, so CI fails if it is not built.
"""
import sys

from setuptools import Extension, setup

# No FMA contraction, no fast-math, and sin/cos left as the libm calls Python makes
# (GCC would otherwise merge sin(x), cos(x) into sincos and fold sin(-x) to -sin(x)).
BIT_EXACT_FLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math", "-fno-builtin-sin", "-fno-builtin-cos"]

ext_modules = []
if sys.implementation.name == "cpython":
    ext_modules.append(Extension("firmware_py.kinematics._nearest_core",
                                 sources=["firmware_py/kinematics/_nearest_core.c"],
                                 extra_compile_args=BIT_EXACT_FLAGS, libraries=["m"], optional=True))
    ext_modules.append(Extension("canbus.nodes._drive_bank", sources=["canbus/nodes/_drive_bank.c"],
                                 extra_compile_args=BIT_EXACT_FLAGS, libraries=["m"], optional=True))
else:
    print(f"weldemu: C IK core not built for {sys.implementation.name} (it uses CPython's C API); "
          "the Python path is used", file=sys.stderr)

setup(ext_modules=ext_modules)
