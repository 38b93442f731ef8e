"""Bus nodes and the runtime that puts them on a bus.

A `Node` says what it sends and receives, by DBC message name, and how it steps: once per
tick, ``step(t, rx)`` gets the latest received signal values and returns the values of the
messages it sends. Everything else is the `NodeRuntime`'s: decoding received frames, the
latest value and age of every signal, the alive counters, the period of each message (its
DBC cycle time), the CAPL-like hook chain every frame passes in and out, and the counting of
frames that are unknown or malformed, which are logged and never fatal.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from cosim.codec import Database, FrameCodec

#: Received-frame problems a runtime counts (and logs the first few of).
PROBLEMS = ("unknown_id", "malformed", "remote_or_error")
_LOG_FIRST = 5


@dataclass
class NodeContext:
    """What a node is given when a run starts."""

    dt: float
    seed: int
    scenario: Any = None  # the run's scenario, opaque to the kernel
    options: Mapping[str, Any] = field(default_factory=dict)

    def rng(self, name: str) -> np.random.Generator:
        """A random generator of its own for a node, from the run's seed only."""
        salt = int.from_bytes(name.encode()[:8].ljust(8, b"\0"), "little")
        return np.random.default_rng([self.seed, salt])


class Inputs:
    """Latest received signal values of a node, and how old they are."""

    def __init__(self, dt: float):
        self.values: dict[str, float] = {}
        self.last_tick: dict[str, int] = {}
        self.frames: dict[str, can.Message] = {}  # the latest frame of each message
        self.tick = 0
        self.dt = dt

    def get(self, signal: str, default: float = 0.0) -> float:
        """Latest value of a signal, or ``default`` if its message never arrived."""
        return self.values.get(signal, default)

    def __getitem__(self, signal: str) -> float:
        return self.values[signal]

    def received(self, message: str) -> bool:
        return message in self.last_tick

    def age(self, message: str) -> float:
        """Seconds since the message last arrived (infinite if never)."""
        k = self.last_tick.get(message)
        return float("inf") if k is None else (self.tick - k) * self.dt


class Node:
    """Base of every node on the bus. Subclasses set the class attributes and `step`."""

    #: name in the node registry and on the command line, e.g. "ptc"
    name: str = ""
    #: the node's name in the DBC (BU_)
    dbc_node: str = ""
    #: messages received and sent, by DBC name; sent ones go out at their DBC cycle time
    rx: tuple[str, ...] = ()
    tx: tuple[str, ...] = ()
    #: decode received frames into ``rx.values`` (a node that decodes lazily, from
    #: ``rx.frames``, sets this False)
    decode_frames: bool = True
    #: call `on_frame` for every frame (None: if the class defines it)
    wants_frames: bool | None = None

    def start(self, ctx: NodeContext) -> None:
        """Called once before the first tick."""

    def step(self, t: float, rx: Inputs) -> Mapping[str, Mapping[str, float]]:
        """One tick: latest inputs in, values of messages to send out (those not due this
        tick are not sent)."""
        return {}

    def on_frame(self, tick: int, frame: can.Message, values: Mapping[str, float] | None) -> None:
        """Every frame of the node's messages it receives, after the hooks (values None when
        not decoded), and every frame of an unknown ID. Only called if a node defines it."""

    def finish(self) -> dict:
        """Called once after the last tick; returns figures for the run summary."""
        return {}


class Hook:
    """A CAPL-like script attached to a node: sees every frame in and out of it."""

    def on_start(self, runtime: NodeRuntime) -> None:
        """Before the first tick."""

    def on_tick(self, tick: int, t: float) -> None:
        """At the start of each transmit phase."""

    def on_rx(self, frame: can.Message) -> can.Message | None:
        """A received frame: return it, a changed copy, or None to drop it."""
        return frame

    def on_tx(self, frame: can.Message) -> can.Message | None:
        """A frame the node is about to send: return it, a changed copy, or None to drop it."""
        return frame


class Frame(can.Message):
    """A ``can.Message`` made without the keyword-argument constructor: the runtime makes two
    thousand a second of simulated time, and this is half the cost. Everything else is
    python-can's."""

    __slots__ = ()

    @classmethod
    def make(cls, t: float, arbitration_id: int, is_extended: bool, data: bytes) -> can.Message:
        f = _new(cls)
        f.timestamp, f.arbitration_id, f.is_extended_id = t, arbitration_id, is_extended
        f.is_remote_frame = f.is_error_frame = f.is_fd = f.bitrate_switch = False
        f.error_state_indicator, f.is_rx, f.channel = False, True, None
        f.data = bytearray(data)
        f.dlc = len(f.data)
        return f


