"""A scenario made into a run: the nodes of the testbed, their calibration and the FMU."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from cosim.node import Node, NodeContext
from cosim.registry import node_class
from cosim.run import BusSpec, RunResult, execute
from ecus.common import Calibration
from plant.build import fmu_path
from plant.instance import Plant
from scenarios.scenario import Scenario

#: The nodes of a full run: the driver, the six ECUs and the plant (the logger is added by
#: the kernel).
NODES = ("driver", "ptc", "bcu", "engine_ecu", "motor1_cu", "motor2_cu", "brake_cu", "plant")


def context(scenario: Scenario) -> NodeContext:
    """The context every node of a scenario's run gets."""
    fmu = fmu_path()
    with Plant(fmu) as p:  # the nominal plant: what the controllers are calibrated for
        nominal = {
            name: p.parameter(name)
            for name, v in p.variables.items()
            if v.causality in ("parameter", "calculatedParameter") and v.type == "Real"
        }
    return NodeContext(
        dt=scenario.dt,
        seed=scenario.seed,
        scenario=scenario,
        options={"fmu": fmu, "calibration": Calibration.from_parameters(nominal)},
    )


def make_nodes(names=NODES) -> list[Node]:
    return [node_class(name)() for name in names]


def describe(scenario: Scenario, fmu: Path) -> dict:
    from cosim.run import sha256

    return {
        "scenario": scenario.describe(),
        "seed": scenario.seed,
        "fmu": fmu.name,
        "fmu_sha256": sha256(fmu),
    }


def run(
    scenario: Scenario,
    out: Path | None = None,
    bus: BusSpec | None = None,
    trace: bool = False,
    realtime: float | None = None,
    progress: Callable[[int], None] | None = None,
) -> RunResult:
    """Runs a scenario in this process (or, for a multi-process bus, one process per node)."""
    ctx = context(scenario)
    return execute(
        make_nodes(),
        ctx,
        scenario.n_ticks,
        bus or BusSpec(),
        out,
        trace,
        realtime,
        progress,
        describe(scenario, ctx.options["fmu"]),
    )
