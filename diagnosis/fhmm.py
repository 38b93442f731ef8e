"""The inference of method 4 (DMFD, Singh et al., IEEE TSMC-A 2009): the most probable fault
trajectories of a noisy-OR factorial hidden Markov model given test outcomes over the epochs.

Each fault i is a hidden two-state Markov chain over the epochs (appearing with probability
Pa, disappearing with Pv). A test's outcome depends on the faults through a noisy OR: fault i,
if present, makes test j fail with probability Pd_ij, and each fault with d_ij = 1, if absent,
with Pf_ij. The most probable fault trajectories given the outcomes are found by Lagrangian
relaxation: the failed tests' coupling is relaxed with multipliers, the relaxed problem splits
into one binary Viterbi per fault, the multipliers follow subgradient steps (Polyak's rule on
the approximate duality gap), every Viterbi solution is a feasible primal point, and the best
one is polished by block-coordinate ascent. Several faults may be active at once.

`solve` is the inference on one pattern, `solve_many` on many side by side; `needed` is what
each fault of a solution adds to its log posterior.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse


@dataclass
class Model:
    """The DMFD tuple in log form: u_j = c_j + sum_i A_ij x_i is ln P(test j passes)."""

    A: np.ndarray  # faults x tests, <= 0
    c: np.ndarray  # tests
    log_pa: np.ndarray  # faults: ln Pa, ln (1 - Pa), ln Pv, ln (1 - Pv), ln pi, ln (1 - pi)
    log_1pa: np.ndarray
    log_pv: np.ndarray
    log_1pv: np.ndarray
    log_pi: np.ndarray
    log_1pi: np.ndarray

    @classmethod
    def build(cls, D, Pd, Pf, Pa, Pv, pi) -> Model:
        D = D.astype(float)
        A = D * (np.log1p(-Pd) - np.log1p(-Pf))
        c = (D * np.log1p(-Pf)).sum(axis=0)
        lg = np.log
        return cls(A, c, lg(Pa), np.log1p(-Pa), lg(Pv), np.log1p(-Pv), lg(pi), np.log1p(-pi))


def _log_fail(u: np.ndarray) -> np.ndarray:
    """ln(1 - e^u) for u <= 0."""
    return np.log(-np.expm1(np.minimum(u, -1e-12)))


def viterbi(m: Model, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For every fault at once (and every pattern: ``w`` may have leading axes), the best
    binary trajectory under state-1 rewards ``w`` (..., faults, epochs): its value and the
    trajectory."""
    e = w.shape[-1]
    d0 = np.broadcast_to(m.log_1pi, w.shape[:-1]).copy()
    d1 = m.log_pi + w[..., 0]
    back = np.zeros((e, 2, *w.shape[:-1]), dtype=bool)  # came from state 1?
    for k in range(1, e):
        stay0, rise = d0 + m.log_1pa, d0 + m.log_pa
        fall, stay1 = d1 + m.log_pv, d1 + m.log_1pv
        back[k, 0], back[k, 1] = fall > stay0, stay1 > rise
        d0, d1 = np.maximum(stay0, fall), np.maximum(rise, stay1) + w[..., k]
    x = np.zeros(w.shape, dtype=np.int8)
    state = d1 > d0
    for k in range(e - 1, -1, -1):
        x[..., k] = state
        if k:
            state = np.where(state, back[k, 1], back[k, 0])
    return np.maximum(d0, d1), x


