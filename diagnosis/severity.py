"""How large a fault is: the severity Delta of a named sensor or parametric fault, estimated
from its pattern (not in the paper; the first step to its future work on degradation).

A pattern's size statistics are, per signal, the residual's relative bias (its noise-weighted
least-squares gain on the reference, about Delta for a sensor that reads x (1 + Delta)) and
its slope on the reference vehicle's acceleration (what a heavier wheel adds), each averaged
over the epochs from the detection on (the first epoch in which one of DMFD's tests fails),
weighted by how much of the reference the epoch holds, and standardised by its spread over
the nominal training patterns. An epoch before the onset that the detection takes in
dilutes the estimate: it reads low where the fault began in an epoch's middle.

A fault's key statistic is the one that moves the most with it the same way on every
training drive cycle: the largest of each statistic's smallest mean deviation over the
cycles, among those whose sign is the same on all of them (a sensor's own bias for a sensor
fault, whatever the cycle; the closed loop's effects on the other signals change sign from
one cycle to the next). Its estimate is linear in that statistic through zero, its gain
fitted by least squares on the training patterns' severities: one severity is enough, and
several are used as they come.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted

from diagnosis.dmfd import DMFDClassifier
from diagnosis.features import ACCELERATION, REFERENCE, RESIDUALS, blocks, cycles
from diagnosis.outcomes import EPOCH, _epochs, from_detection
from diagnosis.residuals import noise_variance


def size_statistics(X, layout, epoch: float = EPOCH) -> tuple[np.ndarray, np.ndarray]:
    """(patterns, 2 x signals, epochs): per epoch each residual's relative bias, then its
    slope on the acceleration (noise weighted), and the weight of each (the regressor's
    weighted power in the epoch)."""
    b = blocks(np.asarray(X), layout)
    r, ref = b[RESIDUALS], b[REFERENCE]
    n, j, k = r.shape
    per, e = _epochs(k, epoch)
    cut = e * per

    def cut_up(x):
        return x[:, :, :cut].reshape(n, x.shape[1], e, per).astype(np.float64)

    rr, fr, a = cut_up(r), cut_up(ref), cut_up(b[ACCELERATION])
    w = 1.0 / cut_up(noise_variance(ref, axis=2))
    wref, wa = w * fr, w * a
    power = np.einsum("njek,njek->nje", wref, fr)
    bias = np.where(power > 1e-12, np.einsum("njek,njek->nje", wref, rr), 0.0)
    swing = np.einsum("njek,nxek->nje", wa, a)
    slope = np.where(swing > 1e-12, np.einsum("njek,njek->nje", wa, rr), 0.0)
    weights = np.concatenate([power, swing], axis=1)
    return np.concatenate([bias, slope], axis=1) / np.maximum(weights, 1e-300), weights


def _average(s: np.ndarray, weights: np.ndarray, where: np.ndarray | None = None) -> np.ndarray:
    """(patterns, statistics): the weighted mean over the epochs (those of ``where``)."""
    if where is not None:
        weights = weights * where[:, None, :]
    return (s * weights).sum(axis=2) / np.maximum(weights.sum(axis=2), 1e-300)


class SeverityEstimator(BaseEstimator):
    """Fitted on training patterns, their classes (0 nominal) and the severities of their
    faults (NaN where a fault has none: a message fault); estimates the severity of patterns
    given the class each was named as (NaN for nominal, and for a class fitted on no
    severity). ``margin``: DMFD's, of the tests that find the detection epoch."""

    def __init__(self, layout=None, epoch=EPOCH, margin=0.25):
        self.layout = layout
        self.epoch = epoch
        self.margin = margin

    def _deviation(self, sizes, outcomes) -> np.ndarray:
        """The standardised size statistics from the detection on, from `size_statistics`
        and the tests' outcomes of the same patterns."""
        return (_average(*sizes, from_detection(outcomes)) - self.center_) / self.scale_

    def fit(self, X, y, severity):
        X, y = np.asarray(X), np.asarray(y)
        severity = np.asarray(severity, float)
        nominal = y == 0
        if not nominal.any():
            raise ValueError("the severity estimate learns its scale from nominal patterns (0)")
        # DMFD's tests, whatever its defaults: they find the detection epoch
        self.tests_ = DMFDClassifier(self.layout, self.epoch, self.margin)._test_bank()
        outcomes = self.tests_.fit_outcomes(X, np.where(nominal, 0, 1))
        s, weights = sizes = size_statistics(X, self.layout, self.epoch)
        base = _average(s[nominal], weights[nominal])
        self.center_ = np.median(base, axis=0)
        self.scale_ = np.maximum(base.std(axis=0), 1e-12)
        d = self._deviation(sizes, outcomes)
        self.key_, self.gain_ = {}, {}
        for c in np.unique(y[~nominal & np.isfinite(severity)]):
            rows = (y == c) & np.isfinite(severity)
            q = cycles(X[rows], self.layout)
            means = np.array([d[rows][q == k].mean(axis=0) for k in np.unique(q)])
            same = (np.sign(means) == np.sign(means[0])).all(axis=0)
            key = int(np.argmax(np.where(same, np.abs(means).min(axis=0), -1.0)))
            p = d[rows, key]
            self.key_[int(c)] = key
            self.gain_[int(c)] = float(np.sum(severity[rows] * p) / max(np.sum(p * p), 1e-300))
        return self

    def predict(self, X, classes) -> np.ndarray:
        """The estimated severity of each pattern of ``X`` as a fault of ``classes``."""
        check_is_fitted(self, "gain_")
        X = np.asarray(X)
        d = self._deviation(size_statistics(X, self.layout, self.epoch), self.tests_.outcomes(X))
        out = np.full(len(d), np.nan)
        for i, c in enumerate(np.asarray(classes).astype(int)):
            if c in self.key_:
                out[i] = self.gain_[c] * d[i, self.key_[c]]
        return out
