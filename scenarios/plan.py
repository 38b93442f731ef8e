"""The run plan: a scenario made into everything its run is, built once and handed to all.

`build` makes a `RunPlan` from a `Scenario`: the bus's DBC as a `cosim.codec.Database`, the
plant FMU (built from its C sources if the cache has none), the vehicle as the scenario
builds it (every plant parameter, faults aside), the controllers' calibration from it, the
fault scripts' specs with the plant parameters they set before the first step, and the
plant parameters the run starts with. Every input is checked here, before any node runs.

A plan is also a record (`RunPlan.record`, the run folder's plan.json): a node process in
another process or container rebuilds exactly the same plan from it with `from_record` (the
drive cycle's samples, the DBC's text and the derived parameters travel with it), so every
process runs the same vehicle, the same bits.
"""

from __future__ import annotations

import base64
import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cosim.codec import Database, load_file
from cosim.errors import ConfigError
from cosim.node import Hook, Node, seeded_rng
from cosim.runfolder import sha256
from ecus.bcu import BatteryCU
from ecus.brake_cu import BrakeCU
from ecus.common import Calibration
from ecus.driver import Driver
from ecus.engine_ecu import EngineECU
from ecus.motor_cu import Motor1CU, Motor2CU
from ecus.ptc import PowertrainController
from faults.catalog import make
from faults.script import FaultScript, hook
from plant.build import fmu_path
from plant.instance import built_parameters, parameter_ranges
from plant.node import PlantNode
from scenarios.cycles import Cycle
from scenarios.options import NODES
from scenarios.scenario import MAX_GRADE, Scenario, check_duration, check_seed, run_name

FORMAT = 1

#: How each node of a run (`NODES`, in their order) is made from its plan: the driver, the six
#: ECUs and the plant (the kernel adds the logger).
BUILDERS = {
    "driver": lambda p: Driver(p.scenario.cycle, p.calibration),
    "ptc": lambda p: PowertrainController(p.calibration),
    "bcu": lambda p: BatteryCU(p.calibration),
    "engine_ecu": lambda p: EngineECU(),
    "motor1_cu": lambda p: Motor1CU(),
    "motor2_cu": lambda p: Motor2CU(),
    "brake_cu": lambda p: BrakeCU(p.calibration),
    "plant": lambda p: PlantNode(
        p.fmu,
        p.plant_parameters,
        noise=p.scenario.noise,
        grade=p.scenario.grade,
        cycle=p.scenario.cycle,
    ),
}


#: Each node's name in the DBC (its BU_), by which an external node's messages are known.
_CLASSES = (Driver, PowertrainController, BatteryCU, EngineECU, Motor1CU, Motor2CU, BrakeCU)
DBC_NODES = {c.name: c.dbc_node for c in (*_CLASSES, PlantNode)}


