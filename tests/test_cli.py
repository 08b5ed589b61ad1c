"""The ``weldemu`` dispatcher: only the command run is imported; help lists every command."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from importlib.metadata import version

import pytest

from weldemu.cli import command_names, main
from weldemu.numbers import fixed


def _modules_after(argv: list[str]) -> set[str]:
    """The modules a fresh interpreter has imported after ``weldemu <argv>`` (exits through argparse)."""
    script = ("import sys\nfrom weldemu.cli import main\n"
              f"try:\n    main({argv!r})\nexcept SystemExit:\n    pass\n"
              "print('\\n'.join(sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True).stdout
    return set(out.split())


def test_a_command_imports_only_its_own_module():
    loaded = _modules_after(["nodes", "--help"])
    assert "weldemu.commands.nodes" in loaded
    assert not {"weldemu.commands.run", "firmware_py.program", "scipy"} & loaded
    assert "cantools" not in _modules_after(["console", "--help"])


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert {"busload", "nodes", "run", "serve", "inspect"} <= set(command_names())
    assert all(f"    {name} " in out for name in command_names())


@pytest.mark.parametrize("argv", [["nonsense"], [], ["--nodes", "run"]])
def test_no_or_unknown_command_is_one_line_exit_2(argv, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.match(r"weldemu( run)?: error: ", err[0])


def test_a_flag_error_names_its_subcommand(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["fk"])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.strip() == "weldemu fk: error: the following arguments are required: --q-deg"
    with pytest.raises(SystemExit):
        main(["fk", "--q-deg", "0", "0", "0", "0", "0", "0", "--bogus"])
    assert capsys.readouterr().err.strip() == "weldemu fk: error: unrecognized arguments: --bogus"


def test_version_is_the_installed_package_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out.strip() == f"weldemu {version('weldemu')}"


def test_help_shows_defaults_and_no_markup(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "--spin-us SPIN_US busy-wait before each deadline (realtime) (default: 200.0)" in out
    assert "(default: [])" not in out and "(default: None)" not in out
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "``" not in capsys.readouterr().out


def test_fk_prints_no_float_noise(capsys):
    """q3 = q5 = -120 deg round-trips through radians as -119.99999999999999 and y as -2.4e-14 mm."""
    assert main(["fk", "--q-deg", "0", "90", "-120", "0", "-120", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["q_deg"] == [0.0, 90.0, -120.0, 0.0, -120.0, 0.0]
    assert out["pose_mm_deg"][1] == 0.0 and out["pose_mm_deg"][3:] == [180.0, 0.0, 0.0]
    assert main(["fk", "--q-deg", "0", "90", "-120", "0", "-120", "0"]) == 0
    assert "-0.000" not in capsys.readouterr().out


def test_fixed_never_prints_a_signed_zero():
    assert [fixed(v) for v in (-0.0004, -0.0, 0.0004, -0.0006, 2.5)] == ["0.000", "0.000", "0.000", "-0.001", "2.500"]
    assert fixed(-0.004, 2) == "0.00"


def test_a_closed_stdout_ends_quietly_with_the_sigpipe_status():
    """``weldemu busload | true``: the reader is gone before the table is written."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    done = subprocess.run([sys.executable, "-m", "weldemu", "busload"], stdout=write_end, stderr=subprocess.PIPE,
                          text=True)
    os.close(write_end)
    assert (done.returncode, done.stderr) == (128 + signal.SIGPIPE, "")


def test_busload_names_bit_rates_as_can_people_write_them(capsys):
    assert main(["busload", "--classic"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.endswith(": 1 Mbit/s nominal")        # classic frames: no data phase
    assert main(["busload", "--nominal", "500000", "--data", "2000000"]) == 0
    assert capsys.readouterr().out.splitlines()[0].endswith(": 500 kbit/s nominal, 2 Mbit/s data")
