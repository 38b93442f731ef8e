"""One SIL Kit participant of a run: SIL Kit's coordinated lifecycle, its time
synchronisation at the run's tick, a CAN controller on the run's network, and the run's
topics (its plan, the reports).

Tick k is the simulation step at ``k dt``. SIL Kit runs a participant's step at ``k dt`` only
once every other one has finished its step at ``(k-1) dt``, and delivers what a participant
sent in a step before it announces the next: so at step k every frame sent in tick k-1 is in,
as on every other bus of the testbed. A frame is stamped by SIL Kit with its sender's
virtual time; frames of the tick being run elsewhere may already be in, and wait for the
next. Received frames are taken by tick (`take`), in the canonical order.

The handlers run on SIL Kit's own thread, the step too (SIL Kit's synchronous step handler);
the caller's thread waits in `wait`, where it can watch processes and the clock. A step that
raises reports the error to SIL Kit, which stops the run everywhere, and `wait` raises it.
"""

from __future__ import annotations

import contextlib
import ctypes as C
import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence

import can

from cosim.errors import ConfigError, SimulationError
from cosim.frames import canonical, make_frame
from cosim.transports.silkit import capi

#: The participants' configuration: SIL Kit's own log to stdout at ``$RBS_SILKIT_LOG`` (off
#: by default: what goes wrong is said in one line of ours), and no message aggregation:
#: with it SIL Kit sends a step's messages together, 32x real time against 22x without for
#: Profile 1 in two participants here, but holds a seldom sender's frames back from a
#: listener with no time synchronisation for seconds (BattParam_ECU, every 100 ms, from
#: the BCU alone: `rbs monitor` raised its timeout). ``$RBS_SILKIT_CONFIG`` may turn it on.
LOG_ENV = "RBS_SILKIT_LOG"
#: A participant configuration file of SIL Kit's own (YAML or JSON) used instead of ours, for
#: what ours does not set: e.g. ``Middleware: {EnableDomainSockets: false}``, so that the
#: participants on one host talk TCP as those on several do.
CONFIG_ENV = "RBS_SILKIT_CONFIG"
CONFIG = (
    '{"Logging": {"Sinks": [{"Type": "Stdout", "Level": "%s"}]}, '
    '"Experimental": {"TimeSynchronization": {"EnableMessageAggregation": "Off"}}}'
)
#: The number in the frames of the run's own participant (the groups are 1, 2, ...).
RUN_SENDER = 255
PLAN_TOPIC, REPORT_TOPIC = "rbs/plan", "rbs/report"
MEDIA = b"application/json"


def configuration(lib: capi.Library) -> capi.P:
    cfg = capi.handle()
    path = os.environ.get(CONFIG_ENV)
    if path:
        try:
            lib.ParticipantConfiguration_FromFile(C.byref(cfg), path.encode())
        except SimulationError as exc:
            raise ConfigError(f"${CONFIG_ENV}={path}: {failure(exc)}") from None
        return cfg
    level = os.environ.get(LOG_ENV, "off").strip().capitalize()
    if level not in ("Trace", "Debug", "Info", "Warn", "Error", "Critical", "Off"):
        raise ConfigError(
            f"${LOG_ENV}={level.lower()}: one of trace, debug, info, warn, error, critical, off"
        )
    lib.ParticipantConfiguration_FromString(C.byref(cfg), (CONFIG % level).encode())
    return cfg


