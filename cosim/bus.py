"""Which python-can interface carries a run, and its settings: the backends by name."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import can

from cosim.errors import ConfigError, SimulationError
from cosim.options import BACKENDS, DEFAULT_PORT, IN_PROCESS, MULTI_PROCESS, SILKIT
from cosim.timedbus import DEFAULT_BITRATE, DEFAULT_TX_BUFFERS

__all__ = [
    "BACKENDS",
    "DEFAULT_CHANNEL",
    "DEFAULT_PORT",
    "IN_PROCESS",
    "MULTI_PROCESS",
    "SILKIT",
    "BusSpec",
]


@dataclass
class BusSpec:
    """Which python-can interface carries the run, and its settings. ``bitrate`` makes an
    in-process bus a timed one (`cosim.timedbus`): by default 500 kbit/s in one process;
    None is the ideal bus, which carries any number of frames at once (the multi-process
    buses carry frames as their transport does). ``tx_buffers``: the frames each
    identifier's transmit queue holds in a node's controller on the timed bus. ``port``: the
    udp_multicast port (python-can's default where None). On SIL Kit, ``channel`` is the CAN
    network's name and ``registry`` the registry's URI (None: the run starts its own)."""

    interface: str = "rbs_local"
    channel: str | None = None
    port: int | None = None
    bitrate: int | None | Literal["default"] = "default"
    tx_buffers: int = DEFAULT_TX_BUFFERS
    registry: str | None = None

    def __post_init__(self):
        if self.interface not in DEFAULT_CHANNEL:  # a name from the environment ($RBS_BUS)
            raise ConfigError(
                f"no bus '{self.interface}': one of {', '.join(DEFAULT_CHANNEL)} (--bus, $RBS_BUS)"
            )
        if self.bitrate == "default":
            self.bitrate = DEFAULT_BITRATE if self.interface in IN_PROCESS else None
        b = self.bitrate
        if b is not None and (isinstance(b, bool) or not isinstance(b, int) or b <= 0):
            raise ConfigError(f"bitrate must be a positive number of bit/s or none, got {b!r}")
        if b is not None and self.interface not in IN_PROCESS:
            raise ConfigError(
                f"the timed bus runs in one process ({', '.join(IN_PROCESS)}); "
                f"{self.interface} carries frames as they come: use bitrate none"
            )
        r = self.registry
        if r is not None and (not isinstance(r, str) or not r.startswith("silkit://")):
            raise ConfigError(f"registry must be a silkit://HOST:PORT URI, got {r!r}")
        n = self.tx_buffers
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ConfigError(f"tx_buffers must be a whole number of frames >= 1, got {n!r}")

    @property
    def where(self) -> str:
        """The channel, or the interface's default one."""
        return self.channel or DEFAULT_CHANNEL[self.interface]

    def open(self, filters: list[dict] | None = None) -> can.BusABC:
        """A bus connection; ``filters`` are applied only where the interface routes by ID
        (rbs_local) or filters in the kernel (socketcan). python-can's software filtering
        makes ``recv(0)`` return None at the first frame it filters out, with more waiting,
        which would let frames slip into the next tick: the node runtime ignores frames it
        does not receive instead."""
        channel = self.where
        extra: dict[str, Any] = {"preserve_timestamps": True} if self.interface == "virtual" else {}
        if filters is not None and self.interface in ("rbs_local", "socketcan"):
            extra["can_filters"] = filters
        if self.port is not None and self.interface == "udp_multicast":
            extra["port"] = self.port
        try:
            return can.Bus(interface=self.interface, channel=channel, **extra)
        except (OSError, can.CanError) as exc:
            hint = (
                " (no SocketCAN here? docs/guide/containers.md says how to create vcan0)"
                if self.interface == "socketcan"
                else ""
            )
            raise SimulationError(
                f"cannot open the {self.interface} bus on {channel}: {exc}{hint}"
            ) from None


DEFAULT_CHANNEL = {
    "rbs_local": "rbs",
    "virtual": "rbs",
    "udp_multicast": "239.74.163.2",
    "socketcan": "vcan0",
    "silkit": "CAN1",  # the network's name, as in SIL Kit's own demos
}
