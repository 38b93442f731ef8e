"""Battery control unit (paper Section II.C.iv): state of charge by coulomb counting of the
measured current, eq. (8), with the temperature-dependent capacity."""

from __future__ import annotations

from cosim.node import Inputs, Node, NodeContext
from ecus.common import Calibration, clamp


class BatteryCU(Node):
    """SOC(t) = SOC_initial - int(i dt) / (3600 C(T)), discharge current positive."""

    name = "bcu"
    dbc_node = "BCU"
    rx = ("Batt_Sensors",)
    tx = ("BattParam_ECU",)

    def __init__(self, calibration: Calibration):
        self.cal = calibration

    def start(self, ctx: NodeContext) -> None:
        cal = self.cal
        self.soc = cal.battery_soc_init
        self.capacity = cal.battery_capacity
        self.dt = ctx.dt

    def step(self, t: float, rx: Inputs):
        if rx.received("Batt_Sensors"):
            temp = rx.get("Battery_Temperature", 25.0)
            capacity = self.capacity * clamp(1.0 + 0.002 * (temp - 25.0), 0.9, 1.05)
            self.soc -= rx.get("Battery_Current") * self.dt / (3600.0 * capacity)
            self.soc = clamp(self.soc, 0.0, 1.0)
        return {"BattParam_ECU": {"Battery_SOC": self.soc}}
