"""Helpers shared by the tests."""

import sys


def rbs_cmd(*args: str) -> list[str]:
    """The command line of ``rbs ARGS`` with this interpreter."""
    return [sys.executable, "-m", "cosim.cli", *args]


def beside_live_run(run_args: list[str], tool_args: list[str], out_dir, timeout: float = 120):
    """Runs ``rbs TOOL_ARGS --port P`` while ``rbs run RUN_ARGS`` is on a udp_multicast
    bus on port P; returns the tool's completed process."""
    import subprocess

    from scenarios.run import free_port

    port = str(free_port())
    run = subprocess.Popen(
        rbs_cmd("run", *run_args, "--bus", "udp_multicast", "--port", port, "--out", str(out_dir)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        return subprocess.run(
            rbs_cmd(*tool_args, "--port", port), capture_output=True, text=True, timeout=timeout
        )
    finally:
        run.terminate()  # the scheduler then ends its node processes too
        run.wait(timeout=30)


def vehicle_db():
    """The testbed's bus, as the runs load it."""
    from cosim.codec import load_file
    from scenarios.scenario import VEHICLE_DBC

    return load_file(VEHICLE_DBC)


def kill_during_run(cmd: list[str], parent_child: str, after: float):
    """Starts ``cmd`` (an ``rbs run``), SIGKILLs its child process of node ``parent_child``
    ``after`` seconds into the run; returns the run's exit code, its stderr and how long it
    took to end after the kill."""
    import os
    import signal
    import subprocess
    import time

    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        victim = wait_for_node(proc.pid, parent_child)
        time.sleep(after)
        os.kill(victim, signal.SIGKILL)
        killed = time.monotonic()
        _, err = proc.communicate(timeout=30)
        return proc.returncode, err, time.monotonic() - killed
    finally:
        proc.kill()


def wait_for_node(parent: int, name: str) -> int:
    """The pid of ``parent``'s child process running node ``name``."""
    import os
    import time
    from pathlib import Path

    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        for pid in os.listdir("/proc"):
            if not pid.isdigit():
                continue
            try:
                cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
                stat = Path(f"/proc/{pid}/stat").read_text().split()
            except OSError:
                continue
            if b"node" in cmdline and name.encode() in cmdline and int(stat[3]) == parent:
                return int(pid)
        time.sleep(0.2)
    raise AssertionError(f"node process {name} never started")


def like_in_process(ours, theirs) -> None:
    """An external BCU's run (signals.parquet tables) against the in-process one: the state of
    charge within 0.1 %, the rest within 1 % of each signal's span. The BCU's first frame
    comes on its own clock, within its first 100 ms cycle of the run's start or a tick after;
    until then its signal samples 0, as for any message not heard yet, so the state of charge
    is compared from the sample where it was heard on (the second at most)."""
    import numpy as np

    assert ours.column_names == theirs.column_names
    for name in ours.column_names:
        a, b = ours[name].to_numpy(), theirs[name].to_numpy()
        span = max(float(b.max() - b.min()), 1.0)
        if name == "Battery_SOC":
            heard_from = int(np.flatnonzero(a)[0]) if a.any() else len(a)
            assert heard_from <= 2, (name, "first heard at sample", heard_from)
            a, b = a[heard_from:], b[heard_from:]
        limit = 1e-3 if name == "Battery_SOC" else 0.01 * span
        assert abs(a - b).max() <= limit, (name, abs(a - b).max())
