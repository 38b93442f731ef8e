"""What the bus monitor compares with, made by running a scenario without faults, and cached:
the message rates of a nominal run (Th_low, Th_high), the nominal reference of the residual
test, and the residual tests' thresholds learned from noise copies of that reference (or from
nominal runs with the noise in the loop).

Every cache entry is keyed by what made it: the code that runs the testbed (the Python
sources of the kernel, the ECUs, the plant, the faults, the scenarios and the online
monitor), the plant FMU's SHA-256, the DBC's text, the drive cycle's samples, the
scenario's fields that shape the run and the learning settings. Edit any of them and the
entry is made anew; `rbs cache info` and `rbs cache clear` show and empty the cache.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from cosim.bus import BusSpec
from cosim.codec import load_file
from cosim.files import atomic_write
from cosim.measurement import noise_copy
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
from scenarios.run import run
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
        load_file(scenario.dbc).sha256.encode(),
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
    nominal = scenario.replace(faults=[], duration=LEARN_SECONDS)
    return _path("monitor", "rates", key(nominal, "rates", bitrate), ".json")


def rate_thresholds(
    scenario: Scenario, bitrate: int | None = DEFAULT_BITRATE
) -> dict[str, tuple[int, int]]:
    """Th_low and Th_high of the message-rate test for a scenario's bus (its DBC, tick and
    bit rate, None for the ideal bus), learned from a nominal run of that scenario without
    faults on an in-process bus."""
    nominal = scenario.replace(faults=[], duration=LEARN_SECONDS)
    path = rates_path(scenario, bitrate)
    found = _read_json(path)
    if isinstance(found, dict):
        return {k: tuple(v) for k, v in found.items()}
    learner = BusMonitor(load_file(scenario.dbc))
    run(
        nominal,
        bus=BusSpec(bitrate=bitrate),
        observers=[learner],
    )
    learned = learner.learned()
    with atomic_write(path) as f:
        json.dump(learned, f, indent=1)
    return learned


def reference(scenario: Scenario) -> np.ndarray:
    """S1..S25 of the scenario run without faults and without sensor noise (samples x
    signals)."""
    path = _path("residuals", "reference", key(scenario, "reference"), ".npy")
    try:
        return np.load(path)
    except (OSError, ValueError, EOFError):
        pass
    # nominal frames fit their ticks on the timed bus: the ideal bus gives the same signals
    result = run(scenario.replace(faults=[], noise=False), bus=BusSpec(bitrate=None))
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "wb") as f:
        np.save(f, result.signals)
    return result.signals


def residual_thresholds(scenario: Scenario, copies: bool = True) -> Thresholds:
    """The thresholds of a scenario's residual tests (T_i of eq. 26, H_i of the CUSUM, C_i of
    the coupling test), learned from nominal patterns of the kind the tests will see: with
    ``copies``, noise copies of the reference (the data set's patterns, ``LEARN_COPIES`` of
    them); else nominal runs of the scenario as it is, with the sensor noise in the loop if it
    has any (``LEARN_RUNS`` seeds), or the reference itself if not. With the noise in the
    loop there is no coupling test: the car's wandering from the reference moves with the
    acceleration too, and its margin there has not been measured."""
    kind = "copies" if copies else ("loop" if scenario.noise else "clean")
    margins = LOOP_MARGINS if kind == "loop" else (MARGIN, CUSUM_MARGIN)
    spec = (WINDOW, FLOOR, *margins, DELTA, CUSUM_FLOORS, kind, LEARN_SEED)
    if kind != "loop":
        spec += (COUPLING_WINDOWS, COUPLING_FLOOR, COUPLING_MARGIN)
    spec += {"copies": (LEARN_COPIES,), "loop": (LEARN_RUNS,), "clean": ()}[kind]
    path = _path("residuals", "thresholds", key(scenario, "thresholds", *spec), ".json")
    found = _read_json(path)
    if isinstance(found, dict):
        return Thresholds.from_json(found)
    ref = reference(scenario)
    if kind == "copies":
        rng = np.random.default_rng(LEARN_SEED)
        nominal = [noise_copy(ref, rng) for _ in range(LEARN_COPIES)]
    elif kind == "loop":
        nominal = [
            run(scenario.replace(faults=[], seed=LEARN_SEED + i)).signals for i in range(LEARN_RUNS)
        ]
    else:
        nominal = [ref]
    names = [name for _, name, _ in load_file(scenario.dbc).monitored_signals()]
    accel = None if kind == "loop" else acceleration(ref, names)
    found = learn_both(ref, nominal, *margins, accel=accel)
    with atomic_write(path) as f:
        json.dump(found.to_json(), f)
    return found
