"""A group of nodes as one SIL Kit participant: ``rbs node GROUP --bus silkit``.

It joins the registry under the group's name, takes the run's plan from ``rbs/plan``, makes
its nodes' parts of the run from it (``prepare(record, name)``, as a node process of the
lockstep does) and steps them at every tick of SIL Kit's virtual time: the frames every
other participant sent in the tick before, with those its own nodes sent to each other, in
the canonical order; then each node's step, its frames sent on the network. At its last tick
it publishes its report on ``rbs/report`` and waits for the run's stop.

A group started by hand says what it waits for and gives up after ``wait`` seconds without a
plan; a group whose run participant leaves, or whose run is aborted, ends in one line.
"""

from __future__ import annotations

import ctypes as C
import os
import sys
import threading
from collections.abc import Callable

from cosim.errors import SimulationError
from cosim.frames import canonical
from cosim.runtime import NodeRuntime
from cosim.transports.lockstep.node_process import Outbox, Part
from cosim.transports.silkit import capi
from cosim.transports.silkit.install import need
from cosim.transports.silkit.participant import PLAN_TOPIC, REPORT_TOPIC, Participant, join
from cosim.transports.silkit.scheduler import RUN, decode, encode, external_of

STOPPING = 70  # SilKit_ParticipantState_Stopping


def serve(
    group: str,
    registry: str,
    prepare: Callable[[dict, str], Part],
    wait: float = 120.0,
    quiet: bool = False,
    relays: Callable[[dict], Callable[[int, list], list] | None] = lambda record: None,
) -> None:
    """Runs the nodes of participant ``group`` in the run on ``registry``, until it ends.
    ``relays(record)``: what the frames of a tick go through as they come in (the faults on
    the run's external nodes, `cosim.standin.Relays`), or None."""
    lib = capi.load(need().library)
    part = join(lib, group, registry, wait)
    try:
        record = _plan(part, wait, quiet)
        nodes = record.get("participants", {}).get(group)
        if nodes is None:
            known = ", ".join(record.get("participants", {})) or "none"
            raise SimulationError(f"the run has no participant '{group}' (its groups: {known})")
        parts = [prepare(record, name) for name in nodes]
        part.relay = relays(record) or None
        _run(lib, part, record, parts)
    finally:
        part.close()


def _plan(part: Participant, wait: float, quiet: bool) -> dict:
    got: list[bytes] = []
    came = threading.Event()

    def on_plan(blob: bytes) -> None:
        got.append(blob)
        came.set()

    part.subscribe(PLAN_TOPIC, on_plan)
    if not quiet:
        print(
            f"participant {part.name}: waiting up to {wait:g} s for a run on the SIL Kit "
            f"registry {part.registry}",
            file=sys.stderr,
            flush=True,
        )
    if not came.wait(wait):
        raise SimulationError(f"participant {part.name}: no run on {part.registry} in {wait:g} s")
    return decode(got[-1])


def _run(lib: capi.Library, part: Participant, record: dict, parts: list[Part]) -> None:
    ctx, n_ticks = parts[0].ctx, parts[0].n_ticks
    group = _Dispatched.of(parts) or _Listed(parts)
    report = part.publisher(REPORT_TOPIC)
    sender = list(record["participants"]).index(part.name) + 1
    channel, tag = record["bus"]["channel"], record["tag"]
    part.open_can(channel, ctx.dt, tag, sender=sender, external=external_of(record))
    _watch_run(lib, part)

    def step(k: int) -> None:
        if k <= n_ticks:
            group.receive(k, part.take(k - 1) if k else [])
        if k < n_ticks:
            part.send(group.transmit(k))
        elif k == n_ticks:
            summaries = {rt.node.name: rt.finish() for rt in group.runtimes}
            files = sorted({f for p in parts for f in p.files})
            done = {"participant": part.name, "summaries": summaries, "files": files}
            report(encode({**done, "foreign": part.foreign}))

    try:
        part.lifecycle(step)
        part.start()
        state = part.wait()
    finally:
        group.close()
    if state != capi.SHUTDOWN:
        raise SimulationError(f"participant {part.name}: the run ended {capi.STATES[state]}")


