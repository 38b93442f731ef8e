"""Diagnosis and detection on drive cycles, severities and onsets that training never saw:
fitted on the default data set (Profiles 1 and 2, Delta = 0.1, onset 100 s), tested on
Profiles 3 and 4 (NEDC; SC03 + NYCC) with every sensor and parametric fault at Delta = 0.2
and every fault starting at 333 s (F13 at 0, as it must).

Usage: python benchmarks/unseen.py [--train runs/paper] [--test runs/unseen-benchmark]
       [--severity 0.2] [--onset 333] [--seed 1]
       python benchmarks/unseen.py --choose [--train runs/paper] [--proxy runs/unseen-proxy]

Makes the test data set first where ``--test`` holds none (`rbs matrix` with these
options, resumable), then prints every method's accuracy with what it confused, and every
fault's detection (patterns detected, mean and max delay) by eq. (26), by the CUSUM and by
either, each with the bus monitor's tests. Beside the methods, DMFD as it was before its
tests were made to carry over to other cycles (signed coupling from the start of the run,
bias tests counted where a bias cannot show, counter tests failing once).

``--choose`` is what DMFD's test options were chosen on, without Profiles 3 and 4: Profiles
1 and 2 made again at this severity and onset with seed 2 (``--proxy``); fitted on one
profile of ``--train``, tested on the other profile of the proxy, both ways.
"""

from __future__ import annotations

import argparse
import os
from collections import Counter
from pathlib import Path

import numpy as np

from diagnosis.dmfd import DMFDClassifier
from diagnosis.features import layout_of, pattern_matrix
from scenarios.nominal import residual_thresholds
from scenarios.scenario import load_scenario
from studies.dataset import load_dataset, read_record
from studies.matrix import plan, run_matrix
from studies.report import class_names, transfer_study
from studies.scoring import score, summary, table

PROFILES = ("profile3", "profile4")
BEFORE = dict(coupling=True, signed=True, resolve=None, hold=False)  # DMFD's tests until now
CANDIDATES = {
    "DMFD": {},
    "DMFD, signed, without resolve or hold": dict(signed=True, resolve=None, hold=False),
    "DMFD, without resolve": dict(resolve=None),
    "DMFD, without hold": dict(hold=False),
    "DMFD, before": BEFORE,
}


def made(out: Path, profiles, args, seed: int):
    record = read_record(out)
    if record is None or not record.get("complete"):
        p = plan(profiles, severity=args.severity, onset=args.onset, seed=seed)
        print(f"making {out}: {len(p.cases)} runs, {p.patterns} patterns")
        run_matrix(out, p, os.cpu_count() or 1, report=print)
    return load_dataset(out)


def choose(args) -> None:
    train = load_dataset(args.train)
    proxy = made(args.proxy, ("profile1", "profile2"), args, seed=2)
    P, y = pattern_matrix(train), train.label.astype(int)
    Pt, yt = pattern_matrix(proxy), proxy.label.astype(int)
    for name, options in CANDIDATES.items():
        accs, wrong = [], Counter()
        for a, b in ((0, 1), (1, 0)):
            fit, test = train.profile == a, proxy.profile == b
            model = DMFDClassifier(layout_of(proxy), **options).fit(P[fit], y[fit])
            p = model.predict(Pt[test])
            accs.append(100 * np.mean(p == yt[test]))
            pairs = zip(class_names(yt[test]), class_names(p), strict=True)
            wrong.update(f"{u}->{v}" for u, v in pairs if u != v)
        top = ", ".join(f"{k} {n}" for k, n in wrong.most_common(5))
        print(f"{name:<38} 1->2 {accs[0]:5.1f} %  2->1 {accs[1]:5.1f} %  ({top})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--train", type=Path, default=Path("runs/paper"))
    ap.add_argument("--test", type=Path, default=Path("runs/unseen-benchmark"))
    ap.add_argument("--proxy", type=Path, default=Path("runs/unseen-proxy"))
    ap.add_argument("--choose", action="store_true", help="the choice on Profiles 1 and 2 alone")
    ap.add_argument("--severity", type=float, default=0.2)
    ap.add_argument("--onset", type=float, default=333.0)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    if args.choose:
        choose(args)
        return
    test = made(args.test, PROFILES, args, seed=args.seed)
    train = load_dataset(args.train)
    text, _ = transfer_study([train], test, args.test / "diagnosis")
    print(text)
    P, y = pattern_matrix(train), train.label.astype(int)
    model = DMFDClassifier(layout_of(test), **BEFORE).fit(P, y)
    acc = 100 * np.mean(model.predict(pattern_matrix(test)) == test.label)
    print(f"{'DMFD, before (signed, unheld, all)':<36}{acc:>8.1f} %")
    thresholds = {name: residual_thresholds(load_scenario(name)) for name in PROFILES}
    print(table(summary(score(test, thresholds))))


if __name__ == "__main__":
    main()
