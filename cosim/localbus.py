"""``rbs_local``: a zero-copy in-process CAN bus, registered as a python-can interface.

python-can's ``virtual`` interface deep-copies every frame for every receiver, which alone
caps a 100 Hz loop with eight nodes near ten times real time. This bus hands the same
``can.Message`` object to each receiver whose filters accept its ID (routes are computed
once per ID), so a send costs a few dictionary look-ups. Receivers must treat frames as
read-only (the node runtime does: hooks that change a frame return a copy).

Any python-can tool can open it in the same process: ``can.Bus(interface="rbs_local",
channel="rbs")``. Channels are process-local; frames carry the sender's timestamp.

A lockstep kernel that holds every bus of a channel may clock it (`clock`): each frame sent
is then logged once, with its sender, in the order sent, and the kernel hands a tick's log
to the receivers itself (`cosim.lockstep`), by the same routes.
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any

import can
from can import BusABC, Message


class _Channel:
    """The buses sharing one channel name, and the route of each frame ID."""

    def __init__(self):
        self.buses: list[LocalBus] = []
        # the receivers of each ID: standard IDs keyed by the number, extended by (number, True)
        self.routes: dict[int | tuple[int, bool], list[LocalBus]] = {}
        #: while a kernel clocks the channel: the frames sent, (frame, sender), in order
        self.log: list[tuple[Message, LocalBus]] | None = None

    def route(self, arbitration_id: int, extended: bool) -> list[LocalBus]:
        key = (arbitration_id, True) if extended else arbitration_id
        found = self.routes.get(key)
        if found is None:
            probe = Message(arbitration_id=arbitration_id, is_extended_id=extended, check=False)
            found = self.routes[key] = [b for b in self.buses if b._matches_filters(probe)]
        return found


_CHANNELS: dict[str, _Channel] = {}


class LocalBus(BusABC):
    """A zero-copy bus shared by the buses of one process that open the same channel."""

    def __init__(
        self,
        channel: Any = "rbs",
        can_filters=None,
        receive_own_messages: bool = False,
        **kwargs: Any,
    ):
        self.channel_info = f"rbs_local channel {channel}"
        self._queue: deque[Message] = deque()
        self._own = receive_own_messages
        self._channel_name = str(channel)
        self._chan = _CHANNELS.setdefault(self._channel_name, _Channel())
        self._chan.buses.append(self)
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)

    def _apply_filters(self, filters) -> None:
        self._chan.routes.clear()  # routes depend on every receiver's filters

    def send(self, msg: Message, timeout: float | None = None) -> None:
        if self._is_shutdown:
            raise can.CanOperationError("rbs_local: the bus is shut down")
        if self._chan.log is not None:
            self._chan.log.append((msg, self))
            return
        route = self._chan.routes.get(msg.arbitration_id) if not msg.is_extended_id else None
        if route is None:
            route = self._chan.route(msg.arbitration_id, msg.is_extended_id)
        for bus in route:
            if bus is not self or self._own:
                bus._queue.append(msg)

    def drain(self) -> list[Message]:
        """Everything queued now, in arrival order (the lockstep kernel's fast path: the same
        frames ``recv(0)`` would return one by one)."""
        frames = list(self._queue)
        self._queue.clear()
        return frames

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        if self._queue:
            return self._queue.popleft(), True
        if timeout == 0:
            return None, True
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._queue:  # another thread may send; poll gently
            if deadline is not None and time.monotonic() >= deadline:
                return None, True
            time.sleep(0.0005)
        return self._queue.popleft(), True

    def shutdown(self) -> None:
        if not self._is_shutdown:
            self._chan.buses.remove(self)
            self._chan.routes.clear()
            if not self._chan.buses:
                _CHANNELS.pop(self._channel_name, None)
        super().shutdown()


def clock(buses: list[LocalBus]) -> _Channel | None:
    """The channel of ``buses``, clocked: from now on what each of them sends goes to the
    channel's log, ``(frame, sender)`` in the order sent, not to the receivers' queues. Only
    where ``buses`` are every bus of one channel and none receives its own frames; else None.
    `unclock` gives the channel back."""
    if not buses or not all(isinstance(b, LocalBus) for b in buses):
        return None
    chan = buses[0]._chan
    if chan.log is not None or any(b._own or b._queue for b in buses):
        return None
    if {id(b) for b in chan.buses} != {id(b) for b in buses} or len(chan.buses) != len(buses):
        return None
    chan.log = []
    return chan


def unclock(chan: _Channel) -> None:
    """Frames sent from now on are queued for their receivers again."""
    chan.log = None
