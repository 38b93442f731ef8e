"""A SIL Kit registry in this process (``rbs run``'s own, ``rbs silkit registry``)."""

from __future__ import annotations

import ctypes as C
import threading

from cosim.errors import SimulationError
from cosim.transports.silkit import capi
from cosim.transports.silkit.participant import configuration, failure


class Registry:
    """A SIL Kit registry in this process, listening on ``listen`` (port 0: any free one);
    ``uri`` is where it is."""

    def __init__(self, lib: capi.Library, listen: str = "silkit://127.0.0.1:0"):
        self.lib = lib
        self.handle = capi.handle()
        lib.Vendor_Vector_SilKitRegistry_Create(C.byref(self.handle), configuration(lib))
        out = C.c_char_p()
        try:
            lib.Vendor_Vector_SilKitRegistry_StartListening(
                self.handle, listen.encode(), C.byref(out)
            )
        except SimulationError as exc:
            self.close()
            raise SimulationError(
                f"cannot start a SIL Kit registry on {listen}: {failure(exc)}"
            ) from None
        self.uri = out.value.decode()
        self.idle = threading.Event()  # every participant that came has left
        self._handler = capi.RegistryHandler(lambda _ctx, _registry: self.idle.set())
        lib.Vendor_Vector_SilKitRegistry_SetAllDisconnectedHandler(self.handle, None, self._handler)

    def close(self) -> None:
        if self.handle:
            self.lib.Vendor_Vector_SilKitRegistry_Destroy(self.handle)
            self.handle = capi.handle()
