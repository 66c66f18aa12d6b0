"""How a sequence may end (issue 9) and the smoke-mode Γ_gp crash (issue 8 item 7).

Oracles: a dense log-space forward pass written here with ``scipy.special.logsumexp`` (any size),
and brute-force enumeration of every state path (tiny models)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.special import logsumexp

from analysis.core.errors import ModelError
from analysis.hmm.backends import get_backend
from analysis.hmm.em import EM
from analysis.hmm.emissions import make_emission
from analysis.hmm.init import initial_params
from analysis.hmm.parallel import ParallelHMM
from analysis.hmm.topology import ParallelTopology

BACKENDS = ["numba", "pomegranate"]


# ------------------------------------------------------------------ oracles
def dense_log_forward(model, X, streams=None):
    """log P(X) by a log-space forward pass over the dense matrices (−inf if impossible)."""
    log_b = model.log_emission(X, streams)
    with np.errstate(divide="ignore"):
        ls, lA, le = np.log(model.startprob_), np.log(model.transmat_), np.log(model.endprob_)
    a = ls + log_b[0]
    for t in range(1, len(log_b)):
        a = logsumexp(a[:, None] + lA, axis=0) + log_b[t]
    return float(logsumexp(a + le))


def enumerate_paths(model, X):
    """(log P(X), best log-prob, best path) over all K^T paths."""
    log_b = model.log_emission(X)
    T, K = log_b.shape
    paths = np.array(list(itertools.product(range(K), repeat=T)))
    with np.errstate(divide="ignore"):
        lp = (np.log(model.startprob_[paths[:, 0]]) + np.log(model.endprob_[paths[:, -1]])
              + log_b[np.arange(T), paths].sum(1))
        for t in range(1, T):
            lp = lp + np.log(model.transmat_[paths[:, t - 1], paths[:, t]])
    top = lp.max()
    total = -np.inf if top == -np.inf else top + np.log(np.exp(lp - top).sum())
    return total, top, paths[np.argmax(lp)]


# ------------------------------------------------------------------ planted generators
def sharp_gaussian(M=5, N=10, D=6, noise=0.05, seed=0, **hyper):
    """Branches far apart (means spread ~10 σ per frame): a path forced through a branch's rest
    in a few frames costs thousands of nats, which the scaled forward pass used to lose."""
    rng = np.random.default_rng(seed)
    means = rng.normal(0.0, 3.0, (M * N, D))
    covars = np.tile(np.eye(D) * noise, (M * N, 1, 1))
    return ParallelHMM.from_params(np.full(M * N, 0.8), rng.dirichlet(np.full(M, 3.0)), means=means,
                                   covars=covars, n_states=N, **hyper)


def sparse_categorical(M=3, N=4, V=(5, 4), seed=0, **hyper):
    """Two streams; each state emits one or two symbols per stream (exact zeros elsewhere)."""
    rng = np.random.default_rng(seed)
    B = []
    for v in V:
        tab = np.zeros((M * N, v))
        for k in range(M * N):
            allowed = rng.choice(v, size=int(rng.integers(1, 3)), replace=False)
            tab[k, allowed] = rng.dirichlet(np.ones(len(allowed)))
        B.append(tab)
    return ParallelHMM.from_params(np.full(M * N, 0.7), np.full(M, 1.0 / M), emissionprob=B,
                                   n_states=N, **hyper)


def cut_mid_branch(states, N, rng, min_len):
    """A frame index ≥ min_len at which the sampled path sits inside a branch (not its last state)."""
    ok = np.flatnonzero((states % N) < N - 2)
    ok = ok[ok >= min_len]
    return int(rng.choice(ok)) + 1


# ------------------------------------------------------------------ issue 9: the planted true model
@pytest.mark.parametrize("backend", BACKENDS)
def test_true_model_scores_sequence_cut_mid_branch(backend):
    """Issue 9's measurement: the true model of a planted generator scores a long sequence that ends
    mid-branch finitely, with either end rule, and equals the log-space oracle."""
    rng = np.random.default_rng(3)
    for end in ("final", "censored"):
        model = sharp_gaussian(backend=backend, end=end, seed=1)
        X, states = model.sample(600 if backend == "pomegranate" else 3000, rng)
        T = cut_mid_branch(states, 10, rng, 400 if backend == "pomegranate" else 2000)
        oracle = dense_log_forward(model, X[:T])
        assert np.isfinite(oracle)
        assert model.score(X[:T]) == pytest.approx(oracle, rel=1e-9)
        lp, path = model.decode(X[:T])
        assert lp <= oracle + 1e-6 * abs(oracle)
        if end == "censored":  # the path may end where the sample really was: mid-branch
            assert path[-1] == states[T - 1]
        else:
            assert path[-1] % 10 == 9


def test_final_end_fallback_matches_oracle_where_scaled_pass_underflows():
    """The scaled pass loses the end mass here (ends > 690 nats below the best state); the
    log-space fallback gives γ and ξ that match the dense oracle's."""
    from analysis.hmm.backends import numba_backend as nb
    rng = np.random.default_rng(5)
    model = sharp_gaussian(M=2, N=6, D=4, noise=0.01, end="final", seed=2)
    X, states = model.sample(400, rng)
    T = cut_mid_branch(states, 6, rng, 200)
    src, dst, log_a, log_start, log_end = model.edge_list()
    log_b = model.log_emission(X[:T])
    ll, gamma, xi = nb.forward_backward(log_b, src, dst, log_a, log_start, log_end)
    pg = pytest.importorskip("analysis.hmm.backends.pomegranate_backend")
    ll2, gamma2, xi2 = pg.forward_backward(log_b, src, dst, log_a, log_start, log_end)
    assert ll == pytest.approx(dense_log_forward(model, X[:T]), rel=1e-10)
    assert ll == pytest.approx(ll2, rel=1e-10)
    np.testing.assert_allclose(gamma, gamma2, atol=1e-8)
    np.testing.assert_allclose(xi, xi2, atol=1e-6)
    np.testing.assert_allclose(gamma.sum(1), 1.0, atol=1e-10)
    # work=log_b (the fit's scratch) cannot be redone in place: a clear, catchable error
    with pytest.raises(nb.ScratchOverwritten, match="fresh log_b"):
        lb = log_b.copy()
        nb.forward_pass(lb, src, dst, log_a, log_start, log_end, work=lb)


