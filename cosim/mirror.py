"""A copy of a multi-process run's frames for python-can's own tools: every frame, in
python-can's udp_multicast framing, sent to the run's data port (239.74.163.2:43113 by
default), where ``python -m can.viewer -i udp_multicast`` and ``can.logger`` look. The run's
processes never read it: they exchange their frames on the lockstep channel."""

from __future__ import annotations

import errno
import socket
from collections.abc import Sequence

import can
from can.interfaces.udp_multicast.utils import pack_message

from cosim.errors import SimulationError


class Mirror:
    """Sends frames to ``group``:``port``, one datagram each, as python-can's bus does."""

    def __init__(self, group: str, port: int):
        self.target = (group, port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        self.sock.setblocking(False)
        self.sent = 0

    def send(self, frames: Sequence[can.Message]) -> None:
        send, target = self.sock.sendto, self.target
        for frame in frames:
            try:
                send(pack_message(frame), target)
            except BlockingIOError:
                continue  # nobody drains fast enough: a tool misses a frame, the run does not
            except OSError as exc:
                if exc.errno != errno.ENOBUFS:
                    raise SimulationError(f"cannot copy the bus to {self.target}: {exc}") from None
        self.sent += len(frames)

    def close(self) -> None:
        self.sock.close()
