"""One running instance of the plant FMU, stepped through fmpy.

`Plant` is the master side of the co-simulation for the plant: it instantiates the FMU with
fmpy's ``FMU2Slave``, sets parameters in initialisation mode, then on each call of `step`
writes every input, calls ``fmi2DoStep`` at the communication point ``t0 + k h`` and reads
every output. Inputs and outputs live in preallocated ctypes buffers (viewed as NumPy arrays),
so a step costs the FMI calls and no Python allocation; with the compiled stepper
(``plant/native/fmistep.c``, built at first use) those calls are made from C in one Python
call, else through ctypes one by one.
"""

from __future__ import annotations

import atexit
import ctypes
import difflib
import logging
import shutil
from collections import deque
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2Boolean,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Integer,
    fmi2Real,
    fmi2ValueReference,
)
from fmpy.logging import addLoggerProxy  # formats the FMU's printf-style messages

from cosim.errors import ConfigError, SimulationError
from plant.build import fmu_path
from plant.stepper import stepper

log = logging.getLogger("plant.fmu")

_EXTRACTED: dict[tuple, str] = {}
_LEVELS = [
    logging.DEBUG,
    logging.WARNING,
    logging.WARNING,
    logging.ERROR,
    logging.ERROR,
    logging.INFO,
]
_CTYPES = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}


def _unzipped(fmu: Path) -> str:
    """The FMU extracted once per process and file (many instances share it); a rebuilt
    file is extracted anew."""
    stat = fmu.stat()
    key = (fmu.resolve(), stat.st_mtime_ns, stat.st_size)
    if key not in _EXTRACTED:
        folder = extract(str(key[0]))
        _EXTRACTED[key] = folder
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return _EXTRACTED[key]


class _Buffers:
    """Value references and values of one FMI type, as ctypes arrays and a NumPy view."""

    def __init__(self, vtype: str, refs: list[int]):
        self.n = len(refs)
        self.refs = (fmi2ValueReference * self.n)(*refs)
        self.values = (_CTYPES[vtype] * self.n)()
        self.array = np.ctypeslib.as_array(self.values) if self.n else np.zeros(0)