# ------------------------------------------------------------------ sparse categorical, cut mid-branch
@pytest.mark.parametrize("backend", BACKENDS)
def test_sparse_categorical_cut_mid_branch(backend):
    """Exact zeros in the tables: under end="final" a stream cut mid-branch may be truly impossible
    (the oracle says −inf, and score/decode raise); a censored end scores every cut."""
    rng = np.random.default_rng(11)
    n_impossible = 0
    for seed in range(6):
        cen = sparse_categorical(seed=seed, backend=backend)
        fin = sparse_categorical(seed=seed, backend=backend, end="final")
        L, states = cen.sample(300, rng)
        T = cut_mid_branch(states, 4, rng, 100)
        oracle = dense_log_forward(cen, L[:T])
        assert np.isfinite(oracle) and cen.score(L[:T]) == pytest.approx(oracle, rel=1e-9)
        assert cen.decode(L[:T])[0] <= oracle + 1e-9
        oracle_f = dense_log_forward(fin, L[:T])
        if np.isfinite(oracle_f):
            assert fin.score(L[:T]) == pytest.approx(oracle_f, rel=1e-9)
        else:
            n_impossible += 1
            with pytest.raises(ModelError, match="zero probability"):
                fin.score(L[:T])
            with pytest.raises(ModelError, match="zero probability"):
                fin.decode(L[:T])
    assert n_impossible >= 1  # the generator does produce the case the censored end exists for


# ------------------------------------------------------------------ random cuts, brute force
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("end", ["censored", "final"])
def test_random_cuts_match_enumeration(backend, end):
    """Tiny sharp Gaussian and sparse categorical models, sequences cut at random frames: score,
    Viterbi log-prob and path equal brute-force enumeration; impossible ⇔ both raise."""
    rng = np.random.default_rng(7)
    models = [sharp_gaussian(M=2, N=2, D=2, noise=0.02, seed=s, backend=backend, end=end) for s in (0, 1)]
    models += [sparse_categorical(M=2, N=2, V=(3, 3), seed=s, backend=backend, end=end) for s in (0, 1, 2)]
    checked = 0
    for model in models:
        X, _ = model.sample(40, rng)
        for _ in range(3):
            T = int(rng.integers(2, 8))
            a = int(rng.integers(0, 40 - T))
            seq = X[a:a + T]
            total, best, path = enumerate_paths(model, seq)
            if total == -np.inf:
                with pytest.raises(ModelError):
                    model.score(seq)
                with pytest.raises(ModelError):
                    model.decode(seq)
                continue
            assert model.score(seq) == pytest.approx(total, rel=1e-9, abs=1e-9)
            lp, vpath = model.decode(seq)
            assert lp == pytest.approx(best, rel=1e-9, abs=1e-9)
            lps = enumerate_paths(model, seq)  # the path's own score is the best one
            assert lps[1] == pytest.approx(lp, rel=1e-9, abs=1e-9)
            np.testing.assert_array_equal(vpath, path)
            checked += 1
    assert checked >= 8


