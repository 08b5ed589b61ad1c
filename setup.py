"""Build of the C fast paths; the package metadata is in pyproject.toml.

* firmware_py/kinematics/_nearest_core.c: the per-tick IK search (reference: nearest.py);
* canbus/nodes/_drive_bank.c (and its _payload.h): the emulated drives' steady state in lockstep
  (reference: canbus/nodes/drive.py and servo.py, through canbus/nodes/bank.py).

Each stays because the loop needs it (docs/run_speed.md, "Which C stays"): with both, 460 k
instructions per tick; without the IK core 557 k, without the drive bank 786 k, over the limit of
545 k (the previous landing's 519 k plus 5 %).

The cell's DBC is the checkout's dbc/weld_cell.dbc (the contract, at the top level); build_py
copies it into the canbus package, so that wheels and installs from the sdist carry it
(canbus.codec.DEFAULT_DBC_PATH looks there first, then in the checkout). The CANopen EDS files
dbc/weld_drive.eds and dbc/weld_wps.eds go into canbus/canopen/ the same way
(canbus.canopen.eds.eds_path).

Optional: where they cannot be compiled (no C compiler, not CPython) pip prints a warning and
the pure-Python references are used, which give the same bits, slower; WELDEMU_NO_C=1 uses them
where the C is built (canbus/c_extensions.py). The test suite fails if they are not built, unless
that switch is on (tests/implementations.py).
"""
import sys
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_py import build_py

#: The contract files at the top level -> the package directory they are installed in.
DATA_FILES = {Path("dbc") / "weld_cell.dbc": Path("canbus"),
              Path("dbc") / "weld_drive.eds": Path("canbus") / "canopen",
              Path("dbc") / "weld_wps.eds": Path("canbus") / "canopen"}


class BuildPyWithDbc(build_py):
    """build_py, plus the cell's DBC inside the canbus package and the EDS files inside canbus.canopen."""

    def run(self) -> None:
        super().run()
        for source, package_dir in DATA_FILES.items():
            target = Path(self.build_lib) / package_dir / source.name
            self.mkpath(str(target.parent))
            self.copy_file(str(source), str(target))

# No FMA contraction, no fast-math, and sin/cos left as the libm calls Python makes
# (GCC would otherwise merge sin(x), cos(x) into sincos and fold sin(-x) to -sin(x)).
BIT_EXACT_FLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math", "-fno-builtin-sin", "-fno-builtin-cos"]

ext_modules = []
if sys.implementation.name == "cpython":
    ext_modules.append(Extension("firmware_py.kinematics._nearest_core",
                                 sources=["firmware_py/kinematics/_nearest_core.c"],
                                 extra_compile_args=BIT_EXACT_FLAGS, libraries=["m"], optional=True))
    ext_modules.append(Extension("canbus.nodes._drive_bank", sources=["canbus/nodes/_drive_bank.c"],
                                 depends=["canbus/nodes/_payload.h"], extra_compile_args=BIT_EXACT_FLAGS,
                                 libraries=["m"], optional=True))
else:
    print(f"weldemu: C cores not built for {sys.implementation.name} (they use CPython's C API); "
          "the Python paths are used", file=sys.stderr)

setup(ext_modules=ext_modules, cmdclass={"build_py": BuildPyWithDbc})
