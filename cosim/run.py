"""Running a set of nodes on a bus, written to a run folder (`cosim.runfolder`).

The logger (`cosim.recorder.Recorder`) samples the monitored signals S1..S25 from the bus
into ``signals.parquet``, one column per signal (named as in the DBC, with its unit and
S-number in the field metadata), and with ``trace`` writes every frame to ``trace.blf`` and
``trace.asc`` (or the formats it names: ``trace.log`` for candump's tools, TRC, CSV) through
python-can's writers. The manifest, written last, says what the run
was (the record its caller gives: scenario, seed, hashes), its backend, the package
versions, every file and the summary of every node.
"""

from __future__ import annotations

import contextlib
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from typing import Any

import numpy as np

from cosim.bus import DEFAULT_PORT, MULTI_PROCESS, SILKIT, BusSpec
from cosim.codec import Database
from cosim.errors import ConfigError
from cosim.frames import rx_filters
from cosim.gateway import WALL_CLOCK, Bridge, Gateway
from cosim.lockstep import run_in_process
from cosim.node import Hook, Node, NodeContext
from cosim.recorder import Recorder
from cosim.runfolder import RunFolder
from cosim.runtime import NodeRuntime
from cosim.standin import Relays
from cosim.timedbus import TimedBus
from cosim.traces import TraceFile, formats
from cosim.transports.lockstep.carriers import Inline, OnBus
from cosim.transports.lockstep.channel import Lockstep
from cosim.transports.lockstep.mirror import Mirror
from cosim.transports.lockstep.node_process import Outbox
from cosim.transports.lockstep.scheduler import STARTUP, Scheduler

SIGNALS = "signals.parquet"


@dataclass
class RunResult:
    """What a finished run produced."""

    times: np.ndarray
    signals: np.ndarray  # samples x monitored signals
    names: list[str]
    summary: dict[str, Any]
    wall_time: float
    folder: RunFolder | None = None

    def signal(self, name: str) -> np.ndarray:
        return self.signals[:, self.names.index(name)]


@dataclass
class RunOptions:
    """How to run: the run folder and what the manifest says of the run (``record``),
    traces, pacing, progress, passive observers in this process (a live dump, the monitor),
    the hooks of each node by name, trace comments, and for multi-process runs the plan the
    nodes are sent (``plan``, a record only the nodes read), the lockstep channel, how to
    start a node's process (``spawn(name, index, run)``; None: the nodes are started
    elsewhere and the scheduler waits ``startup`` seconds for them). On SIL Kit the
    processes are ``participants``, each a group of nodes, and ``spawn`` starts a group."""

    folder: RunFolder | None = None
    record: dict[str, Any] = field(default_factory=dict)
    trace: bool | Sequence[str] = False  # the trace formats (True: BLF and ASC)
    realtime: float | None = None
    progress: Callable[[int], None] | None = None
    observers: Sequence[Node] = ()
    hooks: dict[str, list[Hook]] = field(default_factory=dict)
    markers: list[tuple[float, str]] = field(default_factory=list)  # trace comments (t, text)
    plan: dict[str, Any] = field(default_factory=dict)
    lockstep: Lockstep = field(default_factory=Lockstep)
    spawn: Callable[[str, int, int], list[str]] | None = None
    startup: float = STARTUP
    participants: Sequence[tuple[str, Sequence[str]]] = ()  # SIL Kit: (group, its nodes)
    #: SIL Kit: the frames of the run's external nodes, (ID, extended): node
    external: dict[tuple[int, bool], str] = field(default_factory=dict)


