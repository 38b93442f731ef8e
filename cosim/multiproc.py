"""Lockstep across processes: one OS process per node on a shared python-can bus.

The data frames go on the run's bus (``udp_multicast`` here, ``socketcan`` on a host with
vcan). Simulation control goes out of band, on two udp_multicast channels of its own, as the
DBC's ``Sim_Sync`` and ``Sim_Ack`` frames: the scheduler sends SYNC(k) on one, every node
answers ACK(k) on the other, so nodes never read each other's acknowledgements.

- SYNC(k) carries the number of data frames all nodes sent in tick k-1 (the sum of the
  frame counts in their ACK(k-1)). A node runs tick k once it holds that many frames of
  tick k-1 from the others: so a frame the network delivers late is waited for, not lost
  into the next tick. Its own frames, which udp_multicast loops back, are recognised and
  set aside.
- A lost SYNC or ACK is retransmitted: the scheduler repeats SYNC(k) until every node has
  answered, and a node that already ran tick k only repeats its ACK(k).
- Nothing hangs: a node process that dies is named at once, one that stays silent for
  ``SILENCE`` seconds is named too, and a node whose scheduler has gone quiet exits.
- The scheduler either spawns the node processes or, for nodes started elsewhere (one
  container each), only knows their names: it waits for every node's HELLO, names those
  that never come, and can tell a dead node only by its silence.
"""

from __future__ import annotations

import json
import os
import select
import signal
import struct
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can

from cosim.codec import Database
from cosim.errors import SimulationError
from cosim.files import atomic_write
from cosim.frames import canonical, rx_filters
from cosim.lockstep import Pacer
from cosim.node import Hook, Node, NodeContext
from cosim.runfolder import RunFolder
from cosim.runtime import NodeRuntime

HELLO = 0xFFFFFFFF  # an ACK with this tick: a node is up and listening
STOP = 1  # Sync_Flags bit: finish after this tick
RETRY = 0.05  # s between SYNC repetitions
SILENCE = 10.0  # s without an answer before a live node is declared stuck
LATE_FRAMES = 5.0  # s a node waits for the frames SYNC promised
STARTUP = 120.0  # s for every node to say HELLO, and for a node to hear the first SYNC
LINGER = 3 * RETRY  # s a stopped node stays to answer a repeated last SYNC


@dataclass(frozen=True)
class Control:
    """The out-of-band control channels of one run, and how long nodes have to come up
    (``startup`` seconds). ``loss`` > 0 drops that share of the control frames sent, at
    random, to exercise the retransmission (tests use it)."""

    group: str = "239.74.163.3"
    sync_port: int = 43114
    ack_port: int = 43115
    loss: float = 0.0
    startup: float = STARTUP

    def open(self, port: int) -> can.BusABC:
        bus = can.Bus(interface="udp_multicast", channel=self.group, port=port)
        enlarge_receive_buffer(bus)
        return _Lossy(bus, self.loss) if self.loss else bus


class _Lossy:
    """A bus whose sends are lost with probability ``loss``."""

    def __init__(self, bus: can.BusABC, loss: float):
        import random

        self.bus, self.loss, self.random = bus, loss, random.Random(os.getpid())

    def send(self, frame: can.Message, timeout: float | None = None) -> None:
        if self.random.random() >= self.loss:
            self.bus.send(frame, timeout)

    def __getattr__(self, name):
        return getattr(self.bus, name)


def enlarge_receive_buffer(bus: can.BusABC, size: int = 4 << 20) -> None:
    """A bigger socket buffer, so a burst (a babbling node) does not overflow it."""
    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)
    if sock is None:
        return
    import socket

    for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, size)
            return
        except OSError:
            continue


def data_filters(db: Database) -> list[dict]:
    """Filters of a lockstep process's data bus (applied in the kernel on socketcan): every
    data message of the DBC. Each process counts all the frames of a tick, as SYNC gives
    their total, so it must hear them all, also those its node does not take in; a frame on
    any other ID (one sent by hand) is kept out of the count."""
    return rx_filters(db, [c.name for c in db.codecs])


