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

Beside it, not in the paper's eq. (26) but the first of the tests its Section III.B names
(the cumulative sum test, its ref. [42]: Page, 1954), a sequential bias test: a two-sided
CUSUM on each signal's residual in noise units, z_ij = r_ij / s'_ij,

    G+_ik = max(0, G+_i,k-1 + z_ik - k),   G-_ik = max(0, G-_i,k-1 - z_ik - k),

with an alarm when max(G+, G-) passes the signal's threshold H_i. A bias of b noise
deviations adds b - k a sample, so it is found about H / (b - k) samples after it starts,
where eq. (26) needs the bias to lift a sum of 51 squares past its noise. The reference
drift k is half of the smallest bias worth finding: a sensor that reads x (1 + delta) has
a residual of delta / sigma noise deviations (sigma = 7.7 %, the noise's share of the
signal), so k = ``DELTA`` / (2 sigma), 0.32 for half the paper's severity. The noise is
proportional to the signal, so a small signal has a small noise, and a 10 % bias of a battery
current of a few amperes at idle is as many noise deviations as at full load; the eq. (26)
test's ``FLOOR`` (1 % of the signal's range) hides it. The CUSUM runs at two floors of its
noise scale s' (``CUSUM_FLOORS``): 0.1 % of the range, where a signal near zero counts for
little, and 0.001 %, the noise model nearly as it is, where every sample counts alike; an
alarm when either passes its threshold. The first is quicker on a signal that is large where
the fault shows (its nominal maximum, so its threshold, is lower); the second sees a fault
that shows only while a signal is small (F2 at standstill, F8 in the torques near zero).
H_i is learned from the same nominal patterns as T_i: ``CUSUM_MARGIN`` times the largest
max(G+, G-) there, plus one. (The largest of a CUSUM over a run has an exponential tail, so
its margin is wider than eq. (26)'s.)

A third test, for a fault that changes the car's dynamics rather than a reading (heavier
wheels, F8): every torque then needs a little more while the car speeds up and gives it back
while it slows down, a residual with the sign of the reference acceleration a that a bias
test sums only while it keeps one sign. Per signal, the generalised likelihood ratio of a
coupling r = gamma a + noise over the last W samples, gamma unknown, is z^2 / 2 with

    z_ik = sum_{j=k-W+1..k} w_ij r_ij a_j / sqrt(sum_{j=k-W+1..k} w_ij a_j^2),

w = 1 / s'^2 at the CUSUM's low floor; the test takes the largest |z| over windows W of 5 to
160 s (``COUPLING_WINDOWS``), each from the first sample it is full, and raises an alarm when
it passes the signal's threshold C_i: ``COUPLING_MARGIN`` times the largest over the same
nominal patterns as T_i and H_i, plus one. On nominal noise z is about N(0, 1) on any cycle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cosim.measurement import NOISE_SCALE, NOISE_VARIANCE, SAMPLE_PERIOD
from diagnosis.memo import remembered

WINDOW = 50  # L of eq. (26): the sum runs over L + 1 samples
FLOOR = 0.01  # the noise scale's floor, a share of the signal's largest |reference|
MARGIN = 1.25  # the threshold over the largest nominal S
#: The CUSUM: the relative bias its drift is half of (half the paper's severity, the smallest
#: worth detecting), the floors of its noise scale (shares of the signal's largest
#: |reference|; one CUSUM each), and its threshold over the largest nominal max(G+, G-).
DELTA = 0.05
CUSUM_FLOORS = (1e-3, 1e-5)
CUSUM_MARGIN = 1.75
#: The coupling test: its windows (samples), the floor of its noise scale, its margin.
COUPLING_WINDOWS = (50, 100, 200, 400, 800, 1600)
COUPLING_FLOOR = 1e-5
COUPLING_MARGIN = 1.25
SPEED = "Vehicle_Speed"  # the signal whose reference gives the drive cycle's acceleration


def acceleration(ref: np.ndarray, signals) -> np.ndarray:
    """The reference vehicle's acceleration (m/s^2) from references (..., samples, signals)."""
    return np.gradient(ref[..., list(signals).index(SPEED)], SAMPLE_PERIOD, axis=-1)


