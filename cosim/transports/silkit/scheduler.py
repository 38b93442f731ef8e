"""A run on Vector SIL Kit, from ``rbs run``'s side: the registry (its own, unless one is
named), the system controller's part, and the run's own participant, ``rbs``, which hosts
the logger and the observers and ends the run.

1. ``rbs`` joins the registry, sets SIL Kit's workflow (the required participants: itself
   and every group of nodes, and the run's external nodes: participants of someone else's
   named after the node, whose untagged frames of the node's DBC messages are the run's),
   publishes the run's plan on ``rbs/plan`` (kept for those who
   join later) and starts the group processes (or waits for groups started elsewhere).
2. SIL Kit's coordinated lifecycle starts the run once every required participant is
   there; each steps at the run's tick, in SIL Kit's virtual time.
3. At its last tick each group publishes its report (the nodes' summaries and the files they
   wrote) on ``rbs/report``; ``rbs`` has them by its step after that, and stops the run.

Nothing waits forever or outlives its run: a group process that dies, a participant that
leaves or reports an error, one that never comes (``startup`` seconds), or a run that stops
stepping (``STALL`` seconds on one tick: an external participant that hangs) is named in one
line, the run aborted (SIL Kit's AbortSimulation) and the run folder left incomplete.
"""

from __future__ import annotations

import contextlib
import ctypes as C
import json
import os
import random
import subprocess
import sys
import time
import zlib
from collections.abc import Callable, Mapping, Sequence

from cosim.errors import SimulationError
from cosim.lockstep import Pacer
from cosim.runtime import NodeRuntime
from cosim.transports.children import end_children
from cosim.transports.lockstep.scheduler import PaceWatch
from cosim.transports.silkit import capi
from cosim.transports.silkit.install import need
from cosim.transports.silkit.participant import (
    PLAN_TOPIC,
    REPORT_TOPIC,
    RUN_SENDER,
    Participant,
)
from cosim.transports.silkit.registry import Registry

RUN = "rbs"  # the run's own participant
REGISTRY_ENV = "RBS_REGISTRY"  # how a spawned group learns the registry
STALL = 10.0  # s on one tick before the run ends: someone stopped stepping
DEATH_GRACE = 1.0  # s a dead group's own report of why is waited for


def encode(record: dict) -> bytes:
    return zlib.compress(json.dumps(record, separators=(",", ":")).encode(), 6)


def external_of(record: dict) -> dict[tuple[int, bool], str]:
    """The external nodes' frames of a run's published plan: (ID, extended) -> node."""
    return {(i, x): node for i, x, node in record.get("external", [])}


def decode(blob: bytes) -> dict:
    try:
        return json.loads(zlib.decompress(blob))
    except (zlib.error, ValueError) as exc:
        raise SimulationError(f"a message of the run that does not decode: {exc}") from None


class Watch:
    """What the run's participant hears of the others: their states, who left."""

    def __init__(
        self, lib: capi.Library, part: Participant, names: Sequence[str], outside: Sequence[str]
    ):
        self.names, self.part, self.outside = list(names), part, list(outside)
        self.states: dict[str, int] = {}
        self.problem: str | None = None
        self.finished = False
        monitor = capi.handle()
        lib.SystemMonitor_Create(C.byref(monitor), part.handle)
        handlers = [capi.StatusHandler(self._status), capi.ConnectionHandler(self._left)]
        part._keep += handlers
        lib.SystemMonitor_AddParticipantStatusHandler(
            monitor, None, handlers[0], C.byref(C.c_uint64())
        )
        lib.SystemMonitor_SetParticipantDisconnectedHandler(monitor, None, handlers[1])

    def _status(self, _ctx, _monitor, name: bytes, status) -> None:
        who = name.decode(errors="replace")
        s = status.contents
        self.states[who] = s.state
        if who in self.names and s.state == capi.ERROR and self.problem is None:
            reason = (s.enter_reason or b"").decode(errors="replace")
            if reason == "Connection Lost":  # SIL Kit's word for a participant gone
                self.problem = f"participant {self._named(who)} is gone: its connection was lost"
            else:
                self.problem = f"participant {self._named(who)} failed: {reason}"

    def _left(self, _ctx, _monitor, info) -> None:
        who = (info.contents.participant_name or b"").decode(errors="replace")
        if who in self.names and not self.finished and self.problem is None:
            self.problem = f"participant {self._named(who)} is gone: it left the run"

    def _named(self, who: str) -> str:
        return f"'{who}'" + (" (external)" if who in self.outside else "")

    def missing(self) -> list[str]:
        """The required participants never seen, else those not ready to run (SIL Kit
        starts none before all are)."""
        others = [n for n in self.names if n != RUN]
        return [n for n in others if n not in self.states] or [
            n for n in others if self.states[n] < 40
        ]


