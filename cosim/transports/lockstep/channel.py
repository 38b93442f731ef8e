"""A multi-process run's lockstep channel: two UDP multicast ports of one group, the uplink
(every node to the scheduler) and the downlink (the scheduler to every node and to the
passive followers).

A star, not all to all: a node's datagram of a tick is read by the scheduler alone, and the
scheduler's one datagram of the tick, which carries everyone's frames, by each node once. A
plain socket, without python-can's framing: blocking reads with a timeout set in the kernel
(one system call a datagram, no select), the rest of the queue drained at each wake-up. A
run whose processes are all on this host (spawned) sends on the loopback interface; a run
of containers on the default one.
"""

from __future__ import annotations

import errno
import os
import random
import socket
import struct
from dataclasses import dataclass

from cosim.errors import SimulationError

GROUP = "239.74.163.3"
LOOPBACK = "127.0.0.1"
BUFFER = 4 << 20  # receive buffer: a burst (a babbling node, a slow reader) is kept
_MAX = 65_535


@dataclass(frozen=True)
class Lockstep:
    """Where a run's lockstep channel is: the uplink on ``port``, the downlink on the next.
    ``loopback``: every participant is on this host (sends go out on lo). ``loss`` > 0
    drops that share of the datagrams sent, at random (tests use it to exercise the
    recovery)."""

    group: str = GROUP
    port: int = 43114
    loopback: bool = False
    loss: float = 0.0

    @property
    def up(self) -> tuple[str, int]:
        return self.group, self.port

    @property
    def down(self) -> tuple[str, int]:
        return self.group, self.port + 1

    def __str__(self) -> str:
        return f"{self.group}:{self.port}-{self.port + 1}"


class Link:
    """A socket that hears ``listen`` (a group and port) and talks to ``talk``."""

    def __init__(self, where: Lockstep, listen: tuple[str, int], talk: tuple[str, int] | None):
        self.where, self.talk = where, talk
        try:
            self.sock = _open(listen, where.loopback)
        except OSError as exc:
            raise SimulationError(f"cannot join the lockstep channel {where}: {exc}") from None
        self._random = random.Random(os.getpid()) if where.loss else None
        self._buf = bytearray(_MAX)
        self._view = memoryview(self._buf)
        self._timeout: float | None = None

    def fileno(self) -> int:
        return self.sock.fileno()

    def send(self, data: bytes) -> None:
        if self.talk is None:
            raise SimulationError("a follower does not talk on the lockstep channel")
        if self._random is not None and self._random.random() < self.where.loss:
            return
        try:
            self.sock.sendto(data, self.talk)
        except OSError as exc:
            if exc.errno not in (errno.ENOBUFS, errno.EAGAIN):
                raise SimulationError(f"lockstep channel {self.where}: {exc}") from None

    def recv(self, timeout: float) -> bytes | None:
        """The next datagram, waiting up to ``timeout`` seconds for it (None if none came)."""
        timeout = max(timeout, 1e-6)
        if timeout != self._timeout:
            sec = int(timeout)
            self.sock.setsockopt(
                socket.SOL_SOCKET,
                socket.SO_RCVTIMEO,
                struct.pack("@ll", sec, int((timeout - sec) * 1e6)),
            )
            self._timeout = timeout
        try:
            n = self.sock.recv_into(self._buf)
        except (BlockingIOError, TimeoutError, InterruptedError):
            return None
        return bytes(self._view[:n])

    def drain(self) -> list[bytes]:
        """Every datagram waiting now."""
        out, view, recv = [], self._view, self.sock.recv_into
        while True:
            try:
                n = recv(self._buf, 0, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                return out
            out.append(bytes(view[:n]))

    def close(self) -> None:
        self.sock.close()


def widen(sock: socket.socket) -> None:
    """Gives ``sock`` a receive buffer of `BUFFER` bytes (beyond the system's cap where
    this process may), so that a reader late by many ticks loses nothing."""
    for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, BUFFER)
            return
        except OSError:
            continue


def _open(listen: tuple[str, int], loopback: bool) -> socket.socket:
    group, port = listen
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    if hasattr(socket, "SO_REUSEPORT"):
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    widen(sock)
    sock.bind((group, port))  # this group's datagrams only, not the port's
    joined = 0
    for iface in (LOOPBACK, "0.0.0.0"):  # heard whether the run sends on lo or not
        request = socket.inet_aton(group) + socket.inet_aton(iface)
        try:
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, request)
            joined += 1
        except OSError:
            continue
    if not joined:
        raise OSError(errno.EADDRNOTAVAIL, f"cannot join {group}")
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
    if loopback:
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(LOOPBACK))
    return sock
