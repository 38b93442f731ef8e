"""Which nodes of a run share a SIL Kit participant (``--participants``).

A spec is groups separated by commas; a group is nodes joined by ``+`` (``plant+driver``),
``ecus`` (the six ECUs) or ``all`` (every node); ``each`` alone gives every node a
participant of its own. A node no group names is a participant of its own. Each group is
one process and one participant, named by its group (``plant+driver``, ``ecus``), a single
node by the node's name.
"""

from __future__ import annotations

from collections.abc import Sequence

from cosim.errors import ConfigError
from scenarios.options import NODES

ECUS = ("ptc", "bcu", "engine_ecu", "motor1_cu", "motor2_cu", "brake_cu")
#: The default: the nodes in one process beside the run's own participant (the fastest,
#: `benchmarks/closed_loop.py` reports every grouping's cost).
DEFAULT = "all"


def groups(spec: str, nodes: Sequence[str] = NODES) -> list[tuple[str, list[str]]]:
    """The participants of ``spec``: (name, its nodes in the run's order), in the order of
    their first node."""
    text = spec.strip()
    if text == "each":
        return [(n, [n]) for n in nodes]
    taken: dict[str, str] = {}
    out: list[tuple[str, list[str]]] = []
    for group in (g.strip() for g in text.split(",")):
        if group == "all":
            names = list(nodes)
        elif group == "ecus":
            names = [n for n in nodes if n in ECUS]
        else:
            names = [n.strip() for n in group.split("+")]
        for name in names:
            if name not in nodes:
                raise ConfigError(
                    f"--participants {spec}: no node '{name}' (the nodes: {', '.join(nodes)}; "
                    "or ecus, all, each)"
                )
            if name in taken:
                raise ConfigError(
                    f"--participants {spec}: node '{name}' is in both {taken[name]} and {group}"
                )
            taken[name] = group
        if not names:
            raise ConfigError(f"--participants {spec}: an empty group")
        out.append((names[0] if len(names) == 1 else group, [n for n in nodes if n in names]))
    out += [(n, [n]) for n in nodes if n not in taken]
    order = {n: i for i, n in enumerate(nodes)}
    return sorted(out, key=lambda g: order[g[1][0]])
