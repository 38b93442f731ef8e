"""``rbs faults``: the faults that can be injected, with their parameters."""

from __future__ import annotations

import argparse

from faults.catalog import CATALOG


def add_faults_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "faults",
        help="list the faults that can be injected",
        description="The faults of the paper's Table 2, with their parameters "
        "and defaults. Use them as `rbs run --fault NAME[:param=value,...]`.",
    )
    p.set_defaults(func=_faults)


def _faults(args: argparse.Namespace) -> int:
    for cls in CATALOG.values():
        params = ", ".join(f"{k}={p.default:g}" for k, p in cls.spec().items())
        print(f"{cls.name:<4} {cls.description} [node {cls.node}, {cls.target}]")
        print(f"     {params}")
    return 0
