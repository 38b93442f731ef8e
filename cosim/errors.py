"""One exception root for the project; each subclass also inherits the builtin it refines,
so callers may catch either (the python-can pattern)."""


class RbsError(Exception):
    """Root of every error rbs-testbed raises on purpose."""


class ConfigError(RbsError, ValueError):
    """A scenario, parameter or command-line value is wrong; the message names it."""


class BuildError(RbsError, RuntimeError):
    """A native artefact (the plant FMU) could not be built."""


class SimulationError(RbsError, RuntimeError):
    """A running co-simulation failed (an FMU call, a node, the bus)."""
