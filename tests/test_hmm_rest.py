"""Stage I on gestures that start and end at rest (issue 21): the planted rest-to-rest generators,
the within-branch state move, and the default fit reaching the truth's basin (reduced sizes here;
paper size under slow and in ``bench/bench_hmm.py --recovery``)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.core.errors import ModelError
from analysis.evaluation.recovery import matched_agreement
from analysis.hmm.moves import hard_loglik, state_move
from analysis.hmm.parallel import ParallelHMM
from analysis.hmm.planted import GENERATORS, REST_GENERATORS, branch_labels, draw, gesture_rest, gesture_rest_dwell

#: The moves of issue 21, the default since its second session.
STATE_MOVES = ("merge_split", "states", "rest_states")


def agreement(model, X, states):
    return matched_agreement(*branch_labels(model, X, states), model.n_branches, model.n_branches)[0]


def test_rest_generators_start_and_end_at_rest():
    """Every branch's first and last state sit exactly at the neutral pose; π and the dwell ranges
    are the documented ones."""
    for name, gen in REST_GENERATORS.items():
        truth = gen(0)
        mu = truth.means_.reshape(5, 10, 6)
        assert np.all(mu[:, 0] == 0) and np.all(mu[:, -1] == 0), name
        assert np.abs(mu[:, 1:-1]).max(axis=(1, 2)).min() > 1.0, name  # every branch moves
        assert truth.branch_entry_.sum() == pytest.approx(1.0)
    assert gesture_rest(0).branch_entry_.min() == pytest.approx(0.08)
    dwell = gesture_rest_dwell(3)
    loops = dwell.selfloop_.reshape(5, 10)
    assert dwell.branch_entry_[4] == pytest.approx(0.06)
    assert loops[0].max() <= 0.40 and loops[4].min() >= 0.80
    with pytest.raises(ModelError, match="selfloop"):
        gesture_rest(0, selfloop=((0.3, 0.4),))


def _hard_total(Xs, path, K):
    return sum(hard_loglik(Xs[path == k], 1e-3) for k in range(K))


def test_state_move_undoes_a_misaligned_branch():
    """A branch whose states were misaligned on purpose (two planted states merged, another split
    in time): the move puts the states back where the planted path has them (the oracle: the
    planted states; the split takes the halves of runs, so a few frames stay off)."""
    truth = gesture_rest(2, M=2, N=6, D=3)
    X, S, _, _ = draw(truth, 2, lengths=(3000,), held_out=10)
    x, s = X[0], S[0].copy()
    Xs = (x - x.mean(0)) / x.std(0)
    N = 6
    bad = s.copy()
    b0 = s // N == 0
    n = s % N
    # merge planted states 1 and 2, split state 4 into its runs' halves: a squeezed/stretched branch
    run_start = np.r_[True, s[1:] != s[:-1]]
    starts = np.flatnonzero(run_start)
    rid = np.cumsum(run_start) - 1
    lens = np.diff(np.r_[starts, len(s)])
    second = (np.arange(len(s)) - starts[rid]) >= (lens[rid] + 1) // 2
    new_n = np.where(n >= 2, n - 1, n)  # 0, 1, 1, 2, 3, 4
    new_n = np.where(n == 4, np.where(second, 4, 3), new_n)
    new_n = np.where(n == 5, 5, new_n)
    bad[b0] = new_n[b0]

    class FakeEM:
        n_branches, n_states = 2, N

        class emission:
            covar_floor = 1e-3

    fixed = state_move(FakeEM, bad, {"Xs": Xs})
    assert fixed is not None
    true_ll, bad_ll, fixed_ll = (_hard_total(Xs, p, 2 * N) for p in (s, bad, fixed))
    assert bad_ll < true_ll - 500 and fixed_ll > bad_ll
    before, after = (bad[b0] == s[b0]).mean(), (fixed[b0] == s[b0]).mean()
    assert after >= 0.85 and after > before + 0.3  # the planted states, nearly (halves of runs are approximate)
    assert (fixed // N == s // N).all()  # branches untouched


def test_default_fit_reaches_truth_basin_reduced():
    """Reduced rest-to-rest generator (4 branches × 6 states, 4-D, 2 × 2500 frames), seeds 0–4,
    every seed run (none chosen to pass): the default fit (its moves are :data:`STATE_MOVES`)
    scores within 0.02 nats/frame of the planted truth or above it on every seed (the oracle: the
    truth's own log-likelihood; measured +0.016 … +0.041), and on at least 3 of the 5 seeds its
    branch labels agree with the planted ones, on train and held out, as well as the truth's own
    Viterbi labels do, to 0.02, and at 0.93 at least. At this size the truth itself reaches only
    0.945–0.975 (a frame at rest between two gestures belongs to either by its dwell times);
    measured: seeds 0, 1, 3 pass, seed 4 misses on held out (0.929), seed 2 on both (0.903 /
    0.895). The paper-size bar (9 of 10 at 0.95) is the slow test below and the bench."""
    gaps, ok = [], 0
    for seed in range(5):
        truth = gesture_rest(seed, M=4, N=6, D=4)
        X, S, Xt, St = draw(truth, seed, lengths=(2500, 2500), held_out=1500)
        model = ParallelHMM(4, 6, random_state=seed).fit(X)
        assert model.moves == STATE_MOVES
        gaps.append((model.score(X) - truth.score(X)) / sum(len(x) for x in X))
        ok += all(agreement(model, x, s) >= max(0.93, min(0.95, agreement(truth, x, s)) - 0.02)
                  for x, s in ((X, S), (Xt, St)))
        assert len(model.restarts_) == 3 and 1 <= model.optimum_hits() <= 3
        assert any(m.get("accepted") for m in model.moves_)  # the state-level moves did the work
    assert min(gaps) >= -0.02, f"LL gaps {np.round(gaps, 4)} nats/frame"
    assert ok >= 3, f"{ok} of 5 seeds at the agreement bar"


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_paper_size_generators(name):
    """Paper size (5 × 10, 6-D, 3 × 7000 + 5000 held out; prosody 5 × 5, 3-D), 10 seeds, the
    default fit: issue 21's targets, median LL gap ≥ −0.02 nats/frame against the planted truth and
    at least 9 of 10 seeds at agreement ≥ 0.95 on train and held out (measured: 9 or 10 of 10 on
    every generator, every seed's gap ≥ −0.007; bench/README.md, `## HMM recovery`)."""
    gen = GENERATORS[name]
    ok, gaps = 0, []
    for seed in range(10):
        truth = gen(seed)
        X, S, Xt, St = draw(truth, seed, held_out=5000)
        model = ParallelHMM(truth.n_branches, truth.n_states, random_state=seed).fit(X)
        ok += agreement(model, X, S) >= 0.95 and agreement(model, Xt, St) >= 0.95
        gaps.append((model.score(X) - truth.score(X)) / sum(len(x) for x in X))
    assert np.median(gaps) >= -0.02
    assert ok >= 9
