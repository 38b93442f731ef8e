"""Diagnosis studies on data sets, written as a report: Table 4 by 5x2 cross-validation, and
training on some data sets and testing on others (unseen drive cycles, other severities)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from cosim.errors import ConfigError
from cosim.files import atomic_write
from diagnosis import evaluation as ev
from diagnosis.features import layout_of, pattern_matrix
from studies.dataset import Dataset
from studies.figures import confusion_png
from studies.plsreport import a_curve_study, inputs

NOTE = (
    "Ours: 5x2 cross-validation, stratified by class, the same ten folds for every method; "
    "every threshold, scaler, PLS weight, D-matrix and DMFD probability fitted on the training "
    "half only. As in the paper, the noise copies of one run are split between the halves. "
    "Test time a pattern: from the pattern's residual rows to its class, each method alone, "
    "in the first replication's two folds (every pattern tested once; the paper's figure "
    "for methods 1-2 is likely the classifier alone: see 'classifier only'). SVM gamma = "
    f"{ev.GAMMA} (the paper's sigma read as libsvm's gamma)."
)


#: Patterns of each class a 5x2cv needs: two halves, each holding three for the inner CV.
FEWEST = 6


def pick(names: Sequence[str] | None, layout) -> dict[str, object]:
    """The methods by name: the testbed's (`diagnosis.evaluation.methods`), and your own as
    ``FILE.py:NAME`` or ``package.module:NAME`` (`own`)."""
    found = ev.methods(layout)
    if not names:
        return found
    unknown = [n for n in names if n not in found and ":" not in n]
    if unknown:
        raise ConfigError(f"--methods: unknown {unknown}; methods: {', '.join(found)}")
    return {n: found[n] if n in found else own(n, layout) for n in names}


def own(spec: str, layout):
    """A method of your own, ``FILE.py:NAME`` or ``package.module:NAME``: NAME is a
    scikit-learn estimator over pattern rows, or a function of the data set's ``layout``
    (what each block of a pattern row is) that returns one."""
    import importlib
    import importlib.util

    from sklearn.base import clone

    where, _, name = spec.rpartition(":")
    try:
        if where.endswith(".py"):
            if not Path(where).is_file():
                raise ConfigError(f"--methods {spec}: no such file {where}")
            loader = importlib.util.spec_from_file_location(f"rbs_method_{Path(where).stem}", where)
            module = importlib.util.module_from_spec(loader)  # type: ignore[arg-type]
            loader.loader.exec_module(module)  # type: ignore[union-attr]
        else:
            module = importlib.import_module(where)
    except ImportError as exc:
        raise ConfigError(f"--methods {spec}: cannot import {where}: {exc}") from None
    found = getattr(module, name, None)
    if found is None:
        raise ConfigError(f"--methods {spec}: {where} has no '{name}'")
    estimator = hasattr(found, "fit") and not isinstance(found, type)
    made = found if estimator or not callable(found) else found(layout)
    if not (hasattr(made, "fit") and hasattr(made, "predict")):
        raise ConfigError(f"--methods {spec}: not a scikit-learn estimator (fit, predict)")
    return clone(made)


def confusions(results: dict[str, ev.Result], labels: list[str], out: Path) -> None:
    """A confusion-matrix PNG a method in ``out``, summed over the folds."""
    out.mkdir(parents=True, exist_ok=True)
    for n, r in results.items():
        slug = n.lower().replace(" + ", "-").replace(" ", "-").replace("(", "").replace(")", "")
        confusion_png(
            r.confusion, labels, f"{n}: 5x2cv, summed over the folds", out / f"confusion-{slug}.png"
        )


def class_names(labels) -> list[str]:
    return ["nominal" if c == 0 else f"F{c}" for c in labels]


def table4_study(
    ds: Dataset,
    out: Path,
    names: Sequence[str] | None = None,
    seed: int = 0,
    progress: Callable[[str, int], None] | None = None,
    curve: bool = True,
    workers: int = 1,
) -> tuple[str, dict]:
    """5x2cv of the methods on a data set: Table 4, the paired tests, confusion PNGs, JSON and
    Markdown in ``out``, and (``curve``) methods 1 and 2 against the number of PLS scores on
    the same folds (`studies.plsreport`), the folds on ``workers`` processes; returns the
    printed text and the record."""
    started = time.monotonic()
    y = ds.label.astype(int)
    classes, counts = np.unique(y, return_counts=True)
    if counts.min() < FEWEST:
        few = class_names([classes[np.argmin(counts)]])[0]
        raise ConfigError(
            f"{ds.path}: 5x2 cross-validation needs {FEWEST} patterns of each class at least "
            f"(half of them train, and the methods' own 3-fold search splits those); {few} has "
            f"{counts.min()}: make the data set with more --noise-copies"
        )
    P, layout = pattern_matrix(ds), layout_of(ds)
    candidates = pick(names, layout)
    folds = ev.splits(y, seed)
    made: list = []  # the analysis's inputs, made here while the folds run

    def prepare() -> None:
        made.append(inputs(P, y, layout))

    results = ev.cross_validate(
        P, y, candidates, folds, classes, progress, workers, meanwhile=prepare if curve else None
    )
    wall = time.monotonic() - started
    summaries = {n: r.summary() for n, r in results.items()}
    best = max(summaries, key=lambda n: summaries[n]["accuracy"])
    tests = {
        f"{best} vs {n}": ev.paired_tests(results[best], results[n]) for n in results if n != best
    }
    labels = class_names(classes)
    text = _text(summaries, tests, best)
    draw = lambda: confusions(results, labels, out)  # noqa: E731
    if curve:  # the confusions drawn while its folds run
        curve_text, _ = a_curve_study(
            P, y, folds, classes, labels, layout, out, workers, *made, draw
        )
        text += ["", curve_text, f"wrote {out / 'a_curve.png'}"]
    else:
        draw()
    record = _record(ds, labels, seed, summaries, tests, wall)
    with atomic_write(out / "table4.json") as f:
        json.dump(record, f, indent=1)
    with atomic_write(out / "table4.md") as f:
        f.write(ev.markdown(summaries, tests, NOTE))
    return "\n".join(text), record


def _text(summaries: dict, tests: dict, best: str) -> list[str]:
    text = [ev.table4(summaries), "", f"paired tests, the best ({best}) against each:"]
    for pair, t in tests.items():
        text.append(f"  {pair:<60} t = {t['t']} (p {t['p_t']}), F = {t['f']} (p {t['p_f']})")
    return text


def _record(ds: Dataset, labels, seed: int, summaries: dict, tests: dict, wall: float) -> dict:
    return {
        "patterns": len(ds),
        "classes": labels,
        "seed": seed,
        "methods": summaries,
        "paired_tests": tests,
        "paper": {
            n: dict(zip(("accuracy", "std", "test_time"), v, strict=True))
            for n, v in ev.PAPER.items()
        },
        "wall_time": round(wall, 1),
    }


def transfer_study(
    train: Sequence[Dataset], test: Dataset, out: Path, names: Sequence[str] | None = None
) -> tuple[str, dict]:
    """Fitted on every pattern of ``train``, tested on every pattern of ``test``."""
    if len({(d.X.shape[1:], d.rates.shape[1:]) for d in [*train, test]}) > 1:
        raise ConfigError(
            "the data sets hold patterns of different lengths; make them with the same --duration"
        )
    P = np.vstack([pattern_matrix(d) for d in train])
    y = np.concatenate([d.label for d in train]).astype(int)
    Pt, yt = pattern_matrix(test), test.label.astype(int)
    try:  # read first: a missing ledger is said before the methods are fitted
        truth = np.concatenate([d.severity() for d in train]), test.severity()
    except ConfigError as exc:
        truth = f"no severity estimate: {exc}"
    rows, record, fitted, named = [], {}, {}, {}
    for n, model in pick(names, layout_of(test)).items():
        fitted[n] = model.fit(P, y)
        start = time.perf_counter()
        named[n] = predicted = model.predict(Pt)
        elapsed = (time.perf_counter() - start) / len(Pt)
        acc = float(np.mean(predicted == yt))
        wrong = sorted(
            {
                f"{a}->{b}"
                for a, b in zip(class_names(yt), class_names(predicted), strict=True)
                if a != b
            }
        )
        record[n] = {"accuracy": round(acc * 100, 2), "test_time": elapsed, "confused": wrong}
        rows.append(f"{n:<36}{acc * 100:>8.1f} %   {', '.join(wrong[:8])}")
    multi = [len(f) > 1 for f in test.fault_sets()]
    if any(multi):
        dmfd = fitted.get("DMFD") or pick(["DMFD"], layout_of(test))["DMFD"].fit(P, y)
        record["DMFD, several faults"], line = several_faults(dmfd, test, Pt, multi)
        rows.append(line)
    best = max(named, key=lambda n: record[n]["accuracy"])
    if isinstance(truth, str):
        rows += ["", truth]
    else:
        sizes, record["severity"] = severity_study(
            (P, y, truth[0]), test, Pt, truth[1], named[best], out
        )
        rows += [
            "",
            f"the severity of each pattern, as the fault {best} names (wrote {out}):",
            sizes,
        ]
    out.mkdir(parents=True, exist_ok=True)
    with atomic_write(out / "transfer.json") as f:
        json.dump(
            {"train": [str(d.path) for d in train], "test": str(test.path), "methods": record},
            f,
            indent=1,
        )
    head = f"trained on {', '.join(str(d.path) for d in train)}; tested on {test.path}"
    return "\n".join([head, f"{'method':<36}{'accuracy':>10}   confused", *rows]), record


def severity_study(fit, test: Dataset, Pt, ledger, named, out: Path) -> tuple[str, dict]:
    """The estimated severity (`diagnosis.severity`), fitted on ``fit`` (pattern rows, classes,
    severities), of each of ``test``'s patterns (rows ``Pt``) as the fault it was ``named``,
    beside its ``ledger``'s, in ``out/severity.csv``; per fault, the mean estimate and the
    mean absolute error over the patterns named right."""
    from diagnosis.severity import SeverityEstimator

    estimate = SeverityEstimator(layout_of(test)).fit(*fit).predict(Pt, named)
    yt = test.label.astype(int)

    def cell(v):
        return "" if np.isnan(v) else f"{v:.5g}"

    lines = ["pattern,case,fault,named,severity,estimated"]
    faults, names = class_names(yt), class_names(named)
    for i in range(len(test)):
        case = test.cases[test.case[i]]
        lines.append(f"{i},{case},{faults[i]},{names[i]},{cell(ledger[i])},{cell(estimate[i])}")
    out.mkdir(parents=True, exist_ok=True)
    with atomic_write(out / "severity.csv") as f:
        f.write("\n".join(lines) + "\n")
    record, text = {}, [f"{'fault':<7}{'severity':>9}{'estimated':>11}{'MAE':>8}   named right"]
    for c in np.unique(yt[np.isfinite(ledger)]):
        right = (yt == c) & (named == c) & np.isfinite(estimate)
        if not right.any():
            continue
        mae = float(np.mean(np.abs(estimate[right] - ledger[right])))
        mean = float(np.mean(estimate[right]))
        name = class_names([c])[0]
        record[name] = {
            "severity": float(np.mean(ledger[right])),
            "estimated": round(mean, 4),
            "mae": round(mae, 4),
            "patterns": int(right.sum()),
        }
        text.append(
            f"{name:<7}{np.mean(ledger[right]):>9.3g}{mean:>11.3f}{mae:>8.3f}   "
            f"{right.sum()}/{(yt == c).sum()}"
        )
    return "\n".join(text), record


def several_faults(dmfd, test: Dataset, Pt, multi: list[bool]) -> tuple[dict, str]:
    """How often a fitted DMFD names all of the faults, and exactly them, of the patterns
    with several (``multi``)."""
    found = dmfd.predict_faults(Pt)
    truth = test.fault_sets()
    both = [t <= f for t, f, m in zip(truth, found, multi, strict=True) if m]
    exact = [t == f for t, f, m in zip(truth, found, multi, strict=True) if m]
    record = {
        "patterns": len(both),
        "all_named": round(100 * float(np.mean(both)), 2),
        "exactly": round(100 * float(np.mean(exact)), 2),
    }
    return record, (
        f"DMFD on the {len(both)} patterns with several faults: all of them named in "
        f"{100 * np.mean(both):.1f} %, exactly them in {100 * np.mean(exact):.1f} %"
    )
