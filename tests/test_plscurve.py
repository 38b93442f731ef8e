"""The PLS2 of MPLS against scikit-learn's NIPALS, its nested scores, and the accuracy curve
against the number of scores (in fold and leaky) on data whose classes need more than a few
scores to part."""

import numpy as np
import pytest
from sklearn.cross_decomposition import PLSRegression
from sklearn.neighbors import KNeighborsClassifier

from diagnosis.evaluation import splits
from diagnosis.mpls import MPLS, pls2
from diagnosis.plscurve import curves, weak_pairs


def blobs(classes=6, per=12, columns=40, seed=0):
    rng = np.random.default_rng(seed)
    centres = rng.standard_normal((classes, columns)) * 3
    y = np.repeat(np.arange(classes), per)
    return centres[y] + rng.standard_normal((len(y), columns)), y


def test_pls2_gives_nipals_scores_found_exactly():
    X, y = blobs()
    Y = (y[:, None] == np.unique(y)[None]).astype(float)
    Xc, Yc = X - X.mean(axis=0), Y - Y.mean(axis=0)
    ours = Xc @ pls2(Xc, Yc, 3)
    theirs = PLSRegression(3, scale=False, max_iter=5000, tol=1e-12).fit(X, Y).transform(X)
    assert np.abs(ours) == pytest.approx(np.abs(theirs), rel=1e-3, abs=1e-3)  # its tolerance


def test_scores_are_nested():
    X, y = blobs()
    small, large = MPLS(2).fit(X, y).transform(X), MPLS(5).fit(X, y).transform(X)
    assert small == pytest.approx(large[:, :2], abs=1e-9)


def test_the_curve_rises_with_the_scores_and_the_leak_is_marked_apart():
    X, y = blobs(classes=8, per=10, columns=30, seed=1)
    classes = np.unique(y)
    found = curves({"blobs": X}, {"KNN": KNeighborsClassifier(3)}, y, splits(y), classes, 6)
    c = found["blobs + KNN"]
    assert c.accuracy.shape == (10, 6) and c.leaky["accuracy"].shape == (10, 6)
    assert c.mean()[-1] > c.mean()[0]
    assert c.first_reaching(0.0) == 1 and c.first_reaching(101.0) is None
    assert c.confusion.sum() == len(y) * 5  # every pattern tested once a replication
    pairs = weak_pairs(c.confusion, [str(k) for k in classes])
    assert all(a != b and n >= 1 for a, b, n in pairs)
    assert [n for *_, n in pairs] == sorted((n for *_, n in pairs), reverse=True)


def test_the_curve_is_the_same_with_its_folds_side_by_side():
    X, y = blobs(classes=5, per=10, columns=20, seed=2)
    classes, folds = np.unique(y), splits(y)
    args = ({"blobs": X}, {"KNN": KNeighborsClassifier(3)}, y, folds, classes, 5)
    one, two = curves(*args, workers=1)["blobs + KNN"], curves(*args, workers=2)["blobs + KNN"]
    assert np.array_equal(one.accuracy, two.accuracy)
    assert np.array_equal(one.leaky["accuracy"], two.leaky["accuracy"])
    assert np.array_equal(one.confusion, two.confusion) and one.confusion.sum() == len(y) * 5
