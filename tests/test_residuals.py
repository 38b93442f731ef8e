"""The residual test of eq. (26): its window sums, its noise copies, thresholds learned from
nominal data that stay silent on nominal data and catch a sensor bias, and the online monitor
raising exactly the alarms the offline test finds in the same run."""

import numpy as np
import pytest
from support import vehicle_db

from cosim.measurement import noise_copy
from diagnosis import residuals as R
from diagnosis.online.residual_node import ResidualMonitor
from scenarios.nominal import reference, residual_thresholds
from scenarios.run import run
from scenarios.scenario import load_scenario
from studies.scoring import residual_alarms

DB = vehicle_db()
NAMES = [name for _, name, _ in DB.monitored_signals()]


def test_window_sums_are_the_sums_of_the_last_51_samples():
    rng = np.random.default_rng(0)
    z2 = rng.random((300, 3))
    s = R.window_sums(z2)
    for k in (0, 10, 50, 51, 52, 299):
        assert s[k] == pytest.approx(z2[max(0, k - 50) : k + 1].sum(axis=0))


def test_noise_copies_have_the_papers_snr():
    x = np.linspace(-50, 300, 200_000)[:, None]
    noisy = noise_copy(x, np.random.default_rng(1))
    snr = 10 * np.log10(np.sum(x**2) / np.sum((noisy - x) ** 2))
    assert snr == pytest.approx(22.2, abs=0.05)


@pytest.fixture(scope="module")
def short():
    return load_scenario("profile2").replace(duration=80.0)


def test_nominal_noise_copies_pass_and_a_bias_fails(short):
    ref = reference(short)
    th = residual_thresholds(short)
    rng = np.random.default_rng(12345)  # other seeds than those the thresholds came from
    for _ in range(5):
        s = R.statistic(noise_copy(ref, rng) - ref, ref)
        assert (R.first_exceedance(s, th) < 0).all()
    biased = ref.copy()
    j = NAMES.index("Vehicle_Speed")
    biased[400:, j] *= 1.1  # a 10 % sensor bias from 40 s
    s = R.statistic(noise_copy(biased, rng) - ref, ref)
    first = R.first_exceedance(s, th)
    assert 400 <= first[j] <= 600, first[j]  # within 20 s
    assert (np.delete(first, j) < 0).all()


def test_the_online_monitor_raises_what_the_offline_test_finds(short):
    ref, th = reference(short), residual_thresholds(short)
    scenario = short.replace(faults=["F7:onset=30"], noise=False, duration=60.0)
    monitor = ResidualMonitor(DB, ref, th)
    result = run(scenario, observers=[monitor])
    offline = residual_alarms(
        R.statistic(result.signals - ref[: len(result.signals)], ref), th, 0.1, NAMES
    )
    online = [(a.time, a.test, a.message) for a in monitor.alarms]
    assert online == offline and online
    assert all(t >= 30 for t, _, _ in online)
