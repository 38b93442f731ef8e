"""The command-line options that say which scenario and which bus, shared by ``rbs run``,
``rbs node`` and ``rbs monitor``, and the scenario they make. Making the parsers loads
nothing heavy (``rbs --help``): the scenario's modules load when a command reads one."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.cli import from_env
from cosim.errors import ConfigError
from cosim.options import BACKENDS, DEFAULT_PORT
from scenarios.nodes import NODES  # noqa: F401 - the nodes by name, for the commands

if TYPE_CHECKING:
    from scenarios.scenario import Scenario


def scenario_arguments(p: argparse.ArgumentParser, bus: str = "rbs_local") -> None:
    p.add_argument(
        "scenario",
        nargs="?",
        default=from_env("RBS_SCENARIO", "profile1"),
        help="a scenario .toml file or a built-in name (default: $RBS_SCENARIO, else profile1)",
    )
    p.add_argument(
        "--duration",
        type=float,
        metavar="S",
        default=from_env("RBS_DURATION"),
        help="simulated seconds (default: $RBS_DURATION, else the scenario's)",
    )
    p.add_argument("--seed", type=int, help="seed of every random number (default: the scenario's)")
    p.add_argument("--no-noise", action="store_true", help="switch the sensor noise off")
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="NAME[:P=V,...]",
        help="inject a fault of Table 2 (see `rbs faults`), e.g. F9 or "
        "F9:onset=100,rate=0.2; repeat for several; a path to a .py file runs your "
        "own FaultScript; $RBS_FAULTS adds faults separated by spaces",
    )
    p.add_argument(
        "--dbc",
        type=Path,
        metavar="FILE",
        help="the bus's DBC: the same messages and signals, in any layout (default: the "
        "scenario's, else the testbed's dbc/rbs.dbc)",
    )
    p.add_argument(
        "--bus",
        choices=BACKENDS,
        default=from_env("RBS_BUS", bus),
        help="python-can interface: rbs_local (in-process, zero-copy), virtual "
        "(python-can's in-process bus), udp_multicast or socketcan (one process per node) "
        f"(default: $RBS_BUS, else {bus})",
    )
    p.add_argument(
        "--channel",
        default=from_env("RBS_CHANNEL"),
        help="bus channel (default: $RBS_CHANNEL, else rbs, 239.74.163.2 or vcan0)",
    )
    p.add_argument(
        "--port",
        type=int,
        default=from_env("RBS_PORT", DEFAULT_PORT),
        help="udp_multicast port of the data bus; control uses the next two "
        f"(default: $RBS_PORT, else {DEFAULT_PORT}, where `rbs dump` and python-can's tools "
        "look)",
    )


def scenario_from(args: argparse.Namespace) -> Scenario:
    from scenarios.scenario import (
        check_duration,
        check_external,
        check_faults,
        check_seed,
        load_scenario,
    )

    scenario = load_scenario(args.scenario)
    changes: dict = {}
    if args.duration is not None:
        changes["duration"] = check_duration(args.duration, "--duration")
    if args.seed is not None:
        changes["seed"] = check_seed(args.seed, "--seed")
    if args.no_noise:
        changes["noise"] = False
    if args.dbc is not None:
        if not args.dbc.is_file():
            raise ConfigError(f"--dbc {args.dbc}: no such file")
        changes["dbc"] = args.dbc
    extra = os.environ.get("RBS_FAULTS", "").split()
    if args.fault or extra:
        check_faults(extra, "RBS_FAULTS")
        check_faults(args.fault, "--fault")
        changes["faults"] = [*scenario.faults, *extra, *args.fault]
    more = getattr(args, "external", None) or []  # rbs run's --external
    if more:
        changes["external"] = [*scenario.external, *more]
        check_external(changes["external"], "--external")
    return scenario.replace(**changes)


def port_of(value) -> int:
    """--port: a UDP port with room for the lockstep channel on the two after it."""
    try:
        port = int(value)
    except (TypeError, ValueError):
        port = -1
    if not 1024 <= port <= 65533:
        raise ConfigError(
            f"--port must be 1024..65533 (the two after it are the run's too), got {value}"
        )
    return port


def bitrate(text: str | None) -> int | None | str:
    """--bitrate: a positive number of bit/s, 'none', or not given (the default)."""
    if text is None:
        return "default"
    if text.strip().lower() == "none":
        return None
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value <= 0:
        raise ConfigError(f"--bitrate must be a positive number of bit/s or none, got {text!r}")
    return value
