"""Driver model (paper Section II.A): PI speed tracking of the drive cycle plus the
vehicle-loss feed-forward of eqs. (1)-(3), as a torque demand at the wheels."""

from __future__ import annotations

from cosim.node import Inputs, Node, NodeContext
from ecus.common import Calibration, LowPass, clamp


class Driver(Node):
    """tau_dmd = tau_variation + tau_loss (eq. 1): ``kp e + ki int(e)`` (eq. 2) plus inertia,
    drag and rolling resistance of the demanded motion (eq. 3). ``cycle`` is the drive cycle
    it follows (anything with ``speed(t)`` in m/s), ``calibration`` the vehicle as it knows
    it."""

    name = "driver"
    dbc_node = "Driver"
    rx = ("Wheel_Sensors",)
    tx = ("Driver_Demand",)

    def __init__(
        self,
        cycle,
        calibration: Calibration,
        kp: float = 600.0,
        ki: float = 120.0,
        speed_filter: float = 0.15,
        preview: float = 0.3,
        hold_torque: float = 600.0,
    ):
        self.cycle, self.cal = cycle, calibration
        self.kp, self.ki = kp, ki
        self.speed_filter = speed_filter
        self.preview = preview  # s: feed-forward looks ahead over the loop's delay
        self.hold_torque = hold_torque  # N.m of braking that holds the car at a stop

    def start(self, ctx: NodeContext) -> None:
        self.dt = ctx.dt
        self.speed = LowPass(self.speed_filter, ctx.dt, 0.0)
        self.integral = 0.0
        cal = self.cal
        self.m_eff = cal.vehicle_mass + cal.wheel_inertia / cal.wheel_radius**2
        self.drag = 0.5 * cal.air_density * cal.drag_coefficient * cal.frontal_area

    def step(self, t: float, rx: Inputs):
        cal = self.cal
        v = self.speed(rx.get("Vehicle_Speed"))
        v_ref = self.cycle.speed(t)
        ahead = self.cycle.speed(t + self.preview)
        a_ref = (ahead - v_ref) / self.preview
        e = v_ref - v
        rw = cal.wheel_radius
        moving = max(v_ref, ahead) > 0.0
        feed = (
            self.m_eff * a_ref
            + self.drag * ahead * ahead
            + (cal.rolling_resistance * cal.vehicle_mass * cal.gravity if moving else 0.0)
        ) * rw
        if moving:
            limit = 4000.0 / self.ki  # anti-windup: the integral never asks more than 4 kN.m
            self.integral = clamp(self.integral + e * self.dt, -limit, limit)
            demand = feed + self.kp * e + self.ki * self.integral
        else:  # the cycle stands: brake to a stop and hold
            self.integral = 0.0
            demand = min(self.kp * e, 0.0) - self.hold_torque
        return {"Driver_Demand": {"Driver_Torque_Demand": demand, "Vehicle_Speed_Demand": v_ref}}
