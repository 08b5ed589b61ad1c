"""The ``weldemu`` command: discovers subcommands in ``weldemu.commands``.

Only the command being run is imported (``weldemu nodes`` and ``weldemu
console`` then start without numpy/scipy's kinematics and pattern stack);
``weldemu --help`` and an unknown command import them all, to list them.
"""
from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import signal
import sys
from collections.abc import Sequence
from importlib.metadata import version as package_version

from canbus.errors import Interrupted, UserError
from weldemu import commands
from weldemu.signals import STOP_SIGNALS, stop_signals

EXIT_BAD_INPUT = 2
EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE


DESCRIPTION = "weldemu: the emulated controller of a 6-axis arc-welding robot, its CAN FD cell and tools"


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad flags as one line naming the (sub)command, and exit status 2."""

    def error(self, message: str) -> None:  # noqa: D401 - argparse API
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


class _HelpFormatter(argparse.HelpFormatter):
    """Every option's help ends with its default, unless it has none or the help already says it."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if (action.default in (None, False, [], (), argparse.SUPPRESS) or not action.option_strings
                or "default" in text or "%(default)" in text):
            return action.help
        return f"{text} (default: %(default)s)"


def command_names() -> list[str]:
    """The subcommands, as typed (``weldemu <name>``), without importing them."""
    return sorted(info.name.replace("_", "-") for info in pkgutil.iter_modules(commands.__path__))


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand, or of subcommand ``only`` alone (imports just that module)."""
    parser = _Parser(prog="weldemu", description=DESCRIPTION)
    parser.commands = {}        # name -> its parser, for errors found after parsing
    parser.add_argument("--version", action="version", version=f"weldemu {package_version('weldemu')}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in command_names() if only is None else [only]:
        module = importlib.import_module(f"{commands.__name__}.{name.replace('-', '_')}")
        cmd = sub.add_parser(name, help=module.HELP, description=module.HELP, formatter_class=_HelpFormatter)
        module.configure(cmd)
        cmd.set_defaults(_main=module.main)
        parser.commands[name] = cmd
    return parser


def _command_in(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` starts with, or ``None`` (none, an option first, or not a command):
    argparse then sees every command, to print help or name the error."""
    return argv[0] if argv and argv[0] in command_names() else None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    command = _command_in(argv) or "weldemu"
    with stop_signals:      # a stop signal in start-up: Interrupted; commands with a loop take them over
        try:
            parser = build_parser(_command_in(argv))
            args, unknown = parser.parse_known_args(argv)
            if unknown:     # argparse would name the top-level parser: name the subcommand they came with
                parser.commands[args.command].error(f"unrecognized arguments: {' '.join(unknown)}")
            command = args.command
            return int(args._main(args))
        except UserError as exc:
            print(f"weldemu {command}: error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        except Interrupted as exc:
            print(f"weldemu {command}: {exc}", file=sys.stderr)
            return exc.exit_status
        except KeyboardInterrupt:       # SIGINT delivered as Python's own exception (a handler of a library)
            print(f"weldemu {command}: interrupted", file=sys.stderr)
            return 130
        except BrokenPipeError:         # stdout's reader went away (| head): quiet, as a shell tool ends on SIGPIPE
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())    # no second error at exit's flush
            return EXIT_BROKEN_PIPE


def entry() -> None:
    """The ``weldemu`` console script: :func:`main`, then exit with its status. The stop signals stay
    taken until the process is gone, so a late second Ctrl-C cannot turn exit 3 into death by signal."""
    stop_signals.restore_on_exit = False
    status = main()
    for signum in STOP_SIGNALS:    # SIG_IGN survives interpreter shutdown, which resets Python handlers
        signal.signal(signum, signal.SIG_IGN)
    sys.exit(status)


if __name__ == "__main__":
    entry()
