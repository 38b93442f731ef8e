"""Diagnosis and detection on drive cycles, severities and onsets that training never saw:
fitted on the default data set (Profiles 1 and 2, Delta = 0.1, onset 100 s), tested on
Profiles 3 and 4 (NEDC; SC03 + NYCC) with every sensor and parametric fault at Delta = 0.2
and every fault starting at 333 s (F13 at 0, as it must).

Usage: python benchmarks/unseen.py [--train runs/paper] [--test runs/unseen-benchmark]
       [--severity 0.2] [--onset 333] [--seed 1]
       python benchmarks/unseen.py --choose [--train runs/paper] [--proxy runs/unseen-proxy]
       [--derived runs/unseen-derived] [--augment runs/unseen-augment]

Makes the test data set first where ``--test`` holds none (`rbs matrix` with these
options, resumable), then prints every method's accuracy with what it confused, and every
fault's detection (patterns detected, mean and max delay) by eq. (26), by the CUSUM and by
either, each with the bus monitor's tests. Beside the methods, DMFD naming the fault active
the longest (its decision until now), and DMFD as it was before its tests were made to carry
over to other cycles (signed coupling from the start of the run, bias tests counted where a
bias cannot show, counter tests failing once; the fault active the longest). Then the
methods again, fitted on ``--train`` and ``--augment``: the two drive cycles derived from
Profiles 1 and 2 below, made at the training's severity and onsets (Delta = 0.1, the faults'
own onsets) with seed 3, so that the fit sees four ways of driving, all of them from
Profiles 1 and 2.

``--choose`` is what DMFD's test options and its decision were chosen on, without Profiles
3 and 4, in two ways:
- Profiles 1 and 2 made again at this severity and onset with seed 2 (``--proxy``); fitted on
  one profile of ``--train``, tested on the other profile of the proxy, both ways;
- drive cycles made from Profiles 1 and 2 alone (``--derived``): UDDS driven backwards in
  time, and HWFET then US06 at 0.6 of their speeds, each then standing still to 1400 s, at
  this severity and onset with seed 2; fitted on the whole of ``--train``.
Then, for the methods that reason on tests (and the signature), whether training on more
ways of driving carries over: each of those four tests fitted without and with a derived
cycle it is not tested on (``--augment``: 1->2 and 2->1 add the cycle derived from the
profile fitted on; the derived cycles' tests add the other derived cycle).
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from cosim.errors import RbsError
from cosim.files import atomic_write
from cosim.memory import keep_freed_memory
from diagnosis.dmfd import DMFDClassifier
from diagnosis.features import layout_of, pattern_matrix
from scenarios.cycles import Cycle, concatenate, load_cycle, write_csv
from scenarios.nominal import residual_thresholds
from scenarios.scenario import load_scenario
from studies.dataset import load_dataset, read_record
from studies.matrix import plan, run_matrix
from studies.matrix_cli import worker_count
from studies.report import class_names, pick, transfer_study
from studies.scoring import score, summary, table

PROFILES = ("profile3", "profile4")
#: DMFD's tests before they were made to carry over to other cycles, and its signature
#: before "any-cycle"
BEFORE = dict(coupling=True, signed=True, resolve=None, hold=False, signature="pooled")
POOLED = dict(signature="pooled")
CANDIDATES = {
    "DMFD": {},
    "DMFD, the fault active the longest": dict(decision="longest") | POOLED,
    "DMFD, signed, without resolve or hold": dict(signed=True, resolve=None, hold=False),
    "DMFD, without resolve": dict(resolve=None),
    "DMFD, without hold": dict(hold=False),
    "DMFD, before": BEFORE | dict(decision="longest"),
    "DMFD, signature pooled (until now)": POOLED,
}


DATA_SETS = (  # option, default, what it holds
    ("--train", "runs/paper", "fitted on"),
    ("--test", "runs/unseen-benchmark", "Profiles 3 and 4 at these options, made if missing"),
    ("--proxy", "runs/unseen-proxy", "--choose: Profiles 1 and 2 at these options, seed 2"),
    ("--derived", "runs/unseen-derived", "--choose: the derived cycles at these options, seed 2"),
    ("--augment", "runs/unseen-augment", "the derived cycles at the training's options, seed 3"),
)
AUGMENTED = ("DMFD", "D-matrix (real-valued, Euclidean)", "D-matrix (Euclidean)", "Signature + SVM")


def made(out: Path, profiles, seed: int, severity: float | None, onset: float | None):
    """The data set of ``profiles`` at these options in ``out``, made or finished first; one
    of other options there is refused (by `run_matrix`), not read."""
    p = plan(profiles, severity=severity, onset=onset, seed=seed)
    record = read_record(out)
    if record is None or not record.get("complete"):
        print(f"making {out}: {len(p.cases)} runs, {p.patterns} patterns")
    run_matrix(out, p, worker_count(None), report=print)
    return load_dataset(out)


def confused(truth, predicted) -> Counter:
    """How often each class was taken for which, "F4->F2"."""
    pairs = zip(class_names(truth), class_names(predicted), strict=True)
    return Counter(f"{u}->{v}" for u, v in pairs if u != v)


def derived_scenarios(folder: Path) -> list[Path]:
    """Scenario files of the two drive cycles made from Profiles 1 and 2 alone (their CSVs
    beside them in ``folder``): UDDS backwards in time, HWFET + US06 at 0.6 of its speeds."""
    udds = load_cycle("udds")
    highway = concatenate("hwfet-us06", [load_cycle("hwfet"), load_cycle("us06")])
    cycles = [
        Cycle("udds-reversed", udds.time[-1] - udds.time[::-1], udds.values[::-1]),
        Cycle("hwfet-us06-slow", highway.time, 0.6 * highway.values),
    ]
    paths = []
    for c in cycles:
        write_csv(c, folder / f"{c.name}.csv")
        text = f'name = "{c.name}"\ncycle = "{c.name}.csv"\nduration = 1400.0\ndt = 0.01\n'
        with atomic_write(folder / f"{c.name}.toml", encoding="utf-8") as f:
            f.write(f"# made by benchmarks/unseen.py from Profile 1 or 2's cycles\n{text}")
        paths.append(folder / f"{c.name}.toml")
    return paths


def derived_profiles(args) -> list[str]:
    """The derived cycles' scenario files (written beside ``--derived``), as profiles."""
    folder = args.derived.with_name(args.derived.name + "-cycles")
    return [str(p) for p in derived_scenarios(folder)]


