"""One mechanism per kind of fault of the paper's Table 2; each fault is a configuration of
one of them (see `faults.catalog`)."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import ClassVar

import can

from cosim.errors import ConfigError
from cosim.frames import make_frame
from cosim.node import Tunable
from faults.script import FaultScript, Param


class SensorBias(FaultScript):
    """A sensor reads ``x (1 + severity)``: an additive bias of ``severity`` times the
    signal's own value (eq. 30 on the measurement), applied to the sensor frame the plant
    sends."""

    node = "plant"
    signal: ClassVar[str] = ""
    params = {"severity": Param(0.1, "Delta: the sensor reads x (1 + Delta)", -1.0, 10.0)}

    def on_start(self) -> None:
        self.message = self.db.signal_message[self.signal]
        self._gain = 1.0 + self.severity

    def on_tx(self, name: str, frame: can.Message) -> can.Message | None:
        if name == self.message and self.active():
            return self.change(frame, **{self.signal: lambda x: x * self._gain})
        return frame

    def acts_on(self) -> frozenset[str]:
        return frozenset([self.message])


class ParameterChange(FaultScript):
    """A plant parameter becomes ``nominal (1 + severity)`` (eq. 30) from onset to end; at
    onset 0 it is built so, otherwise changed in the running FMU."""

    node = "plant"
    on_bus = False  # the node's own parameters
    parameter: ClassVar[str] = ""
    params = {"severity": Param(0.1, "Delta: the parameter becomes X (1 + Delta)", -0.99, 10.0)}

    def initial_parameters(self, vehicle: Mapping[str, float]) -> dict[str, float]:
        if self.onset > 0:
            return {}
        return self.changes(vehicle)

    def changes(self, vehicle: Mapping[str, float]) -> dict[str, float]:
        return {self.parameter: vehicle[self.parameter] * (1 + self.severity)}

    def on_start(self) -> None:
        node = self.attached
        if not isinstance(node, Tunable):
            raise ConfigError(f"fault {self.name}: node '{node.name}' has no parameters to change")
        self.target_node = node
        self.nominal = self.vehicle[self.parameter]  # the vehicle as built
        self.applied = self.onset == 0
        if self.onset > 0 and not node.tunable(self.parameter):
            raise ConfigError(
                f"fault {self.name}: {self.parameter} is fixed at the start; its onset must be 0"
            )

    def on_tick(self) -> None:
        if self.active() != self.applied:
            self.applied = not self.applied
            value = self.nominal * (1 + self.severity) if self.applied else self.nominal
            self.target_node.set_parameter(self.parameter, value)
            self.write(f"{self.parameter} = {value:g}")


class _MessageFault(FaultScript):
    """A fault on some of a node's messages: by Table 1 message (all its frames), by DBC
    name, or all the node sends."""

    table_message: ClassVar[str] = ""  # every frame whose TableMessage is this
    all_messages: ClassVar[bool] = False

    def on_start(self) -> None:
        sent = self.attached.tx
        if self.all_messages:
            self.messages = set(sent)
        else:
            self.messages = {
                m for m in sent if self.db.attribute(m, "TableMessage") == self.table_message
            }

    def acts_on(self) -> frozenset[str]:
        return frozenset(self.messages)


class Drop(_MessageFault):
    """Message loss: in every ``window`` seconds from onset, ``rate`` of the frames the
    messages would carry are dropped, chosen at random."""

    params = {
        "rate": Param(0.12, "share of the frames dropped in each window", 0.0, 1.0),
        "window": Param(1.0, "s: the window the rate holds in", 0.1, 3600.0),
    }

    def on_start(self) -> None:
        super().on_start()
        self.per_window = round(
            sum(self.values["window"] / self.db.codec(m).cycle_time for m in self.messages)
        )
        self.window_index, self.count, self.chosen = -1, 0, set()

    def on_tx(self, name: str, frame: can.Message) -> can.Message | None:
        if name not in self.messages or not self.active():
            return frame
        index = math.floor((self.now - self.onset) / self.values["window"] + 1e-9)
        if index != self.window_index:
            self.window_index, self.count = index, 0
            k = round(self.values["rate"] * self.per_window)
            self.chosen = set(self.rng.choice(self.per_window, size=k, replace=False).tolist())
        self.count += 1
        return None if self.count - 1 in self.chosen else frame


class Burst(_MessageFault):
    """Burst loss: every frame of the messages is lost for ``length`` seconds of every
    ``every`` seconds from onset."""

    params = {
        "length": Param(0.5, "s: how long each burst lasts, at most every", 0.0, 3600.0),
        "every": Param(10.0, "s: from the start of one burst to the next", 0.01, 3600.0),
    }

    def __init__(self, **values: float):
        super().__init__(**values)
        if self.values["length"] > self.values["every"]:
            raise ConfigError(
                f"fault {self.name}: length={self.values['length']:g} is longer than "
                f"every={self.values['every']:g}"
            )

    def on_tx(self, name: str, frame: can.Message) -> can.Message | None:
        if name in self.messages and self.active() and self.in_burst(self.now):
            return None
        return frame

    def in_burst(self, t: float) -> bool:
        return (t - self.onset) % self.values["every"] < self.values["length"] - 1e-9


class Babble(_MessageFault):
    """Babbling idiot: the node repeats its message ``rate`` times a second on top of its
    own cycle."""

    params = {"rate": Param(1000.0, "extra frames per second", 0.0, 20_000.0)}

    def on_start(self) -> None:
        super().on_start()
        self.last: can.Message | None = None
        self.owed = 0.0

    def on_tx(self, name: str, frame: can.Message) -> can.Message | None:
        if name in self.messages:
            self.last = frame
        return frame

    def on_tick(self) -> None:
        if not self.active() or self.last is None:
            return
        self.owed += self.values["rate"] * self.dt
        while self.owed >= 1.0 - 1e-9:
            self.owed -= 1.0
            self.output(self.last)


class Stale(_MessageFault):
    """Outdated data: the node sends, in place of each frame of the messages, the one it
    sent ``age`` seconds before (its old alive counter included)."""

    params = {"age": Param(1.0, "s: how old the data are", 0.0, 3600.0)}

    def on_start(self) -> None:
        super().on_start()
        self.history: dict[str, deque] = {m: deque() for m in self.messages}

    def on_tx(self, name: str, frame: can.Message) -> can.Message | None:
        if name not in self.messages:
            return frame
        past = self.history[name]
        past.append(frame)
        while past and past[0].timestamp < frame.timestamp - self.values["age"] - 1e-9:
            past.popleft()
        if not self.active() or past[0].timestamp > frame.timestamp - self.values["age"] + 1e-9:
            return frame
        old = past[0]
        return make_frame(frame.timestamp, old.arbitration_id, old.is_extended_id, old.data)
