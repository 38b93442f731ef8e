"""Physics of the plant FMU against analytic results and conservation laws."""

import math

import numpy as np
import pytest

from plant import bench
from plant.instance import Plant

KMH = 1 / 3.6


def drive(fmu, commands, seconds, parameters=None, signals=bench.RECORDED, step=0.01):
    """Runs the plant with fixed commands (or a function of the plant) and records signals."""
    control = commands if callable(commands) else (lambda plant: commands)
    m = bench.Manoeuvre("test", "test", seconds, control)
    return bench.run(m, fmu, step=step, record=signals, parameters=parameters)


def effective_mass(p: Plant, gear_ratio: float, engine_coupled: bool = False) -> float:
    n = p.parameter("final_drive_ratio") * gear_ratio
    r2 = p.parameter("motor2_reduction_ratio")
    j = (
        p.parameter("wheel_inertia")
        + r2**2 * p.parameter("motor2_inertia")
        + n**2 * (p.parameter("motor1_inertia") + p.parameter("gearbox_inertia"))
    )
    if engine_coupled:
        j += n**2 * p.parameter("engine_inertia")
    return p.parameter("vehicle_mass") + j / p.parameter("wheel_radius") ** 2


def test_coast_down_matches_drag_and_rolling_resistance(fmu):
    v0 = 30.0
    params = {"vehicle_speed_init": v0, "gearbox_spin_loss": 0.0}
    r = drive(fmu, {"gear": 2}, 40.0, params)
    with Plant(fmu, params) as p:
        m = effective_mass(p, p.parameter("gear2_ratio"))
        a = (
            0.5
            * p.parameter("air_density")
            * p.parameter("drag_coefficient")
            * p.parameter("frontal_area")
        )
        b = p.parameter("rolling_resistance") * p.parameter("vehicle_mass") * p.parameter("gravity")
    # m dv/dt = -(a v^2 + b)  =>  v(t) = sqrt(b/a) tan(atan(v0 sqrt(a/b)) - sqrt(a b) t / m)
    t = r.time
    expected = math.sqrt(b / a) * np.tan(
        math.atan(v0 * math.sqrt(a / b)) - math.sqrt(a * b) * t / m
    )
    np.testing.assert_allclose(r["vehicle_speed"], expected, rtol=2e-4)
    assert r["vehicle_speed"][-1] < 0.7 * v0  # it really decelerated


def test_battery_energy_balance(fmu):
    """Charge and energy: the current drawn equals the SOC lost, terminal energy plus heat
    equals the chemical energy lost, and the heat shows up in the battery temperature."""

    def pattern(plant):
        t = plant.time
        cmd = 0.6 if t < 20 else (-0.8 if t < 35 else 0.3)
        return {"motor2_cmd": cmd, "motor1_cmd": 0.5 * cmd, "gear": 2}

    r = drive(fmu, pattern, 60.0)
    t, i, v, ocv, loss = (
        r.time,
        r["battery_current"],
        r["battery_voltage"],
        r["battery_ocv"],
        r["battery_loss_power"],
    )
    soc, temp = r["battery_soc"], r["battery_temperature"]
    with Plant(fmu) as p:
        cells, cap = p.parameter("battery_cells"), p.parameter("battery_capacity")
        c_th, h, t_amb = (
            p.parameter("battery_thermal_mass"),
            p.parameter("battery_cooling"),
            p.parameter("ambient_temperature"),
        )
    # capacity law of the model: +0.2 %/K around 25 degC
    coulombs = 3600 * cap * (1 + 0.002 * (temp - 298.15))
    charge_drawn = np.trapezoid(i, t)
    charge_from_soc = -np.sum(np.diff(soc) * 0.5 * (coulombs[1:] + coulombs[:-1]))
    assert charge_drawn == pytest.approx(charge_from_soc, rel=0.01)
    assert abs(charge_drawn) > 1000  # a real load: over 1000 A.s moved

    terminal = np.trapezoid(v * i, t)
    heat = np.trapezoid(loss, t)
    chemical = -np.sum(np.diff(soc) * 0.5 * (coulombs[1:] * ocv[1:] + coulombs[:-1] * ocv[:-1]))
    assert terminal + heat == pytest.approx(chemical, rel=0.01)
    assert cells > 1

    stored = c_th * (temp[-1] - temp[0]) + np.trapezoid(h * (temp - t_amb), t)
    assert stored == pytest.approx(heat, rel=0.01)
    assert heat > 0


