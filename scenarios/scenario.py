"""Scenario files: what one run is. TOML, for example::

    name = "profile1"
    cycle = "profile1"        # a built-in cycle or profile, or a path to a CSV
    duration = 1400.0         # s, default: the cycle's length
    dt = 0.01                 # s, the lockstep tick
    seed = 1                  # every random number of the run comes from it
    noise = true              # sensor noise, variance 0.6 % of the signal's square
    grade = 0.0               # road grade, rad
    dbc = "my.dbc"            # the bus, default: the testbed's dbc/rbs.dbc

    faults = ["F9:onset=100"] # faults of Table 2 by name, with parameters (`rbs faults`)

    [parameters]              # plant FMU parameters, by name
    battery_soc_init = 0.6

A bad file gets one line naming the file, the field and what is wrong.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from cosim.errors import ConfigError
from scenarios.cycles import Cycle, load_cycle

SCENARIO_DIR = Path(__file__).resolve().parent
#: The testbed's bus: Table 1 of the paper and what closes the loop (see the README).
VEHICLE_DBC = SCENARIO_DIR.parent / "dbc" / "rbs.dbc"
FIELDS = {
    "name",
    "cycle",
    "duration",
    "dt",
    "seed",
    "noise",
    "grade",
    "parameters",
    "faults",
    "dbc",
}


@dataclass
class Scenario:
    """One run: drive cycle, length, tick, seed, noise, plant parameters, faults."""

    name: str
    cycle: Cycle
    duration: float
    dt: float = 0.01
    seed: int = 0
    noise: bool = True
    grade: float = 0.0
    parameters: dict[str, float] = field(default_factory=dict)
    faults: list[str] = field(default_factory=list)  # NAME[:param=value,...], see rbs faults
    source: Path | None = None
    dbc: Path = VEHICLE_DBC

    @property
    def n_ticks(self) -> int:
        """Ticks 0 .. duration/dt inclusive, so the last sample is at t = duration."""
        return round(self.duration / self.dt) + 1

    def describe(self) -> dict[str, Any]:
        """A JSON-able record of the scenario, for the manifest."""
        d = asdict(self)
        d["cycle"] = self.cycle.name
        d["source"] = str(self.source) if self.source else None
        d["dbc"] = str(self.dbc)
        return d

    def replace(self, **changes) -> Scenario:
        return Scenario(**{**self.__dict__, **changes})


def _number(path: Path, key: str, value: Any, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{path}: field '{key}': must be a number, got {value!r}")
    if positive and value <= 0:
        raise ConfigError(f"{path}: field '{key}': must be positive, got {value!r}")
    return float(value)


def check_faults(specs: list[str], where: str) -> None:
    """Each fault spec names a fault and valid parameters; a ConfigError says which not."""
    from faults.catalog import make

    for spec in specs:
        try:
            make(spec)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None


def builtin_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def resolve(spec: str | Path) -> Path:
    """A scenario file by path, or a built-in one by name."""
    path = Path(spec)
    if path.suffix != ".toml" and (SCENARIO_DIR / f"{spec}.toml").exists():
        return SCENARIO_DIR / f"{spec}.toml"
    if not path.exists():
        raise ConfigError(
            f"no scenario '{spec}': give a .toml path or one of {', '.join(builtin_scenarios())}"
        )
    return path


def load_scenario(spec: str | Path) -> Scenario:
    """Reads and checks a scenario file."""
    path = resolve(spec)
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - FIELDS)
    if unknown:
        raise ConfigError(
            f"{path}: unknown field '{unknown[0]}'; fields: {', '.join(sorted(FIELDS))}"
        )
    if "cycle" not in data:
        raise ConfigError(f"{path}: field 'cycle' is missing")
    if not isinstance(data["cycle"], str):
        raise ConfigError(f"{path}: field 'cycle': must be a name or a CSV path")
    try:
        cycle = load_cycle(data["cycle"], base=path.parent)
    except ConfigError as exc:
        raise ConfigError(f"{path}: field 'cycle': {exc}") from None
    params = data.get("parameters", {})
    if not isinstance(params, dict):
        raise ConfigError(f"{path}: field 'parameters': must be a table of name = number")
    faults = data.get("faults", [])
    if not isinstance(faults, list) or not all(isinstance(f, str) for f in faults):
        raise ConfigError(
            f'{path}: field \'faults\': must be a list of fault names, as "F9" or "F9:onset=100"'
        )
    check_faults(faults, f"{path}: field 'faults'")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"{path}: field 'seed': must be a non-negative integer, got {seed!r}")
    noise = data.get("noise", True)
    if not isinstance(noise, bool):
        raise ConfigError(f"{path}: field 'noise': must be true or false, got {noise!r}")
    scenario = Scenario(
        name=run_name(str(data.get("name", path.stem)), f"{path}: field 'name'"),
        cycle=cycle,
        duration=_number(path, "duration", data.get("duration", cycle.duration), positive=True),
        dt=_number(path, "dt", data.get("dt", 0.01), positive=True),
        seed=seed,
        noise=noise,
        grade=_number(path, "grade", data.get("grade", 0.0)),
        parameters={k: _number(path, f"parameters.{k}", v) for k, v in params.items()},
        faults=faults,
        source=path,
        dbc=_dbc(path, data.get("dbc")),
    )
    if abs(round(0.1 / scenario.dt) * scenario.dt - 0.1) > 1e-12:
        raise ConfigError(
            f"{path}: field 'dt': must divide the 0.1 s sampling period, got {scenario.dt}"
        )
    return scenario


def _dbc(path: Path, value: Any) -> Path:
    if value is None:
        return VEHICLE_DBC
    if not isinstance(value, str) or not value:
        raise ConfigError(f"{path}: field 'dbc': must be the path of a DBC file, got {value!r}")
    dbc = path.parent / value
    if not dbc.is_file():
        raise ConfigError(f"{path}: field 'dbc': no such file {dbc}")
    return dbc


def run_name(name: str, where: str) -> str:
    """A scenario's name as it becomes a folder name (runs/NAME): one path component, not
    empty, not '.' or '..'."""
    bad = not name or name in (".", "..") or any(c in name for c in "/\\\0")
    if bad or name != name.strip() or len(name.encode()) > 200:
        raise ConfigError(
            f"{where}: must be a plain name (no path separators, not empty, at most 200 bytes), "
            f"got {name!r}"
        )
    return name