class _Dispatched:
    """A group's nodes on an in-process channel of their own, clocked by the kernel's
    compiled dispatch (`cosim.lockstep.Dispatch`), as in one process: each tick the frames
    of the others, put in its log, and the group's own reach every node whose bus takes
    them, but the sender's; the frames its nodes sent in a tick are the log's then."""

    def __init__(self, runtimes, buses, dispatch):
        self.runtimes, self.buses, self.dispatch = runtimes, buses, dispatch
        self.transmit_all = [rt.transmitter() for rt in runtimes]

    @classmethod
    def of(cls, parts: list[Part]):
        from cosim.bus import BusSpec
        from cosim.frames import rx_filters
        from cosim.lockstep import Dispatch

        ctx = parts[0].ctx
        spec = BusSpec("rbs_local", f"silkit-group-{os.getpid()}", bitrate=None)
        buses = [spec.open(rx_filters(ctx.db, p.node.rx)) for p in parts]
        runtimes = [
            NodeRuntime(p.node, ctx.db, b, ctx.dt, hooks=p.hooks)
            for p, b in zip(parts, buses, strict=True)
        ]
        for rt in runtimes:
            rt.start(ctx)
        dispatch = Dispatch.of(runtimes, None)
        if dispatch is None:  # no compiled helper: the Python path, afresh
            for b in buses:
                b.shutdown()
            return None
        return cls(runtimes, buses, dispatch)

    def receive(self, k: int, remote: list) -> None:
        self.dispatch.log.extend((f, None) for f in remote)
        self.dispatch(k)

    def transmit(self, k: int) -> list:
        for tx in self.transmit_all:
            tx(k)
        return [f for f, _ in self.dispatch.log]

    def close(self) -> None:
        self.dispatch.close(self.runtimes)
        for b in self.buses:
            b.shutdown()


class _Listed:
    """A group's nodes in Python: each takes the others' frames and its group's, those of
    the IDs its bus would pass (every extended one), never its own."""

    def __init__(self, parts: list[Part]):
        ctx = parts[0].ctx
        self.boxes = [Outbox() for _ in parts]
        self.runtimes = [
            NodeRuntime(p.node, ctx.db, box, ctx.dt, hooks=p.hooks)
            for p, box in zip(parts, self.boxes, strict=True)
        ]
        for rt in self.runtimes:
            rt.start(ctx)
        self.transmit_all = [rt.transmitter() for rt in self.runtimes]
        self.sent: list[list] = [[] for _ in parts]
        self.wanted = [frozenset(ctx.db.codec(m).frame_id for m in p.node.rx) for p in parts]

    def receive(self, k: int, remote: list) -> None:
        if not k:
            return
        frames = canonical([f for own in self.sent for f in own] + remote)
        for rt, own, ids in zip(self.runtimes, self.sent, self.wanted, strict=True):
            rt.inputs.tick = k
            mine = {id(f) for f in own}
            theirs = [
                f
                for f in frames
                if (f.arbitration_id in ids or f.is_extended_id) and id(f) not in mine
            ]
            if theirs:
                rt.deliver(k, theirs)

    def transmit(self, k: int) -> list:
        out = []
        for i, box in enumerate(self.boxes):
            box.frames = []
            self.transmit_all[i](k)
            self.sent[i] = box.frames
            out += box.frames
        return out

    def close(self) -> None:
        pass


def _watch_run(lib: capi.Library, part: Participant) -> None:
    """Ends this participant when the run's own one leaves."""
    monitor = capi.handle()
    lib.SystemMonitor_Create(C.byref(monitor), part.handle)

    def left(_ctx, _monitor, info) -> None:
        state = C.c_int16()
        lib.LifecycleService_State(C.byref(state), part.lifecycle_service)
        if (info.contents.participant_name or b"") == RUN.encode() and state.value < STOPPING:
            part.fail(SimulationError(f"participant {part.name}: the run's participant left"))

    handler = capi.ConnectionHandler(left)
    part._keep.append(handler)
    lib.SystemMonitor_SetParticipantDisconnectedHandler(monitor, None, handler)
