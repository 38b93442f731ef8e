"""5x2 cross-validation of the diagnosis methods, and Table 4 beside the paper's figures.

Five times, the patterns are split in two halves, stratified by class (seeded by the
replication, the same splits for every method); each method is fitted on one half and tested
on the other, then the other way round: ten accuracies a method, mean +- standard deviation
(ddof 1) over them. Methods are compared pairwise by Dietterich's 5x2cv paired t test and
Alpaydin's combined 5x2cv F test. Everything a method learns, it learns inside the fold.
The folds run side by side on worker processes (``workers``), each method timed inside its
own fold; the results do not depend on how many.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from joblib import Parallel, delayed
from scipy import stats
from sklearn import config_context
from sklearn.base import clone
from sklearn.metrics import confusion_matrix
from sklearn.model_selection import GridSearchCV, StratifiedKFold
from sklearn.neighbors import KNeighborsClassifier
from sklearn.pipeline import FeatureUnion, Pipeline, make_pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC
from sklearn.utils import assert_all_finite

from diagnosis.coupling import Coupling
from diagnosis.dmatrix import DMatrixClassifier
from diagnosis.dmfd import DMFDClassifier
from diagnosis.features import COUNTERS, RATES, Select, Wavelet, Windowed
from diagnosis.memo import frozen
from diagnosis.mpls import MPLS
from diagnosis.outcomes import Signature

#: The paper's Table 4: accuracy %, its standard deviation, test time per pattern (s).
PAPER = {
    "MPLS + SVM": (95.7, 0.6, 0.0000598),
    "MPLS + KNN": (94.7, 0.9, 0.000353),
    "Wavelet + MPLS + SVM": (91.3, 0.7, 0.0000588),
    "Wavelet + MPLS + KNN": (90.1, 1.0, 0.000294),
    "D-matrix (Hamming)": (90.5, 1.2, 0.00143),
    "D-matrix (Euclidean)": (90.5, 1.2, 0.00143),
    "D-matrix (real-valued, Euclidean)": (90.5, 1.2, 0.00143),
    "DMFD": (93.8, 0.6, 0.00189),
}

#: gamma of the RBF SVM: the paper's "sigma = 0.001" read as libsvm's gamma (``exp(-g |x-y|^2)``);
#: read as a Gaussian width it would be 1 / (2 sigma^2) = 5e5, which on MPLS scores (squared
#: distances of 1e2..1e5) makes every kernel value 0 and the SVM a constant.
GAMMA = 0.001
#: The folds of 5x2cv whose test times are taken: the first replication's two, in which
#: every pattern is tested once (`cross_validate`).
TIMED = 2
#: An epoch longer than any run: a statistic over the whole run.
RUN = 1e9


def methods(layout) -> dict[str, object]:
    """The paper's methods (and two beyond it) as scikit-learn estimators over pattern rows
    of ``layout``."""
    return {
        "MPLS + SVM": make_pipeline(Windowed(layout=layout), MPLS(4), svm()),
        "MPLS + KNN": make_pipeline(Windowed(layout=layout), MPLS(4), knn()),
        "Wavelet + MPLS + SVM": make_pipeline(wavelets(layout), MPLS(4), svm()),
        "Wavelet + MPLS + KNN": make_pipeline(wavelets(layout), MPLS(4), knn()),
        "D-matrix (Hamming)": DMatrixClassifier(layout, "hamming", modes=True),
        "D-matrix (Euclidean)": DMatrixClassifier(layout, "euclidean", modes=True),
        "D-matrix (real-valued, Euclidean)": DMatrixClassifier(layout, "euclidean", soft=True),
        "DMFD": DMFDClassifier(layout),
        "MPLS (A by inner CV) + SVM": make_pipeline(
            Windowed(layout=layout),
            GridSearchCV(make_pipeline(MPLS(), svm()), {"mpls__n_components": [4, 8, 12]}, cv=3),
        ),
        "Signature + SVM": make_pipeline(
            FeatureUnion(
                [
                    ("epochs", Signature(layout)),
                    ("run", Signature(layout, epoch=RUN)),
                    ("coupling", Coupling(layout)),
                ]
            ),
            StandardScaler(),
            SVC(C=100, kernel="linear"),
        ),
    }


def wavelets(layout):
    """Method 2's features: the residuals' wavelet details beside the bus blocks windowed."""
    bus = make_pipeline(
        Select(keep=(RATES, COUNTERS), layout=layout), Windowed(layout=bus_layout(layout))
    )
    return FeatureUnion([("wavelet", Wavelet(layout=layout)), ("bus", bus)])


def svm():
    return SVC(C=100, gamma=GAMMA)


def knn():
    return KNeighborsClassifier(n_neighbors=3)


def bus_layout(layout):
    """The layout of the rates and counters blocks alone."""
    return tuple(b for b in layout if b[0] in (RATES, COUNTERS)) if layout else None


def splits(y: np.ndarray, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """The ten folds of 5x2cv: replication r splits by StratifiedKFold(2) seeded seed + r."""
    folds = []
    for r in range(5):
        cv = StratifiedKFold(n_splits=2, shuffle=True, random_state=seed + r)
        a, b = next(iter(cv.split(np.zeros(len(y)), y)))
        folds += [(a, b), (b, a)]
    return folds


@dataclass
class Result:
    """One method's ten folds."""

    accuracy: list[float] = field(default_factory=list)
    # of the timed folds (`cross_validate`), s a pattern: from the pattern rows, and the
    # last step alone
    test_time: list[float] = field(default_factory=list)
    classify_time: list[float] = field(default_factory=list)
    confusion: np.ndarray | None = None

    def summary(self) -> dict:
        acc = np.array(self.accuracy) * 100
        reps = acc.reshape(-1, 2).mean(axis=1) if len(acc) % 2 == 0 else acc
        return {
            "accuracy": round(float(acc.mean()), 2),
            "std": round(float(acc.std(ddof=1)), 2) if len(acc) > 1 else 0.0,
            "std_of_replications": round(float(reps.std(ddof=1)), 2) if len(reps) > 1 else 0.0,
            "test_time": float(np.mean(self.test_time)),
            "classify_time": float(np.mean(self.classify_time)),
            "folds": [round(a, 4) for a in self.accuracy],
        }