class _Outcomes:
    """Outcomes of many patterns (patterns, tests, epochs) in the form the inference uses:
    the passed tests' penalty of each fault, and the failed tests as a list of entries."""

    def __init__(self, m: Model, obs: np.ndarray):
        self.shape = obs.shape
        passed = (obs == 0).astype(float)
        self.w_pass = np.matmul(m.A, passed)  # patterns x faults x epochs
        self.c_pass = (m.c[:, None] * passed).sum(axis=(1, 2))
        self.p, self.j, self.e = np.nonzero(obs == 1)
        self.A_f = m.A[:, self.j].T  # failed entries x faults
        self.c_f = m.c[self.j]
        n, _, epochs = obs.shape
        cells = self.p * epochs + self.e  # the (pattern, epoch) of each failed entry
        ones = np.ones(len(cells))
        self.to_cells = sparse.csr_matrix(
            (ones, (cells, np.arange(len(cells)))), (n * epochs, len(cells))
        )

    def spread(self, values: np.ndarray) -> np.ndarray:
        """(patterns, faults, epochs): sum over the failed entries of each (pattern, epoch) of
        ``values`` (failed entries x faults)."""
        n, _, epochs = self.shape
        out = np.asarray(self.to_cells @ values).reshape(n, epochs, -1)
        return out.transpose(0, 2, 1)

    def per_pattern(self, values: np.ndarray) -> np.ndarray:
        return np.bincount(self.p, weights=values, minlength=self.shape[0])

    def u_failed(self, x: np.ndarray) -> np.ndarray:
        """u_j(e) = ln P(test j passes) at every failed entry, under trajectories ``x``."""
        return self.c_f + np.einsum("nf,nf->n", self.A_f, x[self.p, :, self.e])

    def objective(self, m: Model, x: np.ndarray, u_f: np.ndarray | None = None) -> np.ndarray:
        """`primal` of each pattern under trajectories ``x`` (patterns, faults, epochs);
        ``u_f``, `u_failed` of ``x``, if known."""
        u_f = self.u_failed(x) if u_f is None else u_f
        passed = self.c_pass + (x * self.w_pass).sum(axis=(1, 2))
        return chain(m, x).sum(axis=1) + passed + self.per_pattern(_log_fail(u_f))


def chain(m: Model, x: np.ndarray) -> np.ndarray:
    """ln P of each fault's trajectory (..., faults, epochs) under its Markov chain."""
    prior = np.where(x[..., 0], m.log_pi, m.log_1pi)
    a, b = x[..., :-1], x[..., 1:]
    pa, p1a = m.log_pa[:, None], m.log_1pa[:, None]
    pv, p1v = m.log_pv[:, None], m.log_1pv[:, None]
    trans = np.where(a == 0, np.where(b == 0, p1a, pa), np.where(b == 0, pv, p1v))
    return prior + trans.sum(axis=-1)


def primal(m: Model, obs: np.ndarray, x: np.ndarray) -> float:
    """ln P(X) + ln P(O | X): the objective of the trajectories ``x`` (faults x epochs) given
    outcomes ``obs`` (tests x epochs, 0 pass, 1 fail, -1 missing)."""
    return float(_Outcomes(m, obs[None]).objective(m, x[None])[0])


@dataclass
class Solution:
    x: np.ndarray  # faults x epochs
    primal: float
    dual: float
    iterations: int

    @property
    def gap(self) -> float:
        return (self.dual - self.primal) / max(abs(self.primal), 1e-12)


def solve(m: Model, obs: np.ndarray, max_iter: int = 100, eps: float = 1e-3) -> Solution:
    """The most probable fault trajectories given ``obs`` (tests x epochs)."""
    return solve_many(m, obs[None], max_iter, eps)[0]


