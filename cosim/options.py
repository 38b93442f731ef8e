"""The kernel's settings as the command line shows them: the buses by name, their defaults,
and the options of a running bus. This module imports nothing but the standard library (and
`cosim.cli`'s `from_env`), so that ``rbs --help`` and ``rbs COMMAND --help`` build every
parser without loading python-can, numpy or the kernel; `cosim.bus` takes its names from
here, and `cosim.timedbus` has the same two defaults (a test holds them equal)."""

from __future__ import annotations

import argparse

from cosim.cli import from_env

#: Backends that run every node in this process.
IN_PROCESS = ("rbs_local", "virtual")
#: Backends with one process per node.
MULTI_PROCESS = ("udp_multicast", "socketcan")
#: Vector SIL Kit: one participant per group of nodes, on a SIL Kit CAN network.
SILKIT = "silkit"
BACKENDS = (*IN_PROCESS, *MULTI_PROCESS, SILKIT)
#: The buses another process can join while a run is on them (`rbs dump`, `rbs monitor`).
LIVE_BUSES = (*MULTI_PROCESS, SILKIT)
#: The data port of a multi-process run where none is given (python-can's tools look here);
#: its lockstep channel is on the port above it.
DEFAULT_PORT = 43113
#: The timed bus's bit rate and transmit queue, as `cosim.timedbus` has them.
DEFAULT_BITRATE = 500_000
DEFAULT_TX_BUFFERS = 32


def add_registry_argument(p, own: bool = False) -> None:
    """--registry: the SIL Kit registry of a run (default $RBS_REGISTRY, else SIL Kit's own
    silkit://localhost:8500; with ``own``, the run's: else it starts one of its own)."""
    fallback = None if own else "silkit://localhost:8500"
    otherwise = "the run starts one of its own on a free port" if own else fallback
    p.add_argument(
        "--registry",
        metavar="silkit://HOST:PORT",
        default=from_env("RBS_REGISTRY", fallback),
        help=f"on silkit, the run's SIL Kit registry (default: $RBS_REGISTRY, else {otherwise})",
    )


def add_live_bus_arguments(p: argparse.ArgumentParser) -> None:
    """--bus, --channel, --port of a running bus (defaults from $RBS_BUS, $RBS_CHANNEL,
    $RBS_PORT) and --timeout."""
    p.add_argument(
        "--bus",
        default=from_env("RBS_BUS", "udp_multicast"),
        help="the interface of the running bus: udp_multicast, socketcan or silkit "
        "(default: $RBS_BUS, else udp_multicast)",
    )
    add_registry_argument(p)
    p.add_argument(
        "--channel",
        default=from_env("RBS_CHANNEL"),
        help="channel (default: $RBS_CHANNEL, else 239.74.163.2, vcan0 or, on silkit, the "
        "network CAN1)",
    )
    p.add_argument(
        "--port",
        type=int,
        default=from_env("RBS_PORT", DEFAULT_PORT),
        help=f"the run's data port; its lockstep channel is on the next (default: $RBS_PORT, "
        f"else {DEFAULT_PORT})",
    )
    p.add_argument(
        "--timeout",
        type=float,
        metavar="S",
        help="stop once nothing has been heard for S seconds, before the first frame too "
        "(default: a run's end, else Ctrl-C)",
    )
