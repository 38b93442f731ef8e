"""Bus monitor and the paper's four diagnosis methods (issues: monitor, diagnosis)."""
