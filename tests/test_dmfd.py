"""DMFD inference against brute force on small instances: the objective is the noisy-OR
factorial HMM's log posterior, the dual bounds it from above, and the solution is (nearly
always) the exact most probable explanation."""

import itertools

import numpy as np
import pytest

from diagnosis.dmfd import DMFDClassifier, learn_signatures
from diagnosis.fhmm import Model, needed, primal, solve


def instance(rng, m=3, n=5, e=4):
    D = rng.random((m, n)) < 0.5
    D[np.arange(m), rng.integers(0, n, m)] = True  # every fault shows on some test
    Pd = rng.uniform(0.6, 0.95, (m, n))
    Pf = rng.uniform(0.01, 0.1, (m, n))
    model = Model.build(D, Pd, Pf, np.full(m, 0.2), np.full(m, 0.05), np.full(m, 0.1))
    truth = np.zeros((m, e), dtype=np.int8)
    truth[rng.integers(m), rng.integers(e) :] = 1
    p_pass = np.prod(
        np.where(
            D[:, :, None], np.where(truth[:, None, :], 1 - Pd[:, :, None], 1 - Pf[:, :, None]), 1.0
        ),
        axis=0,
    )
    obs = (rng.random((n, e)) > p_pass).astype(np.int8)
    return model, obs, (D, Pd, Pf)


def with_missing(rng, share: float, active: float):
    """An `instance` with a ``share`` of its outcomes missing, and random trajectories."""
    model, obs, params = instance(rng)
    obs[rng.random(obs.shape) < share] = -1
    return model, obs, params, (rng.random((3, 4)) < active).astype(np.int8)


def log_posterior(x, obs, D, Pd, Pf, pa=0.2, pv=0.05, pi=0.1):
    """ln P(X) + ln P(O | X) written out directly from the model's definition."""
    total = 0.0
    for row in x:
        total += np.log(pi if row[0] else 1 - pi)
        for a, b in itertools.pairwise(row):
            total += np.log({(0, 0): 1 - pa, (0, 1): pa, (1, 0): pv, (1, 1): 1 - pv}[(a, b)])
    for j, k in np.ndindex(obs.shape):
        if obs[j, k] < 0:
            continue  # missing: no evidence either way
        p0 = np.prod(
            [(1 - Pd[i, j]) if x[i, k] else (1 - Pf[i, j]) for i in range(len(x)) if D[i, j]]
        )
        total += np.log(p0 if obs[j, k] == 0 else 1 - p0)
    return total


def best(model, obs):
    m, e = model.A.shape[0], obs.shape[1]
    found = -np.inf
    for bits in itertools.product((0, 1), repeat=m * e):
        found = max(found, primal(model, obs, np.array(bits, dtype=np.int8).reshape(m, e)))
    return found


def test_the_objective_is_the_models_log_posterior():
    rng = np.random.default_rng(3)
    for _ in range(5):
        model, obs, (D, Pd, Pf) = instance(rng)
        x = (rng.random((3, 4)) < 0.4).astype(np.int8)
        assert primal(model, obs, x) == pytest.approx(log_posterior(x, obs, D, Pd, Pf))


def test_a_missing_outcome_weighs_nothing_and_the_solution_stays_exact():
    rng = np.random.default_rng(4)
    for _ in range(5):
        model, obs, (D, Pd, Pf), x = with_missing(rng, 0.3, 0.4)
        assert primal(model, obs, x) == pytest.approx(log_posterior(x, obs, D, Pd, Pf))
        sol = solve(model, obs)
        assert sol.primal == pytest.approx(best(model, obs), abs=1e-9)


def test_weak_duality_and_exact_solutions_on_small_instances():
    rng = np.random.default_rng(11)
    exact = 0
    for _ in range(30):
        model, obs, _ = instance(rng)
        optimum = best(model, obs)
        sol = solve(model, obs)
        assert sol.primal <= optimum + 1e-9
        assert sol.dual >= optimum - 1e-9
        assert primal(model, obs, sol.x) == pytest.approx(sol.primal)
        exact += sol.primal >= optimum - 1e-9
    assert exact >= 27, exact


def test_two_faults_at_once_are_both_found():
    # tests 0-2 see fault 0, tests 3-5 fault 1, test 6 both; perfect-ish tests
    D = np.zeros((3, 7), bool)
    D[0, [0, 1, 2, 6]] = D[1, [3, 4, 5, 6]] = D[2, [0, 3]] = True
    model = Model.build(
        D,
        np.full(D.shape, 0.9),
        np.full(D.shape, 0.01),
        np.full(3, 0.1),
        np.full(3, 0.01),
        np.full(3, 0.01),
    )
    obs = np.zeros((7, 8), np.int8)
    obs[[0, 1, 2, 6], 2:] = 1  # fault 0 from epoch 2
    obs[[3, 4, 5], 5:] = 1  # fault 1 from epoch 5
    x = solve(model, obs).x
    assert x[0].tolist() == [0, 0, 1, 1, 1, 1, 1, 1]
    assert x[1].tolist() == [0, 0, 0, 0, 0, 1, 1, 1]
    assert not x[2].any()


