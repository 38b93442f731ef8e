"""What the bus monitor compares with, made by running a scenario without faults, and cached:
the message rates of a nominal run (Th_low, Th_high), the nominal reference of the residual
test, and the residual tests' thresholds learned from noise copies of that reference (or from
nominal runs with the noise in the loop).

Every cache entry is keyed by what made it: the code that runs the testbed (the Python
sources of the kernel, the ECUs, the plant, the faults, the scenarios and the online
monitor), the plant FMU's SHA-256, the DBC's text, the drive cycle's samples, the
scenario's fields that shape the run and the learning settings. Edit any of them and the
entry is made anew; `rbs cache info` and `rbs cache clear` show and empty the cache. An
entry the cache lacks is made under a notice on stderr first, in one line, and a progress
bar on a terminal (`scenarios.making`); `monitoring` makes all that a scenario's monitors
need under one.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import time
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from cosim.bus import BusSpec
from cosim.codec import dbc_sha256, load_file
from cosim.errors import SimulationError
from cosim.files import atomic_write
from cosim.measurement import SAMPLE_PERIOD, noise_copy
from cosim.paths import cache_dir
from cosim.runfolder import sha256
from cosim.timedbus import DEFAULT_BITRATE
from diagnosis.online.monitor import BusMonitor
from diagnosis.residuals import (
    COUPLING_FLOOR,
    COUPLING_MARGIN,
    COUPLING_WINDOWS,
    CUSUM_FLOORS,
    CUSUM_MARGIN,
    DELTA,
    FLOOR,
    MARGIN,
    WINDOW,
    Thresholds,
    acceleration,
    learn_both,
)
from plant.build import fmu_path
from scenarios.making import Job, Making
from scenarios.scenario import Scenario

ROOT = Path(__file__).resolve().parent.parent
#: The code whose behaviour the cached results depend on.
SOURCES = ("cosim", "ecus", "plant", "faults", "scenarios", "diagnosis/online")
#: A nominal stretch long enough to see every message's windows settle.
LEARN_SECONDS = 30.0
#: Noise copies of the reference that the data set's residual thresholds are learned from,
#: and their seed (its own: never a test pattern's).
LEARN_COPIES = 20
LEARN_SEED = 7919
#: Nominal runs with the sensor noise in the loop that thresholds for such runs come from,
#: and the margins of eq. (26) and of the CUSUM over their largest values. The controllers
#: react to the noise, so the car wanders from the reference by another amount in every
#: run, with a long tail: 3 runs and the data set's margins (1.25, 1.75) left a false alarm
#: in 14 of 16 other nominal 300 s runs of Profile 1; 12 runs and these margins none in 16
#: whole runs of Profiles 1 and 2 (seeds 100-115, used for this choice; 2.5 for the CUSUM
#: left 2 in Profile 2).
LEARN_RUNS = 12
LOOP_MARGINS = (2.0, 3.0)


def code_hash(root: Path = ROOT) -> str:
    """SHA-256 of the sources under ``root`` that run the testbed (and of the residual
    test's code)."""
    h = hashlib.sha256()
    files = [p for d in SOURCES for p in sorted((root / d).rglob("*.py"))]
    files += [root / "diagnosis" / "residuals.py"]
    for path in files:
        h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def key(scenario: Scenario, kind: str, *settings) -> str:
    """The cache key of ``kind`` made from ``scenario`` with ``settings``."""
    h = hashlib.sha256()
    cycle = scenario.cycle
    shape = (
        scenario.duration,
        scenario.dt,
        scenario.grade,
        sorted(scenario.parameters.items()),
        *settings,
    )
    for part in (
        kind.encode(),
        code_hash().encode(),
        sha256(fmu_path()).encode(),
        dbc_sha256(scenario.dbc).encode(),
        np.asarray(cycle.time, "<f8").tobytes(),
        np.asarray(cycle.values, "<f8").tobytes(),
        repr(shape).encode(),
    ):
        h.update(part + b"\0")
    return h.hexdigest()[:20]


def _path(folder: str, kind: str, digest: str, suffix: str) -> Path:
    return cache_dir() / folder / f"{kind}-{digest}{suffix}"


def _read_json(path: Path):
    """A cached JSON entry, or None where there is none or it is broken (made anew)."""
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def rates_path(scenario: Scenario, bitrate: int | None = DEFAULT_BITRATE) -> Path:
    """The cache entry of :func:`rate_thresholds`: keyed by the learning run, not by the
    scenario's own length, so that a 30 s run and a whole cycle share their thresholds."""
    nominal = _nominal(scenario, duration=LEARN_SECONDS)
    return _path("monitor", "rates", key(nominal, "rates", bitrate), ".json")


def reference_path(scenario: Scenario) -> Path:
    """The cache entry of :func:`reference`."""
    return _path("residuals", "reference", key(scenario, "reference"), ".npy")


def _kind(scenario: Scenario, copies: bool) -> str:
    """What the residual thresholds are learned from (see :func:`residual_thresholds`)."""
    return "copies" if copies else ("loop" if scenario.noise else "clean")


def _margins(kind: str) -> tuple[float, float]:
    return LOOP_MARGINS if kind == "loop" else (MARGIN, CUSUM_MARGIN)


def thresholds_path(scenario: Scenario, copies: bool = True) -> Path:
    """The cache entry of :func:`residual_thresholds`."""
    kind = _kind(scenario, copies)
    spec = (WINDOW, FLOOR, *_margins(kind), DELTA, CUSUM_FLOORS, kind, LEARN_SEED)
    if kind != "loop":
        spec += (COUPLING_WINDOWS, COUPLING_FLOOR, COUPLING_MARGIN)
    spec += {"copies": (LEARN_COPIES,), "loop": (LEARN_RUNS,), "clean": ()}[kind]
    return _path("residuals", "thresholds", key(scenario, "thresholds", *spec), ".json")


def _rates_job() -> Job:
    return Job("message rates", f"1 nominal run of {LEARN_SECONDS:g} s", 1, LEARN_SECONDS)


def _reference_job(scenario: Scenario) -> Job:
    d = scenario.duration
    return Job("nominal reference", f"1 run of {d:g} s without noise", 1, d)


def _thresholds_job(scenario: Scenario, kind: str) -> Job:
    d = scenario.duration
    if kind == "copies":
        detail = f"{LEARN_COPIES} noise copies of the reference"
        return Job("residual thresholds", detail, 0, d, LEARN_COPIES)
    if kind == "loop":
        detail = f"{LEARN_RUNS} nominal runs of {d:g} s"
        return Job("residual thresholds", detail, LEARN_RUNS, d, LEARN_RUNS)
    return Job("residual thresholds", "the reference itself", 0, d, 1)


def _cached_reference(scenario: Scenario) -> np.ndarray | None:
    """The cached reference, or None where there is none or it is broken (made anew)."""
    try:
        return np.load(reference_path(scenario))
    except (OSError, ValueError, EOFError):
        return None


def lacking(
    scenario: Scenario,
    bitrates: Iterable[int | None] = (),
    reference: bool = False,
    copies: bool | None = None,
) -> list[Job]:
    """What the cache lacks of a scenario's entries, as the jobs that make them: the rate
    thresholds of each of ``bitrates``, the reference (with ``reference``, or where the
    thresholds need it), the residual thresholds (of noise copies with ``copies``, of runs
    with False; None: not asked for)."""

    def cached(path: Path) -> bool:
        return isinstance(_read_json(path), dict)

    jobs = [_rates_job() for b in bitrates if not cached(rates_path(scenario, b))]
    thresholds = copies is not None and not cached(thresholds_path(scenario, copies))
    if (reference or thresholds) and _cached_reference(scenario) is None:
        jobs.append(_reference_job(scenario))
    return [*jobs, _thresholds_job(scenario, _kind(scenario, copies))] if thresholds else jobs


def _making(making: Making | None, scenario: Scenario, jobs: list[Job]):
    """The caller's making, or one of its own for ``jobs`` (said first)."""
    return contextlib.nullcontext(making) if making is not None else Making(scenario.name, jobs)


def monitoring(scenario: Scenario, bitrate: int | None = DEFAULT_BITRATE, residuals: bool = True):
    """What a scenario's monitors compare with (``rbs run --monitor``, ``rbs monitor
    TRACE``): the rate thresholds and, with ``residuals``, the nominal reference and the
    residual thresholds of nominal runs of the scenario as it is (else None, None); what the
    cache lacks of them is made under one notice."""
    jobs = lacking(scenario, [bitrate], residuals, False if residuals else None)
    with Making(scenario.name, jobs) as making:
        rates = rate_thresholds(scenario, bitrate, making)
        if not residuals:
            return rates, None, None
        return rates, reference(scenario, making), residual_thresholds(scenario, False, making)


def _nominal(scenario: Scenario, **changes) -> Scenario:
    """A nominal run of ``scenario``: no fault, and every node the testbed's (its external
    nodes are watched against what ours do)."""
    return scenario.replace(faults=[], external=[], **changes)


def rate_thresholds(
    scenario: Scenario, bitrate: int | None = DEFAULT_BITRATE, making: Making | None = None
) -> dict[str, tuple[int, int]]:
    """Th_low and Th_high of the message-rate test for a scenario's bus (its DBC, tick and
    bit rate, None for the ideal bus), learned from a nominal run of that scenario without
    faults on an in-process bus."""
    nominal = _nominal(scenario, duration=LEARN_SECONDS)
    path = rates_path(scenario, bitrate)
    found = _read_json(path)
    if isinstance(found, dict):
        return {k: tuple(v) for k, v in found.items()}
    learner = BusMonitor(load_file(scenario.dbc))
    with _making(making, scenario, [_rates_job()]) as m:
        m.run(nominal, bus=BusSpec(bitrate=bitrate), observers=[learner])
    learned = learner.learned()
    with atomic_write(path) as f:
        json.dump(learned, f, indent=1)
    return learned


def reference(scenario: Scenario, making: Making | None = None) -> np.ndarray:
    """S1..S25 of the scenario run without faults and without sensor noise (samples x
    signals)."""
    found = _cached_reference(scenario)
    if found is not None:
        return found
    # nominal frames fit their ticks on the timed bus: the ideal bus gives the same signals
    with _making(making, scenario, [_reference_job(scenario)]) as m:
        result = m.run(_nominal(scenario, noise=False), bus=BusSpec(bitrate=None))
    return reference_of(scenario, result.signals)


def stands_for_reference(run: Scenario, scenario: Scenario) -> bool:
    """Whether a run of ``run`` gives the reference of ``scenario``, bit for bit: it has no
    fault, no external node and no sensor noise, and the reference's key (`key`: the cycle,
    the vehicle, the bus, the testbed) is the same. Its seed does not count: such a run
    draws no random number."""
    plain = not run.faults and not run.external and not run.noise
    return plain and key(run, "reference") == key(scenario, "reference")


def reference_of(scenario: Scenario, signals: np.ndarray) -> np.ndarray:
    """The reference of ``scenario``: the cached one, else ``signals``, kept in the cache
    (the signals of a run that `stands_for_reference`, made by its caller)."""
    found = _cached_reference(scenario)
    if found is not None:
        if not np.array_equal(found, signals, equal_nan=True):
            raise SimulationError(
                f"{scenario.name}: a run that stands for its nominal reference gave other "
                f"signals than the reference in {reference_path(scenario)}"
            )
        return found
    with atomic_write(reference_path(scenario), "wb") as f:
        np.save(f, signals)
    return signals


def residual_thresholds(
    scenario: Scenario, copies: bool = True, making: Making | None = None
) -> Thresholds:
    """The thresholds of a scenario's residual tests (T_i of eq. 26, H_i of the CUSUM, C_i of
    the coupling test), learned from nominal patterns of the kind the tests will see: with
    ``copies``, noise copies of the reference (the data set's patterns, ``LEARN_COPIES`` of
    them); else nominal runs of the scenario as it is, with the sensor noise in the loop if it
    has any (``LEARN_RUNS`` seeds), or the reference itself if not. With the noise in the
    loop there is no coupling test: the car's wandering from the reference moves with the
    acceleration too, and its margin there has not been measured."""
    kind = _kind(scenario, copies)
    path = thresholds_path(scenario, copies)
    found = _read_json(path)
    if isinstance(found, dict):
        return Thresholds.from_json(found)
    with _making(making, scenario, lacking(scenario, copies=copies)) as m:
        ref = reference(scenario, m)
        if kind == "copies":
            rng = np.random.default_rng(LEARN_SEED)
            nominal = (noise_copy(ref, rng) for _ in range(LEARN_COPIES))
        elif kind == "loop":
            seeds = range(LEARN_SEED, LEARN_SEED + LEARN_RUNS)
            nominal = (m.run(_nominal(scenario, seed=s)).signals for s in seeds)
        else:
            nominal = iter([ref])
        names = [name for _, name, _ in load_file(scenario.dbc).monitored_signals()]
        accel = None if kind == "loop" else acceleration(ref, names)
        found = learn_each(ref, nominal, _margins(kind), accel, m)
    with atomic_write(path) as f:
        json.dump(found.to_json(), f)
    return found


def learn_each(
    ref: np.ndarray, nominal: Iterable[np.ndarray], margins, accel, making: Making
) -> Thresholds:
    """`learn_both` of the nominal patterns, one at a time as they come (each run or copy,
    its progress shown): each threshold is a margin times the largest statistic of any
    pattern plus one, so the largest of the patterns' own thresholds, the same numbers."""
    parts = []
    for x in nominal:
        began = time.perf_counter()
        parts.append(learn_both(ref, [x], *margins, accel=accel))
        making.learned((len(x) - 1) * SAMPLE_PERIOD, time.perf_counter() - began)
    coupling = None if accel is None else np.max([p.coupling for p in parts], axis=0)
    sums, cusum = (np.max([getattr(p, a) for p in parts], axis=0) for a in ("sums", "cusum"))
    return Thresholds(sums, cusum, coupling)
