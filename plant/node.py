"""The plant on the bus: actuator commands in, sensor frames out, the FMU stepped in between.

At tick k (time t) the node sends the sensors as they stand at t, with seeded Gaussian noise
of variance 0.6 % of each signal's square (the paper's Section IV, SNR 22.2 dB) if the run
asks for it, then applies the latest commands and steps the FMU from t to t + dt.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from cosim.measurement import NOISE_SCALE, SAMPLE_PERIOD, samples_per_period
from cosim.node import Inputs, Node, NodeContext
from plant.instance import Plant
from plant.metrics import Metrics

TRUTH_FILE = "truth.parquet"
#: Ticks of sensor noise drawn at once: the same samples, in the same order, as drawn tick
#: by tick (a generator's normal draws fill an array one after the other).
NOISE_BLOCK = 1024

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
    """The powertrain FMU as a node: ``fmu`` built with ``parameters`` (by name), on a road
    of ``grade`` rad, its sensors noisy if ``noise``; ``cycle`` (anything with
    ``speed(t)``), if given, is what the speed-tracking figure compares with. With a run
    folder it writes truth.parquet. Its FMU's parameters can be changed while it runs
    (`cosim.node.Tunable`): what the parametric faults do."""

    name = "plant"
    dbc_node = "Plant"
    rx = ("Transmission_Cmd", "Engine_Cmd", "Motor1_Cmd", "Motor2_Cmd", "Wheel_Cmd")
    tx = tuple(SENSORS)

    def __init__(
        self,
        fmu: Path,
        parameters: Mapping[str, float] | None = None,
        noise: bool = False,
        grade: float = 0.0,
        cycle=None,
    ):
        self.fmu = fmu
        self.parameters = dict(parameters or {})
        self.noise = noise
        self.grade = grade
        self.cycle = cycle

    def start(self, ctx: NodeContext) -> None:
        self.plant = Plant(self.fmu, parameters=self.parameters, step=ctx.dt, start_time=0.0)
        self.rng = ctx.rng("plant")
        self._real, self._bool = self.plant.outputs(), self.plant.outputs("Boolean")
        self._layout()
        self._commands = [
            (*self.plant.input_slot(name), sig, default)
            for name, (sig, default) in COMMANDS.items()
        ]
        self.folder, self.db = ctx.folder, ctx.db
        self._every = samples_per_period(ctx.dt)
        self._truth = [] if self.folder is not None else None
        self._truth_index = [self.plant.output_index(out) for _, (out, _) in TRUTH.items()]
        self.metrics = Metrics(self.plant, self.cycle, ctx.dt)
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
        """Every sensor frame's values, offset, and noisy where the run asks for it: each
        value ``x = y + offset``, then ``x += |x| n`` with the next noise sample ``n``."""
        y = self._real.tolist() + self._bool.tolist()
        if not self.noise:
            return self._clean(y)
        if self._row == len(self._block):
            draws = self.rng.standard_normal((NOISE_BLOCK, self._n_noisy)) * NOISE_SCALE
            self._block, self._row = draws.tolist(), 0
        self._row += 1
        return self._noisy(self._block[self._row - 1], y)

    def _write_truth(self) -> None:
        """truth.parquet: the plant's own values of its monitored signals, before sensor
        noise and sensor faults (ground truth for residuals), row for row beside
        signals.parquet."""
        values = np.array(self._truth)
        values += np.array([offset for _, offset in TRUTH.values()])
        units = {s.name: s.unit or "" for m in self.db.cantools.messages for s in m.signals}
        columns = [(sig, values[:, i], {"unit": units.get(sig, "")}) for i, sig in enumerate(TRUTH)]
        times = np.arange(len(values)) * SAMPLE_PERIOD
        self.folder.write_table(TRUTH_FILE, times, columns)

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
        self._clean, self._noisy = _compiled(self._frames, noisy=False), _compiled(self._frames)
        self._block: list[list[float]] = []  # noise samples of the ticks ahead, a row a tick
        self._row = 0

    # -- Tunable: the FMU's parameters while it runs ---------------------------------------

    def parameter(self, name: str) -> float:
        return self.plant.parameter(name)

    def set_parameter(self, name: str, value: float) -> None:
        self.plant.set_parameter(name, value)

    def tunable(self, name: str) -> bool:
        return self.plant.variables[name].variability == "tunable"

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


def _compiled(frames: list[tuple[str, list]], noisy: bool = True):
    """`PlantNode._sensors` for one layout as straight-line code (as the codec compiles its
    messages): ``sensors(noise, y)`` with the noise, ``sensors(y)`` without."""
    lines = ["def sensors(noise, y):" if noisy else "def sensors(y):"]
    items, i, j = [], 0, 0
    for msg, signals in frames:
        fields = []
        for sig, index, offset, is_noisy in signals:
            lines.append(f"    x{j} = y[{index}] + {offset!r}")
            if noisy and is_noisy:
                lines.append(f"    x{j} += abs(x{j}) * noise[{i}]")
                i += 1
            fields.append(f"{sig!r}: x{j}")
            j += 1
        items.append(f"{msg!r}: {{{', '.join(fields)}}}")
    lines.append(f"    return {{{', '.join(items)}}}")
    namespace: dict = {}
    exec("\n".join(lines), namespace)  # noqa: S102 - source built above from the layout
    return namespace["sensors"]