def test_what_a_fault_adds_is_the_log_posterior_less_that_without_it():
    rng = np.random.default_rng(5)
    for _ in range(5):
        model, obs, (D, Pd, Pf), x = with_missing(rng, 0.2, 0.5)
        x[0] = 0  # one fault absent throughout adds nothing
        got = needed(model, obs[None], x[None])[0]
        for i in range(3):
            without = x.copy()
            without[i] = 0
            expected = log_posterior(x, obs, D, Pd, Pf) - log_posterior(without, obs, D, Pd, Pf)
            assert got[i] == pytest.approx(expected, abs=1e-9)


def fitted(decision: str) -> DMFDClassifier:
    """A DMFD classifier as fitting leaves it, on a model written out: fault 1 fails tests 0-2
    surely, fault 2 fails test 3 now and then."""
    D = np.zeros((2, 4), bool)
    D[0, [0, 1, 2]] = D[1, 3] = True
    Pd = np.where(D, 0.95, 0.5)
    Pd[1, 3] = 0.5
    clf = DMFDClassifier(decision=decision)
    clf.D_, clf.faults_, clf.classes_, clf.nominal_ = D, np.array([1, 2]), np.array([0, 1, 2]), 0
    clf.model_ = Model.build(
        D, Pd, np.full(D.shape, 0.01), np.full(2, 0.1), np.full(2, 0.01), np.full(2, 0.01)
    )
    return clf


def test_dmfd_names_the_fault_its_solution_needs_most_not_the_one_active_longest():
    obs = np.zeros((3, 4, 8), np.int8)
    obs[0, 3, :] = 1  # fault 2's weak test from the start: it is active the longest
    obs[0, :3, 4:] = 1  # fault 1's three sure tests from epoch 4: it is needed more
    obs[1, 3, :] = 1  # fault 2 alone
    x = np.stack([s.x for s in [solve(fitted("needed").model_, o) for o in obs]])
    assert x[0, :, 0].tolist() == [0, 1] and x[0, 0, 4:].all()
    added = needed(fitted("needed").model_, obs, x)
    assert added[0, 0] > added[0, 1] > 0
    assert fitted("needed").decide(obs).tolist() == [1, 2, 0]
    assert fitted("longest").decide(obs).tolist() == [2, 2, 0]
    assert fitted("needed").decide(obs[:0]).tolist() == []
    with pytest.raises(ValueError, match="decision"):
        fitted("most").decide(obs)


def test_a_model_saved_before_the_decision_existed_still_names_the_fault_active_longest():
    obs = np.zeros((1, 4, 8), np.int8)
    obs[0, 3, :] = 1
    obs[0, :3, 4:] = 1
    state = fitted("needed").__getstate__()
    del state["decision"]  # as a model pickled by the release before it
    old = DMFDClassifier.__new__(DMFDClassifier)
    old.__setstate__(state)
    assert old.decision == "longest" and old.decide(obs).tolist() == [2]
    new = DMFDClassifier.__new__(DMFDClassifier)
    new.__setstate__(fitted("needed").__getstate__())
    assert new.decision == "needed" and new.decide(obs).tolist() == [1]


def test_a_test_a_fault_fails_on_one_drive_cycle_joins_its_signature_with_any_cycle():
    """Fault 1 fails test 0 on the one pattern of cycle 0 and never on its nine of cycle 1;
    test 1 it fails everywhere (its detection). Pooled, test 0 is too rare to be fault 1's;
    by cycle, it is, with Pd still pooled."""
    o = np.zeros((20, 2, 4), np.int8)
    y = np.array([0] * 10 + [1] * 10)
    cycles = np.array([0] * 5 + [1] * 5 + [0] + [1] * 9)
    o[10:, 1] = 1
    o[10, 0] = 1
    F, Pd, D = learn_signatures(o, y, np.array([1]), 0, 0.1)
    assert D.tolist() == [[False, True]] and F[0] == pytest.approx(1 / 42)
    F2, Pd2, D2 = learn_signatures(o, y, np.array([1]), 0, 0.1, cycles)
    assert D2.tolist() == [[True, True]]
    assert np.array_equal(Pd2, Pd) and np.array_equal(F2, F)
    assert Pd[0, 0] == pytest.approx(5 / 42)
    with pytest.raises(ValueError, match="signature"):
        DMFDClassifier(signature="any").fit(np.zeros((4, 3)), [0, 0, 1, 1])
    # any-cycle is the default; a model pickled before the option existed stays pooled
    assert DMFDClassifier().signature == "any-cycle"
    state = DMFDClassifier().__getstate__()
    del state["signature"], state["bias"]
    old = DMFDClassifier.__new__(DMFDClassifier)
    old.__setstate__(state)
    assert old.signature == "pooled" and old.bias == "relative"
