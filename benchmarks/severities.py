"""Diagnosis at severities training never saw: every method fitted on the default data set
(Profiles 1 and 2, Delta = 0.1, onset 100 s) and tested on Profiles 3 and 4 (NEDC; SC03 +
NYCC) with every sensor and parametric fault at each severity, every fault starting at 333 s
(F13 at 0, as it must). Each test set is ``runs/unseen-<severity>``, made first where missing
(`rbs matrix`, resumable).

Usage: python benchmarks/severities.py [--severities 0.05 0.1 0.2] [--train runs/paper]
       [--onset 333] [--seed 1] [--record docs/figures/severity.json]
       python benchmarks/severities.py --choose [--severities 0.05 0.2]

For each severity it prints every method's accuracy with what it confused, and the severity
each test pattern is estimated at, as the best method names its fault (`diagnosis.severity`),
with its mean absolute error per fault against the run's ledger; each test set's
``diagnosis/`` folder gets ``transfer.json`` and ``severity.csv``. Then one table of accuracy
against severity, written to ``--record`` (the documentation draws its plot from it) with a
PNG beside it.

``--choose`` is the same on what may be chosen on: Profiles 1 and 2 made again at each
severity (``runs/proxy-<severity>``, seed 2, onset 333 s), each method fitted on one profile
of ``--train`` and tested on the other profile of the proxy, both ways; nothing there
looks at Profiles 3 and 4.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from dmfd_options import EPOCHS_ALONE, RELATIVE, RUN_LONG
from unseen import confused, made

from cosim.errors import RbsError
from cosim.files import atomic_write
from cosim.memory import keep_freed_memory
from diagnosis.dmfd import DMFDClassifier
from diagnosis.features import layout_of, pattern_matrix
from studies.dataset import load_dataset
from studies.figures import severity_png
from studies.report import pick, severity_study, transfer_study

TEST, PROXY = ("profile3", "profile4"), ("profile1", "profile2")
#: DMFD as it was before its bias tests were tested over windows of epochs too, and before
#: that (run-long coupling tests, relative bias), beside the default
UNTIL_NOW = "DMFD, each epoch's bias alone (until now)"
BEFORE = "DMFD, run-long coupling, relative bias (before)"


def until_now(layout) -> dict[str, DMFDClassifier]:
    return {
        UNTIL_NOW: DMFDClassifier(layout, **EPOCHS_ALONE),
        BEFORE: DMFDClassifier(layout, **RUN_LONG, **RELATIVE),
    }


def test_sets(args) -> None:
    train = load_dataset(args.train)
    accuracy: dict[str, dict[str, float]] = {}
    sizes = {}
    P, y, until = pattern_matrix(train), train.label.astype(int), until_now(layout_of(train))
    for s in args.severities:
        test = made(Path(f"runs/unseen-{s:g}"), TEST, args.seed, s, args.onset)
        text, record = transfer_study([train], test, test.path / "diagnosis")
        print(f"\nDelta = {s:g}, Profiles 3 and 4, onset {args.onset:g} s:\n{text}")
        Pt = pattern_matrix(test)
        for name, model in until.items():
            named = model.fit(P, y).predict(Pt)
            record[name] = {"accuracy": round(100 * float(np.mean(named == test.label)), 2)}
            wrong = ", ".join(k for k, _ in confused(test.label.astype(int), named).most_common(6))
            print(f"{name}: {record[name]['accuracy']:.1f} %   {wrong}")
        for method, r in record.items():
            if "accuracy" in r:
                accuracy.setdefault(method, {})[f"{s:g}"] = r["accuracy"]
        sizes[f"{s:g}"] = record["severity"]
    table(accuracy, args.severities)
    args.record.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(args.record) as f:
        json.dump(
            {
                "trained_on": str(args.train),
                "onset": args.onset,
                "seed": args.seed,
                "accuracy": accuracy,
                "severity": sizes,
            },
            f,
            indent=1,
        )
    png = severity_png(
        accuracy,
        "fitted on Profiles 1 + 2 at 0.1; tested on Profiles 3 + 4",
        args.record.with_suffix(".png"),
    )
    print(f"wrote {args.record}, {png}")


def table(accuracy: dict[str, dict[str, float]], severities) -> None:
    head = "".join(f"{'Delta = ' + format(s, 'g'):>14}" for s in severities)
    width = max(map(len, [*accuracy, "method"])) + 2
    print(f"\n{'method':<{width}}{head}")
    for method, points in accuracy.items():
        print(
            f"{method:<{width}}"
            + "".join(f"{points.get(f'{s:g}', np.nan):>12.1f} %" for s in severities)
        )


def choose(args) -> None:
    train = load_dataset(args.train)
    P, y = pattern_matrix(train), train.label.astype(int)
    accuracy: dict[str, dict[str, float]] = {}
    for s in args.severities:
        proxy = made(Path(f"runs/proxy-{s:g}"), PROXY, 2, s, args.onset)
        Pt, yt = pattern_matrix(proxy), proxy.label.astype(int)
        print(
            f"\nDelta = {s:g}, Profiles 1 and 2 again (seed 2), onset {args.onset:g} s: 1->2, 2->1"
        )
        best = None
        for name, model in (pick(None, layout_of(train)) | until_now(layout_of(train))).items():
            accs, named = [], np.zeros(len(yt), int)
            for a, b in ((0, 1), (1, 0)):
                fit, test = train.profile == a, proxy.profile == b
                named[test] = model.fit(P[fit], y[fit]).predict(Pt[test])
                accs.append(100 * np.mean(named[test] == yt[test]))
            wrong = [k for k, _ in confused(yt, named).most_common(8)]
            accuracy.setdefault(name, {})[f"{s:g}"] = float(np.mean(accs))
            if best is None or np.mean(accs) > best[0]:
                best = (float(np.mean(accs)), name, named)
            print(f"{name:<36}{accs[0]:6.1f} %{accs[1]:6.1f} %   {', '.join(wrong[:8])}")
        _, name, named = best
        fit = (P, y, train.severity())
        text, _ = severity_study(fit, proxy, Pt, proxy.severity(), named, proxy.path / "diagnosis")
        print(f"the severity of each pattern, as {name} names its fault:\n{text}")
    table(accuracy, args.severities)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--severities",
        type=float,
        nargs="+",
        default=[0.05, 0.1, 0.2],
        help="of every sensor and parametric fault (default: %(default)s)",
    )
    ap.add_argument("--train", type=Path, default=Path("runs/paper"), help="(default: %(default)s)")
    ap.add_argument("--onset", type=float, default=333.0, help="s (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=1, help="of the test sets (default: %(default)s)")
    ap.add_argument(
        "--record",
        type=Path,
        default=Path("docs/figures/severity.json"),
        help="the figures, for the documentation's plot (default: %(default)s)",
    )
    ap.add_argument("--choose", action="store_true", help="on Profiles 1 and 2 alone")
    args = ap.parse_args()
    if any(s <= -1 or s == 0 for s in args.severities):
        ap.error(f"--severities: each must be above -1 and not 0, got {args.severities}")
    keep_freed_memory()  # as the rbs commands do: arrays reused, here and in the workers
    (choose if args.choose else test_sets)(args)


if __name__ == "__main__":
    try:
        main()
    except RbsError as exc:  # one line, as the rbs commands say it
        sys.exit(f"benchmarks/severities.py: error: {exc}")
