"""The bus monitor and the residual tests scored against the fault ledger: per fault, how
many patterns each set of tests detects and how soon after the onset; false alarms per hour
where there is no fault.

An alarm is any test of the monitor: message rate, alive counter, timeout (raised on the bus
of the pattern's run), the residual test of eq. (26) and the CUSUM beside it (each time a
signal's statistic passes its threshold, on the pattern's own signals, so on every noise
copy anew). Three sets are scored: the paper's (eq. 26 and the bus monitor), the CUSUM with
the bus monitor, and every test (the first alarm of either residual test or the bus). The
coupling test (`diagnosis.residuals.coupling_glr`) counts with the CUSUM: the two sequential
tests."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from joblib import delayed

from diagnosis.evaluation import side_by_side
from diagnosis.memo import frozen
from diagnosis.residuals import Thresholds, acceleration, coupling_glr, cusum_over, statistic
from studies.dataset import Dataset

#: The sets of tests scored, by the residual tests they hold (all hold the bus monitor's).
SETS = {
    "eq26": ("residual",),
    "cusum": ("cusum", "coupling"),
    "either": ("residual", "cusum", "coupling"),
}
HEADS = {"eq26": "eq. (26) + bus", "cusum": "CUSUM, GLR + bus", "either": "either + bus"}
RESIDUAL_TESTS = ("residual", "cusum", "coupling")


@dataclass
class PatternScore:
    pattern: int
    case: str
    label: int
    copy: int
    onset: float | None
    delay: dict  # by set: the first alarm at or after the onset, s after it (None: none)
    first: dict  # by set: its test and signal or message
    false_alarms: dict  # by set: alarms where there is no fault (before the onset, or nominal)
    clean_hours: float  # the time without fault the false alarms are counted over


def residual_alarms(s: np.ndarray, thresholds: np.ndarray, period: float, names, test="residual"):
    """(time, test, signal) each time a signal's statistic passes its threshold."""
    return rising_alarms(s > thresholds, period, names, test)


def rising_alarms(over: np.ndarray, period: float, names, test: str) -> list:
    """(time, test, signal) each time a signal's test fails after passing (samples x
    signals of bool)."""
    rising = over & ~np.vstack([np.zeros((1, over.shape[1]), bool), over[:-1]])
    k, j = np.nonzero(rising)
    return [(round(float(k_) * period, 6), test, names[j_]) for k_, j_ in zip(k, j, strict=True)]


def pattern_alarms(ds: Dataset, p: int, thresholds: Thresholds, refs=None) -> list[tuple]:
    """Every alarm of a pattern, in time order: both residual tests and the bus monitor's.
    ``refs``: the data set's references, `frozen` (what the tests take of each reference
    alone is then computed once, not for each pattern)."""
    ref = ds.reference[ds.profile[p]] if refs is None else refs[ds.profile[p]]
    r = ds.X[p].T
    alarms = residual_alarms(statistic(r, ref), thresholds.sums, ds.period, ds.signals)
    alarms += rising_alarms(cusum_over(r, ref, thresholds.cusum), ds.period, ds.signals, "cusum")
    if thresholds.coupling is not None:
        z = coupling_glr(r, ref, acceleration(ref, ds.signals))
        alarms += rising_alarms(z > thresholds.coupling, ds.period, ds.signals, "coupling")
    alarms += [(a["time"], a["test"], a["message"]) for a in ds.alarms(p)]
    return sorted(alarms)


def score_pattern(ds: Dataset, p: int, thresholds: Thresholds, refs=None) -> PatternScore:
    alarms = pattern_alarms(ds, p, thresholds, refs)
    duration = len(ds.reference[ds.profile[p]]) * ds.period
    onset = min(f["onset"] for f in ds.ledger(p)) if ds.label[p] else None
    clean = duration if onset is None else min(onset, duration)
    delay, first, false = {}, {}, {}
    for name, tests in SETS.items():
        mine = [a for a in alarms if a[1] in tests or a[1] not in RESIDUAL_TESTS]
        false[name] = sum(bool(onset is None or a[0] < onset - 1e-9) for a in mine)
        hits = [a for a in mine if onset is not None and a[0] >= onset - 1e-9]
        delay[name] = round(hits[0][0] - onset, 3) if hits else None
        first[name] = f"{hits[0][1]} {hits[0][2]}" if hits else ""
    return PatternScore(
        p,
        ds.cases[ds.case[p]],
        int(ds.label[p]),
        int(ds.copy[p]),
        onset,
        delay,
        first,
        false,
        clean / 3600.0,
    )


