"""The bus monitor: a passive node that watches every message on the bus.

Two of the paper's tests (Section III.B) and a freshness check:

- message rate: the frames of each message counted in 1 s windows, against the lowest and
  highest count seen in nominal runs (Th_low, Th_high), learned by the same monitor;
- alive counter: each frame's counter must be the previous one plus one (modulo 256): a
  jump says frames were lost, a repeat or a step back says old or repeated data (one alarm
  a message a window; a counter is read as the whole byte it fills, as the DBC's do);
- timeout: a message silent for more than three of its cycles (or never heard for as long).

Each alarm carries the time, the test and the message. With a run folder it writes
``alarms.json`` and ``rates.parquet`` (every window's count of every message). The residual
test of eq. (26) is `diagnosis.residuals`. The monitor also measures what it hears
of the bus: its load in each window (the frames' lengths in bits, stuff bits included, at
the bus's bit rate) and how much later than its cycle each message came at most (its
frames' timestamps: on the timed bus, when their EOF passed).
"""

from __future__ import annotations

import contextlib
from collections.abc import Mapping
from dataclasses import dataclass

import can
import numpy as np

from cosim.codec import Database
from cosim.compiled import KERNEL
from cosim.framebits import frame_bits
from cosim.node import Inputs, Node, NodeContext
from cosim.timedbus import DEFAULT_BITRATE

ALARMS = "alarms.json"
RATES = "rates.parquet"

TIMEOUT_CYCLES = 3
TIMEOUT_EVERY = 5  # ticks between two timeout checks


@dataclass(frozen=True, order=True)
class Alarm:
    """One detection: when, which test, which message, and what was seen."""

    time: float
    test: str  # rate_low | rate_high | counter | timeout
    message: str
    detail: str

    def line(self) -> str:
        return f"{self.time:9.2f} s  {self.test:<9} {self.message:<24} {self.detail}"


class _Stream:
    """One message as the monitor follows it: its name, ID, length and counter byte."""

    __slots__ = ("name", "id", "extended", "length", "byte")

    def __init__(self, codec):
        self.name, self.id, self.extended = codec.name, codec.frame_id, codec.is_extended
        self.length, self.byte = codec.length, codec.counter_byte


class _Watch:
    """The monitor's work on each frame: counted under its message's stream, and its alive
    counter checked against the stream's last (``cosim._kernel.Watch`` does the same in C,
    called from the port without a Python call). Called as a node's on_frame; a counter that
    is not the last plus one (modulo 256) calls ``jump(tick, stream, last, counter)``, once a
    stream a window while ``armed``."""

    def __init__(self, std, ext, bytes_, lengths, armed: bool, jump):
        self.std, self.ext = std, ext  # standard / extended ID -> stream number
        self.byte, self.length = bytes_, lengths  # the counter's byte (-1: none), the length
        self.count = [0] * len(bytes_)
        self.last: list[int | None] = [None] * len(bytes_)
        self.flagged = [False] * len(bytes_)
        self.first: int | None = None  # the tick of the first frame counted
        self.armed, self.jump = armed, jump

    def __call__(self, tick: int, frame: can.Message, values=None) -> None:
        i = (self.ext if frame.is_extended_id else self.std).get(frame.arbitration_id)
        if i is None:
            return
        self.count[i] += 1
        if self.first is None:
            self.first = tick
        data, byte = frame.data, self.byte[i]
        if byte < 0 or len(data) < self.length[i]:
            return
        counter = data[byte]
        last, self.last[i] = self.last[i], counter
        if last is not None and counter != (last + 1) & 0xFF and self.armed and not self.flagged[i]:
            self.flagged[i] = True
            self.jump(tick, i, last, counter)

    def counts(self) -> list[int]:
        return list(self.count)

    def close(self) -> list[int]:
        """The window's counts; then a new window, its counts and counter alarms afresh."""
        out = list(self.count)
        self.count = [0] * len(out)
        self.flagged = [False] * len(out)
        return out


