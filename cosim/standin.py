"""Where a run's external node is: the faults on its frames, run where its frames come in.

An external node (`scenarios.scenario.Scenario.external`) is someone else's: the testbed
does not run it, so a fault script attached to it cannot act inside it. A fault on the bus
(dropped, held, repeated or changed frames: F9-F12, F15-F17, and a user's ``on_tx``) still
can: a `StandIn` takes the node's place in the hook chain, and each participant of the run
passes the node's frames of a tick through it as they come in (`Relays`), before any node or
the logger sees them. Every participant runs the same scripts with the same seed on the same
frames, so all see the same faulted bus, and a run whose external node computes what ours
does has the bytes of the in-process run with the fault on our node.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import can

from cosim.codec import Database
from cosim.node import Hook, Node, NodeContext
from cosim.runtime import NodeRuntime
from cosim.transports.lockstep.node_process import Outbox


class StandIn(Node):
    """In the hook chain, the external node ``name``, which sends the messages ``tx`` (by
    the DBC): it makes no frame of its own."""

    def __init__(self, name: str, tx: Sequence[str]):
        self.name = name
        self.tx = tuple(tx)
        self.rx = ()

    def step(self, t: float, rx) -> dict:
        return {}


class Relay(NodeRuntime):
    """The hooks of an external node around the frames it sent in a tick."""

    def relay(self, tick: int, frames: Sequence[can.Message]) -> list[can.Message]:
        """The frames of ``tick`` as the hooks leave them: each through their ``on_tx``, and
        what they ``output``, as if the node had sent them itself."""
        self.inputs.tick = tick
        self._on_tick(tick, tick * self.dt)
        for frame in frames:
            self._send(frame, run_hooks=True)
        self.tx_count += len(frames)
        self._flush()
        out, self.bus.frames = self.bus.frames, []
        return out


class Relays:
    """The relays of a run's external nodes that have hooks: ``relays(tick, frames)`` gives
    a tick's frames with the external nodes' through their hooks (the others as they
    came). ``external``: (ID, extended) -> node; ``hooks``: by node."""

    def __init__(
        self,
        db: Database,
        ctx: NodeContext,
        external: Mapping[tuple[int, bool], str],
        hooks: Mapping[str, Sequence[Hook]],
    ):
        self.external = dict(external)
        nodes = dict.fromkeys(self.external.values())
        self.relays: dict[str, Relay] = {}
        for name in (n for n in nodes if hooks.get(n)):
            sent = [db.by_id[key].name for key, node in self.external.items() if node == name]
            self.relays[name] = Relay(StandIn(name, sent), db, Outbox(), ctx.dt, hooks[name])
            self.relays[name].start(ctx)

    def __bool__(self) -> bool:
        return bool(self.relays)

    def __call__(self, tick: int, frames: Sequence[can.Message]) -> list[can.Message]:
        mine: dict[str, list[can.Message]] = {name: [] for name in self.relays}
        out = []
        for frame in frames:
            node = self.external.get((frame.arbitration_id, frame.is_extended_id))
            mine.get(node, out).append(frame)  # type: ignore[arg-type]
        for name, relay in self.relays.items():
            out += relay.relay(tick, mine[name])
        return out
