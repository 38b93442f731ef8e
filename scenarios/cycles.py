"""Drive cycles: the CSV files in ``cycles/`` (see its SOURCES.md), the paper's two
profiles built from them, and any user CSV of ``time_s,speed_mps``."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from cosim.errors import ConfigError
from cosim.files import atomic_write

CYCLE_DIR = Path(__file__).resolve().parent / "cycles"
PROFILE_LENGTH = 1400.0
#: The paper's driver profiles (Figs. 11-12), rebuilt from public cycles: Profile 1 is UDDS,
#: Profile 2 HWFET then US06, each followed by standstill to 1400 s. Profiles 3 and 4 are not
#: the paper's: drive cycles that diagnosis is not trained on (NEDC; SC03 then NYCC), as long.
PROFILES = {
    "profile1": ("udds",),
    "profile2": ("hwfet", "us06"),
    "profile3": ("nedc",),
    "profile4": ("sc03", "nycc"),
}


class Cycle:
    """A speed trace, linearly interpolated, held at its last value after its end."""

    def __init__(self, name: str, time: np.ndarray, speed: np.ndarray):
        self.name = name
        self.time = np.asarray(time, dtype=float)
        self.values = np.asarray(speed, dtype=float)
        self.duration = float(self.time[-1])
        steps = np.diff(self.time)
        self._uniform = bool(np.allclose(steps, steps[0])) if len(steps) else False
        self._step = float(steps[0]) if self._uniform else 0.0
        self._t0 = float(self.time[0])  # Python floats below: no numpy scalar per call
        self._list = self.values.tolist()

    def speed(self, t: float) -> float:
        """Speed demanded at time t, m/s."""
        if not self._uniform:
            return float(np.interp(t, self.time, self.values))
        x = (t - self._t0) / self._step
        if x <= 0.0:
            return self._list[0]
        i = int(x)
        if i >= len(self._list) - 1:
            return self._list[-1]
        a = self._list[i]
        return a + (x - i) * (self._list[i + 1] - a)


def read_csv(path: Path) -> Cycle:
    """A cycle from a CSV file with columns time_s and speed_mps: at least two samples,
    finite numbers, time increasing, speeds not negative."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.DictReader(f))
    except IsADirectoryError:
        raise ConfigError(f"{path}: a folder, not a drive cycle CSV") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the drive cycle: {exc.strerror}") from None
    except (UnicodeDecodeError, csv.Error):
        raise ConfigError(f"{path}: not a text CSV file") from None
    if not rows or not {"time_s", "speed_mps"} <= set(rows[0]):
        raise ConfigError(f"{path}: a drive cycle needs the columns time_s,speed_mps")
    time, speed = np.empty(len(rows)), np.empty(len(rows))
    for i, r in enumerate(rows):
        try:
            time[i], speed[i] = float(r["time_s"]), float(r["speed_mps"])
        except (TypeError, ValueError):
            raise ConfigError(
                f"{path}: line {i + 2}: time_s and speed_mps must be numbers"
            ) from None
        if not (np.isfinite(time[i]) and np.isfinite(speed[i])):
            raise ConfigError(f"{path}: line {i + 2}: time_s and speed_mps must be finite")
        if speed[i] < 0:
            raise ConfigError(f"{path}: line {i + 2}: speed_mps = {speed[i]:g}: not negative")
        if i and time[i] <= time[i - 1]:
            raise ConfigError(f"{path}: line {i + 2}: time_s = {time[i]:g} must increase")
    if len(rows) < 2:
        raise ConfigError(f"{path}: a drive cycle needs two samples at least")
    return Cycle(path.stem, time, speed)


def write_csv(cycle: Cycle, path: Path) -> Path:
    """Writes ``cycle`` as a CSV of time_s,speed_mps that `read_csv` reads back exactly."""
    with atomic_write(path, newline="", encoding="utf-8") as f:
        f.write("time_s,speed_mps\n")
        f.writelines(
            f"{float(t)!r},{float(v)!r}\n" for t, v in zip(cycle.time, cycle.values, strict=True)
        )
    return Path(path)


def concatenate(name: str, cycles: list[Cycle], length: float | None = None) -> Cycle:
    """Cycles one after the other (each 1 s after the last ends), then standstill to length."""
    times, speeds, t0 = [], [], 0.0
    for c in cycles:
        times.append(c.time - c.time[0] + t0)
        speeds.append(c.values)
        t0 = times[-1][-1] + 1.0
    time, speed = np.concatenate(times), np.concatenate(speeds)
    if length is not None and time[-1] < length:
        extra = np.arange(time[-1] + 1.0, length + 0.5, 1.0)
        time, speed = np.concatenate([time, extra]), np.concatenate([speed, np.zeros(len(extra))])
    return Cycle(name, time, speed)


def builtin() -> list[str]:
    """Names of the built-in cycles and profiles."""
    return sorted([p.stem for p in CYCLE_DIR.glob("*.csv")] + list(PROFILES))


def load_cycle(spec: str, base: Path | None = None) -> Cycle:
    """A built-in cycle or profile by name, or a CSV by path (relative to ``base``)."""
    if spec in PROFILES:
        return concatenate(
            spec, [read_csv(CYCLE_DIR / f"{n}.csv") for n in PROFILES[spec]], PROFILE_LENGTH
        )
    if (CYCLE_DIR / f"{spec}.csv").exists():
        return read_csv(CYCLE_DIR / f"{spec}.csv")
    path = Path(spec)
    if base is not None and not path.is_absolute():
        path = base / path
    if path.suffix.lower() == ".csv" or path.exists():
        return read_csv(path)
    raise ConfigError(f"no drive cycle '{spec}': give a CSV path or one of {', '.join(builtin())}")
