"""Nodes by name. Node classes come from the ``rbs.nodes`` entry-point group, so that the
kernel knows none of the packages that provide them (python-can finds its interfaces the
same way)."""

from __future__ import annotations

import difflib
from functools import cache
from importlib.metadata import entry_points

from cosim.errors import ConfigError
from cosim.node import Node


@cache
def node_classes() -> dict[str, type[Node]]:
    """Every registered node class, by name."""
    return {ep.name: ep.load() for ep in entry_points(group="rbs.nodes")}


def node_class(name: str) -> type[Node]:
    """The node class registered as ``name``; a ConfigError lists the choices."""
    classes = node_classes()
    if name not in classes:
        near = difflib.get_close_matches(name, classes, n=1)
        hint = f" (did you mean {near[0]}?)" if near else ""
        raise ConfigError(f"no node named '{name}'{hint}; nodes: {', '.join(sorted(classes))}")
    return classes[name]
