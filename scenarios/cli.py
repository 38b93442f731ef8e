"""``rbs run`` (one scenario on the bus, written to a run folder) and ``rbs node`` (one node
of a multi-process run, as the scheduler starts it). Only their parsers are made at import
(``rbs --help``): the kernel, the nodes and the monitors load when a command runs."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.cli import from_env
from cosim.errors import ConfigError
from cosim.options import DEFAULT_PORT, DEFAULT_TX_BUFFERS, MULTI_PROCESS, add_registry_argument
from scenarios.options import NODES, bitrate, port_of, scenario_arguments, scenario_from

if TYPE_CHECKING:
    from cosim.bus import BusSpec


def add_run_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="run a scenario: driver, six ECUs and the plant on a CAN bus",
        description="Run a scenario in closed loop: the driver model, the six ECUs and the plant "
        "FMU exchange CAN frames defined by dbc/rbs.dbc. Writes signals.parquet (S1..S25 at "
        "0.1 s, decoded from the bus), manifest.json and, with --trace, trace.blf and trace.asc.",
    )
    scenario_arguments(p)
    p.add_argument(
        "--out", type=Path, metavar="DIR", help="run folder (default: runs/SCENARIO_NAME)"
    )
    p.add_argument(
        "--realtime",
        type=float,
        metavar="FACTOR",
        default=from_env("RBS_REALTIME"),
        help="pace ticks by the wall clock, FACTOR times real time "
        "(default: $RBS_REALTIME, else as fast as possible)",
    )
    _bus_arguments(p)
    _silkit_arguments(p)
    _output_arguments(p)
    p.add_argument(
        "--nodes",
        choices=("spawn", "external"),
        default="spawn",
        help="on udp_multicast, socketcan or silkit: start a process for every node (every "
        "participant on silkit: spawn, the default), or wait for those started elsewhere with "
        "`rbs node NAME`, one container each (external)",
    )
    p.add_argument(
        "--external",
        action="append",
        default=[],
        metavar="NODE",
        help="leave NODE out of the testbed: your own ECU sends its DBC messages in its "
        "place, as a SIL Kit participant named NODE (--bus silkit), or on a real bus by the "
        "wall clock (--bus socketcan or udp_multicast, with --realtime); repeat for several "
        "(adds to the scenario's external)",
    )
    p.add_argument(
        "--wait",
        type=float,
        default=120.0,
        metavar="S",
        help="seconds for every node to come up (default: 120)",
    )
    p.add_argument("--loss", type=float, default=0.0, help=argparse.SUPPRESS)
    p.set_defaults(func=_run)


def _bus_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--bitrate",
        metavar="BIT/S",
        help="the timed bus's bit rate: frames arbitrate and take their true length in bits "
        "of virtual time; 'none' is the ideal bus, which carries any number of frames at once "
        "(default: 500000 on rbs_local and virtual; the multi-process buses are never timed)",
    )
    p.add_argument(
        "--tx-buffers",
        type=int,
        default=DEFAULT_TX_BUFFERS,
        metavar="N",
        help="on the timed bus, the frames of one ID a node's controller holds; a frame sent "
        f"to a full queue is dropped and counted (default: {DEFAULT_TX_BUFFERS})",
    )


def _silkit_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("Vector SIL Kit (--bus silkit)")
    add_registry_argument(g, own=True)
    g.add_argument(
        "--network",
        metavar="NAME",
        help="the SIL Kit CAN network the frames travel on (default: CAN1)",
    )
    g.add_argument(
        "--participants",
        metavar="GROUPS",
        default=from_env("RBS_PARTICIPANTS"),
        help="which nodes share a participant (one process): groups separated by commas, each "
        "nodes joined by + (plant+driver), ecus (the six ECUs) or all; each: one participant a "
        "node; a node no group names is one of its own (default: $RBS_PARTICIPANTS, else all, "
        "the fastest; benchmarks/closed_loop.py reports each grouping's cost)",
    )


def _output_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--trace",
        nargs="?",
        const="blf,asc",
        metavar="FORMATS",
        help="also write the bus trace: trace.blf and trace.asc, or the formats named, e.g. "
        "--trace log (candump's log, which canplayer replays) or --trace blf,log,trc",
    )
    p.add_argument(
        "--dump",
        action="store_true",
        help="print every frame candump-style, decoded, as the run goes",
    )
    p.add_argument(
        "--monitor",
        action="store_true",
        help="run the bus monitor: message rates against thresholds learned from a nominal "
        "run, alive counters, timeouts (alarms.json), and the residual tests, eq. (26) and "
        "the CUSUM, against the nominal reference, with thresholds learned from nominal runs "
        "like this one (residual_alarms.json)",
    )


def add_node_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "node",
        help="run one node of a multi-process run (started by `rbs run --bus ...`, or by "
        "hand for `rbs run --nodes external`)",
        description="Run one node (driver, ptc, bcu, engine_ecu, motor1_cu, motor2_cu, "
        "brake_cu, plant) in this process, in lockstep with the scheduler of `rbs run --bus "
        "udp_multicast` or `--bus socketcan`. The node needs no scenario: the scheduler sends "
        "it the run's plan (the vehicle, the faults, the bus), so every node runs the same "
        "run. `rbs run` starts these itself; with `--nodes external` it waits for nodes "
        "started like this, whose defaults (the port, the index from the node's place in "
        "the run) join it.",
    )
    p.add_argument(
        "name",
        help="the node (driver, ptc, bcu, engine_ecu, motor1_cu, motor2_cu, brake_cu, plant); "
        "on silkit the participant: a node or a group of the run's --participants",
    )
    p.add_argument(
        "--bus",
        choices=("lockstep", "silkit"),
        default="silkit" if from_env("RBS_BUS") == "silkit" else "lockstep",
        help="how the run is joined: its lockstep channel (udp_multicast or socketcan runs, "
        "the default) or Vector SIL Kit (default: silkit where $RBS_BUS is)",
    )
    add_registry_argument(p)
    p.add_argument(
        "--port",
        type=int,
        default=from_env("RBS_PORT", DEFAULT_PORT),
        help="the run's data port; its lockstep channel is on the next "
        f"(default: $RBS_PORT, else {DEFAULT_PORT})",
    )
    p.add_argument(
        "--index", type=int, help="the node's index in the run (default: its place in the run)"
    )
    p.add_argument(
        "--wait",
        type=float,
        default=120.0,
        metavar="S",
        help="seconds to wait for the scheduler before giving up (default: 120)",
    )
    p.add_argument("--run", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--parent", type=int, help=argparse.SUPPRESS)
    p.add_argument("--loss", type=float, default=0.0, help=argparse.SUPPRESS)
    p.add_argument("--loopback", action="store_true", help=argparse.SUPPRESS)
    p.set_defaults(func=_node)


def _node(args: argparse.Namespace) -> int:
    from cosim.transports.lockstep.channel import Lockstep
    from cosim.transports.lockstep.node_process import die_with_parent
    from scenarios.run import serve_node

    if args.parent is not None:
        die_with_parent(args.parent)
    if not args.wait > 0:
        raise ConfigError(f"--wait must be positive, got {args.wait}")
    if args.bus == "silkit":
        from scenarios.run import serve_group

        if not args.registry.startswith("silkit://"):
            raise ConfigError(f"--registry must be a silkit://HOST:PORT URI, got {args.registry}")
        serve_group(args.name, args.registry, wait=args.wait, quiet=args.parent is not None)
        return 0
    if args.name not in NODES:
        raise ConfigError(f"no node '{args.name}': one of {', '.join(NODES)}")
    index = NODES.index(args.name) if args.index is None else args.index
    if not 0 <= index < 255:
        raise ConfigError(f"--index must be 0..254, got {index}")
    if not args.wait > 0:
        raise ConfigError(f"--wait must be positive, got {args.wait}")
    where = Lockstep(port=port_of(args.port) + 1, loopback=args.loopback, loss=args.loss)
    serve_node(args.name, index, where, run=args.run, wait=args.wait)
    return 0


def _run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from cosim.dump import Dump
    from cosim.runfolder import RunFolder
    from cosim.traces import formats
    from scenarios.plan import build, never_fire
    from scenarios.run import check_external, run

    scenario = scenario_from(args)
    bus, elsewhere = _bus_of(args)
    check_external(scenario.external, args.bus, args.realtime, elsewhere)
    plan = build(scenario)
    folder = RunFolder(args.out or Path("runs") / scenario.name)  # before any long work
    for name in never_fire(plan):
        print(
            f"rbs run: warning: fault {name} starts after the run's end "
            f"({scenario.duration:g} s): it will never fire",
            file=sys.stderr,
        )
    if elsewhere:
        silkit = args.bus == "silkit"
        where = f"the SIL Kit registry {bus.registry}" if silkit else f"port {args.port}"
        print(
            f"waiting up to {args.wait:g} s for nodes {', '.join(NODES)} on {where}",
            file=sys.stderr,
            flush=True,
        )
    observers = [Dump(plan.db, bus.where)] if args.dump else []
    monitors = _monitors(scenario, plan.db, bus) if args.monitor else []
    bar = tqdm(
        total=scenario.n_ticks,
        unit="tick",
        unit_scale=True,
        disable=args.dump or not sys.stderr.isatty(),
        desc=scenario.name,
    )
    try:
        result = run(
            plan,
            folder,
            bus,
            trace=formats(args.trace) if args.trace else (),
            realtime=args.realtime,
            progress=lambda k: bar.update(k - bar.n),
            loss=args.loss,
            observers=[*observers, *monitors],
            elsewhere=elsewhere,
            startup=args.wait,
            participants=args.participants,
        )
    finally:
        bar.close()
    print(_report(result, scenario, args.bus, plan.db, monitors))
    _warn_silent(result.summary)
    print(f"wrote {folder.path}")
    return 0


def _warn_silent(summary: dict) -> None:
    """An external node that sent nothing leaves its signals at 0 in signals.parquet: said."""
    heard = {**summary.get("silkit", {}), **summary.get("gateway", {})}.get("external_frames", {})
    for node in (node for node, n in heard.items() if not n):
        text = f"external node {node} sent none of its messages: their signals in signals.parquet"
        print(f"rbs run: warning: {text} are 0, not values it sent", file=sys.stderr)


def _bus_of(args: argparse.Namespace) -> tuple[BusSpec, bool]:
    """The bus the options name, and whether its nodes are started elsewhere."""
    from cosim.bus import BusSpec

    if args.realtime is not None and not args.realtime > 0:
        raise ConfigError(f"--realtime must be positive, got {args.realtime}")
    if not args.wait > 0:
        raise ConfigError(f"--wait must be positive, got {args.wait}")
    elsewhere = args.nodes == "external"
    if elsewhere and args.bus not in (*MULTI_PROCESS, "silkit"):
        raise ConfigError(f"--nodes external needs --bus {', '.join(MULTI_PROCESS)} or silkit")
    silkit = args.bus == "silkit"
    for option in ("network", "participants"):
        if getattr(args, option) is not None and not silkit:
            raise ConfigError(f"--{option} is for --bus silkit")
    if silkit and args.participants is not None:
        from scenarios.participants import groups

        groups(args.participants)  # refused here, before any run is made
    bus = BusSpec(
        args.bus,
        args.network or args.channel if silkit else args.channel,
        port=port_of(args.port),
        bitrate=bitrate(args.bitrate),
        tx_buffers=args.tx_buffers,
        registry=args.registry if silkit else None,
    )
    return bus, elsewhere


def _report(result, scenario, backend: str, db, monitors) -> str:
    from scenarios.summary import bus_text, summary_text

    lines = [
        f"{scenario.name}: {scenario.duration:g} s on {backend} in {result.wall_time:.1f} s "
        f"({scenario.duration / result.wall_time:.0f}x real time)",
        summary_text(result.summary.get("plant", {})),
    ]
    if "bus" in result.summary:
        lines.append(bus_text(result.summary["bus"], db))
    if monitors:
        lines.append(_alarms_text(monitors, result.summary["monitor"]))
    return "\n".join(lines)


def _monitors(scenario, db, bus: BusSpec) -> list:
    """The bus monitor and the residual test, with thresholds learned from nominal runs (made
    first where the cache lacks them, said in one line)."""
    from cosim.gateway import TOLERANCE, WALL_CLOCK
    from diagnosis.online.monitor import BusMonitor
    from diagnosis.online.residual_node import ResidualMonitor
    from scenarios.nominal import monitoring

    rates, ref, th = monitoring(scenario, bus.bitrate)
    slack = TOLERANCE if scenario.external and bus.interface in WALL_CLOCK else 0.0
    bus_monitor = BusMonitor(db, rates, bitrate=bus.bitrate, tolerance=slack)
    return [bus_monitor, ResidualMonitor(db, ref, th)]


def _alarms_text(monitors: list, heard: dict) -> str:
    from scenarios.summary import heard_text

    alarms = sorted(a for m in monitors for a in m.alarms)
    lines = [f"  bus monitor: {len(alarms)} alarm(s)", heard_text(heard)]
    first: dict[tuple[str, str], object] = {}
    for alarm in alarms:
        first.setdefault((alarm.test, alarm.message), alarm)
    lines += [f"    first {alarm.line()}" for alarm in list(first.values())[:12]]
    return "\n".join(lines)
