"""Patterns grouped by their drive cycle, so that what the tests take of the cycle alone is
computed once for each.

Much of a test statistic depends on a pattern's reference alone (and the acceleration drawn
from it): the sensor noise's variance at every sample, the reference's power in an epoch, the
weights of the coupling regressions. Every pattern of a drive cycle has the same reference,
and a data set has few cycles (the paper's two). `groups` finds the patterns whose blocks are
equal, exactly, element for element; a term computed for one pattern of each group and given
to all is the same, bit for bit, as the term computed for each.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

#: values of each block compared first, to sort the patterns into candidate groups
SAMPLED = 64


def groups(*blocks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``first, inverse``: the index of one pattern of each distinct group, and each
    pattern's group, for patterns (the first axis of every block) whose blocks are all equal,
    bit for bit, to their group's first pattern's."""
    n = len(blocks[0])
    # compared as unsigned integers of their size: equal values of unequal bits (0.0 and
    # -0.0) are not the same pattern; no copy of a block that is a view of the rows
    flat = [_bits(np.asarray(b).reshape(n, -1)) for b in blocks]
    keys = np.hstack([f[:, :: max(1, f.shape[1] // SAMPLED)] for f in flat])
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    first, inverse = list(first), inverse.reshape(-1)
    for i in range(n):  # the keys are a sample: each pattern checked whole against its group's
        g = inverse[i]
        if not all(np.array_equal(f[i], f[first[g]]) for f in flat):
            inverse[i] = next(
                (h for h, j in enumerate(first) if all(np.array_equal(f[i], f[j]) for f in flat)),
                len(first),
            )
            if inverse[i] == len(first):
                first.append(i)
    return np.asarray(first, dtype=np.intp), inverse


def _bits(a: np.ndarray) -> np.ndarray:
    return a.view(np.dtype(f"u{a.dtype.itemsize}")) if a.dtype.itemsize in (1, 2, 4, 8) else a


def members(inverse: np.ndarray) -> Iterator[tuple[int, slice | np.ndarray]]:
    """Each group and its patterns: a slice where they are consecutive (a view of the rows,
    as a data set's patterns of one cycle are), else their indices."""
    for g in range(int(inverse.max()) + 1 if len(inverse) else 0):
        idx = np.flatnonzero(inverse == g)
        if idx[-1] - idx[0] + 1 == len(idx):
            yield g, slice(int(idx[0]), int(idx[-1]) + 1)
        else:
            yield g, idx