#: The kernel's control messages, on their own channels (never on the vehicle's bus): SYNC
#: (tick, frames, flags) from the scheduler and ACK (tick, frames, node) from each node.
SYNC_ID, ACK_ID = 0x7F0, 0x7F1
_CONTROL = struct.Struct("<IHBx")


def _control(arbitration_id: int, tick: int, frames: int, extra: int) -> can.Message:
    data = _CONTROL.pack(tick & 0xFFFFFFFF, frames, extra)
    return can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=data, check=False)


def _read(frame: can.Message, arbitration_id: int) -> tuple[int, int, int] | None:
    """(tick, frames, flags or node) of a control frame of that ID, else None."""
    if frame.arbitration_id != arbitration_id or frame.is_extended_id or len(frame.data) < 8:
        return None
    return _CONTROL.unpack_from(frame.data)


def _ready(buses: Sequence[can.BusABC], timeout: float) -> list[can.BusABC]:
    """Buses with something to read within ``timeout`` seconds."""
    fds = {b.fileno(): b for b in buses}  # a _Lossy bus hands over its bus's descriptor
    readable, _, _ = select.select(list(fds), [], [], max(timeout, 0.0))
    return [fds[fd] for fd in readable]


class FrameCollector:
    """Data frames from the bus, sorted into ticks by the counts SYNC announces."""

    def __init__(self, loopback: bool):
        self.loopback = loopback
        self.pending: list[can.Message] = []
        self.own: Counter[tuple[int, bytes]] = Counter()  # sent, echo not yet seen

    def sent(self, frames: Sequence[can.Message]) -> None:
        if self.loopback:
            for f in frames:
                self.own[(f.arbitration_id, bytes(f.data))] += 1

    def add(self, frame: can.Message) -> None:
        key = (frame.arbitration_id, bytes(frame.data))
        if self.own.get(key):
            self.own[key] -= 1
            if not self.own[key]:
                del self.own[key]
            return
        self.pending.append(frame)

    def take(self, n: int) -> list[can.Message]:
        frames, self.pending = self.pending[:n], self.pending[n:]
        return canonical(frames)


class _SendCounter:
    """Wraps a bus to remember what a node sent in one tick."""

    def __init__(self, bus: can.BusABC):
        self.bus = bus
        self.frames: list[can.Message] = []

    def send(self, frame: can.Message, timeout: float | None = None) -> None:
        self.bus.send(frame, timeout)
        self.frames.append(frame)


# -- the node side --------------------------------------------------------------------------


def serve(
    node: Node,
    ctx: NodeContext,
    db: Database,
    data: can.BusABC,
    control: Control,
    index: int,
    loopback: bool,
    hooks: Sequence[Hook] = (),
) -> None:
    """Runs one node in this process until the scheduler says stop."""
    enlarge_receive_buffer(data)
    sync_bus, ack_bus = control.open(control.sync_port), control.open(control.ack_port)
    counter = _SendCounter(data)
    runtime = NodeRuntime(node, db, counter, ctx.dt, hooks=hooks)  # type: ignore[arg-type]
    runtime.start(ctx)
    collector = FrameCollector(loopback)
    last_done, own_prev = -1, 0

    def ack(tick: int, frames: int) -> None:
        ack_bus.send(_control(ACK_ID, tick, frames, index))

    ack(HELLO, 0)
    heard = time.monotonic()
    try:
        while True:
            ready = _ready([data, sync_bus], 1.0)
            if not ready:
                if last_done < 0:
                    if time.monotonic() - heard > control.startup:
                        raise SimulationError(
                            f"node '{node.name}': no scheduler in {control.startup:g} s"
                        )
                    ack(HELLO, 0)  # the scheduler may not have heard us yet
                elif time.monotonic() - heard > SILENCE * 3:
                    raise SimulationError(f"node '{node.name}': the scheduler went quiet")
                continue
            for frame in _drain(data if data in ready else None):
                collector.add(frame)
            if sync_bus not in ready:
                continue
            for frame in _drain(sync_bus):
                sync = _read(frame, SYNC_ID)
                if sync is None:
                    continue
                heard = time.monotonic()
                tick, expected, flags = sync
                if tick == last_done:
                    ack(tick, own_prev)  # our ACK was lost: say it again
                    continue
                if tick != last_done + 1:
                    continue  # a stale repetition
                frames = _collect(data, collector, expected - own_prev, node.name, tick)
                runtime.inputs.tick = tick
                if frames:
                    runtime.deliver(tick, frames)
                if flags & STOP:
                    _write_summary(ctx.folder, node.name, runtime.finish())
                    ack(tick, 0)
                    _linger(sync_bus, tick, ack)
                    return
                counter.frames = []
                own_prev = runtime.transmit(tick)
                collector.sent(counter.frames)
                ack(tick, own_prev)
                last_done = tick
    finally:
        for b in (data, sync_bus, ack_bus):
            b.shutdown()


