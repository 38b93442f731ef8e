"""The sixteen faults of the paper's Table 2, F2-F17, with the parameters of its Section IV:
severity 0.1 for sensor and parametric faults, 12 % message loss per 1 s, and the rest as
the text describes them. Each is a short configuration of a mechanism."""

from __future__ import annotations

import difflib
import importlib.util
import inspect
import sys
import traceback
from pathlib import Path

from cosim.errors import ConfigError
from faults.mechanisms import Babble, Burst, Drop, ParameterChange, SensorBias, Stale
from faults.script import FaultScript, Param, describe, parse_values


class F2(SensorBias):
    name, description, signal = "F2", "Battery current sensor fault", "Battery_Current"
    target = signal


class F3(SensorBias):
    name, description, signal = "F3", "Battery temperature sensor fault", "Battery_Temperature"
    target = signal


class F4(SensorBias):
    name, description, signal = "F4", "Engine speed sensor fault", "Engine_Speed"
    target = signal


class F5(SensorBias):
    name, description, signal = "F5", "Motor1 current sensor fault", "Motor1_Current"
    target = signal


class F6(SensorBias):
    name, description, signal = "F6", "Motor1 speed sensor fault", "Motor1_Speed"
    target = signal


class F7(SensorBias):
    name, description, signal = "F7", "Vehicle speed sensor fault", "Vehicle_Speed"
    target = signal


class F8(ParameterChange):
    name, description, parameter = "F8", "Wheel inertia fault", "wheel_inertia"
    target = parameter


class F9(Drop):
    name, description = "F9", "Engine message loss fault (12 % of frames in every 1 s)"
    node, table_message = "ptc", "EngineParam_ECU"
    target = table_message


class F10(Burst):
    name, description = "F10", "Burst loss of the engine message"
    node, table_message = "ptc", "EngineParam_ECU"
    target = table_message


class F11(Burst):
    name, description = "F11", "Burst loss of all messages from the PTC"
    node, all_messages, target = "ptc", True, "every PTC message"


class F12(Babble):
    name, description = "F12", "Too many messages from the battery (babbling idiot)"
    node, table_message = "bcu", "BattParam_ECU"
    target = table_message


class F13(ParameterChange):
    name, description, parameter = "F13", "Battery initial SOC fault", "battery_soc_init"
    target = parameter
    params = {
        **ParameterChange.params,
        "onset": Param(0.0, "s: an initial-SOC fault is there from the start", 0.0, 0.0),
    }


class F14(ParameterChange):
    name, description, parameter = "F14", "Wheel radius fault", "wheel_radius"
    target = parameter


class F15(Stale):
    name, description = "F15", "Engine message faulty data (outdated values)"
    node, table_message = "ptc", "EngineParam_ECU"
    target = table_message


class F16(Stale):
    name, description = "F16", "Motor1 message faulty data (outdated values)"
    node, table_message = "ptc", "Motor1Param_ECU"
    target = table_message


class F17(Stale):
    name, description = "F17", "Wheel (mechanical brake) message faulty data (outdated values)"
    node, table_message = "ptc", "Mechanical_BrkParam_ECU"
    target = table_message


CATALOG: dict[str, type[FaultScript]] = {
    c.name: c for c in (F2, F3, F4, F5, F6, F7, F8, F9, F10, F11, F12, F13, F14, F15, F16, F17)
}


def script_class(name: str) -> type[FaultScript]:
    """A fault by name, or a user's script by path (``path/to/file.py``, taking the one
    FaultScript subclass it defines, or ``file.py::ClassName``)."""
    if name in CATALOG:
        return CATALOG[name]
    path, _, cls_name = name.partition("::")
    if path.endswith(".py"):
        return _from_file(Path(path), cls_name)
    near = difflib.get_close_matches(name.upper(), CATALOG, n=1)
    hint = f" (did you mean {near[0]}?)" if near else ""
    raise ConfigError(
        f"no fault '{name}'{hint}; faults: {', '.join(CATALOG)}, or a script file by path"
    )


def _from_file(path: Path, cls_name: str) -> type[FaultScript]:
    if not path.is_file():
        raise ConfigError(f"fault script {path}: no such file")
    spec = importlib.util.spec_from_file_location(f"rbs_user_fault_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules[spec.name] = module  # type: ignore[union-attr]
    try:
        spec.loader.exec_module(module)  # type: ignore[union-attr]
    except SyntaxError as exc:
        raise ConfigError(f"fault script {path}:{exc.lineno}: {exc.msg}") from None
    except SystemExit as exc:
        raise ConfigError(f"fault script {path}: exits when imported ({exc.code})") from None
    except Exception as exc:
        raise ConfigError(f"fault script {path}:{where(exc, path)}: {describe(exc)}") from None
    found = [
        c
        for _, c in inspect.getmembers(module, inspect.isclass)
        if issubclass(c, FaultScript) and c.__module__ == module.__name__ and c.node
    ]
    if cls_name:
        found = [c for c in found if c.__name__ == cls_name]
    if len(found) != 1:
        raise ConfigError(
            f"fault script {path}: expected one FaultScript subclass with a node"
            f"{' named ' + cls_name if cls_name else ''}, found {len(found)}"
        )
    return found[0]


def where(exc: BaseException, path: Path) -> str:
    """The line of ``path`` an exception was raised from (its innermost frame there)."""
    lines = [f.lineno for f in traceback.extract_tb(exc.__traceback__) if Path(f.filename) == path]
    return str(lines[-1]) if lines else "?"


def make(spec: str) -> FaultScript:
    """A fault from ``NAME[:param=value,...]``, as on the command line."""
    name, values = split(spec)
    return script_class(name)(**parse_values(values, f"fault {name}"))


def split(spec: str) -> tuple[str, str]:
    """``F9:onset=1`` -> (F9, onset=1); ``a.py::Cls:onset=1`` -> (a.py::Cls, onset=1): the
    parameters follow the first colon that is not part of ``::``."""
    for i, ch in enumerate(spec):
        if ch == ":" and spec[i - 1 : i] != ":" and spec[i + 1 : i + 2] != ":":
            return spec[:i], spec[i + 1 :]
    return spec, ""
