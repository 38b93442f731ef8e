"""scikit-learn's own estimator checks on every estimator of the diagnosis methods."""

from sklearn.utils.estimator_checks import parametrize_with_checks

from diagnosis.coupling import Coupling
from diagnosis.dmatrix import DMatrixClassifier
from diagnosis.dmfd import DMFDClassifier
from diagnosis.features import Select, Wavelet, Windowed
from diagnosis.mpls import MPLS
from diagnosis.outcomes import Signature

ESTIMATORS = [
    Coupling(),
    Windowed(),
    MPLS(n_components=2),
    Select(),
    Wavelet(level=2),
    Signature(),
    DMatrixClassifier(),
    DMatrixClassifier(modes=True),
    DMatrixClassifier(metric="euclidean", soft=True),
    DMFDClassifier(subgradient_steps=20),
    DMFDClassifier(
        subgradient_steps=20,
        coupling=True,
        signed=True,
        resolve=None,
        hold=False,
        decision="longest",
    ),
]


@parametrize_with_checks(ESTIMATORS)
def test_scikit_learn_compatible(estimator, check):
    check(estimator)
