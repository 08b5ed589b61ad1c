"""``weldemu nodes``: run the emulated drives and power source on a bus: one socket, one thread.

``--profile canopen``: the CANopen nodes (``canbus.canopen.serve``) on classic frames (no FD, no
bit-rate switch, whatever ``--fd`` says); the flags of the FD cell's own watchdogs and clock are
refused there (their CANopen counterparts are objects the master sets by SDO), and ``--inject``
takes only the power source's sequence faults.
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import math
import signal
import sys
import threading

from canbus.bus import PROFILE_CANOPEN, add_bus_arguments, add_profile_argument, bus_from_args
from canbus.canopen.serve import build_canopen_nodes, serve_canopen
from canbus.codec import CellCodec
from canbus.errors import UserError
from canbus.ids import JOINT_COUNT
from canbus.nodes.drive import DriveConfig
from canbus.nodes.faults import parse_faults
from canbus.nodes.runner import DEFAULT_POLL_PERIOD_S, build_nodes, parse_only, serve_on_bus, union_filters
from canbus.nodes.served import DEFAULT_DEAD_MASTER_S, SyncClock
from canbus.nodes.wps import WpsConfig

HELP = "run emulated servo drives and the welding power source on a CAN bus"
# The power source's job durations (flag, WpsConfig field, what): the program's in-process, flags here.
_WPS_JOB = (("preflow-ms", "preflow_s", "gas before ignition"), ("burnback-ms", "burnback_s", "wire burn-back"),
            ("postflow-ms", "postflow_s", "gas after the arc"))


def configure(parser: argparse.ArgumentParser) -> None:
    add_bus_arguments(parser)
    add_profile_argument(parser)
    parser.add_argument("--only", default=None, metavar="NODES",
                        help="comma-separated subset of drive1..drive6,wps (default: all)")
    parser.add_argument("--inject", action="append", default=[], metavar="SPEC",
                        help="fault injection NODE:KIND[=VALUE][@START[+DURATION]], repeatable or "
                             "comma-separated, e.g. drive3:drop@2.0s, wps:ignition_fail=2 "
                             "(see docs/canbus.md, Nodes)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the noise generators (default 0)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds of node time (default: until SIGINT/SIGTERM)")
    parser.add_argument("--log", default=None, metavar="FILE",
                        help="record the frames the nodes send with python-can's Logger (.log, .asc, .blf)")
    parser.add_argument("--setpoint-timeout-ms", type=float, default=None, metavar="MS",
                        help=f"drive setpoint timeout (default {DriveConfig.setpoint_timeout_s * 1e3:g})")
    parser.add_argument("--sync-timeout-ms", type=float, default=None, metavar="MS",
                        help=f"drive SYNC timeout (default {DriveConfig.sync_timeout_s * 1e3:g})")
    parser.add_argument("--watchdog-ms", type=float, default=None, metavar="MS",
                        help=f"power-source ArcCommand watchdog (default {WpsConfig.watchdog_timeout_s * 1e3:g})")
    parser.add_argument("--heartbeat-timeout-ms", type=float, default=None, metavar="MS",
                        help=f"drive consumer timeout of the controller heartbeat "
                             f"(default {DriveConfig.heartbeat_timeout_s * 1e3:g})")
    parser.add_argument("--ignition-timeout-ms", type=float, default=None, metavar="MS",
                        help=f"power-source ignition timeout (default {WpsConfig.ignition_timeout_s * 1e3:g})")
    parser.add_argument("--status-period-ms", type=float, default=None, metavar="MS",
                        help=f"power-source WpsStatus period between changes "
                             f"(default {WpsConfig.status_period_s * 1e3:g})")
    for flag, attr, what in _WPS_JOB:
        parser.add_argument(f"--{flag}", type=float, default=None, metavar="MS",
                            help=f"power-source job: {what} (default {getattr(WpsConfig, attr) * 1e3:g}; "
                                 "in-process nodes take the program's)")
    parser.add_argument("--cycle-ms", type=float, default=None, metavar="MS",
                        help="drive control cycle: the controller's SYNC period, 1000/tick_hz "
                             f"(default {DriveConfig.cycle_s * 1e3:g}; CiA 301 object 0x1006)")
    parser.add_argument("--initial-deg", default=None, metavar="Q1,...,Q6",
                        help="joint positions of the drives at power-up, degrees (default all 0)")
    parser.add_argument("--poll-ms", type=float, default=DEFAULT_POLL_PERIOD_S * 1e3, metavar="MS",
                        help="longest wait for a frame before a node runs its timers anyway "
                             f"(default {DEFAULT_POLL_PERIOD_S * 1e3:g}); timers are checked at this granularity "
                             "(--clock sync: a dead controller is noticed)")
    parser.add_argument("--clock", choices=("wall", "sync"), default="wall",
                        help="node time: the wall clock (default; real-time controllers), or the count of "
                             "received SYNCs x --sync-period-ms, one step per SYNC (lockstep controllers: "
                             "the same frames on a busy host as on an idle one)")
    parser.add_argument("--sync-period-ms", type=float, default=None, metavar="MS",
                        help="--clock sync: node time per SYNC, the controller's tick (default: --cycle-ms, "
                             f"{DriveConfig.cycle_s * 1e3:g})")
    parser.add_argument("--dead-master-ms", type=float, default=DEFAULT_DEAD_MASTER_S * 1e3, metavar="MS",
                        help="--clock sync: wall time without a SYNC after which node time follows the wall "
                             "clock, so that the watchdogs catch a dead controller "
                             f"(default {DEFAULT_DEAD_MASTER_S * 1e3:g})")


def _seconds_of_ms(name: str, value: float | None, zero: bool = False) -> float | None:
    """Seconds of flag ``--name``'s milliseconds (``None`` stays ``None``): finite and > 0 (>= 0 with
    ``zero``). No watchdog can be switched off by an infinite timeout."""
    if value is None:
        return None
    if not math.isfinite(value) or not (value >= 0 if zero else value > 0):
        raise UserError(f"--{name}: must be finite and {'>=' if zero else '>'} 0 ms, got {value:g}")
    return value * 1e-3


def _joint_degrees(text: str | None) -> list[float] | None:
    """Radians of an ``--initial-deg`` list of six joint angles in degrees."""
    if text is None:
        return None
    parts = [part.strip() for part in text.split(",")]
    try:
        values = [float(part) for part in parts]
    except ValueError:
        raise UserError(f"--initial-deg: expected six numbers in degrees, got {text!r}") from None
    if len(values) != JOINT_COUNT or not all(math.isfinite(v) for v in values):
        raise UserError(f"--initial-deg: expected {JOINT_COUNT} finite numbers in degrees, got {text!r}")
    return [math.radians(v) for v in values]


#: Flags of the FD cell only: its SYNC clock, watchdogs and status period.
_FD_ONLY = ("setpoint_timeout_ms", "sync_timeout_ms", "status_period_ms", "sync_period_ms")


def _check_canopen_flags(args: argparse.Namespace, drive_config: DriveConfig) -> None:
    for name in _FD_ONLY:
        if getattr(args, name):
            raise UserError(f"--{name.replace('_', '-')}: not with --profile canopen (FD cell only)")
    if args.clock != "wall":
        raise UserError("--clock: only wall with --profile canopen")
    cycle_ms = drive_config.cycle_s * 1e3
    if cycle_ms != round(cycle_ms) or not 1 <= cycle_ms <= 255:
        raise UserError(f"--cycle-ms: whole ms in 1..255 with --profile canopen (0x60C2), got {cycle_ms:g}")


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="weldemu nodes: %(message)s", stream=sys.stderr)
    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration: must be > 0 s, got {args.duration:g}")
    names = parse_only(args.only)
    faults = parse_faults(args.inject)
    drive_config = DriveConfig(seed=args.seed)
    for flag, attr in (("cycle-ms", "cycle_s"), ("setpoint-timeout-ms", "setpoint_timeout_s"),
                       ("sync-timeout-ms", "sync_timeout_s"), ("heartbeat-timeout-ms", "heartbeat_timeout_s")):
        value = _seconds_of_ms(flag, getattr(args, flag.replace("-", "_")))
        if value is not None:
            drive_config = dataclasses.replace(drive_config, **{attr: value})
    wps_config = WpsConfig(seed=args.seed)
    for flag, attr, zero in (("watchdog-ms", "watchdog_timeout_s", False),
                             ("ignition-timeout-ms", "ignition_timeout_s", False),
                             ("status-period-ms", "status_period_s", False),
                             *((flag, attr, True) for flag, attr, _ in _WPS_JOB)):
        value = _seconds_of_ms(flag, getattr(args, flag.replace("-", "_")), zero=zero)
        if value is not None:
            wps_config = dataclasses.replace(wps_config, **{attr: value})
    poll_period_s = _seconds_of_ms("poll-ms", args.poll_ms)
    sync_period_s = _seconds_of_ms("sync-period-ms", args.sync_period_ms) or drive_config.cycle_s
    dead_master_s = _seconds_of_ms("dead-master-ms", args.dead_master_ms)
    clock = SyncClock(sync_period_s, dead_master_s) if args.clock == "sync" else None
    initial_positions_rad = _joint_degrees(args.initial_deg)
    if args.profile == PROFILE_CANOPEN:
        _check_canopen_flags(args, drive_config)
        args.fd = False
        nodes = build_canopen_nodes(names, drive_config, wps_config, initial_positions_rad, faults)
        filters = None
    else:
        nodes = build_nodes(CellCodec(), names, faults, drive_config, wps_config,
                            initial_positions_rad=initial_positions_rad)
        filters = union_filters(nodes)

    stop = threading.Event()

    def _on_signal(signum: int, _frame: object) -> None:
        logging.info("signal %d: shutting down", signum)
        stop.set()

    previous = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        bus = bus_from_args(args, can_filters=filters)    # "running" only once the bus is open
        logging.info("running %s on %s%s, %s", ", ".join(names), bus.channel_info,
                     f" with {', '.join(str(f) for f in faults)}" if faults else "",
                     "CANopen, classic CAN, wall clock" if args.profile == PROFILE_CANOPEN else
                     "wall clock" if clock is None else
                     f"SYNC clock ({clock.period_s * 1e3:g} ms a SYNC, dead controller after "
                     f"{clock.dead_master_s * 1e3:g} ms)")
        if args.profile == PROFILE_CANOPEN:
            result = serve_canopen(nodes, bus, stop, log_path=args.log, poll_period_s=poll_period_s,
                                   duration_s=args.duration)
        else:
            result = serve_on_bus(nodes, bus, stop,
                                  log_path=args.log, poll_period_s=poll_period_s, duration_s=args.duration,
                                  clock=clock)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    for node in nodes:
        s = result.stats[node.name]
        rejected = ", ".join(f"{reason.value} {count}" for reason, count in sorted(
            getattr(node, "rejected", {}).items(), key=lambda item: item[0].value)) or "none"
        logging.info("%s: received %d, sent %d, send errors %d, rejected: %s",
                     node.name, s.received, s.sent, s.send_errors, rejected)
    if result.bus_error is not None:
        logging.error("bus error, stopped: %s", result.bus_error)
    logging.shutdown()
    return 0 if result.bus_error is None else 1
