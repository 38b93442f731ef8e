"""``rbs faults``: the faults that can be injected, with their parameters."""

from __future__ import annotations

import argparse


def add_faults_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "faults",
        help="list the faults that can be injected",
        description="The faults of the paper's Table 2, with their parameters "
        "and defaults. Use them as `rbs run --fault NAME[:param=value,...]`; a value "
        "outside a parameter's range is refused before the run starts.",
    )
    p.add_argument(
        "--ranges",
        action="store_true",
        help="also each parameter on its own line: default, the range it may take, meaning",
    )
    p.set_defaults(func=_faults)


def _faults(args: argparse.Namespace) -> int:
    from faults.catalog import CATALOG  # the scripts and the kernel: not for --help

    for cls in CATALOG.values():
        params = ", ".join(f"{k}={p.default:g}" for k, p in cls.spec().items())
        print(f"{cls.name:<4} {cls.description} [node {cls.node}, {cls.target}]")
        print(f"     {params}")
        if args.ranges:
            for k, p in cls.spec().items():
                print(f"       {k:<9} {p.default:<6g} [{p.low:g}, {p.high:g}]  {p.help}")
    return 0
