"""The cell a controller runs against: its bus, the in-process nodes, the frame log.

``weldemu run`` builds one :class:`Cell` for one program, ``weldemu serve``
one for a whole session of runs; both get their controllers from
:meth:`Cell.controller`. On an in-process bus (the default
``weldemu-lockstep``, ``canbus.lockstep``, or python-can's ``virtual``) the
cell opens a private channel and a second bus object for the emulated
nodes, whose runner the controller's clock hands every tick to
(``TickClock.hand_off``); with ``no_nodes`` the nodes run elsewhere on a
real bus (``weldemu nodes``).
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
from collections.abc import Sequence

from canbus.bus import DEFAULT_CHANNELS, DEFAULT_INTERFACE, IN_PROCESS_INTERFACES, bus_from_args, configured_interface, open_bus
from canbus.codec import CellCodec
from canbus.errors import UserError
from canbus.io import LOG_EPOCH_S, FrameRecorder
from canbus.nodes.drive import DriveConfig
from canbus.nodes.base import CanNode
from canbus.nodes.faults import FaultSpec, parse_faults
from canbus.nodes.runner import LockstepRunner, build_nodes
from canbus.nodes.wps import WpsConfig
from firmware_py.clock import TickClock
from firmware_py.controller import HEARTBEAT_TIMEOUT_S, Controller
from firmware_py.preflight import FlightPlan


def nodes_for(plan: FlightPlan, codec: CellCodec, faults: Sequence[FaultSpec] = ()) -> list[CanNode]:
    """The emulated nodes as the program sets them up: the power source's preflow, burnback and
    postflow, the drives' control cycle = the SYNC period (CiA 301 0x1006, which a master sets),
    every drive at the plan's home."""
    program = plan.program
    wps = dataclasses.replace(WpsConfig(), preflow_s=program.arc.preflow_s,
                              burnback_s=program.arc.burnback_s, postflow_s=program.arc.postflow_s)
    drive = DriveConfig(cycle_s=program.motion.tick_s)
    return build_nodes(codec, faults=faults, drive_config=drive, wps_config=wps,
                       initial_positions_rad=plan.q_home_rad)


_private_channel_numbers = itertools.count(1)


class Cell:
    """See the module docstring. ``args`` carries the bus flags of ``add_bus_arguments``."""

    def __init__(self, args: argparse.Namespace, *, no_nodes: bool = False, inject: Sequence[str] = (),
                 log_path: str | None = None, feedback_timeout_s: float = 0.05,
                 heartbeat_timeout_s: float = HEARTBEAT_TIMEOUT_S) -> None:
        # In-process nodes run on an in-process bus unless --interface says otherwise: a python-can
        # configuration (CAN_INTERFACE, ~/.canrc) names the user's real bus, where --no-nodes goes.
        interface = args.interface = args.interface or (configured_interface() if no_nodes else DEFAULT_INTERFACE)
        in_process = interface in IN_PROCESS_INTERFACES
        if no_nodes and in_process:
            raise UserError(f"--no-nodes: the {interface} bus is in-process; give --interface socketcan (or another) "
                            "to reach nodes running elsewhere")
        if no_nodes and inject:
            raise UserError("--inject: acts on in-process nodes; pass it to weldemu nodes instead")
        # The name logs and reports carry: the one given, else the interface's default. An in-process
        # bus with no channel given opens a private one under the hood (no other cell of this process
        # shares it), but its logs name the default, so two runs of one program log the same bytes.
        self.channel_name = args.channel or DEFAULT_CHANNELS.get(interface)
        if in_process and args.channel is None:
            args.channel = f"weldemu-private-{next(_private_channel_numbers)}"
        self.codec = CellCodec()
        self.no_nodes = no_nodes
        self.feedback_timeout_s = feedback_timeout_s
        self.heartbeat_timeout_s = heartbeat_timeout_s
        self._faults = parse_faults(inject)
        self.bus = bus_from_args(args)
        self.node_bus = None
        self.runner: LockstepRunner | None = None     # the in-process nodes of the current controller
        self.recorder: FrameRecorder | None = None
        self._current: Controller | None = None
        self._log_error: str | None = None
        self._log_path = log_path
        try:
            if not no_nodes:
                self.node_bus = open_bus(interface, args.channel, fd=args.fd) if in_process else bus_from_args(args)
        except BaseException:
            self.close()
            raise

    def _log_time(self) -> float:
        return LOG_EPOCH_S + (self._current.now_s() if self._current is not None else 0.0)

    def controller(self, plan: FlightPlan, clock: TickClock, *, lockstep: bool) -> Controller:
        """A controller for ``plan`` on this cell, ticking on ``clock``. In-process nodes are built fresh
        at the plan's home, and ``clock`` hands each tick to their runner (:attr:`runner`), which
        delivers the tick's frames to them and sends their answers."""
        self.runner = None
        if self.node_bus is not None:
            self.runner = LockstepRunner(self.node_bus, nodes_for(plan, self.codec, self._faults))
        clock.hand_off = None if self.runner is None else self.runner.step
        if self._log_path and self.recorder is None and self._log_error is None:
            # Opened once the nodes are built: a refused injection leaves no log file behind.
            self.recorder = FrameRecorder(self._log_path, clock=self._log_time, deferred=True,
                                          channel=self.channel_name)
        recorder = self.recorder if self.recorder is not None and self.recorder.error is None else None
        ctrl = Controller(plan, self.bus, clock, codec=self.codec, recorder=recorder,
                          lockstep=lockstep, feedback_timeout_s=self.feedback_timeout_s,
                          channel_name=self.channel_name, heartbeat_timeout_s=self.heartbeat_timeout_s)
        self._current = ctrl
        return ctrl

    @property
    def log_error(self) -> str | None:
        """Why the frame log is incomplete (the disk refused a write), else None."""
        return self.recorder.error if self.recorder is not None else self._log_error

    def close(self) -> None:
        """Flush the log as far as the disk allows and shut the buses down; raises nothing."""
        recorder, self.recorder = self.recorder, None
        if recorder is not None:
            try:
                recorder.stop()
            except OSError as exc:
                recorder.abandon(f"{recorder.path}: {exc.strerror or exc}")
            self._log_error = recorder.error
        for bus in (self.bus, self.node_bus):
            if bus is not None:
                try:
                    bus.shutdown()
                except Exception:       # noqa: BLE001 - closing on the way out: nothing left to save
                    pass
        self.node_bus = None
