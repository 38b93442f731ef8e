"""Drive cycles, scenario files and the scenario matrix."""
