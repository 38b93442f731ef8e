"""How many PLS scores methods 1 and 2 need: their accuracy against the number of scores A,
in the folds of a 5x2 cross-validation, and the same with the reduction fitted on every
pattern (a leak, shown to measure how much it is worth).

The scores of a NIPALS PLS2 fit are nested: a fit to ``components`` scores gives, in its
first A, the scores of a fit to A (each component is found on X deflated by the ones before,
so the rotations' first A columns depend on the first A weights and loadings alone). One
fit a fold gives the whole curve. Method 1's and method 2's features are transforms of each
pattern on its own, learned from nothing, so they are made once for every fold. The folds
run side by side on worker processes, as Table 4's do; the curve does not depend on how many.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from joblib import delayed
from sklearn.base import clone
from sklearn.metrics import confusion_matrix

from diagnosis.evaluation import side_by_side
from diagnosis.mpls import MPLS

COMPONENTS = 16


@dataclass
class Curve:
    """One classifier on one feature set: accuracy by A (rows: folds, columns: A = 1..n) and
    the confusion summed over the folds at ``at``."""

    accuracy: np.ndarray
    confusion: np.ndarray
    at: int
    leaky: dict = field(default_factory=dict)  # the same with the reduction fitted on all

    def mean(self) -> np.ndarray:
        return self.accuracy.mean(axis=0) * 100

    def first_reaching(self, target: float) -> int | None:
        """The smallest A whose mean accuracy reaches ``target`` % (None: none does)."""
        hit = np.flatnonzero(self.mean() >= target - 1e-9)
        return int(hit[0]) + 1 if len(hit) else None


def _scores(features, y, train, components):
    """PLS scores of every pattern from a fit on ``train``: (patterns, components)."""
    mpls = MPLS(components).fit(features[train], y[train])
    return mpls.transform(features)


def leaky_scores(features: dict[str, np.ndarray], y, components: int = COMPONENTS) -> dict:
    """By feature set, the PLS scores of every pattern from a fit on all of them: the leak."""
    return {f: _scores(F, y, np.arange(len(y)), components) for f, F in features.items()}


def curves(
    features: dict[str, np.ndarray],
    classifiers: dict[str, object],
    y: np.ndarray,
    folds,
    classes,
    components: int = COMPONENTS,
    at: int = 4,
    workers: int = 1,
    leak: dict[str, np.ndarray] | None = None,
    meanwhile: Callable[[], object] | None = None,
) -> dict[str, Curve]:
    """Accuracy against A for every feature set x classifier, in fold (the reduction fitted
    on the training half) and leaky (fitted on all patterns, labels included, then the
    classifier alone cross-validated on the same folds), the folds of every feature set on
    ``workers`` processes at once; keys "FEATURES + CLASSIFIER". ``leak``: `leaky_scores`,
    where made already; ``meanwhile``: work for this process while the folds run."""
    leak = leaky_scores(features, y, components) if leak is None else leak
    calls = [
        delayed(_fold)(F, leak[fname], y, classifiers, train, test, components, at, classes)
        for fname, F in features.items()
        for train, test in folds
    ]
    found = list(side_by_side(calls, workers, meanwhile))
    out = {}
    for i, fname in enumerate(features):
        mine = found[i * len(folds) : (i + 1) * len(folds)]
        for cname in classifiers:
            acc, leaky, confusion = (np.array([f[cname][k] for f in mine]) for k in range(3))
            out[f"{fname} + {cname}"] = Curve(acc, confusion.sum(axis=0), at, {"accuracy": leaky})
    return out


def _fold(F, leak, y, classifiers, train, test, components, at, classes) -> dict:
    """One fold: by classifier, the accuracy at A = 1..components in fold and leaky, and the
    in-fold confusion at ``at``."""
    scores = _scores(F, y, train, components)
    found = {}
    for cname, proto in classifiers.items():
        rows = {"fold": np.zeros(components), "leak": np.zeros(components)}
        confusion = np.zeros((len(classes),) * 2, int)  # stays so if there are fewer than at
        for a in range(1, scores.shape[1] + 1):
            for s, kind in ((scores, "fold"), (leak, "leak")):
                predicted = clone(proto).fit(s[train, :a], y[train]).predict(s[test, :a])
                rows[kind][a - 1] = np.mean(predicted == y[test])
                if a == at and kind == "fold":
                    confusion = confusion_matrix(y[test], predicted, labels=classes)
        found[cname] = (rows["fold"], rows["leak"], confusion)
    return found


def weak_pairs(confusion: np.ndarray, names, fewest: int = 1) -> list[tuple[str, str, int]]:
    """The pairs of classes a confusion mixes up, both ways added, most first."""
    c = confusion + confusion.T
    pairs = [
        (names[i], names[j], int(c[i, j]))
        for i in range(len(names))
        for j in range(i + 1, len(names))
        if c[i, j] >= fewest
    ]
    return sorted(pairs, key=lambda p: -p[2])