def solve_many(m: Model, obs: np.ndarray, max_iter: int = 100, eps: float = 1e-3) -> list[Solution]:
    """`solve` for many patterns at once (``obs``: patterns, tests, epochs): the same steps
    for each, computed side by side; a pattern whose gap has closed stops moving."""
    o = _Outcomes(m, obs)
    zmin = (m.c + np.minimum(m.A, 0).sum(axis=0))[o.j]
    zmax = (m.c + np.maximum(m.A, 0).sum(axis=0))[o.j]
    count = len(obs)
    best_x = np.zeros(o.w_pass.shape, dtype=np.int8)
    best_j, q_min = np.full(count, -np.inf), np.full(count, np.inf)
    lam = np.ones(len(o.p))  # a multiplier for every failed entry
    alpha, stall = np.ones(count), np.zeros(count, int)
    moving, iters = np.ones(count, bool), np.zeros(count, int)
    for _ in range(max_iter):
        values, x = viterbi(m, o.w_pass - o.spread(o.A_f * lam[:, None]))
        z = np.clip(np.log(np.maximum(lam, 1e-300) / (1 + lam)), zmin, zmax)
        q = values.sum(axis=1) + o.c_pass + o.per_pattern(_log_fail(z) + lam * (z - o.c_f))
        u_f = o.u_failed(x)
        # the primal of x from the Viterbi values: they hold its chain and w . x
        j = values.sum(axis=1) + o.c_pass + o.per_pattern(lam * (u_f - o.c_f) + _log_fail(u_f))
        better = moving & (j > best_j)
        best_j[better], best_x[better] = j[better], x[better]
        lower = moving & (q < q_min - 1e-12)
        q_min[lower], stall[lower] = q[lower], 0
        stall[moving & ~lower] += 1
        halve = stall >= 5
        alpha[halve], stall[halve] = alpha[halve] / 2, 0
        iters[moving] += 1
        g = z - u_f  # the subgradient at every failed entry
        g2 = o.per_pattern(g * g)
        gap = (q_min - best_j) / np.maximum(np.abs(best_j), 1e-12)
        moving &= (gap > eps) & (g2 >= 1e-12) & (alpha >= 1e-6)
        if not moving.any():
            break
        step = np.where(moving, alpha * (q - best_j) / np.maximum(g2, 1e-300), 0.0)
        lam = np.maximum(0.0, lam - step[o.p] * g)
    x, j = _polish(m, o, best_x, best_j)
    return [Solution(x[p], float(j[p]), float(q_min[p]), int(iters[p])) for p in range(count)]


def _polish(m: Model, o: _Outcomes, x: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Block-coordinate ascent: each fault's trajectory re-solved exactly with the others
    held, while that improves a pattern's objective."""
    x, j = x.copy(), j.copy()
    count, _, epochs = x.shape
    cell = o.p * epochs + o.e
    u = o.u_failed(x)
    # the failed entries each fault can explain (its D row): the only ones its move changes
    reach = [np.flatnonzero(o.A_f[:, i]) for i in range(x.shape[1])]
    for _ in range(10):
        improved = False
        for i, k in enumerate(reach):
            a, p, e = o.A_f[k, i], o.p[k], o.e[k]
            rest = u[k] - a * x[p, i, e]
            diff = _log_fail(rest + a) - _log_fail(rest)
            gain = o.w_pass[:, i] + np.bincount(cell[k], diff, count * epochs).reshape(
                count, epochs
            )
            one = _one(m, i)
            best, xi = viterbi(one, gain[:, None, :])
            # the objective moves by the best chain value of fault i less its current one
            now = chain(one, x[:, i : i + 1])[:, 0] + (gain * x[:, i]).sum(axis=1)
            up = best[:, 0] > now + 1e-9
            if up.any():
                x[up, i] = xi[up, 0]
                j[up] += best[up, 0] - now[up]
                u[k] = rest + a * x[p, i, e]
                improved = True
        if not improved:
            break
    return x, j


def needed(m: Model, obs: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(patterns, faults): how much each fault's trajectory adds to the log posterior of the
    trajectories ``x`` (patterns, faults, epochs) given ``obs``: `primal` of ``x`` less
    `primal` of ``x`` with that fault absent throughout (0 for a fault absent already). Its
    chain's gain over staying absent, the passed tests it costs, and what the failed tests'
    likelihood loses without it."""
    o = _Outcomes(m, obs)
    out = chain(m, x) - chain(m, np.zeros_like(x)) + (x * o.w_pass).sum(axis=2)
    u = o.u_failed(x)
    held = o.A_f * x[o.p, :, o.e]  # each fault's share of u at every failed entry
    lost = _log_fail(u)[:, None] - _log_fail(u[:, None] - held)
    for i in range(x.shape[1]):
        out[:, i] += o.per_pattern(lost[:, i])
    return out


def _one(m: Model, i: int) -> Model:
    s = slice(i, i + 1)
    return Model(
        m.A[s], m.c, m.log_pa[s], m.log_1pa[s], m.log_pv[s], m.log_1pv[s], m.log_pi[s], m.log_1pi[s]
    )
