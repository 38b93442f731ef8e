"""The bus monitor on a live bus, from another process: frames as they come, windows by the
wall clock (`watch`)."""

from __future__ import annotations

import sys
import time

import can

from cosim.live import Quiet
from cosim.node import Inputs, NodeContext
from diagnosis.online.monitor import BusMonitor


def watch(
    bus: can.BusABC,
    monitor: BusMonitor,
    dt: float = 0.01,
    speed: float = 1.0,
    duration: float | None = None,
    out=None,
    timeout: float | None = None,
) -> None:
    """Runs ``monitor`` on a live bus by the wall clock, from the bus's first frame
    (``speed`` simulated seconds per second, as the run's --realtime), printing each alarm as
    it is raised, for ``duration`` seconds or until the bus has been quiet for ``timeout``
    seconds; the monitor should allow some ``tolerance`` for the clock's jitter. The clock
    stands still while the whole bus is silent (a run that ended or stalls), so that the end
    of a run is not an alarm of every message."""
    out = out or sys.stdout
    quiet = Quiet(timeout)
    inputs = Inputs(dt)
    monitor.start(NodeContext(dt=dt, seed=0))
    begun = time.monotonic()
    frame = None
    while frame is None:  # the clock starts with the bus
        if duration is not None and time.monotonic() - begun > duration:
            return
        frame = bus.recv(timeout=0.5)
    start, tick, shown, last = time.monotonic(), 0, 0, 0
    quiet.heard()
    while (duration is None or time.monotonic() - begun < duration) and not quiet.over():
        now_tick = min(int((time.monotonic() - start) * speed / dt), last + 1)
        while tick <= now_tick:
            inputs.tick = tick
            monitor.step(tick * dt, inputs)
            tick += 1
        if frame is not None:
            quiet.heard()
            last = tick
            codec = monitor.db.by_id.get((frame.arbitration_id, frame.is_extended_id))
            if codec is not None and codec.name in monitor.seen:
                inputs.last_tick[codec.name] = tick
                monitor.on_frame(tick, frame, None)
        for alarm in monitor.alarms[shown:]:
            print(alarm.line(), file=out, flush=True)
        shown = len(monitor.alarms)
        frame = bus.recv(timeout=dt / speed)
