"""Fault detection and diagnosis: the bus monitor (`diagnosis.monitor`) with its learned
message-rate thresholds (`diagnosis.thresholds`); the paper's diagnosis methods follow."""
