"""``weldemu run PROGRAM.toml``: pre-flight, then weld on the bus.

Exit status: 0 the program ran to the end, 2 bad input (the program, a flag,
an output path, pre-flight: nothing was sent), 3 aborted by a fault (the
report names it) or the log or report could not be written, 128 + n a stop
signal n before anything was sent.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from canbus.bus import add_bus_arguments
from canbus.errors import UserError
from firmware_py.advice import program_warnings
from firmware_py.clock import LockstepClock, RealtimeClock
from firmware_py.controller import Controller
from firmware_py.preflight import preflight
from firmware_py.program import load_program
from firmware_py.timing import timing_summary
from weldemu.cell import Cell
from weldemu.outputs import check_log_suffix, check_outputs
from weldemu.progress import RunProgress, say
from weldemu.signals import stop_signals
from weldemu.timeout_flags import add_timeout_arguments, timeouts_s

HELP = "run a weld program: pre-flight, then the 1 kHz loop on the bus (in-process bus and nodes by default)"
EXIT_ABORTED = 3


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("program", help="weld program (TOML)")
    add_bus_arguments(parser)
    parser.add_argument("--no-nodes", action="store_true",
                        help="do not run the emulated nodes in-process (they run elsewhere: weldemu nodes)")
    parser.add_argument("--inject", action="append", default=[], metavar="SPEC",
                        help="fault injection for the in-process nodes, as weldemu nodes --inject")
    parser.add_argument("--realtime", action="store_true",
                        help="wall-clock deadlines instead of the deterministic lockstep clock")
    parser.add_argument("--priority", type=int, default=None, help="SCHED_FIFO priority (realtime)")
    parser.add_argument("--cpu", type=int, default=None, help="pin to this CPU (realtime)")
    parser.add_argument("--mlockall", action="store_true", help="lock memory (realtime)")
    parser.add_argument("--spin-us", type=float, default=200.0, help="busy-wait before each deadline (realtime)")
    add_timeout_arguments(parser)
    parser.add_argument("--log", default=None, metavar="FILE",
                        help="record every frame (both directions) with python-can's Logger: .log (candump -L), .asc, .blf")
    parser.add_argument("--report", default=None, metavar="FILE", help="write the run report (JSON)")
    parser.add_argument("--quiet", action="store_true", help="no progress and no summary (warnings and errors only)")
    parser.add_argument("--console", default=None, metavar="pty|URL",
                        help="operator console (docs/console.md): pty, socket://127.0.0.1:PORT (served), "
                             "or a pyserial URL/device")
    parser.add_argument("--program-dir", default=None, metavar="DIR",
                        help="with --console: where $LOAD may read (default: the program's directory)")


def _open_console(args: argparse.Namespace, ctrl: Controller):
    """The console riding along this run (``--console``), attached to ``ctrl``; None without the flag."""
    if args.console is None:
        return None
    from firmware_py.console.port import PtyPort, open_console_port
    from firmware_py.console.service import ConsoleService

    try:
        port = open_console_port(args.console)
    except (ValueError, OSError) as exc:      # a malformed URL, a device that is not there
        raise UserError(f"--console {args.console}: {exc}") from None
    program_dir = Path(args.program_dir or Path(args.program).resolve().parent)
    service = ConsoleService(port, program_dir, can_run=False, idle_clock=ctrl.now_s)
    service.attach(ctrl)
    where = f"connect with: python -m serial.tools.miniterm {port.path} 115200" if isinstance(port, PtyPort) \
        else f"console on {port.description}"
    print(f"console: {where}", file=sys.stderr, flush=True)
    return service


def _chain(first, second):
    """One progress hook calling both (``first`` may be None)."""
    if first is None:
        return second

    def both(ctrl: Controller) -> None:
        first(ctrl)
        second(ctrl)

    return both


def _check_flags(args: argparse.Namespace) -> None:
    """Every flag's value, before the program is even read."""
    timeouts_s(args)
    if not (0.0 <= args.spin_us < 1e6):         # also refuses nan
        raise UserError(f"--spin-us: must be in [0, 1e6) us, got {args.spin_us:g}")
    if args.priority is not None:
        low, high = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
        if not low <= args.priority <= high:
            raise UserError(f"--priority: SCHED_FIFO priorities are {low}..{high}, got {args.priority}")
    if args.cpu is not None and args.cpu not in os.sched_getaffinity(0):
        raise UserError(f"--cpu: CPU {args.cpu} is not one this process may run on "
                        f"({', '.join(map(str, sorted(os.sched_getaffinity(0))))})")
    if args.log is not None:
        check_log_suffix("--log", args.log)
    check_outputs({"--log": args.log, "--report": args.report}, inputs=[args.program])


