"""The paper's data set as the command line shows it (``rbs matrix --help``), in a module
that loads nothing: its driver profiles and the noise copies of each run. `studies.matrix`
makes the data set from them."""

PROFILES = ("profile1", "profile2")
NOISE_COPIES = 6  # patterns a run
