"""A run plan on the bus: in this process, or one process per node.

`run` takes a scenario (or the plan already built from it), opens its run folder, writes the
plan (plan.json) and the fault ledger (faults.json) into it, and hands the plan's nodes, the
fault scripts' hooks and the trace markers to the kernel (`cosim.run.execute`). On a
multi-process bus the kernel starts `rbs node NAME` for every node, or with ``external``
waits for nodes started elsewhere; `serve_node` is the body of such a process.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path

from cosim.bus import MULTI_PROCESS, BusSpec
from cosim.errors import ConfigError
from cosim.multiproc import (
    STARTUP,
    Control,
    data_filters,
    exit_quietly_on_sigterm,
    free_ports,
    node_argv,
    serve,
)
from cosim.node import Node, NodeContext
from cosim.run import RunOptions, RunResult, execute
from cosim.runfolder import RunFolder
from scenarios.plan import NODES, RunPlan, build
from scenarios.scenario import Scenario

PLAN = "plan.json"
LEDGER = "faults.json"


def run(
    what: Scenario | RunPlan,
    out: Path | None = None,
    bus: BusSpec | None = None,
    trace: bool = False,
    realtime: float | None = None,
    progress: Callable[[int], None] | None = None,
    control_loss: float = 0.0,
    observers: Sequence[Node] = (),
    external: bool = False,
    startup: float = STARTUP,
) -> RunResult:
    """Runs a scenario's plan in this process, or for a multi-process bus one process per
    node: on the bus's port (and the two above it for control) if it names one, else on
    free ports. The node processes are spawned here, or with ``external`` started elsewhere
    (`rbs node NAME`, containers) and waited for; ``startup`` seconds for all to come up.
    ``control_loss`` drops that share of the lockstep's control frames, for testing."""
    plan = what if isinstance(what, RunPlan) else build(what)
    bus = bus or BusSpec()
    folder = RunFolder(out) if out is not None else None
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
    if bus.interface in MULTI_PROCESS:
        bus = _multi_process(plan, bus, options, folder, external, control_loss, startup)
    ctx = NodeContext(plan.scenario.dt, plan.scenario.seed, plan.db, folder)
    return execute(plan.db, plan.nodes(), ctx, plan.n_ticks, bus, options)


def _multi_process(
    plan: RunPlan,
    bus: BusSpec,
    options: RunOptions,
    folder: RunFolder | None,
    external: bool,
    control_loss: float,
    startup: float,
) -> BusSpec:
    """The control channels of a multi-process run and how its node processes start;
    returns the bus on the run's data port."""
    if folder is None:
        raise ConfigError(f"a run on {bus.interface} needs a run folder")
    if external and not bus.port:
        raise ConfigError("nodes started elsewhere need the run's port")
    data_port, sync_port, ack_port = (
        (bus.port, bus.port + 1, bus.port + 2) if bus.port else free_ports(3)
    )
    options.control = Control(
        sync_port=sync_port, ack_port=ack_port, loss=control_loss, startup=startup
    )
    if not external:  # else the nodes are started elsewhere: the scheduler waits
        options.spawn = node_argv(
            [
                "--plan",
                str(folder.path / PLAN),
                "--bus",
                bus.interface,
                "--channel",
                bus.where,
                "--port",
                str(data_port),
                "--sync-port",
                str(sync_port),
                "--ack-port",
                str(ack_port),
                "--out",
                str(folder.path),
                "--control-loss",
                repr(control_loss),
            ]
        )
    return replace(bus, port=data_port)


def serve_node(name: str, plan: RunPlan, bus: BusSpec, control: Control, index: int, out: Path):
    """The body of a node process: one node of the plan's run, until the scheduler stops."""
    exit_quietly_on_sigterm()
    node = plan.node(name)
    folder = RunFolder(out, join=True)  # a node may start before its scheduler
    data = bus.open(data_filters(plan.db))  # every frame, to count them; the runtime picks
    ctx = NodeContext(plan.scenario.dt, plan.scenario.seed, plan.db, folder)
    serve(
        node,
        ctx,
        plan.db,
        data,
        control,
        index,
        loopback=bus.interface == "udp_multicast",
        hooks=plan.hooks().get(name, []),
    )


__all__ = ["NODES", "run", "serve_node"]
