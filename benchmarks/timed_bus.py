"""The timed bus: what it costs and what it shows, measured in one run.

1. Real-time factor of Profile 1 on rbs_local on the ideal bus and on the timed bus at
   500 kbit/s (best of --repeat runs each, taken in turn).
2. The nominal bus load against the DBC's: the sum of frame bits over cycle time, divided by
   the bit rate, without stuff bits, with the most, and with the lengths the frames had.
3. F12, the babbling idiot, at increasing rates (Profile 2): the latency of the
   lower-priority messages (the plant's sensor frames; a frame still queued at the end
   counts with its wait so far), the share of their frames that got through and the bus
   load, plotted to a PNG.

Usage: python benchmarks/timed_bus.py [--seconds 1400] [--repeat 3] [--sweep-seconds 10]
                                      [--png runs/timed_bus.png]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from cosim.bus import BusSpec
from cosim.codec import load_file
from cosim.timedbus import DEFAULT_BITRATE, dbc_load
from plant.node import SENSORS
from scenarios.run import run
from scenarios.scenario import VEHICLE_DBC, load_scenario


def vehicle_db():
    return load_file(VEHICLE_DBC)


#: babbling frames a second on top of BattParam_ECU's ten
RATES = [0, 250, 500, 750, 1000, 1250, 1500, 1750, 2000, 2250, 2500, 3000, 4000, 6000]
#: the plant's sensor frames, the lowest priorities on the bus (IDs 0x40-0x48)
LOW = list(SENSORS)


def real_time_factors(seconds: float, repeat: int) -> tuple[dict[str, float], dict]:
    """Best real-time factor of the ideal and the timed bus, and the timed run's bus."""
    scenario = load_scenario("profile1").replace(duration=seconds)
    best = {"ideal": 0.0, "timed": 0.0}
    bus = {}
    for _ in range(repeat):
        for name, spec in (("ideal", BusSpec(bitrate=None)), ("timed", BusSpec())):
            with tempfile.TemporaryDirectory() as out:
                start = time.perf_counter()
                result = run(scenario, Path(out), spec)
                best[name] = max(best[name], seconds / (time.perf_counter() - start))
            if name == "timed":
                bus = result.summary["bus"]
    return best, bus


def sweep(seconds: float) -> list[dict]:
    """Profile 2 with F12 from the start at each rate: the bus's figures."""
    scenario = load_scenario("profile2").replace(duration=seconds)
    rows = []
    for rate in RATES:
        faults = [f"F12:onset=0,rate={rate}"] if rate else []
        bus = run(scenario.replace(faults=faults)).summary["bus"]
        low = [bus["messages"][m] for m in LOW]
        offered = sum(m["frames"] + m["dropped"] + m["unsent"] for m in low)
        # latency, with the frames still queued at the end counted at their wait so far
        waits = sum(
            (m["latency_mean_ms"] or 0) * m["frames"] + (m["waiting_mean_ms"] or 0) * m["unsent"]
            for m in low
        )
        rows.append(
            {
                "rate": rate,
                "load": bus["load"],
                "latency_mean_ms": waits / sum(m["frames"] + m["unsent"] for m in low),
                "latency_max_ms": max(
                    max(m["latency_max_ms"] or 0.0, m["waiting_max_ms"] or 0.0) for m in low
                ),
                "delivered": sum(m["frames"] for m in low) / offered,
                "babble_bits": bus["messages"]["BattParam_ECU"]["bits_per_frame"],
            }
        )
    return rows


def plot(rows: list[dict], nominal_load: float, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rates = [r["rate"] for r in rows]
    bits = np.nanmean([r["babble_bits"] for r in rows[1:]])
    full = (1.0 - nominal_load) * DEFAULT_BITRATE / bits  # the rate that fills the bus
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(7, 6.5))
    top.semilogy(rates, [r["latency_mean_ms"] for r in rows], "o-", label="mean")
    top.semilogy(rates, [r["latency_max_ms"] for r in rows], "s--", label="max")
    top.set_ylabel("sensor frames' latency (ms)\n(a frame still queued: its wait)")
    top.legend()
    bottom.plot(rates, [100 * r["delivered"] for r in rows], "o-", label="sensor frames delivered")
    bottom.plot(rates, [100 * r["load"] for r in rows], "s--", label="bus load")
    bottom.set_ylabel("%")
    bottom.set_xlabel("F12 babbling rate (BattParam_ECU frames/s)")
    bottom.legend()
    for ax in (top, bottom):
        ax.axvline(full, color="grey", lw=0.8)
        ax.grid(alpha=0.3)
    top.set_title(
        f"Babbling idiot on the timed bus ({DEFAULT_BITRATE / 1000:g} kbit/s): offered load "
        f"100 % at {full:.0f}/s",
        fontsize=10,
    )
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=120)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seconds", type=float, default=1400.0, help="Profile 1 run length")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each bus, best kept")
    parser.add_argument(
        "--sweep-seconds", type=float, default=10.0, help="Profile 2 run length per rate"
    )
    parser.add_argument("--png", type=Path, default=Path("runs/timed_bus.png"))
    args = parser.parse_args()

    rtf, bus = real_time_factors(args.seconds, args.repeat)
    print(f"Profile 1, {args.seconds:g} s simulated, rbs_local, best of {args.repeat}:")
    print(f"  ideal bus                {rtf['ideal']:6.1f}x real time")
    print(
        f"  timed bus at {bus['bitrate'] / 1000:g} kbit/s   {rtf['timed']:6.1f}x real time "
        f"({rtf['timed'] / rtf['ideal']:.2f} of the ideal bus's)"
    )
    db = vehicle_db()
    low, high = dbc_load(db, bus["bitrate"])
    measured = sum(
        m["bits_per_frame"] / db.codec(name).cycle_time for name, m in bus["messages"].items()
    )
    print("Nominal bus load:")
    peak = f"(peak {100 * bus['load_peak']:.1f} % in a 1 s window)"
    print(f"  measured                 {100 * bus['load']:5.1f} % {peak}")
    print(f"  DBC, no stuff bits       {100 * low:5.1f} %")
    print(f"  DBC, the most stuff bits {100 * high:5.1f} %")
    print(f"  DBC, measured lengths    {100 * measured / bus['bitrate']:5.1f} %")
    print(
        f"  latency mean {bus['latency_mean_ms']:.2f} ms, max {bus['latency_max_ms']:.2f} ms; "
        f"delayed {bus['delayed']}, dropped {bus['dropped']}"
    )
    rows = sweep(args.sweep_seconds)
    print(f"F12 from the start, Profile 2, {args.sweep_seconds:g} s each; the sensor frames:")
    print("  rate/s  load %  latency mean ms  max ms  delivered %")
    for r in rows:
        print(
            f"  {r['rate']:6d}  {100 * r['load']:6.1f}  {r['latency_mean_ms']:15.2f}  "
            f"{r['latency_max_ms']:6.1f}  {100 * r['delivered']:11.1f}"
        )
    plot(rows, rows[0]["load"], args.png)
    print(f"wrote {args.png}")


if __name__ == "__main__":
    main()