def execute(
    db: Database,
    nodes: Sequence[Node],
    ctx: NodeContext,
    n_ticks: int,
    bus: BusSpec,
    options: RunOptions | None = None,
) -> RunResult:
    """Runs ``nodes`` on the bus of ``db`` for ticks 0 .. n_ticks-1 and writes the run folder:
    all in this process on an in-process bus, or one process per node (started by
    ``options.spawn(name, index)`` or elsewhere, with the logger and the observers here) on
    a multi-process one."""
    o = options or RunOptions()
    record = {**o.record, "backend": bus.interface, "bitrate": bus.bitrate}  # None: ideal
    if o.external and bus.interface in WALL_CLOCK:
        record["paced_by_the_wall_clock"] = {
            "realtime": o.realtime,
            "reproducible": False,
            "why": "the external nodes' frames are taken in the tick they arrive in, by the "
            "wall clock: another run gives other ticks",
        }
    folder = o.folder
    wire = TimedBus(bus.bitrate, ctx.dt, bus.tx_buffers) if bus.bitrate else None
    traces = _open_traces(folder, formats(o.trace)) if o.trace else []
    recorder = Recorder(db, n_ticks, traces, o.markers, stamped=wire is not None)
    started = time.perf_counter()
    try:
        summary = _run(db, nodes, [recorder, *o.observers], ctx, n_ticks, bus, o, wire)
    except BaseException as exc:
        _close_traces(folder, traces, keep=False)
        if folder is not None:
            folder.finish(_manifest(record, {}), complete=False, error=str(exc) or repr(exc))
        raise
    wall = time.perf_counter() - started
    names = [name for _, name, _ in recorder.monitored]
    result = RunResult(recorder.times, recorder.samples, names, summary, wall, folder)
    if folder is not None:
        folder.write_table(SIGNALS, recorder.times, signal_columns(recorder))
        _close_traces(folder, traces, keep=True)
        folder.finish(_manifest(record, summary, wall), complete=True)
    return result


def _run(
    db: Database,
    nodes: Sequence[Node],
    local: Sequence[Node],
    ctx: NodeContext,
    n_ticks: int,
    bus: BusSpec,
    o: RunOptions,
    wire: TimedBus | None,
) -> dict:
    """The run itself; returns the summary of the bus and of every node."""
    if o.external and bus.interface in WALL_CLOCK:
        return _run_gateway(db, nodes, local, ctx, n_ticks, bus, o, wire)
    if bus.interface in MULTI_PROCESS:
        return _run_processes(db, nodes, local, ctx, n_ticks, bus, o)
    if bus.interface == SILKIT:
        return _run_silkit(db, nodes, local, ctx, n_ticks, bus, o)
    return _run_local(db, [*nodes, *local], ctx, n_ticks, bus, o, wire, o.hooks)


def _run_local(db, nodes, ctx, n_ticks, bus, o, wire, hooks) -> dict:
    """Every node in this process, on the in-process bus ``bus``."""
    buses = [bus.open(rx_filters(db, node.rx)) for node in nodes]
    try:
        ports = buses if wire is None else [wire.controller(b) for b in buses]
        runtimes = [
            NodeRuntime(n, db, p, ctx.dt, hooks=hooks.get(n.name, ()))
            for n, p in zip(nodes, ports, strict=True)
        ]
        for rt in runtimes:
            rt.start(ctx)
        run_in_process(runtimes, n_ticks, o.realtime, o.progress, wire)
        summary = {"bus": wire.summary(db)} if wire is not None else {}
        summary.update({rt.node.name: rt.finish() for rt in runtimes})
        return summary
    finally:
        for b in buses:
            b.shutdown()


def _run_gateway(db, nodes, local, ctx, n_ticks, bus, o, wire) -> dict:
    """The testbed's nodes in this process, bridged to the real bus that the external nodes
    are on, by the wall clock (`cosim.gateway`)."""
    if not o.realtime:
        raise ConfigError(f"external nodes on {bus.interface} need --realtime: their pace")
    real = bus.open()
    try:
        rx = [c.name for c in db.codecs if (c.frame_id, c.is_extended) not in o.external]
        relay = Relays(db, ctx, o.external, o.hooks) or None
        echoes = bus.interface == "udp_multicast"  # it gives a sender its own frames back
        where = f"{bus.interface} {bus.where}"
        gateway = Gateway(db, real, o.external, rx, relay, o.realtime, _stderr, echoes, where)
        hooks = {**o.hooks, gateway.name: [Bridge(gateway)]}
        inside = BusSpec("rbs_local", f"gateway-{os.getpid()}-{id(gateway)}", bitrate=bus.bitrate)
        summary = _run_local(db, [*nodes, gateway, *local], ctx, n_ticks, inside, o, wire, hooks)
        return {"pace": gateway.pace_summary(n_ticks), **summary}
    finally:
        real.shutdown()


