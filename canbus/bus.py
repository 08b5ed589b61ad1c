"""Open the cell's bus through python-can, and the receive filters of each node.

``open_bus`` takes the interface from its argument, else from python-can's
own configuration (``can.rc``, ``CAN_INTERFACE``/``CAN_CHANNEL``/``CAN_CONFIG``
environment, ``~/.canrc`` / ``can.conf`` files), else ``weldemu-lockstep``
(``canbus.lockstep``): the embedded default, an in-process bus on which
every participant opened with the same channel name sees every other's
frames, as on python-can's ``virtual`` interface, which works too.
``socketcan`` defaults to ``vcan0``; any other python-can interface
(``slcan`` over pyserial, ``pcan``, ``kvaser``, ...) gets the channel and
extra keyword configuration as given.

Receive filters are derived from the DBC's receiver lists: node ``Drive3``
gets exactly the 11-bit ids of the messages that name ``Drive3`` as a
receiver. On socketcan these become kernel filters (the process only wakes
for its ids); elsewhere python-can applies them in software.
"""
from __future__ import annotations

import argparse
from typing import Any

import can
from can.util import load_environment_config, load_file_config
from cantools.database.can import Database

from canbus import ids
from canbus.codec import load_database
from canbus.errors import UserError
from canbus.lockstep import INTERFACE_NAME as LOCKSTEP_INTERFACE

DEFAULT_INTERFACE = LOCKSTEP_INTERFACE
IN_PROCESS_INTERFACES = frozenset((LOCKSTEP_INTERFACE, "virtual"))
DEFAULT_CHANNELS = {LOCKSTEP_INTERFACE: "weldcell", "virtual": "weldcell", "socketcan": "vcan0"}
STANDARD_ID_MASK = 0x7FF
SLCAN_FD_CLOCK_HZ = 80_000_000   # any clock that realises 1M/5M; slcan sends only the two rates

CONTROLLER_NODE = "Controller"
WPS_NODE = "Wps"


def drive_node(joint: int) -> str:
    """DBC node name of the drive of ``joint`` (1..6): ``Drive<joint>``."""
    ids.drive_node_id(joint)  # validates the joint number
    return f"Drive{joint}"


def receive_filters(node: str, db: Database | None = None) -> list[dict[str, Any]]:
    """python-can ``can_filters`` admitting exactly the standard ids ``node`` receives.

    ``node`` is a DBC node name (``Controller``, ``Drive1``..``Drive6``,
    ``Wps``); the ids are those of the messages listing it as a receiver.
    Raises ``UserError`` for a node not in the DBC.
    """
    db = db if db is not None else load_database()
    names = [n.name for n in db.nodes]
    if node not in names:
        raise UserError(f"node: {node!r} is not a DBC node ({', '.join(names)})")
    return [{"can_id": m.frame_id, "can_mask": STANDARD_ID_MASK, "extended": False}
            for m in sorted(db.messages, key=lambda m: m.frame_id) if node in m.receivers]


def configured_interface() -> str:
    """The interface python-can's own configuration names, else ``DEFAULT_INTERFACE``."""
    for source in (can.rc, load_environment_config(), load_file_config()):
        value = source.get("interface") or source.get("bustype")
        if value:
            return str(value)
    return DEFAULT_INTERFACE


