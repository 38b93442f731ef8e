"""Joining a running multi-process or vcan bus from another process (``rbs dump``,
``rbs monitor``): the shared command-line options and the bus they open."""

from __future__ import annotations

import argparse
import time

import can

from cosim.bus import BusSpec
from cosim.cli import from_env
from cosim.errors import ConfigError

LIVE_BUSES = ("udp_multicast", "socketcan")


def add_live_bus_arguments(p: argparse.ArgumentParser) -> None:
    """--bus, --channel, --port of a running bus (defaults from $RBS_BUS, $RBS_CHANNEL,
    $RBS_PORT) and --timeout."""
    p.add_argument(
        "--bus",
        default=from_env("RBS_BUS", "udp_multicast"),
        help="the interface of the running bus: udp_multicast or socketcan "
        "(default: $RBS_BUS, else udp_multicast)",
    )
    p.add_argument(
        "--channel",
        default=from_env("RBS_CHANNEL"),
        help="channel (default: $RBS_CHANNEL, else 239.74.163.2 or vcan0)",
    )
    p.add_argument(
        "--port",
        type=int,
        default=from_env("RBS_PORT", 43113),
        help="udp_multicast port (default: $RBS_PORT, else 43113)",
    )
    p.add_argument(
        "--timeout",
        type=float,
        metavar="S",
        help="stop once the bus has been quiet for S seconds after a frame "
        "(default: run until Ctrl-C)",
    )


def open_live_bus(args: argparse.Namespace) -> tuple[can.BusABC, str]:
    """The bus the options name, and its channel."""
    if args.bus not in LIVE_BUSES:
        raise ConfigError(f"a running bus is {' or '.join(LIVE_BUSES)}, not {args.bus}")
    spec = BusSpec(args.bus, args.channel, port=args.port)
    channel = spec.where
    bus = spec.open()
    _enlarge_receive_buffer(bus)  # a tool that falls behind for a moment loses no frame
    return bus, channel


class Quiet:
    """Tells when a live bus has been quiet for ``timeout`` seconds after a frame (never,
    with ``timeout`` None): `heard` at each frame, `over` to ask."""

    def __init__(self, timeout: float | None):
        self.timeout = timeout
        self.last: float | None = None

    def heard(self) -> None:
        self.last = time.monotonic()

    def over(self) -> bool:
        return (
            self.timeout is not None
            and self.last is not None
            and time.monotonic() - self.last > self.timeout
        )


def _enlarge_receive_buffer(bus: can.BusABC, size: int = 4 << 20) -> None:
    """A bigger socket buffer for python-can's udp_multicast socket."""
    import socket

    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)
    if sock is None:
        return
    for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if option is not None:
            try:
                sock.setsockopt(socket.SOL_SOCKET, option, size)
                return
            except OSError:
                continue
