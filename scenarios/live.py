"""The commands that join a running bus from another process: ``rbs dump`` (the frames
candump-style, decoded by the DBC, or logged to a trace) and ``rbs monitor`` (the bus
monitor's alarms as they happen)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cosim.cli import from_env
from cosim.codec import load_file
from cosim.dump import line
from cosim.errors import ConfigError
from cosim.live import Quiet, add_live_bus_arguments, open_live_bus
from cosim.traces import TraceFile
from diagnosis.online.monitor import BusMonitor
from diagnosis.online.watch import watch
from scenarios.nominal import rate_thresholds
from scenarios.scenario import VEHICLE_DBC, load_scenario


def add_dump_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "dump",
        help="print the live bus candump-style, decoded by the DBC, or log it to a trace",
        description="Join a running bus and print each frame as candump does (absolute "
        "timestamps), followed by its message and signals decoded by dbc/rbs.dbc; or, with "
        "--log, write the frames to a BLF or ASC trace instead (as FILE.part until the end, so "
        "that FILE is always whole). For a run on one process use `rbs run --dump` instead.",
    )
    add_live_bus_arguments(p)
    p.add_argument(
        "--dbc",
        type=Path,
        default=VEHICLE_DBC,
        metavar="FILE",
        help="the DBC that decodes the frames (default: the testbed's dbc/rbs.dbc)",
    )
    p.add_argument("--count", type=int, help="stop after this many frames")
    p.add_argument("--raw", action="store_true", help="do not decode")
    p.add_argument(
        "--log",
        type=Path,
        metavar="FILE",
        help="write the frames to FILE (.blf or .asc, receive timestamps) instead of printing",
    )
    p.set_defaults(func=_dump)


def _dump(args: argparse.Namespace) -> int:
    db = load_file(args.dbc)
    bus, channel = open_live_bus(args)
    trace, quiet, seen, keep = None, Quiet(args.timeout), 0, False
    try:
        if args.log is not None:
            trace = TraceFile(args.log)
            print(f"logging {channel} to {args.log}", file=sys.stderr, flush=True)
        while (args.count is None or seen < args.count) and not quiet.over():
            frame = bus.recv(timeout=0.5)
            if frame is None:
                continue
            quiet.heard()
            if trace is not None:
                trace.writer.on_message_received(frame)
            else:
                print(line(frame, db, channel, decode=not args.raw), flush=True)
            seen += 1
        keep = True
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM from `docker stop`: keep what was logged
        keep = True
    finally:
        bus.shutdown()
        if trace is not None:
            trace.close(keep)
            if keep:
                print(f"logged {seen} frames to {args.log}", file=sys.stderr, flush=True)
    return 0


def add_monitor_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "monitor",
        help="watch a running bus and print the bus monitor's alarms as they happen",
        description="Join a running bus (udp_multicast or socketcan) and run the bus monitor "
        "on it: message rates in 1 s windows against thresholds learned from a nominal run, "
        "alive counters, timeouts. Each alarm is printed as it is raised. Give the run's "
        "--realtime factor as --speed so that windows are in simulated time.",
    )
    add_live_bus_arguments(p)
    p.add_argument(
        "--speed",
        type=float,
        default=from_env("RBS_REALTIME", 1.0),
        help="the run's real-time factor (default: $RBS_REALTIME, else 1)",
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument(
        "--tolerance",
        type=float,
        default=0.1,
        help="slack on the rate thresholds for wall-clock windows (default: 0.1)",
    )
    p.add_argument(
        "--scenario",
        default=from_env("RBS_SCENARIO", "profile1"),
        help="the scenario whose nominal run gives the thresholds "
        "(default: $RBS_SCENARIO, else profile1)",
    )
    p.set_defaults(func=_monitor)


def _monitor(args: argparse.Namespace) -> int:
    if not args.speed > 0:
        raise ConfigError(f"--speed must be positive, got {args.speed}")
    scenario = load_scenario(args.scenario)
    monitor = BusMonitor(
        load_file(scenario.dbc), rate_thresholds(scenario), tolerance=args.tolerance
    )
    bus, channel = open_live_bus(args)
    print(f"monitoring {channel} at {args.speed:g}x real time", file=sys.stderr, flush=True)
    try:
        watch(bus, monitor, scenario.dt, args.speed, args.duration, timeout=args.timeout)
    except KeyboardInterrupt:
        pass
    finally:
        bus.shutdown()
    print(f"{len(monitor.alarms)} alarm(s)")
    return 0