def open_bus(interface: str | None = None, channel: str | int | None = None, *, fd: bool = True,
             receive_own_messages: bool = False, can_filters: list[dict[str, Any]] | None = None,
             bitrate: int | None = None, data_bitrate: int | None = None, **config: Any) -> can.BusABC:
    """Open a python-can bus for the cell (CAN FD by default).

    ``interface``/``channel`` default as described in the module docstring.
    ``bitrate``/``data_bitrate`` (bit/s) are passed only when given, for
    interfaces that configure their controller (socketcan and vcan take
    theirs from ``ip link``). Extra ``config`` goes to ``can.Bus`` unchanged.
    Any failure to open raises ``UserError``:
    ``cannot open socketcan channel vcan0: [Errno 97] ...``.
    """
    chosen = interface or configured_interface()
    given: dict[str, Any] = {"interface": chosen, **config}
    if channel is not None:
        given["channel"] = channel
    if bitrate is not None:
        given["bitrate"] = bitrate
    if data_bitrate is not None:
        given["data_bitrate"] = data_bitrate
    try:
        merged = dict(can.util.load_config(config=given))
    except (can.CanInterfaceNotImplementedError, ValueError, TypeError) as exc:
        raise UserError(f"interface: cannot use {chosen!r}: {exc}") from exc
    if merged.get("channel") is None and chosen in DEFAULT_CHANNELS:
        merged["channel"] = DEFAULT_CHANNELS[chosen]
    if chosen == "virtual" and fd:
        merged.setdefault("protocol", can.CanProtocol.CAN_FD)      # the lockstep bus takes ``fd`` itself
    if chosen == "slcan" and fd and merged.get("data_bitrate"):
        # python-can's slcan speaks CAN FD (the CANable 2.0 firmware's commands, 2 or 5 Mbit/s
        # data phase) only when given a BitTimingFd; it reads the two bit rates from it.
        merged["timing"] = can.BitTimingFd.from_sample_point(
            f_clock=SLCAN_FD_CLOCK_HZ, nom_bitrate=int(merged.pop("bitrate", None) or 1_000_000),
            nom_sample_point=80.0, data_bitrate=int(merged.pop("data_bitrate")), data_sample_point=80.0)
    merged.update(fd=fd, receive_own_messages=receive_own_messages, can_filters=can_filters)
    try:
        return can.Bus(**merged)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise UserError(f"cannot open {chosen} channel {merged.get('channel')}: {detail}") from exc


#: The cell's wire formats (issue #22): its own CAN FD contract (dbc/weld_cell.dbc), or classic CANopen
#: CiA 301/402 (docs/canopen.md).
PROFILE_FD_CELL = "fd-cell"
PROFILE_CANOPEN = "canopen"
PROFILES = (PROFILE_FD_CELL, PROFILE_CANOPEN)


def add_profile_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--profile fd-cell|canopen`` (default fd-cell)."""
    parser.add_argument("--profile", choices=PROFILES, default=PROFILE_FD_CELL,
                        help=f"bus profile: {PROFILE_FD_CELL} (the cell's CAN FD frames, default) or "
                             f"{PROFILE_CANOPEN} (classic CANopen CiA 301/402, docs/canopen.md)")


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the bus flags every bus-using command shares."""
    group = parser.add_argument_group("bus")
    group.add_argument("--interface", default=None,
                       help=f"python-can interface ({LOCKSTEP_INTERFACE}, virtual, socketcan, slcan, pcan, ...); "
                            f"default: {LOCKSTEP_INTERFACE} where the nodes run in this process, else python-can's "
                            f"config/environment, else {LOCKSTEP_INTERFACE}")
    group.add_argument("--channel", default=None,
                       help=f"channel (default {DEFAULT_CHANNELS['socketcan']} for socketcan, "
                            f"{DEFAULT_CHANNELS['virtual']!r} for the in-process buses)")
    group.add_argument("--bitrate", type=int, default=None, metavar="BIT_S",
                       help="nominal bit rate, for interfaces that set it (not socketcan)")
    group.add_argument("--data-bitrate", type=int, default=None, metavar="BIT_S",
                       help="CAN FD data-phase bit rate, for interfaces that set it")
    group.add_argument("--fd", action=argparse.BooleanOptionalAction, default=True,
                       help="CAN FD frames (default on)")


def bus_from_args(args: argparse.Namespace, *, receive_own_messages: bool = False,
                  can_filters: list[dict[str, Any]] | None = None, **config: Any) -> can.BusABC:
    """``open_bus`` with the flags added by ``add_bus_arguments``."""
    for name in ("bitrate", "data_bitrate"):
        value = getattr(args, name)
        if value is not None and value <= 0:
            raise UserError(f"--{name.replace('_', '-')}: must be > 0 bit/s, got {value}")
    return open_bus(args.interface, args.channel, fd=args.fd, receive_own_messages=receive_own_messages,
                    can_filters=can_filters, bitrate=args.bitrate, data_bitrate=args.data_bitrate, **config)
