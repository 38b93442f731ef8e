"""A copy of a multi-process run's frames for python-can's own tools: every frame, in
python-can's udp_multicast framing, sent to the run's data port (239.74.163.2:43113 by
default), where ``python -m can.viewer -i udp_multicast`` and ``can.logger`` look. The run's
processes never read it: they exchange their frames on the lockstep channel.

A run whose processes are all on this host sends the copy on the loopback interface, and
only while some socket on this host has joined the data group (the kernel's
/proc/net/igmp says; a check a second): with no tool listening it costs nothing. A run of
containers sends it on the default interface, always.
"""

from __future__ import annotations

import errno
import socket
import struct
import time
from collections.abc import Sequence
from pathlib import Path

import can
from can.interfaces.udp_multicast.utils import pack_message

from cosim.errors import SimulationError
from cosim.transports.lockstep.channel import LOOPBACK

IGMP = Path("/proc/net/igmp")
CHECK_EVERY = 1.0  # s between two looks for a listener


def listeners(group: str, ours: int = 0) -> int:
    """How many sockets on this host have joined ``group`` (on any interface), beyond
    ``ours``; -1 where the kernel does not say (not Linux)."""
    try:
        text = IGMP.read_text()
    except OSError:
        return -1
    key = f"{struct.unpack('<I', socket.inet_aton(group))[0]:08X}"
    users = [int(parts[1]) for line in text.splitlines() if (parts := line.split())[:1] == [key]]
    return max(sum(users) - ours, 0)


class Mirror:
    """Sends frames to ``group``:``port``, one datagram each, as python-can's bus does;
    ``loopback``: on lo, and only while a socket of this host listens."""

    def __init__(self, group: str, port: int, loopback: bool = False):
        self.target, self.group, self.loopback = (group, port), group, loopback
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        self.ours = 0
        if loopback:
            lo = socket.inet_aton(LOOPBACK)
            self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, lo)
            # joined on lo, the group is taken in there: python-can's sockets, joined on the
            # default interface, then hear it too
            request = socket.inet_aton(group) + lo
            self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, request)
            self.ours = 1
        self.sock.setblocking(False)
        self.sent = 0
        self._on, self._checked = not loopback, 0.0

    def _listened(self) -> bool:
        now = time.monotonic()
        if self.loopback and now - self._checked >= CHECK_EVERY:
            self._on, self._checked = listeners(self.group, self.ours) != 0, now
        return self._on

    def send(self, frames: Sequence[can.Message]) -> None:
        if not self._listened():
            return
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
