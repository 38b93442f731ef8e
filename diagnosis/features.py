"""Patterns as the rows of a matrix, and the transforms the diagnosis methods share.

A pattern is what the data set holds of one noisy copy of a run: the residuals of the 25
signals (samples at 0.1 s), the bus monitor's message counts and alive-counter alarms in 1 s
windows, the nominal reference of its drive cycle and the reference vehicle's acceleration.
scikit-learn estimators take a 2-D array, so a pattern is one row: its blocks raveled one
after another, as ``layout`` says, ``((name, series, length), ...)``. Every estimator here
takes ``layout`` as a parameter; with ``layout=None`` a row is a single block of residuals,
one series long, which is how generic arrays (and scikit-learn's own estimator checks) are
read.
"""

from __future__ import annotations

import hashlib
import warnings

import numpy as np
import pywt
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from cosim.measurement import SAMPLE_PERIOD as PERIOD
from diagnosis.byref import groups
from diagnosis.memo import recall
from diagnosis.residuals import SPEED, acceleration, noise_scale

RESIDUALS, RATES, COUNTERS, REFERENCE = "residuals", "rates", "counters", "reference"
ACCELERATION = "acceleration"
#: the paper's method 2: the detail coefficients of a db2 wavelet transform at level 6
WAVELET, LEVEL = "db2", 6


def layout_of(ds) -> tuple[tuple[str, int, int], ...]:
    """The layout of a data set's pattern rows."""
    _, j, k = ds.X.shape
    _, m, w = ds.rates.shape
    out = ((RESIDUALS, j, k), (RATES, m, w), (COUNTERS, m, w), (REFERENCE, j, k))
    return out + ((ACCELERATION, 1, k),) if SPEED in ds.signals else out


def rows(parts: dict[str, np.ndarray], layout, shared=None, of=None) -> np.ndarray:
    """Pattern rows, float32, from their blocks (each patterns x series x length) in the
    order of ``layout``: the inverse of `blocks`. Blocks in ``shared`` are given once for
    a group of patterns (groups x series x length), pattern i's being group ``of[i]``.
    Each block is written straight into the rows, never copied for each pattern first."""
    n = len(next(iter(parts.values()))) if parts else len(of)
    sizes = [series * length for _, series, length in layout]
    out = np.empty((n, sum(sizes)), np.float32)
    start = 0
    for (name, *_), size in zip(layout, sizes, strict=True):
        block = out[:, start : start + size]
        if name in parts:
            block[...] = np.reshape(parts[name], (n, size))
        else:
            values = np.asarray(shared[name])
            values = values.reshape(len(values), size)
            for g in np.unique(of):
                block[of == g] = values[g]
        start += size
    return out


def pattern_rows(residuals, rates, counters, ref, signals, layout, of=None) -> np.ndarray:
    """Pattern rows from what a pattern is made of: residuals (patterns, signals, samples),
    message counts and counter alarms (patterns, messages, windows), the references
    (references, samples, signals) of ``signals``, pattern i's being ``ref[of[i]]`` (by
    default each pattern its own); the acceleration is derived from them."""
    ref = np.asarray(ref)
    of = np.arange(len(residuals)) if of is None else np.asarray(of)
    shared = {REFERENCE: ref.transpose(0, 2, 1)}
    if SPEED in signals:
        shared[ACCELERATION] = acceleration(ref, signals)[:, None, :]
    own = {RESIDUALS: residuals, RATES: rates, COUNTERS: counters}
    return rows(own, layout, shared, of)


def pattern_matrix(ds, index=None) -> np.ndarray:
    """The data set's patterns (all, or those of ``index``) as rows, float32."""
    index = slice(None) if index is None else np.asarray(index)
    return pattern_rows(
        ds.X[index],
        ds.rates[index],
        ds.counters[index],
        ds.reference,
        ds.signals,
        layout_of(ds),
        ds.profile[index],
    )


def blocks(x: np.ndarray, layout) -> dict[str, np.ndarray]:
    """The blocks of pattern rows, each as (patterns, series, length)."""
    if layout is None:
        return {RESIDUALS: x.reshape(len(x), 1, -1)}
    out, start = {}, 0
    for name, series, length in layout:
        size = series * length
        out[name] = x[:, start : start + size].reshape(len(x), series, length)
        start += size
    if start != x.shape[1]:
        raise ValueError(f"rows of {x.shape[1]} values do not fit the layout ({start} values)")
    return out


