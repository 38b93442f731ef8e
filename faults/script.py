"""The CAPL-like fault-script API.

A fault script is a small class attached to one node, reacting to events as a CANoe CAPL
test node does::

    on_start()                 the run begins
    on_tick()                  every tick, before the node steps
    on_message(name, frame)    a message the node receives (by DBC name): return it, a
                               changed frame, or None to drop it
    on_timer()                 every ``timer`` seconds of virtual time, if set
    on_tx(name, frame)         a message the node sends: return it, a changed frame, or None
    output(frame)              send an extra frame now
    write(text)                a line in the run's log

Time is the virtual clock (``self.now``); randomness comes from ``self.rng``, seeded by the
run's seed only; ``self.attached`` is the node it is attached to and ``self.db`` the bus's
database. Every script has an onset and an optional end (``active`` says whether the fault
is on now) and a severity; its other parameters are declared in ``params``.
"""

from __future__ import annotations

import difflib
import logging
import math
import sys
import traceback
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import can
import numpy as np

from cosim.codec import Database
from cosim.errors import ConfigError, RbsError, SimulationError
from cosim.frames import make_frame
from cosim.node import Hook, Node
from cosim.runtime import NodeRuntime

log = logging.getLogger("rbs.fault")


@dataclass(frozen=True)
class Param:
    """A fault parameter: default value, what it means, and the range its mechanism can
    take (``infinite``: +inf is a value too, as "never")."""

    default: float
    help: str
    low: float = -math.inf
    high: float = math.inf
    infinite: bool = False

    def check(self, fault: str, name: str, value: float) -> float:
        """The value, or a ConfigError naming the fault, the parameter and the value."""
        if math.isnan(value) or (math.isinf(value) and not (self.infinite and value > 0)):
            raise ConfigError(f"fault {fault}: {name}={value:g}: must be a finite number")
        if not self.low <= value <= self.high:
            raise ConfigError(
                f"fault {fault}: {name}={value:g} is out of range [{self.low:g}, {self.high:g}] "
                f"({self.help})"
            )
        return value


#: Far enough for any drive cycle: ten days, in seconds.
HORIZON = 864_000.0
COMMON = {
    "onset": Param(100.0, "s: when the fault starts", 0.0, HORIZON),
    "end": Param(float("inf"), "s: when it ends (default: never)", 0.0, math.inf, True),
    "severity": Param(0.1, "the fault's size", -1e6, 1e6),
}


class FaultScript:
    """Base of every fault script. Subclasses set the class attributes and the handlers."""

    #: the fault's name (F2 ... F17, or a user's own)
    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    #: the node it attaches to (a registry name: "ptc", "bcu", "plant", ...)
    node: ClassVar[str] = ""
    #: what it acts on, for the ledger: a message, signal or parameter name
    target: ClassVar[str] = ""
    #: its own parameters beyond onset, end and severity
    params: ClassVar[dict[str, Param]] = {}
    #: the period of on_timer in seconds, or None
    timer: ClassVar[float | None] = None
    #: whether it acts on the frames its node sends and receives (True), or inside the
    #: node (its parameters: False), which an external node does not let it do
    on_bus: ClassVar[bool] = True

    def __init__(self, **values: float):
        spec = self.spec()
        unknown = sorted(set(values) - set(spec))
        if unknown:
            near = difflib.get_close_matches(unknown[0], spec, n=1)
            hint = f" (did you mean {near[0]}?)" if near else ""
            raise ConfigError(
                f"fault {self.name}: no parameter '{unknown[0]}'{hint}; "
                f"parameters: {', '.join(spec)}"
            )
        self.values = {
            k: p.check(self.name, k, float(values.get(k, p.default))) for k, p in spec.items()
        }
        if not self.values["end"] > self.values["onset"] >= 0:
            raise ConfigError(
                f"fault {self.name}: needs 0 <= onset < end, got onset="
                f"{self.values['onset']:g} end={self.values['end']:g}"
            )
        self.onset, self.end = self.values["onset"], self.values["end"]
        self.severity = self.values["severity"]
        self.now = 0.0
        self.dt = 0.0  # the tick, s
        self.runtime: NodeRuntime | None = None
        self.rng = np.random.default_rng(0)
        self.vehicle: Mapping[str, float] = {}
        self._next_timer = 0.0

    @classmethod
    def spec(cls) -> dict[str, Param]:
        return {**COMMON, **cls.params}

    def bind(self, rng: np.random.Generator, vehicle: Mapping[str, float]) -> None:
        """Gives the script its random generator (from the run's seed and the fault's name)
        and the vehicle as the run builds it, faults aside: every parameter of the plant
        by name (what a parametric fault changes from)."""
        self.rng = rng
        self.vehicle = vehicle

    @property
    def attached(self) -> Node:
        """The node the script is attached to (named by ``node``)."""
        assert self.runtime is not None, "the script is not attached to a running node"
        return self.runtime.node

    @property
    def db(self) -> Database:
        """The database of the bus the script's node is on."""
        assert self.runtime is not None, "the script is not attached to a running node"
        return self.runtime.db

    def describe(self) -> dict[str, Any]:
        """The fault's ledger entry."""
        return {
            "fault": self.name,
            "description": self.description,
            "node": self.node,
            "target": self.target,
            "onset": self.onset,
            "end": None if self.end == float("inf") else self.end,
            "severity": self.severity,
            "params": {k: v for k, v in self.values.items() if k in self.params},
        }

    def active(self, t: float | None = None) -> bool:
        t = self.now if t is None else t
        return self.onset <= t < self.end

    # -- what a script writes ----------------------------------------------------------------

    def on_start(self) -> None:
        """The run begins."""

    def on_tick(self) -> None:
        """Every tick, before the node steps."""

    def on_message(self, name: str, frame: can.Message) -> can.Message | None:
        """A received message; return it (or a changed one, or None to drop it)."""
        return frame

    def on_timer(self) -> None:
        """Every ``timer`` seconds of virtual time."""

    def on_tx(self, name: str, frame: can.Message) -> can.Message | None:
        """A message the node sends; return it, a changed frame, or None to drop it."""
        return frame

    def acts_on(self) -> frozenset[str] | None:
        """The messages whose frames `on_tx` may change or drop (asked after `on_start`), so
        that the node sends the others without calling it; None, by default: any."""
        return None

    def output(self, frame: can.Message) -> None:
        """Sends an extra frame in this tick."""
        assert self.runtime is not None
        self.runtime.output(frame)

    def write(self, text: str) -> None:
        log.info("t = %.2f s %s: %s", self.now, self.name, text)

    # -- helpers over the DBC ----------------------------------------------------------------

    def message_name(self, frame: can.Message) -> str | None:
        codec = self.db.by_id.get((frame.arbitration_id, frame.is_extended_id))
        return codec.name if codec else None

    def change(self, frame: can.Message, **changes) -> can.Message:
        """A copy of a frame with signals changed: each value or a function of the old one."""
        codec = self.db.by_id[(frame.arbitration_id, frame.is_extended_id)]
        values = codec.decode(frame.data)
        for signal, new in changes.items():
            values[signal] = new(values[signal]) if callable(new) else new
        return make_frame(
            frame.timestamp, frame.arbitration_id, frame.is_extended_id, codec.encode(values)
        )

    def initial_parameters(self, vehicle: Mapping[str, float]) -> dict[str, float]:
        """Plant parameters this fault sets before the first step (parametric faults at 0),
        given the vehicle's parameters as built without faults."""
        return {}

    def changes(self, vehicle: Mapping[str, float]) -> dict[str, float]:
        """Plant parameters this fault sets at its onset: what a run checks against the
        plant's ranges before it starts."""
        return {}


