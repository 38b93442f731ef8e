"""Helpers shared by the tests."""

import sys


def rbs_cmd(*args: str) -> list[str]:
    """The command line of ``rbs ARGS`` with this interpreter."""
    return [sys.executable, "-m", "cosim.cli", *args]
