"""Bus traces on disk: python-can's writers by file suffix, and a trace being written that is
whole or absent, never half-written."""

from __future__ import annotations

import os
from pathlib import Path

import can

from cosim.errors import ConfigError

#: python-can's writers of the trace formats, by file suffix.
WRITERS = {".blf": can.BLFWriter, ".asc": can.ASCWriter}
TRACE_SUFFIXES = tuple(WRITERS)


class TraceFile:
    """A trace being written: python-can's writer for the suffix of ``path``, on
    ``path.part`` until `close` renames it into place (or removes it)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        writer = WRITERS.get(self.path.suffix.lower())
        if writer is None:
            raise ConfigError(f"{self.path}: a trace is a {' or '.join(WRITERS)} file")
        self.part = self.path.with_name(self.path.name + ".part")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.writer = writer(self.part)
        except OSError as exc:
            raise ConfigError(f"cannot write the trace {self.path}: {exc.strerror}") from None

    def close(self, keep: bool = True) -> Path | None:
        self.writer.stop()
        if keep:
            os.replace(self.part, self.path)
            return self.path
        self.part.unlink(missing_ok=True)
        return None