def timed_predict(model, X) -> tuple[np.ndarray, float, float]:
    """A fitted model's predictions on pattern rows ``X``, the time they took a pattern, and
    the time of the classifier alone on its input (a pipeline's last step on what the steps
    before give it; a test-based method from the test outcomes), measured in the same pass."""
    start = time.perf_counter()
    if hasattr(model, "decide"):
        inner, last = model.tests_.outcomes(X), model.decide
    elif isinstance(model, Pipeline):
        inner, last = model[:-1].transform(X), model.steps[-1][1].predict
    else:
        inner, last = None, None
    middle = time.perf_counter()
    predicted = model.predict(X) if last is None else last(inner)
    end = time.perf_counter()
    alone = float("nan") if last is None else (end - middle) / len(X)
    return predicted, (end - start) / len(X), alone


def cross_validate(
    P: np.ndarray,
    y: np.ndarray,
    candidates: dict[str, object],
    folds: list[tuple[np.ndarray, np.ndarray]],
    classes: np.ndarray,
    progress: Callable[[str, int], None] | None = None,
    workers: int = 1,
    timed: int = TIMED,
    meanwhile: Callable[[], object] | None = None,
) -> dict[str, Result]:
    """Every candidate fitted and tested on every fold (a fresh clone each time), the folds on
    ``workers`` processes (the patterns shared with them, not copied for each fold). The test
    times are those of the first ``timed`` folds, where each method computes everything of
    the test half itself; in the others the methods share what they compute of it too.
    ``meanwhile``: work for this process while the folds run (`side_by_side`)."""
    results = {name: Result(confusion=np.zeros((len(classes),) * 2, int)) for name in candidates}
    calls = [
        delayed(_fold)(P, y, candidates, train, test, f < timed)
        for f, (train, test) in enumerate(folds)
    ]
    found = side_by_side(calls, workers, meanwhile)
    for f, ((_, test), fold) in enumerate(zip(folds, found, strict=True)):
        for name, (predicted, elapsed, alone) in fold.items():
            res = results[name]
            res.accuracy.append(float(np.mean(predicted == y[test])))
            if f < timed:
                res.test_time.append(elapsed)
                res.classify_time.append(alone)
            res.confusion += confusion_matrix(y[test], predicted, labels=classes)
            if progress is not None:
                progress(name, f)
    return results


