"""Motor control units (paper Section II.C.iii): the torque demand as a fraction of the
torque the motor can give now. One class serves motor1 and motor2."""

from __future__ import annotations

from cosim.node import Inputs, Node
from ecus.common import clamp


class MotorCU(Node):
    """cmd = demand / available, the demand first held within the PTC's limits."""

    motor = 0  # 1 or 2, set by the subclasses below

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        m = cls.motor
        cls.name, cls.dbc_node = f"motor{m}_cu", f"Motor{m}CU"
        cls.rx = (f"Motor{m}Param_ECU", f"Motor{m}Param_ECU_Limits", f"Motor{m}_Limits")
        cls.tx = (f"Motor{m}_Cmd",)
        cls._signals = tuple(
            f"Motor{m}_{s}"
            for s in (
                "Torque_Demand",
                "Max_Propelling_Torque",
                "Max_Braking_Torque",
                "Torque_Max_Avail",
                "Torque_Min_Avail",
                "Command",
            )
        )

    def step(self, t: float, rx: Inputs):
        get = rx.values.get  # the latest received values
        demand, up, down, avail_hi, avail_lo, command = self._signals
        d = get(demand, 0.0)
        if d >= 0.0:
            hi = get(avail_hi, 0.0)
            cmd = min(d, get(up, 0.0)) / hi if hi > 1e-3 else 0.0
        else:
            lo = -get(avail_lo, 0.0)
            cmd = -min(-d, get(down, 0.0)) / lo if lo > 1e-3 else 0.0
        return {self.tx[0]: {command: clamp(cmd, -1.0, 1.0)}}


class Motor1CU(MotorCU):
    motor = 1


class Motor2CU(MotorCU):
    motor = 2
