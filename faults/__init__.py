"""Fault injection: the CAPL-like fault-script API (`faults.script`), the six mechanisms
(`faults.mechanisms`) and the faults F2-F17 of the paper's Table 2 (`faults.catalog`)."""
