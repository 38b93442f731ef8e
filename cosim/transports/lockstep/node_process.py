"""A node in a process of its own: how it joins a multi-process run, steps in lockstep and
leaves.

1. It says HELLO on the run's lockstep channel until the scheduler sends the run's PLAN (a
   node started for one run, ``run``, takes only that run's), then makes its part of the run
   from it (``prepare``: the node, its fault scripts, its context, its bus), says READY and
   waits for START.
2. Tick by tick (`peer`): the others' frames of the tick before in, a step, its own
   frames out in its TICK.
3. After the last tick it says BYE with its summary until the scheduler's FIN.

It never waits silently and never outlives its run: it says what it waits for, gives up
after ``wait`` seconds without a scheduler, leaves when the scheduler has been quiet for
``LOST`` seconds or says ABORT, and a spawned node dies with the process that spawned it.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import can

from cosim.errors import SimulationError
from cosim.node import Hook, Node, NodeContext
from cosim.runtime import NodeRuntime
from cosim.transports.lockstep import wire
from cosim.transports.lockstep.channel import Link, Lockstep
from cosim.transports.lockstep.peer import Member

LOST = 5.0  # s of silence from the scheduler after which a node leaves
HELLO_EVERY = 0.25  # s between HELLOs, READYs and BYEs until they are answered


@dataclass
class Part:
    """What a node process runs, made from the run's plan: the node, its hooks, its context
    and the carrier of its frames (`carriers`), with the participants of the run."""

    node: Node
    hooks: Sequence[Hook]
    ctx: NodeContext
    carrier: object
    names: list[str]
    n_ticks: int
    files: list[str] = field(default_factory=list)


class Outbox:
    """The bus a node's runtime sends on: the frames of one tick, for its TICK."""

    def __init__(self):
        self.frames: list[can.Message] = []

    def send(self, frame: can.Message, timeout: float | None = None) -> None:
        self.frames.append(frame)


def serve(
    name: str,
    index: int,
    where: Lockstep,
    prepare: Callable[[dict], Part],
    run: int = 0,
    wait: float = 120.0,
) -> None:
    """Runs node ``name`` (participant ``index``) of the run on ``where``, until it ends."""
    link = Link(where, where.down, where.up)
    try:
        run_id, record = _join(link, name, index, run, wait)
        part = prepare(record)
        _lockstep(link, run_id, index, part)
    finally:
        link.close()


def _join(link: Link, name: str, index: int, run: int, wait: float) -> tuple[int, dict]:
    """HELLO until the run's PLAN is all in; its run and record. A node started for a run
    (by its scheduler) waits quietly; one started by hand says what it waits for."""
    if not run:
        print(
            f"node {name}: waiting up to {wait:g} s for a scheduler on {link.where}",
            file=sys.stderr,
            flush=True,
        )
    deadline = time.monotonic() + wait
    plans: dict[int, dict[int, bytes]] = {}
    hello = wire.pack(wire.HELLO, index, run, payload=name.encode())
    while time.monotonic() < deadline:
        link.send(hello)
        end = time.monotonic() + HELLO_EVERY
        while (left := end - time.monotonic()) > 0:
            data = link.recv(left)
            for item in [data, *link.drain()] if data is not None else []:
                try:
                    d = wire.unpack(item)
                except wire.BadDatagram:
                    continue
                if d.kind != wire.PLAN or (run and d.run != run):
                    continue
                got = plans.setdefault(d.run, {})
                got[d.tick] = d.payload
                if len(got) == d.count:
                    record = wire.joined(got[i] for i in range(d.count))
                    if record.get("names", [])[index : index + 1] == [name]:
                        return d.run, record
    raise SimulationError(f"node {name}: no scheduler on {link.where} in {wait:g} s")


def _lockstep(link: Link, run: int, index: int, part: Part) -> None:
    outbox = Outbox()
    runtime = NodeRuntime(part.node, part.ctx.db, outbox, part.ctx.dt, hooks=part.hooks)
    state = {"start": False, "fin": False}
    joined = time.monotonic()

    def handle(d: wire.Datagram) -> None:
        if d.run != run or d.sender != wire.SCHEDULER:
            return
        if d.kind == wire.ABORT:
            raise SimulationError(f"the scheduler stopped the run: {d.payload.decode()}")
        state["start"] |= d.kind == wire.START
        state["fin"] |= d.kind == wire.FIN

    def watch() -> None:
        if time.monotonic() - end.heard.get(wire.SCHEDULER, joined) > LOST:
            raise SimulationError(f"node {part.names[index]}: the scheduler went quiet")

    end = Member(link, run, index, part.carrier, part.ctx.dt, handle, watch)
    runtime.start(part.ctx)
    _until(end, lambda: state["start"] or bool(end.down), wire.READY, watch)
    for k in range(part.n_ticks + 1):
        if k:
            frames = end.collect(k - 1)
            runtime.inputs.tick = k
            if frames:
                runtime.deliver(k, frames)
        if k == part.n_ticks:
            break
        outbox.frames = []
        runtime.transmit(k)
        end.send_tick(k, outbox.frames)
    summary = {**runtime.finish(), **_counts(end)}
    bye = wire.encode_json({"summary": summary, "files": part.files})
    _until(end, lambda: state["fin"], wire.BYE, watch, bye)


def _until(end: Member, done: Callable[[], bool], kind: int, watch, payload=b"") -> None:
    """Says ``kind`` every `HELLO_EVERY` seconds until ``done()``."""
    while not done():
        end.send(kind, payload=payload)
        stop = time.monotonic() + HELLO_EVERY
        while not done() and (left := stop - time.monotonic()) > 0:
            end.pump(left)
        watch()


def _counts(end: Member) -> dict:
    return {"dropped_datagrams": dict(end.counts)} if end.counts else {}


def die_with_parent(parent: int) -> None:
    """In a spawned node: the kernel ends this process when ``parent`` dies (Linux), and
    SIGTERM from the scheduler ends it without a traceback."""
    signal.signal(signal.SIGTERM, lambda *_: os._exit(143))
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    if os.getppid() != parent:  # it died before the line above
        os._exit(143)
