"""``rbs plot RUN|TRACE``: what a person looks at first, as a PNG.

Four panels over the run's time: the demanded and the actual vehicle speed; the state of
charge; the motor, engine and friction-brake torque demands; the frames of every message in
each 1 s window. A fault's onset is a line across them all and the first alarm of each test
and message a mark. From a run folder (signals.parquet, its plan's drive cycle, its ledger
and the monitor's files) or from any trace, decoded by the DBC and sampled every 0.1 s.
Only the parser is made at import (``rbs --help``): numpy, python-can and matplotlib load
when a plot is drawn.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.errors import ConfigError
from cosim.files import save_figure

if TYPE_CHECKING:
    from cosim.codec import Database

SPEED, SOC = "Vehicle_Speed", "Battery_SOC"
TORQUES = (
    "Motor1_Torque_Demand",
    "Motor2_Torque_Demand",
    "Engine_Torque_Demand",
    "Wheel_Brake_Torque_Demand",
)


def add_plot_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "plot",
        help="draw a run or a trace: speeds, SOC, torques, message rates, fault and alarms",
        description="Draw a run folder or a bus trace as a PNG: the demanded and actual "
        "speed, the state of charge, the torque demands, every message's frames per 1 s, the "
        "fault's onset and the first alarm of each test and message. Writes the PNG beside "
        "the run (RUN.png; a trace's: NAME.png beside it) and prints its path.",
    )
    p.add_argument("source", type=Path, metavar="RUN|TRACE", help="a run folder or a trace file")
    p.add_argument(
        "--signals", nargs="+", metavar="NAME", help="more signals, in a panel of their own"
    )
    p.add_argument("--dbc", type=Path, metavar="FILE", help="the DBC of a trace's frames")
    p.add_argument("--out", type=Path, metavar="FILE.png", help="where the PNG goes")
    p.set_defaults(func=_plot)


def _plot(args: argparse.Namespace) -> int:
    from cosim.codec import load_file
    from cosim.traces import READERS
    from scenarios.scenario import VEHICLE_DBC

    source: Path = args.source
    if source.is_dir():
        data = _from_run(source)
        out = args.out or source.with_name(f"{source.name}.png")
    elif source.suffix.lower() in READERS:
        folder = source.resolve().parent
        data = _from_trace(source, load_file(args.dbc or VEHICLE_DBC))
        data.update(_marks(folder) if (folder / "manifest.json").exists() else {})
        inside = (folder / "manifest.json").exists()
        out = args.out or (
            folder.with_name(f"{folder.name}-{source.stem}.png")
            if inside
            else source.with_suffix(".png")
        )
    else:
        raise ConfigError(f"{source}: neither a run folder nor a trace ({', '.join(READERS)})")
    for name in args.signals or []:
        if name not in data["signals"]:
            raise ConfigError(f"--signals: no signal '{name}' in {source}")
    draw(data, args.signals or [], out, title=str(source))
    print(out)
    return 0


def _from_run(run: Path) -> dict:
    import numpy as np
    import pyarrow.parquet as pq

    from scenarios.plan import scenario_of

    if not (run / "signals.parquet").exists():
        raise ConfigError(f"{run}: not a run folder (no signals.parquet)")
    table = pq.read_table(run / "signals.parquet")
    t = table.column("time").to_numpy()
    signals = {n: table.column(n).to_numpy() for n in table.column_names if n != "time"}
    demand = None
    if (run / "plan.json").exists():
        cycle = scenario_of(json.loads((run / "plan.json").read_text())).cycle
        demand = np.array([cycle.speed(x) for x in t])
    rates = {}
    if (run / "rates.parquet").exists():
        r = pq.read_table(run / "rates.parquet")
        rates = {n: (r.column("time").to_numpy(), r.column(n).to_numpy()) for n in r.column_names}
        rates.pop("time", None)
    return {"t": t, "signals": signals, "demand": demand, "rates": rates, **_marks(run)}


def _from_trace(trace: Path, db: Database) -> dict:
    """Every signal of the DBC sampled every 0.1 s (held between frames), the frames of
    every message per 1 s window."""
    import numpy as np

    from cosim.measurement import SAMPLE_PERIOD
    from cosim.traces import read

    values: dict[str, float] = {}
    rows: list[dict] = []
    counts: dict[str, dict[int, int]] = {}
    next_sample = 0.0
    for frame in read(trace):
        while frame.timestamp >= next_sample:
            rows.append(dict(values))
            next_sample = len(rows) * SAMPLE_PERIOD
        codec = db.by_id.get((frame.arbitration_id, frame.is_extended_id))
        if codec is None:
            continue
        try:
            codec.decode_into(frame.data, values)
        except ValueError:
            continue
        window = counts.setdefault(codec.name, {})
        w = int(frame.timestamp)
        window[w] = window.get(w, 0) + 1
    if not rows:
        raise ConfigError(f"{trace}: no frame of {db.name}'s messages")
    names = sorted({k for r in rows for k in r})
    signals = {n: np.array([r.get(n, np.nan) for r in rows]) for n in names}
    t = np.arange(len(rows)) * SAMPLE_PERIOD
    rates = {}
    whole = int(len(rows) * SAMPLE_PERIOD)  # the last window the trace covers in full
    for name, c in counts.items():
        w = np.arange(min(max(c) + 1, whole))
        rates[name] = (w + 1.0, np.array([c.get(i, 0) for i in w], float))
    demand = signals.get("Vehicle_Speed_Demand")
    return {
        "t": t,
        "signals": signals,
        "demand": demand,
        "rates": rates,
        "onsets": [],
        "alarms": [],
    }


def _marks(run: Path) -> dict:
    """The faults' onsets and the first alarm of each test and message, of a run folder."""
    onsets = []
    if (run / "faults.json").exists():
        onsets = [(f["onset"], f["fault"]) for f in json.loads((run / "faults.json").read_text())]
    alarms, seen = [], set()
    for name in ("alarms.json", "residual_alarms.json"):
        path = run / name
        for a in json.loads(path.read_text()) if path.exists() else []:
            if (a["test"], a["message"]) not in seen:
                seen.add((a["test"], a["message"]))
                alarms.append((a["time"], f"{a['test']} {a['message']}"))
    return {"onsets": onsets, "alarms": sorted(alarms)}


