"""The scheduler of a multi-process run: it starts the node processes (or waits for nodes
started elsewhere, one container each), hands them the run's plan, paces the ticks, hosts
the logger and the local observers, and ends every node at the last tick.

It draws the run's identity (a random 64-bit number in every datagram): a datagram of
another run on its channel stops the run, naming the channel, as does a node that dies (a
spawned one at once, one started elsewhere by its silence) or a frame on the bus that no
node sent. On udp_multicast it copies every frame of the run, in python-can's framing and
stamped with the tick it was sent in, to the data port, where python-can's tools look.
"""

from __future__ import annotations

import random
import subprocess
import sys
import time
from collections.abc import Callable, Sequence

import can

from cosim.errors import SimulationError
from cosim.lockstep import Pacer
from cosim.runtime import NodeRuntime
from cosim.transports.children import end_children
from cosim.transports.lockstep import wire
from cosim.transports.lockstep.channel import Link, Lockstep
from cosim.transports.lockstep.peer import Hub

STARTUP = 120.0  # s for every node to come up
HEARTBEAT = 0.5  # s between heartbeats while the scheduler sends nothing else
FAREWELL = 10.0  # s for every node to report after the last tick
PACE_EVERY = 10.0  # s between two warnings that the run is behind its pace


class Scheduler:
    """Steps the nodes ``names`` (participants 0..n-1) of the run whose plan is ``record``.
    ``spawn(name, index, run)`` gives a node's command line, or None: the nodes are started
    elsewhere and the scheduler waits for them."""

    def __init__(
        self,
        names: Sequence[str],
        record: dict,
        where: Lockstep,
        carrier,
        dt: float,
        spawn: Callable[[str, int, int], list[str]] | None = None,
        startup: float = STARTUP,
        mirror=None,
        report: Callable[[str], None] = lambda text: print(text, file=sys.stderr, flush=True),
    ):
        self.names, self.where, self.dt = list(names), where, dt
        self.spawn, self.startup, self.mirror, self.report = spawn, startup, mirror, report
        self.run = random.SystemRandom().getrandbits(63) | 1
        self.pieces = wire.pieces({**record, "names": self.names})
        self.link = Link(where, where.up, where.down)
        self.procs: list[subprocess.Popen] = []
        self.ready: set[int] = set()
        self.heard: set[int] = set()  # said HELLO: past its start-up, SIGTERM ends it quietly
        self.reports: dict[int, dict] = {}
        self.finished = False
        self._sent = 0.0
        self.peer = Hub(
            self.link,
            self.run,
            wire.SCHEDULER,
            range(len(self.names)),
            carrier,
            dt,
            self._handle,
            lambda i: f"node '{self.names[i]}'",
            self._watch,
        )
        self._tick = -1

    # -- what comes in besides TICKs --------------------------------------------------------

    def _handle(self, d: wire.Datagram) -> None:
        if d.run not in (0, self.run):
            if d.kind != wire.TICK:
                return  # another run's control (it is starting up): not ours, not a danger
            raise SimulationError(
                f"another run is on the lockstep channel {self.where}: its frames would mix "
                f"with this run's; give this run a port of its own (--port {self.where.port + 1})"
                " or stop the other"
            )
        if not 0 <= d.sender < len(self.names):
            return
        if d.kind == wire.HELLO:
            if d.payload.decode(errors="replace") != self.names[d.sender]:
                raise SimulationError(
                    f"participant {d.sender} on {self.where} says it is "
                    f"'{d.payload.decode(errors='replace')}', not '{self.names[d.sender]}'"
                )
            self.heard.add(d.sender)
            for i, piece in enumerate(self.pieces):
                self.peer.send(wire.PLAN, i, len(self.pieces), piece)
        elif d.kind == wire.READY:
            self.ready.add(d.sender)
            if self._tick >= 0:
                self.peer.send(wire.START)
        elif d.kind == wire.BYE:
            self.reports.setdefault(d.sender, wire.decode_json(d.payload))
            if len(self.reports) == len(self.names):
                self.peer.send(wire.FIN)

    def _watch(self) -> None:
        """While waiting: heartbeats, and whether a spawned node died."""
        now = time.monotonic()
        if now - self._sent >= HEARTBEAT:
            self.peer.send(wire.HEARTBEAT)
            self._sent = now
        for name, proc in zip(self.names, self.procs, strict=False):
            code = proc.poll()
            if code is not None and not (code == 0 and self.finished):
                how = f"signal {-code}" if code < 0 else f"exit code {code}"
                at = f"at tick {self._tick}" if self._tick >= 0 else "before the first tick"
                raise SimulationError(f"node '{name}' died ({how}) {at}")

    # -- the run ----------------------------------------------------------------------------

    def start(self) -> None:
        """Starts (or waits for) every node, gives them the plan; returns once all are up."""
        if self.spawn is not None:
            for i, name in enumerate(self.names):
                argv = self.spawn(name, i, self.run)
                self.procs.append(subprocess.Popen(argv, stdin=subprocess.DEVNULL))
        deadline = time.monotonic() + self.startup
        while len(self.ready) < len(self.names):
            if time.monotonic() > deadline:
                missing = ", ".join(n for i, n in enumerate(self.names) if i not in self.ready)
                raise SimulationError(
                    f"node(s) {missing} did not come up in {self.startup:g} s (started? on "
                    f"the lockstep channel {self.where}?)"
                )
            self.peer.pump(0.05)
            self._watch()
        self._tick = 0
        self.peer.send(wire.START)

    def step(self, local: Sequence[NodeRuntime], n_ticks: int, realtime, progress) -> None:
        """Ticks 0 .. n_ticks-1 and the last receive phase, with the local runtimes."""
        pacer = Pacer(self.dt, realtime)
        pace = PaceWatch(realtime, self.dt, self.names, self.report)
        for rt in local:
            rt.inputs.tick = 0
        for k in range(n_ticks):
            self._tick = k
            nodes, frames, foreign = self.peer.collect(k)
            own = []
            for rt in local:
                own += _sent_by(rt, k)
            pacer.wait(k + 1)  # tick k + 1 of every node begins with this TICK
            self.peer.send_tick(k, nodes, own)
            self._sent = time.monotonic()
            if self.mirror is not None:
                self.mirror.send(frames)
            arrived = [*frames, *foreign]
            for rt in local:
                rt.inputs.tick = k + 1
                if arrived:
                    rt.deliver(k + 1, arrived)
            pace.tick(k + 1, self.peer.last)
            if progress is not None and k % 1000 == 0:
                progress(k)
        self.finished = True
        self.pace = pace.summary(n_ticks)

    def summaries(self) -> dict[int, dict]:
        """Every node's report after the last tick (its summary and the files it wrote)."""
        deadline = time.monotonic() + FAREWELL
        while len(self.reports) < len(self.names):
            if time.monotonic() > deadline:
                missing = ", ".join(n for i, n in enumerate(self.names) if i not in self.reports)
                raise SimulationError(f"node(s) {missing} did not report after the last tick")
            self.peer.pump(0.05)
            self._watch()
        for _ in range(3):  # a lost FIN costs a node its linger, no more
            self.peer.send(wire.FIN)
        return self.reports

    def close(self, why: str = "") -> None:
        """Ends every node still running and leaves the channel."""
        if not self.finished or why:
            self.peer.send(wire.ABORT, payload=(why or "the scheduler stopped").encode())
        starting = set(range(len(self.procs))) - self.heard  # they have written nothing
        end_children(self.procs, 5 if self.finished else 0.5, starting)
        self.link.close()