class _Adapter(Hook):
    """Puts a FaultScript into a node runtime's hook chain. What a script raises ends the
    run with one line: the script, its line, the error."""

    def __init__(self, script: FaultScript):
        self.script = script

    def _failed(self, exc: Exception) -> SimulationError:
        source = getattr(sys.modules.get(type(self.script).__module__), "__file__", None)
        frames = [f for f in traceback.extract_tb(exc.__traceback__) if f.filename == source]
        at = f" ({frames[-1].filename}:{frames[-1].lineno})" if frames else ""
        return SimulationError(f"fault {self.script.name}{at}: {describe(exc)}")

    def __enter__(self) -> None:
        return None

    def __exit__(self, kind, exc, tb) -> bool:
        """What a script raises (not one of ours) becomes the one-line SimulationError."""
        if exc is not None and isinstance(exc, Exception) and not isinstance(exc, RbsError):
            raise self._failed(exc) from exc
        return False

    def on_start(self, runtime: NodeRuntime) -> None:
        self.script.runtime = runtime
        self.script.dt = runtime.dt
        with self:
            self.script.on_start()

    def on_tick(self, tick: int, t: float) -> None:
        s = self.script
        s.now = t
        with self:
            s.on_tick()
            if s.timer and t + 1e-9 >= s._next_timer:
                s._next_timer = t + s.timer
                s.on_timer()

    def on_rx(self, frame: can.Message) -> can.Message | None:
        with self:
            name = self.script.message_name(frame)
            return self.script.on_message(name, frame) if name else frame

    def on_tx(self, frame: can.Message) -> can.Message | None:
        with self:
            name = self.script.message_name(frame)
            return self.script.on_tx(name, frame) if name else frame

    def sees_rx(self) -> bool:
        """Whether the script has an `on_message` of its own (else its frames in are not
        passed through it: the default returns each as it came)."""
        return type(self.script).on_message is not FaultScript.on_message

    def sees_tx(self) -> bool:
        """Whether the script has an `on_tx` of its own."""
        return type(self.script).on_tx is not FaultScript.on_tx

    def tx_messages(self) -> frozenset[str] | None:
        return self.script.acts_on()

    @property
    def name(self) -> str:
        return f"fault {self.script.name}"


def describe(exc: BaseException) -> str:
    """An exception as one line: its type and message."""
    return f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__


def hook(script: FaultScript) -> Hook:
    """The runtime hook that runs a fault script."""
    return _Adapter(script)


def parse_values(text: str, where: str) -> dict[str, float]:
    """``onset=100,end=200`` as a dict of numbers; a ConfigError names what is wrong."""
    values: dict[str, float] = {}
    for item in filter(None, (p.strip() for p in text.split(","))):
        key, sep, raw = item.partition("=")
        key = key.strip()
        try:
            if not sep:
                raise ValueError
            value = float(raw)
        except ValueError:
            raise ConfigError(f"{where}: '{item}' is not name=number") from None
        if key in values:
            raise ConfigError(f"{where}: '{key}' is given twice")
        values[key] = value
    return values
