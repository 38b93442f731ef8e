"""Figures of a run from the plant's true (noise-free) outputs: speed tracking, state of
charge, regenerated braking energy, fuel, and whether any torque left its component's
range."""

from __future__ import annotations

import math
import operator

from plant.instance import Plant


class Metrics:
    """Figures of a run from the plant's true (noise-free) outputs."""

    #: the outputs `update` reads, in the order it unpacks them
    READS = (
        "vehicle_speed",
        "battery_soc",
        "battery_voltage",
        "battery_current",
        "wheel_torque",
        "wheel_output_speed",
        "engine_fuel_rate",
        "engine_torque",
        "engine_torque_max",
        "engine_speed",
        "motor1_torque",
        "motor1_torque_max",
        "motor1_torque_min",
        "motor2_torque",
        "motor2_torque_max",
        "motor2_torque_min",
    )

    def __init__(self, plant: Plant, cycle, dt: float):
        self.p, self.cycle, self.dt = plant, cycle, dt
        self.i = {n: plant.output_index(n) for n in self.READS}
        self._read = operator.itemgetter(*self.i.values())
        y = plant.outputs()
        self.soc0 = self.soc_min = self.soc_max = float(y[self.i["battery_soc"]])
        self.sq_err = self.n = 0.0
        self.e_braking = self.e_regen = self.fuel = self.engine_time = 0.0
        self.limit_excess = 0.0

    def update(self, t: float, y: list[float]) -> None:
        (
            v,
            soc,
            volts,
            amps,
            wheel_torque,
            wheel_speed,
            fuel,
            te,
            te_max,
            we,
            t1,
            t1_max,
            t1_min,
            t2,
            t2_max,
            t2_min,
        ) = self._read(y)
        dt = self.dt
        if self.cycle is not None:
            err = v - self.cycle.speed(t)
            self.sq_err += err * err
            self.n += 1
        if soc < self.soc_min:
            self.soc_min = soc
        elif soc > self.soc_max:
            self.soc_max = soc
        p_wheel = wheel_torque * wheel_speed
        if p_wheel < 0.0:  # the vehicle is being braked: how much of it reaches the battery
            self.e_braking -= p_wheel * dt
            if amps < 0.0:
                self.e_regen -= volts * amps * dt
        self.fuel += fuel * dt
        if te > 0:
            self.engine_time += dt
        engine = 0.0 if we < 40.0 else te - te_max  # below 40 rad/s the starter adds torque
        excess = max(engine, t1 - t1_max, t1_min - t1, t2 - t2_max, t2_min - t2)
        if excess > self.limit_excess:
            self.limit_excess = excess

    def summary(self) -> dict:
        y = self.p.outputs()
        soc = float(y[self.i["battery_soc"]])
        return {
            "speed_rms_error_kmh": 3.6 * math.sqrt(self.sq_err / self.n) if self.n else None,
            "soc_start": self.soc0,
            "soc_end": soc,
            "soc_min": self.soc_min,
            "soc_max": self.soc_max,
            "braking_energy_kJ": self.e_braking / 1e3,
            "regenerated_energy_kJ": self.e_regen / 1e3,
            "regeneration_share": self.e_regen / self.e_braking if self.e_braking else None,
            "fuel_kg": self.fuel,
            "engine_on_s": self.engine_time,
            "distance_km": float(y[self.p.output_index("distance")]) / 1e3,
            "torque_limit_excess_Nm": float(self.limit_excess),
        }
