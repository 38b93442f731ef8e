"""The acceleration coupling statistic: about N(0, 1) on nominal noise whatever the drive
cycle, proportional to a residual that moves with the acceleration, and positive on the motor
torque demand of a run whose wheels are heavier than built (F8); the tests made of it."""

import numpy as np
import pytest
from support import vehicle_db

from cosim.measurement import noise_copy
from diagnosis import outcomes
from diagnosis.coupling import Coupling, coupling, coupling_given_bias
from diagnosis.features import ACCELERATION, REFERENCE, RESIDUALS, acceleration, rows
from scenarios.nominal import reference
from scenarios.run import run
from scenarios.scenario import load_scenario

NAMES = [name for _, name, _ in vehicle_db().monitored_signals()]


def patterns(ref: np.ndarray, residuals: np.ndarray) -> tuple[np.ndarray, tuple]:
    """Pattern rows of residuals (patterns, samples, signals) on one reference."""
    n, k, j = residuals.shape
    layout = ((RESIDUALS, j, k), (REFERENCE, j, k), (ACCELERATION, 1, k))
    parts = {
        RESIDUALS: residuals.transpose(0, 2, 1),
        REFERENCE: np.repeat(ref.T[None], n, axis=0),
        ACCELERATION: np.repeat(acceleration(ref, NAMES)[None, None], n, axis=0),
    }
    return rows(parts, layout), layout


@pytest.fixture(scope="module")
def short():
    return load_scenario("profile2").replace(duration=200.0)


def test_nominal_noise_has_a_unit_scale_coupling_and_a_moving_residual_a_large_one(short):
    ref = reference(short)
    rng = np.random.default_rng(3)
    noise = np.stack([noise_copy(ref, rng) - ref for _ in range(60)])
    z = coupling(*patterns(ref, noise))
    assert np.abs(z.mean(axis=0)).max() < 0.5
    sd = z.std(axis=0)  # below 1 where the noise floor is above the noise (signals near 0)
    assert np.median(sd) > 0.2 and sd.max() <= 1.2
    # a residual that follows the acceleration: z grows with the coupling, with its sign
    a = acceleration(ref, NAMES)
    j = NAMES.index("Motor2_Torque_Demand")
    moved = []
    for beta in (-2.0, 2.0, 4.0):
        r = noise[:10].copy()
        r[:, :, j] += beta * a[None, :]
        moved.append(coupling(*patterns(ref, r))[:, j].mean())
    assert moved[0] < -3 and 3 < moved[1] < moved[2]
    assert moved[2] == pytest.approx(2 * moved[1], rel=0.15)
    # the statistic is a z: the units of the acceleration do not matter
    x, layout = patterns(ref, noise[:5])
    scaled = x.copy()
    scaled[:, -len(a) :] *= 1000.0
    assert coupling(scaled, layout) == pytest.approx(coupling(x, layout), rel=1e-4, abs=1e-6)
    assert np.allclose(Coupling(layout).fit(x).transform(x), np.arcsinh(coupling(x, layout)))


def test_heavier_wheels_couple_the_motor_torque_demand_to_the_acceleration(short):
    ref = reference(short)
    heavy = run(short.replace(faults=["F8:severity=1.0"], noise=False)).signals
    rng = np.random.default_rng(4)
    z_f8 = coupling(*patterns(ref, np.stack([noise_copy(heavy, rng) - ref for _ in range(4)])))
    z_nom = coupling(*patterns(ref, np.stack([noise_copy(ref, rng) - ref for _ in range(4)])))
    j = NAMES.index("Motor2_Torque_Demand")
    assert z_f8[:, j].min() > 3 > np.abs(z_nom[:, j]).max(), (z_f8[:, j], z_nom[:, j])