class Plant:
    """The plant FMU, stepped at a fixed communication step ``step`` from ``start_time``.

    ``parameters`` maps parameter names of the FMU to values (set in initialisation mode).
    Inputs are written with `set`, outputs read with `get` or the `outputs` arrays after
    `step`. Use as a context manager, or call `close`.
    """

    def __init__(
        self,
        fmu: str | Path | None = None,
        parameters: Mapping[str, float] | None = None,
        step: float = 0.01,
        start_time: float = 0.0,
        name: str = "plant",
    ):
        if fmu is None:
            fmu = fmu_path()
        self.path = Path(fmu)
        self.model = read_model_description(str(self.path))
        self.variables = {v.name: v for v in self.model.modelVariables}
        self.messages: deque[tuple[int, str]] = deque(maxlen=200)
        self.step_size = float(step)
        self.start_time = float(start_time)
        self.steps = 0
        self._parameters: dict[str, float] = {}
        self._fmu = FMU2Slave(
            guid=self.model.guid,
            unzipDirectory=_unzipped(self.path),
            modelIdentifier=self.model.coSimulation.modelIdentifier,
            instanceName=name,
        )
        self._callbacks = self._make_callbacks()
        self._fmu.instantiate(callbacks=self._callbacks)
        self._alive = True
        self._inputs = self._group("input")
        self._outputs = self._group("output")
        self._index = {
            n: (t, i) for t, (names, _) in self._inputs.items() for i, n in enumerate(names)
        }
        self._do_step = self._fmu.dll.fmi2DoStep
        self._writes = self._calls(self._inputs, "Set")
        self._reads = self._calls(self._outputs, "Get")
        self._stepper = stepper(self._fmu.component, self._do_step, self._writes, self._reads)
        self._out_index = {
            n: (t, i) for t, (names, _) in self._outputs.items() for i, n in enumerate(names)
        }
        try:
            self._fmu.setupExperiment(startTime=self.start_time)
            self._fmu.enterInitializationMode()
            self._set_parameters(parameters or {})
            self._fmu.exitInitializationMode()
            self._read(self._inputs)
            self._read(self._outputs)
        except FMICallException as exc:
            self.close()
            raise self._error(exc) from None

    # -- set-up -------------------------------------------------------------------------

    def _make_callbacks(self) -> fmi2CallbackFunctions:
        def logger(env, instance, status, category, message):
            text = message.decode("utf-8", "replace")
            self.messages.append((status, text))
            log.log(_LEVELS[min(status, 5)], "%s: %s", instance.decode(), text)

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        addLoggerProxy(ctypes.byref(callbacks))
        return callbacks

    def _group(self, causality: str) -> dict[str, tuple[list[str], _Buffers]]:
        groups: dict[str, tuple[list[str], _Buffers]] = {}
        for vtype in ("Real", "Integer", "Boolean"):
            chosen = [
                v for v in self.model.modelVariables if v.causality == causality and v.type == vtype
            ]
            groups[vtype] = (
                [v.name for v in chosen],
                _Buffers(vtype, [v.valueReference for v in chosen]),
            )
        return groups

    def _variable(self, name: str, causality: Iterable[str]):
        v = self.variables.get(name)
        allowed = tuple(causality)
        if v is None or v.causality not in allowed:
            names = [n for n, x in self.variables.items() if x.causality in allowed]
            near = difflib.get_close_matches(name, names, n=3)
            hint = f"; did you mean {', '.join(near)}?" if near else ""
            raise ConfigError(f"{self.path.name}: no {'/'.join(allowed)} named '{name}'{hint}")
        return v

    def _set_parameters(self, parameters: Mapping[str, float]) -> None:
        for name, value in parameters.items():
            v = self._variable(name, ["parameter"])
            setter = {
                "Real": self._fmu.setReal,
                "Integer": self._fmu.setInteger,
                "Boolean": self._fmu.setBoolean,
            }[v.type]
            setter([v.valueReference], [value])

    # -- stepping -----------------------------------------------------------------------

    @property
    def time(self) -> float:
        """Current communication point, s."""
        return self.start_time + self.steps * self.step_size

    @property
    def input_names(self) -> list[str]:
        return [n for names, _ in self._inputs.values() for n in names]

    @property
    def output_names(self) -> list[str]:
        return [n for names, _ in self._outputs.values() for n in names]

    def set(self, **values: float) -> None:
        """Sets inputs by name; they are written to the FMU at the next `step`."""
        for name, value in values.items():
            if name not in self._index:
                self._variable(name, ["input"])
            vtype, i = self._index[name]
            self._inputs[vtype][1].array[i] = value

    def get(self, name: str) -> float:
        """Latest value of an output (or input) by name."""
        if name in self._out_index:
            vtype, i = self._out_index[name]
            return float(self._outputs[vtype][1].array[i])
        if name in self._index:
            vtype, i = self._index[name]
            return float(self._inputs[vtype][1].array[i])
        self._variable(name, ["output", "input"])
        raise AssertionError("unreachable")

    def outputs(self, vtype: str = "Real") -> np.ndarray:
        """View of the output values of one type, in the order of `output_names`."""
        return self._outputs[vtype][1].array

    def input_slot(self, name: str) -> tuple[np.ndarray, int]:
        """The buffer an input is written from at each step, and its position in it."""
        if name not in self._index:
            self._variable(name, ["input"])
        vtype, i = self._index[name]
        return self._inputs[vtype][1].array, i

    def reader(self, name: str) -> tuple[np.ndarray, int]:
        """The buffer an output of any type lives in after each step, and its position."""
        if name not in self._out_index:
            self._variable(name, ["output"])
        vtype, i = self._out_index[name]
        return self._outputs[vtype][1].array, i

    def output_index(self, name: str) -> int:
        """Position of a Real output in `outputs()`."""
        vtype, i = self._out_index.get(name) or (None, -1)
        if vtype != "Real":
            self._variable(name, ["output"])
            raise ConfigError(f"{self.path.name}: output '{name}' is not a Real")
        return i

    def step(self) -> None:
        """Writes all inputs, advances one communication step, reads all outputs.

        The hot path calls the FMI functions fmpy loaded (with the argument types fmpy gave
        them) directly, checking each status as fmpy's wrapper would: from C in one call
        where the compiled stepper is built."""
        failed = self._stepper.step(self.start_time + self.steps * self.step_size, self.step_size)
        if failed < 0:
            self.steps += 1
            return
        if failed > len(self._writes):
            self.steps += 1  # fmi2DoStep returned: the FMU's time moved on, a read failed
        calls = [c[0] for c in self._writes] + [self._do_step] + [c[0] for c in self._reads]
        self._failed(calls[failed])

    def _failed(self, call) -> None:
        raise self._error(FMICallException(function=call.__name__, status=3))

    def _calls(self, groups: dict[str, tuple[list[str], _Buffers]], verb: str) -> list[tuple]:
        """The FMI functions that move every value of ``groups``, one per non-empty type."""
        return [
            (getattr(self._fmu.dll, f"fmi2{verb}{t}"), b.refs, b.n, b.values)
            for t, (_, b) in groups.items()
            if b.n
        ]

    def _read(self, groups: dict[str, tuple[list[str], _Buffers]]) -> None:
        for call, refs, n, values in self._calls(groups, "Get"):
            call(self._fmu.component, refs, n, values)

    def set_parameter(self, name: str, value: float) -> None:
        """Changes a tunable parameter between steps (FMI 2.0 allows it in step mode)."""
        v = self._variable(name, ["parameter"])
        if v.variability != "tunable":
            raise ConfigError(
                f"{self.path.name}: parameter '{name}' is fixed; it can only be "
                "given when the plant is created"
            )
        try:
            self._fmu.setReal([v.valueReference], [value])
        except FMICallException as exc:
            raise self._error(exc) from None
        self._parameters.pop(name, None)

    def parameter(self, name: str) -> float:
        """Value of a parameter or calculated parameter as the FMU holds it."""
        if name not in self._parameters:  # fixed after initialisation: read once
            v = self._variable(name, ["parameter", "calculatedParameter"])
            getter = {
                "Real": self._fmu.getReal,
                "Integer": self._fmu.getInteger,
                "Boolean": self._fmu.getBoolean,
            }[v.type]
            self._parameters[name] = float(getter([v.valueReference])[0])
        return self._parameters[name]

    def _error(self, exc: FMICallException) -> SimulationError:
        last = next((m for s, m in reversed(self.messages) if s >= 3), None)
        detail = f": {last}" if last else ""
        return SimulationError(f"plant FMU {exc.function} failed at t = {self.time:g} s{detail}")

    # -- lifetime -----------------------------------------------------------------------

    def close(self) -> None:
        """Frees the FMU instance; safe to call twice."""
        if getattr(self, "_alive", False):
            self._alive = False
            self._fmu.freeInstance()

    def __enter__(self) -> Plant:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()


def built_parameters(fmu: Path, parameters: Mapping[str, float]) -> dict[str, float]:
    """Every Real parameter and calculated parameter of the plant as ``fmu`` builds it with
    ``parameters``: the vehicle as a run's controllers know it."""
    with Plant(fmu, parameters) as p:
        return {
            name: p.parameter(name)
            for name, v in p.variables.items()
            if v.causality in ("parameter", "calculatedParameter") and v.type == "Real"
        }


def parameter_ranges(fmu: Path) -> dict[str, tuple[float, float, bool]]:
    """Every parameter of the plant: the range it may take and whether it may change while
    the plant runs (tunable), from the FMU's model description."""
    out = {}
    for v in read_model_description(str(fmu)).modelVariables:
        if v.causality == "parameter":
            low = float(v.min) if v.min is not None else -np.inf
            high = float(v.max) if v.max is not None else np.inf
            out[v.name] = (low, high, v.variability == "tunable")
    return out
