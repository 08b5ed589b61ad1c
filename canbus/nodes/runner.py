"""Run a set of emulated nodes: stepped in lockstep, or as threads on a real bus.

* ``LockstepRunner(bus, nodes).step(now_s)``: the controller's loop calls it
  once per tick with the emulated time. Every frame waiting on ``bus`` is
  given (``receive``, in arrival order) to every node whose receive
  filters admit it, as on the real bus where each node has its own socket
  with the filters of ``canbus.bus.receive_filters`` (``filtered=False``:
  every node gets every frame, for tests of a node's own checks); the
  codec's verdicts on a frame are worked out once for all its receivers
  (``base.ReceivedFrame``). Then every node is polled and its frames are
  sent on ``bus``. No wall clock, no threads: the same inputs give the same
  frames. Drives in their steady state are served by the C drive bank
  (``canbus.nodes.bank``, same frames); while it is engaged their Python
  objects lag behind, until ``hand_back()``.
* ``run_on_buses(nodes, open_bus, stop)``: one thread and one bus object per
  node (on socketcan: one socket with kernel filters for the node's ids). A
  thread waits for a frame at most ``poll_period_s``, hands it to its node
  with the node clock (seconds since start, ``time.monotonic``), polls the
  node and sends what it returns. Received SYNCs therefore step the drives;
  the wall clock drives heartbeats and watchdogs. ``stop`` (a
  ``threading.Event``) ends the threads; buses are shut down on the way out.
"""
from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import can

from canbus.bus import STANDARD_ID_MASK, receive_filters
from canbus.codec import CellCodec
from canbus.nodes.bank import DriveBank
from canbus.nodes.base import CanNode, ReceivedFrame
from canbus.nodes.drive import DriveConfig, DriveNode
from canbus.nodes.faults import DRIVE_NAMES, NODE_NAMES, WPS_NAME, FaultSpec, faults_for
from canbus.nodes.wps import WpsConfig, WpsNode
from weldemu.errors import UserError

log = logging.getLogger(__name__)

DEFAULT_POLL_PERIOD_S = 0.001


def parse_only(text: str | None) -> tuple[str, ...]:
    """Node names of a ``--only`` list (``drive3,wps``); ``None`` means all nodes."""
    if text is None:
        return NODE_NAMES
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    for name in names:
        if name not in NODE_NAMES:
            raise UserError(f"--only: unknown node {name!r} (expected some of {', '.join(NODE_NAMES)})")
    if not names:
        raise UserError("--only: empty node list")
    return tuple(dict.fromkeys(names))


def build_nodes(codec: CellCodec, names: Sequence[str] = NODE_NAMES, faults: Iterable[FaultSpec] = (),
                drive_config: DriveConfig | None = None, wps_config: WpsConfig | None = None,
                initial_positions_rad: Sequence[float] | None = None) -> list[CanNode]:
    """The nodes ``names`` (drives in joint order, then the WPS) with their injected faults.

    A fault spec for a node that is not built raises ``UserError`` (it would
    silently do nothing).
    """
    faults = tuple(faults)
    for spec in faults:
        if spec.node not in names:
            raise UserError(f"--inject {spec}: node {spec.node} is not run (--only {','.join(names)})")
    nodes: list[CanNode] = []
    for joint, name in enumerate(DRIVE_NAMES, start=1):
        if name in names:
            q0 = 0.0 if initial_positions_rad is None else float(initial_positions_rad[joint - 1])
            nodes.append(DriveNode(joint, codec, drive_config, faults_for(name, faults), q0))
    if WPS_NAME in names:
        nodes.append(WpsNode(codec, wps_config, faults_for(WPS_NAME, faults)))
    return nodes


def dbc_node_name(node: CanNode) -> str:
    """The DBC node (``Drive3``, ``Wps``) of an emulated node, for its receive filters."""
    return node.name.capitalize()


