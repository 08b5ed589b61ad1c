"""Run a set of emulated nodes: stepped in lockstep in process, or served on a real bus.

* ``LockstepRunner(bus, nodes).step(now_s)``: whoever owns the nodes calls
  it once per tick with the emulated time (``weldemu run``: the lockstep
  clock's hand-off, after the controller's send). Every frame waiting on ``bus`` is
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
* ``serve_on_bus(nodes, bus, stop)``: ``weldemu nodes`` on a real bus. One
  bus object (on socketcan: one socket whose kernel filters are the union of
  the nodes' receive filters) and one thread: wait for a frame at most
  ``poll_period_s``, then a ``LockstepRunner`` step with the node clock:
  the same routing by the nodes' filters and the same drive bank as
  in-process. The node clock is the wall clock (seconds since start: the
  real-time case, where the nodes' watchdogs must catch a stalled
  controller), or the controller's SYNC count (``served.SyncClock``, for
  lockstep controllers: one step per SYNC, so the nodes' frames do not
  depend on the host's speed). A step sends its DriveFeedback last. ``stop``
  (a ``threading.Event``, set by the signal handlers) ends the loop, as does
  a bus that fails to receive (interface down: the error is returned, not
  raised, with the statistics so far); the bus is shut down on the way out.
"""
from __future__ import annotations

import collections
import itertools
import logging
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import can

from canbus import ids
from canbus.bus import STANDARD_ID_MASK, receive_filters
from canbus.codec import CellCodec
from canbus.errors import UserError
from canbus.nodes.bank import DriveBank
from canbus.nodes.base import CanNode, ReceivedFrame
from canbus.nodes.drive import DriveConfig, DriveNode
from canbus.nodes.faults import DRIVE_NAMES, NODE_NAMES, WPS_NAME, FaultSpec, faults_for
from canbus.nodes.served import SyncClock
from canbus.nodes.wps import WpsConfig, WpsNode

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

    def receivers(self, msg: can.Message) -> Sequence[CanNode]:
        """The nodes ``msg`` is delivered to (their receive filters admit it)."""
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
            if (bank is not None and bank.engaged and not msg.is_extended_id
                    and (unbanked := self._unbanked_routes.get(msg.arbitration_id & STANDARD_ID_MASK)) is not None
                    and bank.take(msg, now_s)):
                receivers = unbanked
            else:
                receivers = self.receivers(msg)
            frame = None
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
class NodeStats:
    """What one node did on a real bus: frames delivered to it, frames it sent, sends that failed."""

    received: int = 0
    sent: int = 0
    send_errors: int = 0