def cycles(x: np.ndarray, layout) -> np.ndarray:
    """Numbers the drive cycles of pattern rows: patterns with the same reference block are
    on the same cycle (all on one without a reference), in the order of a hash of the
    block (the same numbers on every machine)."""
    b = blocks(np.asarray(x), layout)
    if REFERENCE not in b:
        return np.zeros(len(x), int)
    ref = b[REFERENCE]
    first, inverse = groups(ref)  # one hash a cycle, not a pattern
    keys = [hashlib.blake2b(np.ascontiguousarray(ref[i]).tobytes()).digest() for i in first]
    return np.unique(keys, return_inverse=True)[1].reshape(-1)[inverse]


class PatternTransform(TransformerMixin, BaseEstimator):
    """A transform of each pattern row on its own: nothing to learn but the row length. So
    the same rows give the same result whatever instance transforms them, which is computed
    once for read-only rows (`diagnosis.memo`)."""

    def fit(self, X, y=None):
        validate_data(self, X, reset=True)
        return self

    def transform(self, X):
        check_is_fitted(self, "n_features_in_")
        what = (type(self).__module__, type(self).__qualname__, self.n_features_in_)
        key = (*what, tuple(sorted(self.get_params(deep=False).items())))
        return recall(X, key, lambda: self._rows(validate_data(self, X, reset=False)))

    def _rows(self, X: np.ndarray) -> np.ndarray:
        raise NotImplementedError


class Select(PatternTransform):
    """Keeps the named blocks of pattern rows (the paper's X is the residuals alone)."""

    def __init__(self, keep=(RESIDUALS,), layout=None):
        self.keep = keep
        self.layout = layout

    def _rows(self, X):
        b = blocks(X, self.layout)
        return np.hstack([b[k].reshape(len(X), -1) for k in self.keep if k in b])


class Wavelet(PatternTransform):
    """The detail coefficients at one level of a discrete wavelet transform of every series
    of the kept blocks (the paper's method 2: db2, level 6)."""

    def __init__(self, wavelet=WAVELET, level=LEVEL, keep=(RESIDUALS,), layout=None):
        self.wavelet = wavelet
        self.level = level
        self.keep = keep
        self.layout = layout

    def _rows(self, X):
        out = []
        for name, series in blocks(X, self.layout).items():
            if name not in self.keep:
                continue
            level = min(self.level, pywt.dwt_max_level(series.shape[2], self.wavelet)) or 1
            with warnings.catch_warnings():  # a series too short for a level: it says so
                warnings.simplefilter("ignore", UserWarning)
                coeffs = pywt.wavedec(series, self.wavelet, level=level, axis=2)
            out.append(coeffs[1].reshape(len(X), -1))  # cD at the deepest level
        return np.hstack(out)


class Windowed(PatternTransform):
    """Every series averaged over windows of ``seconds``, the residuals first divided by their
    sensor noise scale (from the pattern's reference; see `diagnosis.residuals`): the noise of
    one residual sample is about 8 % of the signal, so a 10 % sensor bias stands out only
    once many samples are averaged. Unfolded as MPLS takes it; the reference blocks are dropped.
    """

    def __init__(self, seconds=10.0, normalise=True, layout=None):
        self.seconds = seconds
        self.normalise = normalise
        self.layout = layout

    def _rows(self, X):
        b = blocks(X, self.layout)
        out = []
        for name, series in b.items():
            if name in (REFERENCE, ACCELERATION):
                continue
            step = 1.0 if name in (RATES, COUNTERS) else PERIOD  # s a value
            if name == RESIDUALS and self.normalise and REFERENCE in b:
                first, inverse = groups(b[REFERENCE])  # the scale once a drive cycle
                series = series / noise_scale(b[REFERENCE][first], axis=2)[inverse]
            w = max(1, min(series.shape[2], round(self.seconds / step)))
            n = series.shape[2] // w
            means = series[:, :, : n * w].reshape(len(X), series.shape[1], n, w).mean(axis=3)
            out.append(means.reshape(len(X), -1))
        return np.hstack(out)
