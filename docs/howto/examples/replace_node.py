"""How-to: add or replace a node (docs/howto/nodes.md), worked: the BCU replaced by one whose
capacity ignores the temperature, and a node added that watches the state of charge, in a
minute of Profile 1 in this process. ``python docs/howto/examples/replace_node.py [OUT]``"""

import sys
from pathlib import Path

from cosim.bus import BusSpec
from cosim.node import Node, NodeContext
from cosim.run import RunOptions, execute
from cosim.runfolder import RunFolder
from ecus.bcu import BatteryCU
from ecus.common import clamp
from scenarios.plan import build
from scenarios.scenario import load_scenario


class PlainBCU(BatteryCU):
    """The BCU, its capacity the same at every temperature (the paper's eq. 8 without C(T))."""

    def step(self, t, rx):
        if rx.received("Batt_Sensors"):
            self.soc -= rx.get("Battery_Current") * self.dt / (3600.0 * self.capacity)
            self.soc = clamp(self.soc, 0.0, 1.0)
        return {"BattParam_ECU": {"Battery_SOC": self.soc}}


class SocWatch(Node):
    """A node of its own: receives BattParam_ECU, sends nothing, reports the lowest SOC."""

    name = "soc_watch"
    rx = ("BattParam_ECU",)

    def start(self, ctx: NodeContext) -> None:
        self.lowest = 1.0

    def step(self, t, rx):
        self.lowest = min(self.lowest, rx.get("Battery_SOC", 1.0))
        return {}

    def finish(self) -> dict:
        return {"lowest_soc": round(self.lowest, 5)}


out = Path(sys.argv[1] if len(sys.argv) > 1 else "runs/my-nodes")
plan = build(load_scenario("profile1").replace(duration=60.0))
nodes = [PlainBCU(plan.calibration) if n.name == "bcu" else n for n in plan.nodes()]
nodes.append(SocWatch())
folder = RunFolder(out)
ctx = NodeContext(plan.scenario.dt, plan.scenario.seed, plan.db, folder)
result = execute(plan.db, nodes, ctx, plan.n_ticks, BusSpec(), RunOptions(folder, plan.describe()))
print("the added node's summary:", result.summary["soc_watch"])
print(f"SOC at the end: {result.signal('Battery_SOC')[-1]:.4f}; run folder {out}")
assert result.summary["soc_watch"]["lowest_soc"] < 0.6
