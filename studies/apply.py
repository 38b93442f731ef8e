"""A diagnosis model fitted on a whole data set, saved, and applied to new run folders."""

from __future__ import annotations

import json
from pathlib import Path

import joblib
import numpy as np
import pyarrow.parquet as pq

from cosim.errors import ConfigError
from cosim.files import atomic_write
from cosim.measurement import noise_copy
from cosim.runfolder import MANIFEST
from diagnosis.features import RATES, RESIDUALS, layout_of, pattern_matrix, pattern_rows
from diagnosis.online.monitor import ALARMS, counter_alarms
from diagnosis.online.monitor import RATES as RATES_FILE
from faults.catalog import CATALOG
from scenarios.nominal import reference
from scenarios.plan import scenario_of
from scenarios.run import PLAN
from studies.report import pick

DEFAULT_METHOD = "Signature + SVM"


def save_model(ds, methods, path: Path) -> str:
    """Fits one method on every pattern of ``ds`` and saves it with what applying it needs."""
    names = methods or [DEFAULT_METHOD]
    if len(names) != 1:
        raise ConfigError("--save-model: name one method with --methods")
    layout = layout_of(ds)
    model = pick(names, layout)[names[0]].fit(pattern_matrix(ds), ds.label.astype(int))
    bundle = {
        "method": names[0],
        "model": model,
        "layout": layout,
        "signals": ds.signals,
        "messages": ds.messages,
        "trained_on": str(ds.path),
    }
    with atomic_write(path, "wb") as f:
        joblib.dump(bundle, f)
    return f"{names[0]} fitted on {len(ds)} patterns of {ds.path}; saved {path}"


def pattern(run: Path, layout, signals, messages) -> np.ndarray:
    """A run folder as one pattern row: its signals minus the nominal reference of its
    scenario, its message counts (the bus monitor's rates.parquet), the reference and its
    acceleration. A run whose loop had no sensor noise gets one noise copy, as the data set's
    patterns do; the alive-counter alarms come from its alarms.json."""
    manifest = run / MANIFEST
    if not manifest.exists() or not json.loads(manifest.read_text()).get("complete"):
        raise ConfigError(f"{run}: not a finished run folder (no complete manifest.json)")
    if not (run / RATES_FILE).exists():
        raise ConfigError(f"{run}: no {RATES_FILE}; run it with rbs run --monitor")
    scenario = scenario_of(json.loads((run / PLAN).read_text())).replace(faults=[])
    table = pq.read_table(run / "signals.parquet")
    x = np.column_stack([table.column(s).to_numpy() for s in signals])
    if not scenario.noise:
        x = noise_copy(x, np.random.default_rng(scenario.seed))
    ref = reference(scenario)
    sizes = {name: (series, length) for name, series, length in layout}
    k, w = sizes[RESIDUALS][1], sizes[RATES][1]
    if len(ref) != k or len(x) < k:
        raise ConfigError(f"{run}: {len(ref)} samples; the model was trained on {k}")
    rates = pq.read_table(run / RATES_FILE)
    counts = np.zeros((len(messages), w))
    for i, m in enumerate(messages):
        c = rates.column(m).to_numpy()[:w]
        counts[i, : len(c)] = c
    alarms = json.loads((run / ALARMS).read_text())
    counters = counter_alarms(alarms, messages, w)
    return pattern_rows(
        (x[:k] - ref).T[None], counts[None], counters[None], ref[None], signals, layout
    )


def apply_model(path: Path, run: Path) -> str:
    if not path.exists():
        raise ConfigError(f"--model {path}: no such file")
    bundle = joblib.load(path)
    row = pattern(run, bundle["layout"], bundle["signals"], bundle["messages"])
    label = int(bundle["model"].predict(row)[0])
    if label == 0:
        return f"{run}: nominal ({bundle['method']})"
    name = f"F{label}"
    what = CATALOG[name].description if name in CATALOG else ""
    return f"{run}: {name} {what} ({bundle['method']})"