def test_full_demand_acceleration_0_to_100(fmu):
    r = bench.run(bench.MANOEUVRES["acceleration"], fmu)
    t100 = r.time[-1]
    assert r["vehicle_speed"][-1] >= 100 * KMH
    with Plant(fmu) as p:
        m = effective_mass(p, p.parameter("gear2_ratio"), engine_coupled=True)
        battery = p.get("battery_power_discharge_max")
    # Lower bound: all the engine's 57 kW and all the battery's power turned into kinetic
    # energy from the start, with no loss. Upper bound: twice that.
    bound = 0.5 * m * (100 * KMH) ** 2 / (57e3 + battery)
    assert bound < t100 < 2 * bound, (bound, t100)
    # every torque stays within its component's limits
    assert np.all(r["motor2_torque"] <= 550 + 1e-9)
    assert np.all(r["engine_torque"] <= 115 + 1e-9)


def test_regenerative_braking_raises_soc(fmu):
    r = bench.run(bench.MANOEUVRES["regen"], fmu)
    soc = r["battery_soc"]
    assert soc[-1] > soc[0] + 0.01
    v = r["vehicle_speed"]
    fast = v[:-1] > 20 * KMH  # below that, regenerated power falls under the accessory load
    assert np.all(np.diff(soc)[fast] > 0)
    assert np.all(r["battery_current"][1:][v[1:] > 20 * KMH] < 0)
    assert np.all(r["motor2_torque"][1:][v[1:] > 2.0] < 0)
    assert v[-1] == 0.0


def test_heat_index_rises_above_and_falls_below_continuous_torque(fmu):
    r = bench.run(bench.MANOEUVRES["heat"], fmu)
    t, h, torque, available = (
        r.time,
        r["motor2_heat_index"],
        r["motor2_torque"],
        r["motor2_torque_max"],
    )
    with Plant(fmu) as p:
        cont, peak = p.parameter("motor2_cont_torque"), p.parameter("motor2_peak_torque")
    hot = (t > 0) & (t < 90)
    assert torque[1] == pytest.approx(peak, rel=1e-3)  # a cold motor gives its peak torque
    assert np.all(np.diff(h[hot]) > 0)  # above continuous torque it heats
    assert cont < available[hot][-1] < torque[1]  # and the available torque falls toward cont
    # eq. 11: available = cont H + peak (1 - H) at standstill
    np.testing.assert_allclose(available, cont * h + peak * (1 - h), rtol=1e-12)
    cool = t > 91
    assert np.all(torque[cool] < cont)
    assert np.all(np.diff(h[cool]) < 0)  # below it, it cools


def test_locked_clutch_and_gear_ratios_tie_the_speeds(fmu):
    signals = (
        "vehicle_speed",
        "wheel_input_speed",
        "wheel_output_speed",
        "gearbox_speed",
        "clutch_output_speed",
        "clutch_input_speed",
        "engine_speed",
        "motor1_speed",
        "motor2_speed",
    )
    gears = []

    def demand(plant):
        commands = bench.MANOEUVRES["acceleration"].control(plant)
        if commands is not None:
            gears.append(commands["gear"])
        return commands

    r = drive(fmu, demand, 30.0, signals=(*signals, "battery_soc"))
    again = drive(fmu, bench.MANOEUVRES["acceleration"].control, 30.0, signals=("vehicle_speed",))
    assert np.array_equal(again["vehicle_speed"], r["vehicle_speed"])  # deterministic
    with Plant(fmu) as p:
        rw, fd, r2 = (
            p.parameter(n) for n in ("wheel_radius", "final_drive_ratio", "motor2_reduction_ratio")
        )
        ratios = {1: p.parameter("gear1_ratio"), 2: p.parameter("gear2_ratio")}
    wheel = r["vehicle_speed"] / rw
    np.testing.assert_allclose(r["wheel_output_speed"], wheel, rtol=1e-14)
    np.testing.assert_allclose(r["wheel_input_speed"], wheel, rtol=1e-14)
    np.testing.assert_allclose(r["gearbox_speed"], wheel * fd, rtol=1e-14)
    np.testing.assert_allclose(r["motor2_speed"], wheel * r2, rtol=1e-14)
    ratio = np.where(np.array(gears) == 2, ratios[2], ratios[1])  # gear of the step to each sample
    assert set(gears) == {1, 2}
    np.testing.assert_allclose(r["clutch_output_speed"][1:], wheel[1:] * fd * ratio, rtol=1e-14)
    assert np.array_equal(r["motor1_speed"], r["clutch_output_speed"])
    coupled = np.abs(r["engine_speed"] - r["clutch_output_speed"]) == 0
    assert coupled.sum() > len(coupled) // 2  # locked for most of the run...
    assert np.array_equal(r["clutch_input_speed"], r["engine_speed"])
    assert (~coupled[1:10]).all()  # ...after the engine idled on an open clutch at the start


