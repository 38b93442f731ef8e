"""Ending a run's node processes (`cosim.transports.children`): one grace period for all of
them, SIGTERM for those past their start-up, SIGKILL for those still starting and for any
that will not go."""

import subprocess
import sys

from cosim.transports import children

SLEEPS = "import time; print('up', flush=True); time.sleep(60)"
IGNORES_TERM = "import signal; signal.signal(signal.SIGTERM, signal.SIG_IGN); " + SLEEPS


def started(code: str) -> subprocess.Popen:
    """A child that has got as far as saying so (a signal sent earlier meets no handler)."""
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline() == "up\n"
    return proc


def test_each_process_is_ended_the_way_its_state_asks(monkeypatch):
    monkeypatch.setattr(children, "QUIET", 1.0)
    done = subprocess.Popen([sys.executable, "-c", "pass"])
    done.wait()
    quiet, starting, stubborn = started(SLEEPS), started(SLEEPS), started(IGNORES_TERM)
    procs = [done, quiet, starting, stubborn]
    try:
        children.end_children(procs, grace=0.5, starting={2})
        assert [p.poll() for p in procs] == [0, -15, -9, -9]
    finally:
        for p in procs:
            p.kill()
            p.wait()


def test_a_process_that_exits_within_its_grace_is_left_to_exit():
    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(0.3)"])
    children.end_children([proc], grace=60.0)
    assert proc.returncode == 0
