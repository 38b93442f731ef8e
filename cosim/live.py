"""Joining a running multi-process or vcan bus from another process (``rbs dump``,
``rbs monitor``): the shared command-line options and the bus they open."""

from __future__ import annotations

import argparse

import can


def add_live_bus_arguments(p: argparse.ArgumentParser) -> None:
    """--bus, --channel and --port of a running bus."""
    p.add_argument(
        "--bus",
        choices=("udp_multicast", "socketcan"),
        default="udp_multicast",
        help="the interface of the running bus (default: udp_multicast)",
    )
    p.add_argument("--channel", help="channel (default: 239.74.163.2 or vcan0)")
    p.add_argument("--port", type=int, default=43113, help="udp_multicast port (default: 43113)")


def open_live_bus(args: argparse.Namespace) -> tuple[can.BusABC, str]:
    """The bus the options name, and its channel."""
    from cosim.run import DEFAULT_CHANNEL, BusSpec

    channel = args.channel or DEFAULT_CHANNEL[args.bus]
    options = {"port": args.port} if args.bus == "udp_multicast" else {}
    return BusSpec(args.bus, channel, options).open(), channel
