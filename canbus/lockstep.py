"""``weldemu-lockstep``: python-can's in-process bus for lockstep runs (``can.Bus(interface="weldemu-lockstep")``).

Every bus object opened on the same channel (any hashable name) receives
the frames every other one sends, as on python-can's ``virtual`` interface,
and python-can's own ``BusABC.recv`` applies each object's ``can_filters``
(``can_id``/``can_mask``/``extended``). The hand-over is what differs, and
why this interface exists: a sent frame is delivered to every receiver as
the very ``can.Message`` the sender passed, in send order, with no copy, no
lock and no wall-clock stamp (``virtual`` deep-copies a frame per receiver,
stamps it with ``time.time()`` and passes it through a locked queue, which
costs more than the tick's computation). So a frame keeps the timestamp,
channel and flags its sender gave it, senders do not change a frame once
sent, and receivers treat frames as read-only; the cell's codec builds a
fresh frame for every send. With ``receive_own_messages`` the sender gets
a shallow copy with ``is_rx`` False, as on ``virtual``.

The lockstep loop polls (``recv(timeout=0)``), which takes no lock; a
receive with a timeout waits for a frame sent from another thread.
``python-can`` finds the class through the ``can.interface`` entry point of
weldemu's package metadata.
"""
from __future__ import annotations

import collections
import copy
import threading
import time
from collections.abc import Hashable
from typing import Any

import can

INTERFACE_NAME = "weldemu-lockstep"


class _Channel:
    """The buses open on one channel, as a tuple replaced (under the module lock) when one opens or
    closes, so that a send iterates over a fixed set without a lock."""

    def __init__(self) -> None:
        self.buses: tuple[LockstepBus, ...] = ()


_channels: dict[Hashable, _Channel] = {}
_channels_lock = threading.Lock()


class LockstepBus(can.BusABC):
    """One participant of an in-process channel (see the module docstring)."""

    def __init__(self, channel: Hashable = "weldcell", can_filters: can.typechecking.CanFilters | None = None,
                 receive_own_messages: bool = False, fd: bool = True, **kwargs: Any) -> None:
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        self.channel_id = channel
        self.channel_info = f"weldemu lockstep channel {channel!r}"
        self.receive_own_messages = receive_own_messages
        self._can_protocol = can.CanProtocol.CAN_FD if fd else can.CanProtocol.CAN_20
        self._queue: collections.deque[can.Message] = collections.deque()
        self._arrived = threading.Condition(threading.Lock())
        self._waiting = 0       # receivers blocked in _recv_internal: a send wakes them only then
        self._open = True
        with _channels_lock:
            self._channel = _channels.setdefault(channel, _Channel())
            self._channel.buses += (self,)

    def _check_open(self) -> None:
        if not self._open:
            raise can.CanOperationError(f"{self.channel_info}: the bus is shut down")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver ``msg`` itself to every other bus of the channel, in their opening order."""
        self._check_open()
        for bus in self._channel.buses:
            if bus is self:
                if not self.receive_own_messages:
                    continue
                frame = copy.copy(msg)
                frame.is_rx = False
            else:
                frame = msg
            bus._queue.append(frame)
            if bus._waiting:
                with bus._arrived:
                    bus._arrived.notify_all()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        self._check_open()
        queue = self._queue
        try:
            return queue.popleft(), False
        except IndexError:
            if timeout is not None and timeout <= 0:
                return None, False
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._arrived:
            # Counted before the queue is looked at again: a sender that appends after this look
            # sees the count and notifies, and cannot do so before this thread waits (the lock).
            self._waiting += 1
            try:
                while not queue:
                    remaining = None if deadline is None else deadline - time.monotonic()
                    if remaining is not None and remaining <= 0:
                        return None, False
                    self._arrived.wait(remaining)
                    self._check_open()
            finally:
                self._waiting -= 1
        try:
            return queue.popleft(), False
        except IndexError:      # another thread reading this bus object took it
            return None, False

    def shutdown(self) -> None:
        super().shutdown()
        if not self._open:
            return
        self._open = False
        with _channels_lock:
            self._channel.buses = tuple(bus for bus in self._channel.buses if bus is not self)
            if not self._channel.buses:
                del _channels[self.channel_id]
        with self._arrived:
            self._arrived.notify_all()
