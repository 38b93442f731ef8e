"""A test bench for the plant alone: standard open-loop manoeuvres, as on a chassis
dynamometer, each driving the FMU's actuator inputs from a small rule and recording its
outputs. They characterise the vehicle (0-100 km/h time, coast-down, regenerative braking
recovery, motor heating) before any controller is in the loop. The manoeuvres themselves
are `plant.manoeuvres`, which ``rbs plant --help`` lists without loading fmpy or numpy.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cosim.files import atomic_write, save_figure
from plant.instance import Plant
from plant.manoeuvres import KMH, MANOEUVRES, Manoeuvre

#: Outputs every manoeuvre records.
RECORDED = (
    "vehicle_speed",
    "vehicle_acceleration",
    "battery_soc",
    "battery_current",
    "battery_voltage",
    "battery_loss_power",
    "battery_ocv",
    "battery_temperature",
    "engine_speed",
    "engine_torque",
    "motor1_speed",
    "motor1_torque",
    "motor2_speed",
    "motor2_torque",
    "motor2_heat_index",
    "motor2_torque_max",
    "wheel_torque",
    "brake_torque",
    "clutch_output_speed",
)


@dataclass
class Record:
    """Time series of one manoeuvre."""

    name: str
    time: np.ndarray
    signals: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]


def run(
    m: Manoeuvre,
    fmu: Path | None = None,
    step: float = 0.01,
    record: Sequence[str] = RECORDED,
    parameters: Mapping[str, float] | None = None,
) -> Record:
    """Runs one manoeuvre on a fresh plant instance."""
    n_max = int(round(m.duration / step))
    rows = np.empty((n_max + 1, len(record)))
    times = np.empty(n_max + 1)
    with Plant(fmu, parameters={**m.parameters, **(parameters or {})}, step=step) as plant:
        index = [plant.output_index(name) for name in record]
        y = plant.outputs()
        rows[0], times[0] = y[index], plant.time
        n = 0
        while n < n_max:
            commands = m.control(plant)
            if commands is None:
                break
            plant.set(**commands)
            plant.step()
            n += 1
            rows[n], times[n] = y[index], plant.time
    return Record(m.name, times[: n + 1], {k: rows[: n + 1, i] for i, k in enumerate(record)})


# -- figures of merit --------------------------------------------------------------------------


def _crossing(t: np.ndarray, x: np.ndarray, level: float) -> float:
    above = np.nonzero(x >= level)[0] if x[0] < level else np.nonzero(x <= level)[0]
    return float(t[above[0]]) if above.size else math.nan


def summary(r: Record, fmu_mass: float | None = None) -> str:
    """One line of figures for a finished manoeuvre."""
    t, v = r.time, r["vehicle_speed"]
    if r.name == "acceleration":
        t100, t50 = _crossing(t, v, 100 * KMH), _crossing(t, v, 50 * KMH)
        return f"0-100 km/h in {t100:.2f} s (0-50 km/h {t50:.2f} s)"
    if r.name == "coastdown":
        return (
            f"100 -> 50 km/h in {_crossing(t, v, 50 * KMH):.1f} s, "
            f"deceleration at 100 km/h {-r['vehicle_acceleration'][1]:.3f} m/s2"
        )
    if r.name == "regen":
        energy = float(np.sum(-(r["battery_voltage"] * r["battery_current"])[1:]) * (t[1] - t[0]))
        kinetic = 0.5 * (fmu_mass or math.nan) * v[0] ** 2
        return (
            f"stopped in {t[-1]:.1f} s; {energy / 1e3:.1f} kJ into the battery = "
            f"{100 * energy / kinetic:.0f} % of the kinetic energy, "
            f"SOC {100 * r['battery_soc'][0]:.2f} -> {100 * r['battery_soc'][-1]:.2f} %"
        )
    if r.name == "heat":
        h, tq = r["motor2_heat_index"], r["motor2_torque"]
        i90 = int(np.searchsorted(t, 90.0))
        return (
            f"motor2 heat index 0 -> {h[i90]:.2f} at full command, torque {tq[1]:.0f} -> "
            f"{tq[i90]:.0f} N.m; at 40 % it falls to {h[-1]:.2f}"
        )
    return ""


def write_csv(r: Record, path: Path) -> None:
    """Writes a record as CSV (time first), atomically."""
    names = list(r.signals)
    with atomic_write(path, newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", *names])
        for i, t in enumerate(r.time):
            w.writerow([f"{t:.3f}", *(f"{r.signals[n][i]:.6g}" for n in names)])


def plot(records: Sequence[Record], path: Path) -> None:
    """One panel per manoeuvre, saved as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(12, 8), constrained_layout=True)
    for ax, r in zip(axes.flat, records, strict=False):
        ax.set_title(f"{r.name}: {MANOEUVRES[r.name].description}", fontsize=9)
        ax.set_xlabel("time (s)")
        if r.name == "heat":
            ax.plot(r.time, r["motor2_torque"], label="motor2 torque (N.m)")
            ax.plot(r.time, r["motor2_torque_max"], "--", label="available (N.m)")
            ax2 = ax.twinx()
            ax2.plot(r.time, r["motor2_heat_index"], "C3", label="heat index")
            ax2.set_ylabel("heat index")
            ax2.legend(loc="center right")
        else:
            ax.plot(r.time, r["vehicle_speed"] * 3.6, label="speed (km/h)")
            ax2 = ax.twinx()
            ax2.plot(r.time, 100 * r["battery_soc"], "C2", label="SOC (%)")
            ax2.set_ylabel("SOC (%)")
            ax2.legend(loc="center right")
        ax.legend(loc="upper left")
    save_figure(fig, path, dpi=100)
