"""A run plan on the bus: in this process, or one process per node.

`run` takes a scenario (or the plan already built from it), opens its run folder, writes the
plan (plan.json) and the fault ledger (faults.json) into it, and hands the plan's nodes, the
fault scripts' hooks and the trace markers to the kernel (`cosim.run.execute`). On a
multi-process bus the kernel starts `rbs node NAME` for every node, or with ``elsewhere``
waits for nodes started elsewhere; `serve_node` is the body of such a process.
"""

from __future__ import annotations

import os
import socket
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

from cosim.bus import MULTI_PROCESS, SILKIT, BusSpec
from cosim.errors import ConfigError
from cosim.frames import rx_filters
from cosim.gateway import WALL_CLOCK
from cosim.node import Node, NodeContext
from cosim.run import RunOptions, RunResult, execute
from cosim.runfolder import RunFolder
from cosim.standin import Relays
from cosim.transports.lockstep.carriers import Inline, OnBus
from cosim.transports.lockstep.channel import Lockstep
from cosim.transports.lockstep.node_process import Part, serve
from cosim.transports.lockstep.scheduler import STARTUP
from scenarios.options import NODES
from scenarios.plan import RunPlan, build, from_record
from scenarios.scenario import Scenario

PLAN = "plan.json"
LEDGER = "faults.json"


def run(
    what: Scenario | RunPlan,
    out: Path | RunFolder | None = None,
    bus: BusSpec | None = None,
    trace: bool = False,
    realtime: float | None = None,
    progress: Callable[[int], None] | None = None,
    loss: float = 0.0,
    observers: Sequence[Node] = (),
    elsewhere: bool = False,
    startup: float = STARTUP,
    participants: str | None = None,
) -> RunResult:
    """Runs a scenario's plan in this process, or for a multi-process bus one process per
    node: on the bus's port (and the two above it for control) if it names one, else on
    free ports. The node processes are spawned here, or with ``elsewhere`` started elsewhere
    (`rbs node NAME`, containers) and waited for; ``startup`` seconds for all to come up.
    ``loss`` drops that share of the lockstep's datagrams, for testing. On SIL Kit,
    ``participants`` groups the nodes (`scenarios.participants`)."""
    plan = what if isinstance(what, RunPlan) else build(what)
    bus = bus or BusSpec()
    check_external(plan.scenario.external, bus.interface, realtime, elsewhere)
    folder = out if isinstance(out, RunFolder) or out is None else RunFolder(out)
    if folder is not None:
        folder.write_json(PLAN, plan.record())
        folder.write_json(LEDGER, plan.ledger())
    options = RunOptions(
        folder,
        plan.describe(),
        trace,
        realtime,
        progress,
        observers,
        hooks=plan.hooks(),
        markers=plan.markers(),
    )
    if plan.scenario.external and bus.interface in WALL_CLOCK:
        options.external = plan.external_ids()  # the rest of the bus, in this process
    elif bus.interface in MULTI_PROCESS:
        bus = _multi_process(plan, bus, options, folder, elsewhere, loss, startup)
    elif bus.interface == SILKIT:
        _silkit(plan, bus, options, folder, elsewhere, startup, participants)
    ctx = NodeContext(plan.scenario.dt, plan.scenario.seed, plan.db, folder)
    return execute(plan.db, plan.nodes(), ctx, plan.n_ticks, bus, options)


def check_external(external, interface: str, realtime: float | None, elsewhere: bool) -> None:
    """External nodes need a bus others can be on: SIL Kit (in its time synchronisation), or
    a real bus by the wall clock, the testbed's nodes in one process (`cosim.gateway`)."""
    if not external:
        return
    names = ", ".join(external)
    if interface in WALL_CLOCK and not realtime:
        raise ConfigError(
            f"external node(s) {names} on {interface}: the run goes by the wall clock, at "
            "--realtime FACTOR (1: real time)"
        )
    if interface in WALL_CLOCK and elsewhere:
        raise ConfigError(
            f"external node(s) {names} on {interface}: the testbed's nodes run in one process "
            "beside them, not started elsewhere (--nodes external)"
        )
    if interface != SILKIT and interface not in WALL_CLOCK:
        raise ConfigError(
            f"external node(s) {names}: they join a run on --bus silkit (a participant of that "
            f"name) or on a real bus by the wall clock ({', '.join(WALL_CLOCK)}), not on "
            f"{interface}"
        )