def augmentation(args, profiles: list[str]):
    """The derived cycles at the training's options (``--augment``), made first if missing."""
    return made(args.augment, profiles, 3, None, None)


def rows(ds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A data set's pattern rows, labels and profiles."""
    return pattern_matrix(ds), ds.label.astype(int), ds.profile


def choose(args) -> None:
    train = load_dataset(args.train)
    proxy = made(args.proxy, ("profile1", "profile2"), 2, args.severity, args.onset)
    profiles = derived_profiles(args)
    derived = made(args.derived, profiles, 2, args.severity, args.onset)
    sets = {
        k: rows(d)
        for k, d in dict(
            train=train, proxy=proxy, derived=derived, augment=augmentation(args, profiles)
        ).items()
    }
    (P, y, _), (Pt, yt, _), (Pd, yd, _) = sets["train"], sets["proxy"], sets["derived"]
    print(f"{'DMFD':<38} {'1->2':>8} {'2->1':>8} {'derived':>8}   most confused")
    for name, options in CANDIDATES.items():
        accs, wrong = [], Counter()
        for a, b in ((0, 1), (1, 0)):
            fit, test = train.profile == a, proxy.profile == b
            model = DMFDClassifier(layout_of(proxy), **options).fit(P[fit], y[fit])
            p = model.predict(Pt[test])
            accs.append(100 * np.mean(p == yt[test]))
            wrong += confused(yt[test], p)
        p = DMFDClassifier(layout_of(derived), **options).fit(P, y).predict(Pd)
        accs.append(100 * np.mean(p == yd))
        wrong += confused(yd, p)
        top = ", ".join(f"{k} {n}" for k, n in wrong.most_common(4))
        print(f"{name:<38} " + " ".join(f"{a:6.1f} %" for a in accs) + f"   ({top})")
    choose_augmented(sets, layout_of(train))


def choose_augmented(sets: dict, layout) -> None:
    """Each method fitted without, then with, a derived cycle it is not tested on (``sets``:
    the `rows` of train, proxy, derived and augment)."""

    def part(name, profile=None):
        P, y, profiles = sets[name]
        keep = np.ones(len(y), bool) if profile is None else profiles == profile
        return P[keep], y[keep]

    tests = {  # name: (fitted on, added by --augment, tested on)
        "1->2": (part("train", 0), part("augment", 0), part("proxy", 1)),
        "2->1": (part("train", 1), part("augment", 1), part("proxy", 0)),
        "B": (part("train"), part("augment", 0), part("derived", 1)),
        "A": (part("train"), part("augment", 1), part("derived", 0)),
    }
    print(
        "\nfitted without -> with the derived cycle it is not tested on (--augment); "
        "A: UDDS backwards, B: HWFET + US06 at 0.6"
    )
    print(f"{'method':<36} " + " ".join(f"{t:>15}" for t in tests) + f" {'mean':>15}")
    for name in AUGMENTED:
        accs = []
        for base, extra, (Pt, yt) in tests.values():
            for fit in (
                base,
                (np.vstack([base[0], extra[0]]), np.concatenate([base[1], extra[1]])),
            ):
                model = pick([name], layout)[name].fit(*fit)
                accs.append(100 * np.mean(model.predict(Pt) == yt))
        pairs = [
            *zip(accs[0::2], accs[1::2], strict=True),
            (np.mean(accs[0::2]), np.mean(accs[1::2])),
        ]
        print(f"{name:<36} " + " ".join(f"{a:5.1f} -> {b:5.1f}" for a, b in pairs))


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    for flag, default, what in DATA_SETS:
        ap.add_argument(
            flag, type=Path, default=Path(default), help=f"{what} (default: %(default)s)"
        )
    ap.add_argument("--choose", action="store_true", help="the choice on Profiles 1 and 2 alone")
    ap.add_argument("--severity", type=float, default=0.2, help="(default: %(default)s)")
    ap.add_argument("--onset", type=float, default=333.0, help="s (default: %(default)s)")
    ap.add_argument("--seed", type=int, default=1, help="of --test (default: %(default)s)")
    args = ap.parse_args()
    keep_freed_memory()  # as the rbs commands do: arrays reused, here and in the workers
    if args.choose:
        choose(args)
        return
    test = made(args.test, PROFILES, args.seed, args.severity, args.onset)
    train = load_dataset(args.train)
    text, _ = transfer_study([train], test, args.test / "diagnosis")
    print(text)
    augment = augmentation(args, derived_profiles(args))
    text, _ = transfer_study([train, augment], test, args.test / "diagnosis-augmented")
    print(text)
    P, y = pattern_matrix(train), train.label.astype(int)
    for name in (
        "DMFD, the fault active the longest",
        "DMFD, before",
        "DMFD, signature pooled (until now)",
    ):
        model = DMFDClassifier(layout_of(test), **CANDIDATES[name]).fit(P, y)
        acc = 100 * np.mean(model.predict(pattern_matrix(test)) == test.label)
        print(f"{name:<36}{acc:>8.1f} %")
    thresholds = {name: residual_thresholds(load_scenario(name)) for name in PROFILES}
    print(table(summary(score(test, thresholds, worker_count(None)))))


if __name__ == "__main__":
    try:
        main()
    except RbsError as exc:  # one line, as the rbs commands say it
        sys.exit(f"benchmarks/unseen.py: error: {exc}")