class _ServedBus:
    """The node process's bus as its own ``LockstepRunner`` (``self.runner``) sees it.

    ``wait`` blocks for the next frame (at most the poll period) and holds
    it for the next ``step``; the step's ``recv`` gives the held frames, then
    (``reads_bus``, the wall clock) whatever else waits on the bus, or
    nothing more (the SYNC clock: a step takes the frames up to its SYNC).
    Frames are counted per receiving node (the runner's routing) and per
    sender. A step sends its DriveFeedback frames last, after everything
    else the nodes sent in it (bank or Python drives alike): a controller
    holding the six answers to a SYNC has the step's other frames too. A
    send that fails (ENOBUFS on a full tx queue) is counted and dropped, as
    a node's CAN controller would drop it, and the others go on; sent frames
    go to the optional ``can.Logger``.
    """

    def __init__(self, bus: can.BusABC, nodes: Sequence[CanNode], logger: can.Logger | None,
                 reads_bus: bool = True) -> None:
        self._bus = bus
        self._held: collections.deque[can.Message] = collections.deque()
        self._reads_bus = reads_bus
        self._logger = logger
        self._feedback_ids = frozenset(ids.drive_feedback_id(j) for j in range(1, ids.JOINT_COUNT + 1))
        self._feedback: list[can.Message] = []      # this step's DriveFeedback, sent at its end
        self.stats = {node.name: NodeStats() for node in nodes}
        by_dbc_name = {dbc_node_name(node): self.stats[node.name] for node in nodes}
        # Every frame a node sends is a DBC message with that node as its one sender.
        self._sender_stats = {m.frame_id: by_dbc_name[sender] for m in nodes[0].codec.db.messages
                              for sender in m.senders if sender in by_dbc_name}
        self.runner = LockstepRunner(self, nodes)

    def wait(self, timeout_s: float) -> can.Message | None:
        """The next frame (``None``: none within ``timeout_s``), held for the next step."""
        msg = self._bus.recv(timeout=timeout_s)
        if msg is not None:
            self._held.append(msg)
        return msg

    def step(self, now_s: float) -> None:
        """A runner step at node time ``now_s``, its DriveFeedback sent last."""
        self.runner.step(now_s)
        feedback, self._feedback = self._feedback, []
        for msg in feedback:
            self._transmit(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self._held:
            msg = self._held.popleft()
        elif self._reads_bus:
            msg = self._bus.recv(timeout=timeout)
            if msg is None:
                return None
        else:
            return None
        for node in self.runner.receivers(msg):
            self.stats[node.name].received += 1
        return msg

    def send(self, msg: can.Message) -> None:
        if msg.arbitration_id in self._feedback_ids:
            self._feedback.append(msg)
        else:
            self._transmit(msg)

    def _transmit(self, msg: can.Message) -> None:
        stats = self._sender_stats[msg.arbitration_id]
        try:
            self._bus.send(msg)
        except can.CanError as exc:
            stats.send_errors += 1
            log.warning("send of 0x%03X failed: %s", msg.arbitration_id, exc)
            return
        stats.sent += 1
        if self._logger is not None:
            self._logger(msg)


def union_filters(nodes: Sequence[CanNode]) -> list[dict]:
    """python-can ``can_filters`` admitting every id any of ``nodes`` receives (the one socket's)."""
    filters = {f["can_id"]: f for node in nodes for f in receive_filters(dbc_node_name(node), node.codec.db)}
    return [filters[frame_id] for frame_id in sorted(filters)]


@dataclass
class ServeResult:
    """How a node server ended: per-node statistics, and the bus error that ended it (``None``: stopped)."""

    stats: dict[str, NodeStats]
    bus_error: str | None = None


def serve_on_bus(nodes: Sequence[CanNode], bus: can.BusABC, stop: threading.Event, log_path: str | None = None,
                 poll_period_s: float = DEFAULT_POLL_PERIOD_S, duration_s: float | None = None,
                 clock: SyncClock | None = None, wall_clock: Callable[[], float] = time.monotonic) -> ServeResult:
    """Serve ``nodes`` on ``bus`` until ``stop`` is set (or ``duration_s`` of node time passed).

    Node time is the wall clock (``wall_clock``, seconds since start;
    ``clock=None``: a step after every wait for a frame), or that of
    ``clock``, a ``served.SyncClock``: one step at time 0 (the boot-up),
    then one step per SYNC with the frames up to and including it, and the
    clock's dead-controller fallback, checked after every wait. ``bus``
    should admit ``union_filters(nodes)`` (frames of other ids are delivered
    to no node). ``log_path`` records every frame the nodes send with
    ``can.Logger`` (format from the suffix: ``.log`` candump, ``.asc``,
    ``.blf`` ...). A receive that fails (``can.CanError``: the interface
    went down, the bus was closed) ends the loop and is returned. The bus is
    shut down and the log flushed and closed on return, also when a node
    raises.
    """
    logger = can.Logger(log_path) if log_path else None
    served = _ServedBus(bus, nodes, logger, reads_bus=clock is None)
    t0 = wall_clock()
    now_s = 0.0
    bus_error = None
    try:
        if clock is not None:
            served.step(now_s)
        while not stop.is_set():
            try:      # sends that fail are counted by ``served``: an error here is a receive's
                msg = served.wait(poll_period_s)
                if clock is None:
                    now_s = wall_clock() - t0
                elif (step_s := clock.step_time(msg, wall_clock())) is None:
                    continue
                else:
                    now_s = step_s
                served.step(now_s)
            except can.CanError as exc:
                bus_error = str(exc)
                break
            if duration_s is not None and now_s >= duration_s:
                break
    finally:
        bus.shutdown()
        if logger is not None:
            logger.stop()
    return ServeResult(served.stats, bus_error)
