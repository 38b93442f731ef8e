"""The kernel's compiled helper, ``cosim._kernel``, from the C sources in ``cosim/native/``.

It does the per-frame work of a run, exactly as the Python code beside it does: a message's
encoding and decoding (`cosim.codec`), a frame's making (`cosim.frames`), a node runtime's
receive fast path and its transmit loop (`cosim.runtime`), the dispatch of a tick's frames
on an in-process channel (`cosim.lockstep`) and a frame's length in bits
(`cosim.framebits`). Built once into the cache by `cosim.native`; where it cannot be built,
or with ``RBS_PURE_PYTHON`` set, `KERNEL` is None and the Python code runs alone.
"""

from __future__ import annotations

from pathlib import Path

from cosim.native import extension

SOURCE_DIR = Path(__file__).resolve().parent / "native"


def sources(suffix: str = ".c") -> list[Path]:
    """The helper's C sources (``.h``: its headers)."""
    return sorted(SOURCE_DIR.glob(f"*{suffix}"))


#: The compiled helper, or None: the pure-Python kernel.
KERNEL = extension("cosim._kernel", sources(), "the kernel's compiled helper", sources(".h"))
