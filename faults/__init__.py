"""CAPL-like fault scripts for the faults of the paper's Table 2 (issue: fault injection)."""
