"""Bus nodes: what a node says about itself, and what it is given.

A `Node` says what it sends and receives, by DBC message name, and how it steps: once per
tick, ``step(t, rx)`` gets the latest received signal values (`Inputs`) and returns the
values of the messages it sends. A `Hook` (a CAPL-like script) sees every frame in and out of
the node it is attached to. The `cosim.runtime.NodeRuntime` does the rest: decoding, alive
counters, periods, ages, the hook chain, counting bad frames.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import can
import numpy as np

from cosim.codec import Database
from cosim.errors import ConfigError
from cosim.runfolder import RunFolder

if TYPE_CHECKING:
    from cosim.runtime import NodeRuntime


@dataclass(frozen=True)
class NodeContext:
    """What the kernel gives every node when a run starts: the tick, the run's seed, the
    bus's database and the run folder (None when the run writes none). What a node needs of
    the vehicle it is given when it is made (its constructor's arguments), not here."""

    dt: float
    seed: int
    db: Database | None = None
    folder: RunFolder | None = None

    def rng(self, name: str) -> np.random.Generator:
        """A random generator of its own for a node, from the run's seed only."""
        return seeded_rng(self.seed, name)


def seeded_rng(seed: int, name: str) -> np.random.Generator:
    """The random generator of ``name`` (a node, a fault script) in the run of ``seed``."""
    salt = int.from_bytes(name.encode()[:8].ljust(8, b"\0"), "little")
    return np.random.default_rng([seed, salt])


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
    #: the node's name in the DBC (its ``BU_``)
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

    def sees_rx(self) -> bool:
        """Whether `on_rx` may change or drop a frame; where no hook of a node's does, its
        frames in take the runtime's fast path. By default: whether `on_rx` is overridden."""
        return type(self).on_rx is not Hook.on_rx

    def sees_tx(self) -> bool:
        """Whether `on_tx` may change or drop a frame (as `sees_rx`)."""
        return type(self).on_tx is not Hook.on_tx

    def tx_messages(self) -> frozenset[str] | None:
        """The messages (DBC names) whose frames `on_tx` may change or drop, asked after
        `on_start`; None, by default: any. The runtime passes it no frame of another."""
        return None


def tx_taken(hooks: Iterable[Hook], node: Node) -> frozenset[str] | None:
    """The messages whose frames go through the ``hooks``' on_tx (none without hooks);
    None where a hook takes every frame. A hook naming a message ``node`` does not send
    would never be given a frame: a ConfigError names it."""
    taken: frozenset[str] = frozenset()
    for hook in hooks:
        names = hook.tx_messages()
        if names is None:
            return None
        alien = sorted(set(names) - set(node.tx))
        if alien:
            what = getattr(hook, "name", type(hook).__name__)
            raise ConfigError(
                f"{what} on node '{node.name}' acts on {', '.join(alien)}, which the node "
                f"does not send (it sends {', '.join(node.tx) or 'nothing'})"
            )
        taken |= names
    return taken


@runtime_checkable
class Tunable(Protocol):
    """A node whose model parameters can be read and changed while it runs (the plant's
    FMU): what a parametric fault script acts through."""

    def parameter(self, name: str) -> float: ...

    def set_parameter(self, name: str, value: float) -> None: ...

    def tunable(self, name: str) -> bool:
        """Whether ``name`` may change after the start."""
        ...
