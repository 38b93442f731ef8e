"""Binary tests on patterns, epoch by epoch: what the D-matrix and DMFD methods reason on.

A pattern's run is cut into epochs (50 s by default); in each epoch every test passes (0) or
fails (1):

- per signal, the relative bias of the residual, b = sum(r ref) / sum(ref^2): about Delta
  for a sensor that reads x (1 + Delta), whatever the drive cycle; one test for b too high,
  one for b too low;
- per signal, the RMS of the residual in units of its sensor noise scale (the residual test's
  normalisation), too high;
- per message, the fewest frames in a 1 s window too few, the most too many or too few
  (the message-rate test), and the alive-counter alarms too many;
- with ``coupling``, per signal the residual's coupling to the reference acceleration from
  the start of the run to the end of the epoch (`coupling`), too high or too low: evidence
  that grows with the run, for a fault no single epoch shows (heavier wheels, F8); with
  ``coupling="windowed"``, its largest size in the epoch over the detection's sliding
  windows (`coupling_windowed`), too high: evidence of the fault's size now.

Every threshold is learned from the nominal training patterns only: the largest deviation
seen there, times ``1 + margin`` (``1 + window_margin`` for `TestBank`'s bias tests over
windows of epochs).
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.utils.multiclass import unique_labels
from sklearn.utils.validation import check_is_fitted, validate_data

from diagnosis.byref import groups
from diagnosis.coupling import coupling, coupling_given_bias, coupling_windowed
from diagnosis.coupling import epochs_of as _epochs
from diagnosis.features import (
    COUNTERS,
    PERIOD,
    RATES,
    REFERENCE,
    RESIDUALS,
    PatternTransform,
    blocks,
)
from diagnosis.memo import remembered
from diagnosis.residuals import DELTA, noise_variance

EPOCH = 50.0  # s


@remembered
def statistics(X, layout, epoch: float = EPOCH) -> tuple[np.ndarray, list[str]]:
    """The tests' statistics, (patterns, statistics, epochs), and the side each fails on
    ("high", "low" or "both"; "event": high, and once is telling): per signal the relative
    bias (both) and the noise-scaled RMS (high); per message the fewest frames in a 1 s
    window (low), the most (both: too many, or so few that even the most is short), and the
    alive-counter alarms (event)."""
    b = blocks(np.asarray(X), layout)
    r = b[RESIDUALS]
    ref = b.get(REFERENCE, np.ones_like(r))
    n, j, k = r.shape
    per, e = _epochs(k, epoch)

    def epochs(a):
        return a[:, :, : e * per].reshape(len(a), a.shape[1], e, per)

    first, inverse = groups(ref)  # the reference's own terms once a drive cycle
    once = epochs(ref[first])
    power = np.einsum("njek,njek->nje", once, once, dtype=np.float64)[inverse]
    cross = np.einsum("njek,njek->nje", epochs(r), epochs(ref), dtype=np.float64)
    bias = np.where(power > 1e-12, cross / np.maximum(power, 1e-12), 0.0)
    variance = noise_variance(ref[first], axis=2)[inverse]
    rms = np.sqrt(epochs(r * r / variance).mean(axis=3, dtype=np.float64))
    out, kinds = [bias, rms], ["both"] * j + ["high"] * j
    if RATES in b:
        w = b[RATES].shape[2]
        per_w = max(1, min(w, round(per * PERIOD)))  # 1 s windows an epoch
        ew = max(1, min(e, w // per_w))

        def windows(a):
            a = a[:, :, : ew * per_w].reshape(n, a.shape[1], ew, per_w)
            return a if ew == e else np.pad(a, ((0, 0), (0, 0), (0, e - ew), (0, 0)), mode="edge")

        counts = windows(b[RATES])
        m = counts.shape[1]
        out += [counts.min(axis=3), counts.max(axis=3)]
        kinds += ["low"] * m + ["both"] * m
        if COUNTERS in b:
            out.append(windows(b[COUNTERS]).sum(axis=3))
            kinds += ["event"] * m
    return np.concatenate(out, axis=1), kinds


#: what a `TestBank` (or a model) saved before each of these options existed tested with
SAVED_BEFORE = {"bias": "relative", "bias_windows": (), "window_margin": 0.0}


class TestBank(BaseEstimator):
    """Learns each test's nominal centre and threshold from the nominal training patterns
    (label 0) and turns statistics into pass/fail outcomes.

    Three options for reasoning that must carry over to driving training never saw (DMFD's):

    - ``signed=False``: a coupling test fails on the size of the coupling, ``|z|`` too high, not
      on its sign. A fault that changes the car's dynamics (F8) couples one way on every
      cycle, but a sensor fault's closed-loop effects on the other signals couple one way on
      one drive cycle and the other way on the next. The windowed coupling is a size
      always, whatever ``signed`` says.
    - ``resolve``: a signal's relative-bias tests are missing (-1), neither passed nor failed,
      in an epoch where the bias estimate's noise, its standard error
      sqrt(sum(s^2 ref^2)) / sum(ref^2), is above ``resolve`` x `DELTA`: a bias in proportion
      to a signal that is (nearly) zero is not there to see, as an engine speed sensor's bias
      while the engine is off; a pass there says nothing about the sensor.
    - ``hold``: an alive-counter test, once failed, stays failed: old or lost data shows in
      the counters once, at the onset, and the message stays suspect after it.

    And ``bias="standardised"``: each epoch's relative bias divided by its noise standard
    error (`bias_spread`), about N(0, 1) on nominal noise in every epoch, so that one threshold
    holds where the signal is strong as where it is weak ("relative", the default: b itself,
    its threshold set by the epochs where b is noisiest). With it, ``bias_windows``: each
    signal's standardised bias is tested again over the windows of that many epochs ending at
    each epoch (`bias_windowed`), two more tests a signal (too high, too low) whose threshold
    is the largest nominal deviation times 1 + ``window_margin``: a small lasting bias that
    no one epoch shows adds up over the epochs, its noise only as their square root.
    """

    def __init__(
        self,
        layout=None,
        epoch=EPOCH,
        margin=0.25,
        coupling=False,
        signed=True,
        resolve=None,
        hold=False,
        bias="relative",
        bias_windows=(),
        window_margin=0.0,
    ):
        self.layout = layout
        self.epoch = epoch
        self.margin = margin
        self.coupling = coupling
        self.signed = signed
        self.resolve = resolve
        self.hold = hold
        self.bias = bias
        self.bias_windows = bias_windows
        self.window_margin = window_margin

    def __setstate__(self, state):
        # a bank saved (inside a fitted model) before an option existed tests as it did then
        super().__setstate__(SAVED_BEFORE | state)

    def statistics(self, X) -> tuple[np.ndarray, list[str]]:
        if self.bias not in ("relative", "standardised"):
            raise ValueError(f'bias must be "relative" or "standardised", got {self.bias!r}')
        if self.bias_windows and self.bias != "standardised":
            raise ValueError(f'bias_windows needs bias="standardised", got {self.bias!r}')
        if not all(isinstance(w, (int, np.integer)) and w > 1 for w in self.bias_windows):
            raise ValueError(
                f"bias_windows must be whole epochs above 1, got {self.bias_windows!r}"
            )
        s, kinds = statistics(X, self.layout, self.epoch)
        if self.bias == "standardised":  # b / its noise standard error: sum(r ref) / spread
            power, spread = bias_spread(X, self.layout, self.epoch)
            j = power.shape[1]
            s = s.copy()
            s[:, :j] *= np.where(spread > 0, power / np.maximum(spread, 1e-300), 0.0)
        s, kinds = self._coupling(X, s, kinds)
        if not self.bias_windows:
            return s, kinds
        z = bias_windowed(s[:, :j], spread, tuple(self.bias_windows))
        return np.concatenate([s, z], axis=1), kinds + ["both"] * j

    def _coupling(self, X, s, kinds) -> tuple[np.ndarray, list[str]]:
        if not self.coupling:
            return s, kinds
        if self.coupling == "windowed":  # |z| already: one test, too high
            z = coupling_windowed(X, self.layout, self.epoch)
            return np.concatenate([s, z], axis=1), kinds + ["high"] * z.shape[1]
        given = self.coupling == "given-bias"
        z = (coupling_given_bias if given else coupling)(X, self.layout, self.epoch)
        if self.signed:
            return np.concatenate([s, z], axis=1), kinds + ["both"] * z.shape[1]
        return np.concatenate([s, np.abs(z)], axis=1), kinds + ["high"] * z.shape[1]

    def fit(self, X, y):
        self._learn(*self.statistics(X), y)
        return self

    def fit_outcomes(self, X, y) -> np.ndarray:
        """`fit`, then the `outcomes` of the same patterns, their statistics computed once."""
        s, kinds = self.statistics(X)
        self._learn(s, kinds, y)
        return self._outcomes(X, s)

    def _learn(self, s: np.ndarray, kinds: list[str], y) -> None:
        self.kinds_ = kinds
        nominal = s[np.asarray(y) == 0]
        if not len(nominal):
            nominal = s  # no nominal pattern: the centre of everything, a loose threshold
        flat = nominal.transpose(1, 0, 2).reshape(s.shape[1], -1)
        self.center_ = np.median(flat, axis=1)
        dev = np.abs(flat - self.center_[:, None]).max(axis=1)
        margin = np.full(len(dev), float(self.margin))
        if self.bias_windows:  # the windowed bias tests come last, one statistic a signal
            margin[len(dev) - _signals(self.layout) :] = self.window_margin
        self.threshold_ = dev * (1 + margin) + 1e-9
        sides = [k == "both" for k in self.kinds_]
        self.events_ = np.repeat([k == "event" for k in self.kinds_], np.add(sides, 1))

    def outcomes(self, X) -> np.ndarray:
        """(patterns, tests, epochs) of 0/1 (and -1, missing, with ``resolve``); a two-sided
        statistic gives two tests, high then low, so there are more tests than statistics.
        The relative-bias tests come first, two for each signal."""
        return self._outcomes(X, self.statistics(X)[0])

    def _outcomes(self, X, s: np.ndarray) -> np.ndarray:
        d = s - self.center_[None, :, None]
        th = self.threshold_[None, :, None]
        tests = []
        for i, kind in enumerate(self.kinds_):
            if kind in ("both", "high", "event"):
                tests.append(d[:, i] > th[:, i])
            if kind in ("both", "low"):
                tests.append(d[:, i] < -th[:, i])
        o = np.stack(tests, axis=1).astype(np.int8)
        if self.hold:
            o[:, self.events_] = np.maximum.accumulate(o[:, self.events_], axis=2)
        if self.resolve is not None:
            blind = bias_unresolved(X, self.layout, self.epoch, self.resolve * DELTA)
            j = blind.shape[1]
            o[:, 0 : 2 * j : 2][blind] = -1
            o[:, 1 : 2 * j : 2][blind] = -1
        return o


def _signals(layout) -> int:
    """The residual series of a pattern (one where ``layout`` is None, as `blocks` reads it)."""
    return 1 if layout is None else next(s for name, s, _ in layout if name == RESIDUALS)


def bias_windowed(z: np.ndarray, spread: np.ndarray, windows: tuple[int, ...]) -> np.ndarray:
    """(patterns, signals, epochs): of each epoch's standardised bias ``z`` and the windows of
    ``windows`` epochs ending there (those that fit in the run so far), the one largest in
    size, with its sign. Over a window the bias's sum(r ref) and its noise variance add up,
    so its z is sum(z spread) / sqrt(sum(spread^2))."""
    cross, var = z * spread, np.square(spread)
    zero = np.zeros_like(cross[..., :1])
    C = np.concatenate([zero, np.cumsum(cross, axis=2)], axis=2)
    V = np.concatenate([zero, np.cumsum(var, axis=2)], axis=2)
    best = z.copy()
    for w in windows:
        if not 1 < w <= z.shape[2]:
            continue
        sd = np.sqrt(V[..., w:] - V[..., :-w])
        zw = np.where(sd > 0, (C[..., w:] - C[..., :-w]) / np.maximum(sd, 1e-300), 0.0)
        late = best[..., w - 1 :]  # a view: the epochs the window fits in
        late[...] = np.where(np.abs(zw) > np.abs(late), zw, late)
    return best


@remembered
def bias_spread(X, layout, epoch: float = EPOCH) -> tuple[np.ndarray, np.ndarray]:
    """(patterns, signals, epochs) twice: each epoch's sum(ref^2), and sqrt(sum(s^2 ref^2)),
    the noise standard error of its relative-bias estimate times that sum."""
    b = blocks(np.asarray(X), layout)
    ref = b.get(REFERENCE, np.ones_like(b[RESIDUALS]))
    first, inverse = groups(ref)  # a term of the reference alone: once a drive cycle
    ref = ref[first]
    n, j, k = ref.shape
    per, e = _epochs(k, epoch)
    cut = e * per
    square = np.square(ref[:, :, :cut], dtype=np.float64).reshape(n, j, e, per)
    var = noise_variance(ref, axis=2)[:, :, :cut].reshape(n, j, e, per)
    power = square.sum(axis=3)
    spread = np.sqrt(np.einsum("njek,njek->nje", var, square))
    return power[inverse], spread[inverse]


@remembered
def bias_unresolved(X, layout, epoch: float, bias: float) -> np.ndarray:
    """(patterns, signals, epochs): True where an epoch's relative-bias estimate of a signal
    has a noise standard error above ``bias`` (or the signal is zero throughout)."""
    power, spread = bias_spread(X, layout, epoch)
    return (power <= 1e-12) | (spread > bias * np.maximum(power, 1e-300))


def from_detection(o: np.ndarray) -> np.ndarray:
    """(patterns, tests, epochs) outcomes -> (patterns, epochs): True from the first epoch in
    which any test failed (the detection) on."""
    any_fail = (o == 1).any(axis=1)
    first = np.where(any_fail.any(axis=1), np.argmax(any_fail, axis=1), o.shape[2])
    return np.arange(o.shape[2])[None, :] >= first[:, None]


class Signature(PatternTransform):
    """A pattern's fault signature, whatever its drive cycle and length: the median over the
    epochs of every test statistic (per signal the relative bias and the noise-scaled RMS,
    per message the fewest and the most frames in a 1 s window and the counter alarms). Not in
    the paper: features meant to carry over to driving that training never saw."""

    def __init__(self, layout=None, epoch=EPOCH):
        self.layout = layout
        self.epoch = epoch

    def _rows(self, X):
        s, _ = statistics(X, self.layout, self.epoch)
        return np.median(s, axis=2)


class TestClassifier(ClassifierMixin, BaseEstimator):
    """What the test-based classifiers share: their tests learned from the nominal training
    patterns (the lowest class stands for nominal when 0 is absent), and the tags that say
    they are made for fault-test outcomes, not for any features."""

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.classifier_tags.poor_score = True
        return tags

    def _fit_tests(self, X, y) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Validates, learns the classes and the tests; returns X, y and the outcomes."""
        X, y = validate_data(self, X, y, reset=True)
        self.classes_ = unique_labels(y)
        self.nominal_ = 0 if 0 in self.classes_ else self.classes_[0]
        self.tests_ = self._test_bank()
        return X, y, self.tests_.fit_outcomes(X, np.where(y == self.nominal_, 0, 1))

    def _test_bank(self) -> TestBank:
        return TestBank(self.layout, self.epoch, self.margin, self.coupling)

    def predict(self, X):
        check_is_fitted(self, "tests_")
        return self.decide(self.tests_.outcomes(validate_data(self, X, reset=False)))
