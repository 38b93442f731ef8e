"""The residuals' coupling to the reference vehicle's acceleration, epoch by epoch: evidence
that grows with the run, for a fault no single epoch shows (heavier wheels, F8). The tests
of `diagnosis.outcomes` and the signatures take it. The weights and sums of the reference
alone are computed once a drive cycle (`diagnosis.byref`), the same bits as for each pattern.
"""

from __future__ import annotations

import math

import numpy as np

from diagnosis.byref import groups, members
from diagnosis.features import ACCELERATION, PERIOD, REFERENCE, RESIDUALS, PatternTransform, blocks
from diagnosis.memo import remembered
from diagnosis.residuals import COUPLING_WINDOWS, coupling_weights, noise_variance

#: patterns of one drive cycle whose windowed couplings are computed at once (memory)
CHUNK = 8


def epochs_of(samples: int, epoch: float) -> tuple[int, int]:
    """Samples an epoch, and the whole epochs in ``samples`` (at least one)."""
    per = max(1, min(samples, round(epoch / PERIOD)))
    return per, max(1, samples // per)


@remembered
def coupling(X, layout, epoch: float | None = None) -> np.ndarray:
    """How much of each residual moves with the reference vehicle's acceleration a, as a z
    score: the noise-weighted least-squares slope of r on a divided by its standard error
    (w = 1 / the sensor noise variance),

        z = sum(w r a) / sqrt(sum(w a^2)),

    about N(0, 1) for a nominal residual on any drive cycle (a little less: the noise scale's
    floor), and large for a fault that changes the vehicle's dynamics: a heavier wheel needs
    more torque while the car speeds up and gives more back while it slows down, a bias that
    no one time window shows but the whole run does. Over the run, (patterns, signals); with
    ``epoch``, from the start to the end of every epoch, (patterns, signals, epochs). Zeros
    without an acceleration block."""
    return _per_epoch(X, layout, epoch, _coupling)


def _per_epoch(X, layout, epoch: float | None, z_of) -> np.ndarray:
    """The frame the coupling statistics share: the blocks, cut into whole epochs, given to
    ``z_of(blocks, epochs, samples an epoch)``; zeros without an acceleration or reference
    block; (patterns, signals) over the run, or (patterns, signals, epochs)."""
    b = blocks(np.asarray(X), layout)
    n, j, k = b[RESIDUALS].shape
    per, e = (k, 1) if epoch is None else epochs_of(k, epoch)
    if ACCELERATION not in b or REFERENCE not in b:
        z = np.zeros((n, j, e))
    else:
        z = z_of(b, e, per)
    return z[:, :, 0] if epoch is None else z


def _coupling(b, e: int, per: int) -> np.ndarray:
    r = b[RESIDUALS]
    n, j, _ = r.shape
    cut = e * per
    first, inverse = groups(b[REFERENCE], b[ACCELERATION])
    u = len(first)
    a = b[ACCELERATION][first][:, :, :cut].astype(np.float64).reshape(u, 1, e, per)
    var = noise_variance(b[REFERENCE][first], axis=2)[:, :, :cut]
    wa = a / var.reshape(u, j, e, per)  # w a, of each drive cycle
    num = _by_cycle(wa, r[:, :, :cut], inverse, e, per).cumsum(axis=2)
    den = np.sqrt(np.einsum("njep,nep->nje", wa, a[:, 0]).cumsum(axis=2))[inverse]
    return np.where(den > 0, num / np.maximum(den, 1e-300), 0.0)


def _by_cycle(weights: np.ndarray, r: np.ndarray, inverse, e: int, per: int, dtype=None):
    """sum(weights r) over each epoch's samples, (patterns, signals, epochs): the weights of
    each drive cycle (cycles, signals, epochs, samples) on the residuals of its patterns."""
    n, j, _ = r.shape
    out = np.empty((n, j, e))
    for g, rows in members(inverse):
        part = r[rows].reshape(-1, j, e, per)
        out[rows] = np.einsum("jep,njep->nje", weights[g], part, dtype=dtype)
    return out


@remembered
def coupling_given_bias(X, layout, epoch: float | None = None) -> np.ndarray:
    """`coupling` with the residual's relative bias taken out: the z of the acceleration's
    coefficient gamma when the residual is regressed on the reference and the acceleration
    together (r = beta ref + gamma a + noise, weights 1 / the noise variance),

        z = (A Q - B P) / sqrt(A (A C - B^2)),

    A = sum(w ref^2), B = sum(w ref a), C = sum(w a^2), P = sum(w ref r), Q = sum(w a r). A
    sensor bias (r = Delta ref) then couples to nothing, even on a signal that moves with the
    acceleration (a current, a torque); what the reference does not explain does. Shapes as
    `coupling`'s."""
    return _per_epoch(X, layout, epoch, _coupling_given_bias)


def _coupling_given_bias(b, e: int, per: int) -> np.ndarray:
    cut = e * per

    def cut_up(x):
        return x[:, :, :cut].reshape(len(x), x.shape[1], e, per)

    first, inverse = groups(b[REFERENCE], b[ACCELERATION])
    a, ref = cut_up(b[ACCELERATION][first]), cut_up(b[REFERENCE][first])
    w = cut_up(noise_variance(b[REFERENCE][first], axis=2)).astype(np.float64)
    np.divide(1.0, w, out=w)
    wref = w * ref  # the two weighted regressors, each made once a drive cycle
    wa = w * a

    def total(u, v, spec="njep,njep->nje"):
        return np.einsum(spec, u, v, dtype=np.float64).cumsum(axis=2)[inverse]

    A, B, C = total(wref, ref), total(wref, a, "njep,nxep->nje"), total(wa, a, "njep,nxep->nje")
    rr = b[RESIDUALS][:, :, :cut]
    P = _by_cycle(wref, rr, inverse, e, per, np.float64).cumsum(axis=2)
    Q = _by_cycle(wa, rr, inverse, e, per, np.float64).cumsum(axis=2)
    return (A * Q - B * P) / _given_bias_scale(A, B, C)


def _given_bias_scale(A, B, C) -> np.ndarray:
    """sqrt(A (A C - B^2)), what z = (A Q - B P) / it divides by, its determinant floored
    where the reference and the acceleration are (nearly) collinear."""
    det = np.maximum(A * C - B * B, 1e-6 * A * C + 1e-300)
    return np.sqrt(np.maximum(A * det, 1e-300))


@remembered
def coupling_windowed(X, layout, epoch: float | None = None) -> np.ndarray:
    """`coupling_given_bias` over sliding windows, as the detection's coupling test reads the
    plain coupling (`diagnosis.residuals.coupling_glr`): the z of the acceleration's
    coefficient in the last W samples, for W of ``COUPLING_WINDOWS`` (5 to 160 s), weights at
    the detection's noise floor (`coupling_weights`), the largest |z| over the windows ending
    on every whole second (on every sample where an epoch, or the run, is not whole seconds
    long; 0 before a window is full). Each
    epoch's largest, (patterns, signals, epochs); over the run, the largest. Evidence of
    the fault's size now, diluted neither by the run before its onset nor by the stretches
    where the torques it shows in are near zero."""
    return _per_epoch(X, layout, epoch, _coupling_windowed)


def _coupling_windowed(b, e: int, per: int) -> np.ndarray:
    r = b[RESIDUALS]
    n, j, _ = r.shape
    step = math.gcd(per, round(1 / PERIOD), *COUPLING_WINDOWS)  # samples between window ends
    ends = e * per // step  # whole steps in the epochs
    first, inverse = groups(b[REFERENCE], b[ACCELERATION])
    out = np.empty((n, j, e))
    for g, rows in members(inverse):
        ref = _steps(b[REFERENCE][first[g]], ends, step).astype(np.float64)
        a = _steps(b[ACCELERATION][first[g]], ends, step).astype(np.float64)  # (1, ...)
        w = _steps(coupling_weights(b[REFERENCE][first[g]].T).T, ends, step)
        wref, wa = w * ref, w * a
        gains = list(_window_gains(wref, wa, ref, a, step))
        idx = np.arange(n)[rows]
        for start in range(0, len(idx), CHUNK):
            part = idx[start : start + CHUNK]
            z = _windowed_z(_steps(r[part], ends, step), wref, wa, gains)
            out[part] = z.reshape(len(part), j, e, -1).max(axis=3)
    return out


def _steps(x: np.ndarray, ends: int, step: int) -> np.ndarray:
    """The samples of the whole steps, (..., steps, samples a step)."""
    return x[..., : ends * step].reshape(*x.shape[:-1], ends, step)


def _sums(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """sum(u v) of the samples up to the end of each step, (..., steps + 1) float64 from 0:
    s[..., t] - s[..., t - W / step] is the sum over the window of W samples ending at step t."""
    spec = "...sp,...sp->...s" if u.ndim == v.ndim else "jsp,njsp->njs"
    per_step = np.einsum(spec, u, v, dtype=np.float64)
    s = np.zeros((*per_step.shape[:-1], per_step.shape[-1] + 1))
    np.cumsum(per_step, axis=-1, out=s[..., 1:])
    return s


def _window_gains(wref, wa, ref, a, step: int):
    """For each window, what z = (A Q - B P) / sqrt(A (A C - B^2)) takes of the reference
    alone (`coupling_given_bias`'s A, B, C over the window): its steps, the gains of Q and P."""
    A, B, C = _sums(wref, ref), _sums(wref, a), _sums(wa, a)
    for w in COUPLING_WINDOWS:
        m = w // step
        if m >= A.shape[-1]:
            continue
        a_, b_, c_ = (S[:, m:] - S[:, :-m] for S in (A, B, C))
        scale = 1.0 / _given_bias_scale(a_, b_, c_)
        yield m, a_ * scale, b_ * scale


def _windowed_z(r: np.ndarray, wref, wa, gains) -> np.ndarray:
    """The largest |z| over the windows ending on every step of residuals ``r`` (patterns,
    signals, steps, samples a step) of one drive cycle: (patterns, signals, steps)."""
    P, Q = _sums(wref, r), _sums(wa, r)
    out = np.zeros(P[:, :, 1:].shape)
    for m, gq, gp in gains:
        z = (Q[:, :, m:] - Q[:, :, :-m]) * gq
        z -= (P[:, :, m:] - P[:, :, :-m]) * gp
        np.abs(z, out=z)
        np.maximum(out[:, :, m - 1 :], z, out=out[:, :, m - 1 :])
    return out


class Coupling(PatternTransform):
    """`coupling` of every signal's residual to the acceleration, compressed by asinh: linear
    for the z of nominal noise, logarithmic for the hundreds a strong fault gives, so that a
    scaler over all classes keeps the few units that tell a weak fault from nominal."""

    def __init__(self, layout=None):
        self.layout = layout

    def _rows(self, X):
        return np.arcsinh(coupling(X, self.layout))
