"""Powertrain controller (paper Section II.B, Fig. 3): the supervisory controller.

Three blocks, as the paper has them:
- constraints: the torque each component can give now (from the components' own
  feedback) and what the battery may deliver or take at its state of charge;
- demand: propelling (electric, or engine and motors in parallel with charge-sustaining
  engine power), shifting (gear by speed) and braking (regeneration first, within the motor
  braking limits and the battery's charge power, the rest on the friction brake);
- transient: the clutch opens around a gear change and closes again once the gear is in.

The engine turns on when the power demand is high or the state of charge low, and off when
both have recovered, with hysteresis and a minimum on time.
"""

from __future__ import annotations

from dataclasses import dataclass

from cosim.node import Inputs, Node, NodeContext
from ecus.common import Calibration, LowPass, clamp


@dataclass(frozen=True)
class Strategy:
    """Tuning of the supervisory strategy."""

    engine_on_power: float = 30e3  # W at the wheels: the engine helps above this
    engine_off_power: float = 12e3  # W: and may stop below this
    soc_target: float = 0.6  # charge-sustaining target
    soc_window: float = 0.02  # engine on below target - window, may stop above target
    min_on_time: float = 5.0  # s
    charge_gain: float = 400e3  # W of engine charging power per unit of SOC below target
    charge_power_max: float = 12e3  # W
    discharge_power: float = 45e3  # W the battery may give inside the SOC window
    charge_power: float = 30e3  # W the battery may take inside the SOC window
    soc_min: float = 0.35  # below, no electric propulsion
    soc_max: float = 0.85  # above, no regeneration
    upshift_speed: float = 13.0  # m/s
    downshift_speed: float = 11.0  # m/s
    shift_time: float = 0.2  # s the clutch stays open around a shift
    lock_margin: float = 1.1  # shaft speed over idle speed before the clutch closes
    regen_full_speed: float = 3.0  # m/s: regeneration fades out below this
    regen_min_speed: float = 1.0  # m/s
    stop_speed: float = 0.3  # m/s: below, a braking demand is held by the friction brake


