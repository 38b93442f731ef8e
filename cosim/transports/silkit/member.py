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
from cosim.transports.silkit.scheduler import RUN, decode, encode

STOPPING = 70  # SilKit_ParticipantState_Stopping


def serve(
    group: str,
    registry: str,
    prepare: Callable[[dict, str], Part],
    wait: float = 120.0,
    quiet: bool = False,
) -> None:
    """Runs the nodes of participant ``group`` in the run on ``registry``, until it ends."""
    lib = capi.load(need().library)
    part = join(lib, group, registry, wait)
    try:
        record = _plan(part, wait, quiet)
        nodes = record.get("participants", {}).get(group)
        if nodes is None:
            known = ", ".join(record.get("participants", {})) or "none"
            raise SimulationError(f"the run has no participant '{group}' (its groups: {known})")
        parts = [prepare(record, name) for name in nodes]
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
    boxes = [Outbox() for _ in parts]
    runtimes = [
        NodeRuntime(p.node, ctx.db, box, ctx.dt, hooks=p.hooks)
        for p, box in zip(parts, boxes, strict=True)
    ]
    report = part.publisher(REPORT_TOPIC)
    part.open_can(record["bus"]["channel"], ctx.dt, record["tag"])
    _watch_run(lib, part)
    sent: list[list] = [[] for _ in parts]
    wanted = [frozenset(ctx.db.codec(m).frame_id for m in p.node.rx) for p in parts]
    transmit: list = []

    def step(k: int) -> None:
        if 1 <= k <= n_ticks:
            frames = canonical([f for own in sent for f in own] + part.take(k - 1))
            for rt, own, ids in zip(runtimes, sent, wanted, strict=True):
                rt.inputs.tick = k
                mine = {id(f) for f in own}
                theirs = [  # what its bus would pass: its IDs (every extended one), not its own
                    f
                    for f in frames
                    if (f.arbitration_id in ids or f.is_extended_id) and id(f) not in mine
                ]
                if theirs:
                    rt.deliver(k, theirs)
        if k < n_ticks:
            for i, box in enumerate(boxes):
                box.frames = []
                transmit[i](k)
                sent[i] = box.frames
                part.send(box.frames)
        elif k == n_ticks:
            summaries = {rt.node.name: rt.finish() for rt in runtimes}
            files = sorted({f for p in parts for f in p.files})
            name, foreign = part.name, part.foreign
            report(
                encode(
                    {
                        "participant": name,
                        "summaries": summaries,
                        "files": files,
                        "foreign": foreign,
                    }
                )
            )

    for rt in runtimes:
        rt.start(ctx)
    transmit += [rt.transmitter() for rt in runtimes]
    part.lifecycle(step)
    part.start()
    state = part.wait()
    if state != capi.SHUTDOWN:
        raise SimulationError(f"participant {part.name}: the run ended {capi.STATES[state]}")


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
