"""The residual tests on the bus: a passive node that samples S1..S25 every 0.1 s, compares
them with the nominal reference and raises an alarm each time a signal's statistic passes its
threshold: the windowed sum of squared, noise-scaled residuals of eq. (26) (test "residual"),
the two-sided CUSUM beside it (test "cusum") and, where its thresholds have one, the
acceleration-coupling test (test "coupling"); `diagnosis.residuals` has the statistics and
how their thresholds are learned.

A signal whose message has not been heard yet has no value to test: its residual counts as 0
until its first frame comes. In process every message is heard by the first sample that reads
it, so this changes nothing there; a node of the user's own that starts late (an external
ECU paced by the wall clock) is not taken for a sensor reading 0 before it speaks."""

from __future__ import annotations

import numpy as np

from cosim.codec import Database
from cosim.measurement import samples_per_period
from cosim.node import Inputs, Node, NodeContext
from diagnosis.online.monitor import Alarm
from diagnosis.residuals import (
    CUSUM_FLOORS,
    WINDOW,
    CouplingGLR,
    Cusum,
    Thresholds,
    acceleration,
    cusum_scale,
    noise_scale,
)

ALARMS = "residual_alarms.json"
TESTS = ("residual", "cusum", "coupling")


class ResidualMonitor(Node):
    """eq. (26)-(27) and the CUSUM on the bus, every 0.1 s: one alarm when a signal's
    statistic passes its threshold, another each time it passes it again after falling back
    below. ``thresholds``: both tests' (`Thresholds`), or eq. (26)'s alone (an array)."""

    name = "residuals"

    def __init__(self, db: Database, ref: np.ndarray, thresholds: Thresholds | np.ndarray):
        self.monitored = db.monitored_signals()
        self.names = [name for _, name, _ in self.monitored]
        self.rx = tuple(sorted({db.signal_message[n] for n in self.names}))
        self.carriers = [db.signal_message[n] for n in self.names]  # each signal's message
        self.ref = ref
        self.scale = noise_scale(ref)
        self.cusum_scale = np.stack([cusum_scale(ref, f) for f in CUSUM_FLOORS], axis=1)
        if not isinstance(thresholds, Thresholds):
            thresholds = Thresholds(
                np.asarray(thresholds, float), np.full((len(CUSUM_FLOORS), len(self.names)), np.inf)
            )
        self.thresholds = thresholds
        self.alarms: list[Alarm] = []

    def start(self, ctx: NodeContext) -> None:
        self.every = samples_per_period(ctx.dt)
        self.squares = np.zeros((WINDOW + 1, len(self.names)))
        self.cusum = Cusum(len(self.names))
        self.coupling = None
        if self.thresholds.coupling is not None:
            self.coupling = CouplingGLR(self.ref, acceleration(self.ref, self.names))
        self.raised = {test: np.zeros(len(self.names), bool) for test in TESTS}
        self.folder = ctx.folder
        self.all_heard = False

    def step(self, t: float, rx: Inputs):
        k = rx.tick
        j = k // self.every
        if k % self.every or j >= len(self.ref):
            return {}
        values = rx.values
        r = np.array([values.get(n, 0.0) for n in self.names]) - self.ref[j]
        if not self.all_heard:
            unheard = [i for i, m in enumerate(self.carriers) if m not in rx.last_tick]
            r[unheard] = 0.0
            self.all_heard = not unheard
        z = r / self.scale[j]
        self.squares[j % (WINDOW + 1)] = z * z
        self._raise(t, "residual", self.squares.sum(axis=0) > self.thresholds.sums, "S")
        g = self.cusum.step(r / self.cusum_scale[j])
        self._raise(t, "cusum", (g > self.thresholds.cusum).any(axis=0), "G")
        if self.coupling is not None:
            self._raise(t, "coupling", self.coupling.step(r, j) > self.thresholds.coupling, "z")
        return {}

    def _raise(self, t: float, test: str, over: np.ndarray, symbol: str) -> None:
        for i in np.nonzero(over & ~self.raised[test])[0]:
            number, name, _ = self.monitored[i]
            detail = f"{symbol}{number} over its threshold"
            self.alarms.append(Alarm(round(t, 6), test, name, detail))
        self.raised[test] = over

    def finish(self) -> dict:
        if self.folder is not None:
            self.folder.write_json(ALARMS, [a.__dict__ for a in self.alarms])
        return {"alarms": len(self.alarms)}
