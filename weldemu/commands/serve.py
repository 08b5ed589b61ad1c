"""``weldemu serve --console pty|URL``: the controller idle, waiting for ``$LOAD`` and ``$RUN``.

Between runs the console is polled every tick period (wall clock). ``$RUN``
builds a fresh :class:`Controller` for the loaded plan on the same bus and
runs it with the console as its per-tick hook; when it ends (DONE or FAULT
drained) the loop is idle again. In-process nodes are rebuilt for each run
at the program's home (the emulated cell is reset between runs); with
``--no-nodes`` the nodes run elsewhere (``weldemu nodes``) and the
controller waits for their heartbeats as usual. The clock is the wall
clock (``RealtimeClock``) unless ``--lockstep`` asks for emulated time (as
fast as the host runs: for scripts).

Nothing a program or a run raises ends serve: a ``$LOAD`` is answered by
its error line, a run that fails (the controller drains it: arc OFF, quick
stop) latches its fault, and serve waits for the next command. SIGINT,
SIGTERM and SIGHUP end serve, exit 0: during a run the controller stops it
first (the signal is its fault, arc OFF); otherwise at once, also in the
middle of a ``$LOAD`` and its pre-flight (they run in this thread, where
Python delivers the signal). A console disconnect is only logged.
"""
from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path

from canbus.bus import add_bus_arguments
from canbus.errors import Interrupted, UserError
from firmware_py.clock import LockstepClock, RealtimeClock
from firmware_py.console.port import PtyPort, open_console_port
from firmware_py.console.service import ConsoleService
from firmware_py.preflight import FlightPlan
from weldemu.cell import Cell
from weldemu.outputs import check_log_suffix, check_outputs
from weldemu.signals import stop_signals
from weldemu.timeout_flags import add_timeout_arguments, timeouts_s

HELP = "serve the operator console: the controller idles until $LOAD and $RUN (docs/console.md)"
IDLE_POLL_S = 0.001


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--console", required=True, metavar="pty|URL",
                        help="pty, socket://127.0.0.1:PORT (served, loopback only) or a pyserial URL/device")
    parser.add_argument("--program-dir", default=".", metavar="DIR", help="where $LOAD may read (default: .)")
    add_bus_arguments(parser)
    parser.add_argument("--no-nodes", action="store_true",
                        help="the nodes run elsewhere (weldemu nodes); needs a shared bus (--interface socketcan)")
    parser.add_argument("--lockstep", action="store_true",
                        help="emulated time, as fast as the host runs, instead of the wall clock")
    add_timeout_arguments(parser)
    parser.add_argument("--log", default=None, metavar="FILE", help="record every frame of every run (.log, .asc, .blf)")


def main(args: argparse.Namespace) -> int:
    feedback_timeout_s, heartbeat_timeout_s = timeouts_s(args)
    program_dir = Path(args.program_dir)
    if not program_dir.is_dir():
        raise UserError(f"--program-dir: {program_dir} is not a directory")
    if args.log is not None:
        check_log_suffix("--log", args.log)
        check_outputs({"--log": args.log})
    cell = Cell(args, no_nodes=args.no_nodes, log_path=args.log, feedback_timeout_s=feedback_timeout_s,
                heartbeat_timeout_s=heartbeat_timeout_s)
    port = service = None
    try:
        try:
            port = open_console_port(args.console)
        except (ValueError, OSError) as exc:      # a malformed URL, a device that is not there
            raise UserError(f"--console {args.console}: {exc}") from None
        start = time.monotonic()
        service = ConsoleService(port, program_dir, can_run=True, idle_clock=lambda: time.monotonic() - start)
        where = f"python -m serial.tools.miniterm {port.path} 115200" if isinstance(port, PtyPort) \
            else port.description
        print(f"console: {where} (program directory {program_dir.resolve()})", file=sys.stderr, flush=True)
        _serve(cell, service, args.lockstep)
    except Interrupted as exc:
        print(f"console: stopped by {signal.Signals(exc.signum).name}", file=sys.stderr, flush=True)
    finally:
        stop_signals.ignore()
        if service is not None:
            service.close()
        if port is not None:
            port.close()
        cell.close()
    return 0


def _serve(cell: Cell, service: ConsoleService, lockstep: bool) -> None:
    """Poll the idle console and run what ``$RUN`` asks for, until a stop signal (Interrupted)."""
    stopped: list[str] = []

    def on_signal(name: str) -> None:
        stopped.append(name)
        ctrl = service.controller
        if ctrl is None:             # idle, loading, pre-flight: nothing to stop but serve
            raise Interrupted(signal.Signals[name.upper()])
        ctrl.request_stop(name)      # the run drains (arc OFF), then serve ends

    stop_signals.deliver_to(on_signal)
    t0_ns = 0
    while not stopped:
        service.poll()
        plan = service.take_run_request()
        if plan is None:
            time.sleep(IDLE_POLL_S)
            continue
        t0_ns = _run(cell, service, plan, lockstep, t0_ns)
    raise Interrupted(signal.Signals[stopped[0].upper()])


def _run(cell: Cell, service: ConsoleService, plan: FlightPlan, lockstep: bool, t0_ns: int) -> int:
    """One run of ``plan``; the emulated clock's time at its end (``t0_ns`` of the next run)."""
    tick_s = plan.program.motion.tick_s
    clock = LockstepClock(tick_s, t0_ns=t0_ns) if lockstep else RealtimeClock(tick_s)
    try:
        ctrl = cell.controller(plan, clock, lockstep=lockstep)
    except Exception as exc:         # noqa: BLE001 - nothing was sent: the run did not start
        service.run_failed(exc)
        return t0_ns
    service.attach(ctrl)
    try:
        with ctrl.clock:
            ctrl.run(service.poll)       # every way out of it is the controller's drain (arc OFF)
    except Exception as exc:         # noqa: BLE001 - the clock's section; the run has drained
        service.run_failed(exc)
    finally:
        service.detach()
    report = ctrl.report()
    print(f"console: run {report['result']}" + (f", fault: {report['fault']}" if report["fault"] else "")
          + f", {report['passes']} passes, arc on {report['arc_on_s']:.2f} s", file=sys.stderr, flush=True)
    return ctrl.clock.now_ns()       # emulated time continues across runs: monotonic log stamps
