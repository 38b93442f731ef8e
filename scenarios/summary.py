"""The run summary as a person reads it: the plant's figures, the timed bus's, and what the
bus monitor heard."""

from __future__ import annotations

from cosim.codec import Database
from cosim.timedbus import dbc_load


def bus_text(bus: dict, db: Database, worst: int = 4) -> str:
    """The timed bus's figures: load against the DBC's, latency, and the frames that came
    late, were dropped or never went."""
    low, high = dbc_load(db, bus["bitrate"])
    lines = [
        f"  bus {bus['bitrate'] / 1000:g} kbit/s: load {100 * bus['load']:.1f} %, peak "
        f"{100 * bus['load_peak']:.1f} % in a 1 s window",
        f"    (the DBC's cycle times give {100 * low:.1f} % without stuff bits, "
        f"{100 * high:.1f} % with the most)",
    ]
    if bus["frames"]:
        slowest = max(bus["messages"].items(), key=lambda m: m[1]["latency_max_ms"] or 0)
        lines.append(
            f"  latency mean {bus['latency_mean_ms']:.2f} ms, max {bus['latency_max_ms']:.2f} ms "
            f"({slowest[0]}); frames delayed past their tick {bus['delayed']}, dropped "
            f"{bus['dropped']}, left queued {bus['unsent']}"
        )
    late = [
        (name, m)
        for name, m in bus["messages"].items()
        if m["delayed"] or m["dropped"] or m["unsent"]
    ]
    late.sort(key=lambda item: -(item[1]["delayed"] + item[1]["dropped"] + item[1]["unsent"]))
    for name, m in late[:worst]:
        mean = "-" if m["latency_mean_ms"] is None else f"{m['latency_mean_ms']:.2f} ms"
        oldest = f" (waiting up to {m['waiting_max_ms']:.0f} ms)" if m["unsent"] else ""
        lines.append(
            f"    {name:<24} {m['frames']:>7} sent, latency mean {mean}, delayed "
            f"{m['delayed']}, dropped {m['dropped']}, queued {m['unsent']}{oldest}"
        )
    return "\n".join(lines)


def heard_text(monitor: dict) -> str:
    """What the bus monitor measured of the bus from the frames it heard."""
    late = monitor["late_ms"]
    worst = max(late.items(), key=lambda j: j[1]) if late else ("-", 0.0)
    return (
        f"    heard: load {100 * monitor['bus_load']:.1f} % at {monitor['bitrate'] / 1000:g} "
        f"kbit/s (max {100 * monitor['bus_load_max']:.1f} % in 1 s), a frame up to "
        f"{worst[1]:.2f} ms later than its cycle ({worst[0]})"
    )


def summary_text(plant: dict) -> str:
    """The run summary's figures, a line each."""
    if not plant:
        return "  no summary of the plant (its node did not share the run folder)"
    lines = []
    if plant.get("speed_rms_error_kmh") is not None:
        lines.append(
            f"  speed tracking RMS error {plant['speed_rms_error_kmh']:.2f} km/h over "
            f"{plant['distance_km']:.2f} km"
        )
    lines.append(
        f"  SOC {100 * plant['soc_start']:.1f} % -> {100 * plant['soc_end']:.1f} % "
        f"(range {100 * plant['soc_min']:.1f}-{100 * plant['soc_max']:.1f} %)"
    )
    if plant.get("regeneration_share") is not None:
        lines.append(
            f"  braking energy {plant['braking_energy_kJ']:.0f} kJ, "
            f"{100 * plant['regeneration_share']:.0f} % of it regenerated into the battery"
        )
    lines.append(f"  fuel {1000 * plant['fuel_kg']:.0f} g, engine on {plant['engine_on_s']:.0f} s")
    return "\n".join(lines)
