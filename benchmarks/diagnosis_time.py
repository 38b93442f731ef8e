"""Where a pattern's diagnosis time goes, measured in one run on one half of a data set.

Usage: python benchmarks/diagnosis_time.py [DATASET (default: runs/paper)] [--repeat 3]

Fits every method of `diagnosis.evaluation.methods` on one half of the data set (the first
5x2cv fold) and times, per test pattern and as the best of ``--repeat`` runs: the whole
prediction from the pattern rows, the classifier alone on its input (the paper's Table 4
figure), and the shared stages apart (the test statistics, the acceleration coupling by
epoch, run-long and over the detection's windows (DMFD's), DMFD's bias over windows of
epochs, the windowed residuals, DMFD's inference at 30 and 100 subgradient steps and its
decision). Ratios are ours over the paper's.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from diagnosis import evaluation as ev
from diagnosis.coupling import coupling, coupling_given_bias, coupling_windowed
from diagnosis.features import Windowed, layout_of, pattern_matrix
from diagnosis.fhmm import needed, solve_many
from diagnosis.outcomes import EPOCH, bias_spread, bias_unresolved, bias_windowed, statistics
from diagnosis.residuals import DELTA
from studies.dataset import load_dataset


def best(repeat: int, f) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "dataset", nargs="?", default="runs/paper", help="a data set (default: %(default)s)"
    )
    ap.add_argument(
        "--repeat", type=int, default=3, help="the best of N passes (default: %(default)s)"
    )
    args = ap.parse_args()
    ds = load_dataset(args.dataset)
    layout = layout_of(ds)
    y = ds.label.astype(int)
    train, test = ev.splits(y)[0]
    P = pattern_matrix(ds)
    Pt = P[test]
    n = len(test)
    print(f"{args.dataset}: fitted on {len(train)} patterns, timed on {n}; ms a pattern")
    print(f"{'method':36s} {'from rows':>10s} {'classifier':>11s} {'paper':>8s} {'ratio':>7s}")
    fitted = {}
    for name, proto in ev.methods(layout).items():
        model = fitted[name] = proto.fit(P[train], y[train])
        runs = [ev.timed_predict(model, Pt)[1:] for _ in range(args.repeat)]
        whole, alone = min(r[0] for r in runs), min(r[1] for r in runs)
        paper = ev.PAPER.get(name, (None, None, None))[2]
        ratio = f"{alone / paper:7.2f}" if paper else "      -"
        paper_ms = f"{paper * 1e3:8.3f}" if paper else "       -"
        print(f"{name:36s} {whole * 1e3:10.3f} {alone * 1e3:11.3f} {paper_ms} {ratio}")
    print("stages:")
    stages = {
        "test statistics (50 s epochs)": lambda: statistics(Pt, layout, EPOCH),
        "acceleration coupling by epoch": lambda: coupling(Pt, layout, EPOCH),
        "the same given the bias": lambda: coupling_given_bias(Pt, layout, EPOCH),
        "the same over the detection's windows (DMFD's)": lambda: coupling_windowed(
            Pt, layout, EPOCH
        ),
        "bias tests' blind epochs (DMFD's)": lambda: bias_unresolved(Pt, layout, EPOCH, DELTA),
        "windowed residuals (10 s)": lambda: Windowed(layout=layout).fit(Pt).transform(Pt),
    }
    dmfd = fitted["DMFD"]
    windows, (_, spread) = tuple(dmfd.bias_windows), bias_spread(Pt, layout, EPOCH)
    z = dmfd.tests_.statistics(Pt)[0][:, : spread.shape[1]]
    stages[f"bias over windows of {windows} epochs (DMFD's)"] = lambda: bias_windowed(
        z, spread, windows
    )
    outcomes = dmfd.tests_.outcomes(Pt)
    for steps in (30, 100):
        stages[f"DMFD inference, {steps} steps"] = lambda s=steps: solve_many(
            dmfd.model_, outcomes, s
        )
    x = np.stack([sol.x for sol in solve_many(dmfd.model_, outcomes, dmfd.subgradient_steps)])
    stages["DMFD decision (the fault needed)"] = lambda: needed(dmfd.model_, outcomes, x)
    for name, f in stages.items():
        print(f"  {name:34s} {best(args.repeat, f) / n * 1e3:10.3f}")
    print(
        f"  DMFD: {outcomes.shape[1]} tests x {outcomes.shape[2]} epochs, "
        f"{(outcomes == 1).sum() / n:.0f} failed outcomes a pattern"
    )


if __name__ == "__main__":
    main()
