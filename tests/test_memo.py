"""What the methods compute of the same read-only rows is computed once, and is what they
would have computed afresh."""

import gc

import numpy as np
import pytest

from diagnosis import byref, memo
from diagnosis.features import Windowed
from diagnosis.outcomes import statistics


def rows(seed=0):
    return np.random.default_rng(seed).normal(size=(6, 3000)).astype(np.float32)


def test_frozen_rows_are_computed_once_and_the_same_as_afresh():
    x = memo.frozen(rows())
    first, kinds = statistics(x, None, 50.0)
    again, kinds_again = statistics(x, None, 50.0)
    assert again is first and not first.flags.writeable  # kept, and nobody can change it
    kinds_again.append("extra")  # the kinds are a fresh list each time: a caller may extend it
    assert statistics(x, None, 50.0)[1] == kinds
    afresh, _ = statistics(rows(), None, 50.0)
    assert afresh.tobytes() == first.tobytes()
    assert statistics(x, None, 20.0)[0] is not first  # other arguments: another result


def test_rows_that_may_change_are_never_remembered():
    x = rows()
    assert statistics(x, None, 50.0)[0] is not statistics(x, None, 50.0)[0]
    view = memo.frozen(rows())[1:]  # read-only, but a view: computed afresh
    assert statistics(view, None, 50.0)[0] is not statistics(view, None, 50.0)[0]
    copy = memo.frozen(rows()[1:])  # frozen makes a view a copy of its own
    assert np.shares_memory(copy, copy.base) and not np.shares_memory(copy, view)
    assert statistics(copy, None, 50.0)[0] is statistics(copy, None, 50.0)[0]


def test_a_transform_is_shared_by_instances_of_the_same_parameters_only():
    x = memo.frozen(rows())
    a = Windowed(seconds=10.0).fit(x).transform(x)
    assert Windowed(seconds=10.0).fit(x).transform(x) is a
    other = Windowed(seconds=5.0).fit(x).transform(x)
    assert other is not a and other.shape != a.shape
    assert Windowed(seconds=10.0).fit(rows()).transform(rows()).tobytes() == a.tobytes()


def test_rows_frozen_cannot_be_made_writable_again_and_their_data_are_watched():
    x = memo.frozen(rows())
    kept = statistics(x, None, 50.0)[0]
    for sealed in (x, kept):
        with pytest.raises(ValueError):
            sealed.flags.writeable = True
    x.base.flags.writeable = True  # the data themselves, on purpose: nothing kept holds
    x.base[0, :100] += 1.0
    again = statistics(x, None, 50.0)[0]
    assert again is not kept and again.tobytes() == statistics(x.copy(), None, 50.0)[0].tobytes()


def test_what_was_kept_goes_with_its_rows():
    x = memo.frozen(rows())
    statistics(x, None, 50.0)
    key = id(x)
    assert key in memo._KEPT
    del x
    gc.collect()
    assert key not in memo._KEPT


def test_patterns_are_grouped_by_their_blocks_bit_for_bit():
    rng = np.random.default_rng(1)
    cycles = rng.normal(size=(3, 2, 500)).astype(np.float32)
    ref = cycles[[0, 1, 0, 2, 1, 0]].copy()
    ref[5, 1, 7] = -0.0 if ref[5, 1, 7] == 0 else ref[5, 1, 7] + 1e-3  # one value off
    same_keys = ref[[0]].copy()
    same_keys[0, 0, 1] += 1.0  # off where the sampled keys do not look
    blocks = np.concatenate([ref, same_keys])
    first, inverse = byref.groups(blocks)
    g = list(inverse)  # 0 and 2 and 1 and 4 together; 3, and the two that differ, alone
    assert g[0] == g[2] and g[1] == g[4] and len({g[0], g[1], g[3], g[5], g[6]}) == 5
    assert len(first) == 5
    assert all(np.array_equal(blocks[i], blocks[first[g]]) for i, g in enumerate(inverse))
    zeros = np.zeros((2, 1, 8), np.float32)
    zeros[1, 0, 3] = -0.0  # equal values, other bits: not the same pattern
    assert len(byref.groups(zeros)[0]) == 2
    spans = dict(byref.members(np.array([0, 0, 1, 0])))
    assert spans[1] == slice(2, 3) and list(spans[0]) == [0, 1, 3]
