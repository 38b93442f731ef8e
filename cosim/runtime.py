"""The runtime that puts a `cosim.node.Node` on a bus.

A `NodeRuntime` decodes the frames it receives into the node's `Inputs` (latest value and
age of every signal), runs every frame in and out through the node's hooks (the CAPL-like
chain the fault scripts use), keeps the alive counters and the period of each message sent
(its DBC cycle time), encodes and sends, and counts the frames that are unknown or
malformed: those are logged and never fatal.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterable, Sequence

import can

from cosim.codec import Database, FrameCodec
from cosim.frames import make_frame
from cosim.node import Hook, Inputs, Node, NodeContext

#: Received-frame problems a runtime counts (and logs the first few of).
PROBLEMS = ("unknown_id", "malformed", "remote_or_error")
_LOG_FIRST = 5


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
