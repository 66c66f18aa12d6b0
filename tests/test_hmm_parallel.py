"""ParallelHMM (§3.1, §3.2): oracles, EM monotonicity, planted recovery, sampling, persistence, bad input."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.stats import multivariate_normal

from analysis.core.errors import AnalysisWarning, ModelError
from analysis.hmm.backends.kernels import logaddexp
from analysis.hmm.em import EM
from analysis.hmm.emissions import make_emission
from analysis.hmm.init import chunks as make_chunks
from analysis.hmm.parallel import ParallelHMM
from analysis.hmm.sampling import branch_path, run_path


# ------------------------------------------------------------------ planted models
def planted_gaussian(rng, M, N, D, stay=0.6, spread=3.0, noise=0.3):
    """Branch m: a random-walk mean trajectory offset by a branch level ~ N(0, spread²)."""
    level = rng.normal(0.0, spread, (M, 1, D))
    walk = np.cumsum(rng.normal(0.0, 1.0, (M, N, D)), axis=1)
    means = (level + walk).reshape(M * N, D)
    covars = np.tile(np.eye(D) * noise, (M * N, 1, 1))
    return ParallelHMM.from_params(np.full(M * N, stay), np.full(M, 1.0 / M), means=means, covars=covars,
                                   n_states=N)


def planted_categorical(rng, M, N, V=(5, 5), stay=0.7, conc=0.3):
    B = [rng.dirichlet(np.full(v, conc), size=M * N) for v in V]
    return ParallelHMM.from_params(np.full(M * N, stay), np.full(M, 1.0 / M), emissionprob=B, n_states=N)


def branch_agreement(true_states, labels, N, M):
    C = np.zeros((M, M))
    np.add.at(C, (true_states // N, labels), 1)
    r, c = linear_sum_assignment(-C)
    return C[r, c].sum() / len(labels)


# ------------------------------------------------------------------ brute-force oracle
def _enumerate(model, log_b):
    T, K = log_b.shape
    start, A, end = model.startprob_, model.transmat_, model.endprob_
    paths = np.array(list(itertools.product(range(K), repeat=T)))
    with np.errstate(divide="ignore"):
        lp = np.log(start[paths[:, 0]]) + np.log(end[paths[:, -1]]) + log_b[np.arange(T), paths].sum(1)
        for t in range(1, T):
            lp = lp + np.log(A[paths[:, t - 1], paths[:, t]])
    top = lp.max()
    return top + np.log(np.exp(lp - top).sum()), top, paths[np.argmax(lp)]


@pytest.mark.parametrize("T", [2, 5, 8])
def test_gaussian_score_and_decode_equal_enumeration(rng, T):
    model = planted_gaussian(rng, 2, 2, 2, stay=0.5, spread=1.0, noise=1.0)
    model.selfloop_ = rng.uniform(0.2, 0.8, 4)
    model.branch_entry_ = np.array([0.3, 0.7])
    X = rng.normal(0.0, 1.5, (T, 2))
    log_b = np.column_stack([multivariate_normal(model.means_[k], model.covars_[k]).logpdf(X) for k in range(4)])
    np.testing.assert_allclose(model.log_emission(X), log_b, atol=1e-10)
    total, best, path = _enumerate(model, log_b)
    assert model.score(X) == pytest.approx(total, abs=1e-9)
    lp, vpath = model.decode(X)
    assert lp == pytest.approx(best, abs=1e-9)
    np.testing.assert_array_equal(vpath, path)


@pytest.mark.parametrize("streams", [None, [1], [0]])
def test_categorical_score_and_decode_equal_enumeration(rng, streams):
    model = planted_categorical(rng, 2, 2, V=(3, 4), conc=1.0)
    model.selfloop_ = rng.uniform(0.2, 0.8, 4)
    X = np.column_stack([rng.integers(0, 3, 7), rng.integers(0, 4, 7)])
    used = [0, 1] if streams is None else streams
    log_b = sum(np.log(model.emissionprob_[s][:, X[:, s]]).T for s in used)
    total, best, path = _enumerate(model, log_b)
    lp, vpath = model.decode(X, streams=streams)
    assert lp == pytest.approx(best, abs=1e-10)
    np.testing.assert_array_equal(vpath, path)
    if streams is None:
        assert model.score(X) == pytest.approx(total, abs=1e-10)
    else:  # only the chosen columns may be passed as well
        np.testing.assert_array_equal(model.decode(X[:, streams], streams=streams)[1], path)


def test_stream_weights_temper_emissions(rng):
    B = [rng.dirichlet(np.ones(3), size=4) for _ in range(2)]
    model = ParallelHMM.from_params(np.full(4, 0.5), [0.5, 0.5], emissionprob=B, n_states=2,
                                    stream_weights=[2.0, 0.5])
    X = np.column_stack([rng.integers(0, 3, 6), rng.integers(0, 3, 6)])
    expected = 2.0 * np.log(B[0][:, X[:, 0]]).T + 0.5 * np.log(B[1][:, X[:, 1]]).T
    np.testing.assert_allclose(model.log_emission(X), expected)


# ------------------------------------------------------------------ EM
def _structure_ok(model):
    topo = model.topology
    src, dst = topo.edges
    allowed = np.zeros((model.n_total, model.n_total), dtype=bool)
    allowed[src, dst] = True
    assert (model.transmat_[~allowed] == 0.0).all()
    np.testing.assert_allclose(model.transmat_.sum(1), 1.0)
    start_mask = np.zeros(model.n_total, bool)
    start_mask[topo.first_states] = True
    end_mask = np.zeros(model.n_total, bool)
    end_mask[topo.last_states] = True
    assert (model.startprob_[~start_mask] == 0.0).all()
    if model.end == "final":  # a censored end (the default since issue 9) may end in any state
        assert (model.endprob_[~end_mask] == 0.0).all()
    else:
        assert (model.endprob_ == 1.0).all()
    np.testing.assert_allclose(model.branch_entry_.sum(), 1.0)


@pytest.mark.parametrize("covariance", ["full", "diag"])
def test_gaussian_em_monotone_and_structural_zeros(rng, covariance):
    truth = planted_gaussian(rng, 3, 4, 3)
    X, _ = truth.sample(1500, rng)
    model = ParallelHMM(3, 4, covariance=covariance, n_init=1, max_iter=25, tol=0.0, random_state=1).fit(
        [X[:800], X[800:]])
    assert model.reinit_iterations_ == []
    mon = np.asarray(model.monitor_)
    assert len(mon) == 26
    assert (np.diff(mon) >= -1e-8 * np.abs(mon[1:])).all()
    assert model.score([X[:800], X[800:]]) == pytest.approx(mon[-1], rel=1e-10)
    _structure_ok(model)
    if covariance == "diag":
        off = ~np.eye(3, dtype=bool)
        assert (model.covars_[:, off] == 0.0).all()


def test_categorical_em_monotone_without_pseudocount(rng):
    truth = planted_categorical(rng, 3, 3)
    X, _ = truth.sample(1500, rng)
    model = ParallelHMM(3, 3, emission="categorical", n_symbols=5, pseudocount=0.0, n_init=1, max_iter=20,
                        tol=0.0, random_state=2).fit(X)
    mon = np.asarray(model.monitor_)
    assert model.reinit_iterations_ == []
    assert (np.diff(mon) >= -1e-8 * np.abs(mon[1:])).all()
    _structure_ok(model)


def test_covariance_floor_is_respected(rng):
    X = rng.normal(0.0, [1.0, 10.0], (600, 2))
    model = ParallelHMM(2, 3, covar_floor=0.05, n_init=1, max_iter=5, random_state=0).fit(X)
    scale = X.std(0)
    std_cov = model.covars_ / scale[None, :, None] / scale[None, None, :]
    assert np.linalg.eigvalsh(std_cov).min() >= 0.05 * (1 - 1e-9)


def test_same_random_state_identical_fit(rng):
    X, _ = planted_gaussian(rng, 2, 3, 2).sample(600, rng)
    a = ParallelHMM(2, 3, n_init=2, max_iter=8, random_state=7).fit(X)
    b = ParallelHMM(2, 3, n_init=2, max_iter=8, random_state=7).fit(X)
    assert a.monitor_ == b.monitor_
    np.testing.assert_array_equal(a.means_, b.means_)
    np.testing.assert_array_equal(a.transmat_, b.transmat_)


def test_too_many_branches_for_patterns_stays_finite(rng):
    """More branches than distinct patterns: dead states are revived, never NaN."""
    X = np.concatenate([np.zeros((300, 2)), np.ones((300, 2))]) + rng.normal(0, 0.01, (600, 2))
    model = ParallelHMM(6, 3, n_init=1, max_iter=15, random_state=0).fit(X)
    assert np.isfinite(model.monitor_).all()
    assert np.isfinite(model.means_).all() and np.isfinite(model.covars_).all()
    assert np.isfinite(model.transmat_).all()


# ------------------------------------------------------------------ planted recovery
@pytest.mark.parametrize("M,N,D,frames", [(3, 5, 3, 3000), (3, 4, 2, 3000)])
def test_planted_gaussian_recovery_small(rng, M, N, D, frames):
    truth = planted_gaussian(rng, M, N, D)
    X, states = truth.sample(frames, rng)
    model = ParallelHMM(M, N, n_init=2, max_iter=30, random_state=0).fit([X[: frames // 2], X[frames // 2:]])
    assert branch_agreement(states, model.branch_labels(X), N, M) >= 0.95


def test_planted_stage2_recovery_small(rng):
    M, N = 4, 4
    truth = planted_categorical(rng, M, N, V=(5, 5), stay=0.7, conc=0.2)
    X, states = truth.sample(4000, rng)
    model = ParallelHMM(M, N, emission="categorical", n_symbols=[5, 5], n_init=3, max_iter=40,
                        random_state=0).fit(X)
    assert branch_agreement(states, model.branch_labels(X), N, M) >= 0.8


@pytest.mark.slow
@pytest.mark.parametrize("M,N,D", [(5, 10, 6), (5, 5, 3)])
def test_planted_gaussian_recovery_paper_size(rng, M, N, D):
    truth = planted_gaussian(rng, M, N, D)
    X, states = truth.sample(20000, rng)
    model = ParallelHMM(M, N, n_init=3, max_iter=50, random_state=0).fit([X[:7000], X[7000:14000], X[14000:]])
    assert branch_agreement(states, model.branch_labels(X), N, M) >= 0.95


@pytest.mark.slow
def test_planted_stage2_recovery_paper_size(rng):
    M, N = 6, 4
    truth = planted_categorical(rng, M, N, V=(5, 5), stay=0.7, conc=0.2)
    X, states = truth.sample(20000, rng)
    model = ParallelHMM(M, N, emission="categorical", n_symbols=[5, 5], n_init=3, max_iter=60,
                        random_state=0).fit(X)
    assert branch_agreement(states, model.branch_labels(X), N, M) >= 0.8


# ------------------------------------------------------------------ decoding helpers
def test_segments_split_on_reentry_and_cover_sequence(rng):
    model = planted_gaussian(rng, 2, 3, 2)
    path = np.array([0, 0, 1, 2, 0, 1, 1, 2, 3, 4, 5, 5])
    assert model.path_segments(path) == [(0, 4, 0), (4, 8, 0), (8, 12, 1)]
    X = np.concatenate([model.sample_branch(0, 9, rng)[1], model.sample_branch(1, 7, rng)[1]])
    p = model.decode(X)[1]
    segs = model.segments(X)
    assert segs == model.path_segments(p)
    assert segs[0][0] == 0 and segs[-1][1] == 16
    assert all(a[1] == b[0] for a, b in zip(segs[:-1], segs[1:]))
    np.testing.assert_array_equal(np.concatenate([np.full(b - a, m) for a, b, m in segs]), p // 3)


def test_most_likely_symbols(rng):
    model = planted_categorical(rng, 2, 2, V=(3, 4))
    path = np.array([0, 1, 1, 3, 2])
    np.testing.assert_array_equal(model.most_likely_symbols(path, stream=1),
                                  model.emissionprob_[1].argmax(1)[path])
    with pytest.raises(ModelError, match="stream must be"):
        model.most_likely_symbols(path, stream=2)


# ------------------------------------------------------------------ sample_branch
@pytest.mark.parametrize("L", [10, 11, 17, 60])
def test_sample_branch_exact_length_and_order(rng, L):
    model = planted_gaussian(rng, 3, 10, 6)
    model.selfloop_ = rng.uniform(0.0, 0.95, 30)
    for m in range(3):
        states, X = model.sample_branch(m, L, rng)
        assert states.shape == (L,) and X.shape == (L, 6)
        assert states[0] == m * 10 and states[-1] == m * 10 + 9
        d = np.diff(states)
        assert ((d == 0) | (d == 1)).all()
        assert set(states) == set(range(m * 10, m * 10 + 10))


def test_sample_branch_duration_distribution_is_exact_conditional(rng):
    """N = 2, L = 6: P(d_1 = d) ∝ a_1^(d−1) a_2^(L−d−1)."""
    B = [np.full((4, 2), 0.5)]
    model = ParallelHMM.from_params(np.array([0.8, 0.3, 0.5, 0.5]), [0.5, 0.5], emissionprob=B, n_states=2)
    L = 6
    d = np.arange(1, L)
    p = 0.8 ** (d - 1) * 0.3 ** (L - d - 1)
    p /= p.sum()
    draws = np.array([(model.sample_branch(0, L, rng)[0] == 0).sum() for _ in range(4000)])
    freq = np.bincount(draws, minlength=L)[1:] / len(draws)
    np.testing.assert_allclose(freq, p, atol=0.025)


def _old_gaussian_sample(model, states, rng):
    """The emission draw of sample_branch / sample_run before sample_runs (issue 23's oracle)."""
    z = rng.standard_normal((len(states), model.means_.shape[1]))
    return model.means_[states] + np.einsum("tij,tj->ti", np.linalg.cholesky(model.covars_)[states], z)


def _old_categorical_sample(model, states, rng):
    out = np.empty((len(states), len(model.emissionprob_)), dtype=np.int64)
    for s, B in enumerate(model.emissionprob_):
        cdf = np.cumsum(B[states], axis=1)
        out[:, s] = np.minimum((rng.random(len(states))[:, None] > cdf).sum(1), B.shape[1] - 1)
    return out


def _old_path(la, lb, lr, L, u, one_pass):
    """The path kernels before issue 23 in plain Python: a backward table for exactly L frames
    (sample_branch_states / sample_run_states as they were), then the walk."""
    N = len(la)
    g = np.full((N + 1, L + 1), -np.inf)
    if one_pass:
        g[N, 0] = 0.0
        for n in range(N - 1, -1, -1):
            for r in range(1, L + 1):
                g[n, r] = logaddexp.py_func(g[n + 1, r - 1], la[n] + g[n, r - 1])
    else:
        g[N - 1, 1] = lb[N - 1]
        for r in range(2, L + 1):
            for n in range(N - 1, -1, -1):
                nxt = lb[n] + (g[n + 1, r - 1] if n < N - 1 else lr + g[0, r - 1])
                g[n, r] = logaddexp.py_func(la[n] + g[n, r - 1], nxt)
    out, n, r = np.empty(L, dtype=np.int64), 0, L
    for t in range(L):
        out[t] = n
        if r == 1:
            break
        stay = la[n] + g[n, r - 1]
        move = g[n + 1, r - 1] if one_pass else lb[n] + (g[n + 1, r - 1] if n < N - 1 else lr + g[0, r - 1])
        p_stay = 0.0 if stay == -np.inf else 1.0 / (1.0 + math.exp(move - stay))
        if not u[t] < p_stay and (n < N - 1 or not one_pass):
            n = n + 1 if n < N - 1 else 0
        r -= 1
    return out


@pytest.mark.parametrize("kind", ["gaussian", "categorical"])
@pytest.mark.parametrize("one_pass", [False, True])
def test_sample_runs_is_bit_identical_to_the_run_by_run_draws(rng, kind, one_pass):
    """Oracle: the code before sample_runs — per run a path from its own uniforms (the old
    kernels, :func:`_old_path`), then the emission's draw, from one generator — concatenated;
    the generator ends in the same state too. The run lengths vary, so the new kernel's one
    table per branch (for its longest run) serves shorter runs."""
    M, N = 4, 5
    model = planted_gaussian(rng, M, N, 6) if kind == "gaussian" else planted_categorical(rng, M, N)
    model.selfloop_ = rng.uniform(0.0, 0.95, M * N)
    model.branch_entry_ = rng.dirichlet(np.ones(M))
    lengths = rng.integers(N, 4 * N, size=40)
    stops = np.cumsum(lengths)
    segments = [(int(b - L), int(b), int(m)) for b, L, m in zip(stops, lengths, rng.integers(0, M, 40))]
    old_draw = _old_gaussian_sample if kind == "gaussian" else _old_categorical_sample
    r_old, r_new = np.random.default_rng(11), np.random.default_rng(11)
    states, X = [], []
    with np.errstate(divide="ignore"):
        la, lb, lr = np.log(model.selfloop_), np.log1p(-model.selfloop_), np.log(model.branch_entry_)
    for a, b, m in segments:
        k = slice(m * N, (m + 1) * N)
        s = m * N + _old_path(la[k], lb[k], lr[m], b - a, r_old.random(b - a), one_pass)
        states.append(s)
        X.append(old_draw(model, s, r_old))
    if one_pass:  # the public one-run path functions draw the same
        assert np.array_equal(branch_path(model.selfloop_, 1, N, 9, np.random.default_rng(3)),
                              N + _old_path(la[N:2 * N], lb[N:2 * N], lr[1], 9,
                                            np.random.default_rng(3).random(9), True))
    else:
        assert np.array_equal(run_path(model.selfloop_, model.branch_entry_, 1, N, 17, np.random.default_rng(3)),
                              N + _old_path(la[N:2 * N], lb[N:2 * N], lr[1], 17,
                                            np.random.default_rng(3).random(17), False))
    got_s, got_x = model.sample_runs(segments, r_new, one_pass=one_pass)
    np.testing.assert_array_equal(got_s, np.concatenate(states))
    assert np.array_equal(got_x, np.concatenate(X)) and got_x.dtype == X[0].dtype
    assert r_new.random() == r_old.random()
    with pytest.raises(ModelError, match="at least one segment"):
        model.sample_runs([], r_new)


def test_sample_branch_too_short_raises(rng):
    model = planted_gaussian(rng, 2, 10, 2)
    with pytest.raises(ModelError, match="n_frames=9 is shorter than a branch"):
        model.sample_branch(0, 9, rng)
    with pytest.raises(ModelError, match="branch m must be"):
        model.sample_branch(2, 20, rng)


# ------------------------------------------------------------------ persistence
@pytest.mark.parametrize("kind", ["gaussian", "categorical"])
def test_save_load_round_trip(rng, tmp_path, kind):
    if kind == "gaussian":
        X, _ = planted_gaussian(rng, 2, 3, 2).sample(500, rng)
        model = ParallelHMM(2, 3, covariance="diag", n_init=1, max_iter=5, random_state=0).fit(X)
    else:
        X, _ = planted_categorical(rng, 2, 3).sample(500, rng)
        model = ParallelHMM(2, 3, emission="categorical", n_init=1, max_iter=5, random_state=0).fit(X)
    model.save(tmp_path / "m")
    loaded = ParallelHMM.load(tmp_path / "m")
    assert loaded.score(X) == model.score(X)
    np.testing.assert_array_equal(loaded.decode(X)[1], model.decode(X)[1])
    assert loaded.monitor_ == model.monitor_
    np.testing.assert_array_equal(loaded.transmat_, model.transmat_)
    meta = json.loads((tmp_path / "m.json").read_text())
    meta["shapes"]["selfloop"] = [7]
    (tmp_path / "m.json").write_text(json.dumps(meta))
    with pytest.raises(ModelError, match="out of step"):
        ParallelHMM.load(tmp_path / "m")
    with pytest.raises(ModelError, match="missing"):
        ParallelHMM.load(tmp_path / "nothere")


# ------------------------------------------------------------------ bad input
def test_bad_inputs(rng):
    X, _ = planted_gaussian(rng, 2, 3, 2).sample(400, rng)
    with pytest.raises(ModelError, match="fewer than one branch needs"):
        ParallelHMM(2, 3).fit([X, X[:2]])
    bad = X.copy()
    bad[5, 1] = np.nan
    with pytest.raises(ModelError, match="NaN or inf .*frame 5, column 1"):
        ParallelHMM(2, 3).fit(bad)
    with pytest.raises(ModelError, match="cannot support 40 branches"):
        ParallelHMM(40, 3).fit(X)
    model = ParallelHMM(2, 3, n_init=1, max_iter=3, random_state=0).fit(X)
    with pytest.raises(ModelError, match="has 3 columns but the model expects 2"):
        model.decode(np.zeros((10, 3)))
    with pytest.raises(ModelError, match="not fitted"):
        ParallelHMM(2, 3).decode(X)
    with pytest.raises(ModelError, match="emission must be"):
        ParallelHMM(2, 3, emission="poisson")
    with pytest.raises(ModelError, match="applies to emission='categorical' only"):
        model.decode(X, streams=[0])


def test_constant_feature_warns_and_stays_finite(rng):
    X = np.column_stack([rng.normal(size=500), np.full(500, 3.0)])
    with pytest.warns(AnalysisWarning, match=r"column\(s\) \[1\] are constant"):
        model = ParallelHMM(2, 3, n_init=1, max_iter=5, random_state=0).fit(X)
    assert np.isfinite(model.monitor_).all() and np.isfinite(model.covars_).all()


def test_categorical_labels_out_of_range(rng):
    X = np.column_stack([rng.integers(0, 3, 200), rng.integers(0, 3, 200)])
    with pytest.raises(ModelError, match=r"stream 1 has label 2, outside 0..1"):
        ParallelHMM(2, 2, emission="categorical", n_symbols=[3, 2]).fit(X)
    model = ParallelHMM(2, 2, emission="categorical", n_symbols=3, n_init=1, max_iter=3, random_state=0).fit(X)
    with pytest.raises(ModelError, match="outside 0..2"):
        model.decode(np.full((10, 2), 3))
    with pytest.raises(ModelError, match="negative labels"):
        model.decode(np.full((10, 2), -1))
    with pytest.raises(ModelError, match="integer labels"):
        model.decode(np.full((10, 2), 0.5))


# ------------------------------------------------------------------ initialisation
@pytest.mark.parametrize("emission", ["gaussian", "categorical"])
def test_chunk_summaries_equal_per_piece_loop(rng, emission):
    """The vectorised k-means input equals the per-chunk loop it replaced (to rounding)."""
    N = 4
    if emission == "gaussian":
        component = make_emission("gaussian")
        X = rng.normal(0.0, 2.0, (937, 3))
    else:
        component = make_emission("categorical")
        X = np.column_stack([rng.integers(0, 4, 937), rng.integers(0, 3, 937)])
    component.setup(X)
    data = component.prepare(X)
    bounds = np.array([0, 400, 937])
    chunks = make_chunks(bounds, np.random.default_rng(3), 7)
    assert chunks[0][0] == 0 and chunks[-1][1] == 937
    assert all(a[1] == b[0] for a, b in zip(chunks[:-1], chunks[1:]))
    pieces = [np.linspace(s, e, N + 1).round().astype(int) for s, e in chunks]
    if emission == "gaussian":
        loop = np.array([np.concatenate([data["Xs"][p[n]:p[n + 1]].mean(0) for n in range(N)]) for p in pieces])
    else:
        loop = np.array([np.concatenate([oh[s:e].mean(0) for oh in data["onehot"]]) for s, e in chunks])
    got = component.summaries(data, np.array(pieces))
    np.testing.assert_allclose(got, loop, rtol=1e-14, atol=1e-15)


# ------------------------------------------------------------------ Gaussian log-densities
def _gemm_logpdf(mu, cov, Xs):
    """The former numpy evaluation: vec(Σ⁻¹)·vec(xxᵀ) − 2(Σ⁻¹μ)·x + μᵀΣ⁻¹μ as two matrix products."""
    K, D = mu.shape
    P = np.linalg.inv(cov)
    Pmu = np.einsum("kij,kj->ki", P, mu)
    const = -0.5 * D * np.log(2 * np.pi) - 0.5 * np.linalg.slogdet(cov)[1] - 0.5 * (Pmu * mu).sum(1)
    xx = (Xs[:, :, None] * Xs[:, None, :]).reshape(-1, D * D)
    return const - 0.5 * xx @ P.reshape(K, D * D).T + Xs @ Pmu.T


@pytest.mark.parametrize("covariance", ["full", "diag"])
def test_numba_gauss_logpdf_equals_numpy_evaluations(rng, covariance):
    K, D, T = 7, 6, 500
    A = rng.normal(size=(K, D, D))
    cov = A @ A.transpose(0, 2, 1) / D + 0.1 * np.eye(D)
    if covariance == "diag":
        cov = cov * np.eye(D)
    means = rng.normal(0.0, 2.0, (K, D))
    model = ParallelHMM.from_params(np.full(K, 0.5), [1.0], means=means, covars=cov, n_states=K,
                                    covariance=covariance)
    X = rng.normal(0.0, 2.0, (T, D))
    got = model.log_emission(X)
    assert got.shape == (T, K) and got.flags.c_contiguous
    np.testing.assert_allclose(got, _gemm_logpdf(means, cov, X), rtol=0, atol=1e-10)
    # brute force: solve with each full covariance
    diff = X[:, None, :] - means[None]
    quad = np.einsum("tki,tki->tk", diff, np.linalg.solve(cov[None], diff[..., None])[..., 0])
    oracle = -0.5 * (D * np.log(2 * np.pi) + np.linalg.slogdet(cov)[1] + quad)
    np.testing.assert_allclose(got, oracle, rtol=0, atol=1e-10)


def test_log_emission_in_data_units_after_fit(rng):
    """Standardisation is undone exactly: log N(x; means_, covars_) in data units."""
    X = rng.normal(0.0, [0.5, 20.0], (400, 2)) + [3.0, -50.0]
    model = ParallelHMM(2, 3, n_init=1, max_iter=2, random_state=0).fit(X)
    oracle = np.column_stack([multivariate_normal(model.means_[k], model.covars_[k]).logpdf(X)
                              for k in range(model.n_total)])
    np.testing.assert_allclose(model.log_emission(X), oracle, rtol=0, atol=1e-9)


# ------------------------------------------------------------------ restart screening
def _spy_runs(model, monkeypatch):
    """Record a copy of every restart's monitor after each EM run (``EM.run``) of the fit."""
    calls = []
    inner = EM.run

    def spy(self, run, data, bounds, rng, until):
        out = inner(self, run, data, bounds, rng, until)
        calls.append((until, list(out["monitor"]), id(out)))
        return out

    monkeypatch.setattr(EM, "run", spy)
    return calls


def test_screening_keeps_best_short_run_and_continues_it(rng, monkeypatch):
    truth = planted_gaussian(rng, 3, 3, 2)
    X, _ = truth.sample(900, rng)
    model = ParallelHMM(3, 3, n_init=4, n_screen=2, max_iter=12, tol=0.0, random_state=3)
    calls = _spy_runs(model, monkeypatch)
    model.fit(X)
    screened, final = calls[:4], calls[4]
    assert [c[0] for c in screened] == [2] * 4 and all(len(c[1]) == 3 for c in screened)
    best = max(screened, key=lambda c: c[1][-1])
    assert final[2] == best[2] and final[0] == 12
    assert model.monitor_[:3] == best[1]            # the history includes the screening part
    assert len(model.monitor_) == 13 and model.n_iter_ == 12
    mon = np.asarray(model.monitor_)
    assert model.reinit_iterations_ == [] and (np.diff(mon) >= -1e-8 * np.abs(mon[1:])).all()
    assert model.score(X) == pytest.approx(mon[-1], rel=1e-10)


def test_screening_at_max_iter_is_best_of_full_runs(rng, monkeypatch):
    X, _ = planted_gaussian(rng, 2, 3, 2).sample(600, rng)
    model = ParallelHMM(2, 3, n_init=3, n_screen=6, max_iter=6, tol=0.0, random_state=1, moves=())
    calls = _spy_runs(model, monkeypatch)
    model.fit(X)
    assert all(len(c[1]) == 7 for c in calls)
    assert model.monitor_[-1] == max(c[1][-1] for c in calls[:3])


def test_single_restart_ignores_n_screen(rng):
    X, _ = planted_gaussian(rng, 2, 3, 2).sample(600, rng)
    # moves=(): n_screen is also the move candidates' screening (the restart is what is compared)
    a = ParallelHMM(2, 3, n_init=1, n_screen=0, max_iter=7, random_state=5, moves=()).fit(X)
    b = ParallelHMM(2, 3, n_init=1, n_screen=50, max_iter=7, random_state=5, moves=()).fit(X)
    assert a.monitor_ == b.monitor_
    np.testing.assert_array_equal(a.means_, b.means_)


def test_n_screen_validated_and_saved(rng, tmp_path):
    with pytest.raises(ModelError, match="n_screen must be a non-negative integer"):
        ParallelHMM(2, 3, n_screen=-1)
    X, _ = planted_gaussian(rng, 2, 3, 2).sample(400, rng)
    ParallelHMM(2, 3, n_init=2, n_screen=3, max_iter=4, random_state=0).fit(X).save(tmp_path / "m")
    assert ParallelHMM.load(tmp_path / "m").n_screen == 3


def test_threaded_e_step_gives_identical_fit(rng):
    truth = planted_gaussian(rng, 2, 3, 2)
    seqs = [truth.sample(n, rng)[0] for n in (5000, 300, 2500)]  # 5000 rows: blocked densities too
    kw = dict(n_init=2, n_screen=2, max_iter=4, random_state=0)
    a = ParallelHMM(2, 3, n_jobs=1, **kw).fit(seqs)
    b = ParallelHMM(2, 3, n_jobs=3, **kw).fit(seqs)
    assert a.monitor_ == b.monitor_
    np.testing.assert_array_equal(a.means_, b.means_)
    np.testing.assert_array_equal(a.log_emission(seqs[0]), b.log_emission(seqs[0]))
    with pytest.raises(ModelError, match="n_jobs must be None or a positive integer"):
        ParallelHMM(2, 3, n_jobs=0)


def test_fit_records_fps_and_saves_it(rng, tmp_path):
    """fit(fps=) records the training frame rate as fps_ (None without it); save/load keep it, and
    a file written before fps_ existed loads with None."""
    X, _ = planted_gaussian(rng, 2, 3, 2).sample(400, rng)
    assert ParallelHMM(2, 3, n_init=1, max_iter=2, random_state=0).fit(X).fps_ is None
    model = ParallelHMM(2, 3, n_init=1, max_iter=2, random_state=0).fit(X, fps=25)
    assert model.fps_ == 25.0
    model.save(tmp_path / "m")
    assert ParallelHMM.load(tmp_path / "m").fps_ == 25.0
    meta = json.loads((tmp_path / "m.json").read_text())
    del meta["fps"]
    (tmp_path / "m.json").write_text(json.dumps(meta))
    assert ParallelHMM.load(tmp_path / "m").fps_ is None
    with pytest.raises(ModelError, match="fps must be a positive frame rate"):
        ParallelHMM(2, 3, n_init=1, max_iter=2).fit(X, fps=0)