class BusMonitor(Node):
    """Counts, checks and raises alarms; with ``thresholds`` None it only learns them."""

    name = "monitor"
    decode_frames = False
    wants_frames = True

    def __init__(
        self,
        db: Database,
        thresholds: Mapping[str, tuple[int, int]] | None = None,
        window: float = 1.0,
        tolerance: float = 0.0,
        bitrate: int | None = DEFAULT_BITRATE,
        heard: bool = True,
    ):
        self.db = db
        self.bitrate = bitrate or DEFAULT_BITRATE  # the ideal bus has none: load at the default
        self.heard = heard  # measure the load and lateness heard (a few µs a frame)
        self.rx = tuple(c.name for c in db.codecs)
        self.thresholds = dict(thresholds) if thresholds is not None else None
        self.tolerance = tolerance  # a share of slack on the thresholds (wall-clock windows)
        self.window = window
        self.alarms: list[Alarm] = []
        self.seen: dict[str, list[int]] = {name: [] for name in self.rx}  # counts per window

    def start(self, ctx: NodeContext) -> None:
        self.dt = ctx.dt
        self.per_window = round(self.window / ctx.dt)
        self.folder = ctx.folder
        self.streams = [_Stream(self.db.by_name[n]) for n in self.rx]
        self._std = {c.id: c for c in self.streams if not c.extended}
        self._ext = {c.id: c for c in self.streams if c.extended}
        watch = _Watch if KERNEL is None else KERNEL.Watch
        self.watch = watch(
            {c.id: i for i, c in enumerate(self.streams) if not c.extended},
            {c.id: i for i, c in enumerate(self.streams) if c.extended},
            tuple(-1 if c.byte is None else c.byte for c in self.streams),
            tuple(c.length for c in self.streams),
            self.thresholds is not None,
            self._jump,
        )
        if not self.heard:  # the watch is all it does of a frame: the port calls it alone
            self.on_frame = self.watch
        self.silent: set[str] = set()
        cycles = [
            (i, s.name, self.db.by_name[s.name].cycle_time) for i, s in enumerate(self.streams)
        ]
        self.cycles = [(i, name, c) for i, name, c in cycles if c]
        self.bits = 0  # heard in this window
        self.loads: list[float] = []  # of each window
        self.arrived: dict[str, float] = {}  # the timestamp of each message's latest frame
        self.late: dict[str, float] = {}  # the most a frame came after its cycle, s
        self.joined: int | None = None  # the first tick stepped
        self.once: set[str] = set()  # the messages heard in a window closed

    def on_frame(self, tick: int, frame: can.Message, values) -> None:
        if self.heard:
            self._hear(
                frame, (self._ext if frame.is_extended_id else self._std).get(frame.arbitration_id)
            )
        self.watch(tick, frame, values)

    def _jump(self, tick: int, i: int, last: int, counter: int) -> None:
        """An alive counter that did not count on: the alarm, at the tick it came in."""
        step = (counter - last) & 0xFF
        what = (
            "repeated"
            if step == 0
            else (f"{step - 1} missing" if step < 128 else f"{256 - step} back: old data")
        )
        detail = f"{last} -> {counter} ({what})"
        self._alarm((tick - 1) * self.dt, "counter", self.streams[i].name, detail)

    def _hear(self, frame: can.Message, stream: _Stream | None) -> None:
        """The load and lateness of what is heard."""
        if not frame.is_error_frame:
            with contextlib.suppress(ValueError):  # not a classical CAN frame: not counted
                self.bits += frame_bits(
                    frame.arbitration_id,
                    frame.is_extended_id,
                    frame.data,
                    frame.is_remote_frame,
                    frame.dlc,
                )
        if stream is None:
            return
        codec = self.db.by_name[stream.name]
        last = self.arrived.get(stream.name)
        self.arrived[stream.name] = frame.timestamp
        if last is not None and codec.cycle_time:
            late = frame.timestamp - last - codec.cycle_time
            if late > self.late.get(stream.name, 0.0):
                self.late[stream.name] = late

    def step(self, t: float, rx: Inputs):
        k = rx.tick
        if self.joined is None:
            self.joined = k  # a monitor that joins a run late sees its first window in part
        if k and k % self.per_window == 0:
            self._close_window(t, whole=k - self.per_window >= self.joined)
        if self.thresholds is not None and k % TIMEOUT_EVERY == 0:
            counts, first = self.watch.counts(), self.watch.first
            for i, name, cycle in self.cycles:
                if counts[i] or name in self.once:  # heard before
                    if not rx.received(name):
                        continue
                    age, heard = rx.age(name), "silent"
                elif first is not None:  # never heard since the bus was first heard
                    age, heard = (k - first) * self.dt, "never heard"
                else:
                    continue
                if age > TIMEOUT_CYCLES * cycle + 1e-9:
                    if name not in self.silent:
                        self.silent.add(name)
                        self._alarm(t, "timeout", name, f"{heard} for {age:.2f} s")
                else:
                    self.silent.discard(name)
        return {}

    def _close_window(self, t: float, whole: bool = True) -> None:
        self.loads.append(self.bits / (self.window * self.bitrate))
        self.bits = 0
        for stream, n in zip(self.streams, self.watch.close(), strict=True):
            name = stream.name
            self.seen[name].append(n)
            if n:
                self.once.add(name)
            if whole and self.thresholds is not None and name in self.thresholds:
                low, high = self.thresholds[name]
                low, high = low * (1 - self.tolerance), high * (1 + self.tolerance)
                if n < low:
                    self._alarm(t, "rate_low", name, f"{n} frames in {self.window:g} s < {low:g}")
                elif n > high:
                    self._alarm(t, "rate_high", name, f"{n} frames in {self.window:g} s > {high:g}")

    def _alarm(self, t: float, test: str, message: str, detail: str) -> None:
        self.alarms.append(Alarm(round(t, 6), test, message, detail))

    def _write_rates(self) -> None:
        """rates.parquet: the frames of each message counted in each window (the window
        ending at ``time``), with Th_low and Th_high in the field metadata."""
        windows = max((len(c) for c in self.seen.values()), default=0)
        columns = [
            (
                name,
                np.array(counts, dtype=float),
                {"th_low": str(low), "th_high": str(high)},
            )
            for name, counts in self.seen.items()
            if len(counts) == windows
            for low, high in [self.thresholds.get(name, ("", ""))]
        ]
        self.folder.write_table(RATES, (np.arange(windows) + 1) * self.window, columns)

    def learned(self) -> dict[str, tuple[int, int]]:
        """Th_low and Th_high of every message that was on the bus, from the windows seen
        (the first is left out: the bus starts in it)."""
        return {
            name: (min(c[1:]), max(c[1:]))
            for name, c in self.seen.items()
            if len(c) > 1 and max(c[1:]) > 0
        }

    def finish(self) -> dict:
        if self.folder is not None and self.thresholds is not None:
            self.folder.write_json(ALARMS, [a.__dict__ for a in self.alarms])
            self._write_rates()
        first: dict[str, float] = {}
        for a in self.alarms:
            first.setdefault(a.test, a.time)
        loads = self.loads or [0.0]
        return {
            "alarms": len(self.alarms),
            "first_alarm": first,
            "bitrate": self.bitrate,
            "bus_load": round(sum(loads) / len(loads), 5),
            "bus_load_max": round(max(loads), 5),
            "late_ms": {k: round(1000 * v, 4) for k, v in sorted(self.late.items())},
        }


def counter_alarms(alarms, messages: list[str], windows: int) -> np.ndarray:
    """Messages x 1 s windows: 1 where the bus monitor's alive-counter check raised an alarm
    (at most one a message a window)."""
    out = np.zeros((len(messages), windows), dtype=np.int16)
    row = {m: i for i, m in enumerate(messages)}
    for a in alarms:
        a = a if isinstance(a, dict) else a.__dict__
        if a["test"] == "counter" and a["message"] in row:
            out[row[a["message"]], min(int(a["time"]), windows - 1)] = 1
    return out
