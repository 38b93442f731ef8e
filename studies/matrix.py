"""The scenario matrix: the paper's data set (Section IV), generated in parallel and resumable.

The default is the paper's: Profiles 1 and 2 x 17 cases (nominal and F2..F17) x 1400 s,
then noise copies of each run (sensor noise of variance 0.6 % of the signal's square,
SNR 22.2 dB): 34 runs x 6 copies = 204 patterns. As in the paper, the closed loop runs on
noise-free sensors and the noise is added to the recorded signals. Unlike the paper, whose
204 are each run itself plus 5 noisy copies, every pattern here carries the noise (the run
without noise stays in its run folder): one kind of data throughout, so that a threshold or
a classifier learned on some patterns is tested on patterns like them.

`studies.dataset` says what the data set folder holds; `studies.cases` what a case is and
how it is marked done. Killed at any moment, a rerun does the cases that are not done and
nothing else.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from cosim.codec import Database, load_file
from cosim.errors import ConfigError
from diagnosis.online.monitor import BusMonitor
from faults.catalog import CATALOG, make, split
from faults.script import parse_values
from scenarios.making import Making
from scenarios.nominal import lacking, reference, stands_for_reference
from scenarios.plan import build
from scenarios.scenario import check_duration, load_scenario
from studies import cases as records
from studies import dataset
from studies.caserun import nominal_first, run_case, write_rows
from studies.cases import NOMINAL, Case, case_seed
from studies.defaults import NOISE_COPIES, PROFILES
from studies.executor import Executor


@dataclass
class MatrixPlan:
    """What a data set holds: its cases and how many noise copies of each."""

    cases: list[Case]
    noise_copies: int = NOISE_COPIES
    trace: bool = False

    @property
    def patterns(self) -> int:
        return len(self.cases) * self.noise_copies

    def key(self) -> str:
        spec = json.dumps(
            [dataset.FORMAT, [asdict(c) for c in self.cases], self.noise_copies], sort_keys=True
        )
        return hashlib.sha256(spec.encode()).hexdigest()[:16]


def plan(
    profiles: Sequence[str] = PROFILES,
    faults: Sequence[str] | None = None,
    noise_copies: int = NOISE_COPIES,
    duration: float | None = None,
    severity: float | None = None,
    onset: float | None = None,
    seed: int = 0,
    trace: bool = False,
) -> MatrixPlan:
    """The cases of a matrix: every profile x (nominal + every fault), each checked before
    any runs: a fault that would start after its run ends, the same case twice, a bad
    profile or parameter, all fail here, in one line. ``severity`` and ``onset`` are applied
    to every fault that does not set them itself and can take them (an onset fixed at the
    start, as F13's, stays: `fixed_onsets` names those)."""
    if noise_copies < 1:
        raise ConfigError(f"--noise-copies must be 1 or more, got {noise_copies}")
    if duration is not None:
        check_duration(duration, "--duration")
    if faults is None:
        faults = list(CATALOG)
    specs = [
        "+".join(_spec(part, severity, onset) for part in spec.split("+"))
        for spec in faults
        if spec != NOMINAL
    ]
    twice = next((s for i, s in enumerate(specs) if s in specs[:i]), None)
    if twice is not None:
        raise ConfigError(f"--faults: {twice} is given twice (it would be the same case)")
    cases, refused = [], []
    for profile in profiles:
        scenario = load_scenario(profile)  # a bad profile fails here, naming it
        length = duration or scenario.duration
        db = load_file(scenario.dbc)  # each case's plan is built on the profile's DBC
        for fault in [NOMINAL, *specs]:
            case = Case(profile, fault, duration, case_seed(profile, fault, seed))
            why = _why_not(case, length, db)
            if why:
                refused.append((case.name, why))
            cases.append(case)
    if refused:
        raise ConfigError(_refusal(refused, len(cases)))
    names = [c.name for c in cases]
    twice = next((n for i, n in enumerate(names) if n in names[:i]), None)
    if twice is not None:
        raise ConfigError(f"--profiles: two cases are both named {twice}: give each a name")
    return MatrixPlan(cases, noise_copies, trace)


def fixed_onsets(faults: Sequence[str] | None) -> list[str]:
    """The faults whose onset a matrix-wide --onset leaves as it is (fixed at the start)."""
    names = [split(p)[0] for f in (faults or CATALOG) for p in f.split("+")]
    return sorted({n for n in names if n in CATALOG and _fixed(CATALOG[n])}, key=names.index)


def _fixed(cls) -> bool:
    p = cls.spec()["onset"]
    return p.low == p.high


def _why_not(case: Case, length: float, db: Database) -> str:
    """Why a case cannot run ("" if it can): a fault that starts after its run ends, or a
    plan that does not build (a parameter out of the plant's range)."""
    for spec in case.faults:
        script = make(spec)
        if script.onset >= length:
            return (
                f"{script.name} starts at {script.onset:g} s, when the {length:g} s run has "
                "ended: it would never fire (give an --onset inside it)"
            )
    try:
        build(case.scenario(), db=db)
    except ConfigError as exc:
        return str(exc)
    return ""


def _refusal(refused: list[tuple[str, str]], total: int) -> str:
    """Every case that cannot run, in one line, grouped by reason (a reason that differs only
    in the fault's name is one)."""
    if len(refused) == 1:
        return f"case {refused[0][0]}: {refused[0][1]}"
    groups: dict[str, list[str]] = {}
    for name, why in refused:
        groups.setdefault(re.sub(r"^F\d+ ", "the fault ", why), []).append(name)
    parts = [f"{', '.join(names)}: {why}" for why, names in groups.items()]
    return f"{len(refused)} of {total} cases cannot run: {'; '.join(parts)}"


def _spec(spec: str, severity: float | None, onset: float | None) -> str:
    name, text = split(spec)
    if name not in CATALOG:
        raise ConfigError(f"--faults: unknown fault '{name}' (see rbs faults)")
    params = parse_values(text, f"fault {name}")
    if severity is not None:
        params.setdefault("severity", severity)
    if onset is not None and not _fixed(CATALOG[name]):
        params.setdefault("onset", onset)
    extra = ",".join(f"{k}={v:.12g}" for k, v in params.items())
    spec = f"{name}:{extra}" if extra else name
    make(spec)  # a bad parameter fails here, naming it
    return spec


def random_pairs(n: int, seed: int = 0, second_onset: float = 400.0) -> list[str]:
    """``n`` distinct pairs of faults of Table 2, the second starting at ``second_onset``."""
    pairs = list(itertools.combinations(CATALOG, 2))
    if not 0 < n <= len(pairs):
        raise ConfigError(f"--random-pairs must be 1..{len(pairs)}, got {n}")
    rng = np.random.default_rng(seed)
    chosen = sorted(rng.choice(len(pairs), n, replace=False))
    return [f"{pairs[i][0]}+{pairs[i][1]}:onset={second_onset:g}" for i in chosen]


# -- one case: what a worker does ------------------------------------------------------------


def _safe(
    out: Path, index: int, case: Case, copies: int, trace: bool, bus: str = "rbs_local"
) -> tuple[int, dict | str]:
    """A case run in a worker: its record, or what went wrong in one line (the traceback
    goes to the case's log in the data set)."""
    try:
        return index, run_case(out, index, case, copies, trace, bus)
    except Exception as exc:
        log = records.write_log(out, case.name, traceback.format_exc())
        return index, f"{type(exc).__name__}: {exc} (the traceback: {log})".replace("\n", " ")


def _reference(profile: str, duration: float | None) -> np.ndarray:
    s = load_scenario(profile)
    return reference(s.replace(duration=duration or s.duration))


# -- the whole matrix -----------------------------------------------------------------------


def run_matrix(
    out: Path,
    p: MatrixPlan,
    workers: int = 2,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    report: Callable[[str], None] = print,
    bus: str = "rbs_local",
    tail: Callable[[], object] | None = None,
) -> dict:
    """Runs every case of ``p`` not yet done into ``out``, on a local process pool of
    ``workers`` or on the Dask cluster at ``scheduler``, each case in its worker or on
    ``bus`` "silkit" (`run_case`); returns the data set's record. ``tail`` runs here once
    fewer cases are left than ``workers``: work for the core the pool no longer keeps busy."""
    out.mkdir(parents=True, exist_ok=True)
    record = dataset.read_record(out)
    if record is not None and record.get("plan") != p.key():
        raise ConfigError(
            f"{out}: holds a data set of another plan (cases, copies or durations differ); "
            "use another --out or remove it"
        )
    started = time.monotonic()
    if scheduler is None:  # a cluster's workers keep caches of their own
        _announce(p)
    with Executor(workers, scheduler) as submit:
        made = 0  # cases done in the making of the data set (the nominal ones)
        if record is None or not (out / dataset.ARRAYS).exists():
            made = _create(out, p, submit, bus)
        else:  # made before: resumed or reused only while its profiles run as they did
            _same_references(out, p, submit)
        todo = [(i, c) for i, c in enumerate(p.cases) if not records.is_done(out, c.name)]
        done = len(p.cases) - len(todo)
        if done > made:
            report(f"resuming: {done - made} of {len(p.cases)} cases already done")
        failed: list[str] = []
        if progress is not None and done:
            progress(done, len(p.cases))
        tasks = [(out, i, c, p.noise_copies, p.trace, bus) for i, c in todo]
        for index, summary in submit.each(_safe, tasks):
            done += 1
            if isinstance(summary, str):
                failed.append(p.cases[index].name)
                report(f"case {p.cases[index].name} failed: {summary}")
            if progress is not None:
                progress(done, len(p.cases))
            if tail is not None and len(p.cases) - done < workers:
                tail, now = None, tail
                now()
    record = _write_record(out, p, complete=not failed, failed=failed)
    record["wall_time"] = time.monotonic() - started
    return record


def _announce(p: MatrixPlan) -> None:
    """What the workers make first where the cache lacks it, said here, a line a profile:
    its nominal reference (unless its nominal case makes it) and the message rates of its
    cases' monitor (workers say nothing)."""
    nominal = _nominal_cases(p)
    for profile in dict.fromkeys(c.profile for c in p.cases):
        s = load_scenario(profile)
        s = s.replace(duration=p.cases[0].duration or s.duration)
        case = nominal.get(profile)
        apart = case is None or not stands_for_reference(case.scenario(), s)
        Making(s.name, lacking(s, [None], reference=apart)).tell()


def _nominal_cases(p: MatrixPlan) -> dict[str, Case]:
    return {c.profile: c for c in reversed(p.cases) if not c.faults}  # the first of each


def _create(out: Path, p: MatrixPlan, submit: Executor, bus: str) -> int:
    """The data set's arrays, from the nominal reference of every profile: where its
    nominal case stands for it, that case runs first and its signals are the reference
    (`caserun.nominal_first`), its rows written here. Returns how many cases that did."""
    profiles = list(dict.fromkeys(c.profile for c in p.cases))
    nominal = _nominal_cases(p)
    args = (p.cases[0].duration, nominal, out, p.trace, bus)
    made = dict(zip(profiles, submit.map(nominal_first, profiles, *args), strict=True))
    refs = {q: ref for q, (ref, _) in made.items()}
    db = load_file(load_scenario(profiles[0]).dbc)
    signals = [name for _, name, _ in db.monitored_signals()]
    messages = list(BusMonitor(db).rx)
    highest = max(int(n[1:]) for n in CATALOG)
    dataset.create(out, p.cases, p.noise_copies, p.key(), refs, signals, messages, highest)
    _write_record(out, p, complete=False, failed=[])
    loops = [(q, loop) for q, (_, loop) in made.items() if loop is not None]
    for q, loop in loops:
        case = nominal[q]
        write_rows(out, p.cases.index(case), case, p.noise_copies, loop, refs[q])
    return len(loops)


def _same_references(out: Path, p: MatrixPlan, submit: Executor) -> None:
    """Refuses to resume or reuse a data set whose profiles no longer run as when it was
    made (their scenario files, or the testbed, changed): resumed, its rows would mix runs of
    both; reused whole, it would stand for runs the scenarios no longer make."""
    stored = dataset.references(out)
    profiles = list(stored)
    now = submit.map(_reference, profiles, p.cases[0].duration)
    changed = [
        q
        for q, r in zip(profiles, now, strict=True)
        if not np.array_equal(r[: len(stored[q])], stored[q])
    ]
    if changed:
        raise ConfigError(
            f"{out}: the nominal run of {', '.join(changed)} is not the one this data set was "
            "made with (its scenario or the testbed changed since); use another --out or remove it"
        )


def _write_record(out: Path, p: MatrixPlan, complete: bool, failed: list[str]) -> dict:
    return dataset.write_record(
        out,
        {
            "plan": p.key(),
            "complete": complete,
            "patterns": p.patterns,
            "noise_copies": p.noise_copies,
            "cases": [asdict(c) | {"name": c.name, "label": c.label} for c in p.cases],
            "failed": failed,
        },
    )
