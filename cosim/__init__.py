"""The co-simulation kernel every other package of rbs-testbed stands on.

It holds what is shared and model-agnostic: the error types, the cache and run folders, the
command line and its plug-in registry. It imports nothing else of the project; the other
packages (``plant``, ``ecus``, ``faults``, ``diagnosis``, ``scenarios``) import it.
"""

__version__ = "0.1.0"