class Participant:
    """``name`` on the registry at ``registry``; `open_can` puts it on a CAN network with the
    run's tick, `lifecycle` has ``step(k)`` run tick k."""

    def __init__(self, lib: capi.Library, name: str, registry: str):
        self.lib, self.name, self.registry = lib, name, registry
        self.network, self.dt, self.step_ns = "", 0.0, 0
        self.handle = capi.handle()
        self._keep: list = []  # the callbacks and buffers SIL Kit holds pointers to
        self.error: BaseException | None = None
        self.done = threading.Event()
        self.state = 0
        self.inbox: dict[int, list[can.Message]] = {}
        self.taken = -1
        #: what a tick's frames go through as they are taken (`cosim.standin.Relays`)
        self.relay: Callable[[int, list], list] | None = None
        try:
            lib.Participant_Create(
                C.byref(self.handle), configuration(lib), name.encode(), registry.encode()
            )
        except SimulationError as exc:
            why = failure(exc)
            if "already exists" in why:
                why = (
                    "a participant of that name is already there (another run? leave "
                    "--registry out for a registry of this run's own, or stop the other)"
                )
            raise SimulationError(
                f"participant '{name}' cannot join the SIL Kit registry at {registry}: {why}"
            ) from None
        self.can: capi.P | None = None
        self.lifecycle_service: capi.P | None = None

    # -- the CAN controller -----------------------------------------------------------------

    def open_can(
        self,
        network: str,
        dt: float,
        tag: int,
        receive: bool = True,
        sender: int = 0,
        external: Mapping[tuple[int, bool], str] | None = None,
    ) -> None:
        """The CAN controller on ``network``, whose frames are taken by ticks of ``dt``
        seconds; frames received go to the inbox. ``tag`` marks the run's frames: the
        participants of a run put it in each frame's acceptance field (a field of CAN XL's,
        which SIL Kit carries with every frame and a classical controller ignores), since
        SIL Kit's CAN events do not say who sent a frame; one without it came from a sender
        not in the run, and is counted (``foreign``), never delivered. ``sender`` (1..255, the
        participant's number in the run) goes in the virtual CAN network ID of each frame
        (CAN XL's too): a listener knows by it when a sender is past a tick
        (`cosim.transports.silkit.follower`). ``external``: the frames of the run's external
        nodes, (ID, extended): node, which come from participants that are not ours, with no
        tag; they are taken in as the run's and counted by node (``heard``)."""
        self.network, self.dt, self.step_ns = network, dt, round(dt * 1e9)
        self.tag, self.foreign = tag, 0
        self.external = dict(external or {})
        self.heard = dict.fromkeys(self.external.values(), 0)
        self.can = capi.handle()
        self.lib.CanController_Create(C.byref(self.can), self.handle, b"CAN", self.network.encode())
        if receive:
            self.listen(self._on_frame)
        self._frame = capi.make(capi.CanFrame)
        self._frame.af, self._frame.vcid = tag, sender
        self._payload = (C.c_uint8 * 64)()
        self._frame.data.data = C.cast(self._payload, C.POINTER(C.c_uint8))

    def listen(self, on_frame) -> None:
        """Has ``on_frame(ctx, controller, event)`` called on SIL Kit's thread for every frame
        the CAN controller receives."""
        handler = capi.CanFrameHandler(on_frame)
        self._keep.append(handler)
        self.lib.CanController_AddFrameHandler(
            self.can, None, handler, capi.RECEIVE, C.byref(C.c_uint64())
        )

    def _on_frame(self, _ctx, _controller, event) -> None:
        e = event.contents
        f = e.frame.contents
        if f.af != self.tag:
            node = self.external.get((f.id, bool(f.flags & capi.FLAG_IDE))) if not f.af else None
            if node is None:
                self.foreign += 1
                return
            self.heard[node] += 1
        tick = e.timestamp // self.step_ns
        if tick <= self.taken:  # SIL Kit's ordering says never: were it so, the run is wrong
            self.fail(self._late(tick, f.id))
            return
        self.inbox.setdefault(tick, []).append(message(f, tick * self.dt))

    def send(self, frames: Sequence[can.Message]) -> None:
        """Sends frames on the network, stamped by SIL Kit with this step's time."""
        frame, payload, send, ctl = self._frame, self._payload, self.lib.dll, self.can
        for f in frames:
            data = f.data
            n = len(data)
            if n > 8:
                raise SimulationError(
                    f"frame 0x{f.arbitration_id:X} has {n} data bytes: the SIL Kit bus carries "
                    "classical CAN frames (8 at most)"
                )
            payload[:n] = data
            frame.id = f.arbitration_id
            frame.flags = (capi.FLAG_IDE if f.is_extended_id else 0) | (
                capi.FLAG_RTR if f.is_remote_frame else 0
            )
            frame.dlc = f.dlc
            frame.data.size = n
            rc = send.SilKit_CanController_SendFrame(ctl, C.byref(frame), None)
            if rc:
                raise SimulationError(f"cannot send on SIL Kit network {self.network}: {rc}")

    def take(self, tick: int) -> list[can.Message]:
        """The frames sent elsewhere in ``tick``, in the canonical order."""
        self.taken = tick
        old = min(self.inbox, default=tick)
        if old < tick:  # none, by SIL Kit's ordering
            raise self._late(old, self.inbox[old][0].arbitration_id)
        frames = self.inbox.pop(tick, [])
        return canonical(self.relay(tick, frames) if self.relay else frames)

    def _late(self, tick: int, ident: int) -> SimulationError:
        return SimulationError(
            f"participant {self.name}: a frame of tick {tick} (ID 0x{ident:X}) came after "
            "that tick was taken"
        )

    # -- the run's topics -------------------------------------------------------------------

    def _spec(self, topic: str) -> capi.DataSpec:
        spec = capi.make(capi.DataSpec)
        spec.topic, spec.media_type = topic.encode(), MEDIA
        self._keep.append(spec)
        return spec

    def publisher(self, topic: str, history: int = 0) -> Callable[[bytes], None]:
        """A function that publishes bytes on ``topic`` (``history`` 1: a subscriber that
        comes later gets the last)."""
        pub = capi.handle()
        self.lib.DataPublisher_Create(
            C.byref(pub), self.handle, topic.encode(), C.byref(self._spec(topic)), history
        )

        def publish(data: bytes) -> None:
            buf = (C.c_uint8 * len(data)).from_buffer_copy(data)
            vec = capi.ByteVector(C.cast(buf, C.POINTER(C.c_uint8)), len(data))
            self.lib.DataPublisher_Publish(pub, C.byref(vec))

        return publish

    def subscribe(self, topic: str, on_data: Callable[[bytes], None]) -> None:
        """Calls ``on_data(bytes)`` on SIL Kit's thread for each message on ``topic``."""

        def handler(_ctx, _sub, event) -> None:
            e = event.contents
            try:
                on_data(C.string_at(e.data.data, e.data.size))
            except BaseException as exc:  # noqa: BLE001 - never into SIL Kit's thread
                self.error = self.error or exc

        callback = capi.DataHandler(handler)
        self._keep.append(callback)
        self.lib.DataSubscriber_Create(
            C.byref(capi.handle()),
            self.handle,
            topic.encode(),
            C.byref(self._spec(topic)),
            None,
            callback,
        )

    # -- the lifecycle ------------------------------------------------------------------------

    def lifecycle(self, step: Callable[[int], None]) -> None:
        """The coordinated lifecycle, and the time synchronisation calling ``step(k)`` at
        each tick; the CAN controller starts once communication is ready."""
        config = capi.make(capi.LifecycleConfiguration)
        config.operation_mode = capi.COORDINATED
        self.lifecycle_service = svc = capi.handle()
        self.lib.LifecycleService_Create(C.byref(svc), self.handle, C.byref(config))

        def ready(_ctx, _svc) -> None:
            if self.can is not None:
                self.lib.CanController_Start(self.can)

        def on_step(_ctx, _svc, now: int, _duration: int) -> None:
            if self.error is not None:
                return
            try:
                step(now // self.step_ns)
            except BaseException as exc:  # noqa: BLE001 - never into SIL Kit's thread
                self.fail(exc)

        handlers = [capi.LifecycleHandler(ready), capi.StepHandler(on_step)]
        self._keep += handlers
        self.lib.LifecycleService_SetCommunicationReadyHandler(svc, None, handlers[0])
        sync = capi.handle()
        self.lib.TimeSyncService_Create(C.byref(sync), svc)
        self.lib.TimeSyncService_SetSimulationStepHandler(sync, None, handlers[1], self.step_ns)

    def fail(self, exc: BaseException) -> None:
        """Records the error and tells SIL Kit, which stops the run."""
        if self.error is None:
            self.error = exc
        reason = (str(exc) or type(exc).__name__).encode(errors="replace")[:1000]
        with contextlib.suppress(SimulationError):
            self.lib.LifecycleService_ReportError(self.lifecycle_service, reason)

    def stop(self, why: str) -> None:
        """Ends the run for every participant (SIL Kit's coordinated stop)."""
        self.lib.LifecycleService_Stop(self.lifecycle_service, why.encode())

    def start(self) -> None:
        """Starts the lifecycle; `wait` follows it to its end."""
        self.lib.LifecycleService_StartLifecycle(self.lifecycle_service)
        threading.Thread(target=self._wait_lifecycle, daemon=True).start()

    def _wait_lifecycle(self) -> None:
        state = C.c_int16()
        try:
            self.lib.LifecycleService_WaitForLifecycleToComplete(
                self.lifecycle_service, C.byref(state)
            )
        except SimulationError as exc:
            self.error = self.error or exc
        self.state = state.value
        self.done.set()

    def wait(self, watch: Callable[[], None] = lambda: None, every: float = 0.1) -> int:
        """Until the lifecycle ends: calls ``watch()`` meanwhile (it may raise), then raises
        the step's error if there was one. Returns the last state."""
        while not self.done.wait(every):
            if self.error is not None:
                break
            watch()
        if self.error is not None:
            raise self.error
        return self.state

    def close(self) -> None:
        if self.handle:
            with contextlib.suppress(SimulationError):
                self.lib.Participant_Destroy(self.handle)
            self.handle = capi.handle()


def message(f: capi.CanFrame, t: float) -> can.Message:
    """A SIL Kit CAN frame as the kernel's message, stamped ``t``."""
    data = C.string_at(f.data.data, f.data.size) if f.data.size else b""
    frame = make_frame(t, f.id, bool(f.flags & capi.FLAG_IDE), data)
    if f.flags & capi.FLAG_RTR:
        frame.is_remote_frame, frame.dlc = True, f.dlc
    return frame


def join(lib: capi.Library, name: str, registry: str, wait: float) -> Participant:
    """``name`` on the registry at ``registry``, waiting up to ``wait`` seconds for the
    registry to come (a container started beside it may be up first)."""
    deadline = time.monotonic() + wait
    while True:
        try:
            return Participant(lib, name, registry)
        except SimulationError as exc:
            if "Failed to connect" not in str(exc) or time.monotonic() > deadline:
                raise
        time.sleep(0.5)


def failure(exc: SimulationError) -> str:
    text = str(exc)
    text = text.split(": ", 1)[1] if ": " in text else text
    return text.removeprefix("ERROR: ")