def score(
    ds: Dataset, thresholds: Mapping[str, Thresholds], workers: int = 1, meanwhile=None
) -> list[PatternScore]:
    """Every pattern's score, in order; ``thresholds`` of the residual tests by profile name;
    the patterns shared out to ``workers`` processes (the same scores whatever their number).
    ``meanwhile``: work for this process while they score."""
    _ = ds.X  # read once here and memory-mapped to the workers, not read again by each
    parts = np.array_split(np.arange(len(ds)), max(1, min(workers, len(ds))))
    calls = [delayed(_score_part)(ds, part, thresholds) for part in parts]
    return [s for found in side_by_side(calls, workers, meanwhile) for s in found]


def _score_part(ds: Dataset, patterns, thresholds: Mapping[str, Thresholds]) -> list:
    refs = [frozen(r) for r in ds.reference]
    return [score_pattern(ds, p, thresholds[ds.profiles[ds.profile[p]]], refs) for p in patterns]


def _delays(group: list[PatternScore], name: str) -> dict:
    delays = [s.delay[name] for s in group if s.delay[name] is not None]
    return {
        "detected": len(delays),
        "delay_mean": round(float(np.mean(delays)), 2) if delays else None,
        "delay_max": round(float(np.max(delays)), 2) if delays else None,
    }


def summary(scores: list[PatternScore]) -> dict:
    """By fault: patterns, and by set of tests detected and delays (s after onset); the
    first alarm's tests; false alarms per hour of each set."""
    by_fault: dict[int, list[PatternScore]] = {}
    for s in scores:
        by_fault.setdefault(s.label, []).append(s)
    faults = {}
    for label, group in sorted(by_fault.items()):
        if label == 0:
            continue
        firsts = sorted({s.first["either"].split()[0] for s in group if s.first["either"]})
        faults[f"F{label}"] = {"patterns": len(group), "by": firsts} | {
            name: _delays(group, name) for name in SETS
        }
    hours = sum(s.clean_hours for s in scores)
    nominal = [s for s in scores if s.label == 0]
    out = {"faults": faults, "clean_hours": round(hours, 3), "nominal_patterns": len(nominal)}
    for name in SETS:
        false = sum(s.false_alarms[name] for s in scores)
        out[name] = {
            "false_alarms": false,
            "false_alarms_per_hour": round(false / hours, 3) if hours else 0.0,
            "nominal_patterns_with_alarm": sum(s.false_alarms[name] > 0 for s in nominal),
        }
    return out


def _cells(f: dict) -> str:
    mean = "-" if f["delay_mean"] is None else f"{f['delay_mean']:.1f} s"
    worst = "-" if f["delay_max"] is None else f"{f['delay_max']:.1f} s"
    return f"{f['detected']:>4}/{f['patterns']:<3}{mean:>9}{worst:>9}"


def table(summ: dict) -> str:
    """The summary as text: each set of tests' detections and delays (mean, max), with the
    paper's one detection figure beside ours."""
    width = 26
    head = f"{'':<6}" + "".join(f"{HEADS[n]:^{width}}" for n in SETS) + "  first alarm by"
    sub = f"{'fault':<6}" + f"{'found':>8}{'mean':>9}{'max':>9}" * len(SETS)
    lines = [head, sub]
    for name, f in summ["faults"].items():
        cells = "".join(_cells(f[n] | {"patterns": f["patterns"]}) for n in SETS)
        paper = "   (paper: 4.3 s)" if name == "F2" else ""
        lines.append(f"{name:<6}{cells}  {', '.join(f['by'])}{paper}")
    delays = [f["either"]["delay_mean"] for f in summ["faults"].values()]
    delays = [d for d in delays if d is not None]
    if delays:
        median = float(np.median(delays))
        lines.append(f"median over the faults of the mean delay (either): {median:.2f} s")
    for n in SETS:
        s = summ[n]
        lines.append(
            f"false alarms, {HEADS[n]}: {s['false_alarms']} ({s['false_alarms_per_hour']:g} per "
            f"hour in {summ['clean_hours']:.1f} h without fault); nominal patterns with an "
            f"alarm: {s['nominal_patterns_with_alarm']}/{summ['nominal_patterns']}"
        )
    return "\n".join(lines)
