"""Th_low and Th_high of the message-rate test, learned from a nominal run and cached."""

from __future__ import annotations

import hashlib
import json

from cosim.codec import load
from cosim.files import atomic_write
from cosim.paths import cache_dir
from diagnosis.monitor import BusMonitor

#: A nominal stretch long enough to see every message's windows settle.
LEARN_SECONDS = 30.0


def thresholds(scenario) -> dict[str, tuple[int, int]]:
    """The message-rate thresholds for a scenario's bus (its DBC and tick), learned from a
    nominal run of that scenario without faults, and cached."""
    from scenarios.run import run

    db = load()
    key = hashlib.sha256(db.path.read_bytes() + repr((scenario.dt, LEARN_SECONDS)).encode())
    path = cache_dir() / "monitor" / f"rates-{key.hexdigest()[:16]}.json"
    if path.exists():
        return {k: tuple(v) for k, v in json.loads(path.read_text()).items()}
    learner = BusMonitor(db)
    run(scenario.replace(faults=[], duration=LEARN_SECONDS), observers=[learner])
    learned = learner.learned()
    with atomic_write(path) as f:
        json.dump(learned, f, indent=1)
    return learned