def test_wheel_radius_parameter_scales_speed_over_wheel_speed(fmu):
    nominal = drive(
        fmu, {"motor2_cmd": 0.3, "gear": 2}, 5.0, signals=("vehicle_speed", "wheel_output_speed")
    )
    big = drive(
        fmu,
        {"motor2_cmd": 0.3, "gear": 2},
        5.0,
        {"wheel_radius": 0.305 * 1.1},
        signals=("vehicle_speed", "wheel_output_speed"),
    )
    np.testing.assert_allclose(
        big["vehicle_speed"][1:] / big["wheel_output_speed"][1:], 0.3355, rtol=1e-12
    )
    # the same motor torque at a larger radius pushes less: slower
    assert big["vehicle_speed"][-1] < nominal["vehicle_speed"][-1]


def test_wheel_inertia_parameter_changes_acceleration_by_its_share_of_the_mass(fmu):
    def accel(params):
        r = drive(
            fmu, {"motor2_cmd": 0.2, "gear": 2}, 0.5, params, signals=("vehicle_acceleration",)
        )
        with Plant(fmu, params) as p:
            return r["vehicle_acceleration"][5], effective_mass(p, p.parameter("gear2_ratio"))

    a0, m0 = accel({})
    a1, m1 = accel({"wheel_inertia": 3.6 * 1.1})
    assert m1 > m0
    assert a1 / a0 == pytest.approx(m0 / m1, rel=1e-3)  # the same force on a larger effective mass


def test_initial_soc_parameter(fmu):
    with Plant(fmu, {"battery_soc_init": 0.66}) as p, Plant(fmu) as q:
        assert p.get("battery_soc") == pytest.approx(0.66)
        assert q.get("battery_soc") == pytest.approx(0.6)
        assert p.get("battery_ocv") > q.get("battery_ocv")


def test_grade_slows_the_vehicle(fmu):
    flat = drive(fmu, {"motor2_cmd": 0.2, "gear": 2}, 10.0, signals=("vehicle_speed",))
    hill = drive(
        fmu, {"motor2_cmd": 0.2, "gear": 2, "road_grade": 0.05}, 10.0, signals=("vehicle_speed",)
    )
    assert hill["vehicle_speed"][-1] < flat["vehicle_speed"][-1] - 1.0


def test_brake_holds_a_vehicle_at_rest(fmu):
    r = drive(
        fmu,
        {"motor2_cmd": 0.1, "wheel_brake_cmd": 1.0},
        2.0,
        signals=("vehicle_speed", "brake_torque", "motor2_torque"),
    )
    assert np.all(r["vehicle_speed"] == 0.0)
    assert r["brake_torque"][-1] > 0  # static friction takes the drive torque


def test_series_mode_engine_and_motor1_charge_the_battery_in_neutral(fmu):
    """Gear 0: the engine and motor1 form a generator set while the car stands."""

    def genset(plant):
        started = plant.get("engine_speed") > 0.9 * plant.parameter("engine_idle_speed")
        return {
            "gear": 0,
            "engine_on": 1,
            "engine_throttle": 0.4,
            "wheel_brake_cmd": 1.0,
            "clutch_cmd": 1.0 if started else 0.0,
            "motor1_cmd": -0.25 if plant.time > 3 else 0.0,
        }

    signals = (
        "vehicle_speed",
        "engine_speed",
        "motor1_speed",
        "battery_soc",
        "battery_current",
        "motor1_torque",
        "engine_torque",
    )
    r = drive(fmu, genset, 20.0, signals=signals)
    assert np.all(r["vehicle_speed"] == 0.0)
    late = r.time > 10
    assert np.array_equal(r["engine_speed"][late], r["motor1_speed"][late])  # clutch locked
    assert np.all(r["engine_speed"][late] > 100)
    assert np.all(r["battery_current"][late] < 0)  # charging
    assert r["battery_soc"][-1] > r["battery_soc"][np.searchsorted(r.time, 10)]
