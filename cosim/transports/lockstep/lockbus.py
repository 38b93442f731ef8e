"""``rbs_lockstep``: a multi-process run's bus as a python-can interface, on the run's clock.

It opens the run's lockstep channel as a follower (`follower`): every frame of the run,
in the order the nodes take them in, stamped with the virtual time it was sent at. So any
python-can tool reads a run as it happens, or a paced run as it would on a real bus::

    python -m can.viewer -i rbs_lockstep -c 239.74.163.3:43114
    can.Bus(interface="rbs_lockstep", channel="239.74.163.3:43114")
    can.Bus(interface="rbs_lockstep", channel="43114", can="vcan0")   # a SocketCAN run

Only the run's nodes send on a lockstep bus: ``send`` refuses.
"""

from __future__ import annotations

import time
from collections import deque
from typing import Any

import can
from can import BusABC, Message

from cosim.transports.lockstep.channel import GROUP, Lockstep
from cosim.transports.lockstep.follower import Follower


def endpoint(channel: Any) -> Lockstep:
    """``GROUP:PORT`` (the run's uplink port; the downlink is the next), or ``PORT``."""
    text = str(channel)
    group, _, port = text.rpartition(":")
    try:
        return Lockstep(group or GROUP, int(port))
    except ValueError:
        raise can.CanInterfaceNotImplementedError(
            f"rbs_lockstep: channel {text!r} is not GROUP:PORT or PORT"
        ) from None


class LockstepBus(BusABC):
    """The frames of the run on the lockstep channel ``channel`` (``can``: the SocketCAN
    channel its frames travel on, if they do)."""

    def __init__(self, channel: Any = f"{GROUP}:43114", can: str | None = None, **kwargs: Any):
        self.channel_info = f"rbs_lockstep {channel}"
        self._can = None
        if can is not None:
            from can.interfaces.socketcan import SocketcanBus

            self._can = SocketcanBus(channel=can)
        self.follower = Follower(endpoint(channel), self._can)
        self._queue: deque[Message] = deque()
        super().__init__(channel=channel, **kwargs)

    def send(self, msg: Message, timeout: float | None = None) -> None:
        raise can.CanOperationError("rbs_lockstep: only the run's nodes send on its bus")

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._queue:
            left = 0.05 if deadline is None else min(0.05, deadline - time.monotonic())
            for _, frames, foreign in self.follower.poll(max(left, 0.0)):
                self._queue.extend(frames)
                self._queue.extend(foreign)
            if deadline is not None and time.monotonic() >= deadline:
                break
        if self._queue:
            return self._queue.popleft(), False
        return None, False

    def shutdown(self) -> None:
        if not self._is_shutdown:
            self.follower.close()
        super().shutdown()
