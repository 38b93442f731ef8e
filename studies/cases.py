"""The cases of a scenario matrix and their records: what each run of a data set is, and the
record that says it is done.

A case is a scenario and its faults (none, one, or several at once), with a seed of its own.
Its run goes to ``DATASET/runs/<case>/`` (a run folder, `cosim.runfolder`); once its rows of
the data set are written, its record ``DATASET/cases/<case>.json`` marks it done, with the
bus monitor's alarms of the run. A matrix that is killed and run again does the cases
without a record and nothing else.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cosim.files import atomic_write
from faults.catalog import split
from scenarios.scenario import Scenario, load_scenario

NOMINAL = "nominal"
RUNS, RECORDS, LOGS = "runs", "cases", "logs"


@dataclass(frozen=True)
class Case:
    """One run of the matrix: a scenario and its faults (none, one, or several at once)."""

    profile: str
    fault: str = NOMINAL  # NOMINAL, or fault specs NAME[:param=value,...] joined by "+"
    duration: float | None = None  # None: the scenario's
    seed: int = 0

    @property
    def name(self) -> str:
        tag = self.fault.replace(":", "-").replace("=", "").replace(",", "-")
        return f"{Path(self.profile).stem}-{tag}"

    @property
    def faults(self) -> list[str]:
        return [] if self.fault == NOMINAL else self.fault.split("+")

    @property
    def numbers(self) -> list[int]:
        """n of every fault Fn of the case."""
        return [int(split(f)[0][1:]) for f in self.faults]

    @property
    def label(self) -> int:
        """0 for nominal, n for fault Fn (the first, when there are several)."""
        return (self.numbers or [0])[0]

    def scenario(self) -> Scenario:
        """The case's scenario: its profile with its faults, the loop noise-free (the data
        set's noise goes on the recorded signals), its seed and duration."""
        s = load_scenario(self.profile)
        return s.replace(
            faults=self.faults, noise=False, seed=self.seed, duration=self.duration or s.duration
        )


def case_seed(profile: str, fault: str, base: int = 0) -> int:
    """A seed of the case's own, the same on every machine."""
    digest = hashlib.sha256(f"{base}/{Path(profile).stem}/{fault}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def run_folder(out: Path, name: str) -> Path:
    """Where the run of the case ``name`` of the data set ``out`` goes."""
    return out / RUNS / name


def _record_path(out: Path, name: str) -> Path:
    return out / RECORDS / f"{name}.json"


def mark_done(out: Path, name: str, record: dict[str, Any]) -> None:
    """The case's record: written once its rows of the data set are."""
    with atomic_write(_record_path(out, name)) as f:
        json.dump({"case": name, **record}, f, indent=1, allow_nan=False)


def is_done(out: Path, name: str) -> bool:
    return _record_path(out, name).exists()


def read(out: Path, name: str) -> dict[str, Any]:
    """A done case's record: its ``alarms`` (the bus monitor's, as dicts) and wall time."""
    return json.loads(_record_path(out, name).read_text())


def write_log(out: Path, name: str, text: str) -> Path:
    """What went wrong in a case, in full: ``DATASET/logs/<case>.log``."""
    path = out / LOGS / f"{name}.log"
    with atomic_write(path) as f:
        f.write(text)
    return path