def _multi_process(
    plan: RunPlan,
    bus: BusSpec,
    options: RunOptions,
    folder: RunFolder | None,
    elsewhere: bool,
    loss: float,
    startup: float,
) -> BusSpec:
    """The lockstep channel of a multi-process run (the port above the data port) and how
    its node processes start; returns the bus on the run's data port."""
    if folder is None:
        raise ConfigError(f"a run on {bus.interface} needs a run folder")
    if elsewhere and not bus.port:
        raise ConfigError("nodes started elsewhere need the run's port")
    port = bus.port or free_port()
    options.lockstep = Lockstep(port=port + 1, loopback=not elsewhere, loss=loss)
    options.startup = startup
    options.plan = _nodes_plan(plan, folder, bus)
    if not elsewhere:  # else the nodes are started elsewhere: the scheduler waits
        options.spawn = _spawn(port, loss)
    return replace(bus, port=port)


def _nodes_plan(plan: RunPlan, folder: RunFolder, bus: BusSpec) -> dict:
    """What the node processes are sent: the plan, the run folder they share, the bus."""
    return {
        **plan.record(),
        "folder": str(folder.path),
        "bus": {"interface": bus.interface, "channel": bus.where},
    }


def _silkit(plan, bus, options, folder, elsewhere, startup, participants) -> None:
    """The groups of a run on SIL Kit and how their processes start."""
    from scenarios.participants import DEFAULT, groups

    if folder is None:
        raise ConfigError("a run on silkit needs a run folder")
    if elsewhere and not bus.registry:
        raise ConfigError("participants started elsewhere need the run's --registry")
    ours = [n for n in NODES if n not in plan.scenario.external]
    options.participants = groups(participants or DEFAULT, ours)
    options.external = plan.external_ids()
    options.startup = startup
    options.plan = _nodes_plan(plan, folder, bus)
    if not elsewhere:
        parent = os.getpid()
        options.spawn = lambda group, index, run: [
            *(sys.executable, "-m", "cosim.cli", "node", group, "--bus", SILKIT),
            *("--parent", str(parent)),
        ]


def _spawn(port: int, loss: float) -> Callable[[str, int, int], list[str]]:
    """The command line of a node process the scheduler starts: ``rbs node NAME``."""
    parent = os.getpid()

    def argv(name: str, index: int, run: int) -> list[str]:
        return [
            sys.executable,
            "-m",
            "cosim.cli",
            "node",
            name,
            "--port",
            str(port),
            "--index",
            str(index),
            "--run",
            str(run),
            "--parent",
            str(parent),
            "--loopback",
            *(["--loss", repr(loss)] if loss else []),
        ]

    return argv


def prepare(name: str, index: int) -> Callable[[dict], Part]:
    """How a node process makes its part of the run from the plan its scheduler sends."""

    def part(record: dict) -> Part:
        plan = from_record(record)
        node = plan.node(name)
        folder = RunFolder(record["folder"], join=True)  # shared with the scheduler
        ctx = NodeContext(plan.scenario.dt, plan.scenario.seed, plan.db, folder)
        bus = BusSpec(record["bus"]["interface"], record["bus"]["channel"], bitrate=None)
        if bus.interface == SILKIT:
            carrier = None
        elif bus.interface == "socketcan":
            hears = [(plan.db.codec(m).frame_id, plan.db.codec(m).is_extended) for m in node.rx]
            known = [(c.frame_id, c.is_extended) for c in plan.db.codecs]
            carrier = OnBus(bus.open(rx_filters(plan.db, node.rx)), known, bus.where, hears)
        else:
            carrier = Inline(plan.db.codec(m).frame_id for m in node.rx)
        hooks = plan.hooks().get(name, [])
        names = record.get("names", [])
        return Part(node, hooks, ctx, carrier, names, plan.n_ticks, folder.written)

    return part


def serve_node(name: str, index: int, where: Lockstep, run: int = 0, wait: float = 120.0) -> None:
    """The body of a node process: one node of the run on ``where``, until it ends."""
    serve(name, index, where, prepare(name, index), run=run, wait=wait)


def serve_group(group: str, registry: str, wait: float = 120.0, quiet: bool = False) -> None:
    """The body of a SIL Kit participant process: the nodes of ``group``, until the run
    ends."""
    from cosim.transports.silkit.member import serve as serve_silkit

    def relays(record: dict) -> Relays:
        plan = from_record(record)
        folder = RunFolder(record["folder"], join=True)
        ctx = NodeContext(plan.scenario.dt, plan.scenario.seed, plan.db, folder)
        return Relays(plan.db, ctx, plan.external_ids(), plan.hooks())  # the external nodes

    serve_silkit(
        group, registry, lambda record, name: prepare(name, 0)(record), wait, quiet, relays
    )


def free_port() -> int:
    """A data port for a run of its own (its lockstep channel is on the two above)."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a:
            a.bind(("", 0))
            port = a.getsockname()[1]
        if port > 65533:
            continue
        free = True
        for above in (port + 1, port + 2):
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as b:
                try:
                    b.bind(("", above))
                except OSError:
                    free = False
        if free:
            return port
