"""What the methods compute of the same pattern rows, computed once while the rows live.

In a fold of 5x2cv every method takes the same training half and the same test half, and
several compute the same things of them: the test statistics of the D-matrix methods, DMFD
and the signatures; the windowed residuals of the three MPLS methods; the wavelet details of
two. A function of pattern rows alone (no fitted state) is `remembered`: called again with the
same rows and arguments, it returns what it returned the first time.

Only rows that cannot change are remembered: the read-only rows `frozen` makes, a view
that cannot be made writable again of read-only data of its own. Their results are kept,
sealed the same way, until the rows are freed, and are then dropped with them; any other
array is computed afresh every time, as before. So a result is never stale, and the bytes
are the same with or without the memo.
"""

from __future__ import annotations

import functools
import weakref
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np

#: id of the rows -> {(what, arguments): result}
_KEPT: dict[int, dict[Hashable, Any]] = {}


def frozen(X: np.ndarray) -> np.ndarray:
    """``X`` as rows that cannot change, so that what is computed of them may be `remembered`:
    its data (a copy where ``X`` does not own them: a view could change through its base)
    made read-only, seen through a view that numpy refuses to make writable again."""
    X = np.asarray(X)
    return _sealed(X.copy() if X.base is not None else X)


def _sealed(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a.view()


def _is_sealed(X) -> bool:
    base = getattr(X, "base", None)
    return (
        isinstance(X, np.ndarray)
        and isinstance(base, np.ndarray)
        and base.base is None
        and not base.flags.writeable
        and not X.flags.writeable
        and X.shape == base.shape
        and X.strides == base.strides
        and X.__array_interface__["data"] == base.__array_interface__["data"]
    )


def _kept(X) -> dict | None:
    """The results kept for the rows ``X``, or None where ``X`` may change (not remembered)."""
    if not _is_sealed(X):
        _KEPT.pop(id(X), None)  # its data made writable again: what was kept may not hold
        return None
    found = _KEPT.get(id(X))
    if found is None:
        found = _KEPT[id(X)] = {}
        weakref.finalize(X, _KEPT.pop, id(X), None)
    return found


def _read_only(result):
    if isinstance(result, np.ndarray):
        return _sealed(result)
    if isinstance(result, tuple):
        return tuple(_read_only(part) for part in result)
    return result


def _fresh(result):
    """A kept result as the function returns it: its lists copied (a caller may extend one)."""
    if isinstance(result, tuple):
        return tuple(list(p) if isinstance(p, list) else p for p in result)
    return result


def recall(X, key: Hashable, compute: Callable[[], Any]):
    """``compute()``, the result of something of the rows ``X`` named by ``key``: kept for
    read-only rows, and returned from there while they live."""
    try:
        hash(key)
    except TypeError:  # an argument that cannot name a result: computed every time
        return compute()
    kept = _kept(X)
    if kept is None:
        return compute()
    if key not in kept:
        kept[key] = _read_only(compute())
    return _fresh(kept[key])


def remembered(fn: Callable) -> Callable:
    """``fn(X, ...)``, a function of pattern rows and hashable arguments, `recall`-ed."""

    @functools.wraps(fn)
    def wrapper(X, *args, **kwargs):
        key = (fn.__module__, fn.__qualname__, args, tuple(sorted(kwargs.items())))
        return recall(X, key, lambda: fn(X, *args, **kwargs))

    return wrapper
