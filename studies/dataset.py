"""The data set of a scenario matrix on disk: its one writer and its one reader.

A data set folder holds:
- ``dataset.zarr``: the residual tensor ``X`` (patterns x 25 signals x samples, float32, one
  chunk a pattern, so that workers write their patterns in parallel); per pattern ``label``
  (0 for nominal, n for Fn, the first of several), ``faults`` (column n: Fn is present),
  ``case`` and ``profile`` (indices into the attributes of those names), ``copy`` (which
  noise copy of its run) and ``seed``; each profile's nominal ``reference`` (the signals X
  is the difference from, samples x signals); ``rates``, the frames of each message the bus
  monitor counted in each 1 s window of the run (patterns x messages x windows, the same for
  every copy of a run) and ``counters``, 1 where its alive-counter check alarmed;
- ``runs/<case>/`` and ``cases/<case>.json``: each case's run folder and record
  (`studies.cases`);
- ``dataset.json``: the plan and what was done, written last: ``"complete": true`` says
  every pattern of X is there; ``failed`` lists the cases that did not run.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import ConfigError
from cosim.files import atomic_write
from cosim.measurement import SAMPLE_PERIOD
from studies import cases as case_records
from studies.cases import Case

FORMAT = 2
RECORD, ARRAYS = "dataset.json", "dataset.zarr"
WINDOW = 1.0  # s: the bus monitor's counting window


def _group(out: Path, mode: str = "r+"):
    import zarr

    return zarr.open_group(str(out / ARRAYS), mode=mode)


def create(
    out: Path,
    cases: Sequence[Case],
    copies: int,
    key: str,
    refs: dict[str, np.ndarray],
    signals: list[str],
    messages: list[str],
    highest_fault: int,
) -> None:
    """The data set's arrays, the small ones filled in; `write_case` fills X and the bus
    blocks case by case."""
    k = min(len(r) for r in refs.values())
    windows = round((k - 1) * SAMPLE_PERIOD / WINDOW)  # a window closes every second
    patterns = len(cases) * copies
    group = _group(out, "w")
    group.create_array(
        "X", shape=(patterns, len(signals), k), chunks=(1, len(signals), k), dtype="float32"
    )
    for name in ("rates", "counters"):
        group.create_array(
            name,
            shape=(patterns, len(messages), windows),
            chunks=(copies, len(messages), windows),
            dtype="int16",
        )
    each = [c for c in cases for _ in range(copies)]
    group.create_array("label", data=np.array([c.label for c in each], dtype=np.int16))
    present = np.zeros((len(each), highest_fault + 1), dtype=bool)
    for row, c in enumerate(each):
        present[row, c.numbers] = True
    group.create_array("faults", data=present)
    group.create_array("copy", data=np.tile(np.arange(copies, dtype=np.int16), len(cases)))
    group.create_array("seed", data=np.array([c.seed for c in each], dtype=np.uint32))
    profiles = list(refs)
    group.create_array("case", data=np.repeat(np.arange(len(cases), dtype=np.int16), copies))
    group.create_array(
        "profile", data=np.array([profiles.index(c.profile) for c in each], dtype=np.int16)
    )
    group.create_array("reference", data=np.stack([refs[q][:k] for q in profiles]))
    group.attrs.update(
        {
            "plan": key,
            "signals": signals,
            "messages": messages,
            "profiles": profiles,
            "cases": [c.name for c in cases],
            "period": SAMPLE_PERIOD,
        }
    )


def references(out: Path) -> dict[str, np.ndarray]:
    """The nominal reference of every profile (samples x signals) the data set was made with."""
    group = _group(out, "r")
    return dict(zip(group.attrs["profiles"], group["reference"][:], strict=True))


def layout(out: Path) -> tuple[int, list[str], int]:
    """Samples a pattern, the messages of the bus blocks and their windows."""
    group = _group(out, "r")
    return group["X"].shape[2], list(group.attrs["messages"]), group["rates"].shape[2]


def write_case(
    out: Path, index: int, x: np.ndarray, counts: np.ndarray, counters: np.ndarray
) -> None:
    """Case ``index``'s rows: its noise copies' residuals ``x`` (copies x signals x
    samples), its message counts and counter alarms (messages x windows, for every copy)."""
    group = _group(out)
    n = len(x)
    rows = slice(index * n, (index + 1) * n)
    group["X"][rows] = x
    rates = group["rates"]
    w = min(rates.shape[2], counts.shape[1])
    rates[rows, :, :w] = np.broadcast_to(counts[:, :w], (n, len(counts), w))
    group["counters"][rows] = np.broadcast_to(counters, (n, *counters.shape))


def write_record(out: Path, record: dict[str, Any]) -> dict[str, Any]:
    """dataset.json, written last."""
    record = {"format": FORMAT, **record}
    with atomic_write(out / RECORD) as f:
        json.dump(record, f, indent=1, allow_nan=False)
    return record


def read_record(out: Path) -> dict[str, Any] | None:
    path = out / RECORD
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError):
        raise ConfigError(f"{path}: not a data set's record (remove the folder)") from None


@dataclass(kw_only=True)
class Dataset:
    """A data set folder: ``X`` (patterns x signals x samples, read when first asked for),
    per pattern ``label``, ``case``, ``profile``, ``copy``, ``seed``, ``faults``, the names of
    cases, profiles, signals and messages, each profile's ``reference`` (samples x signals),
    the message ``rates`` and ``counters`` (patterns x messages x 1 s windows), and each
    case's run folder and record."""

    path: Path
    label: np.ndarray
    case: np.ndarray
    profile: np.ndarray
    copy: np.ndarray
    seed: np.ndarray
    faults: np.ndarray  # patterns x (1 + highest fault number): column n says Fn is present
    cases: list[str]
    profiles: list[str]
    signals: list[str]
    messages: list[str]
    reference: np.ndarray  # profiles x samples x signals
    period: float
    rates: np.ndarray  # patterns x messages x 1 s windows: frames counted
    counters: np.ndarray  # patterns x messages x 1 s windows: 1 where the counter alarmed
    failed: list[str]  # cases not done (their patterns are left out)

    def fault_sets(self) -> list[set[int]]:
        """The faults of each pattern, by number."""
        return [set(np.flatnonzero(row).tolist()) for row in self.faults]

    rows: np.ndarray | None = None  # the rows of the arrays these patterns are (all: None)

    @property
    def X(self) -> np.ndarray:
        if not hasattr(self, "_x"):
            x = _group(self.path, "r")["X"]
            every = self.rows is None or len(self.rows) == x.shape[0]
            self._x = (
                np.asarray(x[:]) if every else np.asarray(x.get_orthogonal_selection((self.rows,)))
            )
        return self._x

    def run(self, pattern: int) -> Path:
        """The run folder of a pattern's case."""
        return case_records.run_folder(self.path, self.cases[self.case[pattern]])

    def ledger(self, pattern: int) -> list[dict]:
        path = self.run(pattern) / "faults.json"
        if not path.is_file():
            raise ConfigError(f"{path}: no fault ledger (the case's run folder was removed?)")
        return json.loads(path.read_text())

    def severity(self) -> np.ndarray:
        """Each pattern's severity of its fault (its label's) from its run's ledger; NaN for
        nominal and for a fault without one (a message fault)."""
        out = np.full(len(self), np.nan)
        for case in np.unique(self.case):
            rows = np.flatnonzero(self.case == case)
            name = f"F{self.label[rows[0]]}"
            for entry in self.ledger(rows[0]):
                if entry["fault"] == name and "severity" in entry.get("params", {}):
                    out[rows] = entry["severity"]
        return out

    def alarms(self, pattern: int) -> list[dict]:
        """The bus monitor's alarms in the pattern's run (the same for all its copies)."""
        return case_records.read(self.path, self.cases[self.case[pattern]])["alarms"]

    def __len__(self) -> int:
        return len(self.label)


