"""Method 4: dynamic multiple fault diagnosis (DMFD, Singh et al., IEEE TSMC-A 2009).

`DMFDClassifier` learns the noisy-OR factorial HMM's D, Pd, Pf from the training patterns'
test outcomes (`diagnosis.outcomes`), infers each pattern's fault trajectories
(`diagnosis.fhmm`) and names the active fault that the solution needs the most (`needed`).
"""

from __future__ import annotations

import numpy as np
from sklearn.utils.validation import check_is_fitted, validate_data

from diagnosis.features import cycles as drive_cycles
from diagnosis.fhmm import Model, needed, solve_many
from diagnosis.outcomes import EPOCH, SAVED_BEFORE, TestBank, TestClassifier, from_detection

CLIP = 1e-3


class DMFDClassifier(TestClassifier):
    """Tests per epoch (with ``coupling``, the acceleration-coupling tests too) -> DMFD
    inference -> the active fault the solution needs the most (nominal if none; see `decide`).

    Learned from the training patterns: each test's threshold (nominal patterns), its false
    alarm rate F_j (nominal epochs), Pd_ij (the epochs of class i from its detection on),
    d_ij = 1 where Pd_ij > F_j + ``delta``, and Pf_ij such that the noisy OR of the absent
    faults reproduces F_j; a missing outcome (`TestBank`'s ``resolve``) counts in none of
    them and weighs nothing in the inference. The coupling tests are by default the
    detection's (``coupling="windowed"``): each epoch's largest coupling over windows of 5
    to 160 s, so a heavier wheel's evidence is not diluted by the run before its onset.
    Pa = 1 / epochs; Pv and the prior are ``pv`` and ``prior``. ``signed``, ``resolve`` and
    ``hold`` are `TestBank`'s: by default the coupling's size, not its sign, the bias tests
    missing where a bias cannot show, and the counter tests held once failed, so that what
    is learned on one drive cycle holds on another. ``decision``: see `decide`.
    ``signature``: d_ij = 1 where the fault fails the test on any one training drive cycle
    ("any-cycle", the default) or on the training patterns pooled ("pooled", the rule until
    now; `learn_signatures`). ``bias``: `TestBank`'s, by default "standardised" (each
    epoch's relative bias in units of its noise error), with ``margin=0``: with the
    windowed coupling tests they name more at severities training never saw and every
    pattern of Table 4 (`benchmarks/dmfd_options.py`). ``bias_windows`` and
    ``window_margin``: `TestBank`'s, by default each signal's bias tested again over 4, 8,
    16 and 32 epochs (200 to 1600 s), each threshold 1.5 times the largest nominal
    deviation, so that a fault a quarter of the training's size still shows in its own
    tests."""

    def __init__(
        self,
        layout=None,
        epoch=EPOCH,
        margin=0.0,
        delta=0.1,
        pv=1e-3,
        prior=1e-3,
        subgradient_steps=20,
        coupling="windowed",
        signed=False,
        resolve=1.0,
        hold=True,
        decision="needed",
        signature="any-cycle",
        bias="standardised",
        bias_windows=(4, 8, 16, 32),
        window_margin=0.5,
    ):
        self.layout = layout
        self.epoch = epoch
        # each test's threshold: 1 + margin times the largest nominal deviation in training;
        # 0 with ``bias="standardised"`` and the windowed coupling tests, chosen with them on
        # Profiles 1 and 2 and the cycles derived from them at half and twice the training's
        # severity (`benchmarks/dmfd_options.py`; 0.25 and "relative" until then)
        self.margin = margin
        self.delta = delta
        self.pv = pv
        self.prior = prior
        # the most steps of an inference; 20 chosen on folds of other splits than the report's
        # (seed 100): 99.3 % in 1.6 ms a pattern, as many as with 100 steps in 6.6 ms
        self.subgradient_steps = subgradient_steps
        # the acceleration-coupling tests too (`diagnosis.outcomes`): True, "given-bias" for
        # the coupling with each residual's relative bias taken out, from the run's start,
        # or "windowed", the same over the detection's sliding windows (the default since
        # it names half the training's severity: chosen on Profiles 1 and 2 made again,
        # `benchmarks/severities.py --choose`). The defaults of the other three were chosen
        # on Profiles 1 and 2 alone (`benchmarks/unseen.py --choose`)
        self.coupling = coupling
        self.signed = signed
        self.resolve = resolve
        self.hold = hold
        # "needed" (the fault the solution needs the most) or "longest" (the fault active the
        # longest, the decision until now); chosen on Profiles 1 and 2 and cycles derived
        # from them (`benchmarks/unseen.py --choose`)
        self.decision = decision
        # "any-cycle" (d_ij where Pd_ij is above F_j + delta on any training drive cycle, Pd_ij
        # still pooled) or "pooled" (d_ij from Pd_ij over all training patterns): see
        # `learn_signatures`; chosen on Profiles 1 and 2 and the cycles derived from them
        # (`benchmarks/unseen.py --choose`), the same in Table 4
        self.signature = signature
        self.bias = bias
        # the bias tests over windows of epochs too, beside each epoch's: chosen on Profiles 1
        # and 2 and the cycles derived from them at Delta 0.025, 0.05 and 0.2 (none until this
        # release; `benchmarks/dmfd_options.py --severities 0.025 0.05 0.2`)
        self.bias_windows = bias_windows
        self.window_margin = window_margin

    def _test_bank(self) -> TestBank:
        options = (self.coupling, self.signed, self.resolve, self.hold, self.bias)
        windows = (tuple(self.bias_windows), self.window_margin)
        return TestBank(self.layout, self.epoch, self.margin, *options, *windows)

    def fit(self, X, y):
        self._check_decision()
        if self.signature not in ("pooled", "any-cycle"):
            raise ValueError(f'signature must be "pooled" or "any-cycle", got {self.signature!r}')
        X, y, o = self._fit_tests(X, y)
        base = self.nominal_
        self.faults_ = self.classes_[self.classes_ != base]
        cycles = drive_cycles(X, self.layout) if self.signature == "any-cycle" else None
        F, Pd, D = learn_signatures(o, y, self.faults_, base, self.delta, cycles)
        n_j = np.maximum(D.sum(axis=0), 1)
        Pf = np.broadcast_to(1 - (1 - F) ** (1 / n_j), D.shape)
        Pd = np.clip(np.maximum(Pd, Pf + 1e-6), CLIP, 1 - CLIP)
        Pf = np.clip(Pf, CLIP, 1 - CLIP)
        m = len(self.faults_)
        self.D_, self.Pd_, self.Pf_ = D, Pd, Pf
        self.model_ = Model.build(
            D,
            Pd,
            Pf,
            np.full(m, 1 / max(o.shape[2], 2)),
            np.full(m, self.pv),
            np.full(m, self.prior),
        )
        return self

    def trajectories(self, X) -> list[np.ndarray]:
        """Each pattern's inferred fault trajectories (faults x epochs, rows as ``faults_``)."""
        check_is_fitted(self, "model_")
        X = validate_data(self, X, reset=False)
        solutions = solve_many(self.model_, self.tests_.outcomes(X), self.subgradient_steps)
        return [sol.x for sol in solutions]

    def decide(self, outcomes: np.ndarray) -> np.ndarray:
        """The classes of patterns from their test outcomes (patterns, tests, epochs); nominal
        where no fault is active. With ``decision="needed"``, the active fault the solution
        needs the most: the one whose absence would lower its log posterior the most
        (`needed`), then as "longest". With "longest", the fault active the longest; ties to
        the one that appears first (a fault's own symptoms come at its onset, evidence that
        builds up over the run later), then to the one that explains more failed outcomes."""
        self._check_decision()
        out, D = [], self.D_.astype(float)
        if not len(outcomes):
            return np.array([], dtype=self.classes_.dtype)
        solutions = solve_many(self.model_, outcomes, self.subgradient_steps)
        x = np.stack([sol.x for sol in solutions])
        need = needed(self.model_, outcomes, x) if self.decision == "needed" else None
        for k, o in enumerate(outcomes):
            active = x[k].sum(axis=1)
            if active.max(initial=0) == 0:
                out.append(self.nominal_)
                continue
            first = np.where(active > 0, np.argmax(x[k], axis=1), x.shape[2])
            explained = ((D @ (o == 1)) * x[k]).sum(axis=1)
            keys = (-explained, first, -active)
            if need is not None:
                keys += (np.where(active > 0, -need[k], np.inf),)
            out.append(self.faults_[np.lexsort(keys)[0]])
        return np.array(out, dtype=self.classes_.dtype)

    def __setstate__(self, state):
        # a model saved before ``decision`` existed named the fault active the longest, one
        # saved before ``signature`` learned its signature pooled, one saved before ``bias``
        # tested the relative bias, and one saved before ``bias_windows`` each epoch's bias
        # alone: each goes on doing so
        before = {"decision": "longest", "signature": "pooled"} | SAVED_BEFORE
        super().__setstate__(before | state)

    def _check_decision(self) -> None:
        if self.decision not in ("needed", "longest"):
            raise ValueError(f'decision must be "needed" or "longest", got {self.decision!r}')

    def predict_faults(self, X, min_epochs: int = 2) -> list[set]:
        """The faults each pattern has (active in at least ``min_epochs`` epochs): several at
        once where several are."""
        return [
            set(self.faults_[x.sum(axis=1) >= min_epochs].tolist()) for x in self.trajectories(X)
        ]


