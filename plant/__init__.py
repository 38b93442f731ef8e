"""The powertrain plant: C sources of the FMI 2.0 co-simulation FMU (``fmu/``), its build
(``build``), and the Python side that steps it through fmpy (``instance``)."""
