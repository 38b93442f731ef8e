"""The residual test of the paper's eq. (26)-(27), offline on a run's signals and online.

The residual of monitored signal i at sample k (0.1 s) is the measured value minus a nominal
reference of the same scenario: the testbed's own run of it without faults and without
sensor noise, cached. The test sums the squares of the last L + 1 = 51 samples,

    S_ik = sum_{j=k-L..k} (r_ij / s_ij)^2,

and raises an alarm when S_ik passes the signal's threshold T_i. One difference from the
paper's eq. (26): each residual is divided by its sensor's noise scale s_ij, the standard
deviation of the sensor noise at the reference value (variance 0.6 % of the square, the
data sheet of every sensor here), floored at 1 % of the signal's range. The noise is
proportional to the signal, so without it a signal's threshold is set by the loudest stretch
of the drive cycle and a 10 % bias goes unseen everywhere else; with it S_ik of a nominal
signal is a chi-square sum of 51 terms wherever the vehicle is, and one threshold fits.

T_i is learned from nominal data only: ``MARGIN`` times the largest S_i over noisy nominal
patterns (``scenarios.nominal`` makes the references and default thresholds). The online
test on the bus is `diagnosis.online.residual_node`.
"""

from __future__ import annotations

import numpy as np

from cosim.measurement import NOISE_VARIANCE

WINDOW = 50  # L of eq. (26): the sum runs over L + 1 samples
FLOOR = 0.01  # the noise scale's floor, a share of the signal's largest |reference|
MARGIN = 1.25  # the threshold over the largest nominal S


def noise_variance(ref: np.ndarray, axis: int = 0) -> np.ndarray:
    """s_ij^2: the sensor noise's variance at each reference value, the scale floored at
    ``FLOOR`` of the signal's largest |reference| along the time ``axis``."""
    ref = np.asarray(ref)
    top = np.maximum(ref.max(axis=axis, keepdims=True), -ref.min(axis=axis, keepdims=True))
    floor = np.maximum(FLOOR * top, 1e-9)
    v = np.square(ref, dtype=np.result_type(ref.dtype, np.float32))  # in place from here
    v *= NOISE_VARIANCE
    v += floor * floor
    return v


def noise_scale(ref: np.ndarray, axis: int = 0) -> np.ndarray:
    """s_ij: the sensor noise's standard deviation at each reference value, floored."""
    return np.sqrt(noise_variance(ref, axis))


def window_sums(z2: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """Causal sums of the last ``window + 1`` rows of ``z2`` (fewer at the start)."""
    c = np.cumsum(z2, axis=0)
    out = c.copy()
    out[window + 1 :] -= c[: -window - 1]
    return out


def statistic(residuals: np.ndarray, ref: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """S_ik of eq. (26) for every sample and signal of a run's residuals (samples x signals,
    measured minus ``ref``)."""
    n = min(len(residuals), len(ref))
    z = residuals[:n] / noise_scale(ref)[:n]
    return window_sums(z * z, window)


def learn(ref: np.ndarray, nominal: list[np.ndarray], margin: float = MARGIN) -> np.ndarray:
    """T_i: ``margin`` times the largest S_i over nominal patterns (their signals), plus one
    (a sample one noise scale off: what noise-free nominal data, whose S is 0, allows)."""
    peak = np.max([statistic(x[: len(ref)] - ref, ref).max(axis=0) for x in nominal], axis=0)
    return margin * peak + 1.0


def first_exceedance(s: np.ndarray, thresholds: np.ndarray, start: int = 0) -> np.ndarray:
    """For each signal the first sample at or after ``start`` where S passes its threshold,
    -1 where it never does."""
    over = s[start:] > thresholds
    first = np.argmax(over, axis=0) + start
    return np.where(over.any(axis=0), first, -1)