class PowertrainController(Node):
    """Supervisory control: driver's wheel torque demand in, component demands out."""

    name = "ptc"
    dbc_node = "PTC"
    rx = (
        "Driver_Demand",
        "BattParam_ECU",
        "Wheel_Sensors",
        "Engine_Sensors",
        "Engine_Limits",
        "Motor1_Sensors",
        "Motor1_Limits",
        "Motor2_Sensors",
        "Motor2_Limits",
        "Driveline_Sensors",
    )
    tx = (
        "Motor1Param_ECU",
        "Motor1Param_ECU_Limits",
        "Motor2Param_ECU",
        "Motor2Param_ECU_Limits",
        "Mechanical_BrkParam_ECU",
        "EngineParam_ECU",
        "EngineParam_ECU_Limits",
        "Transmission_Cmd",
    )

    def __init__(self, calibration: Calibration, strategy: Strategy | None = None):
        self.cal = calibration
        self.s = strategy or Strategy()

    def start(self, ctx: NodeContext) -> None:
        self.dt = ctx.dt
        self.soc_target = self.s.soc_target
        self.speed = LowPass(0.1, ctx.dt, 0.0)
        self.power = LowPass(1.0, ctx.dt, 0.0)
        self.gear = 1
        self.engine_on = False
        self.on_since = 0.0
        self.shift_until = -1.0
        self.pending_gear = 1

    # -- constraints --------------------------------------------------------------------------

    def _battery_limits(self, soc: float) -> tuple[float, float]:
        """Discharge and charge power the battery may see at this state of charge."""
        s = self.s
        dis = s.discharge_power * clamp((soc - s.soc_min) / 0.1, 0.0, 1.0)
        chg = s.charge_power * clamp((s.soc_max - soc) / 0.1, 0.0, 1.0)
        return dis, chg

    # -- demand: engine on/off, shifting ----------------------------------------------------

    def _engine_wanted(self, t: float, soc: float, power: float, shaft_ok: bool) -> bool:
        s = self.s
        if not shaft_ok:  # too slow to couple the engine: it would only idle
            return False
        if self.engine_on:
            low_demand = power < s.engine_off_power and soc > self.soc_target
            return not (low_demand and t - self.on_since >= s.min_on_time)
        return power > s.engine_on_power or soc < self.soc_target - s.soc_window

    def _shift(self, t: float, v: float) -> None:
        s = self.s
        want = 2 if v > s.upshift_speed else (1 if v < s.downshift_speed else self.gear)
        if want != self.pending_gear:
            self.pending_gear = want
            self.shift_until = t + s.shift_time  # transient: clutch opens, then the gear changes
        if t >= self.shift_until:
            self.gear = self.pending_gear

    # -- the tick --------------------------------------------------------------------------------

    def step(self, t: float, rx: Inputs):
        get = rx.values.get  # the latest received values
        s, cal = self.s, self.cal
        v = self.speed(get("Vehicle_Speed", 0.0))
        demand = get("Driver_Torque_Demand", 0.0)
        soc = get("Battery_SOC", self.soc_target)
        w_wh = v / cal.wheel_radius
        self.power(demand * w_wh)
        self._shift(t, v)
        shifting = t < self.shift_until
        n1 = cal.gear_ratio(self.gear) * cal.final_drive_ratio
        eta1 = cal.gear_efficiency(self.gear) * cal.final_drive_efficiency
        shaft = w_wh * n1
        shaft_ok = shaft > s.lock_margin * cal.engine_idle_speed and demand >= 0.0
        wanted = self._engine_wanted(t, soc, self.power.value, shaft_ok)
        if wanted and not self.engine_on:
            self.on_since = t
        self.engine_on = wanted
        started = get("Engine_Speed", 0.0) > 0.9 * cal.engine_idle_speed
        clutch = 1.0 if self.engine_on and started and not shifting else 0.0
        locked = get("Clutch_Locked", 0.0) >= 0.5 and clutch == 1.0
        limits = _Limits(get)
        t_e = t1 = t2 = brake = 0.0
        if v < s.stop_speed and demand <= 0.0:  # at a stop: the friction brake holds
            brake = -demand
        elif demand >= 0.0:
            t_e, t1, t2 = self._propel(get, limits, demand, soc, w_wh, n1, eta1, locked, shifting)
        else:
            t1, t2, brake = self._brake(limits, demand, soc, v, n1, clutch, shifting)
        return self._frames(limits, t_e, t1, t2, brake, clutch)

    def _propel(self, get, lim, demand, soc, w_wh, n1, eta1, locked, shifting):
        """Propelling: in parallel the engine carries the demand plus charge-sustaining
        power; electric, motor2 first, then motor1 through the gearbox, within the battery's
        power. Returns the engine, motor1 and motor2 torques."""
        s, cal = self.s, self.cal
        r2, eta2 = cal.motor2_reduction_ratio, cal.motor2_reduction_efficiency
        p_dis, p_chg = self._battery_limits(soc)
        t_e = t1 = 0.0
        rest = demand
        if locked:
            charge = clamp(
                s.charge_gain * (self.soc_target - soc), -s.charge_power_max, s.charge_power_max
            )
            w_e = max(get("Engine_Speed", 0.0), cal.engine_idle_speed)
            t_e = clamp((demand * w_wh / eta1 + charge) / w_e, 0.0, lim.e_hi)
            rest = demand - t_e * n1 * eta1
        t2 = clamp(rest / (r2 * eta2), lim.t2_lo, lim.t2_hi)
        if rest < 0.0:  # the engine gives more than asked: motor2 charges
            t2 = max(t2, -p_chg / max(lim.w2, 1.0))
        else:  # within the battery's discharge power
            t2 = min(t2, p_dis / max(lim.w2, 1.0))
        rest -= t2 * r2 * eta2
        if rest > 0.0 and n1 > 0.0 and not shifting:
            budget = max(p_dis - t2 * lim.w2, 0.0)
            t1 = min(rest / (n1 * eta1), lim.t1_hi, budget / max(lim.w1, 1.0))
        return t_e, t1, t2

    def _brake(self, lim, demand, soc, v, n1, clutch, shifting):
        """Braking: regeneration first (motor2, then motor1 with the clutch open), within
        the battery's charge power and fading out at low speed; the rest by friction.
        Returns the motor1 and motor2 torques and the friction brake torque."""
        s, cal = self.s, self.cal
        r2 = cal.motor2_reduction_ratio
        _, p_chg = self._battery_limits(soc)
        t1 = 0.0
        fade = clamp((v - s.regen_min_speed) / (s.regen_full_speed - s.regen_min_speed), 0, 1)
        t2 = max(demand * fade / r2, lim.t2_lo, -p_chg / max(lim.w2, 1.0))
        rest = demand - t2 * r2
        if n1 > 0.0 and clutch == 0.0 and not shifting:
            budget = max(p_chg + t2 * lim.w2, 0.0)
            t1 = max(rest * fade / n1, lim.t1_lo, -budget / max(lim.w1, 1.0))
            rest -= t1 * n1
        return t1, t2, max(-rest, 0.0)

    def _frames(self, lim, t_e, t1, t2, brake, clutch):
        return {
            "Motor1Param_ECU": {"Motor1_Torque_Demand": t1},
            "Motor1Param_ECU_Limits": {
                "Motor1_Max_Propelling_Torque": max(lim.t1_hi, 0.0),
                "Motor1_Max_Braking_Torque": max(-lim.t1_lo, 0.0),
            },
            "Motor2Param_ECU": {"Motor2_Torque_Demand": t2},
            "Motor2Param_ECU_Limits": {
                "Motor2_Max_Propelling_Torque": max(lim.t2_hi, 0.0),
                "Motor2_Max_Braking_Torque": max(-lim.t2_lo, 0.0),
            },
            "Mechanical_BrkParam_ECU": {"Wheel_Brake_Torque_Demand": brake},
            "EngineParam_ECU": {
                "Engine_On_Command": 1.0 if self.engine_on else 0.0,
                "Engine_Torque_Demand": t_e,
            },
            "EngineParam_ECU_Limits": {
                "Max_Engine_Torque": lim.e_hi,
                "Min_Engine_Torque": lim.e_lo,
            },
            "Transmission_Cmd": {"Gear_Command": self.gear, "Clutch_Command": clutch},
        }


class _Limits:
    """What the components can give now, from their own feedback: the torque range of
    each and the motors' speeds."""

    __slots__ = ("t1_hi", "t1_lo", "t2_hi", "t2_lo", "e_hi", "e_lo", "w1", "w2")

    def __init__(self, get):
        self.t1_hi, self.t1_lo = (
            get("Motor1_Torque_Max_Avail", 0.0),
            get("Motor1_Torque_Min_Avail", 0.0),
        )
        self.t2_hi, self.t2_lo = (
            get("Motor2_Torque_Max_Avail", 0.0),
            get("Motor2_Torque_Min_Avail", 0.0),
        )
        self.e_hi, self.e_lo = (
            get("Engine_Torque_Max_Avail", 0.0),
            get("Engine_Torque_Min_Avail", 0.0),
        )
        self.w1, self.w2 = abs(get("Motor1_Speed", 0.0)), abs(get("Motor2_Speed", 0.0))
