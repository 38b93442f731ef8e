"""One communication step of the plant FMU in one call: every input written, ``fmi2DoStep``,
every output read, with the functions fmpy loaded and the buffers `plant.instance.Plant`
allocated, fixed once.

`stepper` gives the compiled one (``plant/native/fmistep.c``, built at first use by
`cosim.native`), which takes the functions, the instance and the buffers by address, or,
where it cannot be built, `CtypesStepper`, which makes the same calls through ctypes. Both
answer ``step(t, h)`` with -1, or the index of the first call whose status was above
``fmi2Warning``: the writes first, then ``fmi2DoStep``, then the reads.
"""

from __future__ import annotations

import ctypes
import functools
from pathlib import Path

from cosim.native import extension


@functools.cache
def _native():
    """The compiled stepper's module, built at the first stepper made (not at import, so a
    command that steps no FMU builds nothing), or None."""
    return extension(
        "plant._fmistep",
        [Path(__file__).resolve().parent / "native" / "fmistep.c"],
        "the plant's FMI stepper",
    )


class CtypesStepper:
    """The step through ctypes, one FMI call at a time (the fallback)."""

    def __init__(self, component, do_step, writes, reads):
        self.component, self.do_step = component, do_step
        self.writes, self.reads = list(writes), list(reads)

    def step(self, t: float, h: float) -> int:
        c = self.component
        for i, (call, refs, n, values) in enumerate(self.writes):
            if call(c, refs, n, values) > 1:
                return i
        if self.do_step(c, t, h, 1) > 1:
            return len(self.writes)
        for i, (call, refs, n, values) in enumerate(self.reads):
            if call(c, refs, n, values) > 1:
                return len(self.writes) + 1 + i
        return -1


def _address(obj) -> int:
    return ctypes.cast(obj, ctypes.c_void_p).value or 0


def _moves(calls) -> tuple:
    return tuple(
        (_address(call), ctypes.addressof(refs), n, ctypes.addressof(values))
        for call, refs, n, values in calls
    )


def stepper(component, do_step, writes, reads, compiled: bool = True):
    """The stepper of one FMU instance: ``component`` its fmi2Component, ``do_step`` its
    fmi2DoStep, ``writes`` and ``reads`` (function, refs, n, values) per non-empty type; the
    compiled one where it is built and ``compiled``, else `CtypesStepper`."""
    native = _native() if compiled else None
    if native is None:
        return CtypesStepper(component, do_step, writes, reads)
    handle = component if isinstance(component, int) else _address(component)
    return native.Stepper(handle, _address(do_step), _moves(writes), _moves(reads))