# ------------------------------------------------------------------ EM under both end rules
@pytest.mark.parametrize("end", ["censored", "final"])
def test_em_monotone_under_each_end_rule(end):
    rng = np.random.default_rng(2)
    truth = sharp_gaussian(M=3, N=4, D=3, noise=0.3, seed=4)
    X, _ = truth.sample(1500, rng)
    model = ParallelHMM(3, 4, n_init=1, max_iter=15, tol=0.0, random_state=0, end=end).fit(
        [X[:703], X[703:]])
    mon = np.asarray(model.monitor_)
    assert model.reinit_iterations_ == []
    assert (np.diff(mon) >= -1e-8 * np.abs(mon[1:])).all()
    assert model.score([X[:703], X[703:]]) == pytest.approx(mon[-1], rel=1e-10)


def test_backends_agree_on_censored_em():
    rng = np.random.default_rng(8)
    X, _ = sharp_gaussian(M=2, N=3, D=2, noise=0.5, seed=3).sample(400, rng)
    fits = [ParallelHMM(2, 3, n_init=1, max_iter=3, tol=0.0, random_state=1, backend=b).fit([X[:187], X[187:]])
            for b in BACKENDS]
    np.testing.assert_allclose(fits[0].monitor_, fits[1].monitor_, rtol=1e-9)
    np.testing.assert_allclose(fits[0].means_, fits[1].means_, atol=1e-8)
    np.testing.assert_array_equal(fits[0].decode(X)[1], fits[1].decode(X)[1])


def test_end_rule_validated_and_saved(tmp_path):
    with pytest.raises(ModelError, match="end must be one of"):
        ParallelHMM(2, 3, end="anywhere")
    model = sharp_gaussian(M=2, N=3, D=2, end="final")
    model.save(tmp_path / "m")
    assert ParallelHMM.load(tmp_path / "m").end == "final"


# ------------------------------------------------------------------ issue 8 item 7: Γ_gp smoke crash
def _label_streams(seed, T=1906):
    """Stage-I-like label streams: gesture runs of 10–60 frames (skewed use of 5 labels), prosody
    runs of 2–8 frames; three recordings 700 + 600 + 606 frames (606, 1906 ≢ 0 mod 4)."""
    rng = np.random.default_rng(seed)

    def runs(lo, hi, p):
        out = []
        while len(out) < T:
            out += [int(rng.choice(5, p=p))] * int(rng.integers(lo, hi))
        return np.array(out[:T])

    L = np.stack([runs(10, 60, [0.6, 0.25, 0.1, 0.04, 0.01]), runs(2, 8, None)], axis=1)
    return [L[:700], L[700:1300], L[1300:]]


def test_gamma_gp_smoke_crash_regression():
    """Before issue 9, 4 of these 10 seeds raised 'zero probability ... (no end state reachable)'
    inside fit: a restart that drew chunk length L = N started with self-loops 0, under which every
    branch lasts exactly N = 4 frames, so a 606-frame stream is impossible (and EM cannot leave a
    zero self-loop)."""
    for seed in (3, 6, 7, 9):  # the seeds that crashed
        seqs = _label_streams(seed)
        model = ParallelHMM(6, 4, emission="categorical", n_symbols=[5, 5], n_init=3, max_iter=15,
                            random_state=seed).fit(seqs)
        assert np.isfinite(model.monitor_).all()
        for s in seqs + [np.concatenate(seqs)]:
            assert model.score(s) == pytest.approx(dense_log_forward(model, s), rel=1e-9)
            model.decode(s, streams=[1])


def test_initial_selfloops_never_zero():
    seqs = _label_streams(0)
    emission = make_emission("categorical", n_symbols=[5, 5])
    emission.setup(np.concatenate(seqs))
    data = emission.prepare(np.concatenate(seqs))
    em = EM(ParallelTopology(6, 4), emission, get_backend("numba"), backend_name="numba", end="censored", tol=1e-4)
    bounds = np.cumsum([0] + [len(s) for s in seqs])
    for seed in range(20):
        params = initial_params(em, data, bounds, np.random.default_rng(seed))
        assert params["selfloop"].min() >= 0.2
