"""Following a multi-process run from another process, on the run's own clock.

A follower joins the run's lockstep channel and never sends: it reads the participants'
TICKs, so it knows each frame's tick, and so its time, whatever the wall clock does. A tick
is complete once the scheduler's next TICK is in (the scheduler sends it only after every
node's). On SocketCAN the frames come from the bus itself (``bus``, unfiltered), matched to
their TICKs by digest; frames of IDs outside the DBC come with the tick they were heard in.
The run ends at the scheduler's FIN (or ABORT).
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import can

from cosim import wire
from cosim.carriers import Inline, OnBus
from cosim.channel import Channel, Endpoint
from cosim.frames import canonical

LATE = 5.0  # s a follower waits for the frames a tick's TICKs announce


class Follower:
    """A passive reader of the run on ``where`` (the first run heard there). ``bus``: the
    run's CAN bus where its frames travel on one (SocketCAN), with the DBC's ``known`` (ID,
    extended) pairs."""

    def __init__(self, where: Endpoint, bus: can.BusABC | None = None, known=()):
        self.channel = Channel(where)
        self.carrier = Inline() if bus is None else OnBus(bus, known, str(bus.channel_info))
        self.run: int | None = None
        self.ticks: dict[int, dict[int, wire.Datagram]] = {}
        self.senders: set[int] = set()
        self.ended = False
        self.lost = 0  # ticks a participant's TICK never reached us in
        self.heard: float | None = None  # monotonic time of the run's last datagram

    def _take(self, timeout: float) -> None:
        self.channel.wait(timeout)
        for data in self.channel.drain():
            try:
                d = wire.unpack(data)
            except wire.BadDatagram:
                continue
            if self.run is None and d.kind in (wire.TICK, wire.START, wire.HEARTBEAT):
                self.run = d.run
            if d.run != self.run or self.run is None:
                continue
            self.heard = time.monotonic()
            if d.kind == wire.TICK:
                self.ticks.setdefault(d.tick, {}).setdefault(d.sender, d)
            elif d.kind in (wire.FIN, wire.ABORT):
                self.ended = True

    def _complete(self) -> int | None:
        """The earliest tick whose frames are all in, if any."""
        if not self.ticks:
            return None
        k = min(self.ticks)
        later = any(wire.SCHEDULER in got for t, got in self.ticks.items() if t > k)
        if later or self.ended:
            return k
        return None

    def poll(self, timeout: float) -> list[tuple[int, list[can.Message], list]]:
        """(tick, the frames sent in it, foreign frames heard meanwhile) of the ticks that
        are complete within ``timeout`` seconds, in order."""
        self._take(timeout)
        out = []
        while (k := self._complete()) is not None:
            got = self.ticks.pop(k)
            nodes = {s for s in got if s != wire.SCHEDULER}
            self.lost += len(self.senders - nodes)
            self.senders |= nodes
            ticks = [got[s] for s in sorted(got)]
            deadline = time.monotonic() + LATE
            while not self.carrier.ready(ticks):
                if time.monotonic() > deadline:  # the bus lost them: say so, go on
                    self.lost += 1
                    break
                self._take(0.05)
            else:
                frames, foreign = self.carrier.take(ticks, ticks[0].time)
                out.append((k, canonical(frames), foreign))
        return out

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

    def close(self) -> None:
        self.channel.close()
        self.carrier.close()
