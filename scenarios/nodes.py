"""The nodes of a run by name."""

#: The nodes of a run by name, in their order: the driver, the six ECUs and the plant
#: (`scenarios.plan` builds each; the kernel adds the logger).
NODES = ("driver", "ptc", "bcu", "engine_ecu", "motor1_cu", "motor2_cu", "brake_cu", "plant")
