"""``weldemu busload``: per-message and total bus load of the DBC schedule."""
from __future__ import annotations

import argparse
import json

from canbus.bus import PROFILE_CANOPEN, add_profile_argument
from canbus.busload import BusLoad, bus_load, classic_axes_schedule, dbc_schedule
from canbus.canopen.serve import build_canopen_nodes, pdo_schedule
from canbus.codec import load_database
from canbus.errors import UserError
from weldemu.numbers import bit_rate

HELP = "bus load of the cell's DBC schedule (nominal and worst-case bit stuffing)"
#: --profile canopen: a 2 ms cycle by default, the faster of the two that fit classic 1 Mbit/s (issue #22).
CANOPEN_TICK_HZ = 500.0


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--dbc", default=None, help="DBC file (default dbc/weld_cell.dbc)")
    parser.add_argument("--nominal", type=float, default=1_000_000, metavar="BIT_S",
                        help="nominal (arbitration) bit rate, bit/s (default 1000000)")
    parser.add_argument("--data", type=float, default=5_000_000, metavar="BIT_S",
                        help="CAN FD data-phase bit rate, bit/s (default 5000000)")
    parser.add_argument("--tick-hz", type=float, default=None,
                        help="controller tick rate for messages sent every tick; with --profile canopen the "
                             f"SYNC rate (default 1000, canopen {CANOPEN_TICK_HZ:g})")
    parser.add_argument("--classic", action="store_true",
                        help="instead of the DBC: the classic CANopen baseline "
                             "(SYNC + 6 RPDO + 6 TPDO of 6 bytes per tick, all at the nominal rate)")
    add_profile_argument(parser)
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _validate(args: argparse.Namespace) -> None:
    for flag, value in (("--nominal", args.nominal), ("--data", args.data), ("--tick-hz", args.tick_hz)):
        if not value > 0:
            raise UserError(f"{flag}: must be > 0, got {value:g}")
    if args.data < args.nominal:
        raise UserError(f"--data: must be >= --nominal ({args.nominal:g} bit/s), got {args.data:g}")


def _as_dict(load: BusLoad) -> dict:
    return {
        "nominal_bitrate": load.nominal_bitrate,
        "data_bitrate": load.data_bitrate,
        "messages": [{
            "name": f.frame.name, "id": f.frame.frame_id, "bytes": f.frame.n_bytes,
            "fd": f.frame.fd, "brs": f.frame.brs, "rate_hz": f.frame.rate_hz,
            "nominal_rate_bits": [f.nominal_bits.nominal_bits, f.worst_bits.nominal_bits],
            "data_rate_bits": [f.nominal_bits.data_bits, f.worst_bits.data_bits],
            "load_nominal": f.nominal_load, "load_worst": f.worst_load,
        } for f in load.frames],
        "total_load_nominal": load.nominal_load,
        "total_load_worst": load.worst_load,
    }


def _print_table(load: BusLoad, title: str) -> None:
    data_phase = any(f.frame.brs for f in load.frames)     # classic frames have no data phase
    print(f"{title}: {bit_rate(load.nominal_bitrate)} nominal"
          + (f", {bit_rate(load.data_bitrate)} data" if data_phase else ""))
    print(f"{'message':22s} {'id':>5s} {'bytes':>5s} {'fmt':>6s} {'rate Hz':>8s} "
          f"{'bits nom+data (worst)':>24s} {'load %':>7s} {'worst %':>8s}")
    for f in load.frames:
        fmt = ("FD+BRS" if f.frame.brs else "FD") if f.frame.fd else "CAN"
        bits = (f"{f.nominal_bits.nominal_bits}+{f.nominal_bits.data_bits} "
                f"({f.worst_bits.nominal_bits}+{f.worst_bits.data_bits})")
        rate = f"{f.frame.rate_hz:g}" if f.frame.rate_hz else "event"
        print(f"{f.frame.name:22s} 0x{f.frame.frame_id:03X} {f.frame.n_bytes:5d} {fmt:>6s} {rate:>8s} "
              f"{bits:>24s} {100 * f.nominal_load:7.2f} {100 * f.worst_load:8.2f}")
    print(f"{'total':22s} {'':>5s} {'':>5s} {'':>6s} {'':>8s} {'':>24s} "
          f"{100 * load.nominal_load:7.2f} {100 * load.worst_load:8.2f}")


def main(args: argparse.Namespace) -> int:
    if args.tick_hz is None:
        args.tick_hz = CANOPEN_TICK_HZ if args.profile == PROFILE_CANOPEN else 1000.0
    _validate(args)
    if args.profile == PROFILE_CANOPEN:
        if args.classic or args.dbc:
            raise UserError("--classic, --dbc: not with --profile canopen (its schedule is the nodes' PDOs)")
        schedule = pdo_schedule(build_canopen_nodes(), 1.0 / args.tick_hz)
        title = f"CANopen profile: SYNC, PDOs and heartbeats of the nodes' dictionaries at {args.tick_hz:g} Hz"
    elif args.classic:
        schedule = classic_axes_schedule(tick_hz=args.tick_hz)
        title = "classic CANopen baseline (SYNC + 6 RPDO + 6 TPDO of 6 bytes per tick)"
    else:
        db = load_database(args.dbc)
        try:
            schedule = dbc_schedule(db, tick_hz=args.tick_hz)
        except ValueError as exc:
            raise UserError(f"--dbc: {exc}") from exc
        title = f"DBC schedule at {args.tick_hz:g} Hz tick"
    load = bus_load(schedule, args.nominal, args.data)
    if args.json:
        print(json.dumps(_as_dict(load), indent=2))
    else:
        _print_table(load, title)
    if args.profile == PROFILE_CANOPEN and load.nominal_load > 1.0:
        raise UserError(f"--tick-hz {args.tick_hz:g}: the CANopen schedule is over 100 % of the bus "
                        f"({100 * load.nominal_load:.1f} %): use a longer cycle (500 or 250 Hz on 1 Mbit/s)")
    return 0
