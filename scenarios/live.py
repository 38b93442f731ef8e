"""The commands that join a running bus from another process: ``rbs dump`` (the frames
candump-style, decoded by the DBC, or logged to a trace) and ``rbs monitor`` (the bus
monitor's alarms as they happen). Only their parsers are made at import (``rbs --help``):
python-can, the kernel and the monitor load when a command runs."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

from cosim.cli import from_env
from cosim.errors import ConfigError
from cosim.options import DEFAULT_BITRATE, add_live_bus_arguments


def add_dump_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "dump",
        help="print the live bus candump-style, decoded by the DBC, or log it to a trace",
        description="Join a running bus and print each frame as candump does (absolute "
        "timestamps), followed by its message and signals decoded by dbc/rbs.dbc; or, with "
        "--log, write the frames to a BLF or ASC trace instead (as FILE.part until the end, so "
        "that FILE is always whole). On a run of the testbed the frames are stamped with the "
        "run's own time (the tick they were sent in) and the dump ends with the run; on a bus "
        "with no lockstep, with the time they came. For a run in one process use `rbs run "
        "--dump` instead.",
    )
    add_live_bus_arguments(p)
    p.add_argument(
        "--dbc",
        type=Path,
        metavar="FILE",
        help="the DBC that decodes the frames (default: the testbed's dbc/rbs.dbc)",
    )
    p.add_argument("--count", type=int, help="stop after this many frames")
    p.add_argument("--raw", action="store_true", help="do not decode")
    p.add_argument(
        "--log",
        type=Path,
        metavar="FILE",
        help="write the frames to FILE (.blf or .asc) instead of printing: stamped with the "
        "run's time on a run of the testbed, else when they came",
    )
    p.set_defaults(func=_dump)


def _dump(args: argparse.Namespace) -> int:
    from cosim.codec import load_file
    from cosim.dump import line
    from cosim.live import Live
    from cosim.traces import TraceFile
    from scenarios.scenario import VEHICLE_DBC

    db = load_file(args.dbc or VEHICLE_DBC)
    live = Live(args, db, rejoin=args.log is None)  # a trace keeps the clock it began on
    trace = TraceFile(args.log) if args.log is not None else None
    seen, keep = [0], False

    def frame(f) -> None:
        seen[0] += 1
        if trace is not None:
            trace.writer.on_message_received(f)
        elif args.count is None or seen[0] <= args.count:
            print(line(f, db, live.channel, decode=not args.raw), flush=True)

    try:
        if trace is not None:
            print(f"logging {live.channel} to {args.log}", file=sys.stderr, flush=True)
        live.run(
            lambda _, frames: [frame(f) for f in frames],
            frame,
            stop=lambda: args.count is not None and seen[0] >= args.count,
        )
        keep = True
    except KeyboardInterrupt:  # Ctrl-C, or SIGTERM from `docker stop`: keep what was logged
        keep = True
    finally:
        if trace is not None:
            trace.close(keep)
            if keep:
                print(f"logged {seen[0]} frames to {args.log}", file=sys.stderr, flush=True)
    return 0


def add_monitor_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "monitor",
        help="the bus monitor's alarms on a running bus as they happen, or on a trace",
        description="With TRACE: the bus monitor and the residual tests (eq. 26, the CUSUM) on a "
        "recorded trace (BLF, ASC, candump .log, TRC, CSV; MF4 with asammdf), its frames "
        "taken tick by tick by their stamps, as the run that wrote it took them; the alarms "
        "are printed and written to DIR/alarms.json (and residual_alarms.json where the trace "
        "carries the monitored signals). Without: join a running bus (udp_multicast or "
        "socketcan) and run the bus monitor "
        "on it: message rates in 1 s windows against thresholds learned from a nominal run, "
        "alive counters, timeouts. Each alarm is printed as it is raised. On a run of the "
        "testbed the monitor follows the run's own clock (its lockstep channel, on the port "
        "above the data port): its windows are the run's 1 s of simulated time, however fast "
        "or slow the run goes against the wall clock, so a run that falls behind its pace "
        "raises no alarm, and the monitor stops when the run ends. On a bus with no lockstep "
        "(a real vehicle, a replay) it counts by the wall clock times --speed, with "
        "--tolerance slack on the thresholds, until a run of the testbed starts there: "
        "then on the run's clock.",
    )
    _trace_arguments(p)
    add_live_bus_arguments(p)
    p.add_argument(
        "--speed",
        type=float,
        default=from_env("RBS_REALTIME", 1.0),
        help="on a bus with no lockstep run: its pace against real time (default: "
        "$RBS_REALTIME, else 1)",
    )
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds of wall time")
    p.add_argument(
        "--tolerance",
        type=float,
        default=0.1,
        help="on a bus with no lockstep run: slack on the rate thresholds for wall-clock "
        "windows (default: 0.1)",
    )
    p.add_argument(
        "--scenario",
        default=from_env("RBS_SCENARIO"),
        help="the scenario whose nominal run gives the thresholds (default: $RBS_SCENARIO; "
        "for a run's own trace, that run's; else profile1)",
    )
    p.set_defaults(func=_monitor)


def _trace_arguments(p: argparse.ArgumentParser) -> None:
    """What ``rbs monitor TRACE`` takes beyond the live options."""
    p.add_argument(
        "trace",
        nargs="?",
        type=Path,
        metavar="TRACE",
        help="a recorded trace to monitor (default: a running bus)",
    )
    p.add_argument(
        "--out",
        type=Path,
        metavar="DIR",
        help="with TRACE: where the alarms go (default: beside it, NAME-monitor; for a run's "
        "own trace, beside its run folder, RUN-trace-monitor)",
    )
    p.add_argument(
        "--dbc",
        type=Path,
        metavar="FILE",
        help="the bus's DBC (default: the scenario's, else the testbed's dbc/rbs.dbc)",
    )
    p.add_argument(
        "--bitrate",
        type=int,
        default=DEFAULT_BITRATE,
        metavar="BIT/S",
        help=f"with TRACE: the bus's bit rate (default: {DEFAULT_BITRATE})",
    )


def _monitor(args: argparse.Namespace) -> int:
    if args.trace is not None:
        from scenarios.replay import monitor_trace

        return monitor_trace(args)
    if not args.speed > 0:
        raise ConfigError(f"--speed must be positive, got {args.speed}")
    from cosim.codec import load_file
    from cosim.feed import Feed
    from cosim.live import Live
    from diagnosis.online.monitor import BusMonitor
    from scenarios.nominal import rate_thresholds
    from scenarios.scenario import load_scenario

    scenario = load_scenario(args.scenario or "profile1")
    db = load_file(args.dbc or scenario.dbc)
    thresholds = rate_thresholds(scenario)
    live = Live(args, db)
    state: dict = {"before": 0}

    def monitor() -> Feed:
        """The monitor, made once the clock is known, and made anew when a run starts on
        a bus it watched by the wall clock: no slack on the run's own clock."""
        if state.get("virtual") != live.virtual:
            state["before"] += len(state["monitor"].alarms) if "monitor" in state else 0
            tolerance = 0.0 if live.virtual else args.tolerance
            state["monitor"] = BusMonitor(db, thresholds, tolerance=tolerance)
            state["feed"] = Feed([state["monitor"]], db, scenario.dt)
            state["start"], state["shown"] = time.monotonic(), 0
            state["virtual"] = live.virtual
        return state["feed"]

    def show() -> None:
        alarms = state["monitor"].alarms
        for alarm in alarms[state["shown"] :]:
            print(alarm.line(), flush=True)
        state["shown"] = len(alarms)

    def on_tick(k: int, frames) -> None:
        monitor().sent(k, frames)
        show()

    def on_frame(frame) -> None:  # no run's clock: ticks by the wall clock times --speed
        feed = monitor()
        wall = int((time.monotonic() - state["start"]) * args.speed / scenario.dt)
        feed.sent(max(wall, (feed.next or 0) - 1), [frame])
        show()

    def over() -> bool:
        return args.duration is not None and time.monotonic() - begun > args.duration

    begun = time.monotonic()
    with contextlib.suppress(KeyboardInterrupt):
        live.run(on_tick, on_frame, stop=over)
    alarms = len(state["monitor"].alarms) if "monitor" in state else 0
    print(f"{state['before'] + alarms} alarm(s)")
    return 0
