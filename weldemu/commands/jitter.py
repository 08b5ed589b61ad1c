"""``weldemu jitter``: lateness statistics of the fixed-step loop, beside cyclictest's."""
from __future__ import annotations

import argparse
import os
from pathlib import Path

from canbus.errors import UserError
from firmware_py.clock import DEFAULT_SPIN_US
from firmware_py.stats import LatencyRecorder
from weldemu import jitter

HELP = "measure the fixed-step loop's timing jitter on this host (cyclictest-like), or SYNC jitter in a log"

MAX_CYCLES = 100_000_000
PERIOD_US_RANGE = (50, 1_000_000)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cycles", type=int, default=10_000, help="number of ticks (default 10000)")
    parser.add_argument("--period-us", type=int, default=1000, help="tick period in µs (default 1000)")
    parser.add_argument("--spin-us", type=float, default=DEFAULT_SPIN_US,
                        help=f"busy-wait the last µs before each deadline (default {DEFAULT_SPIN_US}; 0: sleep only)")
    parser.add_argument("--priority", type=int, help="SCHED_FIFO priority 1..99 (needs root or CAP_SYS_NICE)")
    parser.add_argument("--cpu", type=int, help="pin the loop (and cyclictest) to this CPU")
    parser.add_argument("--gc-freeze", action="store_true", help="gc.freeze() and disable the collector in the loop")
    parser.add_argument("--mlockall", action="store_true", help="lock memory (mlockall MCL_CURRENT|MCL_FUTURE)")
    parser.add_argument("--no-cyclictest", action="store_true", help="do not run rt-tests' cyclictest for comparison")
    parser.add_argument("--cyclictest-max-us", type=int,
                        help="cyclictest histogram range in µs (default 10 periods)")
    parser.add_argument("--from-log", type=Path, metavar="LOG",
                        help="instead of measuring: SYNC inter-arrival jitter in a candump/python-can log")
    parser.add_argument("--sync-id", type=lambda s: int(s, 0), default=jitter.SYNC_ID,
                        help="SYNC arbitration id for --from-log (default 0x080)")
    parser.add_argument("--json", type=Path, metavar="OUT.json", help="write summary and histograms as JSON")
    parser.add_argument("--plot", type=Path, metavar="OUT.png", help="write the lateness histogram as PNG")


def _validate(args: argparse.Namespace) -> None:
    lo, hi = PERIOD_US_RANGE
    if not lo <= args.period_us <= hi:
        raise UserError(f"--period-us: must be in [{lo}, {hi}], got {args.period_us}")
    if args.from_log is not None:
        if not args.from_log.is_file():
            raise UserError(f"--from-log: no such file {args.from_log}")
        return
    if not 1 <= args.cycles <= MAX_CYCLES:
        raise UserError(f"--cycles: must be in [1, {MAX_CYCLES}], got {args.cycles}")
    if not 0 <= args.spin_us < args.period_us:
        raise UserError(f"--spin-us: must be in [0, period {args.period_us}), got {args.spin_us}")
    if args.priority is not None and not 1 <= args.priority <= 99:
        raise UserError(f"--priority: must be in [1, 99], got {args.priority}")
    allowed = os.sched_getaffinity(0)
    if args.cpu is not None and args.cpu not in allowed:
        raise UserError(f"--cpu: must be one of {sorted(allowed)}, got {args.cpu}")
    if args.cyclictest_max_us is not None and args.cyclictest_max_us < 1:
        raise UserError(f"--cyclictest-max-us: must be >= 1, got {args.cyclictest_max_us}")


def _from_log(args: argparse.Namespace) -> int:
    try:
        lateness_ns = jitter.sync_lateness_from_log(args.from_log, args.period_us, args.sync_id)
    except ValueError as exc:
        raise UserError(f"--from-log: {exc}") from None
    # an inter-arrival above 1.5 periods means a SYNC slot went missing
    recorder = LatencyRecorder(capacity=lateness_ns.size, overrun_threshold_ns=args.period_us * jitter.NS_PER_US // 2)
    recorder.extend(lateness_ns)
    summary = recorder.summary()
    print(f"weldemu jitter: {summary.count} SYNC (0x{args.sync_id:03X}) intervals in {args.from_log}, "
          f"nominal {args.period_us} us; lateness = interval - period")
    print(jitter.comparison_table(summary, summary.overruns, None, label="SYNC"))
    _write_outputs(args, {"source": str(args.from_log), "period_us": args.period_us, "sync_id": args.sync_id},
                   recorder, None, f"SYNC jitter, {args.from_log.name}")
    return 0


def _write_outputs(args: argparse.Namespace, settings: dict[str, object], recorder: LatencyRecorder,
                   ct: jitter.CyclictestResult | None, title: str) -> None:
    hist = recorder.histogram(bin_us=1.0)
    if args.json is not None:
        jitter.write_json(args.json, settings, recorder.summary(), hist, ct)
        print(f"wrote {args.json}")
    if args.plot is not None:
        jitter.plot_histograms(args.plot, title, hist, ct)
        print(f"wrote {args.plot}")


def main(args: argparse.Namespace) -> int:
    _validate(args)
    if args.from_log is not None:
        return _from_log(args)
    print(f"weldemu jitter: {args.cycles} cycles at {args.period_us} us, spin {args.spin_us:g} us ...", flush=True)
    loop = jitter.measure_loop(args.cycles, args.period_us, args.spin_us, priority=args.priority, cpu=args.cpu,
                               gc_freeze=args.gc_freeze, lock_memory=args.mlockall)
    ct = None
    if not args.no_cyclictest:
        max_us = args.cyclictest_max_us or 10 * args.period_us
        argv = jitter.cyclictest_argv(args.cycles, args.period_us, max_us, priority=args.priority, cpu=args.cpu,
                                      lock_memory=args.mlockall)
        timeout_s = 60 + 2 * args.cycles * args.period_us / 1e6
        try:
            ct = jitter.run_cyclictest(argv, timeout_s)
        except RuntimeError as exc:
            print(f"weldemu: warning: cyclictest failed, python loop shown alone: {exc}")
        else:
            print(f"cyclictest: {' '.join(argv)}" if ct is not None
                  else "cyclictest not installed (apt-get install rt-tests): python loop only")
    summary = loop.recorder.summary()
    print(f"settings: {', '.join(loop.applied) or 'none'}; missed deadlines {loop.missed_deadlines}")
    print(jitter.comparison_table(summary, loop.overruns, ct))
    settings = {"cycles": args.cycles, "period_us": args.period_us, "spin_us": args.spin_us,
                "priority": args.priority, "cpu": args.cpu, "gc_freeze": args.gc_freeze, "mlockall": args.mlockall,
                "applied": loop.applied, "overruns": loop.overruns, "missed_deadlines": loop.missed_deadlines}
    _write_outputs(args, settings, loop.recorder, ct, f"lateness at {args.period_us} us, spin {args.spin_us:g} us")
    return 0
