"""The in-process lockstep scheduler: one virtual clock, the two-phase tick.

At tick k every node first takes in all frames sent in tick k-1 (receive phase), then steps
and sends its own (transmit phase). A value crosses one hop per tick, as on a periodic bus,
and nothing depends on the order in which nodes are called: received frames are put in a
canonical order (by frame ID, stable, so one sender's frames keep their order) before any
node sees them. The multi-process buses (`cosim.transports`) keep the same contract.

On a timed bus (`cosim.timedbus`) the frames of tick k are serialised on the wire after its
transmit phase; those whose EOF passes before tick k+1 arrive as above, and a frame that
does not fit arrives in the tick its EOF falls in.

On ``rbs_local`` with the kernel's compiled helper, the kernel clocks the channel
(`cosim.localbus.clock`) and hands each tick's frames to every runtime at once
(`Dispatch`): sorted once, decoded in C for every receiver, in the order and by the routes
the channel's queues would give them. Elsewhere each runtime drains its own bus.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import can

from cosim.compiled import KERNEL
from cosim.frames import canonical
from cosim.localbus import clock, unclock
from cosim.runtime import NodeRuntime
from cosim.timedbus import Controller, TimedBus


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


class Dispatch:
    """The receive phase of runtimes on one clocked ``rbs_local`` channel: the frames sent
    since the last tick, from the channel's log, to every runtime's port by the channel's
    routes (`KERNEL.dispatch`). The runtimes log what they send themselves
    (`NodeRuntime.sink`); on a timed bus into a list of their own, which the compiled wire
    (`TimedBus.attach`) queues and delivers into the channel's log at each frame's EOF."""

    def __init__(self, runtimes: Sequence[NodeRuntime], chan, wire: TimedBus | None):
        self.chan, self.log = chan, chan.log
        self.ports = [rt.port for rt in runtimes]
        self._port = {}
        sent = self.log if wire is None else []
        for rt in runtimes:
            local = _local(rt.bus)
            rt.port.bus = local
            self._port[id(local)] = rt.port
            rt.sink(sent, local)
        if wire is not None:
            wire.attach(sent, self.log)
        self.routes: dict = {}

    @classmethod
    def of(cls, runtimes: Sequence[NodeRuntime], wire: TimedBus | None) -> Dispatch | None:
        """The dispatch of ``runtimes``, or None where they cannot have one (no compiled
        helper, another bus, a channel they do not hold alone)."""
        if KERNEL is None or any(rt.port is None for rt in runtimes):
            return None
        if wire is not None and not all(isinstance(rt.bus, Controller) for rt in runtimes):
            return None
        chan = clock([_local(rt.bus) for rt in runtimes])
        return None if chan is None else cls(runtimes, chan, wire)

    def route_of(self, frame: can.Message) -> tuple:
        """The ports of the channel's receivers of a frame's ID."""
        key = (frame.arbitration_id, True) if frame.is_extended_id else frame.arbitration_id
        found = self.routes.get(key)
        if found is None:
            buses = self.chan.route(frame.arbitration_id, frame.is_extended_id)
            found = self.routes[key] = tuple(self._port[id(b)] for b in buses)
        return found

    def __call__(self, tick: int) -> None:
        KERNEL.dispatch(self.ports, self.routes, self.route_of, tick, self.log)

    def close(self, runtimes: Sequence[NodeRuntime]) -> None:
        for rt in runtimes:
            rt.sink(None)
        unclock(self.chan)


def _local(bus):
    """The rbs_local bus under a timed bus's controller, or the bus itself."""
    return bus.bus if isinstance(bus, Controller) else bus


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
    dispatch = Dispatch.of(runtimes, wire)
    transmit = [rt.transmitter() for rt in runtimes]
    try:
        for k in range(n_ticks + 1):
            pacer.wait(k)
            if dispatch is not None:
                dispatch(k)
            else:
                for rt in runtimes:
                    frames = drain(rt.bus)
                    rt.inputs.tick = k
                    if frames:
                        rt.deliver(k, canonical(frames))
            if k == n_ticks:
                break
            for tx in transmit:
                tx(k)
            if wire is not None:
                wire.advance(k)
            if progress is not None and k % 1000 == 0:
                progress(k)
    finally:
        if dispatch is not None:
            dispatch.close(runtimes)
