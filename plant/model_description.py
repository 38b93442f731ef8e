"""modelDescription.xml of the plant FMU, generated from the C variable table.

The FMU's variables are declared once, in the ``VARIABLES(X)`` table of the model's
``config.h``; the C code builds its value-reference table from it and this module writes the
XML from it, so the two cannot drift apart.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

from cosim.errors import BuildError

#: SI base-unit exponents (and factor) of every unit the model may use.
UNITS: dict[str, tuple[dict[str, int], float]] = {
    "kg": ({"kg": 1}, 1.0),
    "m": ({"m": 1}, 1.0),
    "m2": ({"m": 2}, 1.0),
    "s": ({"s": 1}, 1.0),
    "A": ({"A": 1}, 1.0),
    "K": ({"K": 1}, 1.0),
    "V": ({"kg": 1, "m": 2, "s": -3, "A": -1}, 1.0),
    "W": ({"kg": 1, "m": 2, "s": -3}, 1.0),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, 1.0),
    "J/K": ({"kg": 1, "m": 2, "s": -2, "K": -1}, 1.0),
    "W/K": ({"kg": 1, "m": 2, "s": -3, "K": -1}, 1.0),
    "kg.m2": ({"kg": 1, "m": 2}, 1.0),
    "kg/m3": ({"kg": 1, "m": -3}, 1.0),
    "kg/s": ({"kg": 1, "s": -1}, 1.0),
    "m/s": ({"m": 1, "s": -1}, 1.0),
    "m/s2": ({"m": 1, "s": -2}, 1.0),
    "rad": ({"rad": 1}, 1.0),
    "rad/s": ({"rad": 1, "s": -1}, 1.0),
    "A.h": ({"A": 1, "s": 1}, 3600.0),
}

#: Display units offered beside a base unit: name, factor, offset (display = factor*x + offset).
DISPLAY_UNITS: dict[str, tuple[str, float, float]] = {
    "K": ("degC", 1.0, -273.15),
    "rad/s": ("rpm", 30.0 / math.pi, 0.0),
    "m/s": ("km/h", 3.6, 0.0),
}

_CAUSALITY = {
    "PARAMETER": "parameter",
    "CALCULATED": "calculatedParameter",
    "INPUT": "input",
    "OUTPUT": "output",
}
_TYPE = {"REAL": "Real", "INTEGER": "Integer", "BOOLEAN": "Boolean"}


@dataclass(frozen=True)
class Variable:
    """One row of the C variable table."""

    type: str  # Real | Integer | Boolean
    causality: str  # FMI causality
    variability: str  # FMI variability
    name: str
    start: str
    min: str | None
    max: str | None
    unit: str | None
    description: str

    @property
    def has_start(self) -> bool:
        """FMI 2.0: parameters and inputs carry a start value; calculated ones do not."""
        return self.causality in ("parameter", "input")


def _identifier(text: str, macro: str, path: Path) -> str:
    match = re.search(rf'#define\s+{macro}\s+"([^"]+)"', text)
    if not match:
        raise BuildError(f"{path}: #define {macro} not found")
    return match.group(1)


def read_config(path: Path) -> tuple[str, str, list[Variable]]:
    """Model identifier, GUID and variables (in value-reference order) from ``config.h``."""
    text = path.read_text()
    lines = text.splitlines()
    try:
        first = next(i for i, line in enumerate(lines) if line.startswith("#define VARIABLES(X)"))
    except StopIteration:
        raise BuildError(f"{path}: no VARIABLES(X) table") from None
    body = []
    for line in lines[first:]:  # the macro continues while its lines end in a backslash
        body.append(line)
        if not line.rstrip().endswith("\\"):
            break
    variables = []
    for lineno, line in enumerate(body, first + 1):
        match = re.match(r"\s*X\((.*)\)\s*\\?\s*$", line)
        if match:
            variables.append(_parse_row(match.group(1), path, lineno))
    if not variables:
        raise BuildError(f"{path}: the VARIABLES(X) table is empty")
    return (
        _identifier(text, "MODEL_IDENTIFIER", path),
        _identifier(text, "MODEL_GUID", path),
        variables,
    )


def _parse_row(inner: str, path: Path, lineno: int) -> Variable:
    fields = next(csv.reader([inner], skipinitialspace=True))
    if len(fields) != 9:
        raise BuildError(f"{path}: VARIABLES row {lineno} has {len(fields)} fields, expected 9")
    vtype, causality, variability, name, start, lo, hi, unit, description = (
        f.strip() for f in fields
    )
    return Variable(
        type=_TYPE[vtype],
        causality=_CAUSALITY[causality],
        variability=variability.lower(),
        name=name,
        start=start,
        min=None if lo == "NOLIM" else lo,
        max=None if hi == "NOLIM" else hi,
        unit=None if unit in ("", "1") else unit,
        description=description,
    )


def _number(text: str, vtype: str) -> str:
    if vtype == "Boolean":
        return "true" if float(text) else "false"
    if vtype == "Integer":
        return str(int(float(text)))
    return repr(float(text))


def _unit_definitions(variables: list[Variable]) -> list[str]:
    lines = ["  <UnitDefinitions>"]
    for unit in sorted({v.unit for v in variables if v.unit}):
        if unit not in UNITS:
            raise BuildError(f"unit '{unit}' is not in plant.model_description.UNITS")
        exponents, factor = UNITS[unit]
        attrs = " ".join(f'{k}="{e}"' for k, e in exponents.items())
        if factor != 1.0:
            attrs += f' factor="{factor!r}"'
        lines.append(f"    <Unit name={quoteattr(unit)}>")
        lines.append(f"      <BaseUnit {attrs}/>")
        if unit in DISPLAY_UNITS:
            name, dfactor, offset = DISPLAY_UNITS[unit]
            lines.append(
                f'      <DisplayUnit name="{name}" factor="{dfactor!r}" offset="{offset!r}"/>'
            )
        lines.append("    </Unit>")
    lines.append("  </UnitDefinitions>")
    return lines


def _scalar_variable(index: int, v: Variable) -> list[str]:
    attrs = (
        f'name="{v.name}" valueReference="{index}" causality="{v.causality}" '
        f'variability="{v.variability}"'
    )
    if v.causality == "calculatedParameter":
        attrs += ' initial="calculated"'
    attrs += f" description={quoteattr(v.description)}"
    typed = []
    if v.has_start:
        typed.append(f'start="{_number(v.start, v.type)}"')
    if v.type != "Boolean":
        if v.min is not None:
            typed.append(f'min="{_number(v.min, v.type)}"')
        if v.max is not None:
            typed.append(f'max="{_number(v.max, v.type)}"')
    if v.unit:
        typed.append(f'unit="{v.unit}"')
    return [
        f"    <ScalarVariable {attrs}>",
        f"      <{v.type} {' '.join(typed)}/>".replace(" />", "/>"),
        "    </ScalarVariable>",
    ]


def render(
    identifier: str, guid: str, variables: list[Variable], sources: list[str], version: str
) -> str:
    """The whole modelDescription.xml."""
    lines = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        '<fmiModelDescription fmiVersion="2.0"',
        f'  modelName="{identifier}"',
        f'  guid="{guid}"',
        '  description="Series-parallel HEV powertrain of the regenerative braking system'
        ' (rbs-testbed)"',
        f'  version="{version}"',
        '  generationTool="rbs-testbed"',
        '  variableNamingConvention="flat"',
        '  numberOfEventIndicators="0">',
        f'  <CoSimulation modelIdentifier="{identifier}"'
        ' canHandleVariableCommunicationStepSize="true"'
        ' canGetAndSetFMUstate="true" canSerializeFMUstate="true">',
        "    <SourceFiles>",
        *(f'      <File name="{name}"/>' for name in sources),
        "    </SourceFiles>",
        "  </CoSimulation>",
        *_unit_definitions(variables),
        "  <LogCategories>",
        '    <Category name="logEvents" description="Model events, when debug logging is on"/>',
        '    <Category name="logStatusWarning" description="Clamped inputs and model warnings"/>',
        '    <Category name="logStatusError" description="Rejected calls and values"/>',
        "  </LogCategories>",
        '  <DefaultExperiment startTime="0.0" stopTime="1400.0" stepSize="0.01"/>',
        "  <ModelVariables>",
    ]
    for index, v in enumerate(variables):
        lines.extend(_scalar_variable(index, v))
    outputs = [i + 1 for i, v in enumerate(variables) if v.causality == "output"]
    unknowns = [
        i + 1 for i, v in enumerate(variables) if v.causality in ("output", "calculatedParameter")
    ]
    lines += [
        "  </ModelVariables>",
        "  <ModelStructure>",
        "    <Outputs>",
        *(f'      <Unknown index="{i}"/>' for i in outputs),
        "    </Outputs>",
        "    <InitialUnknowns>",
        *(f'      <Unknown index="{i}"/>' for i in unknowns),
        "    </InitialUnknowns>",
        "  </ModelStructure>",
        "</fmiModelDescription>",
        "",
    ]
    return "\n".join(lines)
