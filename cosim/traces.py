"""Bus traces on disk, the one owner of their formats: python-can's writers and readers by
file suffix, a trace being written that is whole or absent (never half-written), and a
trace read back with one clear line for a file that is not one.

Formats: BLF (CANoe's), ASC, candump's ``-l`` log (``.log``, what ``canplayer`` replays),
PCAN's TRC, CSV, and MF4 to read where asammdf is installed.
"""

from __future__ import annotations

import hashlib
import os
import struct
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path

import can

from cosim.errors import ConfigError

#: python-can's writers of the trace formats, by file suffix.
WRITERS = {
    ".blf": can.BLFWriter,
    ".asc": can.ASCWriter,
    ".log": can.CanutilsLogWriter,
    ".trc": can.TRCWriter,
    ".csv": can.CSVWriter,
}
READERS = {
    ".blf": can.BLFReader,
    ".asc": can.ASCReader,
    ".log": can.CanutilsLogReader,
    ".trc": can.TRCReader,
    ".csv": can.CSVReader,
    ".mf4": can.MF4Reader,
}
#: What a run writes with --trace and no format named.
DEFAULT_FORMATS = ("blf", "asc")
#: The channel a candump log names (``canplayer -I trace.log vcan0=vcan0``).
LOG_CHANNEL = "vcan0"


def formats(text: str | Sequence[str] | bool) -> tuple[str, ...]:
    """Trace formats from ``blf,log`` (or a list of names, or True for the default); a
    ConfigError names an unknown one."""
    if text is True:
        return DEFAULT_FORMATS
    if not text:
        return ()
    names = text.split(",") if isinstance(text, str) else list(text)
    out = tuple(dict.fromkeys(n.strip().lower().lstrip(".") for n in names if n.strip()))
    unknown = [n for n in out if f".{n}" not in WRITERS]
    if unknown or not out:
        raise ConfigError(
            f"--trace: no trace format '{unknown[0] if unknown else text}'; formats: "
            f"{', '.join(s[1:] for s in WRITERS)}"
        )
    return out


class TraceFile:
    """A trace being written: python-can's writer for the suffix of ``path``, on
    ``path.part`` until `close` renames it into place (or removes it)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        writer = WRITERS.get(self.path.suffix.lower())
        if writer is None:
            raise ConfigError(f"{self.path}: a trace is a {', '.join(WRITERS)} file")
        self.part = self.path.with_name(self.path.name + ".part")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if writer is can.CanutilsLogWriter:
                self.writer = writer(self.part, channel=LOG_CHANNEL)
            else:
                self.writer = writer(self.part)
        except OSError as exc:
            raise ConfigError(f"cannot write the trace {self.path}: {exc.strerror}") from None

    def comment(self, text: str, t: float) -> None:
        """A comment at time ``t`` where the format has them (BLF, ASC)."""
        if hasattr(self.writer, "log_event"):
            self.writer.log_event(text, t)

    def close(self, keep: bool = True) -> Path | None:
        self.writer.stop()
        if keep:
            os.replace(self.part, self.path)
            return self.path
        self.part.unlink(missing_ok=True)
        return None


def digest(path: str | Path) -> str:
    """The SHA-256 of a run's file, but for the first line of an ASC trace: the wall-clock
    ``date`` python-can's writer puts there. The same run gives the same digest."""
    data = Path(path).read_bytes()
    if Path(path).suffix.lower() == ".asc" and data.startswith(b"date "):
        data = data[data.find(b"\n") + 1 :]
    return hashlib.sha256(data).hexdigest()


def read(path: str | Path) -> Iterator[can.Message]:
    """The frames of a trace file, in its order; a ConfigError in one line for a file that
    is missing, of an unknown format, or not a whole trace of its format."""
    path = Path(path)
    reader = READERS.get(path.suffix.lower())
    if reader is None:
        raise ConfigError(f"{path}: not a trace format python-can reads ({', '.join(READERS)})")
    if not path.is_file():
        raise ConfigError(f"{path}: no such trace file")
    try:
        opened = reader(path)
    except ImportError as exc:
        raise ConfigError(f"{path}: reading {path.suffix} needs {exc.name or 'asammdf'}") from None
    except Exception as exc:  # each reader has its own errors
        raise ConfigError(f"{path}: not a readable {path.suffix[1:]} trace: {exc}") from None
    try:
        yield from opened
    except (ValueError, struct.error, zlib.error, UnicodeDecodeError, EOFError, KeyError) as exc:
        raise ConfigError(f"{path}: not a whole {path.suffix[1:]} trace: {exc}") from None
    finally:
        opened.stop()
