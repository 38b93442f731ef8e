"""The run folder: the one owner of what a run writes to disk.

Every file goes in through a `RunFolder`, under a temporary name renamed into place, and the
folder's ``manifest.json`` says what the run is and which files it wrote, with their
SHA-256. The manifest is written when the folder is opened (``"complete": false``, no files
yet), again as files land, and last when the run ends: a folder whose manifest says
``"complete": true`` holds exactly the files it lists, all whole.

A folder is opened for a new run only if it is empty, new, or holds an earlier run: the
files that run's manifest lists (and the partial files of a run that was killed) are removed
first. A folder holding anything else is refused, so that no stale or foreign file is ever
certified by a new manifest.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from cosim.errors import ConfigError
from cosim.files import atomic_write
from cosim.traces import TraceFile

MANIFEST = "manifest.json"


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _partial(name: str) -> bool:
    """A file one of our writers leaves when it is killed mid-write."""
    return name.endswith(".part")


class RunFolder:
    """A run's folder. ``join``: a node process writing into the folder its scheduler
    opened (it clears nothing and writes no manifest; the scheduler adopts its files)."""

    def __init__(self, path: str | Path, join: bool = False):
        self.path = Path(path)
        self.written: list[str] = []
        self.record: dict[str, Any] = {}
        try:
            is_file = self.path.exists() and not self.path.is_dir()
        except OSError as exc:
            raise ConfigError(f"{self.path}: cannot make the run folder: {exc.strerror}") from None
        if is_file:
            raise ConfigError(f"{self.path}: is a file, not a run folder")
        if join:
            self._mkdir()
            return
        self._clear()
        self._write_manifest(complete=False)

    def _mkdir(self) -> None:
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"{self.path}: cannot make the run folder: {exc.strerror}") from None
        if not os.access(self.path, os.W_OK | os.X_OK):
            raise ConfigError(f"{self.path}: the run folder is not writable")

    def _clear(self) -> None:
        """Removes an earlier run's files; refuses a folder that holds anything else."""
        self._mkdir()
        owned: set[str] = set()
        manifest = self.path / MANIFEST
        if manifest.exists():
            try:
                owned = set(json.loads(manifest.read_text()).get("files", {})) | {MANIFEST}
            except (ValueError, OSError, AttributeError):
                raise ConfigError(
                    f"{manifest}: not a run's manifest; remove the folder or choose another --out"
                ) from None
        entries = sorted(p.name for p in self.path.iterdir())
        foreign = [n for n in entries if n not in owned and not _partial(n)]
        if foreign:
            shown = ", ".join(foreign[:3]) + (", ..." if len(foreign) > 3 else "")
            raise ConfigError(
                f"{self.path}: holds files that are not a run's ({shown}); "
                "choose another --out or empty it"
            )
        for name in entries:
            target = self.path / name
            if target.is_dir():
                raise ConfigError(f"{target}: a folder inside a run folder; remove it")
            target.unlink()

    # -- writing --------------------------------------------------------------------------

    def _add(self, name: str) -> Path:
        if "/" in name or name in ("", ".", "..", MANIFEST):
            raise ValueError(f"not a run file name: {name!r}")
        if name not in self.written:
            self.written.append(name)
        return self.path / name

    def write_json(self, name: str, value: Any) -> Path:
        path = self._add(name)
        with atomic_write(path) as f:
            json.dump(value, f, indent=1, default=jsonable, allow_nan=False)
            f.write("\n")
        return path

    def write_table(
        self, name: str, times: np.ndarray, columns: Sequence[tuple[str, np.ndarray, dict]]
    ) -> Path:
        """A Parquet table: a time column (s), then (name, values, field metadata)."""
        path = self._add(name)
        write_table(path, times, columns)
        return path

    def trace(self, name: str) -> TraceFile:
        """A bus trace written by python-can's writer for its suffix, as NAME.part until
        closed."""
        return TraceFile(self._add(name))

    def adopt(self, name: str) -> None:
        """A file another process of the run (a node) wrote into this folder."""
        if (self.path / name).exists():
            self._add(name)

    def forget(self, name: str) -> None:
        """A file that is not kept after all (a trace of a failed run): gone, and off the
        manifest."""
        if name in self.written:
            self.written.remove(name)
        (self.path / name).unlink(missing_ok=True)

    # -- the manifest -----------------------------------------------------------------------

    def finish(self, record: dict[str, Any], complete: bool, error: str | None = None) -> None:
        """Writes the manifest last: the run's ``record``, complete or not, the files."""
        self.record = dict(record)
        if error:
            self.record["error"] = error
        self._write_manifest(complete)

    def _write_manifest(self, complete: bool) -> None:
        files = {
            n: sha256(self.path / n) for n in sorted(self.written) if (self.path / n).is_file()
        }
        manifest = {"complete": complete, **self.record, "files": files}
        with atomic_write(self.path / MANIFEST) as f:
            json.dump(manifest, f, indent=2, default=jsonable, allow_nan=False)
            f.write("\n")


def write_table(path: Path, times: np.ndarray, columns: Sequence[tuple[str, np.ndarray, dict]]):
    """A Parquet table, atomically: a time column, then (name, values, field metadata)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields = [pa.field("time", pa.float64(), metadata={"unit": "s"})]
    fields += [pa.field(name, pa.float64(), metadata=meta) for name, _, meta in columns]
    arrays = [pa.array(times), *(pa.array(values) for _, values, _ in columns)]
    with atomic_write(path, "wb") as f:
        pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields)), f)


def jsonable(x):
    """JSON for the NumPy scalars and paths a record may hold."""
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"not JSON-able: {type(x).__name__}")
