"""The logger: a passive node that hears every frame, writes the bus trace with python-can's
writers and samples the monitored signals S1..S25 of Table 3 as decoded from the bus."""

from __future__ import annotations

import contextlib
from collections.abc import Mapping, Sequence

import can
import numpy as np

from cosim.codec import Database
from cosim.measurement import SAMPLE_PERIOD, samples_per_period
from cosim.node import Inputs, Node, NodeContext
from cosim.traces import TraceFile


class Recorder(Node):
    """Samples S1..S25 every `SAMPLE_PERIOD` and writes every frame it hears to ``traces``
    (trace files being written, closed by their owner), with ``markers`` (time, text) as
    comments in them. Frames are traced at the virtual time they were sent, or with
    ``stamped`` (a timed bus) at the time their stamp says, their EOF."""

    name = "logger"
    decode_frames = False  # frames are decoded only when a sample is taken

    def __init__(
        self,
        db: Database,
        n_ticks: int,
        traces: Sequence[TraceFile] = (),
        markers: list[tuple[float, str]] | None = None,
        stamped: bool = False,
    ):
        self.db = db
        self.rx = tuple(c.name for c in db.codecs)
        self.monitored = db.monitored_signals()
        self.n_ticks = n_ticks
        self.wants_frames = bool(traces)  # frames one by one only for the traces
        self.traces = list(traces)
        self.writers = [t.writer for t in traces]  # python-can's, for the frame path
        self.frames = 0
        self.markers = sorted(markers or [])  # (t, text): comments in the traces
        self.stamped = stamped

    def start(self, ctx: NodeContext) -> None:
        self.dt = ctx.dt
        self.every = samples_per_period(ctx.dt)
        n = (self.n_ticks - 1) // self.every + 1
        self.samples = np.zeros((n, len(self.monitored)))
        self.times = np.arange(n) * SAMPLE_PERIOD
        self._names = [name for _, name, _ in self.monitored]
        # the messages that carry them: the only ones decoded when a sample is taken
        carriers = {self.db.signal_message[n] for n in self._names}
        self._carriers = [n for n in self.rx if n in carriers]
        self._latest: dict[str, float] = {}
        if self.stamped:  # the first frame is not at 0: a first event holds the origin
            for trace in self.traces:
                trace.comment("frames stamped when their EOF passed (timed bus)", 0.0)

    def on_frame(self, tick: int, frame: can.Message, values) -> None:
        """Traces a frame taken in at ``tick``, stamped with its virtual time: when it was
        sent (tick - 1), or on the timed bus when its EOF passed; an EOF exactly at the end
        of its tick is stamped a microsecond before it, so that every stamp falls inside
        the tick the frame was on the wire in (what a replay of the trace reads it back by,
        `cosim.feed.tick_of`)."""
        self.frames += 1
        if not self.writers:
            return
        t = (tick - 1) * self.dt  # sent in the tick before
        if self.stamped:
            end = tick * self.dt
            t = end - 1e-6 if frame.timestamp >= end - 1e-9 else frame.timestamp
        if frame.timestamp != t:  # a backend that stamps receive time: restore virtual time
            frame = can.Message(
                timestamp=t,
                arbitration_id=frame.arbitration_id,
                is_extended_id=frame.is_extended_id,
                dlc=frame.dlc,
                is_remote_frame=frame.is_remote_frame,
                is_error_frame=frame.is_error_frame,
                data=frame.data,
                check=False,
            )
        for writer in self.writers:
            writer.on_message_received(frame)

    def step(self, t: float, rx: Inputs) -> Mapping[str, Mapping[str, float]]:
        while self.markers and self.markers[0][0] <= t + 1e-9:
            when, text = self.markers.pop(0)
            for trace in self.traces:
                trace.comment(text, when)
        k = rx.tick
        if k % self.every == 0:
            latest, codecs, frames = self._latest, self.db.by_name, rx.frames
            for name in self._carriers:
                frame = frames.get(name)
                if frame is None:
                    continue
                with contextlib.suppress(ValueError):  # a short frame: keep the last good values
                    codecs[name].decode_into(frame.data, latest)
            self.samples[k // self.every] = [latest.get(n, 0.0) for n in self._names]
        return {}

    def finish(self) -> dict:
        return {"frames_logged": self.frames}
