"""The plant's sub-commands of ``rbs``: ``rbs fmu`` and ``rbs plant``. Only their parsers
are made at import (``rbs --help``): fmpy, numpy and the plant load when a command runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from cosim.errors import ConfigError
from plant.manoeuvres import MANOEUVRES


def add_fmu_command(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fmu",
        help="build the plant FMU if needed and print its path",
        description="Build the powertrain plant FMU (FMI 2.0 co-simulation) from its C sources "
        "if the cache has none for the current sources and compiler, validate it with fmpy, and "
        "print the path of the .fmu on the last line.",
    )
    p.add_argument("--rebuild", action="store_true", help="build even if a cached FMU exists")
    p.add_argument(
        "--cc", metavar="COMPILER", help="C compiler to use (default: $CC, cc, gcc, clang)"
    )
    p.set_defaults(func=_fmu)


def _fmu(args: argparse.Namespace) -> int:
    from fmpy.validation import validate_fmu

    from plant.build import fmu_path

    path = fmu_path(cc=args.cc, rebuild=args.rebuild)
    problems = validate_fmu(str(path))
    for problem in problems:
        print(f"validation: {problem}")
    print(
        f"{path.stat().st_size / 1024:.0f} KiB, fmpy validation: "
        f"{'passed' if not problems else f'{len(problems)} problem(s)'}"
    )
    print(path)
    return 1 if problems else 0


def add_plant_command(sub: argparse._SubParsersAction) -> None:
    listing = "; ".join(f"{m.name}: {m.description}" for m in MANOEUVRES.values())
    p = sub.add_parser(
        "plant",
        help="run the plant alone through the standard test-bench manoeuvres",
        description="Step the plant FMU through open-loop test-bench manoeuvres and print their "
        f"figures of merit. Manoeuvres: {listing}. Writes one CSV per manoeuvre and plant.png.",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("runs/plant"),
        metavar="DIR",
        help="output folder (default: runs/plant)",
    )
    p.add_argument(
        "--step",
        type=float,
        default=0.01,
        metavar="S",
        help="communication step in seconds (default: 0.01)",
    )
    p.add_argument(
        "manoeuvres",
        nargs="*",
        metavar="MANOEUVRE",
        choices=[[], *MANOEUVRES],
        help="which to run (default: all)",
    )
    p.set_defaults(func=_plant)


def _plant(args: argparse.Namespace) -> int:
    if not args.step > 0:
        raise ConfigError(f"--step must be positive, got {args.step}")
    from plant import bench
    from plant.build import fmu_path
    from plant.instance import Plant

    fmu = fmu_path()
    with Plant(fmu) as p:
        mass = p.parameter("vehicle_mass")
    print(f"plant FMU {fmu.name}: vehicle mass {mass:.0f} kg")
    records = []
    for name in args.manoeuvres or list(MANOEUVRES):
        record = bench.run(MANOEUVRES[name], fmu, step=args.step)
        bench.write_csv(record, args.out / f"{name}.csv")
        records.append(record)
        print(f"  {name:<13} {bench.summary(record, mass)}")
    bench.plot(records, args.out / "plant.png")
    print(f"wrote {len(records)} CSV files and plant.png to {args.out}")
    return 0
