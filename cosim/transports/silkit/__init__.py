"""Vector SIL Kit as the bus of a run (``--bus silkit``): the C API through ctypes
(`capi`), where SIL Kit is (`install`), one participant of a run (`participant`), the run's
side (`scheduler`) and a group of nodes' side (`member`)."""