def _linger(sync_bus: can.BusABC, tick: int, ack: Callable[[int, int], None]) -> None:
    """After the last tick: answers SYNC(tick) again while the scheduler repeats it (our
    last ACK was lost), until it has been quiet for ``LINGER`` seconds. A scheduler that
    spawned the node would see it exit cleanly; one that did not can only hear it."""
    while _ready([sync_bus], LINGER):
        for frame in _drain(sync_bus):
            sync = _read(frame, SYNC_ID)
            if sync is not None and sync[0] == tick:
                ack(tick, 0)


def _drain(bus: can.BusABC | None) -> list[can.Message]:
    frames = []
    while bus is not None and (frame := bus.recv(0.0)) is not None:
        frames.append(frame)
    return frames


def _collect(
    data: can.BusABC, collector: FrameCollector, n: int, name: str, tick: int
) -> list[can.Message]:
    """The n frames of the previous tick, waiting for stragglers."""
    deadline = time.monotonic() + LATE_FRAMES
    while len(collector.pending) < n:
        if time.monotonic() > deadline:
            raise SimulationError(
                f"node '{name}': {n - len(collector.pending)} frame(s) of "
                f"tick {tick - 1} never arrived (the bus lost data)"
            )
        if _ready([data], 0.1):
            for frame in _drain(data):
                collector.add(frame)
    return collector.take(n)


def _write_summary(folder: RunFolder | None, name: str, summary: dict) -> None:
    """The node's summary, and the files it wrote into the run folder, for the scheduler."""
    if folder is not None:
        with atomic_write(folder.path / f".node-{name}.json") as f:
            json.dump({"summary": summary, "files": folder.written}, f)


# -- the scheduler side -----------------------------------------------------------------------