def test_the_coupling_tests_learn_from_nominal_and_fail_as_the_evidence_grows(short):
    ref = reference(short)
    rng = np.random.default_rng(5)
    nominal = np.stack([noise_copy(ref, rng) - ref for _ in range(30)])
    a = acceleration(ref, NAMES)
    j = NAMES.index("Motor2_Torque_Demand")
    heavy = np.stack([noise_copy(ref, rng) - ref for _ in range(6)])
    heavy[:, :, j] += 1.5 * a[None, :]  # about what doubled wheel inertia adds to this demand
    x_nom, layout = patterns(ref, nominal)
    x_heavy, _ = patterns(ref, heavy)
    plain = outcomes.TestBank(layout).fit(x_nom, np.zeros(len(x_nom)))
    bank = outcomes.TestBank(layout, coupling=True).fit(x_nom, np.zeros(len(x_nom)))
    n_plain = plain.outcomes(x_nom).shape[1]
    o_nom, o_heavy = bank.outcomes(x_nom), bank.outcomes(x_heavy)
    assert o_nom.shape[1] == n_plain + 2 * len(NAMES)  # high and low for every signal
    assert not o_nom.any()  # thresholds above every nominal statistic
    high = o_heavy[:, n_plain + 2 * j]  # the motor-2 demand's coupling too high, by epoch
    assert high[:, -1].all() and (high.sum(axis=0)[:-1] <= high.sum(axis=0)[1:]).all()
    others = np.delete(o_heavy[:, n_plain:], 2 * j, axis=1)  # a threshold of 30 patterns:
    assert others.mean() < 0.01  # a chance false alarm, not more
    z = coupling(x_heavy, layout, epoch=50.0)
    # the last epoch ends one sample (of 2001) before the run: about the whole-run statistic
    assert z[:, :, -1] == pytest.approx(coupling(x_heavy, layout), abs=0.05)


def test_given_its_bias_a_sensor_bias_couples_to_nothing_and_a_moving_residual_still_does():
    rng = np.random.default_rng(5)
    k = 3000
    a = np.sin(np.arange(k) / 40.0)  # an acceleration
    ref = np.stack([50 + 40 * a, 20 + 5 * np.cos(np.arange(k) / 7.0)], axis=1)  # one moves with a
    layout = ((RESIDUALS, 2, k), (REFERENCE, 2, k), (ACCELERATION, 1, k))

    def row(residual):
        parts = {RESIDUALS: residual.T[None], REFERENCE: ref.T[None], ACCELERATION: a[None, None]}
        return rows(parts, layout)

    noise = noise_copy(ref, rng) - ref
    biased = row(noise + 0.1 * ref)  # a 10 % sensor bias on both
    assert abs(coupling(biased, layout)[0, 0]) > 10  # plain: the bias moves with a
    assert np.abs(coupling_given_bias(biased, layout)).max() < 4  # given it: nothing
    moving = row(noise + 0.5 * a[:, None] * np.array([1.0, 1.0]))  # what ref does not explain
    assert np.abs(coupling_given_bias(moving, layout)).min() > 6
    by_epoch = coupling_given_bias(moving, layout, epoch=100.0)
    assert by_epoch.shape == (1, 2, 3) and by_epoch[0, 1, -1] == pytest.approx(
        coupling_given_bias(moving, layout)[0, 1], rel=1e-6
    )


