"""A diagnosis method of your own for ``rbs diagnose --methods own_estimator.py:centroids``:
a function of the data set's layout (what each block of a pattern row holds) that returns
a scikit-learn estimator over pattern rows. Here: the residuals and the bus counts
averaged over 10 s windows (the testbed's `Windowed`), scaled, and the nearest class mean."""

from sklearn.neighbors import NearestCentroid
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from diagnosis.features import Windowed


def centroids(layout):
    return make_pipeline(Windowed(layout=layout), StandardScaler(), NearestCentroid())
