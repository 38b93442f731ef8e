"""The C allocator told to keep the memory numpy frees, for reuse, rather than give it back
to the system at once.

The residual tests, the features and the folds of the studies make and free arrays of a
few MB (a pattern's 14,001 samples x 25 signals in float64 is 2.8 MB) thousands of times.
glibc's malloc serves blocks that size from its heap, and hands the top of the heap back to
the system each time more than its trim threshold is free there: the next array then comes
in fresh pages, each one faulted in and zeroed by the kernel. Measured on the project's
2-core machine, the detection scores of a pattern took twice as long in a fresh worker
process as in the process that had loaded the data set (whose thresholds glibc had already
raised). With the thresholds below they take the same in both.

Only glibc is told (its ``mallopt``, and the ``MALLOC_*_`` variables its processes read when
they start, so that the workers started after this get the same); elsewhere nothing
changes. A variable the user has set is left as it is. Nothing computed changes: this is
where memory comes from, not what is in it.
"""

from __future__ import annotations

import ctypes
import os

#: Blocks above this come from their own mapping, and go back when freed (X, whole).
MMAP_THRESHOLD = 64 << 20
#: Free memory kept at the top of the heap before any is given back.
TRIM_THRESHOLD = 256 << 20
#: glibc's ``mallopt`` parameters (malloc.h) and the variables of the same.
SETTINGS = {
    "MALLOC_TRIM_THRESHOLD_": (-1, TRIM_THRESHOLD),
    "MALLOC_MMAP_THRESHOLD_": (-3, MMAP_THRESHOLD),
}


def keep_freed_memory() -> list[str]:
    """Raises glibc's trim and mmap thresholds in this process (where the user has not set
    them) and, through the environment, in the processes it starts from now on. Returns the
    variables it set ([] off glibc, or where all were set already)."""
    if not on_glibc():
        return []
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return []
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    done = []
    for variable, (parameter, value) in SETTINGS.items():
        if variable in os.environ:
            continue
        if mallopt(parameter, value) == 1:  # 1: done (0: refused, nothing changed)
            os.environ[variable] = str(value)
            done.append(variable)
    return done


def on_glibc() -> bool:
    """Whether this process runs on glibc (whose ``mallopt`` this module calls)."""
    try:
        return os.confstr("CS_GNU_LIBC_VERSION").startswith("glibc")
    except (ValueError, OSError, AttributeError):  # not a name, or not a POSIX system
        return False
