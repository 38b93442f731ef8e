"""How the testbed measures the vehicle: the sample period of the monitored signals and the
sensors' noise model. One module owns both, so that the plant that adds the noise, the data
set that makes noise copies and the diagnosis that scales residuals by it agree.

- Every monitored signal (S1..S25 of the paper's Table 3) is sampled from the bus every
  ``SAMPLE_PERIOD`` seconds: signals.parquet, truth.parquet, the residuals and the data set.
- A sensor reads its true value plus zero-mean Gaussian noise whose variance is
  ``NOISE_VARIANCE`` times the square of that value (the paper's Section IV: an SNR of
  10 log10(1 / 0.006) = 22.2 dB on every signal).
"""

from __future__ import annotations

import math

import numpy as np

#: s between two samples of the monitored signals
SAMPLE_PERIOD = 0.1
#: the sensor noise's variance, a share of the square of the signal
NOISE_VARIANCE = 0.006
#: its standard deviation, a share of the signal's magnitude
NOISE_SCALE = math.sqrt(NOISE_VARIANCE)


def samples_per_period(dt: float) -> int:
    """Ticks of ``dt`` seconds in one sample period; a ValueError if ``dt`` does not divide
    it."""
    n = round(SAMPLE_PERIOD / dt)
    if n < 1 or abs(n * dt - SAMPLE_PERIOD) > 1e-9:
        raise ValueError(f"the tick {dt} s does not divide the {SAMPLE_PERIOD} s sample period")
    return n


def noise_copy(signals: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The signals with fresh sensor noise added, as the paper makes its noise copies."""
    return signals + np.abs(signals) * rng.standard_normal(signals.shape) * NOISE_SCALE
