"""The plant on the bus: actuator commands in, sensor frames out, the FMU stepped in between.

At tick k (time t) the node sends the sensors as they stand at t, with seeded Gaussian noise
of variance 0.6 % of each signal's square (the paper's Section IV, SNR 22.2 dB) if the run
asks for it, then applies the latest commands and steps the FMU from t to t + dt.
"""

from __future__ import annotations

import math
import operator

import numpy as np

from cosim.node import Inputs, Node, NodeContext
from plant.instance import Plant

NOISE_VARIANCE = 0.006  # of the signal's square

#: Sensor frames: DBC signal -> (FMU output, offset added). Temperatures go on the bus in degC.
SENSORS: dict[str, dict[str, tuple[str, float]]] = {
    "Batt_Sensors": {
        "Battery_Current": ("battery_current", 0.0),
        "Battery_Temperature": ("battery_temperature", -273.15),
        "Battery_Voltage": ("battery_voltage", 0.0),
    },
    "Engine_Sensors": {
        "Engine_Speed": ("engine_speed", 0.0),
        "Clutch_Input_Speed": ("clutch_input_speed", 0.0),
        "Mech_Accessory_Torque": ("accessory_torque", 0.0),
    },
    "Engine_Limits": {
        "Engine_Torque": ("engine_torque", 0.0),
        "Engine_Torque_Max_Avail": ("engine_torque_max", 0.0),
        "Engine_Torque_Min_Avail": ("engine_torque_min", 0.0),
    },
    "Motor1_Sensors": {
        "Motor1_Speed": ("motor1_speed", 0.0),
        "Motor1_Current": ("motor1_current", 0.0),
        "Motor1_Torque": ("motor1_torque", 0.0),
    },
    "Motor1_Limits": {
        "Motor1_Torque_Max_Avail": ("motor1_torque_max", 0.0),
        "Motor1_Torque_Min_Avail": ("motor1_torque_min", 0.0),
    },
    "Motor2_Sensors": {
        "Motor2_Speed": ("motor2_speed", 0.0),
        "Motor2_Current": ("motor2_current", 0.0),
        "Motor2_Torque": ("motor2_torque", 0.0),
    },
    "Motor2_Limits": {
        "Motor2_Torque_Max_Avail": ("motor2_torque_max", 0.0),
        "Motor2_Torque_Min_Avail": ("motor2_torque_min", 0.0),
    },
    "Driveline_Sensors": {
        "Gearbox_Speed": ("gearbox_speed", 0.0),
        "Clutch_Output_Speed": ("clutch_output_speed", 0.0),
        "Wheel_Input_Speed": ("wheel_input_speed", 0.0),
        "Clutch_Locked": ("clutch_locked", 0.0),
    },
    "Wheel_Sensors": {
        "Wheel_Output_Speed": ("wheel_output_speed", 0.0),
        "Wheel_Torque": ("wheel_torque", 0.0),
        "Vehicle_Speed": ("vehicle_speed", 0.0),
    },
}
#: The plant's true values of the physical monitored signals (and the true SOC), recorded
#: in truth.parquet: signal -> (FMU output, offset).
TRUTH = {
    "Battery_SOC": ("battery_soc", 0.0),
    **{
        sig: src
        for msg in (
            "Batt_Sensors",
            "Engine_Sensors",
            "Motor1_Sensors",
            "Motor2_Sensors",
            "Driveline_Sensors",
            "Wheel_Sensors",
        )
        for sig, src in SENSORS[msg].items()
        if sig != "Clutch_Locked"
    },
}
#: What the model reports about itself rather than measures, and states: never noisy.
EXACT = {
    "Motor1_Torque_Max_Avail",
    "Motor1_Torque_Min_Avail",
    "Motor2_Torque_Max_Avail",
    "Motor2_Torque_Min_Avail",
    "Engine_Torque",
    "Engine_Torque_Max_Avail",
    "Engine_Torque_Min_Avail",
    "Clutch_Locked",
}
#: Actuator commands: FMU input <- (DBC signal, value before the first frame).
COMMANDS = {
    "engine_on": ("Engine_On", 0.0),
    "engine_throttle": ("Engine_Command", 0.0),
    "clutch_cmd": ("Clutch_Command", 0.0),
    "gear": ("Gear_Command", 1.0),
    "motor1_cmd": ("Motor1_Command", 0.0),
    "motor2_cmd": ("Motor2_Command", 0.0),
    "wheel_brake_cmd": ("Wheel_Command", 0.0),
}


