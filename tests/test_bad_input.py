"""Bad values never crash the FMU nor put a NaN in its outputs: NaN is rejected with an
fmi2Error, an out-of-range input is clamped with a warning, a bad parameter is refused."""

import math

import numpy as np
import pytest

from cosim.errors import ConfigError, SimulationError
from plant.instance import Plant


def finite_outputs(p: Plant) -> bool:
    return bool(np.all(np.isfinite(p.outputs())))


def test_nan_command_is_rejected_and_outputs_stay_finite(fmu):
    with Plant(fmu) as p:
        p.set(motor2_cmd=0.5)
        for _ in range(100):
            p.step()
        p.set(motor1_cmd=math.nan)
        with pytest.raises(SimulationError, match="motor1_cmd = nan: NaN rejected"):
            p.step()
        assert finite_outputs(p)
        assert any("NaN rejected" in text and status == 3 for status, text in p.messages)


def test_out_of_range_command_is_clamped_with_a_warning(fmu):
    with Plant(fmu) as p:
        p.set(motor2_cmd=5.0, gear=7, wheel_brake_cmd=-1.0, engine_throttle=math.inf)
        p.step()
        assert finite_outputs(p)
        assert p.get("motor2_torque") == pytest.approx(p.get("motor2_torque_max"), rel=1e-9)
        warned = " ".join(text for status, text in p.messages if status == 1)
        for name in ("motor2_cmd = 5", "gear = 7", "wheel_brake_cmd = -1", "engine_throttle = inf"):
            assert name in warned
        assert "clamped" in warned


def test_repeated_warnings_are_logged_a_bounded_number_of_times(fmu):
    with Plant(fmu) as p:
        p.set(motor1_cmd=2.0)
        for _ in range(50):
            p.step()
        assert sum("motor1_cmd" in text for _, text in p.messages) == 10


def test_parameter_out_of_range_is_refused(fmu):
    with pytest.raises(SimulationError, match="wheel_radius = -1: outside the range, rejected"):
        Plant(fmu, {"wheel_radius": -1.0})


def test_inconsistent_parameters_are_refused_at_initialisation(fmu):
    with pytest.raises(SimulationError, match="motor1_peak_torque < motor1_cont_torque"):
        Plant(fmu, {"motor1_peak_torque": 50.0})


def test_unknown_names_get_one_line_with_a_suggestion(fmu):
    with pytest.raises(ConfigError, match="did you mean wheel_radius"):
        Plant(fmu, {"wheel_radious": 0.3})
    with Plant(fmu) as p, pytest.raises(ConfigError, match="no input named 'motor3_cmd'"):
        p.set(motor3_cmd=1.0)


def test_extreme_but_legal_commands_over_a_long_run_stay_finite(fmu):
    """Everything at once, both directions, at the edges of the ranges."""
    rng = np.random.default_rng(7)
    with Plant(fmu, {"battery_soc_init": 0.98}) as p:
        for k in range(3000):
            if k % 50 == 0:
                p.set(
                    engine_on=int(rng.integers(2)),
                    engine_throttle=rng.uniform(0, 1),
                    clutch_cmd=rng.choice([0.0, 0.5, 1.0]),
                    gear=int(rng.integers(1, 3)),
                    motor1_cmd=rng.uniform(-1, 1),
                    motor2_cmd=rng.uniform(-1, 1),
                    wheel_brake_cmd=rng.uniform(0, 1),
                    road_grade=rng.uniform(-0.35, 0.35),
                )
            p.step()
            assert finite_outputs(p)
        assert 0.0 <= p.get("battery_soc") <= 1.0


def test_communication_point_must_follow_the_fmu_time(fmu):
    with Plant(fmu) as p:
        p.step()
        p.steps += 5  # the master skips ahead without stepping the FMU
        with pytest.raises(SimulationError, match="communication point"):
            p.step()


def test_steps_not_a_multiple_of_the_substep_are_fine(fmu):
    with (
        Plant(fmu, {"vehicle_speed_init": 20.0}, step=0.0125) as a,
        Plant(fmu, {"vehicle_speed_init": 20.0}, step=0.01) as b,
    ):
        for _ in range(800):
            a.step()
        for _ in range(1000):
            b.step()
        assert a.time == b.time == 10.0
        assert a.get("vehicle_speed") == pytest.approx(b.get("vehicle_speed"), rel=1e-5)