def _write_report(path: str, report: dict) -> str | None:
    """Write the report (a temporary file renamed into place: never half a report); the error, if any."""
    target = Path(path)
    temporary = target.with_name(f".{target.name}.partial")
    try:
        temporary.write_text(json.dumps(report, indent=2) + "\n")
        os.replace(temporary, target)
    except OSError as exc:
        temporary.unlink(missing_ok=True)
        return f"--report {path}: cannot write ({exc.strerror or exc})"
    return None


def main(args: argparse.Namespace) -> int:
    _check_flags(args)
    program = load_program(args.program)
    warnings = program_warnings(program)
    for warning in warnings:
        say(f"warning: {warning}")
    if not args.quiet:
        passes = sum(len(program.passes(i)) for i in range(len(program.seams)))
        say(f"pre-flight: dry run of {passes} pass{'es' if passes > 1 else ''}, "
            "IK and joint limits at every tick")
    preflight_started_s = time.monotonic()
    plan = preflight(program)
    if not args.quiet:
        say(f"pre-flight passed in {time.monotonic() - preflight_started_s:.1f} s: {plan.weld_ticks} ticks of "
            f"passes, peak joint speed {100 * plan.peak_velocity_ratio:.0f} % and acceleration "
            f"{100 * plan.peak_accel_ratio:.0f} % of the limits")
        for skipped in plan.skipped_stitches:
            say(f"note: {skipped['seam']}: the {skipped['length_mm']:g} mm from {skipped['start_mm']:g} mm "
                f"to the seam end are not welded ({skipped['reason']})")
        for slow in plan.corner_slowdowns:
            say(f"note: {slow['seam']}: the corner at {slow['at_mm']:g} mm is welded at "
                f"{slow['speed_mm_s']:g} mm/s, below the travel speed, for the joints' limits")
    tick_s = program.motion.tick_s
    feedback_timeout_s, heartbeat_timeout_s = timeouts_s(args)
    cell = Cell(args, no_nodes=args.no_nodes, inject=args.inject, log_path=args.log,
                feedback_timeout_s=feedback_timeout_s, heartbeat_timeout_s=heartbeat_timeout_s)
    console = None
    try:
        if args.realtime:
            clock = RealtimeClock(tick_s, spin_us=args.spin_us, priority=args.priority, cpu=args.cpu,
                                  lock_memory=args.mlockall)
        else:
            clock = LockstepClock(tick_s, gc_freeze=True)
        ctrl = cell.controller(plan, clock, lockstep=not args.realtime)
        console = _open_console(args, ctrl)
        bar = None if args.quiet else RunProgress(plan.weld_ticks, len(plan.passes))
        progress = bar
        if console is not None:
            progress = _chain(progress, console.poll)
        stop_signals.deliver_to(ctrl.request_stop)     # from here every way out is the controller's drain
        try:
            with clock:
                ctrl.run(progress)
        finally:
            stop_signals.ignore()
            if console is not None:
                console.detach()
                console.port.close()
            if bar is not None:
                bar.close()
    finally:
        cell.close()
    report = ctrl.report()
    report["skipped_stitches"] = plan.skipped_stitches
    report["corner_slowdowns"] = plan.corner_slowdowns
    report["warnings"] = warnings
    if report["log_error"] is None:
        report["log_error"] = cell.log_error
    if console is not None:
        report["console"] = console.report()
    problems = [f"--log {report['log_error']}: the log ends early"] if report["log_error"] else []
    if args.report:
        problem = _write_report(args.report, report)
        if problem is not None:
            problems.append(problem)
    if not args.quiet:
        fault = f", fault: {report['fault']}" if report["fault"] else ""
        print(f"{report['result']}{fault}: {report['passes']} passes, {report['stitches']} stitches, "
              f"arc on {report['arc_on_s']:.2f} s, {report['ticks']} ticks in {report['wall_s']:.1f} s wall, "
              f"tick compute p99 {report['tick_compute_us']['p99']:.0f} us"
              + ("" if report["timing"]["verdict"] == "lockstep" else f", {timing_summary(report['timing'])}"))
    for problem in problems:
        print(f"weldemu run: error: {problem}", file=sys.stderr)
    return 0 if report["result"] == "ok" and not problems else EXIT_ABORTED