def _sent_by(rt: NodeRuntime, tick: int) -> list[can.Message]:
    """What a local runtime sends in a tick (an observer sends nothing; a local node may)."""
    box = rt.bus
    rt.transmit(tick)
    frames, box.frames = list(box.frames), []
    return frames


class PaceWatch:
    """Says, once and then every `PACE_EVERY` seconds, when a paced run falls behind: the
    factor it reaches, the one asked, and the participant whose TICK came last most often."""

    def __init__(self, asked: float | None, dt: float, names, report: Callable[[str], None]):
        self.asked, self.dt, self.names, self.report = asked, dt, list(names), report
        self.start = self.mark = time.monotonic()
        self.mark_tick, self.warned = 0, False
        self.last: dict[int, int] = {}

    def slowest(self) -> str:
        if not self.last:
            return "-"
        i = max(self.last, key=self.last.__getitem__)
        return f"node '{self.names[i]}'" if 0 <= i < len(self.names) else "the scheduler"

    def tick(self, k: int, last: int | None) -> None:
        if last is not None:
            self.last[last] = self.last.get(last, 0) + 1
        now = time.monotonic()
        if not self.asked or now - self.mark < (PACE_EVERY if self.warned else 1.0):
            return
        achieved = (k - self.mark_tick) * self.dt / (now - self.mark)
        if achieved < 0.95 * self.asked:
            self._behind(achieved)
        self.mark, self.mark_tick = now, k

    def _behind(self, achieved: float) -> None:
        slowest = self.slowest()
        self.report(
            f"behind the pace: {achieved:.3g}x real time, not the {self.asked:g}x asked"
            + (f" (the slowest: {slowest})" if self.names else "")
        )
        self.warned = True

    def summary(self, n_ticks: int) -> dict:
        """The pace asked and achieved; a run too short for a warning on the way that fell
        behind is said now."""
        wall = time.monotonic() - self.start
        achieved = round(n_ticks * self.dt / wall, 3) if wall > 0 else None
        if self.asked and not self.warned and achieved and achieved < 0.95 * self.asked:
            self._behind(achieved)
        return {"asked": self.asked, "achieved": achieved, "slowest": self.slowest()}