class Scheduler:
    """Spawns the node processes (``spawn(name, index)`` gives a node's command line) or,
    with ``spawn`` None, waits for nodes started elsewhere; steps them in lockstep, hosting
    local nodes (the logger) in its own process."""

    def __init__(
        self,
        names: Sequence[str],
        spawn: Callable[[str, int], list[str]] | None,
        data: can.BusABC,
        control: Control,
        dt: float,
    ):
        self.names = list(names)
        self.data = data
        self.control = control
        self.dt = dt
        self.procs: list[subprocess.Popen] = []
        self.spawn = spawn
        enlarge_receive_buffer(data)
        self.sync_bus = control.open(control.sync_port)
        self.ack_bus = control.open(control.ack_port)
        self.collector = FrameCollector(loopback=False)

    def start(self) -> None:
        if self.spawn is not None:
            for i, name in enumerate(self.names):
                self.procs.append(subprocess.Popen(self.spawn(name, i), stdin=subprocess.DEVNULL))
        self._wait_acks(HELLO, None, self.control.startup)

    def _check_alive(self, tick: int, waiting: set[int], stopping: bool) -> None:
        if not self.procs:  # nodes started elsewhere: only their silence tells
            return
        for i in list(waiting):
            name, proc = self.names[i], self.procs[i]
            code = proc.poll()
            if code == 0 and stopping:  # it finished; only its last ACK was lost
                waiting.discard(i)
            elif code is not None:
                how = f"signal {-code}" if code < 0 else f"exit code {code}"
                raise SimulationError(f"node '{name}' died ({how}) at tick {tick}")

    def _sync(self, tick: int, frames: int, flags: int = 0) -> None:
        self.sync_bus.send(_control(SYNC_ID, tick, frames, flags))

    def _wait_acks(self, tick: int, sync: tuple[int, int] | None, patience: float) -> int:
        """Waits for ACK(tick) from every node; returns the frames they sent in it."""
        waiting = set(range(len(self.names)))
        frames = 0
        start = last = time.monotonic()
        while waiting:
            now = time.monotonic()
            if now - start > patience:
                missing = ", ".join(self.names[i] for i in sorted(waiting))
                if tick == HELLO:
                    raise SimulationError(
                        f"node(s) {missing} did not come up in {patience:g} s (started? on "
                        f"control ports {self.control.sync_port}/{self.control.ack_port}?)"
                    )
                raise SimulationError(
                    f"no answer from node(s) {missing} for tick {tick} in {patience:g} s"
                )
            ready = _ready([self.ack_bus, self.data], min(RETRY, max(RETRY - (now - last), 0.0)))
            if self.data in ready:
                for frame in _drain(self.data):
                    self.collector.add(frame)
            if self.ack_bus in ready:
                for frame in _drain(self.ack_bus):
                    a = _read(frame, ACK_ID)
                    if a is None:
                        continue
                    acked, sent, node = a
                    if acked == tick and node in waiting:
                        waiting.discard(node)
                        frames += sent
            if waiting and time.monotonic() - last >= RETRY:
                stopping = sync is not None and bool(sync[1] & STOP)
                self._check_alive(tick if tick != HELLO else -1, waiting, stopping)
                if sync is not None:
                    self._sync(tick, *sync)  # a SYNC or an ACK may have been lost
                last = time.monotonic()
        return frames

    def run(
        self,
        local: Sequence[NodeRuntime],
        n_ticks: int,
        realtime: float | None,
        progress: Callable[[int], None] | None,
    ) -> None:
        pacer = Pacer(self.dt, realtime)
        previous = 0
        for k in range(n_ticks + 1):
            pacer.wait(k)
            flags = STOP if k == n_ticks else 0
            self._sync(k, previous, flags)
            frames = _collect(self.data, self.collector, previous, "logger", k)
            for rt in local:
                rt.inputs.tick = k
                if frames:
                    rt.deliver(k, frames)
            if flags:
                self._wait_acks(k, (previous, flags), SILENCE)
                return
            for rt in local:
                rt.transmit(k)
            previous = self._wait_acks(k, (previous, 0), SILENCE)
            if progress is not None and k % 1000 == 0:
                progress(k)

    def summaries(self, folder: RunFolder) -> dict[str, dict]:
        """Waits for the node processes to exit and reads their summaries; the files they
        wrote into the run folder join its manifest (nodes started elsewhere leave theirs
        only if they share the folder)."""
        for name, proc in zip(self.names[: len(self.procs)], self.procs, strict=True):
            try:
                code = proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                raise SimulationError(f"node '{name}' did not exit after the last tick") from None
            if code:
                raise SimulationError(f"node '{name}' exited with code {code} after the last tick")
        found = {}
        for name in self.names:
            path = folder.path / f".node-{name}.json"
            if path.exists():
                report = json.loads(path.read_text())
                path.unlink()
                found[name] = report["summary"]
                for file in report["files"]:
                    folder.adopt(file)
        return found

    def close(self) -> None:
        """Ends every node process still running and closes the control channels."""
        for proc in self.procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.procs:
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
        self.sync_bus.shutdown()
        self.ack_bus.shutdown()


def free_ports(n: int = 3) -> list[int]:
    """Port numbers for one run, so that concurrent runs never hear each other."""
    import socket

    ports = []
    while len(ports) < n:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("", 0))
            port = s.getsockname()[1]
        if port not in ports:
            ports.append(port)
    return ports


def node_argv(base: list[str]) -> Callable[[str, int], list[str]]:
    """The command line of a node process: ``python -m cosim.cli node NAME ... --index I``."""

    def argv(name: str, index: int) -> list[str]:
        return [sys.executable, "-m", "cosim.cli", "node", name, *base, "--index", str(index)]

    return argv


def exit_quietly_on_sigterm() -> None:
    """In a node process: SIGTERM from the scheduler ends it without a traceback."""
    signal.signal(signal.SIGTERM, lambda *_: os._exit(143))
