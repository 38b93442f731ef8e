"""Diagnosis and detection on drive cycles, severities and onsets that training never saw:
fitted on the default data set (Profiles 1 and 2, Delta = 0.1, onset 100 s), tested on
Profiles 3 and 4 (NEDC; SC03 + NYCC) with every sensor and parametric fault at Delta = 0.2
and every fault starting at 333 s (F13 at 0, as it must).

Usage: python benchmarks/unseen.py [--train runs/paper] [--test runs/unseen-benchmark]
       [--severity 0.2] [--onset 333] [--seed 1]

Makes the test data set first where ``--test`` holds none (`rbs matrix` with these
options, resumable), then prints every method's accuracy with what it confused, and every
fault's detection (patterns detected, mean and max delay) by eq. (26), by the CUSUM and by
either, each with the bus monitor's tests. Beside the methods, one candidate: DMFD with its
coupling tests given each residual's relative bias (`diagnosis.outcomes.coupling_given_bias`).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

from diagnosis.dmfd import DMFDClassifier
from diagnosis.features import layout_of, pattern_matrix
from scenarios.nominal import residual_thresholds
from scenarios.scenario import load_scenario
from studies.dataset import load_dataset, read_record
from studies.matrix import plan, run_matrix
from studies.report import transfer_study
from studies.scoring import score, summary, table

PROFILES = ("profile3", "profile4")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", type=Path, default=Path("runs/paper"))
    ap.add_argument("--test", type=Path, default=Path("runs/unseen-benchmark"))
    ap.add_argument("--severity", type=float, default=0.2)
    ap.add_argument("--onset", type=float, default=333.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    record = read_record(args.test)
    if record is None or not record.get("complete"):
        p = plan(PROFILES, severity=args.severity, onset=args.onset, seed=args.seed)
        print(f"making {args.test}: {len(p.cases)} runs, {p.patterns} patterns")
        run_matrix(args.test, p, os.cpu_count() or 1, report=print)
    train, test = load_dataset(args.train), load_dataset(args.test)
    text, _ = transfer_study([train], test, args.test / "diagnosis")
    print(text)
    # a candidate beside the methods: DMFD with the coupling tests given each residual's bias
    P, y = pattern_matrix(train), train.label.astype(int)
    model = DMFDClassifier(layout_of(test), coupling="given-bias").fit(P, y)
    acc = 100 * np.mean(model.predict(pattern_matrix(test)) == test.label)
    print(f"{'DMFD (coupling given the bias)':<36}{acc:>8.1f} %")
    thresholds = {name: residual_thresholds(load_scenario(name)) for name in PROFILES}
    print(table(summary(score(test, thresholds))))


if __name__ == "__main__":
    main()
