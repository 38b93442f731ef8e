"""Ending a run's node processes: one grace period shared by all of them, not one each.

A scheduler that stops early (a node died, the user pressed Ctrl-C) asks its node processes
to stop and then ends them. Waiting ``grace`` seconds for each in turn would make a seven-node
run take seven graces to end; here they share one deadline, then one more to go quietly."""

from __future__ import annotations

import subprocess
import time
from collections.abc import Collection, Sequence

QUIET = 5.0  # seconds a terminated process has to write what it holds and exit


def end_children(
    procs: Sequence[subprocess.Popen], grace: float, starting: Collection[int] = ()
) -> None:
    """Waits up to ``grace`` seconds in all for ``procs`` to exit, then terminates the rest
    (kills those whose index is in ``starting``: still starting up, they have written
    nothing), waits up to ``QUIET`` seconds in all more, and kills what is still there."""
    _wait_all(procs, grace)
    for i, proc in enumerate(procs):
        if proc.poll() is None:
            (proc.kill if i in starting else proc.terminate)()
    if not _wait_all(procs, QUIET):
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
        _wait_all(procs, QUIET)


def _wait_all(procs: Sequence[subprocess.Popen], seconds: float) -> bool:
    """Whether every process exited within ``seconds`` from now."""
    deadline = time.monotonic() + seconds
    for proc in procs:
        try:
            proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            return False
    return True
