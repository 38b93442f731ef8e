"""A timing-faithful CAN bus in virtual time, for runs in one process.

Each node's bus connection is wrapped in a `Controller`: what the node sends goes into the
controller's transmit queue of that frame's identifier (``tx_buffers`` frames each; a frame
sent to a full queue is refused and counted as dropped, as a controller with no free buffer
refuses it). After each tick's transmit phase the lockstep kernel calls `TimedBus.advance`,
which carries the bus from the tick's start to the next one: whenever the bus is idle, the
frames at the heads of all queues arbitrate (the lowest `arbitration_key` wins) and the
winner occupies the bus for its `frame_bits`. A frame reaches the receivers when its EOF has
passed, stamped with that time; one whose EOF falls after the end of the tick is still on the
wire and is delivered in the next advance, so receivers see it a tick later. Frames left
waiting queue on. Error frames are not modelled: they pass straight through.

Every frame's latency (from the start of the tick it was queued in to its EOF), the bus load
and the frames delayed past their tick, dropped or still queued are counted for the run
summary.

On a clocked ``rbs_local`` channel with the kernel's compiled helper (`cosim.lockstep`), the
runtimes put what they send in a list instead of their controllers, and `attach`ed, the
compiled wire does both the controllers' queueing and `advance`, bit for bit as here; the
summary reads its state back.
"""

from __future__ import annotations

from collections.abc import Sequence
from operator import itemgetter

import can

from cosim.codec import Database
from cosim.compiled import KERNEL
from cosim.framebits import (
    IFS_BITS,
    arbitration_key,
    identifier,
    keyed_bits,
    unstuffed_bits,
    worst_case_bits,
)
from cosim.frames import make_frame

DEFAULT_BITRATE = 500_000
DEFAULT_TX_BUFFERS = 32

_first = itemgetter(0)


class Stats:
    """The statistics of one arbitration key: frames delivered, their bits, latency (sum and
    maximum, in bits), frames delivered after their tick, frames dropped at a full queue."""

    __slots__ = ("frames", "bits", "latency", "latency_max", "delayed", "dropped")

    def __init__(self):
        self.frames = self.bits = self.delayed = self.dropped = 0
        self.latency = self.latency_max = 0.0


class TxQueue:
    """The transmit queue of one identifier in one controller: how many frames it holds
    (queued or on the wire), the identifier's statistics row, and the bus they go out on."""

    __slots__ = ("held", "row", "bus")

    def __init__(self, row: Stats, bus: can.BusABC):
        self.held, self.row, self.bus = 0, row, bus


class Controller:
    """A node's CAN controller: per-identifier transmit queues in front of its connection
    to the in-process bus, which receives as before. Everything but `send` is the bus's."""

    def __init__(self, wire: TimedBus, bus: can.BusABC):
        self.wire = wire
        self.bus = bus
        self.queues: dict[int, TxQueue] = {}  # by arbitration key
        self._queued = wire.queued
        self._depth = wire.tx_buffers
        if hasattr(bus, "drain"):  # the kernel's fast path, without the look-up below
            self.drain = bus.drain

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_error_frame:
            self.bus.send(msg)
            return
        if msg.is_fd or len(msg.data) > 8:
            raise can.CanOperationError(
                f"timed bus: frame 0x{msg.arbitration_id:X} is not a classical CAN frame"
            )
        if msg.is_extended_id or msg.is_remote_frame:
            key = arbitration_key(msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame)
        else:
            key = msg.arbitration_id << 21
        queue = self.queues.get(key)
        if queue is None:
            queue = self.queues[key] = TxQueue(self.wire.row(key), self.bus)
        if queue.held >= self._depth:
            queue.row.dropped += 1
            return
        queue.held += 1
        self._queued.append((key, msg, queue, self.wire.tick))

    def __getattr__(self, name):
        return getattr(self.bus, name)


def _remote_copy(frame: can.Message, t: float) -> can.Message:
    return can.Message(
        timestamp=t,
        arbitration_id=frame.arbitration_id,
        is_extended_id=frame.is_extended_id,
        is_remote_frame=True,
        dlc=frame.dlc,
        check=False,
    )