def noise_variance(ref: np.ndarray, axis: int = 0, floor: float = FLOOR) -> np.ndarray:
    """s_ij^2: the sensor noise's variance at each reference value, the scale floored at
    ``floor`` of the signal's largest |reference| along the time ``axis``."""
    ref = np.asarray(ref)
    top = np.maximum(ref.max(axis=axis, keepdims=True), -ref.min(axis=axis, keepdims=True))
    floor = np.maximum(floor * top, 1e-9)
    v = np.square(ref, dtype=np.result_type(ref.dtype, np.float32))  # in place from here
    v *= NOISE_VARIANCE
    v += floor * floor
    return v


@remembered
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


def drift(delta: float = DELTA) -> float:
    """k: half of a relative bias ``delta`` in noise standard deviations."""
    return delta / (2.0 * NOISE_SCALE)


@remembered
def cusum_scale(ref: np.ndarray, floor: float) -> np.ndarray:
    """s': the CUSUM's noise scale of every sample and signal of a reference (samples x
    signals), floored at ``floor`` of each signal's largest |reference|."""
    return np.sqrt(noise_variance(np.asarray(ref, np.float64), floor=floor))


def lindley(x: np.ndarray) -> np.ndarray:
    """G_k = max(0, G_k-1 + x_k) from G = 0, along axis 0: the cumulative sum less its
    lowest value so far (at most 0)."""
    c = np.cumsum(x, axis=0, dtype=np.float64)
    low = np.minimum.accumulate(c, axis=0)
    return c - np.minimum(low, 0.0)


def cusum(
    residuals: np.ndarray, ref: np.ndarray, delta: float = DELTA, floors=CUSUM_FLOORS
) -> np.ndarray:
    """max(G+, G-) for every noise floor, sample and signal of a run's residuals (samples x
    signals): (floors, samples, signals)."""
    n = min(len(residuals), len(ref))
    k = drift(delta)
    out = []
    for floor in floors:
        z = residuals[:n] / cusum_scale(ref, floor)[:n]
        out.append(np.maximum(lindley(z - k), lindley(-z - k)))
    return np.stack(out)


