"""The two ends of a multi-process lockstep: a node (`Member`) and the scheduler (`Hub`).

Tick k of a node is its receive phase (the frames every other participant sent in tick
k-1) and its transmit phase, ended by its TICK(k) up to the scheduler with the frames it
sent. The scheduler, once it holds every node's TICK(k) (and has done its own tick k),
sends one TICK(k) down that carries them all; a node runs tick k+1 once it has it. So the
scheduler paces them all by holding its TICK, nobody runs more than a tick ahead, and a
value crosses one hop per tick as in one process.

A TICK that is late for `RETRY` seconds (then twice as long, up to `RETRY_MAX`) is asked
for again (NACK) and its sender sends it once more (each keeps its last few): a lost
datagram costs a retry, never a frame. A participant that stays silent for ``SILENCE``
seconds is named. Datagrams that are not of this format are counted and dropped; those of
another run go to ``handle`` (the scheduler stops when another run's frames reach it).

Where the kernel's helper is built, an end waits for the TICKs of a tick in C (`GATHER`:
the scheduler wakes its Python once a tick, not once for every TICK that comes up) and
reads their frames in C; every other datagram takes the Python path, as all do without it.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Sequence

import can

from cosim.compiled import KERNEL
from cosim.errors import SimulationError
from cosim.frames import canonical
from cosim.transports.lockstep import wire
from cosim.transports.lockstep.channel import Link

RETRY, RETRY_MAX = 0.005, 0.1  # s before a late TICK is asked for again, doubling
SILENCE = 10.0  # s without the TICK awaited before its sender is named
KEPT = 4  # own TICKs kept for a NACK
#: The compiled wait for a tick's TICKs (`cosim/native/ticks.c`), or None: the Python one.
GATHER = None if KERNEL is None else KERNEL.gather

#: One participant's TICK of a tick: its frame count and payload.
Entry = tuple[int, bytes]


class _End:
    """What both ends share: the link, the run, the own TICKs kept, what goes elsewhere."""

    def __init__(self, link: Link, run: int, me: int, dt: float, handle, watch, awaited):
        self.link, self.run, self.me, self.dt = link, run, me, dt
        self.handle: Callable[[wire.Datagram], None] = handle
        self.watch: Callable[[], None] = watch
        self.sent: dict[int, bytes] = {}
        self.counts: Counter[str] = Counter()
        self.heard: dict[int, float] = {}  # when each participant was last heard
        self._awaited = bytes(int(i in set(awaited)) for i in range(256))
        self._count = sum(self._awaited)

    def send(self, kind: int, tick: int = 0, count: int = 0, payload=b"", flags: int = 0):
        self.link.send(wire.pack(kind, self.me, self.run, tick, count, payload, flags))

    def _keep(self, tick: int, data: bytes) -> None:
        self.sent[tick] = data
        self.sent.pop(tick - KEPT, None)
        self.link.send(data)

    def _read(self, data: bytes) -> wire.Datagram | None:
        """A datagram of this run from another participant, else None (counted, or handed
        on when it is another run's)."""
        try:
            d = wire.unpack(data)
        except wire.BadDatagram:
            self.counts["bad_datagrams"] += 1
            return None
        if d.run != self.run:
            self.handle(d)  # a node's HELLO before it knows the run, or another run's
            return None
        if d.sender == self.me:
            return None
        self.heard[d.sender] = time.monotonic()
        return d

    def _on(self, d: wire.Datagram) -> None:
        raise NotImplementedError

    def pump(self, timeout: float) -> None:
        """Takes in what comes within ``timeout`` seconds (between the ticks)."""
        data = self.link.recv(timeout)
        for item in [data, *self.link.drain()] if data is not None else []:
            d = self._read(item)
            if d is not None:
                self._on(d)

    def _round(self, tick: int, box: dict[int, Entry], timeout: float) -> None:
        """Takes in what comes within ``timeout`` seconds while tick ``tick`` is awaited:
        the TICKs of it from the participants awaited into ``box`` (by sender; the compiled
        wait reads them without a Python call each), the rest as `pump` does, until all
        awaited are in. Once they are (the frames they announce are awaited on a bus of
        their own), as `pump`."""
        had = len(box)
        if GATHER is None or had >= self._count:  # what is awaited is not a TICK
            self.pump(timeout)
            return
        others = GATHER(self.link.fileno(), timeout, self.run, tick, self._awaited, box)
        if len(box) > had:
            now = time.monotonic()
            for sender in box:
                self.heard[sender] = now
        for item in others:
            d = self._read(item)
            if d is not None:
                self._on(d)

    def _wait(self, tick: int, box: dict[int, Entry], got: Callable[[], bool], nack) -> None:
        """Takes in datagrams until ``got()``, asking (``nack()``) while it is late."""
        start = last = time.monotonic()
        retry, asked = RETRY, start
        while not got():
            self._round(tick, box, min(retry, RETRY_MAX))
            if got():
                return
            now = time.monotonic()
            if now - start > SILENCE:
                nack(stuck=True)
            if now - asked >= retry:
                nack(stuck=False)
                asked, retry = now, min(2 * retry, RETRY_MAX)
            if now - last >= 0.05:
                self.watch()
                last = now


class Member(_End):
    """A node's end: its TICKs up, the scheduler's down. ``carrier`` carries the frames
    (`cosim.transports.lockstep.carriers`)."""

    def __init__(self, link, run, me, carrier, dt, handle, watch=lambda: None):
        super().__init__(link, run, me, dt, handle, watch, (wire.SCHEDULER,))
        self.carrier = carrier
        self.down: dict[int, dict[int, Entry]] = {}  # the scheduler's TICKs, by tick
        self.done = -1

    def send_tick(self, tick: int, frames: Sequence[can.Message]) -> None:
        payload = self.carrier.send(frames)
        data = wire.pack(
            wire.TICK, self.me, self.run, tick, len(frames), payload, time=tick * self.dt
        )
        self._keep(tick, data)

    def _on(self, d: wire.Datagram) -> None:
        if d.kind == wire.TICK:
            if d.tick > self.done and d.sender == wire.SCHEDULER:
                self.down.setdefault(d.tick, {}).setdefault(d.sender, (d.count, d.payload))
        elif d.kind == wire.NACK:
            if d.flags == self.me and d.tick in self.sent:
                self.link.send(self.sent[d.tick])
        else:
            self.handle(d)

    def collect(self, tick: int) -> list[can.Message]:
        """The frames the others sent in ``tick``, in canonical order."""
        box = self.down.setdefault(tick, {})
        if not box:  # the common case: the scheduler's TICK comes next
            self._round(tick, box, RETRY)
        if not box:
            self._wait(tick, box, lambda: bool(box), self._nack(tick, box))
        del self.down[tick]
        self.done = tick
        count, payload = box[wire.SCHEDULER]
        t = tick * self.dt
        if self.carrier.carried:
            return self.carrier.frames_of(payload, count, self.me, t)
        sections = [s for s in wire.read_sections(payload, count) if s[0] != self.me]
        if not self.carrier.ready(sections):
            self._wait(tick, box, lambda: self.carrier.ready(sections), self._nack(tick, box))
        frames, _ = self.carrier.take(sections, t)
        return canonical(frames)

    def _nack(self, tick: int, box: dict[int, Entry]):
        def nack(stuck: bool) -> None:
            if stuck:
                raise SimulationError(
                    f"no answer from the scheduler for tick {tick} in {SILENCE:g} s"
                )
            if not box:
                self.send(wire.NACK, tick)

        return nack


class Hub(_End):
    """The scheduler's end: every node's TICK up, its one TICK down. ``nodes``: their
    indices; ``name`` names one in messages."""

    def __init__(self, link, run, me, nodes, carrier, dt, handle, name, watch=lambda: None):
        super().__init__(link, run, me, dt, handle, watch, nodes)
        self.nodes, self.carrier, self.name = list(nodes), carrier, name
        self.up: dict[int, dict[int, Entry]] = {}  # the nodes' TICKs, by tick and sender
        self.last: int | None = None  # whose TICK came last in the last tick collected
        self.done = -1

    def _on(self, d: wire.Datagram) -> None:
        if d.kind == wire.TICK:
            if d.tick > self.done:
                self.up.setdefault(d.tick, {}).setdefault(d.sender, (d.count, d.payload))
        elif d.kind == wire.NACK:
            if d.tick in self.sent:
                self.link.send(self.sent[d.tick])
        else:
            self.handle(d)

    def collect(self, tick: int) -> tuple[bytes, list[can.Message], list[can.Message]]:
        """The nodes' sections of ``tick`` as a TICK's payload (for the TICK down), their
        frames in canonical order and the foreign frames heard meanwhile (a bus of its own
        only)."""
        box, nodes = self.up.setdefault(tick, {}), self.nodes

        def sections() -> list:
            return [(q, *box[q]) for q in nodes]

        def got() -> bool:
            if not all(q in box for q in nodes):
                return False
            return self.carrier.ready(sections())

        def nack(stuck: bool) -> None:
            missing = [q for q in nodes if q not in box]
            if stuck:
                names = ", ".join(self.name(q) for q in missing) or "the bus"
                raise SimulationError(f"no answer from {names} for tick {tick} in {SILENCE:g} s")
            for q in missing:
                self.send(wire.NACK, tick, flags=q)

        if not got():
            self._wait(tick, box, got, nack)
        del self.up[tick]
        self.last = [q for q in box if q in nodes][-1] if nodes else None  # the order heard
        self.done = tick
        found = sections()
        payload, t = wire.sections_payload(found), tick * self.dt
        if self.carrier.carried:
            return payload, self.carrier.frames_of(payload, len(found), -1, t), []
        frames, foreign = self.carrier.take(found, t)
        return payload, canonical(frames), foreign

    def send_tick(self, tick: int, nodes: bytes, frames: Sequence[can.Message]) -> None:
        """The TICK down: the nodes' sections (``nodes``, as `collect` gives them), then the
        scheduler's own ``frames``."""
        own = wire.sections_payload([(self.me, len(frames), self.carrier.send(frames))])
        data = wire.pack(
            wire.TICK,
            self.me,
            self.run,
            tick,
            len(self.nodes) + 1,
            nodes + own,
            time=tick * self.dt,
        )
        self._keep(tick, data)
