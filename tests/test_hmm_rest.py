"""Stage I on gestures that start and end at rest (issue 21): the planted rest-to-rest generators,
the within-branch state move, and the default fit reaching the truth's basin (reduced sizes here;
paper size under slow and in ``bench/bench_hmm.py --recovery``)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.core.errors import ModelError
from analysis.evaluation.recovery import matched_agreement
from analysis.hmm.moves import MOVES, hard_loglik, hard_logliks, rest_state_move, state_move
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


def _fake_em(M, N):
    """What the state-level moves read of a fit's EM: its sizes and the covariance floor."""
    return type("FakeEM", (), {"n_branches": M, "n_states": N,
                               "emission": type("E", (), {"covar_floor": 1e-3})})


def _reference_state_move(em, path, Xs, floor=1e-3, iters=4):
    """The brute force of :func:`state_move`: its definition step by step (as the module computed
    it before the sets' costs were memoised and batched), one :func:`hard_loglik` per frame set
    and one hard alignment per state and step."""
    M, N = em.n_branches, em.n_states
    D = Xs.shape[1]

    def gauss_logpdf(Xq, Xfit):
        mu = Xfit.mean(0)
        d = Xfit - mu
        w, V = np.linalg.eigh(d.T @ d / len(Xfit))
        w = np.maximum(w, floor)
        z = ((Xq - mu) @ V) / np.sqrt(w)
        return -0.5 * ((z ** 2).sum(1) + np.log(w).sum() + len(w) * np.log(2 * np.pi))

    def aligned(f):  # second part of each run of the frames f of one state
        starts = [i for i in range(len(f)) if i == 0 or f[i] != f[i - 1] + 1]
        runs = [np.arange(a, b) for a, b in zip(starts, starts[1:] + [len(f)])]
        sec = np.zeros(len(f), bool)
        for r in runs:
            sec[r[(len(r) + 1) // 2:]] = True
        if len(f) < 2 * (D + 1):
            return sec
        for _ in range(iters):
            if (~sec).sum() <= D or sec.sum() <= D:
                break
            gain = gauss_logpdf(Xs[f], Xs[f[~sec]]) - gauss_logpdf(Xs[f], Xs[f[sec]])
            new = np.zeros(len(f), bool)
            for r in runs:  # cut after frame c of the run: first part r[:c + 1], c <= len - 2
                score = [gain[r[:c + 1]].sum() for c in range(max(len(r) - 1, 1))]
                new[r[int(np.argmax(score)) + 1:]] = True
            if (new == sec).all():
                break
            sec = new
        return sec

    new = path.copy()
    changed = False
    for m in range(M):
        for _ in range(N):
            frames = [np.flatnonzero(new == m * N + n) for n in range(N)]
            if any(len(f) == 0 for f in frames):
                break
            second = [aligned(f) for f in frames]
            own = [hard_loglik(Xs[f], floor) for f in frames]
            split = [hard_loglik(Xs[f[~s]], floor) + hard_loglik(Xs[f[s]], floor) - o
                     for f, s, o in zip(frames, second, own)]
            best = (0.0, None)
            for j in range(N):
                for t in (j - 1, j + 1):
                    if 0 <= t < N:
                        loss = hard_loglik(Xs[np.r_[frames[j], frames[t]]], floor) - own[j] - own[t]
                        for k in range(N):
                            if k not in (j, t) and split[k] + loss > best[0]:
                                best = (split[k] + loss, (j, t, k))
            if best[1] is None:
                break
            j, t, k = best[1]
            order = [n for n in range(N) if n != j]
            order[order.index(k):order.index(k) + 1] = [k, -1 - k]
            for new_n, old in enumerate(order):
                if old >= 0:
                    sel = frames[old] if old != k else frames[k][~second[k]]
                    if old == t:
                        sel = np.r_[sel, frames[j]]
                else:
                    sel = frames[k][second[k]]
                new[sel] = m * N + new_n
            changed = True
    return new if changed else None


def _reference_rest_state_move(em, path, Xs, bounds, which, share, floor=1e-3):
    """The brute force of :func:`rest_state_move`: its definition frame by frame (each segment
    start's run of last-state frames found by walking back from it, one start after the other, as
    the module did before that walk was vectorised)."""
    M, N = em.n_branches, em.n_states
    rev = which == "first"
    local = (N - 1 - path % N) if rev else path % N
    branch = path // N
    old_to_new = np.empty((M, N), dtype=np.int64)
    for m in range(M):
        frames = [np.flatnonzero((branch == m) & (local == n)) for n in range(N)]
        own = [hard_loglik(Xs[f], floor) for f in frames]
        loss = [(hard_loglik(Xs[np.r_[frames[j - 1], frames[j]]], floor) - own[j - 1] - own[j], j)
                for j in range(1, N - 1)]
        j = N - 1 if share >= 1 else (max(loss)[1] if loss else 1)
        old_to_new[m] = [n + 1 if n < j else n for n in range(N)]
    new_local = old_to_new[branch, local]
    for a, b in zip(bounds[:-1], bounds[1:]):
        idx = np.arange(a, b)[::-1] if rev else np.arange(a, b)
        loc, br, out = local[idx], branch[idx], new_local[idx]
        for t in range(1, len(idx)):
            if loc[t] == 0 and loc[t - 1] == N - 1:  # a segment start
                e = t
                while e - 1 > 0 and loc[e - 1] == N - 1 and br[e - 1] == br[t - 1]:
                    e -= 1
                half = (t - e) if share >= 1 else (t - e) // 2
                if half > 0:
                    out[t - half:t] = 0
                    br[t - half:t] = br[t]
        new_local[idx] = out
        branch[idx] = br
    new_local = (N - 1 - new_local) if rev else new_local
    return branch * N + new_local


def _move_cases(seed):
    """(M, N, Xs, path, bounds): planted rest-to-rest paths, the same paths with states moved by
    one place in some runs (misaligned branches), and random paths of short runs (any state after
    any other), on the planted frames."""
    rng = np.random.default_rng([5, seed])
    M, N, D = 3, 5, 3
    truth = gesture_rest(seed, M=M, N=N, D=D)
    X, S, _, _ = draw(truth, seed, lengths=(500, 300), held_out=10)
    x, s = np.concatenate(X), np.concatenate(S)
    Xs = (x - x.mean(0)) / x.std(0)
    bounds = np.array([0, 500, 800])
    run_start = np.r_[True, s[1:] != s[:-1]]
    rid = np.cumsum(run_start) - 1
    shift = rng.integers(-1, 2, size=rid[-1] + 1)[rid]  # each run: a state back, none, or on
    moved = s // N * N + np.clip(s % N + shift, 0, N - 1)
    runs = rng.integers(1, 7, size=len(s))
    noisy = np.repeat(rng.integers(0, M * N, size=len(s)), runs)[:len(s)]
    return [(M, N, Xs, p, bounds) for p in (s, moved, noisy)]


def test_hard_logliks_equal_hard_loglik_bit_for_bit():
    """The batched costs are :func:`hard_loglik` of each set, to the last bit (the oracle: one
    call per set), on sets of every kind: empty, one frame, fewer frames than dimensions,
    repeated and unsorted frames, several dimensions, data of very different scales."""
    rng = np.random.default_rng(3)
    for D in (1, 3, 6):
        Xs = rng.normal(size=(400, D)) * 10.0 ** rng.uniform(-3, 3, size=D)
        sets = [np.array([], dtype=np.int64), np.array([7]), np.arange(D - 1 if D > 1 else 1),
                np.array([5, 5, 9]), rng.permutation(400)[:50]]
        sets += [np.sort(rng.choice(400, size=int(n), replace=False)) for n in rng.integers(2, 300, 40)]
        got = hard_logliks(Xs, sets, 1e-3)
        want = np.array([hard_loglik(Xs[f], 1e-3) for f in sets])
        assert got.tobytes() == want.tobytes()


def test_state_move_equals_its_brute_force():
    """:func:`state_move` returns exactly the path of its step-by-step definition (the oracle:
    one hard log-likelihood per frame set, one alignment per state and step, the cuts by brute
    force over every cut of every run), on planted, misaligned and random paths; some of them
    move, some not."""
    moved = 0
    for seed in range(3):
        for M, N, Xs, path, _ in _move_cases(seed):
            em = _fake_em(M, N)
            got, want = state_move(em, path, {"Xs": Xs}), _reference_state_move(em, path, Xs)
            assert (got is None) == (want is None)
            if got is not None:
                assert np.array_equal(got, want)
                moved += 1
    assert 3 <= moved < 9


@pytest.mark.parametrize("which, share", [("last", 0.5), ("first", 0.5), ("last", 1.0), ("first", 1.0)])
def test_rest_state_move_equals_its_brute_force(which, share):
    """:func:`rest_state_move` returns exactly the path of its frame-by-frame definition (the
    oracle: every segment start's run found by walking back from it, one start after the other),
    on planted, misaligned and random paths of two sequences, in both orientations and shares."""
    changed = 0
    for seed in range(3):
        for M, N, Xs, path, bounds in _move_cases(seed):
            em = _fake_em(M, N)
            got = rest_state_move(em, path, {"Xs": Xs}, bounds, which, share)
            want = _reference_rest_state_move(em, path, Xs, bounds, which, share)
            assert got.dtype == want.dtype and np.array_equal(got, want)
            changed += int((got != path).sum())
    assert changed > 0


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


def test_one_state_per_branch_fits_with_the_default_moves():
    """N = 1: the rest-state moves have no (last, first) pair of states and are not tried (they
    crashed in params_from_states before); the fit equals one without them asked for."""
    rng = np.random.default_rng(0)
    X = np.concatenate([rng.normal(m, 0.3, (40, 2)) for m in (0, 3, 6)] * 4)
    full = ParallelHMM(3, 1, random_state=0, n_init=1, max_iter=10).fit([X])
    without = ParallelHMM(3, 1, random_state=0, n_init=1, max_iter=10,
                          moves=tuple(m for m in MOVES if m != "rest_states")).fit([X])
    assert full.monitor_ == without.monitor_
    assert not any(m["move"].startswith("rest") for m in full.moves_)
