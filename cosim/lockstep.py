"""The in-process lockstep scheduler: one virtual clock, the two-phase tick.

At tick k every node first takes in all frames sent in tick k-1 (receive phase), then steps
and sends its own (transmit phase). A value crosses one hop per tick, as on a periodic bus,
and nothing depends on the order in which nodes are called: received frames are put in a
canonical order (by frame ID, stable, so one sender's frames keep their order) before any
node sees them. The multi-process lockstep (`cosim.peer`, `cosim.scheduler`) keeps the same
contract.

On a timed bus (`cosim.timedbus`) the frames of tick k are serialised on the wire after its
transmit phase; those whose EOF passes before tick k+1 arrive as above, and a frame that
does not fit arrives in the tick its EOF falls in.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import can

from cosim.frames import canonical
from cosim.runtime import NodeRuntime
from cosim.timedbus import TimedBus


def drain(bus: can.BusABC) -> list[can.Message]:
    """Everything waiting on a bus now."""
    fast = getattr(bus, "drain", None)
    if fast is not None:
        return fast()
    frames = []
    recv = bus.recv
    while (frame := recv(0.0)) is not None:
        frames.append(frame)
    return frames


class Pacer:
    """Holds tick k until ``k dt / factor`` seconds of wall time have passed."""

    def __init__(self, dt: float, factor: float | None):
        self.period = dt / factor if factor else 0.0
        self.start = time.monotonic()

    def wait(self, tick: int) -> None:
        if self.period:
            delay = self.start + tick * self.period - time.monotonic()
            if delay > 0:
                time.sleep(delay)


def run_in_process(
    runtimes: Sequence[NodeRuntime],
    n_ticks: int,
    realtime: float | None = None,
    progress: Callable[[int], None] | None = None,
    wire: TimedBus | None = None,
) -> None:
    """Runs ticks 0 .. n_ticks-1 of runtimes that share one in-process bus channel, then a
    last receive phase, so that the frames of the last tick reach every node (the logger).
    On a timed bus (``wire``, the runtimes sending through its controllers) the bus is
    carried to the next tick after each transmit phase; without one every frame arrives at
    once."""
    pacer = Pacer(runtimes[0].dt, realtime)
    for k in range(n_ticks + 1):
        pacer.wait(k)
        for rt in runtimes:
            frames = drain(rt.bus)
            rt.inputs.tick = k
            if frames:
                rt.deliver(k, canonical(frames))
        if k == n_ticks:
            break
        for rt in runtimes:
            rt.transmit(k)
        if wire is not None:
            wire.advance(k)
        if progress is not None and k % 1000 == 0:
            progress(k)
