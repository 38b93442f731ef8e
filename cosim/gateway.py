"""The rest of the bus for an ECU that speaks no lockstep: a run with external nodes on a
real bus (SocketCAN's ``can0`` or ``vcan0``, or python-can's ``udp_multicast``), paced by the
wall clock.

The testbed's nodes run in one process, on the in-process bus, at ``--realtime`` times real
time: one view of the bus, the same for every node and the logger, as a real bus has. The
`Gateway` is one more node there, the bridge to the real bus:

- every frame of ours goes onto the real bus as it is delivered (at the start of the tick
  after the one it was sent in: on a paced run, one tick after its virtual time);
- every frame the real bus brings with the DBC ID of an external node's message is taken
  into the tick whose transmit phase follows its arrival, stamped with that tick's time, as
  if that node had sent it then, through the faults on that node's frames
  (`cosim.standin`). Frames with the IDs of the testbed's own messages (their echo on
  ``udp_multicast``, or a second sender) are counted as such, others as foreign; neither is
  delivered. Frames that came before the first tick are dropped, and counted.

So an external node that answers within a tick lands where ours would (at 1x, 10 ms). What
such a run computes depends on the wall clock, and on when the external node sends: it is
not reproducible bit for bit, and its manifest says so. A pace the process does not keep is
said on the way, as on the multi-process buses (`PaceWatch`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import can

from cosim.codec import Database
from cosim.errors import SimulationError
from cosim.frames import make_frame
from cosim.lockstep import drain
from cosim.node import Hook, Node, NodeContext
from cosim.runtime import NodeRuntime
from cosim.transports.lockstep.scheduler import PaceWatch

#: The buses a run with external nodes may bridge to (the wall clock's pace).
WALL_CLOCK = ("socketcan", "udp_multicast")
#: The monitor's slack on its rate thresholds on such a run: an external node's frames come
#: by its own clock, a tick early or late (as `rbs monitor`'s on a bus with no lockstep).
TOLERANCE = 0.1


class Gateway(Node):
    """The bridge between the run's in-process bus and the real bus ``bus`` (see the
    module). ``external``: (ID, extended) -> the external node that sends it; ``rx``: the
    messages of the testbed's nodes, which it puts on the real bus."""

    name = "gateway"
    decode_frames = False
    wants_frames = True

    def __init__(
        self,
        db: Database,
        bus: can.BusABC,
        external: Mapping[tuple[int, bool], str],
        rx: Sequence[str],
        relay: Callable[[int, list], list] | None,
        realtime: float,
        report: Callable[[str], None],
        echoes: bool = False,
        where: str = "the bus",
    ):
        self.bus, self.external, self.rx, self.relay = bus, dict(external), tuple(rx), relay
        self.realtime, self.report, self.echoes, self.where = realtime, report, echoes, where
        self.pace: PaceWatch | None = None  # from the first tick on
        self.heard = dict.fromkeys(self.external.values(), 0)
        self.ours = {(c.frame_id, c.is_extended) for c in db.codecs} - set(self.external)
        self.to_bus = self.foreign = self.before = 0
        self.sent: dict[tuple[int, bool], int] = {}  # by ID: frames sent, and heard back
        self.back: dict[tuple[int, bool], int] = {}

    def start(self, ctx: NodeContext) -> None:
        self.dt = ctx.dt
        self.before = len(drain(self.bus))  # frames from before the run: not the run's

    def pace_summary(self, n_ticks: int) -> dict:
        """The pace asked and kept, from the first tick on."""
        return self.pace.summary(n_ticks) if self.pace else {"asked": self.realtime}

    def on_frame(self, tick: int, frame: can.Message, values) -> None:
        try:
            self.bus.send(frame)
        except can.CanError as exc:
            raise SimulationError(f"gateway: cannot send on {self.where}: {exc}") from None
        self.to_bus += 1
        key = (frame.arbitration_id, frame.is_extended_id)
        self.sent[key] = self.sent.get(key, 0) + 1

    def take(self, tick: int, t: float) -> list[can.Message]:
        """The external nodes' frames that came since the last tick, as frames of ``tick``."""
        if self.pace is None:
            self.pace = PaceWatch(self.realtime, self.dt, [], self.report)
        self.pace.tick(tick, None)
        out = []
        for frame in drain(self.bus):
            key = (frame.arbitration_id, frame.is_extended_id)
            node = self.external.get(key)
            if node is None or frame.is_remote_frame or frame.is_error_frame:
                if key in self.ours:
                    self._ours(frame, key)
                else:
                    self.foreign += 1
                continue
            self.heard[node] += 1
            out.append(make_frame(t, frame.arbitration_id, frame.is_extended_id, bytes(frame.data)))
        return self.relay(tick, out) if self.relay else out

    def _ours(self, frame: can.Message, key: tuple[int, bool]) -> None:
        """A frame with one of the testbed's own IDs: its echo where the bus gives it back
        (udp_multicast), else, or beyond the echo of what it sent of that ID, a second sender
        of the testbed's messages (another run on this bus?), whose frames of the external
        nodes' IDs would pass for theirs. Counted by ID, so that the ID named is the one
        heard more often than sent, whatever echoes come between."""
        self.back[key] = self.back.get(key, 0) + 1
        if self.back[key] > (self.sent.get(key, 0) if self.echoes else 0):
            raise SimulationError(
                f"gateway: {self.where} carries frames of the testbed's own messages "
                f"(ID 0x{frame.arbitration_id:X}) from another sender: another run on this bus?"
            )

    def finish(self) -> dict:
        return {
            "to_bus": self.to_bus,
            "external_frames": self.heard,
            "foreign_frames": self.foreign,
            "frames_with_our_ids": sum(self.back.values()),
            "before_the_start": self.before,
        }


class Bridge(Hook):
    """The gateway's hook: at the start of each transmit phase, what the real bus brought is
    sent by the gateway in that tick."""

    def __init__(self, gateway: Gateway):
        self.gateway = gateway
        self.runtime: NodeRuntime | None = None

    def on_start(self, runtime: NodeRuntime) -> None:
        self.runtime = runtime

    def on_tick(self, tick: int, t: float) -> None:
        for frame in self.gateway.take(tick, t):
            self.runtime.output(frame)
