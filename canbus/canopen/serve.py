"""The CANopen profile's nodes on a bus (``weldemu nodes --profile canopen``) and their PDO schedule.

* ``build_canopen_nodes``: the drives of joints 1..6 (node ids 2..7,
  ``CanopenDrive``) and the power source (node 8, ``CanopenWps``).
* ``serve_canopen(nodes, bus, stop)``: one bus object, one thread: the nodes'
  boot-up at node time 0, then wait for a frame at most ``poll_period_s``,
  hand it to every node (a CANopen node picks its frames by COB-id, and a
  master may remap those, so there are no static receive filters), poll every
  node and send what it returns. Node time is the wall clock since the start
  (the watchdogs 0x1006/0x1016 must catch a stalled master). Classic frames
  only: the bus is opened without FD by the caller.
* ``pdo_schedule(nodes, cycle_s)``: the periodic frames of the nodes' PDO
  configuration for ``canbus.busload``: SYNC every cycle, each valid
  synchronous PDO (transmission type n: every n-th SYNC) with its mapped
  length, event-driven PDOs (254/255) as rate 0, each node's heartbeat at
  0x1017. The master's own heartbeat and SDO traffic are not counted.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Sequence

import can

from canbus import ids
from canbus.busload import ScheduledFrame
from canbus.canopen.dictionaries import COB_ID_INVALID
from canbus.canopen.drive import CanopenDrive
from canbus.canopen.node import CanopenNode
from canbus.canopen.pdo import CAN_ID_MASK, MAPPING_OFFSET, RPDO_COMM, TPDO_COMM
from canbus.canopen.wps import CanopenWps
from canbus.nodes.drive import DriveConfig
from canbus.errors import UserError
from canbus.nodes.faults import DRIVE_NAMES, NODE_NAMES, WPS_NAME, FaultKind, FaultSpec, faults_for
from canbus.nodes.runner import DEFAULT_POLL_PERIOD_S, NodeStats, ServeResult
from canbus.nodes.wps import WpsConfig

_SYNCHRONOUS_MAX = 240


#: The injections the CANopen nodes take: the power source's sequence faults.
CANOPEN_FAULT_KINDS = frozenset({FaultKind.IGNITION_FAIL, FaultKind.ARC_LOSS, FaultKind.WIRE_STICK,
                                 FaultKind.GAS_FAULT})


def build_canopen_nodes(names: Sequence[str] = NODE_NAMES, drive_config: DriveConfig | None = None,
                        wps_config: WpsConfig | None = None, initial_positions_rad: Sequence[float] | None = None,
                        faults: Iterable[FaultSpec] = ()) -> list[CanopenNode]:
    """The CANopen nodes ``names`` (``drive1``..``drive6``, ``wps``): drives in joint order, then the WPS.

    ``faults``: only the power source's sequence faults (``CANOPEN_FAULT_KINDS``), else ``UserError``,
    as for a fault on a node not built."""
    faults = tuple(faults)
    for spec in faults:
        if spec.kind not in CANOPEN_FAULT_KINDS:
            raise UserError(f"--inject {spec}: with --profile canopen only the power source's "
                            f"{', '.join(sorted(k.value for k in CANOPEN_FAULT_KINDS))}")
        if spec.node not in names:
            raise UserError(f"--inject {spec}: node {spec.node} is not run (--only {','.join(names)})")
    nodes: list[CanopenNode] = []
    for joint, name in enumerate(DRIVE_NAMES, start=1):
        if name in names:
            q0 = 0.0 if initial_positions_rad is None else float(initial_positions_rad[joint - 1])
            nodes.append(CanopenDrive(joint, drive_config, q0))
    if WPS_NAME in names:
        nodes.append(CanopenWps(wps_config, faults_for(WPS_NAME, faults)))
    return nodes


def serve_canopen(nodes: Sequence[CanopenNode], bus: can.BusABC, stop: threading.Event, log_path: str | None = None,
                  poll_period_s: float = DEFAULT_POLL_PERIOD_S, duration_s: float | None = None,
                  wall_clock: Callable[[], float] = time.monotonic) -> ServeResult:
    """Serve ``nodes`` on ``bus`` until ``stop`` is set or ``duration_s`` of node time passed (see the
    module docstring). ``received`` counts the frames handed to a node; a failed send is counted and
    dropped; a failed receive ends the loop and is returned. ``log_path`` records the frames the nodes
    send (``can.Logger``). The bus is shut down on return."""
    logger = can.Logger(log_path) if log_path else None
    stats = {node.name: NodeStats() for node in nodes}
    t0 = wall_clock()
    bus_error = None

    def step(msg: can.Message | None, now_s: float) -> None:
        for node in nodes:
            if msg is not None:
                stats[node.name].received += 1
                node.on_message(msg, now_s)
        for node in nodes:
            for out in node.poll(now_s):
                try:
                    bus.send(out)
                except can.CanError:
                    stats[node.name].send_errors += 1
                    continue
                stats[node.name].sent += 1
                if logger is not None:
                    logger(out)

    try:
        step(None, 0.0)
        while not stop.is_set():
            try:
                msg = bus.recv(timeout=poll_period_s)
                now_s = wall_clock() - t0
                step(msg, now_s)
            except can.CanError as exc:
                bus_error = str(exc)
                break
            if duration_s is not None and now_s >= duration_s:
                break
    finally:
        bus.shutdown()
        if logger is not None:
            logger.stop()
    return ServeResult(stats, bus_error)


def pdo_schedule(nodes: Sequence[CanopenNode], cycle_s: float) -> list[ScheduledFrame]:
    """The classic frames of the nodes' PDO and heartbeat configuration at SYNC period ``cycle_s``."""
    if not cycle_s > 0:
        raise ValueError(f"cycle_s: must be > 0, got {cycle_s}")
    frames = [ScheduledFrame("SYNC", ids.SYNC_ID, 0, False, False, 1.0 / cycle_s)]
    for node in nodes:
        store = node.store
        for first, last, kind in ((*RPDO_COMM, "RPDO"), (*TPDO_COMM, "TPDO")):
            comm_indices = sorted(o.index for o in store.dictionary if first <= o.index <= last)
            for n, comm in enumerate(comm_indices, start=1):
                cob_id = int(store[comm, 1])
                if cob_id & COB_ID_INVALID:
                    continue
                mapping = comm + MAPPING_OFFSET
                n_bytes = sum((int(store[mapping, s]) & 0xFF) // 8 for s in range(1, int(store[mapping, 0]) + 1))
                every = int(store[comm, 2])
                rate_hz = 1.0 / (every * cycle_s) if 1 <= every <= _SYNCHRONOUS_MAX else 0.0
                frames.append(ScheduledFrame(f"{kind}{n}_{node.name}", cob_id & CAN_ID_MASK, n_bytes, False, False,
                                             rate_hz))
        period_ms = int(store[0x1017, 0])
        if period_ms:
            frames.append(ScheduledFrame(f"Heartbeat_{node.name}", ids.heartbeat_id(node.node_id), 1, False, False,
                                         1000.0 / period_ms))
    return frames