def side_by_side(calls: list, workers: int, meanwhile: Callable[[], object] | None = None):
    """The results of joblib's ``delayed`` calls, in their order, as each is ready, on up to
    ``workers`` processes; large arrays they take are memory-mapped to the processes, not
    copied for each call. ``meanwhile`` runs here once the calls are on their way: work
    that this process would otherwise do after them, with a core idle."""
    found = Parallel(n_jobs=max(1, min(workers, len(calls))), return_as="generator")(calls)
    if meanwhile is not None:
        meanwhile()
    return found


def _fold(P, y, candidates, train, test, timed: bool = True) -> dict[str, tuple]:
    """One fold: each candidate's predictions on the test half and `timed_predict`'s times.
    The training half is read-only, so that what several methods compute of it is computed
    once (`diagnosis.memo`); the test half too unless the fold is ``timed``, where each
    method's test time is then its own, everything from the rows on."""
    P_train, P_test = frozen(P[train]), P[test]  # one copy of each half, for every method
    if not timed:
        P_test = frozen(P_test)
    # each half checked for NaN and infinities once here, not by every step of every method
    assert_all_finite(P_train)
    assert_all_finite(P_test)
    with config_context(assume_finite=True):
        return {
            name: timed_predict(clone(proto).fit(P_train, y[train]), P_test)
            for name, proto in candidates.items()
        }


def paired_tests(a: Result, b: Result) -> dict:
    """5x2cv paired t (Dietterich 1998) and combined F (Alpaydin 1999) on the accuracy
    differences of two methods over the same folds; p-values two-sided / upper."""
    p = (np.array(a.accuracy) - np.array(b.accuracy)).reshape(5, 2)
    mean = p.mean(axis=1)
    s2 = ((p - mean[:, None]) ** 2).sum(axis=1)
    denom = s2.sum()
    if denom <= 0:
        return {"t": None, "p_t": 1.0 if not p.any() else 0.0, "f": None, "p_f": 1.0}
    t = p[0, 0] / np.sqrt(denom / 5)
    f = (p**2).sum() / (2 * denom)
    return {
        "t": round(float(t), 3),
        "p_t": round(float(2 * stats.t.sf(abs(t), 5)), 4),
        "f": round(float(f), 3),
        "p_f": round(float(stats.f.sf(f, 10, 5)), 4),
    }


def _cells(name: str, s: dict, pm: str) -> list[str]:
    """One method's row of Table 4: name, our accuracy, the paper's, our test time from the
    rows and of the classifier alone, the paper's ("-" where there is none)."""
    paper = PAPER.get(name)
    ct = s["classify_time"]
    return [
        name,
        f"{s['accuracy']:.1f} {pm} {s['std']:.1f}",
        f"{paper[0]:.1f} {pm} {paper[1]:.1f}" if paper else "-",
        f"{s['test_time'] * 1e3:.3f} ms",
        "-" if ct != ct else f"{ct * 1e3:.3f} ms",
        f"{paper[2] * 1e3:.3f} ms" if paper else "-",
    ]


HEADS = [
    "method",
    "accuracy (ours)",
    "paper",
    "test time a pattern: ours",
    "classifier only",
    "paper",
]


def table4(summaries: dict[str, dict]) -> str:
    """Table 4: ours beside the paper's."""
    widths = (36, 18, 14, 28, 17, 11)

    def line(cells):
        return cells[0].ljust(widths[0]) + "".join(
            c.rjust(w) for c, w in zip(cells[1:], widths[1:], strict=True)
        )

    head = line(HEADS)
    body = [line(_cells(name, s, "+-")) for name, s in summaries.items()]
    return "\n".join([head, "-" * len(head), *body])


def markdown(summaries: dict[str, dict], tests: dict[str, dict], note: str = "") -> str:
    rows = ["| " + " | ".join(HEADS) + " |", "|---" * len(HEADS) + "|"]
    rows += ["| " + " | ".join(_cells(n, s, "±")) + " |" for n, s in summaries.items()]
    rows += ["", "| pair | 5x2cv t | p | combined F | p |", "|---|---|---|---|---|"]
    for pair, t in tests.items():
        rows.append(f"| {pair} | {t['t']} | {t['p_t']} | {t['f']} | {t['p_f']} |")
    return "\n".join(rows) + ("\n\n" + note if note else "") + "\n"
