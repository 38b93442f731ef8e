"""The test bench's standard manoeuvres (`plant.bench` runs them): each a name, a line of
what it does, its length and the small rule that drives the FMU's actuator inputs. Nothing
here loads fmpy or numpy, so that ``rbs plant --help`` lists them at once."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from plant.instance import Plant

KMH = 1 / 3.6

Control = Callable[["Plant"], Mapping[str, float] | None]


@dataclass
class Manoeuvre:
    """Open-loop commands: ``control(plant)`` returns the inputs to set before each step, or
    None to end the manoeuvre early."""

    name: str
    description: str
    duration: float
    control: Control
    parameters: Mapping[str, float] = field(default_factory=dict)


def _full_demand(plant: Plant) -> Mapping[str, float] | None:
    if plant.get("vehicle_speed") >= 100 * KMH:
        return None
    shaft = plant.get("clutch_output_speed")
    gear = 2 if plant.get("gear") == 2 or shaft > 0.92 * plant.parameter("engine_max_speed") else 1
    engage = shaft >= plant.parameter("engine_idle_speed")
    return dict(
        engine_on=1,
        engine_throttle=1.0,
        motor1_cmd=1.0,
        motor2_cmd=1.0,
        gear=gear,
        clutch_cmd=1.0 if engage else 0.0,
    )


def _coast(plant: Plant) -> Mapping[str, float] | None:
    return {"gear": 2} if plant.get("vehicle_speed") > 1.0 else None


def _regen(plant: Plant) -> Mapping[str, float] | None:
    v = plant.get("vehicle_speed")
    if v <= 0.0:
        return None
    if v < 2.0:  # motor torque fades at low speed: the friction brake holds the car
        return dict(motor1_cmd=0.0, motor2_cmd=0.0, wheel_brake_cmd=0.3)
    return dict(motor1_cmd=-1.0, motor2_cmd=-1.0, wheel_brake_cmd=0.0)


def _heat(plant: Plant) -> Mapping[str, float]:
    return dict(wheel_brake_cmd=1.0, motor2_cmd=1.0 if plant.time < 90.0 else 0.4)


MANOEUVRES: dict[str, Manoeuvre] = {
    m.name: m
    for m in (
        Manoeuvre(
            "acceleration",
            "full demand from rest to 100 km/h, engine and both motors",
            30.0,
            _full_demand,
        ),
        Manoeuvre(
            "coastdown",
            "from 100 km/h in gear 2, motors at zero torque, clutch open",
            300.0,
            _coast,
            {"vehicle_speed_init": 100 * KMH},
        ),
        Manoeuvre(
            "regen",
            "regenerative braking with both motors from 80 km/h to rest",
            60.0,
            _regen,
            {"vehicle_speed_init": 80 * KMH},
        ),
        Manoeuvre(
            "heat", "motor2 at peak torque against the brake for 90 s, then 40 %", 180.0, _heat
        ),
    )
}