@dataclass(frozen=True)
class RunPlan:
    """Everything one run is. ``built``: every Real plant parameter as the scenario builds
    the vehicle, faults aside (what the controllers are calibrated with and what parametric
    faults change from); ``plant_parameters``: what the plant FMU is made with (the
    scenario's, and the faults' changes at onset 0)."""

    scenario: Scenario
    db: Database
    fmu: Path
    fmu_sha256: str
    built: Mapping[str, float]
    calibration: Calibration
    plant_parameters: Mapping[str, float]

    @property
    def n_ticks(self) -> int:
        return self.scenario.n_ticks

    def node(self, name: str) -> Node:
        """A new node of this plan by name."""
        if name not in BUILDERS:
            raise ConfigError(f"no node named '{name}'; nodes: {', '.join(NODES)}")
        return BUILDERS[name](self)

    def nodes(self) -> list[Node]:
        """The testbed's nodes of the run: every node but the external ones."""
        return [self.node(name) for name in NODES if name not in self.scenario.external]

    def external_ids(self) -> dict[tuple[int, bool], str]:
        """(frame ID, extended) of every message an external node sends, by the DBC: the
        external node that sends it."""
        return {
            (c.frame_id, c.is_extended): name
            for name in self.scenario.external
            for c in self.db.sent_by(DBC_NODES[name])
        }

    def scripts(self) -> list[FaultScript]:
        """New fault scripts of the plan, each with its random generator from the run's
        seed and the vehicle as built."""
        out = []
        for spec in self.scenario.faults:
            script = make(spec)
            script.bind(seeded_rng(self.scenario.seed, f"fault {script.name}"), self.built)
            out.append(script)
        return out

    def hooks(self) -> dict[str, list[Hook]]:
        """New fault-script hooks, by the name of the node each attaches to."""
        out: dict[str, list[Hook]] = {}
        for s in self.scripts():
            out.setdefault(s.node, []).append(hook(s))
        return out

    def ledger(self) -> list[dict]:
        """Ground truth: every fault of the run and when it is active."""
        return [s.describe() for s in self.scripts()]

    def markers(self) -> list[tuple[float, str]]:
        """Trace comments at each fault's onset and end."""
        out = []
        for s in self.scripts():
            out.append((s.onset, f"fault {s.name} on: {s.description}"))
            if s.end <= self.scenario.duration:
                out.append((s.end, f"fault {s.name} off"))
        return sorted(out)

    def describe(self) -> dict[str, Any]:
        """What the manifest says of the run."""
        return {
            "scenario": self.scenario.describe(),
            "seed": self.scenario.seed,
            "dbc": self.db.name,
            "dbc_sha256": self.db.sha256,
            "fmu": self.fmu.name,
            "fmu_sha256": self.fmu_sha256,
            "faults": self.ledger(),
            **({"external": self.scenario.external} if self.scenario.external else {}),
        }

    # -- the plan as a record, and back -----------------------------------------------------

    def record(self) -> dict[str, Any]:
        """Everything another process needs to rebuild this plan (JSON-able)."""
        s = self.scenario
        return {
            "format": FORMAT,
            "scenario": {
                "name": s.name,
                "cycle": _cycle_record(s.cycle),
                "duration": s.duration,
                "dt": s.dt,
                "seed": s.seed,
                "noise": s.noise,
                "grade": s.grade,
                "parameters": dict(s.parameters),
                "faults": list(s.faults),
                "source": str(s.source) if s.source else None,
                "dbc": str(s.dbc),
                **({"external": list(s.external)} if s.external else {}),
            },
            "dbc": {"name": self.db.name, "text": self.db.text},
            "fmu": {"name": self.fmu.name, "sha256": self.fmu_sha256},
            "built": dict(self.built),
            "calibration": _fields(self.calibration),
            "plant_parameters": dict(self.plant_parameters),
        }


def build(scenario: Scenario, fmu: Path | None = None, db: Database | None = None) -> RunPlan:
    """The plan of a scenario: every input checked, the FMU built or found in the cache.
    ``db``: the scenario's DBC already loaded (`load_file`), where the caller has it."""
    check(scenario)
    db = db if db is not None else load_file(scenario.dbc)
    _check_tick(db, scenario)
    fmu = fmu or fmu_path()
    ranges = parameter_ranges(fmu)
    for name, value in scenario.parameters.items():
        _check_parameter(ranges, name, value, f"{scenario.name}: parameter")
    built = built_parameters(fmu, scenario.parameters)
    overrides: dict[str, float] = {}
    for spec in scenario.faults:
        script = make(spec)
        if script.node not in BUILDERS:
            raise ConfigError(
                f"fault {script.name}: attaches to node '{script.node}', not in a run"
            )
        if script.node in scenario.external:
            _check_external_fault(script)
        for name, value in script.changes(built).items():
            _check_parameter(ranges, name, value, f"fault {script.name}: it makes")
            if script.onset > 0 and not ranges[name][2]:
                raise ConfigError(
                    f"fault {script.name}: {name} is fixed at the start; its onset must be 0"
                )
        overrides.update(script.initial_parameters(built))
    return RunPlan(
        scenario,
        db,
        fmu,
        sha256(fmu),
        built,
        Calibration.from_parameters(built),
        {**scenario.parameters, **overrides},
    )


def _check_external_fault(script: FaultScript) -> None:
    """On an external node, a fault acts on the frames it sends, not inside it."""
    inside = "inside" if not script.on_bus else None
    if type(script).on_message is not FaultScript.on_message:
        inside = "on what it receives"
    if inside:
        raise ConfigError(
            f"fault {script.name}: acts {inside} node '{script.node}', which is external: only "
            "a fault on the frames it sends can act on a node the testbed does not run"
        )


def check(s: Scenario) -> None:
    """A scenario's fields, however it was made (a file is checked as it is read)."""
    run_name(s.name, "the scenario's name")
    check_duration(s.duration, f"{s.name}: duration")
    check_seed(s.seed, f"{s.name}: seed")
    if not (0 < s.dt <= 0.1 and abs(round(0.1 / s.dt) * s.dt - 0.1) <= 1e-12):
        raise ConfigError(f"{s.name}: dt = {s.dt!r} s does not divide the 0.1 s sample period")
    if not (math.isfinite(s.grade) and abs(s.grade) <= MAX_GRADE):
        raise ConfigError(f"{s.name}: grade = {s.grade!r} rad: finite, at most {MAX_GRADE} rad")
    t, v = np.asarray(s.cycle.time), np.asarray(s.cycle.values)
    if len(t) < 2 or not (np.isfinite(t).all() and np.isfinite(v).all()):
        raise ConfigError(f"{s.name}: the drive cycle needs two finite samples at least")
    if np.any(np.diff(t) <= 0) or v.min() < 0:
        raise ConfigError(f"{s.name}: the drive cycle's time must increase, its speeds be >= 0")
    for name, value in s.parameters.items():
        if not math.isfinite(value):
            raise ConfigError(f"{s.name}: parameter {name} = {value!r}: must be finite")


