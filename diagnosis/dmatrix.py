"""Method 3: a D-matrix learned from the binary tests, and nearest-row classification.

A pattern's outcome vector says, for each test, whether it failed in at least half of the
epochs from the first epoch in which any test failed (the detection) to the end (an
alive-counter test: in any of them). The
D-matrix row of a class is the Laplace-smoothed share of its training patterns failing each
test, P[i, j] = (failed + 1) / (patterns + 2), made Boolean at one half; the nominal row holds
the false alarms. A pattern is the class of the nearest row, by Hamming or Euclidean distance
(the same decisions for Boolean rows); ties go to the nearer row of real-valued P, then the
more frequent class. The real-valued variant (``soft``) keeps what the Boolean code throws
away: how often each test failed, against each class's mean (the Euclidean distance to a
real-valued D-matrix, as Singh et al. 2010 distinguish it from the Boolean one).
"""

from __future__ import annotations

import numpy as np

from diagnosis.features import cycles
from diagnosis.outcomes import EPOCH, TestClassifier, from_detection


def after_detection(o: np.ndarray, events: np.ndarray, share: float | None = 0.5) -> np.ndarray:
    """(patterns, tests, epochs) outcomes -> (patterns, tests): failed in at least ``share``
    of the epochs from the detection on, or for an event test (``events``: an alive-counter
    jump happens once, at the fault's onset) in any of them; all zeros where nothing failed.
    With ``share`` None, soft: the share of those epochs each test failed in."""
    window = from_detection(o)
    n = np.maximum(window.sum(axis=1), 1)
    failed = (o * window[:, None, :]).sum(axis=2)
    rate = failed / n[:, None]
    hit = np.where(events[None, :], failed > 0, rate if share is None else rate >= share)
    return hit.astype(np.float64 if share is None else np.int8) * window.any(axis=1)[:, None]


class DMatrixClassifier(TestClassifier):
    """Tests -> learned D-matrix -> the nearest row (``metric`` hamming or euclidean); with
    ``soft``, real-valued: codes are the shares of epochs each test failed in, rows their
    class means, and the nearest row is by Euclidean distance (nearest centroid).

    With ``modes``, a Boolean D-matrix has a row for each class on each training drive cycle
    (patterns with the same reference are on the same cycle): a fault's symptoms depend on
    how the car is driven (a lost message shows in the torque signals only where the torque
    changes), and one majority row a class leaves the patterns of the other cycle closer to
    the nominal row. A pattern is the class of the nearest row of any cycle. With
    ``coupling``, the acceleration-coupling tests too (`diagnosis.outcomes`)."""

    def __init__(
        self,
        layout=None,
        metric="hamming",
        soft=False,
        epoch=EPOCH,
        margin=0.25,
        tau=0.5,
        coupling=False,
        modes=False,
    ):
        self.layout = layout
        self.metric = metric
        self.soft = soft
        self.epoch = epoch
        self.margin = margin
        self.tau = tau
        self.coupling = coupling
        self.modes = modes

    def fit(self, X, y):
        X, y, outcomes = self._fit_tests(X, y)
        o = after_detection(outcomes, self.tests_.events_, None if self.soft else 0.5)
        mode = cycles(X, self.layout) if self.modes else np.zeros(len(y), int)
        rows = np.unique(np.stack([np.searchsorted(self.classes_, y), mode], axis=1), axis=0)
        self.row_class_ = self.classes_[rows[:, 0]]
        members = (y[:, None] == self.row_class_[None, :]) & (mode[:, None] == rows[None, :, 1])
        counts = members.sum(axis=0)
        self.P_ = (members.T.astype(float) @ o + 1) / (counts[:, None] + 2)
        boolean = np.greater_equal(self.P_, self.tau)
        self.D_ = boolean.astype(np.int8)
        self.prior_ = counts / counts.sum()
        return self

    def decide(self, outcomes: np.ndarray) -> np.ndarray:
        """The classes of patterns from their test outcomes (patterns, tests, epochs)."""
        if self.soft:
            o = after_detection(outcomes, self.tests_.events_, None)
            d = ((o[:, None, :] - self.P_[None]) ** 2).sum(axis=2)
            return self.row_class_[np.argmin(d - self.prior_[None] * 1e-9, axis=1)]
        o = after_detection(outcomes, self.tests_.events_).astype(float)
        if self.metric == "hamming":
            d = np.abs(o[:, None, :] - self.D_[None]).sum(axis=2)
        elif self.metric == "euclidean":
            d = np.sqrt(((o[:, None, :] - self.D_[None]) ** 2).sum(axis=2))
        else:
            raise ValueError(f"metric must be hamming or euclidean, got {self.metric!r}")
        soft = np.sqrt(((o[:, None, :] - self.P_[None]) ** 2).sum(axis=2))
        # ties: nearest Boolean row, then nearest real-valued row, then the commoner class
        key = d * 1e6 + soft - self.prior_[None] * 1e-6  # soft < 1e6 <= any step of d
        return self.row_class_[np.argmin(key, axis=1)]
