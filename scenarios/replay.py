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
import math
import sys
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from cosim.codec import load_file
from cosim.errors import ConfigError
from cosim.feed import Feed, replay, tick_of
from cosim.framebits import IFS_BITS, frame_bits
from cosim.runfolder import RunFolder
from cosim.traces import read
from diagnosis.online.monitor import BusMonitor
from diagnosis.online.residual_node import ResidualMonitor
from scenarios.nominal import monitoring
from scenarios.plan import scenario_of
from scenarios.scenario import load_scenario

HEAD = 200  # frames looked at before the work: the time origin, whether the bus is ours


@dataclass
class Survey:
    """What a first pass over a trace finds: the shift that restores its time origin, the
    frames of every ID, and the first and last tick it has frames in."""

    shift: float
    ids: Counter
    first: int
    last: int


def monitor_trace(args: argparse.Namespace) -> int:
    scenario = _scenario(args)
    db = load_file(args.dbc or scenario.dbc)
    trace: Path = args.trace
    out = args.out or _default_out(trace)
    known = {(c.frame_id, c.is_extended) for c in db.codecs}
    head, rest = _head(trace, db, known)
    folder = RunFolder(out)
    survey = _survey(head, rest, scenario.dt, args.bitrate)
    ours = sum(n for key, n in survey.ids.items() if key in known)
    if not ours:
        raise ConfigError(
            f"{trace}: none of its {survey.ids.total()} frames is a message of {db.name}: "
            "not a trace of this bus (--dbc?)"
        )
    residual_messages = {db.signal_message[n] for _, n, _ in db.monitored_signals()}
    carried = residual_messages <= _names(db, survey.ids)
    within = survey.first * scenario.dt < scenario.duration
    # the stretch of the scenario the trace covers: its thresholds learned on that alone
    scenario = scenario.replace(duration=_stretch(scenario, survey.last))
    rates, ref, th = monitoring(scenario, residuals=carried and within)
    monitor = BusMonitor(db, rates)
    residuals = ResidualMonitor(db, ref, th) if carried and within else None
    feed = Feed([monitor, *([residuals] if residuals else [])], db, scenario.dt, folder)
    logging.getLogger("rbs.node").setLevel(logging.ERROR)  # foreign frames: counted, said once
    fed = replay(_shifted(read(trace), survey.shift), feed, scenario.dt)
    summary = feed.finish()
    for alarm in sorted(monitor.alarms + (residuals.alarms if residuals else [])):
        print(alarm.line())
    record = {"trace": str(trace), "scenario": scenario.describe(), "fed": fed}
    folder.finish({**record, "summary": summary}, complete=True)
    why = None if residuals else ("lacks" if not carried else "late")
    print(_summary(trace, fed, survey.ids, known, monitor, residuals, why, out), file=sys.stderr)
    return 0


def _head(trace: Path, db, known: set) -> tuple[list, Iterator]:
    """The first frames of a trace, and the rest: a file that is not a trace, or not of this
    bus, fails here in one line."""
    frames = iter(read(trace))
    head = list(itertools.islice(frames, HEAD + 1))
    if not head:
        raise ConfigError(f"{trace}: the trace holds no frame")
    if not any((f.arbitration_id, f.is_extended_id) in known for f in head):
        raise ConfigError(
            f"{trace}: none of its first {len(head)} frames is a message of {db.name}: not a "
            "trace of this bus (--dbc?)"
        )
    return head, frames


def _survey(head: list, rest: Iterator, dt: float, bitrate: int) -> Survey:
    """A first pass over a trace, before the work: its IDs and the ticks it spans."""
    shift = _shift(head, dt, bitrate)
    ids: Counter = Counter()
    low = high = tick_of(head[0].timestamp + shift, dt)
    for frame in itertools.chain(head, rest):
        ids[(frame.arbitration_id, frame.is_extended_id)] += 1
        high = max(high, tick_of(frame.timestamp + shift, dt))
    return Survey(shift, ids, low, high)


def _stretch(scenario, last: int) -> float:
    """The length of the scenario a trace up to tick ``last`` needs: its reference and its
    thresholds up to there, rounded up to a whole second, at most the scenario's own."""
    return min(scenario.duration, max(1.0, float(math.ceil(round(last * scenario.dt, 6)))))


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


def _shift(head: list, dt: float, bitrate: int) -> float:
    """The time to add to every stamp to restore the trace's origin where a converter moved
    it.

    A trace of the timed bus stamps each frame with its EOF, so its first frame is not at 0
    (it started at 0); python-can's ASC writer counts time from the first frame, so a timed
    trace converted to ASC starts at 0 and every stamp is early by that first frame's
    length. Such a trace (stamps not on the ticks, the first at 0) gets it back.
    """
    first = head[0]
    on_ticks = all(abs(f.timestamp / dt - round(f.timestamp / dt)) < 1e-6 for f in head)
    if on_ticks or first.timestamp != 0.0:
        return 0.0
    bits = frame_bits(
        first.arbitration_id, first.is_extended_id, first.data, first.is_remote_frame, first.dlc
    )
    return (bits - IFS_BITS) / bitrate


def _shifted(frames, shift: float):
    for frame in frames:
        if shift:
            frame.timestamp += shift
        yield frame


def _names(db, ids: Counter) -> set[str]:
    return {c.name for c in db.codecs if (c.frame_id, c.is_extended) in ids}


def _summary(trace, fed, ids, known, monitor, residuals, why, out) -> str:
    foreign = {key: n for key, n in ids.items() if key not in known}
    lines = [
        f"{trace}: {fed['frames']} frames in {fed['ticks']} ticks; {len(monitor.alarms)} bus "
        f"monitor alarm(s)" + (f", {len(residuals.alarms)} residual alarm(s)" if residuals else ""),
    ]
    if why == "lacks":
        lines.append("  the trace lacks some monitored signals' messages: no residual test")
    elif why == "late":
        lines.append("  the trace starts after the scenario's end: no residual test")
    if foreign:
        shown = ", ".join(f"0x{i:X} x{n}" for (i, _), n in sorted(foreign.items())[:6])
        lines.append(f"  {sum(foreign.values())} frame(s) of IDs outside the DBC: {shown}")
    lines.append(f"wrote {out}")
    return "\n".join(lines)
