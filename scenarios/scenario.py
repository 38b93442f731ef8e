"""Scenario files: what one run is. TOML, for example::

    name = "profile1"
    cycle = "profile1"        # a built-in cycle or profile, or a path to a CSV
    duration = 1400.0         # s, default: the cycle's length
    dt = 0.01                 # s, the lockstep tick
    seed = 1                  # every random number of the run comes from it
    noise = true              # sensor noise, variance 0.6 % of the signal's square
    grade = 0.0               # road grade, rad
    dbc = "my.dbc"            # the bus, default: the testbed's dbc/rbs.dbc
    max_speed = 70.0          # m/s: a cycle faster than this is refused

    faults = ["F9:onset=100"] # faults of Table 2 by name, with parameters (`rbs faults`)
    external = ["bcu"]        # nodes left out: your own ECU sends their messages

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
from faults.catalog import make
from scenarios.cycles import Cycle, load_cycle
from scenarios.nodes import NODES

SCENARIO_DIR = Path(__file__).resolve().parent
#: The longest run: ten days of simulated time, in seconds.
HORIZON = 864_000.0
#: The drive cycle's highest speed unless a scenario says otherwise (its max_speed), m/s.
MAX_SPEED = 70.0
MAX_GRADE = 0.5  # rad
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
    "external",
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
    #: nodes the testbed leaves out: whatever sends their DBC messages takes their place
    external: list[str] = field(default_factory=list)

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
        if not self.external:
            del d["external"]  # a run of the testbed's nodes alone is recorded as before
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
    for spec in specs:
        try:
            make(spec)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None


def check_external(names: list[str], where: str) -> None:
    """External nodes are nodes of a run, each named once."""
    for i, name in enumerate(names):
        if name not in NODES:
            raise ConfigError(f"{where}: no node '{name}'; nodes: {', '.join(NODES)}")
        if name in names[:i]:
            raise ConfigError(f"{where}: node '{name}' is named twice")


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
    """Reads and checks a scenario file: every field and every sample of its drive cycle,
    each fault and its parameters; a bad one gets one line naming the file and the field."""
    path = resolve(spec)
    data = _read(path)
    cycle = _cycle(path, data)
    top = _number(path, "max_speed", data.get("max_speed", MAX_SPEED), positive=True)
    if cycle.values.max() > top:
        raise ConfigError(
            f"{path}: field 'cycle': a speed of {cycle.values.max():g} m/s, above max_speed = "
            f"{top:g} m/s (set max_speed in the scenario if it is meant)"
        )
    params = data.get("parameters", {})
    if not isinstance(params, dict):
        raise ConfigError(f"{path}: field 'parameters': must be a table of name = number")
    faults = data.get("faults", [])
    if not isinstance(faults, list) or not all(isinstance(f, str) for f in faults):
        raise ConfigError(
            f'{path}: field \'faults\': must be a list of fault names, as "F9" or "F9:onset=100"'
        )
    check_faults(faults, f"{path}: field 'faults'")
    external = data.get("external", [])
    if not isinstance(external, list) or not all(isinstance(n, str) for n in external):
        raise ConfigError(f"{path}: field 'external': must be a list of node names, as \"bcu\"")
    check_external(external, f"{path}: field 'external'")
    noise = data.get("noise", True)
    if not isinstance(noise, bool):
        raise ConfigError(f"{path}: field 'noise': must be true or false, got {noise!r}")
    grade = _number(path, "grade", data.get("grade", 0.0))
    if abs(grade) > MAX_GRADE:
        raise ConfigError(f"{path}: field 'grade': {grade:g} rad is steeper than {MAX_GRADE} rad")
    return Scenario(
        name=run_name(str(data.get("name", path.stem)), f"{path}: field 'name'"),
        cycle=cycle,
        duration=check_duration(
            _number(path, "duration", data.get("duration", cycle.duration), positive=True),
            f"{path}: field 'duration'",
        ),
        dt=_tick(path, data.get("dt", 0.01)),
        seed=check_seed(data.get("seed", 0), f"{path}: field 'seed'"),
        noise=noise,
        grade=grade,
        parameters={k: _number(path, f"parameters.{k}", v) for k, v in params.items()},
        faults=faults,
        source=path,
        dbc=_dbc(path, data.get("dbc")),
        external=external,
    )


def _read(path: Path) -> dict:
    if path.is_dir():
        raise ConfigError(f"{path}: a folder, not a scenario file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a text file (a scenario is TOML)") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the scenario: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - FIELDS)
    if unknown:
        raise ConfigError(
            f"{path}: unknown field '{unknown[0]}'; fields: {', '.join(sorted(FIELDS))}"
        )
    return data


def _cycle(path: Path, data: dict) -> Cycle:
    if "cycle" not in data:
        raise ConfigError(f"{path}: field 'cycle' is missing")
    if not isinstance(data["cycle"], str):
        raise ConfigError(f"{path}: field 'cycle': must be a name or a CSV path")
    try:
        return load_cycle(data["cycle"], base=path.parent)
    except ConfigError as exc:
        raise ConfigError(f"{path}: field 'cycle': {exc}") from None


def _tick(path: Path, value: Any) -> float:
    dt = _number(path, "dt", value, positive=True)
    if dt < 1e-4 or abs(round(0.1 / dt) * dt - 0.1) > 1e-12:
        raise ConfigError(
            f"{path}: field 'dt': must divide the 0.1 s sampling period (0.1 ms at least), got {dt}"
        )
    return dt


def check_duration(value: float, where: str) -> float:
    """A run's length: positive, finite and at most `HORIZON` seconds."""
    if not 0 < value <= HORIZON:
        raise ConfigError(
            f"{where}: must be a positive number of seconds up to {HORIZON:g}, got {value:g}"
        )
    return value


def check_seed(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < 2**63:
        raise ConfigError(f"{where}: must be an integer from 0 to 2**63 - 1, got {value!r}")
    return value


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