def cusum_over(residuals: np.ndarray, ref: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Where the CUSUM of either noise floor is over its threshold ``h`` (floors x signals):
    (samples, signals) of bool."""
    return (cusum(residuals, ref) > np.asarray(h)[:, None, :]).any(axis=0)


def learn_cusum(
    ref: np.ndarray, nominal: list[np.ndarray], margin: float = CUSUM_MARGIN
) -> np.ndarray:
    """H: ``margin`` times the largest max(G+, G-) of each floor and signal over nominal
    patterns (their signals), plus one; (floors, signals)."""
    peak = np.max([cusum(x[: len(ref)] - ref, ref).max(axis=1) for x in nominal], axis=0)
    return margin * peak + 1.0


@remembered
def coupling_weights(ref: np.ndarray) -> np.ndarray:
    """w = 1 / s'^2 of the coupling test, every sample and signal of a reference."""
    return 1.0 / noise_variance(np.asarray(ref, np.float64), floor=COUPLING_FLOOR)


def coupling_glr(
    residuals: np.ndarray, ref: np.ndarray, accel: np.ndarray, windows=COUPLING_WINDOWS
) -> np.ndarray:
    """The coupling test's statistic, max over ``windows`` of |z|, for every sample and signal
    of a run's residuals (samples x signals); 0 where no window is full yet."""
    n = min(len(residuals), len(ref), len(accel))
    w, a = coupling_weights(ref)[:n], np.asarray(accel, np.float64)[:n, None]
    zero = np.zeros((1, w.shape[1]))
    num = np.concatenate([zero, np.cumsum(w * residuals[:n] * a, axis=0)])  # num[k]: k samples
    den = np.concatenate([zero, np.cumsum(w * a * a, axis=0)])
    out = np.zeros(w.shape)
    for width in windows:
        if n < width:
            continue
        top, bottom = num[width:] - num[: n + 1 - width], den[width:] - den[: n + 1 - width]
        np.maximum(out[width - 1 :], _z2(top, bottom), out=out[width - 1 :])
    return np.sqrt(out)


def _z2(top: np.ndarray, bottom: np.ndarray) -> np.ndarray:
    """z^2 of windows' sums (the same arithmetic offline and online)."""
    top *= top
    top /= np.maximum(bottom, 1e-300)
    return top


def learn_coupling(
    ref: np.ndarray, accel: np.ndarray, nominal: list[np.ndarray], margin: float = COUPLING_MARGIN
) -> np.ndarray:
    """C: ``margin`` times the largest coupling statistic of each signal over nominal patterns
    (their signals), plus one."""
    peak = np.max([coupling_glr(x[: len(ref)] - ref, ref, accel).max(axis=0) for x in nominal], 0)
    return margin * peak + 1.0


@dataclass(frozen=True)
class Thresholds:
    """The residual tests' thresholds: T_i of eq. (26) per signal, H of the CUSUM per noise
    floor and signal, and C_i of the coupling test per signal (None: no coupling test)."""

    sums: np.ndarray
    cusum: np.ndarray
    coupling: np.ndarray | None = None

    def to_json(self) -> dict:
        d = {"sums": self.sums.tolist(), "cusum": self.cusum.tolist()}
        return d if self.coupling is None else d | {"coupling": self.coupling.tolist()}

    @classmethod
    def from_json(cls, d) -> Thresholds:
        coupling = None if d.get("coupling") is None else np.asarray(d["coupling"], float)
        cusum = np.asarray(d["cusum"], float).reshape(-1, len(d["sums"]))
        return cls(np.asarray(d["sums"], float), cusum, coupling)


def learn_both(
    ref: np.ndarray,
    nominal: list[np.ndarray],
    margin: float = MARGIN,
    cusum_margin: float = CUSUM_MARGIN,
    accel: np.ndarray | None = None,
) -> Thresholds:
    """The tests' thresholds from the same nominal patterns: eq. (26)'s and the CUSUM's, and
    with the reference's ``accel``, the coupling test's."""
    coupling = None if accel is None else learn_coupling(ref, accel, nominal)
    sums, h = learn(ref, nominal, margin), learn_cusum(ref, nominal, cusum_margin)
    return Thresholds(sums, h, coupling)


class Cusum:
    """The CUSUM one sample at a time, as on the bus: `step` takes a sample's residuals in
    noise units at every floor (z: floors x signals) and returns max(G+, G-) of each, the
    values `cusum` finds over a whole run."""

    def __init__(self, signals: int, delta: float = DELTA, floors: int = len(CUSUM_FLOORS)):
        self.k = drift(delta)
        self.up = np.zeros((floors, signals))
        self.down = np.zeros((floors, signals))

    def step(self, z: np.ndarray) -> np.ndarray:
        self.up = np.maximum(self.up + (z - self.k), 0.0)
        self.down = np.maximum(self.down + (-z - self.k), 0.0)
        return np.maximum(self.up, self.down)


class CouplingGLR:
    """The coupling test one sample at a time, as on the bus: `step` takes sample ``k``'s
    residuals (signals) and returns the values `coupling_glr` finds over a whole run. A
    sample skipped (a monitor that joins late) adds nothing to the sums."""

    def __init__(self, ref: np.ndarray, accel: np.ndarray, windows=COUPLING_WINDOWS):
        self.w, self.a = coupling_weights(ref), np.asarray(accel, np.float64)
        self.windows = windows
        size = max(windows) + 1
        # the sums of the first k samples at row k % size, as `coupling_glr`'s num and den:
        # row 0 holds the empty sum
        self.num = np.zeros((size, ref.shape[1]))
        self.den = np.zeros((size, ref.shape[1]))
        self.k = -1

    def step(self, r: np.ndarray, k: int | None = None) -> np.ndarray:
        k, size = self.k + 1 if k is None else k, len(self.num)
        for gap in range(self.k + 2, k + 1):  # nothing heard: the sums stay as they were
            self.num[gap % size] = self.num[(gap - 1) % size]
            self.den[gap % size] = self.den[(gap - 1) % size]
        w, a = self.w[k], self.a[k]
        self.num[(k + 1) % size] = self.num[k % size] + w * r * a
        self.den[(k + 1) % size] = self.den[k % size] + w * a * a
        self.k = k
        out = np.zeros(len(r))
        for width in self.windows:
            if k + 1 >= width:
                now, then = (k + 1) % size, (k + 1 - width) % size
                top, bottom = self.num[now] - self.num[then], self.den[now] - self.den[then]
                np.maximum(out, _z2(top, bottom), out=out)
        return np.sqrt(out)
