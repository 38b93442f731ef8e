"""What the ECUs share: their calibration (the vehicle as the controllers know it) and small
signal-processing blocks."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields


@dataclass(frozen=True)
class Calibration:
    """Nominal vehicle data the controllers are calibrated with. A run fills it from the
    plant FMU's parameters as the scenario builds it, so that a parametric fault changes the
    plant and not these."""

    vehicle_mass: float = 1165.0
    wheel_radius: float = 0.305
    wheel_inertia: float = 3.6
    air_density: float = 1.2
    drag_coefficient: float = 0.38
    frontal_area: float = 1.8
    rolling_resistance: float = 0.009
    gravity: float = 9.81
    final_drive_ratio: float = 4.0
    final_drive_efficiency: float = 0.97
    gear1_ratio: float = 1.86
    gear2_ratio: float = 1.0
    gear1_efficiency: float = 0.96
    gear2_efficiency: float = 0.98
    motor2_reduction_ratio: float = 3.5
    motor2_reduction_efficiency: float = 0.97
    engine_idle_speed: float = 104.72
    engine_max_speed: float = 576.0
    motor1_max_speed: float = 680.7
    brake_torque_max: float = 3500.0
    battery_capacity: float = 6.0
    battery_soc_init: float = 0.6

    @classmethod
    def from_parameters(cls, parameters: Mapping[str, float]) -> Calibration:
        """The calibration from a plant's parameter set (unknown names are ignored)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: float(v) for k, v in parameters.items() if k in names})

    def gear_ratio(self, gear: int) -> float:
        """Gearbox ratio of a gear (0 in neutral)."""
        return self.gear1_ratio if gear == 1 else (self.gear2_ratio if gear == 2 else 0.0)

    def gear_efficiency(self, gear: int) -> float:
        return self.gear1_efficiency if gear == 1 else (self.gear2_efficiency if gear == 2 else 1.0)


class LowPass:
    """First-order low-pass filter, time constant ``tau``, discretised at ``dt``."""

    def __init__(self, tau: float, dt: float, value: float | None = None):
        self.alpha = 1.0 - math.exp(-dt / tau) if tau > 0 else 1.0
        self.value = value

    def __call__(self, x: float) -> float:
        self.value = x if self.value is None else self.value + self.alpha * (x - self.value)
        return self.value


def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else (hi if x > hi else x)