class TimedBus:
    """The wire of one in-process channel at ``bitrate`` bit/s, in ticks of ``dt`` seconds."""

    def __init__(
        self,
        bitrate: int,
        dt: float,
        tx_buffers: int = DEFAULT_TX_BUFFERS,
        window: float = 1.0,
    ):
        self.bitrate = bitrate
        self.dt = dt
        self.tx_buffers = tx_buffers
        self.tick_bits = dt * bitrate
        self.window_ticks = max(1, round(window / dt))
        self.tick = 0  # the tick whose transmit phase is next
        self.queued: list[tuple] = []  # (key, frame, TxQueue, tick) sent in this phase
        self.pending: list[tuple] = []  # the same, waiting for the bus, in arbitration order
        self.on_wire: tuple | None = None  # (entry, EOF, bits): its EOF is in a later tick
        self.free_at = 0.0  # bus time, in bits, when the wire is next idle
        self.stats: dict[int, Stats] = {}
        self.window_bits: list[float] = []  # the bits the bus was busy in each window
        self.overhang = 0.0  # bits of the last frame past the end of the last tick
        self._native = None  # the compiled wire, once attached

    def attach(self, sent: list, log: list) -> None:
        """The compiled wire from now on: it takes what the runtimes sent in a tick from
        ``sent``, ``(frame, sender)``, and delivers into the channel's ``log``."""
        if KERNEL is None:
            raise RuntimeError("the compiled wire needs the kernel's compiled helper")
        self._native = KERNEL.Wire(
            float(self.bitrate),
            self.dt,
            self.tx_buffers,
            self.window_ticks,
            can.CanOperationError,
            _remote_copy,
        )
        self._sent, self._log = sent, log

    def _sync(self) -> None:
        """The compiled wire's state, as this object's own (for the summary)."""
        if self._native is None:
            return
        tick, rows, pending, wire, free_at, overhang, windows = self._native.state()
        self.tick, self.pending, self.on_wire = tick, pending, wire
        self.free_at, self.overhang, self.window_bits = free_at, overhang, windows
        self.stats = {}
        for key, values in rows.items():
            row = self.row(key)
            row.frames, row.bits, row.latency, row.latency_max, row.delayed, row.dropped = values

    def controller(self, bus: can.BusABC) -> Controller:
        return Controller(self, bus)

    def row(self, key: int) -> Stats:
        """The statistics of an arbitration key."""
        found = self.stats.get(key)
        if found is None:
            found = self.stats[key] = Stats()
        return found

    def advance(self, tick: int) -> None:
        """Carries the bus from the start of ``tick``, whose frames are queued, to the start
        of the next one, delivering every frame whose EOF passes in between (attached: the
        compiled wire)."""
        if self._native is not None:
            return self._native.advance(tick, self._sent, self._log)
        tick_bits = self.tick_bits
        end = (tick + 1) * tick_bits
        pending, ifs = self.pending, IFS_BITS
        if self.queued:
            pending += self.queued
            self.queued.clear()
            pending.sort(key=_first)  # stable: one queue's frames keep their order
        self.tick = tick + 1
        w = tick // self.window_ticks
        while len(self.window_bits) <= w:
            self.window_bits.append(0.0)
        free = max(self.free_at, tick * tick_bits)
        entry, eof, bits = self.on_wire or (None, 0.0, 0)
        i, n, busy = 0, len(pending), 0
        while True:
            if entry is not None:  # the frame on the wire: delivered once its EOF is past
                if eof > end:
                    break
                self._deliver(entry, eof, bits, tick)
                entry = None
            if free >= end or i == n:
                break
            entry = pending[i]  # the bus is idle: the first in arbitration order wins
            i += 1
            frame = entry[1]
            if frame.is_remote_frame:
                bits = keyed_bits(entry[0], b"", frame.dlc)
            else:
                data = frame.data
                bits = keyed_bits(entry[0], data, len(data))
            free += bits
            busy += bits
            eof = free - ifs
        self.on_wire = None if entry is None else (entry, eof, bits)
        if i:
            del pending[:i]
        over = free - end if free > end else 0.0
        self.window_bits[w] += busy + self.overhang - over
        self.overhang, self.free_at = over, free

    def _deliver(self, entry: tuple, eof: float, bits: int, tick: int) -> None:
        """The frame on the wire, its EOF past: counted, and a copy stamped with its EOF sent
        to the receivers (the sender may hold the frame)."""
        frame, queue, queued = entry[1], entry[2], entry[3]
        queue.held -= 1
        row = queue.row
        row.frames += 1
        row.bits += bits
        latency = eof - queued * self.tick_bits
        row.latency += latency
        if latency > row.latency_max:
            row.latency_max = latency
        if queued != tick:
            row.delayed += 1
        t = eof / self.bitrate
        if frame.is_remote_frame:
            queue.bus.send(_remote_copy(frame, t))
        else:
            queue.bus.send(make_frame(t, frame.arbitration_id, frame.is_extended_id, frame.data))

    # -- what the run reports -------------------------------------------------------------

    def loads(self) -> list[float]:
        """The bus load of each whole window (all windows if none is whole)."""
        self._sync()
        whole = self.tick // self.window_ticks
        windows = self.window_bits[:whole] if whole else self.window_bits
        span = self.window_ticks * self.tick_bits if whole else self.tick * self.tick_bits
        return [bits / span for bits in windows]

    def summary(self, db: Database) -> dict:
        """Bus load, frames delivered, delayed past their tick, dropped and still queued,
        latency (queueing and transmission, from the start of the tick a frame was sent in
        to its EOF), and how long the frames still queued have waited, over the bus and per
        message."""
        self._sync()
        unsent: dict[int, list] = {}  # frames still queued: count, waits' sum and maximum
        waiting = list(self.pending)
        if self.on_wire is not None:
            waiting.append(self.on_wire[0])
        for entry in waiting:
            wait = (self.tick - entry[3]) * self.tick_bits
            row = unsent.setdefault(entry[0], [0, 0.0, 0.0])
            row[0], row[1], row[2] = row[0] + 1, row[1] + wait, max(row[2], wait)
        ms = 1000.0 / self.bitrate
        messages = {}
        for key in sorted(set(self.stats) | set(unsent)):
            row, left = self.row(key), unsent.get(key, [0, 0.0, 0.0])
            n = row.frames
            messages[_name(key, db)] = {
                "id": identifier(key)[0],
                "frames": n,
                "bits_per_frame": round(row.bits / n, 2) if n else None,
                "latency_mean_ms": round(row.latency / n * ms, 4) if n else None,
                "latency_max_ms": round(row.latency_max * ms, 4) if n else None,
                "delayed": row.delayed,
                "dropped": row.dropped,
                "unsent": left[0],
                "waiting_mean_ms": round(left[1] / left[0] * ms, 4) if left[0] else None,
                "waiting_max_ms": round(left[2] * ms, 4) if left[0] else None,
            }
        rows = self.stats.values()
        frames = sum(r.frames for r in rows)
        loads = self.loads()
        span = self.tick * self.tick_bits
        return {
            "bitrate": self.bitrate,
            "tx_buffers": self.tx_buffers,
            "load": round(sum(self.window_bits) / span, 5) if span else 0.0,
            "load_peak": round(max(loads), 5) if loads else 0.0,
            "frames": frames,
            "delayed": sum(r.delayed for r in rows),
            "dropped": sum(r.dropped for r in rows),
            "unsent": len(waiting),
            "latency_mean_ms": round(sum(r.latency for r in rows) / frames * ms, 4)
            if frames
            else None,
            "latency_max_ms": round(max(r.latency_max for r in rows) * ms, 4) if frames else None,
            "messages": messages,
        }


def _name(key: int, db: Database) -> str:
    arbitration_id, extended, remote = identifier(key)
    codec = db.by_id.get((arbitration_id, extended))
    name = codec.name if codec else f"0x{arbitration_id:X}"
    return f"{name} (remote)" if remote else name


def dbc_load(db: Database, bitrate: int, skip: Sequence[str] = ()) -> tuple[float, float]:
    """The load the DBC's periodic messages put on a bus at ``bitrate``: the sum of frame
    bits over cycle time, divided by the bitrate, with no stuff bits and with the most."""
    low = high = 0.0
    for c in db.codecs:
        if c.cycle_time and c.name not in skip:
            low += unstuffed_bits(c.is_extended, c.length) / c.cycle_time
            high += worst_case_bits(c.is_extended, c.length) / c.cycle_time
    return low / bitrate, high / bitrate
