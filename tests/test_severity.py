"""The severity estimate: fitted at one severity, it reads a sensor bias of another size, from
the detection on, and says nothing for nominal or a fault it has no
severity of."""

import numpy as np
import pytest
from test_outcomes import NAMES, patterns

from cosim.measurement import noise_copy
from diagnosis.severity import SeverityEstimator
from scenarios.nominal import reference
from scenarios.scenario import load_scenario


def test_fitted_at_one_severity_it_reads_half_and_twice_that():
    ref = reference(load_scenario("profile2").replace(duration=300.0))
    rng = np.random.default_rng(5)
    signals = {3: NAMES.index("Battery_Temperature"), 6: NAMES.index("Motor1_Speed")}

    def faulty(label, delta, onset, n=6):
        r = np.stack([noise_copy(ref, rng) - ref for _ in range(n)])
        if delta:
            k = round(onset / 0.1)
            r[:, k:, signals[label]] += delta * ref[k:, signals[label]]
        return r

    train = [faulty(0, 0, 0, 20), faulty(3, 0.1, 50), faulty(6, 0.1, 50), faulty(9, 0, 0)]
    x, layout = patterns(ref, np.concatenate(train))
    y = np.repeat([0, 3, 6, 9], [20, 6, 6, 6])
    severity = np.where(np.isin(y, (3, 6)), 0.1, np.nan)
    model = SeverityEstimator(layout).fit(x, y, severity)
    assert model.key_ == {3: signals[3], 6: signals[6]}  # each sensor's own bias
    for delta in (0.05, 0.2):
        for label in (3, 6):
            xt, _ = patterns(ref, faulty(label, delta, 50))
            est = model.predict(xt, np.full(len(xt), label))
            # most read it; a test's false alarm before the onset dilutes some (documented)
            assert np.median(est) == pytest.approx(delta, rel=0.15), (label, delta, est)
            assert (est > 0.4 * delta).all() and (est < 1.3 * delta).all(), (label, delta, est)
    xt, _ = patterns(ref, faulty(0, 0, 0, 2))
    assert np.isnan(model.predict(xt, [0, 9])).all()  # nominal, and a fault without severity
