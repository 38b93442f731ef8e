"""Following a run on Vector SIL Kit from another process, on the run's own clock
(``rbs dump --bus silkit``, ``rbs monitor --bus silkit``), and SIL Kit's CAN network as a
python-can interface.

A follower is a participant of its own that only listens: no lifecycle, no time
synchronisation, so it may join at any time and the run goes on as without it (tested). It
takes the run's plan from ``rbs/plan`` (its tick, its tag), then every frame of the run with
the virtual time of the step it was sent in. Its frames come from every participant on a
connection of each one's, in each one's order, and each frame names its sender (its virtual
CAN network ID): so a tick is given once every sender heard so far has sent a frame of a
later tick, or once the run has stopped. A sender that falls silent holds the ticks back
`SILENT` seconds at most. A frame of a tick already given is counted (``lost``), never
given. Frames without the run's tag (a sender not in the run) come as foreign, with the tick
given next.
"""

from __future__ import annotations

import ctypes as C
import os
import secrets
import socket
import threading
import time
from collections import deque
from typing import Any

import can

from cosim.frames import canonical
from cosim.transports.silkit import capi
from cosim.transports.silkit.install import need
from cosim.transports.silkit.participant import PLAN_TOPIC, Participant, join, message
from cosim.transports.silkit.scheduler import decode, external_of

SILENT = 1.0  # s of wall time a follower waits for a sender that has gone quiet
GRACE = 0.2  # s after the run's stop for its last frames


def unique() -> str:
    """A listener's name of its own: containers all have PID 1."""
    return f"{socket.gethostname()}-{os.getpid()}-{secrets.token_hex(2)}"


class SilKitFollower:
    """A passive reader of the run on the SIL Kit registry ``registry``, network
    ``network``; the interface of `cosim.transports.lockstep.follower.Follower`."""

    def __init__(self, registry: str, network: str, name: str | None = None, wait: float = 120):
        self.lib = capi.load(need().library)
        name = name or f"rbs-follower-{unique()}"
        self.part = join(self.lib, name, registry, wait)
        self.where = f"the SIL Kit registry {registry}"
        self.network = network
        self._plans: deque[bytes] = deque()
        self.part.subscribe(PLAN_TOPIC, self._plans.append)
        self._frames: deque[tuple[int, Any, can.Message]] = deque()  # (tick, sender, frame)
        self._stopped: float | None = None
        self._watch_system()
        self.run: int | None = None  # the run's tag, once its plan came
        self.ticks: dict[int, list] = {}
        self.foreign: list[can.Message] = []
        self.next: int | None = None
        self.newest = -1
        self.latest: dict[Any, int] = {}  # each sender's newest tick
        self.came: dict[int, float] = {}  # when a tick's first frame came (wall time)
        self.lost = 0
        self.heard: float | None = None

    def _watch_system(self) -> None:
        monitor = capi.handle()
        self.lib.SystemMonitor_Create(C.byref(monitor), self.part.handle)

        def state(_ctx, _monitor, value: int) -> None:
            if value >= capi.STOPPED - 10 and self.run is not None and self._stopped is None:
                self._stopped = time.monotonic()

        handler = capi.SystemStateHandler(state)
        self.part._keep.append(handler)
        self.lib.SystemMonitor_AddSystemStateHandler(monitor, None, handler, C.byref(C.c_uint64()))

    def _join(self) -> None:
        record = decode(self._plans[-1])
        self.dt, tag = record["dt"], record["tag"]
        step = round(self.dt * 1e9)
        external = external_of(record)

        def on_frame(_ctx, _controller, event) -> None:
            e = event.contents
            f = e.frame.contents
            tick = e.timestamp // step
            if f.af == tag:
                sender: int | str | None = f.vcid
            else:  # an external node's (each a sender of its own), else foreign
                sender = None if f.af else external.get((f.id, bool(f.flags & capi.FLAG_IDE)))
            self._frames.append((tick, sender, message(f, tick * self.dt)))

        self.part.open_can(self.network, self.dt, tag, receive=False)
        self.part.listen(on_frame)
        self.lib.CanController_Start(self.part.can)
        self.run = tag

    def hear(self, timeout: float) -> None:
        """Takes in what came, waiting ``timeout`` seconds first if nothing has."""
        if not self._frames and timeout > 0:
            time.sleep(timeout)
        if self.run is None and self._plans:
            self._join()
        while self._frames:
            tick, sender, frame = self._frames.popleft()
            self.heard = time.monotonic()
            if sender is None:
                self.foreign.append(frame)
                continue
            self.latest[sender] = max(self.latest.get(sender, -1), tick)
            if self.next is not None and tick < self.next:
                self.lost += 1
            else:
                self.ticks.setdefault(tick, []).append(frame)
                self.came.setdefault(tick, self.heard)
                self.newest = max(self.newest, tick)

    @property
    def ended(self) -> bool:
        return self._stopped is not None and time.monotonic() - self._stopped > GRACE

    def poll(self, timeout: float) -> list[tuple[int, list[can.Message], list]]:
        """(tick, the frames sent in it, foreign frames heard meanwhile) of the ticks the run
        is past, in order."""
        self.hear(timeout)
        if self.ended:
            last = self.newest
        else:  # every sender is past it, or the silent ones had their time
            last = min(self.latest.values(), default=0) - 1
            waited = [t for t, at in self.came.items() if time.monotonic() - at > SILENT]
            last = max(last, max(waited, default=-1))
        out = []
        for k in sorted(t for t in self.ticks if t <= last):  # a tick with no frame: none
            self.next = k + 1
            self.came.pop(k, None)
            foreign, self.foreign = self.foreign, []
            out.append((k, canonical(self.ticks.pop(k)), foreign))
        return out

    def missed(self) -> str | None:
        """What of the run never reached this follower, if anything."""
        return f"{self.lost} frame(s)" if self.lost else None

    @property
    def over(self) -> bool:
        return self.ended and not self.ticks

    def forget_bus(self) -> None:
        pass

    def close(self) -> None:
        self.part.close()


class SilKitBus(can.BusABC):
    """SIL Kit's CAN network ``channel`` (``CAN1``) on the registry ``registry`` as a
    python-can bus: every frame on it as it comes, stamped with its sender's virtual time;
    ``send`` puts frames on it (no time synchronisation: stamped by SIL Kit as it will).
    ``python -m can.viewer -i silkit -c CAN1`` (registry: ``silkit://localhost:8500``, or
    ``$RBS_REGISTRY``)."""

    def __init__(self, channel: Any = "CAN1", registry: str | None = None, **kwargs: Any):
        registry = registry or os.environ.get("RBS_REGISTRY") or "silkit://localhost:8500"
        self.channel_info = f"silkit {channel} on {registry}"
        self.lib = capi.load(need().library)
        name = kwargs.pop("name", None) or f"python-can-{unique()}"
        self.part = Participant(self.lib, name, registry)
        self.part.open_can(str(channel), 1e-9, tag=0, receive=False)
        self._queue: deque[can.Message] = deque()
        self._came = threading.Event()

        def on_frame(_ctx, _controller, event) -> None:
            e = event.contents
            self._queue.append(message(e.frame.contents, e.timestamp / 1e9))
            self._came.set()

        self.part.listen(on_frame)
        self.lib.CanController_Start(self.part.can)
        super().__init__(channel=channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.part.send([msg])

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if not self._queue:
            self._came.clear()
            if not self._queue:
                self._came.wait(timeout)
        return (self._queue.popleft() if self._queue else None), False

    def shutdown(self) -> None:
        if not self._is_shutdown:
            self.part.close()
        super().shutdown()