class SilKitRun:
    """The run's side of a run on SIL Kit (see the module). ``groups``: (participant, its
    nodes) of every group process; ``spawn(group, index)`` gives a group's command line, or
    is None: the groups are started elsewhere."""

    def __init__(
        self,
        groups: Sequence[tuple[str, Sequence[str]]],
        record: dict,
        registry: str | None,
        network: str,
        dt: float,
        spawn: Callable[[str, int], list[str]] | None,
        startup: float,
        external: Mapping[tuple[int, bool], str] | None = None,
    ):
        self.lib = capi.load(need().library)
        self.groups, self.dt, self.spawn, self.startup = list(groups), dt, spawn, startup
        external = dict(external or {})
        self.outside = list(dict.fromkeys(external.values()))  # the external nodes
        self.names = [RUN, *(g for g, _ in self.groups), *self.outside]
        self.registry = Registry(self.lib) if registry is None else None
        self.uri = registry or self.registry.uri
        self.procs: list[tuple[str, subprocess.Popen]] = []
        self.dead: dict[str, tuple[float, int]] = {}  # group: (first seen dead, tick then)
        self.reports: dict[str, dict] = {}
        self.tick = -1
        self.part = Participant(self.lib, RUN, self.uri)
        self._controller(self.names)
        self.watch = Watch(self.lib, self.part, self.names, self.outside)
        self.tag = random.SystemRandom().getrandbits(32) | 1  # the run's frames (participant)
        groups = {g: list(n) for g, n in self.groups}
        plan = {**record, "participants": groups, "tag": self.tag, "dt": dt}
        plan["external"] = [[i, x, node] for (i, x), node in external.items()]
        self.part.publisher(PLAN_TOPIC, history=1)(encode(plan))
        self.part.subscribe(REPORT_TOPIC, self._report)
        self.part.open_can(network, dt, self.tag, sender=RUN_SENDER, external=external)
        self.moved = (time.monotonic(), -1)  # (when the tick last changed, that tick)
        self.realtime: float | None = None

    def _controller(self, names: Sequence[str]) -> None:
        controller = capi.handle()
        self.lib.Experimental_SystemController_Create(C.byref(controller), self.part.handle)
        strings = (C.c_char_p * len(names))(*[n.encode() for n in names])
        required = capi.StringList(len(names), strings)
        workflow = capi.make(capi.WorkflowConfiguration)
        workflow.required = C.pointer(required)
        self.part._keep += [strings, required, workflow]
        self.lib.Experimental_SystemController_SetWorkflowConfiguration(
            controller, C.byref(workflow)
        )
        self.controller = controller

    def _report(self, blob: bytes) -> None:
        report = decode(blob)
        self.reports.setdefault(report["participant"], report)

    def run(self, local: Sequence[NodeRuntime], n_ticks: int, realtime, progress) -> dict:
        """Ticks 0 .. n_ticks-1 and the last receive phase; the nodes' reports by group."""
        part, self.realtime = self.part, realtime
        clocks: list = []  # the pacer and the pace watch, from the first tick on

        def step(k: int) -> None:
            self.tick = k
            if not clocks:
                clocks.extend(
                    [Pacer(self.dt, realtime), PaceWatch(realtime, self.dt, self.names, _stderr)]
                )
            pacer, pace = clocks
            if k > n_ticks:
                missing = [g for g, _ in self.groups if g not in self.reports]
                if missing:
                    raise SimulationError(f"no report from {', '.join(missing)} at the end")
                self.watch.finished = True
                part.stop("the run's last tick")
                return
            pacer.wait(k)
            frames = part.take(k - 1) if k else []
            for rt in local:
                rt.inputs.tick = k
                if frames:
                    rt.deliver(k, frames)
            if k < n_ticks:
                for rt in local:
                    rt.transmit(k)
                    part.send(rt.bus.frames)
                    rt.bus.frames = []
            pace.tick(k, None)
            if progress is not None and k % 1000 == 0 and k < n_ticks:
                progress(k)

        part.lifecycle(step)
        part.start()
        if self.outside:
            _stderr(
                f"waiting up to {self.startup:g} s for the external participant(s) "
                f"{', '.join(self.outside)} on the SIL Kit registry {self.uri}, network "
                f"{part.network}"
            )
        self._spawn()
        self.began = time.monotonic()
        part.wait(self._watch)
        self.pace = clocks[1].summary(n_ticks)
        self.foreign = {RUN: part.foreign, **{g: r["foreign"] for g, r in self.reports.items()}}
        return self.reports

    def _spawn(self) -> None:
        env = {**os.environ, REGISTRY_ENV: self.uri}
        for i, (group, _) in enumerate(self.groups if self.spawn is not None else ()):
            proc = subprocess.Popen(self.spawn(group, i), stdin=subprocess.DEVNULL, env=env)
            self.procs.append((group, proc))

    def _watch(self) -> None:
        """While the run goes: a group process that died, a participant that failed or
        left, or one that has not come in ``startup`` seconds, ends it."""
        now = time.monotonic()
        for group, proc in self.procs:
            code = proc.poll()
            if code is not None and not (code == 0 and self.watch.finished):
                # a group that exits may have said why: its status may still be on its way
                seen = self.dead.setdefault(group, (now, self.tick))
                if code > 0 and now - seen[0] < DEATH_GRACE:
                    continue
                if code > 0 and self.watch.problem is not None:
                    self.abort(self.watch.problem)
                how = f"signal {-code}" if code < 0 else f"exit code {code}"
                at = f"at tick {seen[1]}" if seen[1] >= 0 else "before the first tick"
                self.abort(f"participant '{group}' died ({how}) {at}")
        if self.watch.problem is not None and not self.dead:
            self.abort(self.watch.problem)
        if self.tick < 0 and now - self.began > self.startup:
            missing = self.watch.missing()
            mine = [n for n in missing if n not in self.outside]
            theirs = [f"{n} (external)" for n in missing if n in self.outside]
            self.abort(
                f"participant(s) {', '.join(mine + theirs) or '-'} did not come up in "
                f"{self.startup:g} s (started? on the SIL Kit registry {self.uri}?)"
            )
        self._stalled(now)

    def _stalled(self, now: float) -> None:
        """A participant that stops stepping holds every other one (SIL Kit's time
        synchronisation): past ``STALL`` seconds on one tick, the run ends naming the
        external ones, which the testbed cannot see into."""
        if self.tick != self.moved[1]:
            self.moved = (now, self.tick)
        elif self.tick >= 0 and now - self.moved[0] > STALL + self.dt / (self.realtime or 1e9):
            who = (
                f"external participant(s) {', '.join(self.outside)} stopped stepping"
                if self.outside
                else "a participant stopped stepping"
            )
            self.abort(f"no tick for {STALL:g} s after tick {self.tick}: {who}")

    def abort(self, why: str) -> None:
        """Stops every participant (SIL Kit's AbortSimulation) and raises ``why``."""
        with contextlib.suppress(SimulationError):
            self.lib.Experimental_SystemController_AbortSimulation(self.controller)
        raise SimulationError(why)

    def close(self) -> None:
        """Ends the group processes still running, leaves SIL Kit, stops the registry."""
        seen = self.watch.states  # not yet a participant: still starting, it has written nothing
        starting = {i for i, (group, _) in enumerate(self.procs) if group not in seen}
        end_children([proc for _, proc in self.procs], 5 if self.watch.finished else 0.5, starting)
        self.part.close()
        if self.registry is not None:
            self.registry.close()


def _stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)