def _check_parameter(ranges, name: str, value: float, where: str) -> None:
    if name not in ranges:
        near = difflib.get_close_matches(name, ranges, n=1)
        hint = f" (did you mean {near[0]}?)" if near else ""
        raise ConfigError(f"{where} '{name}': the plant has no such parameter{hint}")
    low, high, _ = ranges[name]
    if not low <= value <= high:
        raise ConfigError(
            f"{where} {name} = {value:g}: out of the plant's range [{low:g}, {high:g}]"
        )


def _check_tick(db: Database, scenario: Scenario) -> None:
    """Every periodic message of the bus is sent on a whole number of ticks."""
    for c in db.codecs:
        if (
            c.cycle_time
            and abs(round(c.cycle_time / scenario.dt) * scenario.dt - c.cycle_time) > 1e-9
        ):
            raise ConfigError(
                f"{scenario.name}: dt = {scenario.dt:g} s does not divide {c.name}'s cycle time "
                f"{c.cycle_time:g} s ({scenario.dbc.name})"
            )
        if c.cycle_time and round(c.cycle_time / scenario.dt) < 1:
            raise ConfigError(
                f"{scenario.name}: dt = {scenario.dt:g} s is longer than {c.name}'s cycle time "
                f"{c.cycle_time:g} s ({scenario.dbc.name})"
            )


def never_fire(plan: RunPlan) -> list[str]:
    """The faults of a plan that start after its run ends."""
    return [s.name for s in plan.scripts() if s.onset >= plan.scenario.duration]


def from_record(record: Mapping[str, Any], fmu: Path | None = None) -> RunPlan:
    """The plan a `RunPlan.record` describes. The FMU is this machine's build of the same
    sources (a ConfigError if its SHA-256 is not the record's)."""
    scenario = scenario_of(record)
    fmu = fmu or fmu_path()
    digest = sha256(fmu)
    if digest != record["fmu"]["sha256"]:
        raise ConfigError(
            f"the plant FMU here ({fmu.name}, SHA-256 {digest[:12]}) is not the run's "
            f"({record['fmu']['name']}, {record['fmu']['sha256'][:12]}): build both from the "
            "same sources and compiler (rbs fmu)"
        )
    return RunPlan(
        scenario,
        Database.from_text(record["dbc"]["text"], record["dbc"]["name"]),
        fmu,
        digest,
        dict(record["built"]),
        Calibration(**record["calibration"]),
        dict(record["plant_parameters"]),
    )


def scenario_of(record: Mapping[str, Any]) -> Scenario:
    """The scenario of a `RunPlan.record`, exactly (its drive cycle's samples included)."""
    if record.get("format") != FORMAT:
        raise ConfigError(f"a run plan of format {record.get('format')!r}; this is {FORMAT}")
    s = record["scenario"]
    return Scenario(
        name=s["name"],
        cycle=_cycle(s["cycle"]),
        duration=s["duration"],
        dt=s["dt"],
        seed=s["seed"],
        noise=s["noise"],
        grade=s["grade"],
        parameters=dict(s["parameters"]),
        faults=list(s["faults"]),
        source=Path(s["source"]) if s["source"] else None,
        dbc=Path(s["dbc"]),
        external=list(s.get("external", [])),
    )


def _cycle_record(cycle: Cycle) -> dict[str, Any]:
    """A drive cycle's samples, exactly (float64 bytes, base64)."""
    return {
        "name": cycle.name,
        "time": base64.b64encode(np.asarray(cycle.time, "<f8").tobytes()).decode(),
        "speed": base64.b64encode(np.asarray(cycle.values, "<f8").tobytes()).decode(),
    }


def _cycle(record: Mapping[str, Any]) -> Cycle:
    time = np.frombuffer(base64.b64decode(record["time"]), "<f8")
    speed = np.frombuffer(base64.b64decode(record["speed"]), "<f8")
    return Cycle(record["name"], time.copy(), speed.copy())


def _fields(calibration: Calibration) -> dict[str, float]:
    return {k: getattr(calibration, k) for k in calibration.__dataclass_fields__}