def learn_signatures(o, y, faults, nominal, delta: float, cycles=None):
    """F_j, Pd_ij and d_ij from training outcomes ``o`` (patterns, tests, epochs) and labels
    ``y``: F_j over the nominal epochs, Pd_ij over the epochs of class i from its detection
    on (both with one pass and one fail added), d_ij where Pd_ij > F_j + ``delta``. With
    ``cycles`` (each pattern's drive cycle), d_ij is where that holds on any one cycle: a
    test that a fault fails on one way of driving belongs to its signature on the others,
    where its effects may be stronger (Pd_ij stays pooled)."""
    failed, seen = o == 1, o >= 0
    F = (failed[y == nominal].sum(axis=(0, 2)) + 1) / (seen[y == nominal].sum(axis=(0, 2)) + 2)
    after = from_detection(o)[:, None, :]

    def detected(mask):
        return np.array(
            [
                ((failed & after)[mask & (y == f)].sum(axis=(0, 2)) + 1)
                / ((seen & after)[mask & (y == f)].sum(axis=(0, 2)) + 2)
                for f in faults
            ]
        ).reshape(len(faults), o.shape[1])

    Pd = detected(np.ones(len(y), bool))
    if cycles is None:
        return F, Pd, Pd > F[None, :] + delta
    per_cycle = np.stack([detected(cycles == c) for c in np.unique(cycles)])
    return F, Pd, (per_cycle > F[None, None, :] + delta).any(axis=0)
