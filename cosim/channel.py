"""A multi-process run's lockstep channel: one UDP multicast group and port that every
participant (the scheduler, the node processes) and every passive follower joins.

A plain socket, without python-can's framing: a datagram is read straight into bytes and
the whole queue is drained at each wake-up (`Channel.drain`), so a process that has been
descheduled reads what came meanwhile in one go. Multicast on the loopback interface (and
on a compose network) reaches every process on the host, the sender included.
"""

from __future__ import annotations

import errno
import os
import random
import select
import socket
import struct
from dataclasses import dataclass

from cosim.errors import SimulationError

GROUP = "239.74.163.3"
BUFFER = 4 << 20  # receive buffer: a burst (a babbling node, a slow reader) is kept
_MAX = 65_535


@dataclass(frozen=True)
class Endpoint:
    """Where a run's lockstep channel is: a multicast group and port. ``loss`` > 0 drops
    that share of the datagrams sent, at random (tests use it to exercise the recovery)."""

    group: str = GROUP
    port: int = 43114
    loss: float = 0.0

    def __str__(self) -> str:
        return f"{self.group}:{self.port}"


class Channel:
    """One participant's socket on the lockstep channel."""

    def __init__(self, where: Endpoint):
        self.where = where
        try:
            self.sock = _open(where)
        except OSError as exc:
            raise SimulationError(f"cannot join the lockstep channel {where}: {exc}") from None
        self._target = (where.group, where.port)
        self._random = random.Random(os.getpid()) if where.loss else None

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes) -> None:
        if self._random is not None and self._random.random() < self.where.loss:
            return
        try:
            self.sock.sendto(data, self._target)
        except OSError as exc:
            if exc.errno not in (errno.ENOBUFS, errno.EAGAIN):
                raise SimulationError(f"lockstep channel {self.where}: {exc}") from None

    def drain(self) -> list[bytes]:
        """Every datagram waiting now (none if nothing is)."""
        out = []
        recv = self.sock.recv
        while True:
            try:
                out.append(recv(_MAX))
            except BlockingIOError:
                return out

    def wait(self, timeout: float) -> bool:
        """Whether something came within ``timeout`` seconds."""
        readable, _, _ = select.select([self.sock], [], [], max(timeout, 0.0))
        return bool(readable)

    def close(self) -> None:
        self.sock.close()


def _open(where: Endpoint) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    if hasattr(socket, "SO_REUSEPORT"):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, BUFFER)
            break
        except OSError:
            continue
    sock.bind((where.group, where.port))  # this group's datagrams only, not the port's
    request = struct.pack("4s4s", socket.inet_aton(where.group), socket.inet_aton("0.0.0.0"))
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, request)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
    sock.setblocking(False)
    return sock
