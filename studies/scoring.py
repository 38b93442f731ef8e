"""The bus monitor scored against the fault ledger: per fault, how many patterns it detects
and how soon after the onset; false alarms per hour where there is no fault.

An alarm is any test of the monitor: message rate, alive counter, timeout (raised on the bus
of the pattern's run) and the residual test of eq. (26) (each time a signal's S passes its
threshold, on the pattern's own signals, so on every noise copy anew)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from diagnosis.residuals import statistic
from studies.dataset import Dataset


@dataclass
class PatternScore:
    pattern: int
    case: str
    label: int
    copy: int
    onset: float | None
    delay: float | None  # first alarm at or after the onset, s after it
    first: str  # its test and signal or message
    false_alarms: int  # alarms where there is no fault (before the onset, or nominal)
    clean_hours: float  # the time without fault the false alarms are counted over


def residual_alarms(s: np.ndarray, thresholds: np.ndarray, period: float, names) -> list:
    """(time, test, signal) each time a signal's S passes its threshold."""
    over = s > thresholds
    rising = over & ~np.vstack([np.zeros((1, over.shape[1]), bool), over[:-1]])
    k, j = np.nonzero(rising)
    return [(round(k_ * period, 6), "residual", names[j_]) for k_, j_ in zip(k, j, strict=True)]


def score_pattern(ds: Dataset, p: int, thresholds: np.ndarray) -> PatternScore:
    ref = ds.reference[ds.profile[p]]
    s = statistic(ds.X[p].T, ref)
    alarms = residual_alarms(s, thresholds, ds.period, ds.signals)
    alarms += [(a["time"], a["test"], a["message"]) for a in ds.alarms(p)]
    alarms.sort()
    duration = len(ref) * ds.period
    onset = None
    if ds.label[p]:
        onset = min(f["onset"] for f in ds.ledger(p))
    clean = duration if onset is None else min(onset, duration)
    false = [a for a in alarms if onset is None or a[0] < onset - 1e-9]
    hits = [a for a in alarms if onset is not None and a[0] >= onset - 1e-9]
    return PatternScore(
        p,
        ds.cases[ds.case[p]],
        int(ds.label[p]),
        int(ds.copy[p]),
        onset,
        round(hits[0][0] - onset, 3) if hits else None,
        f"{hits[0][1]} {hits[0][2]}" if hits else "",
        len(false),
        clean / 3600.0,
    )


def score(ds: Dataset, thresholds: Mapping[str, np.ndarray]) -> list[PatternScore]:
    """Every pattern's score; ``thresholds`` of the residual test by profile name."""
    return [score_pattern(ds, p, thresholds[ds.profiles[ds.profile[p]]]) for p in range(len(ds))]


def summary(scores: list[PatternScore]) -> dict:
    """By fault: patterns, detected, delays (s after onset); and false alarms per hour."""
    by_fault: dict[int, list[PatternScore]] = {}
    for s in scores:
        by_fault.setdefault(s.label, []).append(s)
    faults = {}
    for label, group in sorted(by_fault.items()):
        if label == 0:
            continue
        delays = [s.delay for s in group if s.delay is not None]
        firsts = sorted({s.first.split()[0] for s in group if s.first})
        faults[f"F{label}"] = {
            "patterns": len(group),
            "detected": len(delays),
            "delay_mean": round(float(np.mean(delays)), 2) if delays else None,
            "delay_max": round(float(np.max(delays)), 2) if delays else None,
            "by": firsts,
        }
    false = sum(s.false_alarms for s in scores)
    hours = sum(s.clean_hours for s in scores)
    nominal = [s for s in scores if s.label == 0]
    return {
        "faults": faults,
        "false_alarms": false,
        "false_alarms_per_hour": round(false / hours, 3) if hours else 0.0,
        "nominal_patterns_with_alarm": sum(s.false_alarms > 0 for s in nominal),
        "nominal_patterns": len(nominal),
    }


def table(summ: dict) -> str:
    """The summary as text, with the paper's one detection figure beside ours."""
    lines = [f"{'fault':<6}{'detected':>10}{'delay mean':>12}{'max':>8}  first alarm by"]
    for name, f in summ["faults"].items():
        mean = "-" if f["delay_mean"] is None else f"{f['delay_mean']:.1f} s"
        worst = "-" if f["delay_max"] is None else f"{f['delay_max']:.1f} s"
        paper = "   (paper: 4.3 s)" if name == "F2" else ""
        lines.append(
            f"{name:<6}{f['detected']:>5}/{f['patterns']:<4}{mean:>12}{worst:>8}  "
            f"{', '.join(f['by'])}{paper}"
        )
    lines.append(
        f"false alarms: {summ['false_alarms']} ({summ['false_alarms_per_hour']:g} per hour "
        f"without fault); nominal patterns with an alarm: "
        f"{summ['nominal_patterns_with_alarm']}/{summ['nominal_patterns']}"
    )
    return "\n".join(lines)
