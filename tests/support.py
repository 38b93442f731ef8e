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
