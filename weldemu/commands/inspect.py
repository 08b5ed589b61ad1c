"""``weldemu inspect LOG``: bus health, arc timeline, faults and weave measured from a CAN log."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from canbus.errors import UserError
from firmware_py.kinematics import BUILTIN_ROBOTS, KinematicsError, builtin_robot
from firmware_py.program import load_program

HELP = "inspect a candump/python-can log: lost frames, arc timeline, stitches, passes, TCP path and weave"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, metavar="LOG",
                        help="candump -L .log or any format python-can reads (.asc, .blf, .trc, .csv, ...)")
    parser.add_argument("--dbc", type=Path, help="DBC file (default dbc/weld_cell.dbc)")
    parser.add_argument("--robot", default=None, choices=sorted(BUILTIN_ROBOTS),
                        help="built-in arm for FK without --program (default ninh2022, TCP = flange)")
    parser.add_argument("--program", type=Path, metavar="PROGRAM.toml",
                        help="weld program: its robot and tool for FK, its seams and settings for comparison")
    parser.add_argument("--plot", type=Path, metavar="DIR",
                        help="write the figures into DIR (created if missing): path.png, offsets.png, process.png, "
                             "seam_position.png, timing.png, and cross_section.png for several passes "
                             "(docs/inspect.md, Plots)")
    parser.add_argument("--json", action="store_true", help="print the inspection as JSON instead of text")
    parser.add_argument("--check", action="store_true",
                        help="judge the capture (bus, arc ends, and with --program the measured figures "
                             "within tolerance): exit 1 if a check fails (docs/inspect.md, Checks)")


def main(args: argparse.Namespace) -> int:
    # heavy imports after argument parsing so `weldemu --help` stays fast
    from weldemu.inspect.analysis import inspect_log
    from weldemu.inspect.checks import run_checks
    from weldemu.inspect.report import check_lines, format_text, to_dict

    if not args.log.is_file():
        raise UserError(f"LOG: no such file {args.log}")
    if args.dbc is not None and not args.dbc.is_file():
        raise UserError(f"--dbc: no such file {args.dbc}")
    program = load_program(args.program) if args.program is not None else None
    if program is not None and args.robot is not None:
        raise UserError("--robot: give either --robot or --program (the program names its robot)")
    try:
        robot = program.robot.build() if program is not None else builtin_robot(args.robot or "ninh2022")
    except KinematicsError as exc:
        raise UserError(f"robot: {exc}") from None
    if args.plot is not None:
        from weldemu.inspect.plot import prepare_plot_dir, write_plots

        prepare_plot_dir(args.plot)   # before the inspection: an unwritable directory fails at once
    ins = inspect_log(args.log, robot, program, args.dbc)
    written = write_plots(ins, args.plot) if args.plot is not None else []
    checks = run_checks(ins) if args.check else None
    if args.json:
        print(json.dumps(to_dict(ins, checks), indent=1))
    else:
        print(format_text(ins))
        if checks is not None:
            print("\n".join(check_lines(checks)))
        if written:
            print(f"wrote {', '.join(p.name for p in written)} to {args.plot}")
    return 1 if checks is not None and not all(c.passed for c in checks) else 0