def _bank_rows(k=2000, seed=5):
    """Two signals on one reference: the first moves with the acceleration, the second is
    zero (an engine that is off) for the first half of the run."""
    rng = np.random.default_rng(seed)
    a = np.sin(np.arange(k) / 40.0)
    second = np.where(np.arange(k) < k // 2, 0.0, 20 + 5 * np.cos(np.arange(k) / 7.0))
    ref = np.stack([50 + 40 * a, second], axis=1)
    layout = ((RESIDUALS, 2, k), (REFERENCE, 2, k), (ACCELERATION, 1, k))

    def row(residual):
        parts = {RESIDUALS: residual.T[None], REFERENCE: ref.T[None], ACCELERATION: a[None, None]}
        return rows(parts, layout)

    return ref, a, layout, row, rng


def test_an_unsigned_coupling_test_fails_on_either_sign_and_a_signed_one_on_its_own_side():
    ref, a, layout, row, rng = _bank_rows()
    nominal = np.vstack([row(noise_copy(ref, rng) - ref) for _ in range(20)])
    y = np.zeros(len(nominal))
    kw = dict(epoch=50.0, coupling="given-bias")
    signed = outcomes.TestBank(layout, **kw).fit(nominal, y)
    size = outcomes.TestBank(layout, signed=False, **kw).fit(nominal, y)
    n_plain = outcomes.TestBank(layout, epoch=50.0).fit(nominal, y).outcomes(nominal).shape[1]
    for sign in (1.0, -1.0):
        x = row(noise_copy(ref, rng) - ref + sign * 0.5 * a[:, None])
        o_signed, o_size = signed.outcomes(x)[0, n_plain:], size.outcomes(x)[0, n_plain:]
        assert o_size.shape[0] == 2 and o_signed.shape[0] == 4  # |z| high; z high, z low
        assert o_size[:, -1].all()  # either sign fails the size test of both signals
        side = 0 if sign > 0 else 1
        assert o_signed[side::2, -1].all() and not o_signed[1 - side :: 2].any()
    assert not size.outcomes(nominal).any() and not signed.outcomes(nominal).any()


def test_a_bias_test_is_missing_where_its_signal_is_zero_and_seen_where_it_is_not():
    ref, a, layout, row, rng = _bank_rows()
    nominal = np.vstack([row(noise_copy(ref, rng) - ref) for _ in range(20)])
    bank = outcomes.TestBank(layout, epoch=50.0, resolve=1.0).fit(nominal, np.zeros(20))
    biased = row(noise_copy(ref, rng) - ref + 0.2 * ref)  # both sensors read 20 % high
    o = bank.outcomes(biased)[0]
    blind = outcomes.bias_unresolved(biased, layout, 50.0, 0.05)[0]
    assert blind.shape == (2, 4) and not blind[0].any()
    assert blind[1, :2].all() and not blind[1, 2:].any()  # the second is off, then on
    assert (o[2:4, :2] == -1).all()  # its two bias tests are missing while it is off
    assert o[0, :].all() and o[2, 2:].all()  # and fail, "too high", where it shows
    plain = outcomes.TestBank(layout, epoch=50.0).fit(nominal, np.zeros(20)).outcomes(biased)[0]
    assert (plain[2:4, :2] == 0).all()  # without resolve: passed, as if the sensor were fine
    assert (o >= 0).sum() == (plain >= 0).sum() - 4


def test_a_held_counter_test_stays_failed_after_the_epoch_it_failed_in():
    k, m = 1000, 1
    layout = ((RESIDUALS, 1, k), (outcomes.RATES, m, 100), (outcomes.COUNTERS, m, 100))
    rates = np.full((3, m, 100), 10.0)
    counters = np.zeros((3, m, 100))
    x_nom = np.hstack([np.zeros((3, k)), rates.reshape(3, -1), counters.reshape(3, -1)])
    counters[:, 0, 42] = 1  # one alarm, at an onset in the fifth of ten epochs
    x = np.hstack([np.zeros((3, k)), rates.reshape(3, -1), counters.reshape(3, -1)])
    for hold, expected in ((False, [0, 0, 0, 0, 1, 0, 0, 0, 0, 0]), (True, [0] * 4 + [1] * 6)):
        bank = outcomes.TestBank(layout, epoch=10.0, hold=hold).fit(x_nom, np.zeros(3))
        o = bank.outcomes(x)
        assert o[:, bank.events_].tolist() == [[expected]] * 3


def test_a_standardised_bias_test_reads_the_bias_in_units_of_its_noise_error():
    ref, a, layout, row, rng = _bank_rows()
    nominal = np.vstack([row(noise_copy(ref, rng) - ref) for _ in range(20)])
    relative = outcomes.TestBank(layout, epoch=50.0).fit(nominal, np.zeros(20))
    scaled = outcomes.TestBank(layout, epoch=50.0, bias="standardised").fit(nominal, np.zeros(20))
    biased = row(noise_copy(ref, rng) - ref + 0.02 * ref)  # both sensors read 2 % high
    b, z = relative.statistics(biased)[0][0, :2], scaled.statistics(biased)[0][0, :2]
    power, spread = outcomes.bias_spread(biased, layout, 50.0)
    seen = spread[0] > 0
    assert z[seen] == pytest.approx(b[seen] * power[0][seen] / spread[0][seen])
    assert (z[~seen] == 0).all()  # the second signal while it is zero: nothing to see
    # on nominal noise about N(0, 1) on every epoch, whatever the signal's power there
    z_nom = scaled.statistics(nominal)[0][:, :2][np.broadcast_to(seen, (20, 2, 4))]
    assert np.abs(z_nom).max() < 5 and 0.5 < z_nom.std() < 1.5
    # the rest of the statistics are the relative bank's, bit for bit
    assert (scaled.statistics(biased)[0][:, 2:] == relative.statistics(biased)[0][:, 2:]).all()
    with pytest.raises(ValueError, match="bias must be"):
        outcomes.TestBank(layout, bias="z").fit(nominal, np.zeros(20))
