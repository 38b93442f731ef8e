"""A recorded trace as the bus monitor would have seen it live: ``rbs monitor TRACE``.

The trace's frames are taken tick by tick by their stamps (`cosim.feed.replay`), in the order
a run takes them in, by the same two monitors as ``rbs run --monitor``: the message-rate,
alive-counter and timeout tests, and the residual tests (eq. 26, the CUSUM) where the trace carries
the monitored signals. So a run's own trace gives back the run's own alarms, and a trace
recorded elsewhere (CANoe's BLF, candump's log, PCAN's TRC) is checked with the paper's tests.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
import sys
from collections import Counter
from pathlib import Path

from cosim.codec import load_file
from cosim.errors import ConfigError
from cosim.feed import Feed, replay
from cosim.framebits import IFS_BITS, frame_bits
from cosim.runfolder import RunFolder
from cosim.traces import read
from diagnosis.online.monitor import BusMonitor
from diagnosis.online.residual_node import ResidualMonitor
from scenarios.nominal import rate_thresholds, reference, residual_thresholds
from scenarios.plan import scenario_of
from scenarios.scenario import load_scenario

HEAD = 200  # frames looked at before the work: the time origin, whether the bus is ours


class _Seen:
    """The IDs of a trace's frames, as they stream past."""

    def __init__(self, frames):
        self.frames, self.ids = frames, Counter()

    def __iter__(self):
        for frame in self.frames:
            self.ids[(frame.arbitration_id, frame.is_extended_id)] += 1
            yield frame


def monitor_trace(args: argparse.Namespace) -> int:
    scenario = _scenario(args)
    db = load_file(args.dbc or scenario.dbc)
    trace: Path = args.trace
    out = args.out or _default_out(trace)
    frames = _Seen(read(trace))
    first = next(iter(frames), None)  # a file that is not a trace fails here, in one line
    if first is None:
        raise ConfigError(f"{trace}: the trace holds no frame")
    known = {(c.frame_id, c.is_extended) for c in db.codecs}
    head = [first, *itertools.islice(frames, HEAD)]
    if not any((f.arbitration_id, f.is_extended_id) in known for f in head):
        raise ConfigError(
            f"{trace}: none of its first {len(head)} frames is a message of {db.name}: not a "
            "trace of this bus (--dbc?)"
        )
    folder = RunFolder(out)
    frames_in = _origin(head, frames, scenario.dt, args.bitrate)
    monitor = BusMonitor(db, rate_thresholds(scenario))
    residuals = ResidualMonitor(db, reference(scenario), residual_thresholds(scenario, False))
    feed = Feed([monitor, residuals], db, scenario.dt, folder)
    logging.getLogger("rbs.node").setLevel(logging.ERROR)  # foreign frames: counted, said once
    fed = replay(frames_in, feed, scenario.dt)
    ours = sum(n for key, n in frames.ids.items() if key in known)
    if not ours:
        raise ConfigError(
            f"{trace}: none of its {fed['frames']} frames is a message of {db.name}: "
            "not a trace of this bus (--dbc?)"
        )
    summary = feed.finish()
    carried = {db.signal_message[n] for n in residuals.names} <= _names(db, frames.ids)
    if not carried:
        folder.forget("residual_alarms.json")
    for alarm in sorted(monitor.alarms + (residuals.alarms if carried else [])):
        print(alarm.line())
    record = {"trace": str(trace), "scenario": scenario.describe(), "fed": fed}
    folder.finish({**record, "summary": summary}, complete=True)
    print(
        _summary(trace, fed, frames.ids, known, monitor, residuals, carried, out), file=sys.stderr
    )
    return 0


def _scenario(args: argparse.Namespace):
    """The scenario the trace is compared with: the one named, else the run's own where the
    trace is a run's (its plan.json beside it), else profile1."""
    if args.scenario is not None:
        return load_scenario(args.scenario)
    plan = args.trace.resolve().parent / "plan.json"
    if plan.exists():
        try:
            return scenario_of(json.loads(plan.read_text())).replace(faults=[])
        except (ValueError, KeyError, ConfigError):
            raise ConfigError(f"{plan}: not a run's plan; name the scenario (--scenario)") from None
    return load_scenario("profile1")


def _default_out(trace: Path) -> Path:
    """Beside the trace: for a run's own trace, beside its run folder (which is the run's)."""
    folder = trace.resolve().parent
    if (folder / "manifest.json").exists():
        return folder.with_name(f"{folder.name}-{trace.stem}-monitor")
    return trace.with_name(f"{trace.stem}-monitor")


def _origin(head: list, rest, dt: float, bitrate: int):
    """The frames, with the origin of their time restored where a converter moved it.

    A trace of the timed bus stamps each frame with its EOF, so its first frame is not at 0
    (it started at 0); python-can's ASC writer counts time from the first frame, so a timed
    trace converted to ASC starts at 0 and every stamp is early by that first frame's
    length. Such a trace (stamps not on the ticks, the first at 0) gets it back.
    """
    first = head[0]
    on_ticks = all(abs(f.timestamp / dt - round(f.timestamp / dt)) < 1e-6 for f in head)
    shift = 0.0
    if not on_ticks and first.timestamp == 0.0:
        bits = frame_bits(
            first.arbitration_id, first.is_extended_id, first.data, first.is_remote_frame, first.dlc
        )
        shift = (bits - IFS_BITS) / bitrate
    for frame in itertools.chain(head, rest):
        if shift:
            frame.timestamp += shift
        yield frame


def _names(db, ids: Counter) -> set[str]:
    return {c.name for c in db.codecs if (c.frame_id, c.is_extended) in ids}


def _summary(trace, fed, ids, known, monitor, residuals, carried, out) -> str:
    foreign = {key: n for key, n in ids.items() if key not in known}
    lines = [
        f"{trace}: {fed['frames']} frames in {fed['ticks']} ticks; {len(monitor.alarms)} bus "
        f"monitor alarm(s)" + (f", {len(residuals.alarms)} residual alarm(s)" if carried else ""),
    ]
    if not carried:
        lines.append("  the trace lacks some monitored signals' messages: no residual test")
    if foreign:
        shown = ", ".join(f"0x{i:X} x{n}" for (i, _), n in sorted(foreign.items())[:6])
        lines.append(f"  {sum(foreign.values())} frame(s) of IDs outside the DBC: {shown}")
    lines.append(f"wrote {out}")
    return "\n".join(lines)
