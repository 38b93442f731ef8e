"""Multiway PLS (the paper's data reduction): batch-wise unfolded patterns, autoscaled column
by column, regressed on the one-hot class matrix by PLS2 to a few latent scores.

Everything is fitted on the training patterns only: the columns kept (those that vary), their
means and standard deviations (ddof = 1), the classes present and the PLS weights. Columns that
do not vary in training are dropped, not scaled by one: pre-fault stretches of simulated data
are exactly constant.

The PLS2 is NIPALS's (scikit-learn's PLSRegression, scale=False: X and Y centred, X and Y
deflated by each score), with each weight vector found exactly, as the first left singular
vector of X_a' Y_a from an eigen-decomposition of the small (classes x classes) Y_a' X_a X_a'
Y_a, where NIPALS iterates the power method towards it (scikit-learn: up to 500 steps to a
tolerance of 1e-6, about 0.4 s a score on 10,000 columns; this: milliseconds). Scores are
nested: the first A of a fit to more are those of a fit to A.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.multiclass import unique_labels
from sklearn.utils.validation import check_is_fitted, validate_data


def pls2(X: np.ndarray, Y: np.ndarray, components: int) -> np.ndarray:
    """The x rotations (columns x components) of a PLS2 of centred X on centred Y: scores
    are X @ rotations. Stops early (zero columns) once Y or X is exhausted."""
    Xa, Ya = X.astype(np.float64), Y.astype(np.float64)
    W = np.zeros((X.shape[1], components))
    P = np.zeros_like(W)
    for a in range(components):
        C = Xa.T @ Ya  # columns x classes
        values, vectors = np.linalg.eigh(C.T @ C)
        if values[-1] <= 1e-12 * max(1.0, values.max(initial=0.0)) or values[-1] <= 0:
            break
        w = C @ vectors[:, -1]
        w /= np.linalg.norm(w)
        t = Xa @ w
        tt = t @ t
        if tt <= 1e-300:
            break
        p = Xa.T @ t / tt
        Xa -= np.outer(t, p)
        Ya -= np.outer(t, Ya.T @ t / tt)
        W[:, a], P[:, a] = w, p
    found = int(np.count_nonzero(np.abs(W).sum(axis=0)))
    R = np.zeros_like(W)
    if found:
        R[:, :found] = W[:, :found] @ np.linalg.inv(P[:, :found].T @ W[:, :found])
    return R


class MPLS(TransformerMixin, BaseEstimator):
    """Autoscaling + PLS-DA to ``n_components`` scores (the paper: 4)."""

    def __init__(self, n_components=4):
        self.n_components = n_components

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.required = True
        return tags

    def fit(self, X, y):
        X, y = validate_data(self, X, y, dtype=[np.float64, np.float32], reset=True)
        self.classes_ = unique_labels(y)
        n = len(X)
        mean = X.mean(axis=0)
        std = X.std(axis=0, ddof=1) if n > 1 else np.zeros(X.shape[1])
        top = std.max(initial=0.0)
        self.keep_ = np.flatnonzero(std > 1e-12 * top) if top > 0 else np.arange(0)
        self.mean_ = mean[self.keep_]
        self.scale_ = std[self.keep_]
        Y = (y[:, None] == self.classes_[None, :]).astype(float)
        a = max(1, min(self.n_components, n - 1, max(len(self.keep_), 1)))
        self.rotations_ = None
        if len(self.keep_) and n > 1:
            Z = self._scaled(X)
            self.center_ = Z.mean(axis=0)
            self.rotations_ = pls2(Z - self.center_, Y - Y.mean(axis=0), a)
        self.n_scores_ = a
        return self

    def _scaled(self, X) -> np.ndarray:
        return (X[:, self.keep_] - self.mean_) / self.scale_

    def transform(self, X):
        check_is_fitted(self, "keep_")
        X = validate_data(self, X, dtype=[np.float64, np.float32], reset=False)
        if self.rotations_ is None:
            return np.zeros((len(X), self.n_scores_))
        return (self._scaled(X) - self.center_) @ self.rotations_
