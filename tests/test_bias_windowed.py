"""The bias tests over windows of epochs: the window's standardised bias is that of the
epochs pooled, and a bias too small for any one epoch's test fails them as it lasts."""

import pickle

import numpy as np
import pytest
from test_outcomes import _bank_rows

from cosim.measurement import noise_copy
from diagnosis import outcomes
from diagnosis.dmfd import DMFDClassifier


def test_the_windowed_bias_is_the_largest_pooled_z_of_the_windows_that_fit():
    rng = np.random.default_rng(11)
    z = rng.normal(size=(3, 2, 9))
    spread = rng.uniform(0.5, 2.0, size=z.shape)
    spread[1, 0, 3:5] = 0.0  # a signal that is off for two epochs: nothing seen there
    z[1, 0, 3:5] = 0.0
    windows = (2, 4, 8, 16)  # 16 epochs do not fit in a run of 9
    got = outcomes.bias_windowed(z, spread, windows)
    for p, s, e in np.ndindex(*z.shape):
        best = z[p, s, e]
        for w in windows:
            if w > e + 1:
                continue
            part = slice(e - w + 1, e + 1)
            sd = np.sqrt(np.sum(spread[p, s, part] ** 2))
            zw = np.sum(z[p, s, part] * spread[p, s, part]) / sd if sd > 0 else 0.0
            best = zw if abs(zw) > abs(best) else best
        assert got[p, s, e] == pytest.approx(best, rel=1e-12, abs=1e-12)
    # a lasting bias of one unit an epoch reads as sqrt(w) over w equal epochs
    same = outcomes.bias_windowed(np.ones((1, 1, 8)), np.ones((1, 1, 8)), (2, 4, 8))
    assert same[0, 0].tolist() == pytest.approx([1, 2**0.5, 2**0.5, 2, 2, 2, 2, 8**0.5])


def test_a_small_lasting_bias_fails_the_windowed_tests_more_than_each_epochs():
    ref, a, layout, row, rng = _bank_rows()
    nominal = np.vstack([row(noise_copy(ref, rng) - ref) for _ in range(20)])
    kw = dict(epoch=10.0, bias="standardised", bias_windows=(2, 4, 8, 16))
    bank = outcomes.TestBank(layout, window_margin=0.5, **kw).fit(nominal, np.zeros(20))
    tight = outcomes.TestBank(layout, **kw).fit(nominal, np.zeros(20))
    # two more statistics (one a signal), their thresholds alone 1.5 times as loose
    assert bank.kinds_[-2:] == ["both", "both"] and len(bank.kinds_) == 6
    assert bank.threshold_[:4] == pytest.approx(tight.threshold_[:4])
    assert bank.threshold_[4:] == pytest.approx(1.5 * tight.threshold_[4:], rel=1e-6)
    biased = np.vstack([row(noise_copy(ref, rng) - ref + 0.025 * ref) for _ in range(5)])
    o = bank.outcomes(biased)
    each_epoch, windowed = o[:, 0], o[:, -4]  # the first signal's bias too high
    assert windowed.sum() > 2 * each_epoch.sum() > 0
    assert windowed[:, -5:].all()  # the last five epochs, where the longest windows fit
    fresh = np.vstack([row(noise_copy(ref, rng) - ref) for _ in range(30)])
    assert not (bank.outcomes(fresh)[:, -4:] == 1).any()
    with pytest.raises(ValueError, match="bias_windows"):
        outcomes.TestBank(layout, bias_windows=(2,)).fit(nominal, np.zeros(20))
    for bad in ((1, 4), (4.0,)):
        with pytest.raises(ValueError, match="whole epochs"):
            outcomes.TestBank(layout, bias="standardised", bias_windows=bad).fit(nominal, [0] * 20)


def test_a_dmfd_model_saved_before_the_windowed_bias_tests_goes_on_without_them():
    state = DMFDClassifier().__getstate__()
    del state["bias_windows"], state["window_margin"]
    old = DMFDClassifier.__new__(DMFDClassifier)
    old.__setstate__(state)
    assert old.bias_windows == () and old._test_bank().bias_windows == ()
    assert DMFDClassifier()._test_bank().bias_windows == (4, 8, 16, 32)


def test_a_fitted_model_saved_before_the_windowed_bias_tests_still_predicts():
    ref, a, layout, row, rng = _bank_rows()
    X = np.vstack([row(noise_copy(ref, rng) - ref + f * 0.05 * ref) for f in (0, 1) * 8])
    y = np.array([0, 2] * 8)
    model = DMFDClassifier(layout, epoch=10.0, bias_windows=()).fit(X, y)
    expected = model.predict(X)
    for saved in (model, model.tests_):  # as a model of the release before was pickled
        del saved.__dict__["bias_windows"], saved.__dict__["window_margin"]
    old = pickle.loads(pickle.dumps(model))
    assert old.tests_.bias_windows == () and old.tests_.window_margin == 0.0
    assert (old.predict(X) == expected).all() and set(expected) == {0, 2}
