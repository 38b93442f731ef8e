"""Joining a running bus from another process (``rbs dump``, ``rbs monitor``): what such a
tool hears (its command-line options are `cosim.options.add_live_bus_arguments`).

On a multi-process run a tool follows the run's lockstep channel
(`cosim.transports.lockstep.follower`; on SIL Kit `cosim.transports.silkit.follower`): every
frame comes with the tick it was sent in, so the tool runs on the run's own clock, however
late the run is against the wall clock. A bus with no lockstep (a real vehicle's, a replay,
another tool's frames) gives only frames as they come, stamped by the wall clock: then the
tool counts by the wall clock, with some tolerance.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable

import can

from cosim.bus import BusSpec
from cosim.errors import ConfigError, SimulationError
from cosim.options import LIVE_BUSES, SILKIT
from cosim.transports.lockstep.channel import Lockstep
from cosim.transports.lockstep.follower import Follower

DECIDE = 1.0  # s of frames without lockstep traffic after which a bus is taken as foreign


class Live:
    """A running bus as the options name it: `run` calls ``on_tick(tick, frames)`` for every
    tick of a lockstep run, or ``on_frame(frame)`` for every frame of a bus without one,
    until the run ends, ``stop()`` says so or nothing has been heard for ``timeout``.

    A tool that has been counting by the wall clock (frames came with no run) follows a run
    that starts later on its own clock, if ``rejoin`` (the frames heard before it dropped
    from the run's); else it stays on the wall clock (a trace that began in wall time)."""

    def __init__(
        self,
        args: argparse.Namespace,
        db,
        say: Callable[[str], None] | None = None,
        rejoin: bool = True,
    ):
        if args.bus not in LIVE_BUSES:
            raise ConfigError(f"a running bus is {', '.join(LIVE_BUSES)}, not {args.bus}")
        if args.timeout is not None and not args.timeout > 0:
            raise ConfigError(f"--timeout must be positive, got {args.timeout}")
        if not 1024 <= args.port <= 65533:
            raise ConfigError(
                f"--port must be 1024..65533 (the two after it are the run's too), got {args.port}"
            )
        self.spec = BusSpec(args.bus, args.channel, port=args.port)
        self.channel = self.spec.where
        self.timeout = args.timeout
        self.rejoin = rejoin
        self.say = say or (lambda text: print(text, file=sys.stderr, flush=True))
        self.bus: can.BusABC | None = None
        if args.bus == SILKIT:  # always on the run's clock: SIL Kit's virtual time
            from cosim.transports.silkit.follower import SilKitFollower

            wait = args.timeout if args.timeout is not None else 120.0  # for the registry
            self.follower = SilKitFollower(args.registry, self.channel, wait=wait)
            self.lockstep = self.follower.where
        else:
            self.lockstep = Lockstep(port=self.spec.port + 1)
            known = [(c.frame_id, c.is_extended) for c in db.codecs]
            own = self.spec.open() if args.bus == "socketcan" else None
            self.follower = Follower(self.lockstep, own, known)
            self.bus = self.spec.open()
        self.mode: str | None = None  # "run" (its clock) or "wall", once known
        self.undecodable = 0
        self.args_bus_udp = args.bus == "udp_multicast"

    def run(self, on_tick, on_frame, stop: Callable[[], bool] = lambda: False) -> None:
        where = f"{self.channel}" + (f" port {self.spec.port}" if self.args_bus_udp else "")
        if self.bus is None:
            where = f"network {self.channel}"
        wait = f" (up to {self.timeout:g} s)" if self.timeout else ""
        self.say(f"waiting for a run on {self.lockstep} or frames on {where}{wait}")
        heard = start = time.monotonic()
        early: list[can.Message] = []  # frames before it is known whose clock to use
        try:
            while not stop():
                joinable = self.mode is None or (self.mode == "wall" and self.rejoin)
                if joinable and self.follower.run is not None:
                    self._decide("run")
                    early = []
                if self.mode == "run":
                    for k, frames, foreign in self.follower.poll(0.05):
                        on_tick(k, [*frames, *foreign])
                        heard = time.monotonic()
                    if self.follower.over:
                        missed = self.follower.missed()
                        if missed:
                            raise SimulationError(
                                f"{missed} of the run on {self.lockstep} never reached this "
                                "tool: what it printed, logged or monitored misses them"
                            )
                        return
                elif self.bus is None:
                    self.follower.hear(0.05)
                else:
                    if self.mode is None or self.rejoin:
                        self.follower.hear(0.0)
                    frame = self._recv()
                    if frame is not None:
                        heard = time.monotonic()
                        (early if self.mode is None else []).append(frame)
                        if self.mode == "wall":
                            on_frame(frame)
                    if self.mode is None and early and heard - start > DECIDE:
                        self._decide("wall")
                        for frame in early:
                            on_frame(frame)
                        early = []
                quiet = time.monotonic() - max(heard, start)
                if self.timeout is not None and quiet > self.timeout:
                    return
        finally:
            self.close()

    def _recv(self) -> can.Message | None:
        """A frame of the bus, if one comes soon; a datagram that is not one is counted."""
        try:
            return self.bus.recv(0.05)
        except can.CanOperationError:
            self.undecodable += 1
            return None

    @property
    def virtual(self) -> bool:
        """Whether the frames come on the run's own clock."""
        return self.mode == "run"

    def _decide(self, mode: str) -> None:
        if mode == "run":
            self.say(f"following the run on {self.lockstep}: on its own clock")
            if self.bus is not None:
                self.bus.shutdown()
            self.bus = None
            self.follower.forget_bus()  # what the bus carried before the run is not of it
        else:
            self.say(f"no lockstep run on {self.lockstep}: counting by the wall clock")
        self.mode = mode

    def close(self) -> None:
        self.follower.close()
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None
