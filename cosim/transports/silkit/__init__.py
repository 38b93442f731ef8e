"""Vector SIL Kit as the bus of a run (``--bus silkit``): the C API through ctypes
(`capi`), where SIL Kit is and how it is installed (`install`), one participant of a run
(`participant`), a registry (`registry`), the run's side (`scheduler`), a group of nodes'
side (`member`), listeners and the python-can interface ``silkit`` (`follower`), and
``rbs silkit`` (`cli`)."""
