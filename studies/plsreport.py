"""Beside Table 4: how many PLS scores methods 1 and 2 need on a data set (`diagnosis.
plscurve`): accuracy against A = 1..16 in the folds of Table 4, the A that first reaches the
paper's figure, the classes four scores mix up, and the leaky variant (the reduction fitted
on every pattern, labels included) as one marked row."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cosim.files import atomic_write, save_figure
from diagnosis import evaluation as ev
from diagnosis.features import Windowed
from diagnosis.plscurve import COMPONENTS, curves, leaky_scores, weak_pairs

#: The rows of the analysis: method name of Table 4 -> (feature set, classifier).
ROWS = {
    "MPLS + SVM": ("MPLS", "SVM"),
    "MPLS + KNN": ("MPLS", "KNN"),
    "Wavelet + MPLS + SVM": ("Wavelet + MPLS", "SVM"),
    "Wavelet + MPLS + KNN": ("Wavelet + MPLS", "KNN"),
}
AT = 4  # the paper's number of scores


def features(P: np.ndarray, layout) -> dict[str, np.ndarray]:
    """Method 1's and method 2's inputs to MPLS, for every pattern (each pattern's own)."""
    return {
        "MPLS": Windowed(layout=layout).fit_transform(P),
        "Wavelet + MPLS": ev.wavelets(layout).fit_transform(P),
    }


def inputs(P: np.ndarray, y: np.ndarray, layout) -> tuple[dict, dict]:
    """What the analysis's folds take: the `features` and their `leaky_scores`."""
    found = features(P, layout)
    return found, leaky_scores(found, y)


def a_curve_study(
    P, y, folds, classes, labels, layout, out: Path, workers: int = 1, made=None, meanwhile=None
) -> tuple[str, dict]:
    """The analysis, as printed text and a record, the folds on ``workers`` processes; writes
    a_curve.png and a_curve.json. ``made``: its `inputs`, where made already; ``meanwhile``:
    work for this process while the folds run."""
    classifiers = {"SVM": ev.svm(), "KNN": ev.knn()}
    F, leak = inputs(P, y, layout) if made is None else made
    found = curves(
        F, classifiers, y, folds, classes, workers=workers, leak=leak, meanwhile=meanwhile
    )
    record = {"A": list(range(1, COMPONENTS + 1)), "at": AT, "methods": {}}
    for name, (fname, cname) in ROWS.items():
        c = found[f"{fname} + {cname}"]
        paper = ev.PAPER[name][0]
        leak = c.leaky["accuracy"].mean(axis=0) * 100
        record["methods"][name] = {
            "accuracy": [round(float(a), 2) for a in c.mean()],
            "std": [round(float(s), 2) for s in c.accuracy.std(axis=0, ddof=1) * 100],
            "paper": paper,
            "first_reaching_paper": c.first_reaching(paper),
            "leaky_accuracy": [round(float(a), 2) for a in leak],
            "weak_pairs_at_4": weak_pairs(c.confusion, labels)[:8],
        }
    out.mkdir(parents=True, exist_ok=True)
    with atomic_write(out / "a_curve.json") as f:
        json.dump(record, f, indent=1)
    _png(record, out / "a_curve.png")
    return text(record), record


def text(record: dict) -> str:
    """The analysis rows: accuracy at some A, the A reaching the paper, the leaky row."""
    shown = [1, 2, 3, 4, 6, 8, 10, 12, 16]
    head = f"{'PLS scores A:':<30}" + "".join(f"{a:>6}" for a in shown) + "   reaches paper at A"
    lines = [
        "Methods 1 and 2 against the number of PLS scores (in fold, Table 4's folds):",
        head,
    ]
    for name, m in record["methods"].items():
        acc = "".join(f"{m['accuracy'][a - 1]:>6.1f}" for a in shown)
        reach = m["first_reaching_paper"] or f"none of 1-{len(m['accuracy'])}"
        lines.append(f"{name:<30}{acc}   {reach} (paper {m['paper']:.1f} at 4)")
    for name, m in record["methods"].items():
        acc = "".join(f"{m['leaky_accuracy'][a - 1]:>6.1f}" for a in shown)
        lines.append(f"{name + ' [leaky]':<30}{acc}   (* reduction fitted on all patterns)")
    lines.append(f"mixed up at A = {record['at']} (both ways, summed over the folds):")
    for name, m in record["methods"].items():
        pairs = ", ".join(f"{a}/{b} {n}" for a, b, n in m["weak_pairs_at_4"][:6])
        lines.append(f"  {name:<28}{pairs}")
    return "\n".join(lines)


def _png(record: dict, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    a = record["A"]
    for i, (name, m) in enumerate(record["methods"].items()):
        color = f"C{i}"
        ax.plot(a, m["accuracy"], "o-", color=color, ms=3, label=f"{name} (in fold)")
        ax.plot(a, m["leaky_accuracy"], ":", color=color, lw=1, label=f"{name} (leaky)")
        ax.axhline(m["paper"], color=color, ls="--", lw=0.8)
    ax.axvline(record["at"], color="k", lw=0.8)
    ax.set(
        xlabel="PLS scores A",
        ylabel="5x2cv accuracy (%)",
        title="Methods 1 and 2 against A (dashed: the paper's figure at A = 4)",
    )
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return save_figure(fig, path)
