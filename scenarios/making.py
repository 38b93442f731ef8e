"""Making cache entries from runs of the testbed, said first: a command that must run the
testbed to fill the cache (a nominal reference, learned thresholds) says so in one line on
stderr before it starts (what, how many runs of how long, about how long on this machine),
then shows its progress on a terminal.

"About how long" comes from this machine's pace as the last making measured it (simulated
seconds a wall second of the closed loop, the seconds a run takes to start, and the pace of
learning from a pattern), kept in the cache (``pace/``); on a machine that has measured none
yet, from conservative figures, and the line says so. The progress bar counts simulated
seconds: of the runs, then of the patterns the thresholds are learned from. It is shown only
on a terminal and only in a command's own process; a worker of a pool shows and says
nothing, its command says beforehand what the workers will make (`Making.tell`).
"""

from __future__ import annotations

import json
import multiprocessing
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from cosim.files import atomic_write
from cosim.paths import cache_dir

#: The pace assumed where none has been measured: slower than this project's 2-core machine
#: under load (it runs the closed loop at 40-60 times real time, starts a run in about
#: 0.5 s and learns from about 1000 simulated seconds of a pattern a second).
CONSERVATIVE = {"run": 20.0, "setup": 1.5, "learn": 300.0}


@dataclass(frozen=True)
class Job:
    """What makes one cache entry: ``runs`` runs of the testbed of ``seconds`` each, then
    ``patterns`` patterns of ``seconds`` each to learn from; ``what`` names the entry and
    ``detail`` says how it is made."""

    what: str
    detail: str
    runs: int
    seconds: float
    patterns: int = 0


def pace_path():
    return cache_dir() / "pace" / "pace.json"


def measured_pace() -> dict[str, float]:
    """This machine's pace as last measured, by kind ("run", "setup", "learn"); {} where none."""
    try:
        found = json.loads(pace_path().read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(found, dict):
        return {}
    pace = {k: found[k] for k in CONSERVATIVE if isinstance(found.get(k), int | float)}
    return {k: float(v) for k, v in pace.items() if v > 0}


def in_worker() -> bool:
    """Whether this is a pool's worker (whose command says what they make), not a command's
    own process."""
    return multiprocessing.parent_process() is not None


def interactive() -> bool:
    """Whether a progress bar is for someone: stderr is a terminal and this is the command's
    own process, not a pool's worker (whose bars would tear the command's)."""
    return sys.stderr.isatty() and not in_worker()


def notice(text: str) -> None:
    """A line on stderr, above any progress bar there; nothing in a pool's worker."""
    if in_worker():
        return
    from tqdm import tqdm

    tqdm.write(text, file=sys.stderr)
    sys.stderr.flush()


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{max(1, round(seconds))} s"
    return f"{seconds / 60:.0f} min"


def _listing(parts: list[str]) -> str:
    return parts[0] if len(parts) == 1 else f"{', '.join(parts[:-1])} and {parts[-1]}"


class Making:
    """The making of the cache entries ``jobs`` of scenario ``name``: `announce` says what it
    costs (once, where there is anything to make), `run` and `learned` do the work with the
    progress bar, `close` records the pace measured. A context manager: announced on entry,
    closed on exit."""

    def __init__(self, name: str, jobs: Sequence[Job | None], say: Callable[[str], None] = None):
        self.name = name
        self.jobs = [j for j in jobs if j is not None]
        self.say = say or notice
        self.known = measured_pace()
        self.pace: dict[str, float] = {}  # measured now
        self.done = 0.0
        self.bar = None

    @property
    def total(self) -> float:
        """Simulated seconds to run and to learn from."""
        return sum(j.seconds * (j.runs + j.patterns) for j in self.jobs)

    def estimate(self) -> float:
        """Wall seconds the jobs take at this machine's pace, where measured."""
        pace = {**CONSERVATIVE, **self.known}
        runs = sum(j.runs for j in self.jobs)
        ran = sum(j.runs * j.seconds for j in self.jobs)
        learnt = sum(j.patterns * j.seconds for j in self.jobs)
        return runs * pace["setup"] + ran / pace["run"] + learnt / pace["learn"]

    def line(self) -> str:
        runs = sum(j.runs for j in self.jobs)
        what = _listing([f"{j.what} ({j.detail})" for j in self.jobs])
        cost = f"{runs} run{'s' * (runs != 1)}, " if runs > 1 else ""
        took = _duration(self.estimate())
        used = {"run", "setup"} if runs else set()
        used |= {"learn"} if any(j.patterns for j in self.jobs) else set()
        if used <= set(self.known):
            cost += f"about {took} on this machine"
        else:
            cost += f"up to about {took} (this machine's pace is not measured yet)"
        return f"rbs: learning {self.name}'s {what}: {cost}; cached for next time"

    def tell(self) -> None:
        """Says what the jobs cost, in one line, where there is anything to make (the line
        alone: for jobs that a pool's workers do)."""
        if self.jobs:
            self.say(self.line())

    def announce(self) -> None:
        if not self.jobs or self.bar is not None:
            return
        from tqdm import tqdm

        self.tell()
        self.bar = tqdm(
            total=round(self.total),
            unit="s",
            desc=f"{self.name}: learning",
            disable=not interactive(),
            leave=False,
        )

    def _show(self, done: float) -> None:
        if self.bar is not None:
            self.bar.update(round(done) - self.bar.n)

    def run(self, scenario, **options):
        """`scenarios.run.run` of ``scenario`` (and ``options``), timed and shown."""
        from scenarios.run import run

        began, stepping = time.perf_counter(), []

        def progress(k: int) -> None:
            if not stepping:
                stepping.append(time.perf_counter())
            self._show(self.done + k * scenario.dt)

        result = run(scenario, progress=progress, **options)
        ended = time.perf_counter()
        first = stepping[0] if stepping else began
        self.pace["setup"] = first - began
        self.pace["run"] = scenario.duration / max(ended - first, 1e-6)
        self.done += scenario.duration
        self._show(self.done)
        return result

    def learned(self, seconds: float, wall: float) -> None:
        """A pattern of ``seconds`` learned from in ``wall`` seconds."""
        self.pace["learn"] = seconds / max(wall, 1e-6)
        self.done += seconds
        self._show(self.done)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        if self.pace:
            pace_path().parent.mkdir(parents=True, exist_ok=True)
            with atomic_write(pace_path()) as f:
                json.dump({**self.known, **self.pace}, f, indent=1)
            self.known = {**self.known, **self.pace}
            self.pace = {}

    def __enter__(self) -> Making:
        self.announce()
        return self

    def __exit__(self, *exc) -> None:
        self.close()
