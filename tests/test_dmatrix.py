"""The learned D-matrix: a fault whose symptoms differ from one drive cycle to another is
recognised on both with a row for each cycle, while one majority row leaves the patterns of
the other cycle nearer the nominal row."""

import numpy as np

from diagnosis.dmatrix import DMatrixClassifier
from diagnosis.features import REFERENCE, RESIDUALS, cycles, rows

K = 2000  # samples: 200 s, four epochs


def patterns(rng, ref, biased, n):
    """``n`` noisy patterns on reference ``ref`` (signals x samples), the signals of
    ``biased`` reading 30 % high."""
    r = rng.normal(0.0, 0.08, (n, *ref.shape)) * np.abs(ref)
    r[:, biased] += 0.3 * ref[biased]
    return rows({RESIDUALS: r, REFERENCE: np.repeat(ref[None], n, axis=0)}, LAYOUT)


LAYOUT = ((RESIDUALS, 3, K), (REFERENCE, 3, K))


def test_a_row_for_each_drive_cycle_recognises_a_fault_on_both():
    rng = np.random.default_rng(0)
    t = np.arange(K) * 0.1
    town = np.stack([10 + 5 * np.sin(t / 7), 20 + 0 * t, 5 + t / 50])
    road = town[::-1] * 1.5
    x = np.vstack(
        [
            patterns(rng, town, [], 8),
            patterns(rng, road, [], 8),
            patterns(rng, town, [0, 1, 2], 5),  # on the town cycle the fault shows everywhere
            patterns(rng, road, [1], 3),  # on the road, in one signal
        ]
    )
    y = np.repeat([0, 0, 1, 1], [8, 8, 5, 3])
    c = cycles(x, LAYOUT)  # two cycles, told apart by their reference
    assert c[0] != c[8] and (c == np.repeat([c[0], c[8], c[0], c[8]], [8, 8, 5, 3])).all()
    test = np.vstack([patterns(rng, town, [0, 1, 2], 4), patterns(rng, road, [1], 4)])
    one = DMatrixClassifier(LAYOUT).fit(x, y)
    each = DMatrixClassifier(LAYOUT, modes=True).fit(x, y)
    assert one.D_.shape[0] == 2 and each.D_.shape[0] == 4
    assert list(one.predict(test)) == [1] * 4 + [0] * 4  # the road's patterns: "nominal"
    assert list(each.predict(test)) == [1] * 8
    nominal = np.vstack([patterns(rng, town, [], 4), patterns(rng, road, [], 4)])
    assert not each.predict(nominal).any()
