"""Readings of the paper's pattern for methods 1 and 2, against the number of PLS scores:
which input to MPLS would reach the paper's accuracy with its four scores?

Usage: python benchmarks/pls_readings.py [DATASET] [--seed 100]

Every reading is a transform of each pattern on its own (nothing learned across patterns),
cross-validated as Table 4 is, in fold, on the 5x2cv splits of ``--seed`` (100 by default:
other splits than the report's, seed 0, so that choosing here does not tune to them). Prints
each reading's SVM and KNN accuracy at A = 1, 2, 4, 8 and 16 and the first A reaching the
paper's 95.7 / 94.7 %.
"""

from __future__ import annotations

import argparse

import numpy as np
from sklearn.pipeline import make_pipeline

from diagnosis import evaluation as ev
from diagnosis.features import (
    COUNTERS,
    RATES,
    REFERENCE,
    RESIDUALS,
    Select,
    Windowed,
    blocks,
    layout_of,
    pattern_matrix,
)
from diagnosis.plscurve import curves
from diagnosis.residuals import noise_scale
from studies.dataset import load_dataset
from studies.matrix_cli import worker_count


def _windows(series: np.ndarray, width: int) -> np.ndarray:
    n = series.shape[2] // width
    w = series[:, :, : n * width].reshape(len(series), series.shape[1], n, width)
    return w.mean(axis=3).reshape(len(series), -1)


def readings(P: np.ndarray, layout) -> dict[str, np.ndarray]:
    b = blocks(P, layout)
    r, ref = b[RESIDUALS], b[REFERENCE]
    z = r / noise_scale(ref, axis=2)
    bus = make_pipeline(
        Select(keep=(RATES, COUNTERS), layout=layout), Windowed(layout=ev.bus_layout(layout))
    ).fit_transform(P)
    return {
        "today: residual / noise scale, 10 s means": Windowed(layout=layout).fit_transform(P),
        "raw residuals, 10 s means": Windowed(normalise=False, layout=layout).fit_transform(P),
        "raw signals (reference + residual), 10 s": np.hstack([_windows(r + ref, 100), bus]),
        "squared residual / noise (eq. 26's S), 10 s": np.hstack([_windows(z * z, 100), bus]),
        "residual / noise scale, 50 s means": Windowed(50.0, layout=layout).fit_transform(P),
        "residual / noise scale, whole-run means": np.hstack([_windows(z, z.shape[2]), bus]),
        "residual / |reference| (relative), 10 s": np.hstack(
            [_windows(r / np.maximum(np.abs(ref), 1e-3 * np.abs(ref).max()), 100), bus]
        ),
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "dataset", nargs="?", default="runs/paper", help="a data set (default: %(default)s)"
    )
    ap.add_argument("--seed", type=int, default=100, help="of the folds (default: %(default)s)")
    args = ap.parse_args()
    ds = load_dataset(args.dataset)
    P, y = pattern_matrix(ds), ds.label.astype(int)
    classes = np.unique(y)
    found = curves(
        readings(P, layout_of(ds)),
        {"SVM": ev.svm(), "KNN": ev.knn()},
        y,
        ev.splits(y, args.seed),
        classes,
        workers=worker_count(None),
    )
    shown = (1, 2, 4, 8, 16)
    print(f"{'reading + classifier':<60}" + "".join(f"{'A=' + str(a):>7}" for a in shown))
    for name, c in found.items():
        paper = 95.7 if name.endswith("SVM") else 94.7
        reach = c.first_reaching(paper)
        acc = "".join(f"{c.mean()[a - 1]:>7.1f}" for a in shown)
        print(f"{name:<60}{acc}   paper's at A = {reach}")


if __name__ == "__main__":
    main()
