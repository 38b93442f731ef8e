"""``rbs_local``: a zero-copy in-process CAN bus, registered as a python-can interface.

python-can's ``virtual`` interface deep-copies every frame for every receiver, which alone
caps a 100 Hz loop with eight nodes near ten times real time. This bus hands the same
``can.Message`` object to each receiver whose filters accept its ID (routes are computed
once per ID), so a send costs a few dictionary look-ups. Receivers must treat frames as
read-only (the node runtime does: hooks that change a frame return a copy).

Any python-can tool can open it in the same process: ``can.Bus(interface="rbs_local",
channel="rbs")``. Channels are process-local; frames carry the sender's timestamp.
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
