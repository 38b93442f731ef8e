"""The residual test of eq. (26)-(27) on the bus: a passive node that samples S1..S25 every
0.1 s, compares them with the nominal reference and raises an alarm each time a signal's
windowed sum of squared, noise-scaled residuals passes its threshold (`diagnosis.residuals`
has the statistic and how thresholds are learned)."""

from __future__ import annotations

import numpy as np

from cosim.codec import Database
from cosim.measurement import samples_per_period
from cosim.node import Inputs, Node, NodeContext
from diagnosis.online.monitor import Alarm
from diagnosis.residuals import WINDOW, noise_scale

ALARMS = "residual_alarms.json"


class ResidualMonitor(Node):
    """eq. (26)-(27) on the bus, every 0.1 s: one alarm when a signal's S passes its
    threshold, another each time it passes it again after falling back below."""

    name = "residuals"

    def __init__(self, db: Database, ref: np.ndarray, thresholds: np.ndarray):
        self.monitored = db.monitored_signals()
        self.names = [name for _, name, _ in self.monitored]
        self.rx = tuple(sorted({db.signal_message[n] for n in self.names}))
        self.ref = ref
        self.scale = noise_scale(ref)
        self.thresholds = np.asarray(thresholds, dtype=float)
        self.alarms: list[Alarm] = []

    def start(self, ctx: NodeContext) -> None:
        self.every = samples_per_period(ctx.dt)
        self.squares = np.zeros((WINDOW + 1, len(self.names)))
        self.raised = np.zeros(len(self.names), dtype=bool)
        self.folder = ctx.folder

    def step(self, t: float, rx: Inputs):
        k = rx.tick
        j = k // self.every
        if k % self.every or j >= len(self.ref):
            return {}
        values = rx.values
        z = (np.array([values.get(n, 0.0) for n in self.names]) - self.ref[j]) / self.scale[j]
        self.squares[j % (WINDOW + 1)] = z * z
        over = self.squares.sum(axis=0) > self.thresholds
        for i in np.nonzero(over & ~self.raised)[0]:
            number, name, _ = self.monitored[i]
            detail = f"S{number} over its threshold"
            self.alarms.append(Alarm(round(t, 6), "residual", name, detail))
        self.raised = over
        return {}

    def finish(self) -> dict:
        if self.folder is not None:
            self.folder.write_json(ALARMS, [a.__dict__ for a in self.alarms])
        return {"alarms": len(self.alarms)}