def _stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def _run_processes(
    db: Database,
    nodes: Sequence[Node],
    local: Sequence[Node],
    ctx: NodeContext,
    n_ticks: int,
    bus: BusSpec,
    o: RunOptions,
) -> dict:
    """One process per node, the logger and the observers here."""
    if ctx.folder is None:
        raise ConfigError(f"a run on {bus.interface} needs a run folder")
    carrier, mirror = _carrier(db, bus, o.lockstep.loopback)
    names = [n.name for n in nodes]
    scheduler = Scheduler(
        names, o.plan, o.lockstep, carrier, ctx.dt, o.spawn, o.startup, mirror=mirror
    )
    why = ""
    try:
        runtimes = [NodeRuntime(n, db, Outbox(), ctx.dt) for n in local]
        for rt in runtimes:
            rt.start(ctx)
        scheduler.start()
        scheduler.step(runtimes, n_ticks, o.realtime, o.progress)
        summary: dict = {"pace": scheduler.pace}
        for i, report in sorted(scheduler.summaries().items()):
            summary[names[i]] = report["summary"]
            for file in report["files"]:
                ctx.folder.adopt(file)
        summary.update({rt.node.name: rt.finish() for rt in runtimes})
        return summary
    except BaseException as exc:
        why = str(exc) or type(exc).__name__
        raise
    finally:
        scheduler.close(why)
        carrier.close()
        if mirror is not None:
            mirror.close()


def _run_silkit(db, nodes, local, ctx, n_ticks, bus, o) -> dict:
    """One SIL Kit participant per group of nodes, the logger and the observers in the
    run's own (`cosim.transports.silkit.scheduler`)."""
    from cosim.transports.silkit.scheduler import SilKitRun

    if ctx.folder is None:
        raise ConfigError("a run on silkit needs a run folder")
    groups = o.participants or [(n.name, [n.name]) for n in nodes]
    spawn = None if o.spawn is None else (lambda group, i: o.spawn(group, i, 0))
    run = SilKitRun(
        groups, o.plan, bus.registry, bus.where, ctx.dt, spawn, o.startup, external=o.external
    )
    try:
        run.part.relay = Relays(db, ctx, o.external, o.hooks) or None
        runtimes = [NodeRuntime(n, db, Outbox(), ctx.dt) for n in local]
        for rt in runtimes:
            rt.start(ctx)
        reports = run.run(runtimes, n_ticks, o.realtime, o.progress)
        silkit: dict = {"foreign_frames": run.foreign}
        if o.external:  # the frames each external node was heard to send
            silkit["external_frames"] = run.part.heard
        summary: dict = {"pace": run.pace, "silkit": silkit}
        by_node = {k: v for r in reports.values() for k, v in r["summaries"].items()}
        summary.update({n.name: by_node[n.name] for n in nodes})
        for file in sorted({f for r in reports.values() for f in r["files"]}):
            ctx.folder.adopt(file)
        summary.update({rt.node.name: rt.finish() for rt in runtimes})
        return summary
    finally:
        run.close()


def _carrier(db: Database, bus: BusSpec, loopback: bool):
    """How the frames travel between the processes, and the copy for python-can's tools."""
    if bus.interface == "udp_multicast":
        return Inline(), Mirror(bus.where, bus.port or DEFAULT_PORT, loopback)
    known = [(c.frame_id, c.is_extended) for c in db.codecs]
    return OnBus(bus.open(), known, bus.where), None


def _open_traces(folder: RunFolder | None, kinds: Sequence[str]) -> list[TraceFile]:
    if folder is None:
        raise ConfigError("traces need a run folder")
    return [folder.trace(f"trace.{kind}") for kind in kinds]


def _close_traces(folder: RunFolder | None, traces: list[TraceFile], keep: bool) -> None:
    for trace in traces:
        trace.close(keep)
        if not keep and folder is not None:
            folder.forget(trace.path.name)


def signal_columns(recorder: Recorder) -> list[tuple[str, np.ndarray, dict]]:
    """S1..S25 as table columns, with unit and S-number in each field's metadata."""
    return [
        (name, recorder.samples[:, i], {"unit": unit, "monitored": f"S{number}"})
        for i, (number, name, unit) in enumerate(recorder.monitored)
    ]


def _manifest(record: dict, summary: dict, wall: float | None = None) -> dict:
    out = {**record, "versions": versions(), "platform": sys.platform, "summary": summary}
    if wall is not None:
        out["wall_time_s"] = round(wall, 3)
    return out


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("rbs-testbed", "python-can", "cantools", "fmpy", "numpy", "pyarrow"):
        with contextlib.suppress(PackageNotFoundError):
            out[pkg] = version(pkg)
    return out
