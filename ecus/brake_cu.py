"""Mechanical brake control unit (paper Section II.C.ii): the wheel brake torque demand as a
normalised brake command, eq. (22) inverted."""

from __future__ import annotations

from cosim.node import Inputs, Node, NodeContext
from ecus.common import Calibration, clamp


class BrakeCU(Node):
    """wh_cmd = tau_brake_demand / tau_max_brake."""

    name = "brake_cu"
    dbc_node = "MechBrakeCU"
    rx = ("Mechanical_BrkParam_ECU",)
    tx = ("Wheel_Cmd",)

    def __init__(self, calibration: Calibration):
        self.cal = calibration

    def start(self, ctx: NodeContext) -> None:
        self.max_torque = self.cal.brake_torque_max

    def step(self, t: float, rx: Inputs):
        cmd = clamp(rx.get("Wheel_Brake_Torque_Demand") / self.max_torque, 0.0, 1.0)
        return {"Wheel_Cmd": {"Wheel_Command": cmd}}
