"""The windowed coupling tests (DMFD's default): the detection's sliding windows, each
window's coupling given the residual's own bias, its largest in an epoch; found in the
epochs of a fault that starts late, and nowhere in a sensor bias."""

import numpy as np
import pytest

from cosim.measurement import noise_copy
from diagnosis import coupling as cp
from diagnosis import outcomes
from diagnosis.features import ACCELERATION, REFERENCE, RESIDUALS, rows
from diagnosis.residuals import COUPLING_WINDOWS, coupling_weights

K = 3000  # samples: 300 s, six epochs of 50 s


def _cycle(phase: float):
    a = np.sin(np.arange(K) / 40.0 + phase)  # an acceleration
    ref = np.stack([50 + 40 * a, 20 + 5 * np.cos(np.arange(K) / 7.0 + phase)], axis=1)
    return ref, a


LAYOUT = ((RESIDUALS, 2, K), (REFERENCE, 2, K), (ACCELERATION, 1, K))


def _rows(ref, a, residuals):
    n = len(residuals)
    parts = {
        RESIDUALS: np.stack([r.T for r in residuals]),
        REFERENCE: np.repeat(ref.T[None], n, axis=0),
        ACCELERATION: np.repeat(a[None, None], n, axis=0),
    }
    return rows(parts, LAYOUT)


def _by_hand(r, ref, a, epoch_samples=500):
    """Each window's weighted least squares of r on (ref, a), z of a's coefficient, at every
    whole second; the largest |z| of each epoch (signals, epochs)."""
    w = coupling_weights(ref)
    z = np.zeros(r.shape)
    for end in range(9, K, 10):
        for width in COUPLING_WINDOWS:
            if end + 1 < width:
                continue
            s = slice(end + 1 - width, end + 1)
            for j in range(r.shape[1]):
                x = np.stack([ref[s, j], a[s]], axis=1)
                m = x.T @ (w[s, j, None] * x)
                beta = np.linalg.solve(m, x.T @ (w[s, j] * r[s, j]))
                zj = beta[1] / np.sqrt(np.linalg.inv(m)[1, 1])
                z[end, j] = max(z[end, j], abs(zj))
    return z.reshape(K // epoch_samples, epoch_samples, -1).max(axis=1).T


def test_the_windowed_coupling_is_each_windows_regression_read_at_every_second(monkeypatch):
    monkeypatch.setattr(cp, "CHUNK", 2)  # patterns of a cycle in more than one chunk
    rng = np.random.default_rng(3)
    x, expected = [], []
    for phase in (0.0, 1.0):  # two drive cycles, three patterns each
        ref, a = _cycle(phase)
        rs = [noise_copy(ref, rng) - ref + 0.02 * k * a[:, None] for k in range(3)]
        x.append(_rows(ref, a, rs))
        expected += [_by_hand(r, ref, a) for r in rs]
    order = [0, 3, 1, 4, 2, 5]  # the cycles' patterns interleaved
    got = cp.coupling_windowed(np.vstack(x)[order], LAYOUT, epoch=50.0)
    assert got.shape == (6, 2, 6)
    assert got == pytest.approx(np.stack(expected)[order], rel=1e-6, abs=1e-9)
    over_run = cp.coupling_windowed(np.vstack(x), LAYOUT)
    assert over_run == pytest.approx(np.stack(expected).max(axis=2), rel=1e-6)


def test_a_coupling_that_starts_late_fails_from_its_epoch_on_and_a_sensor_bias_never():
    rng = np.random.default_rng(4)
    ref, a = _cycle(0.0)
    nominal = _rows(ref, a, [noise_copy(ref, rng) - ref for _ in range(12)])
    bank = outcomes.TestBank(LAYOUT, epoch=50.0, coupling="windowed")
    bank.fit(nominal, np.zeros(len(nominal)))
    plain = outcomes.TestBank(LAYOUT, epoch=50.0).fit(nominal, np.zeros(len(nominal)))
    first = plain.outcomes(nominal).shape[1]  # the coupling tests come after the others
    assert bank.kinds_[-2:] == ["high", "high"]  # one test a signal: its size too high
    assert not bank.outcomes(nominal).any()
    onset = (np.arange(K) >= 2000)[:, None]  # from 200 s, in the fifth epoch
    late = noise_copy(ref, rng) - ref + onset * 1.0 * a[:, None]
    o = bank.outcomes(_rows(ref, a, [late]))[0, first:]
    assert not o[:, :4].any() and o[:, 4:].all()
    biased = noise_copy(ref, rng) - ref + 0.1 * ref  # a 10 % bias of both sensors
    o = bank.outcomes(_rows(ref, a, [biased]))[0, first:]
    assert not o.any()
