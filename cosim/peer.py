"""One participant of a multi-process lockstep run: its TICKs out, the others' in.

Tick k of a participant is its receive phase (the frames every other participant sent in
tick k-1) and its transmit phase, ended by its TICK(k) datagram with the frames it sent. So
a participant runs tick k once it holds TICK(k-1) of every other one: nobody runs ahead by
more than a tick, the scheduler (a participant too) paces them all by holding its own TICK,
and a value crosses one hop per tick as in one process.

A TICK that is late for ``RETRY`` seconds is asked for again (NACK) and its sender sends it
once more (each keeps its last few): a lost datagram costs a retry, never a frame. A
participant that stays silent for ``SILENCE`` seconds is named. Datagrams that are not of
this format are counted and dropped; those of another run go to ``foreign`` (the scheduler
stops on them: two runs on one channel).
"""

from __future__ import annotations

import select
import time
from collections import Counter
from collections.abc import Callable, Sequence

import can

from cosim import wire
from cosim.channel import Channel
from cosim.errors import SimulationError
from cosim.frames import canonical

RETRY = 0.05  # s before a late TICK is asked for again
SILENCE = 10.0  # s without the TICK awaited before its sender is named
KEPT = 4  # own TICKs kept for a NACK


class Peer:
    """``me`` on ``channel`` in run ``run``, with ``others`` (indices) to hear from. Datagrams
    of kinds other than TICK and NACK go to ``handle``; ``watch`` is called while waiting
    (liveness checks), ``name`` names a participant in messages."""

    def __init__(
        self,
        channel: Channel,
        run: int,
        me: int,
        others: Sequence[int],
        carrier,
        dt: float,
        handle: Callable[[wire.Datagram], None],
        name: Callable[[int], str],
        watch: Callable[[], None] = lambda: None,
    ):
        self.channel, self.run, self.me = channel, run, me
        self.others = list(others)
        self.carrier, self.dt = carrier, dt
        self.handle, self.name, self.watch = handle, name, watch
        self.ticks: dict[tuple[int, int], wire.Datagram] = {}
        self.sent: dict[int, bytes] = {}
        self.counts: Counter[str] = Counter()
        self.foreign_runs: set[int] = set()
        self.heard: dict[int, float] = {}  # when each participant was last heard
        self.arrived: dict[tuple[int, int], float] = {}  # when each TICK came
        self.last: int | None = None  # whose TICK completed the last tick collected
        self.done = -1  # the last tick collected
        self._waits = [channel.fileno()]
        if hasattr(carrier, "fileno"):
            self._waits.append(carrier.fileno())

    # -- out ------------------------------------------------------------------------------

    def send_tick(self, tick: int, frames: Sequence[can.Message]) -> None:
        payload = self.carrier.send(frames)
        t = tick * self.dt
        data = wire.pack(wire.TICK, self.me, self.run, tick, len(frames), payload, time=t)
        self.sent[tick] = data
        self.sent.pop(tick - KEPT, None)
        self.channel.send(data)

    def send(self, kind: int, tick: int = 0, count: int = 0, payload=b"", flags: int = 0):
        self.channel.send(wire.pack(kind, self.me, self.run, tick, count, payload, flags))

    # -- in -------------------------------------------------------------------------------

    def pump(self, timeout: float) -> None:
        """Takes in what comes within ``timeout`` seconds (everything waiting, at least)."""
        if timeout > 0:
            select.select(self._waits, [], [], timeout)
        for data in self.channel.drain():
            try:
                d = wire.unpack(data)
            except wire.BadDatagram:
                self.counts["bad_datagrams"] += 1
                continue
            if d.run != self.run:
                if d.run:
                    self.foreign_runs.add(d.run)
                self.handle(d)  # HELLOs of nodes not yet in a run have run 0
                continue
            if d.sender == self.me:
                continue  # our own, looped back
            self.heard[d.sender] = time.monotonic()
            if d.kind == wire.TICK:
                if d.tick > self.done and (d.tick, d.sender) not in self.ticks:
                    self.ticks[(d.tick, d.sender)] = d
                    self.arrived[(d.tick, d.sender)] = self.heard[d.sender]
            elif d.kind == wire.NACK:
                if d.flags == self.me and d.tick in self.sent:
                    self.channel.send(self.sent[d.tick])
            else:
                self.handle(d)

    def collect(self, tick: int) -> tuple[list[can.Message], list[can.Message]]:
        """The frames the others sent in ``tick`` in canonical order, and the foreign frames
        heard meanwhile (a bus of its own only), once every other participant's TICK is in."""
        start = last = time.monotonic()
        asked: dict[int, float] = {}
        while True:
            got = [self.ticks.get((tick, q)) for q in self.others]
            if all(got) and self.carrier.ready(got):
                break
            now = time.monotonic()
            missing = [q for q, d in zip(self.others, got, strict=True) if d is None]
            if now - start > SILENCE:
                names = ", ".join(self.name(q) for q in missing) or "the bus"
                raise SimulationError(f"no answer from {names} for tick {tick} in {SILENCE:g} s")
            for q in missing:
                if now - asked.get(q, start) >= RETRY:
                    self.send(wire.NACK, tick, flags=q)
                    asked[q] = now
            if now - last >= RETRY:
                self.watch()
                last = now
            self.pump(RETRY)
        self.last = max(self.others, key=lambda q: self.arrived[(tick, q)])
        for q in self.others:
            del self.ticks[(tick, q)]
            del self.arrived[(tick, q)]
        self.done = tick
        frames, foreign = self.carrier.take(got, tick * self.dt)
        return canonical(frames), foreign