_new = object.__new__
_KNOWN_SLOTS = {
    "__weakref__",
    "arbitration_id",
    "bitrate_switch",
    "channel",
    "data",
    "dlc",
    "error_state_indicator",
    "is_error_frame",
    "is_extended_id",
    "is_fd",
    "is_remote_frame",
    "is_rx",
    "timestamp",
}


def _make_frame(t: float, arbitration_id: int, is_extended: bool, data: bytes) -> can.Message:
    return can.Message(
        timestamp=t,
        arbitration_id=arbitration_id,
        is_extended_id=is_extended,
        data=data,
        check=False,
    )


#: The fast path only while can.Message has exactly the attributes Frame.make sets.
make_frame = Frame.make if set(can.Message.__slots__) == _KNOWN_SLOTS else _make_frame


def rx_filters(db: Database, names: Iterable[str]) -> list[dict]:
    """python-can filters that pass exactly the given messages."""
    out = []
    for name in names:
        c = db.codec(name)
        out.append(
            {
                "can_id": c.frame_id,
                "can_mask": 0x1FFFFFFF if c.is_extended else 0x7FF,
                "extended": c.is_extended,
            }
        )
    return out


class NodeRuntime:
    """One node on one bus: decode, hooks, counters, periods, encode, send."""

    def __init__(
        self, node: Node, db: Database, bus: can.BusABC, dt: float, hooks: Iterable[Hook] = ()
    ):
        self.node = node
        self.db = db
        self.bus = bus
        self.dt = dt
        self.hooks: list[Hook] = list(hooks)
        self.inputs = Inputs(dt)
        self.counts: Counter[str] = Counter()
        self.log = logging.getLogger(f"rbs.node.{node.name}")
        self._rx = frozenset(node.rx)
        # standard frame ID -> (message, decoder into the value table, or None)
        self._subscribed = {
            db.codec(n).frame_id: (n, db.codec(n).decode_into if node.decode_frames else None)
            for n in node.rx
            if not db.codec(n).is_extended
        }
        self._tx = [(db.codec(name), self._period(db.codec(name))) for name in node.tx]
        self._alive: dict[str, int] = {c.counter: 0 for c, _ in self._tx if c.counter}
        self._plan = [
            (period, c.name, c.frame_id, c.is_extended, c.encode, c.counter)
            for c, period in self._tx
        ]
        wants = node.wants_frames
        self._wants_frames = type(node).on_frame is not Node.on_frame if wants is None else wants
        self.rx_count = self.tx_count = 0
        self._outbox: list[can.Message] = []
        for name in node.rx:
            db.codec(name)  # an unknown name fails here, naming it

    def _period(self, codec: FrameCodec) -> int:
        if not codec.cycle_time:
            return 1
        ticks = round(codec.cycle_time / self.dt)
        if ticks < 1 or abs(ticks * self.dt - codec.cycle_time) > 1e-9:
            raise ValueError(
                f"{codec.name}: cycle time {codec.cycle_time} s is not a multiple "
                f"of the tick {self.dt} s"
            )
        return ticks

    def start(self, ctx: NodeContext) -> None:
        self.node.start(ctx)
        for hook in self.hooks:
            hook.on_start(self)

    # -- receive phase --------------------------------------------------------------------

    def deliver(self, tick: int, frames: Sequence[can.Message]) -> None:
        """Takes in the frames of the previous tick (already in canonical order)."""
        if self.hooks or self._wants_frames:
            self._deliver(tick, frames)
            return
        # the common case, kept short: a standard frame of a message the node receives
        inputs = self.inputs
        inputs.tick = tick
        self.rx_count += len(frames)
        subscribed, values = self._subscribed, inputs.values
        last_tick, last_frame = inputs.last_tick, inputs.frames
        for frame in frames:
            entry = subscribed.get(frame.arbitration_id)
            if (
                entry is None
                or frame.is_extended_id
                or frame.is_remote_frame
                or frame.is_error_frame
            ):
                self.rx_count -= 1
                self._deliver(tick, (frame,))  # the general path sorts these out
                continue
            name, decode_into = entry
            if decode_into is not None:
                try:
                    decode_into(frame.data, values)
                except ValueError as exc:
                    self._problem("malformed", frame, str(exc))
                    continue
            last_tick[name] = tick
            last_frame[name] = frame

    def _deliver(self, tick: int, frames: Sequence[can.Message]) -> None:
        """Every frame through the hooks, with every check and the node's on_frame."""
        inputs = self.inputs
        inputs.tick = tick
        standard, rx, hooks, decode = (
            self.db.by_standard_id,
            self._rx,
            self.hooks,
            self.node.decode_frames,
        )
        values, last_tick, last_frame = inputs.values, inputs.last_tick, inputs.frames
        on_frame = self.node.on_frame if self._wants_frames else None
        self.rx_count += len(frames)
        for frame in frames:
            if hooks:
                frame = self._through_rx(frame)
                if frame is None:
                    continue
            if frame.is_extended_id:
                codec = self.db.by_id.get((frame.arbitration_id, True))
            else:
                codec = standard.get(frame.arbitration_id)
            if codec is None or frame.is_remote_frame or frame.is_error_frame:
                self._odd(tick, frame, codec)
                continue
            name = codec.name
            if name not in rx:  # on the bus, but not for this node
                continue
            if decode:
                try:
                    if on_frame is None:
                        codec.decode_into(frame.data, values)
                    else:
                        decoded = codec.decode(frame.data)
                        values.update(decoded)
                except ValueError as exc:
                    self._problem("malformed", frame, str(exc))
                    continue
            last_tick[name] = tick
            last_frame[name] = frame
            if on_frame is not None:
                on_frame(tick, frame, decoded if decode else None)

    def _through_rx(self, frame: can.Message) -> can.Message | None:
        for hook in self.hooks:
            frame = hook.on_rx(frame)
            if frame is None:
                return None
        return frame

    def _odd(self, tick: int, frame: can.Message, codec) -> None:
        kind = "unknown_id" if codec is None else "remote_or_error"
        self._problem(kind, frame)
        if self._wants_frames:
            self.node.on_frame(tick, frame, None)

    def _problem(self, kind: str, frame: can.Message, detail: str = "") -> None:
        self.counts[kind] += 1
        n = self.counts[kind]
        if n <= _LOG_FIRST or n % 1000 == 0:
            self.log.warning(
                "%s frame #%d: id 0x%X dlc %d %s%s",
                kind.replace("_", " "),
                n,
                frame.arbitration_id,
                frame.dlc,
                detail,
                " (further ones counted)" if n == _LOG_FIRST else "",
            )

    # -- transmit phase -------------------------------------------------------------------

    def output(self, frame: can.Message) -> None:
        """Sends an extra frame in this tick's transmit phase (for hooks and fault scripts)."""
        self._outbox.append(frame)

    def transmit(self, tick: int) -> int:
        """Steps the node and sends its due messages; returns the number of frames sent."""
        t = tick * self.dt
        for hook in self.hooks:
            hook.on_tick(tick, t)
        out = self.node.step(t, self.inputs)
        sent = 0
        alive, send, hooks = self._alive, self.bus.send, self.hooks
        for period, name, frame_id, extended, encode, counter in self._plan:
            if tick % period:
                continue
            values = out.get(name)
            if values is None:
                continue
            if counter:
                values[counter] = alive[counter]
                alive[counter] = (alive[counter] + 1) & 0xFF
            frame = make_frame(t, frame_id, extended, encode(values))
            if hooks:
                sent += self._send(frame, run_hooks=True)
            else:
                send(frame)
                sent += 1
        self.tx_count += sent
        if self._outbox:
            outbox, self._outbox = self._outbox, []
            extra = sum(self._send(frame, run_hooks=False) for frame in outbox)
            self.tx_count += extra
            sent += extra
        return sent

    def _send(self, frame: can.Message, run_hooks: bool) -> int:
        if run_hooks:
            for hook in self.hooks:
                frame = hook.on_tx(frame)
                if frame is None:
                    self.counts["tx_dropped"] += 1
                    return 0
        self.bus.send(frame)
        return 1

    def finish(self) -> dict:
        summary = self.node.finish()
        problems = {k: self.counts[k] for k in PROBLEMS if self.counts[k]}
        return {
            **summary,
            **({"bad_frames": problems} if problems else {}),
            "frames_rx": self.rx_count,
            "frames_tx": self.tx_count,
        }