class LockstepRunner:
    """Steps ``nodes`` on one bus object with the caller's time (see the module docstring)."""

    def __init__(self, bus: can.BusABC, nodes: Sequence[CanNode], filtered: bool = True,
                 bank: bool = True) -> None:
        self.bus = bus
        self.nodes = tuple(nodes)
        self.filtered = filtered
        # Standard id -> the nodes whose filters admit it, in node order (the
        # filters are exact 11-bit ids: can_mask 0x7FF, standard frames only).
        routes: dict[int, list[CanNode]] = {}
        for node in self.nodes:
            for f in receive_filters(dbc_node_name(node), node.codec.db):
                routes.setdefault(f["can_id"] & f["can_mask"], []).append(node)
        self._routes = {frame_id: tuple(targets) for frame_id, targets in routes.items()}
        #: The steady-state drives' C fast path (``canbus.nodes.bank``; ``None``: the Python drives
        #: do all the work). Only with filters: unfiltered runs test a node's own checks.
        self.bank = DriveBank.for_nodes(self.nodes) if filtered and bank else None
        banked = frozenset(self.bank.drives) if self.bank is not None else frozenset()
        # Per id the receivers left when the bank has taken a frame, for the ids the bank's drives take.
        self._unbanked_routes = {frame_id: tuple(n for n in targets if n not in banked)
                                 for frame_id, targets in self._routes.items() if banked.intersection(targets)}
        self._banked = tuple(node in banked for node in self.nodes)
        # The nodes after the banked drives, when those lead the node list (the usual case): a step
        # whose banked drives send only their feedback sends it, then polls just these.
        leading = len(banked)
        self._after_bank = self.nodes[leading:] if banked and all(self._banked[:leading]) else None

    def hand_back(self) -> None:
        """Bring the banked drives' Python state up to date (the drive bank, if engaged, gives it back;
        the next ``step`` takes the drives over again): call before inspecting the drive objects."""
        if self.bank is not None and self.bank.engaged:
            self.bank.release()

    def _receivers(self, msg: can.Message) -> Sequence[CanNode]:
        if not self.filtered:
            return self.nodes
        if msg.is_extended_id:
            return ()
        return self._routes.get(msg.arbitration_id & STANDARD_ID_MASK, ())

    def step(self, now_s: float) -> list[can.Message]:
        """Deliver every waiting frame, poll every node, send and return their frames."""
        bus = self.bus
        bank = self.bank
        if bank is not None and not bank.engaged:
            bank.engage()
        while (msg := bus.recv(timeout=0)) is not None:
            frame = None
            receivers = self._receivers(msg)
            if (bank is not None and bank.engaged and not msg.is_extended_id
                    and (unbanked := self._unbanked_routes.get(msg.arbitration_id & STANDARD_ID_MASK)) is not None
                    and bank.take(msg, now_s)):
                receivers = unbanked
            for node in receivers:
                if frame is None or frame.codec is not node.codec:     # one, when the nodes share a codec
                    frame = ReceivedFrame(msg, node.codec)
                node.receive(frame, now_s)
        if bank is not None and bank.engaged and bank.timers_due(now_s):
            bank.release()
        engaged = bank is not None and bank.engaged
        direct = bank.feedback_to_send(now_s) if engaged and self._after_bank is not None else None
        if direct is not None:      # the banked drives send only their feedback: poll the others
            sent = direct
            for msg in sent:
                bus.send(msg)
            polled = zip(self._after_bank, itertools.repeat(False))
        else:
            if engaged:
                bank.queue_pending()
            sent = []
            polled = zip(self.nodes, self._banked)
        for node, banked in polled:
            out = node.poll(now_s, timers=not (engaged and banked))
            for msg in out:
                bus.send(msg)
            sent += out
        if engaged and direct is None:
            bank.rearm_beats()
        return sent


@dataclass
class ThreadStats:
    """What one node's thread did."""

    received: int = 0
    sent: int = 0
    send_errors: int = 0
    errors: list[str] = field(default_factory=list)


class _SharedLogger:
    """One python-can Logger fed by several threads (the frames the nodes send)."""

    def __init__(self, path: str | None) -> None:
        self._logger = can.Logger(path) if path else None
        self._lock = threading.Lock()

    def __call__(self, msg: can.Message) -> None:
        if self._logger is not None:
            with self._lock:
                self._logger(msg)

    def close(self) -> None:
        if self._logger is not None:
            with self._lock:
                self._logger.stop()


def _serve(node: CanNode, bus: can.BusABC, stop: threading.Event, t0: float, poll_period_s: float,
           record: Callable[[can.Message], None], stats: ThreadStats) -> None:
    try:
        while not stop.is_set():
            msg = bus.recv(timeout=poll_period_s)
            now_s = time.monotonic() - t0
            if msg is not None:
                stats.received += 1
                node.on_message(msg, now_s)
            for out in node.poll(now_s):
                try:
                    bus.send(out)
                except can.CanError as exc:   # e.g. ENOBUFS on a full tx queue: drop, count, go on
                    stats.send_errors += 1
                    log.warning("%s: send failed: %s", node.name, exc)
                    continue
                stats.sent += 1
                record(out)
    except Exception as exc:  # a thread must report, not vanish
        stats.errors.append(f"{type(exc).__name__}: {exc}")
        log.exception("%s: stopped by an error", node.name)
        stop.set()
    finally:
        bus.shutdown()


def run_on_buses(nodes: Sequence[CanNode], open_bus: Callable[[CanNode], can.BusABC], stop: threading.Event,
                 log_path: str | None = None, poll_period_s: float = DEFAULT_POLL_PERIOD_S,
                 duration_s: float | None = None) -> dict[str, ThreadStats]:
    """Serve every node on its own bus until ``stop`` is set (or ``duration_s`` passed).

    ``open_bus(node)`` opens that node's bus (with its receive filters).
    ``log_path`` records every frame the nodes send with ``can.Logger``
    (format from the suffix: ``.log`` candump, ``.asc``, ``.blf`` ...),
    flushed and closed on return. Returns the per-node statistics.
    """
    buses = []
    try:
        for node in nodes:
            buses.append(open_bus(node))
    except BaseException:
        for bus in buses:
            bus.shutdown()
        raise
    record = _SharedLogger(log_path)
    stats = {node.name: ThreadStats() for node in nodes}
    t0 = time.monotonic()
    threads = [threading.Thread(target=_serve, name=f"node-{node.name}", daemon=True,
                                args=(node, bus, stop, t0, poll_period_s, record, stats[node.name]))
               for node, bus in zip(nodes, buses)]
    for thread in threads:
        thread.start()
    try:
        if duration_s is None:
            while not stop.wait(0.1):
                pass
        else:
            stop.wait(duration_s)
    finally:
        stop.set()
        for thread in threads:
            thread.join()
        record.close()
    return stats
