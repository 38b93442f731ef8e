"""Passive nodes (the bus monitor, a dump) driven by frames that come tick by tick from
outside a run: a follower of a live run, or a recorded trace. They are stepped exactly as in
the run itself: the frames sent in tick j are taken in at tick j+1, and every tick is
stepped, whether frames came in it or not, so the monitor's windows and timeouts are the
run's."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import can

from cosim.codec import Database
from cosim.frames import canonical
from cosim.node import Node, NodeContext
from cosim.runfolder import RunFolder
from cosim.runtime import NodeRuntime
from cosim.transports.lockstep.node_process import Outbox


def tick_of(timestamp: float, dt: float) -> int:
    """The tick a frame was sent in, from its stamp: its send time, or (timed bus) the time
    its EOF passed, which is within the tick it arrived at the end of."""
    return math.floor(timestamp / dt + 1e-8)


class Feed:
    """``nodes`` on the bus of ``db`` at a tick of ``dt`` seconds, fed by `sent`."""

    def __init__(
        self, nodes: Sequence[Node], db: Database, dt: float, folder: RunFolder | None = None
    ):
        self.runtimes = [NodeRuntime(n, db, Outbox(), dt) for n in nodes]
        ctx = NodeContext(dt, 0, db, folder)
        for rt in self.runtimes:
            rt.start(ctx)
        self.next: int | None = None  # the next tick to step (from the first heard)

    def sent(self, tick: int, frames: Sequence[can.Message]) -> None:
        """The frames sent in ``tick`` (ticks in order; a tick may come more than once). The
        first tick heard is where the nodes join the run."""
        if self.next is None:
            self.next = tick
        while self.next <= tick:
            for rt in self.runtimes:
                rt.inputs.tick = self.next
                rt.transmit(self.next)
            self.next += 1
        if frames:
            for rt in self.runtimes:
                rt.inputs.tick = tick + 1
                rt.deliver(tick + 1, list(frames))

    def finish(self) -> dict:
        return {rt.node.name: rt.finish() for rt in self.runtimes}


def replay(frames: Iterable[can.Message], feed: Feed, dt: float) -> dict[str, int]:
    """Feeds recorded frames tick by tick (by their stamps, `tick_of`), in the canonical
    order a run takes them in; returns what was fed: frames and ticks."""
    batch: list[can.Message] = []
    current, fed, ticks = None, 0, 0
    for frame in frames:
        k = tick_of(frame.timestamp, dt)
        if current is not None and k < current:
            k = current  # a trace a little out of order: taken with the tick in hand
        if current is not None and k != current:
            feed.sent(current, canonical(batch))
            batch, ticks = [], ticks + 1
        current = k
        batch.append(frame)
        fed += 1
    if batch:
        feed.sent(current, canonical(batch))
        ticks += 1
    return {"frames": fed, "ticks": ticks}
