"""The acceleration coupling statistic: about N(0, 1) on nominal noise whatever the drive
cycle, proportional to a residual that moves with the acceleration, and positive on the motor
torque demand of a run whose wheels are heavier than built (F8); the tests made of it."""

import numpy as np
import pytest
from support import vehicle_db

from cosim.measurement import noise_copy
from diagnosis import outcomes
from diagnosis.features import ACCELERATION, REFERENCE, RESIDUALS, acceleration, rows
from diagnosis.outcomes import Coupling, coupling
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
    assert np.abs(outcomes.coupling_given_bias(biased, layout)).max() < 4  # given it: nothing
    moving = row(noise + 0.5 * a[:, None] * np.array([1.0, 1.0]))  # what ref does not explain
    assert np.abs(outcomes.coupling_given_bias(moving, layout)).min() > 6
    by_epoch = outcomes.coupling_given_bias(moving, layout, epoch=100.0)
    assert by_epoch.shape == (1, 2, 3) and by_epoch[0, 1, -1] == pytest.approx(
        outcomes.coupling_given_bias(moving, layout)[0, 1], rel=1e-6
    )
