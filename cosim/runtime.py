"""The runtime that puts a `cosim.node.Node` on a bus.

A `NodeRuntime` decodes the frames it receives into the node's `Inputs` (latest value and
age of every signal), runs every frame in and out through the node's hooks (the CAPL-like
chain the fault scripts use), keeps the alive counters and the period of each message sent
(its DBC cycle time), encodes and sends, and counts the frames that are unknown or
malformed: those are logged and never fatal. Where the kernel's compiled helper is built
(`cosim.compiled`), its `Port` runs the receive fast path and its ``send_due`` the transmit
loop, bit for bit as the Python code here does.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterable, Sequence

import can

from cosim.codec import Database, FrameCodec
from cosim.compiled import KERNEL
from cosim.frames import NATIVE, make_frame
from cosim.node import Hook, Inputs, Node, NodeContext, tx_taken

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
        #: the hooks that may change or drop a frame in, and out (the others see neither)
        self._rx_hooks = [h for h in self.hooks if h.sees_rx()]
        self._tx_hooks = [h for h in self.hooks if h.sees_tx()]
        self.inputs = Inputs(dt)
        self.counts: Counter[str] = Counter()
        self.log = logging.getLogger(f"rbs.node.{node.name}")
        self._rx = frozenset(node.rx)
        for name in node.rx:
            db.codec(name)  # an unknown name fails here, naming it
        # standard frame ID -> (message, decoder into the value table, or None)
        self._subscribed = {
            db.codec(n).frame_id: (n, _decoder(db.codec(n)) if node.decode_frames else None)
            for n in node.rx
            if not db.codec(n).is_extended
        }
        self._tx = [(db.codec(name), self._period(db.codec(name))) for name in node.tx]
        self._alive: dict[str, int] = {c.counter: 0 for c, _ in self._tx if c.counter}
        self._plan = [
            (period, c.name, c.frame_id, c.is_extended, c.encode, c.counter)
            for c, period in self._tx
        ]
        # the same, with the compiled codecs, for the compiled loop
        self._native_plan = tuple(
            (period, c.name, c.frame_id, c.is_extended, c.native or c.encode, c.counter)
            for c, period in self._tx
        )
        wants = node.wants_frames
        self._wants_frames = type(node).on_frame is not Node.on_frame if wants is None else wants
        self.rx_count = self.tx_count = 0  # the frames the Python paths took in and sent
        self._outbox: list[can.Message] = []
        #: where the transmit loop puts frames: the bus's send, or a list of the kernel's
        #: (with the tag it files them under); see `sink`
        self._sink, self._log, self._tag = bus.send, None, None
        self.port = None  # the compiled receive side, made at the start
        self._sender = None  # the compiled transmit phase, made at the start without hooks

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

    def sink(self, log: list | None, tag=None) -> None:
        """Frames sent go to ``log`` (a list of the kernel's: ``(frame, tag)`` pairs, or
        frames with no tag) rather than through the bus's send; None: the bus again."""
        self._log, self._tag = log, tag
        if self._sender is not None and self._taken is not None:
            self._sender.sink(log, tag)

    def _hooked_entries(self) -> tuple[bool, ...] | None:
        """Whether each message of the plan goes through the hooks' on_tx; None: all do."""
        taken = self._taken
        return None if taken is None else tuple(e[1] in taken for e in self._native_plan)

    def start(self, ctx: NodeContext) -> None:
        self.node.start(ctx)
        for hook in self.hooks:
            hook.on_start(self)
        self._taken = tx_taken(self._tx_hooks, self.node)  # through the hooks (None: all)
        if KERNEL is not None and NATIVE:
            # a node watching frames undecoded (the monitor): on_frame from the port
            watches = self._wants_frames and not self._rx_hooks and not self.node.decode_frames
            general = bool(self._rx_hooks) or (self._wants_frames and not watches)
            inputs = self.inputs
            self.port = KERNEL.Port(
                self._subscribed,
                inputs.values,
                inputs.last_tick,
                inputs.frames,
                inputs,
                self._general,
                self._malformed,
                general,
                self.node.on_frame if watches else None,
            )
            # the hooks, where there are any, run from the compiled sender: their on_tick
            # before the step, their on_tx on each frame made (`_hooked`) as `transmit` does
            self._sender = KERNEL.Sender(
                self.node.step,
                inputs,
                self.dt,
                self._native_plan,
                self._alive,
                self._hooked if self._tx_hooks else self._sink,
                self._outbox,
                self._flush,
                self._on_tick if self.hooks else None,
                self._hooked_entries(),
            )
            if self._taken is not None:  # it logs the frames no hook takes
                self._sender.sink(self._log, self._tag)

    def transmitter(self):
        """What runs this runtime's transmit phase: ``transmitter()(tick)`` does `transmit`
        (the compiled sender where there is one)."""
        return self._sender if self._sender is not None else self.transmit

    @property
    def received(self) -> int:
        """Frames taken in: by `deliver`, and by the kernel's dispatch to the port."""
        return self.rx_count + (self.port.received if self.port is not None else 0)

    @property
    def sent(self) -> int:
        """Frames sent: by `transmit`, and by the compiled sender (which counts the frames
        it made, the ones a hook dropped among them)."""
        if self._sender is None:
            return self.tx_count
        return self.tx_count + self._sender.sent - self.counts["tx_dropped"]

    # -- receive phase --------------------------------------------------------------------

    def deliver(self, tick: int, frames: Sequence[can.Message]) -> None:
        """Takes in the frames of the previous tick (already in canonical order)."""
        self.rx_count += len(frames)
        if self._rx_hooks or self._wants_frames:
            self._general(tick, frames)
        elif self.port is not None:
            self.inputs.tick = tick
            self.port.deliver(tick, frames)
        else:
            self._fast(tick, frames)

    def _fast(self, tick: int, frames: Sequence[can.Message]) -> None:
        """The common case, kept short: a standard frame of a message the node receives
        (the compiled `Port.deliver` does the same)."""
        inputs = self.inputs
        inputs.tick = tick
        subscribed, values = self._subscribed, inputs.values
        last_tick, last_frame = inputs.last_tick, inputs.frames
        for frame in frames:
            entry = subscribed.get(frame.arbitration_id)
            odd = frame.is_extended_id or frame.is_remote_frame or frame.is_error_frame
            if entry is None or odd:
                self._general(tick, (frame,))  # the general path sorts these out
                continue
            name, decode_into = entry
            if decode_into is not None:
                try:
                    decode_into(frame.data, values)
                except ValueError as exc:
                    self._malformed(frame, str(exc))
                    continue
            last_tick[name] = tick
            last_frame[name] = frame

    def _general(self, tick: int, frames: Sequence[can.Message]) -> None:
        """Every frame through the hooks, with every check and the node's on_frame (the
        caller has counted them)."""
        inputs = self.inputs
        inputs.tick = tick
        standard, rx, hooks = self.db.by_standard_id, self._rx, self._rx_hooks
        decode = self.node.decode_frames
        values, last_tick, last_frame = inputs.values, inputs.last_tick, inputs.frames
        on_frame = self.node.on_frame if self._wants_frames else None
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
        for hook in self._rx_hooks:
            frame = hook.on_rx(frame)
            if frame is None:
                return None
        return frame

    def _odd(self, tick: int, frame: can.Message, codec) -> None:
        kind = "unknown_id" if codec is None else "remote_or_error"
        self._problem(kind, frame)
        if self._wants_frames:
            self.node.on_frame(tick, frame, None)

    def _malformed(self, frame: can.Message, detail: str) -> None:
        self._problem("malformed", frame, detail)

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
        if self._sender is not None:
            return self._sender(tick)
        t = tick * self.dt
        self._on_tick(tick, t)
        out = self.node.step(t, self.inputs)
        sent = self._send_due(tick, t, out)
        self.tx_count += sent
        if self._outbox:
            sent += self._flush()
        return sent

    def _on_tick(self, tick: int, t: float) -> None:
        for hook in self.hooks:
            hook.on_tick(tick, t)

    def _hooked(self, frame: can.Message) -> None:
        """A frame the compiled sender made, through the hooks that take it, then sent."""
        taken, codec = self._taken, self.db.by_id.get((frame.arbitration_id, frame.is_extended_id))
        self._send(frame, run_hooks=taken is None or (codec is not None and codec.name in taken))

    def _flush(self) -> int:
        """Sends the extra frames of this tick (`output`), after the node's own."""
        outbox = self._outbox[:]
        self._outbox.clear()  # the same list: the compiled sender holds it
        extra = sum(self._send(frame, run_hooks=False) for frame in outbox)
        self.tx_count += extra
        return extra

    def _send_due(self, tick: int, t: float, out) -> int:
        """The messages due this tick (the compiled `Sender` does the same without hooks)."""
        sent = 0
        alive, send, hooks, taken = self._alive, self._put, self._tx_hooks, self._taken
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
            if hooks and (taken is None or name in taken):
                sent += self._send(frame, run_hooks=True)
            else:
                send(frame)
                sent += 1
        return sent

    def _send(self, frame: can.Message, run_hooks: bool) -> int:
        if run_hooks:
            for hook in self._tx_hooks:
                frame = hook.on_tx(frame)
                if frame is None:
                    self.counts["tx_dropped"] += 1
                    return 0
        self._put(frame)
        return 1

    def _put(self, frame: can.Message) -> None:
        if self._log is None:
            self._sink(frame)
        elif self._tag is None:
            self._log.append(frame)
        else:
            self._log.append((frame, self._tag))

    def finish(self) -> dict:
        summary = self.node.finish()
        problems = {k: self.counts[k] for k in PROBLEMS if self.counts[k]}
        return {
            **summary,
            **({"bad_frames": problems} if problems else {}),
            "frames_rx": self.received,
            "frames_tx": self.sent,
        }


def _decoder(codec: FrameCodec):
    """What the receive path decodes a message with: the compiled codec where the compiled
    `Port` runs it, else the Python function."""
    return codec.native if codec.native is not None and NATIVE else codec.decode_into
