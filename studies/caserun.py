"""One case of a scenario matrix, run in a worker: its closed loop with the bus monitor
(`run_loop`), then its rows of the data set and its record (`write_rows`).

Each profile's nominal case is also its nominal reference: the same scenario with no fault
and no sensor noise (a run without either draws no random number, so its seed changes
nothing). A fresh data set runs it first (`nominal_first`), takes its signals as the
reference and keeps them in the cache, where `scenarios.nominal.reference` finds them, so
the 1400 s of the reference are not run twice.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.bus import BusSpec
from cosim.codec import load_file
from cosim.measurement import noise_copy
from diagnosis.online.monitor import BusMonitor, counter_alarms
from scenarios.nominal import rate_thresholds, reference, reference_of, stands_for_reference
from scenarios.plan import build
from scenarios.run import run
from scenarios.scenario import load_scenario
from studies import cases as records
from studies import dataset
from studies.cases import Case


@dataclass
class Loop:
    """What a case's run gives the data set: S1..S25 (samples x signals), the bus monitor's
    frame counts a window by message, its alarms, and the run's wall time."""

    signals: np.ndarray
    seen: dict[str, list[int]]
    alarms: list
    wall_time: float


def run_loop(out: Path, case: Case, trace: bool, bus: str = "rbs_local") -> Loop:
    """The case's run into its run folder: in this process on the ideal bus, or with ``bus``
    "silkit" as a run on Vector SIL Kit (the same bits)."""
    scenario = case.scenario()
    db = load_file(scenario.dbc)
    built = build(scenario, db=db)
    # the ideal bus (the data set needs no bus timing, and runs faster on it); the monitor
    # keeps to its tests
    monitor = BusMonitor(db, rate_thresholds(scenario, None), bitrate=None, heard=False)
    result = run(
        built,
        records.run_folder(out, case.name),
        BusSpec(bus, bitrate=None),
        trace=trace,
        observers=[monitor],
    )
    seen = {m: list(n) for m, n in monitor.seen.items()}
    return Loop(result.signals, seen, list(monitor.alarms), result.wall_time)


def write_rows(
    out: Path, index: int, case: Case, noise_copies: int, loop: Loop, ref: np.ndarray
) -> dict:
    """Case ``index``'s rows of the data set (its noise copies' residuals against ``ref``,
    its message counts and counter alarms), then its record, which marks it done."""
    samples, messages, windows = dataset.layout(out)
    n = noise_copies  # case i has rows n i .. n i + n - 1, copy c drawn from seed (seed, c)
    copies = [noise_copy(loop.signals, np.random.default_rng([case.seed, c])) for c in range(n)]
    x = np.stack([(c[:samples] - ref[:samples]).T for c in copies]).astype(np.float32)
    counts = np.array([loop.seen[m] for m in messages], dtype=np.int16)
    jumps = counter_alarms(loop.alarms, messages, windows)
    dataset.write_case(out, index, x, counts, jumps)
    record = {"wall_time": round(loop.wall_time, 3), "alarms": [a.__dict__ for a in loop.alarms]}
    records.mark_done(out, case.name, record)
    return record


def run_case(
    out: Path, index: int, case: Case, noise_copies: int, trace: bool, bus: str = "rbs_local"
) -> dict:
    """Runs one case into its run folder, writes its rows of the data set and marks it done.
    Returns its record; raises on failure (the caller names the case)."""
    ref = reference(case.scenario())
    return write_rows(out, index, case, noise_copies, run_loop(out, case, trace, bus), ref)


def nominal_first(
    profile: str,
    duration: float | None,
    nominal: dict[str, Case],
    out: Path,
    trace: bool,
    bus: str = "rbs_local",
) -> tuple[np.ndarray, Loop | None]:
    """The nominal reference of ``profile`` at the data set's ``duration`` and, where its
    nominal case (in ``nominal``, by profile) stands for it, that case's loop, run to make
    it: its rows are written once the data set exists."""
    s = load_scenario(profile)
    s = s.replace(duration=duration or s.duration)
    case = nominal.get(profile)
    if case is None or not stands_for_reference(case.scenario(), s):
        return reference(s), None
    try:
        loop = run_loop(out, case, trace, bus)
    except Exception:  # noqa: BLE001 - the case fails again in its turn, and is named there
        return reference(s), None
    return reference_of(s, loop.signals), loop
