"""Diagnosis on the bus, as a run goes: the bus monitor (message rates, alive counters,
timeouts), the residual test of eq. (26) as a node, and the monitor on a live bus from
another process. Everything here is a passive node or drives one; the thresholds come from
nominal runs (`scenarios.nominal`) and are only applied here."""
