"""Where rbs-testbed keeps what it builds and caches."""

import os
from pathlib import Path


def cache_dir() -> Path:
    """The cache folder: ``$RBS_CACHE_DIR``, else ``$XDG_CACHE_HOME/rbs-testbed``, else
    ``~/.cache/rbs-testbed``. Created on first use."""
    explicit = os.environ.get("RBS_CACHE_DIR")
    if explicit:
        path = Path(explicit)
    else:
        base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        path = Path(base) / "rbs-testbed"
    path.mkdir(parents=True, exist_ok=True)
    return path
