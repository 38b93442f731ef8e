"""What the methods compute of the same read-only rows is computed once, and is what they
would have computed afresh."""

import gc

import numpy as np

from diagnosis import memo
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
    copy = memo.frozen(rows()[1:])  # frozen makes a view a copy that owns its data
    assert copy.base is None and statistics(copy, None, 50.0)[0] is statistics(copy, None, 50.0)[0]


def test_a_transform_is_shared_by_instances_of_the_same_parameters_only():
    x = memo.frozen(rows())
    a = Windowed(seconds=10.0).fit(x).transform(x)
    assert Windowed(seconds=10.0).fit(x).transform(x) is a
    other = Windowed(seconds=5.0).fit(x).transform(x)
    assert other is not a and other.shape != a.shape
    assert Windowed(seconds=10.0).fit(rows()).transform(rows()).tobytes() == a.tobytes()


def test_what_was_kept_goes_with_its_rows():
    x = memo.frozen(rows())
    statistics(x, None, 50.0)
    key = id(x)
    assert key in memo._KEPT
    del x
    gc.collect()
    assert key not in memo._KEPT
