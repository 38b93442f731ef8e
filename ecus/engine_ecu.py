"""Engine ECU (paper Section II.C.i): the torque demand as a throttle, eq. (13) inverted over
the torque range the PTC sends."""

from __future__ import annotations

from cosim.node import Inputs, Node
from ecus.common import clamp


class EngineECU(Node):
    """theta = (tau_dmd - tau_CTT) / (tau_WOT - tau_CTT), 0 when the engine is off."""

    name = "engine_ecu"
    dbc_node = "EngineECU"
    rx = ("EngineParam_ECU", "EngineParam_ECU_Limits")
    tx = ("Engine_Cmd",)

    def step(self, t: float, rx: Inputs):
        get = rx.values.get  # the latest received values
        on = get("Engine_On_Command", 0.0) >= 0.5
        demand = get("Engine_Torque_Demand", 0.0)
        hi, lo = get("Max_Engine_Torque", 0.0), get("Min_Engine_Torque", 0.0)
        theta = clamp((demand - lo) / (hi - lo), 0.0, 1.0) if on and hi - lo > 1.0 else 0.0
        return {"Engine_Cmd": {"Engine_Command": theta, "Engine_On": 1.0 if on else 0.0}}