def load_dataset(path: str | Path, partial: bool = False) -> Dataset:
    """A complete data set, or with ``partial`` the patterns of the cases that are done (its
    ``failed`` names the others); a ConfigError names the folder when it is not one."""
    path = Path(path)
    meta = read_record(path)
    if meta is None or not (path / ARRAYS).exists():
        raise ConfigError(f"{path}: not a data set (no {RECORD}; make one with rbs matrix)")
    if meta.get("format") != FORMAT:
        raise ConfigError(f"{path}: a data set of format {meta.get('format')}; remake it")
    g = _group(path, "r")
    a = g.attrs
    cases = list(a["cases"])
    done = np.array([case_records.is_done(path, c) for c in cases])
    if not done.all() and not partial:
        failed = ", ".join(meta.get("failed", [])) or "it was stopped"
        raise ConfigError(f"{path}: the data set is incomplete ({failed}); rerun rbs matrix")
    rows = np.flatnonzero(done[np.asarray(g["case"][:])])
    if not len(rows):
        raise ConfigError(f"{path}: no case of the data set is done yet; run rbs matrix")
    arrays = {k: np.asarray(g[k][:])[rows] for k in ("label", "case", "profile", "copy", "seed")}
    ds = Dataset(
        path=path,
        **arrays,
        faults=np.asarray(g["faults"][:])[rows],
        cases=cases,
        profiles=list(a["profiles"]),
        signals=list(a["signals"]),
        messages=list(a["messages"]),
        reference=np.asarray(g["reference"][:]),
        period=float(a["period"]),
        rates=np.asarray(g["rates"][:])[rows],
        counters=np.asarray(g["counters"][:])[rows],
        failed=[c for c, d in zip(cases, done, strict=True) if not d],
    )
    ds.rows = rows
    return ds
