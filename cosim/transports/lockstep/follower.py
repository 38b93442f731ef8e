"""Following a multi-process run from another process, on the run's own clock.

A follower hears the run's downlink (`channel`) and never sends: the scheduler's one
TICK of each tick carries every participant's frames (or, on SocketCAN, their digests, the
frames coming from the bus itself, unfiltered), so the follower knows each frame's tick and
time, whatever the wall clock does. Frames of IDs outside the DBC come with the tick they
were heard in. The run ends at the scheduler's FIN (or ABORT).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import can

from cosim.frames import canonical
from cosim.transports.lockstep import wire
from cosim.transports.lockstep.carriers import Inline, OnBus
from cosim.transports.lockstep.channel import Link, Lockstep

LATE = 5.0  # s a follower waits for the frames a TICK announces on a bus of their own


class Follower:
    """A passive reader of the run on ``where`` (the first run heard there). ``bus``: the
    run's CAN bus where its frames travel on one (SocketCAN), with the DBC's ``known`` (ID,
    extended) pairs."""

    def __init__(self, where: Lockstep, bus: can.BusABC | None = None, known=()):
        self.link = Link(where, where.down, None)
        self.carrier = (
            Inline() if bus is None else OnBus(bus, known, str(bus.channel_info), follower=True)
        )
        self.run: int | None = None
        self.ticks: dict[int, wire.Datagram] = {}
        self.ended = False
        self.lost = 0  # ticks whose frames never reached the follower
        self.heard: float | None = None  # monotonic time of the run's last datagram
        self.next: int | None = None

    def hear(self, timeout: float) -> None:
        """Takes in the datagrams that come within ``timeout`` seconds, keeping the ticks
        for `poll`."""
        data = self.link.recv(timeout)
        for item in [data, *self.link.drain()] if data is not None else []:
            try:
                d = wire.unpack(item)
            except wire.BadDatagram:
                continue
            if d.sender != wire.SCHEDULER:
                continue
            if self.run is None and d.kind in (wire.TICK, wire.START, wire.HEARTBEAT):
                self.run = d.run
            if d.run != self.run:
                continue
            self.heard = time.monotonic()
            if d.kind == wire.TICK and (self.next is None or d.tick >= self.next):
                self.ticks.setdefault(d.tick, d)
            elif d.kind in (wire.FIN, wire.ABORT):
                self.ended = True

    def poll(self, timeout: float) -> list[tuple[int, list[can.Message], list]]:
        """(tick, the frames sent in it, foreign frames heard meanwhile) of the ticks that
        came within ``timeout`` seconds, in order."""
        self.hear(timeout)
        out = []
        for k in sorted(self.ticks):
            d = self.ticks.pop(k)
            if self.next is not None and k > self.next:
                self.lost += k - self.next
            self.next = k + 1
            sections = wire.read_sections(d.payload, d.count)
            deadline = time.monotonic() + LATE
            while not self.carrier.ready(sections):
                if time.monotonic() > deadline:  # the bus lost them: say so, go on
                    self.lost += 1
                    break
                self.hear(0.05)
            else:
                frames, foreign = self.carrier.take(sections, d.time)
                out.append((k, canonical(frames), foreign))
        return out

    def missed(self) -> str | None:
        """What of the run never reached this follower, if anything."""
        return f"the frames of {self.lost} tick(s)" if self.lost else None

    @property
    def over(self) -> bool:
        """The run has ended and every tick of it has been given."""
        return self.ended and not self.ticks

    def follow(self, wait: float | None = None) -> Iterator[tuple[int, list[can.Message], list]]:
        """Every tick, in order, until the run ends, or until nothing of a run has been
        heard for ``wait`` seconds (None: forever)."""
        start = time.monotonic()
        while not self.over:
            yield from self.poll(0.05)
            quiet_since = self.heard if self.heard is not None else start
            if wait is not None and time.monotonic() - quiet_since > wait:
                return

    def forget_bus(self) -> None:
        """Drops the frames heard on the run's bus so far: from before this run."""
        self.carrier.discard()

    def close(self) -> None:
        self.link.close()
        self.carrier.close()
