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
