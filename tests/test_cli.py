"""The ``weldemu`` dispatcher: only the command run is imported; help lists every command."""
from __future__ import annotations

import subprocess
import sys

import pytest

from weldemu.cli import command_names, main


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
    assert len(err) == 1 and err[0].startswith("weldemu: error:")