class PlantNode(Node):
    """The powertrain FMU as a node."""

    name = "plant"
    dbc_node = "Plant"
    rx = ("Transmission_Cmd", "Engine_Cmd", "Motor1_Cmd", "Motor2_Cmd", "Wheel_Cmd")
    tx = tuple(SENSORS)

    def start(self, ctx: NodeContext) -> None:
        scenario = ctx.scenario
        self.plant = Plant(
            ctx.options.get("fmu"),
            parameters=ctx.options.get("plant_parameters", getattr(scenario, "parameters", {})),
            step=ctx.dt,
            start_time=0.0,
        )
        self.noise = bool(getattr(scenario, "noise", False))
        self.rng = ctx.rng("plant")
        self._real, self._bool = self.plant.outputs(), self.plant.outputs("Boolean")
        self._layout()
        self._commands = [
            (*self.plant.input_slot(name), sig, default)
            for name, (sig, default) in COMMANDS.items()
        ]
        self.grade = getattr(scenario, "grade", 0.0)
        self._out = ctx.options.get("out")
        self._every = round(0.1 / ctx.dt)
        self._truth = [] if self._out is not None else None
        self._truth_index = [self.plant.output_index(out) for _, (out, _) in TRUTH.items()]
        self.metrics = Metrics(self.plant, getattr(scenario, "cycle", None), ctx.dt)
        self.plant.set(road_grade=self.grade)

    def step(self, t: float, rx: Inputs):
        # row j of truth.parquet: what the frames the logger holds at row j of signals.parquet
        # were sent with (tick 10 j - 1), and the initial state in row 0
        if self._truth is not None and (rx.tick == 0 or (rx.tick + 1) % self._every == 0):
            self._truth.append(self._real[self._truth_index].tolist())
        out = self._sensors()
        values = rx.values
        for array, index, sig, default in self._commands:
            array[index] = values.get(sig, default)
        self.plant.step()
        self.metrics.update(t + self.plant.step_size, self._real.tolist())
        return out

    def _sensors(self) -> dict[str, dict[str, float]]:
        """Every sensor frame's values, offset, and noisy where the run asks for it."""
        y = self._real.tolist() + self._bool.tolist()
        noise = None
        if self.noise:
            noise = (self.rng.standard_normal(self._n_noisy) * math.sqrt(NOISE_VARIANCE)).tolist()
        out, i = {}, 0
        for msg, signals in self._frames:
            frame = {}
            for sig, index, offset, noisy in signals:
                x = y[index] + offset
                if noisy and noise is not None:
                    x += abs(x) * noise[i]
                    i += 1
                frame[sig] = x
            out[msg] = frame
        return out

    def _write_truth(self) -> None:
        """truth.parquet: the plant's own values of its monitored signals, before sensor
        noise and sensor faults (ground truth for residuals), row for row beside
        signals.parquet."""
        from cosim.codec import load
        from cosim.run import write_table

        db = load()
        units = {s.name: s.unit or "" for m in db.cantools.messages for s in m.signals}
        values = np.array(self._truth)
        values += np.array([offset for _, offset in TRUTH.values()])
        columns = [(sig, values[:, i], {"unit": units.get(sig, "")}) for i, sig in enumerate(TRUTH)]
        write_table(self._out / "truth.parquet", np.arange(len(values)) * 0.1, columns)

    def _layout(self) -> None:
        """Where each sensor signal comes from in the FMU's outputs (the Real ones, then the
        Boolean ones), its offset, and whether it is noisy."""
        self._frames = []
        for msg, sigs in SENSORS.items():
            signals = []
            for sig, (output, offset) in sigs.items():
                array, index = self.plant.reader(output)
                index += 0 if array is self._real else len(self._real)
                signals.append((sig, index, offset, sig not in EXACT))
            self._frames.append((msg, signals))
        self._n_noisy = sum(s[-1] for _, signals in self._frames for s in signals)

    def finish(self) -> dict:
        summary = self.metrics.summary()
        summary["parameters"] = {
            n: self.plant.parameter(n)
            for n in ("wheel_radius", "wheel_inertia", "battery_soc_init")
        }
        if self._truth:
            self._write_truth()
        self.plant.close()
        return summary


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
