"""DMFD's test options across severities, on what may be chosen on (Profiles 1 and 2 and the
cycles derived from them), then in Table 4's folds: the comparison behind its defaults.

Usage: python benchmarks/dmfd_options.py [--train runs/paper] [--severities 0.05 0.1 0.2]
                                         [--onset 333] [--no-table4]

For each candidate (`CANDIDATES`, and `SCALED`: DMFD fitted with copies of some faults'
training patterns at other severities, made by scaling what a case's noise copies share)
and each severity it prints the share of patterns named right on Profiles 1 and 2 made again
at that severity (``runs/proxy-<severity>``, seed 2), fitted on one profile of ``--train``
and tested on the other, both ways; and on the two drive cycles derived from them
(``runs/derived-<severity>``, `benchmarks/unseen.py`), fitted on the whole of ``--train``;
each set made first where missing. Then each candidate's 5x2cv
on ``--train`` (Table 4's folds, seed 0): a default may change only where that stays at
Table 4's figure. Nothing here looks at Profiles 3 and 4.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from unseen import confused, derived_scenarios, made

from cosim.errors import RbsError
from cosim.memory import keep_freed_memory
from diagnosis import evaluation as ev
from diagnosis.dmfd import DMFDClassifier
from diagnosis.features import RESIDUALS, blocks, layout_of, pattern_matrix, rows
from diagnosis.features import cycles as drive_cycles
from studies.dataset import load_dataset
from studies.matrix_cli import worker_count
from studies.report import class_names

EPOCHS_ALONE = dict(bias_windows=())  # each epoch's bias tests alone, until this release
#: the bias and coupling tests of the release before
RELATIVE = EPOCHS_ALONE | dict(bias="relative", margin=0.25)
RUN_LONG = dict(coupling="given-bias")
CANDIDATES = {
    "DMFD (the default)": {},
    "no windowed bias tests (until this release)": EPOCHS_ALONE,
    "windowed bias, window margin 0": dict(window_margin=0.0),
    "windowed bias, window margin 0.25": dict(window_margin=0.25),
    "windowed bias, window margin 1": dict(window_margin=1.0),
    "windowed bias over 2 to 32 epochs": dict(bias_windows=(2, 4, 8, 16, 32)),
    "windowed bias over 2 to 8 epochs": dict(bias_windows=(2, 4, 8)),
    "margin 0.1": dict(margin=0.1),
    "no windowed bias, margin 0.1": EPOCHS_ALONE | dict(margin=0.1),
    "epochs of 100 s": dict(epoch=100.0),
    "relative bias, margin 0.25": RELATIVE,
    "run-long coupling": RUN_LONG,
    "run-long coupling, relative bias, margin 0.25 (two releases ago)": RUN_LONG | RELATIVE,
}
SENSORS = (2, 3, 4, 5, 6, 7)
#: fitted on the training patterns and scaled copies of some faults' patterns (`scaled`):
#: name -> (DMFD's options, the faults copied, the scales)
SCALED = {
    "copies at 1/2, sensor faults": ({}, SENSORS, (0.5,)),
    "copies at 1/2 and 3/4, sensors": ({}, SENSORS, (0.5, 0.75)),
    "copies at 1/2, sensor + parametric": ({}, (*SENSORS, 8, 13, 14), (0.5,)),
    "copies at 1/2 and 2, the same": ({}, (*SENSORS, 8, 13, 14), (0.5, 2.0)),
}


def scaled(P, y, layout, faults, scales) -> tuple[np.ndarray, np.ndarray]:
    """The patterns and, for each of ``faults`` on each drive cycle, copies of its patterns
    at each of ``scales``: each copy keeps its own noise, and what the copies of the case
    share (their mean residual, the fault's effect and a sixth of the noise) is scaled."""
    cycle = drive_cycles(P, layout)
    out, labels = [P], [y]
    for c in np.unique(cycle):
        for f in faults:
            case = (cycle == c) & (y == f)
            if not case.any():
                continue
            parts = blocks(P[case], layout)
            residuals = parts[RESIDUALS]
            shared = residuals.mean(axis=0)
            for s in scales:
                out.append(rows(parts | {RESIDUALS: residuals - (1 - s) * shared}, layout))
                labels.append(y[case])
    return np.vstack(out), np.concatenate(labels)


class Scaled(ClassifierMixin, BaseEstimator):
    """DMFD fitted with `scaled` copies of the training patterns."""

    def __init__(self, layout=None, options=None, faults=(), scales=()):
        self.layout = layout
        self.options = options
        self.faults = faults
        self.scales = scales

    def fit(self, P, y):
        P, y = scaled(P, y, self.layout, self.faults, self.scales)
        self.model_ = DMFDClassifier(self.layout, **(self.options or {})).fit(P, y)
        return self

    def predict(self, P):
        return self.model_.predict(P)


def test_sets(args) -> dict[float, tuple]:
    """Each severity's proxy and derived data sets, with their pattern rows and labels."""
    profiles = [str(p) for p in derived_scenarios(Path("runs/derived-cycles"))]
    out = {}
    for s in args.severities:
        proxy = made(Path(f"runs/proxy-{s:g}"), ("profile1", "profile2"), 2, s, args.onset)
        derived = made(Path(f"runs/derived-{s:g}"), profiles, 2, s, args.onset)
        out[s] = tuple((d, pattern_matrix(d), d.label.astype(int)) for d in (proxy, derived))
    return out


def model(name: str, layout):
    """The candidate ``name`` (of `CANDIDATES` or `SCALED`), not fitted."""
    if name in SCALED:
        return Scaled(layout, *SCALED[name])
    return DMFDClassifier(layout, **CANDIDATES[name])


def scores(name: str, train, P, y, sets) -> tuple[list[float], Counter]:
    """Accuracy (%) on the proxy (both ways together) and the derived cycles at each
    severity, and what was taken for what."""
    row, wrong = [], Counter()
    for (proxy, Pt, yt), (_, Pd, yd) in sets.values():
        named = np.zeros(len(yt), int)
        for a, b in ((0, 1), (1, 0)):
            fit, test = train.profile == a, proxy.profile == b
            named[test] = model(name, layout_of(train)).fit(P[fit], y[fit]).predict(Pt[test])
        p = model(name, layout_of(train)).fit(P, y).predict(Pd)
        row += [100 * np.mean(named == yt), 100 * np.mean(p == yd)]
        wrong += confused(yt, named) + confused(yd, p)
    return row, wrong


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--train", type=Path, default=Path("runs/paper"), help="(default: %(default)s)")
    ap.add_argument(
        "--severities",
        type=float,
        nargs="+",
        default=[0.05, 0.1, 0.2],
        help="(default: %(default)s)",
    )
    ap.add_argument("--onset", type=float, default=333.0, help="s (default: %(default)s)")
    ap.add_argument("--no-table4", action="store_true", help="leave out the 5x2cv")
    args = ap.parse_args()
    keep_freed_memory()
    try:
        train = load_dataset(args.train)
        sets = test_sets(args)
    except RbsError as exc:
        sys.exit(f"dmfd_options: {exc}")
    P, y = pattern_matrix(train), train.label.astype(int)
    head = "".join(f"{f'proxy {s:g}':>12}{f'derived {s:g}':>14}" for s in args.severities)
    print(f"{'DMFD':<36}{head}{'mean':>8}   most confused")
    for name in [*CANDIDATES, *SCALED]:
        row, wrong = scores(name, train, P, y, sets)
        cells = "".join(
            f"{a:>10.1f} %{b:>12.1f} %" for a, b in zip(row[::2], row[1::2], strict=True)
        )
        top = ", ".join(f"{k} {n}" for k, n in wrong.most_common(4))
        print(f"{name:<36}{cells}{np.mean(row):>6.1f} %   ({top})", flush=True)
    if args.no_table4:
        return
    models = {n: model(n, layout_of(train)) for n in [*CANDIDATES, *SCALED]}
    classes = np.unique(y)
    names = class_names(classes)
    found = ev.cross_validate(P, y, models, ev.splits(y, 0), classes, None, worker_count(None))
    print(f"\n5x2cv on {args.train} (Table 4's folds):")
    for name, r in found.items():
        c = r.confusion
        off = [
            f"{names[i]}->{names[j]} {c[i, j]}"
            for i, j in zip(*np.nonzero(c), strict=True)
            if i != j
        ]
        print(f"  {name:<36}{100 * np.mean(r.accuracy):6.1f} %   {', '.join(off)}")


if __name__ == "__main__":
    main()