def draw(data: dict, extra: list[str], out: Path, title: str) -> Path:
    import matplotlib.pyplot as plt
    import numpy as np

    s, t = data["signals"], data["t"]
    n = 4 + bool(extra)
    fig, axes = plt.subplots(n, 1, figsize=(11, 2.3 * n + 1), sharex=True)
    ax = axes[0]
    if SPEED in s:
        ax.plot(t, 3.6 * s[SPEED], lw=0.8, label="vehicle speed")
    if data["demand"] is not None:
        ax.plot(t, 3.6 * data["demand"], lw=0.8, ls="--", label="demanded")
    ax.set_ylabel("km/h")
    if SOC in s:  # from its first frame on (a signal whose message has not come reads 0)
        soc, start = s[SOC], int(np.argmax(s[SOC] != 0)) if np.any(s[SOC] != 0) else 0
        axes[1].plot(t[start:], 100 * soc[start:], lw=0.8, color="tab:green")
    axes[1].set_ylabel("SOC (%)")
    for name in TORQUES:
        if name in s:
            axes[2].plot(t, s[name], lw=0.6, label=name.replace("_Torque_Demand", ""))
    axes[2].set_ylabel("torque demand (N.m)")
    for name, (wt, counts) in sorted(data["rates"].items()):
        usual = float(np.median(counts)) or 1.0  # each message against its own usual rate
        share = counts / usual
        odd = np.any(np.abs(share[1:-1] - 1) > 0.05)
        style = {"lw": 0.8, "label": name} if odd else {"lw": 0.4, "color": "0.7"}
        axes[3].step(wt, share, where="post", **style)
    axes[3].set(ylabel="frames per 1 s / usual", yscale="log")
    for name in extra:
        axes[4].plot(t, s[name], lw=0.7, label=name)
    for a in axes:
        for onset, _ in data["onsets"]:
            a.axvline(onset, color="k", lw=1)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=6, loc="upper right", ncol=4)
    for when, what in data["alarms"][:40]:
        axes[3].plot([when], [0.5], marker="^", color="red", ms=5)
        axes[3].annotate(what, (when, 0.55), fontsize=5, rotation=90, color="red", va="bottom")
    for onset, fault in data["onsets"]:
        axes[0].annotate(f"{fault} onset", (onset, axes[0].get_ylim()[1]), fontsize=7, va="top")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return save_figure(fig, out)
